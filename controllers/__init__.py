"""The paper's controllers as stable-baselines3 policies.

Every controller has SB3's ``predict(observation, state=None, episode_start=None,
deterministic=True) -> (action, state)`` (see :mod:`controllers.base`), so
``stable_baselines3.common.evaluation.evaluate_policy(controller, env)`` runs it as it
runs a trained model.

=============  ===========================================  ==========================
name           law                                          module
=============  ===========================================  ==========================
``pid``        PID in computed-torque form (default PID)    :mod:`controllers.pid`
``pid_joint``  independent-joint PID (variant)              :mod:`controllers.pid`
``ctc``        computed-torque control                      :mod:`controllers.ctc`
``nftsmc``     NFTSMC, Appendix A (72)–(79)                 :mod:`controllers.nftsmc`
``ismc``       ISMC, Section III (16)–(21)                  :mod:`controllers.ismc`
``fismc``      FISMC, Section IV-A (24)–(30), (60)          :mod:`controllers.fismc`
``fismc_do``   FISMC-DO, Section IV-B (34), (45)            :mod:`controllers.fismc_do`
``afismc_do``  AFISMC-DO, Sections IV-C–D (42)–(60)         :mod:`controllers.afismc_do`
=============  ===========================================  ==========================

Example
-------
>>> from puma560 import controllers
>>> c = controllers.make_controller("ctc", None, active_joints=3, control_dt=1e-3)
>>> c.predict([0.0] * 15)[0].shape
(3,)
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np

from .afismc_do import AFISMCDO
from .base import Controller, split_observation
from .ctc import CTC
from .fismc import FISMC
from .fismc_do import FISMCDO
from .ismc import ISMC
from .nftsmc import NFTSMC
from .pid import PID, JointPID

__all__ = [
    "AFISMCDO",
    "CTC",
    "Controller",
    "FISMC",
    "FISMCDO",
    "ISMC",
    "JointPID",
    "NFTSMC",
    "PID",
    "TUNED_PARAMS_PATH",
    "TUNED_SETS",
    "available",
    "controller_class",
    "make_controller",
    "register_controller",
    "split_observation",
]

_REGISTRY: dict[str, type[Controller]] = {
    cls.name: cls for cls in (PID, JointPID, CTC, NFTSMC, ISMC, FISMC, FISMCDO, AFISMCDO)
}

#: Tuned parameter sets, ``{controller name: {parameter: value}}`` (written by the tuning issue).
TUNED_PARAMS_PATH = Path(__file__).resolve().parent / "tuned_params.json"


def available() -> list[str]:
    """Names accepted by :func:`make_controller`, in the paper's order of presentation."""
    return list(_REGISTRY)


def register_controller(cls: type[Controller], *, name: str | None = None, replace: bool = False) -> type[Controller]:
    """Add a controller class to the registry, so that :func:`make_controller`, every
    ``puma560`` command and :func:`benchmarks.policies.load_policy` accept its name.

    The protocol (see :mod:`controllers.base` and ``examples/my_controller.py``): subclass
    :class:`Controller`, set ``name`` (a class attribute) and ``PARAMETERS`` (``{name:
    ParamSpec(default, kind, doc)}``, validated at construction), and implement
    ``_compute(q, qd, q_d, qd_d, qdd_d) -> u`` on ``(n_envs, n)`` arrays (rad, rad/s, N m),
    plus ``_allocate(batch)`` / ``_reset_envs(mask)`` for per-env state and
    ``self._signals`` for internal signals.  ``Controller.predict`` then gives SB3's
    ``predict`` contract, batching and ``episode_start`` resets.

    Returns ``cls`` (usable as a decorator).  ValueError if ``cls`` is not a Controller
    subclass, the name is not a plain identifier, or it is taken and ``replace`` is False.
    """
    if not (isinstance(cls, type) and issubclass(cls, Controller)):
        raise ValueError(f"register_controller needs a subclass of controllers.Controller, found {cls!r}")
    key = cls.name if name is None else name
    if not isinstance(key, str) or not key.isidentifier():
        raise ValueError(f"controller name must be an identifier (letters, digits, '_'), found {key!r}")
    if key in _REGISTRY and _REGISTRY[key] is not cls and not replace:
        raise ValueError(f"controller name {key!r} is taken by {_REGISTRY[key].__name__}; pass replace=True")
    _REGISTRY[key] = cls
    return cls


def controller_class(name: str) -> type[Controller]:
    """The class registered under ``name``; ValueError listing the names otherwise."""
    try:
        return _REGISTRY[name]
    except (KeyError, TypeError):
        raise ValueError(f"Unknown controller {name!r}. Available: {available()}") from None


def _env_attr(env: Any, attr: str) -> Any:
    """``attr`` of a gymnasium env (via ``unwrapped``) or of an SB3 VecEnv (``get_attr``)."""
    unwrapped = getattr(env, "unwrapped", None)
    if unwrapped is not None and hasattr(unwrapped, attr):
        return getattr(unwrapped, attr)
    get_attr = getattr(env, "get_attr", None)
    if get_attr is not None:
        values = get_attr(attr)
        if len(set(map(repr, values))) > 1:
            raise ValueError(f"The envs of the VecEnv disagree on {attr}: {values}")
        return values[0]
    raise ValueError(f"Cannot read {attr!r} from {type(env).__name__}; pass {attr}= explicitly")


#: The tuned parameter sets of ``tuned_params.json``: ``"tuned"`` (the ``generous`` actuator mode,
#: the file's top-level controller entries) and ``"tuned_puma"`` (the PUMA limits, its
#: ``"tuned_puma"`` entry); both written by ``puma560 tune``.
TUNED_SETS = ("tuned", "tuned_puma")


def _load_tuned(name: str, which: str = "tuned") -> dict[str, Any]:
    if not TUNED_PARAMS_PATH.exists():
        raise FileNotFoundError(
            f"params={which!r} needs {TUNED_PARAMS_PATH}, which does not exist yet (it is written by the tuning step); "
            "use params='paper' or pass a dict"
        )
    try:
        table = json.loads(TUNED_PARAMS_PATH.read_text())
    except json.JSONDecodeError as exc:
        raise ValueError(f"tuned parameters {TUNED_PARAMS_PATH}: not valid JSON ({exc}); rerun puma560 tune") from None
    if not isinstance(table, dict):
        raise ValueError(f"tuned parameters {TUNED_PARAMS_PATH}: not a JSON object of controller name -> parameters")
    if which == "tuned_puma":
        table = table.get("tuned_puma")
        if not isinstance(table, dict):
            raise ValueError(f"{TUNED_PARAMS_PATH} has no 'tuned_puma' set; rerun puma560 tune with --actuator-limits puma")
    if name not in table:
        raise ValueError(f"{TUNED_PARAMS_PATH} has no entry for {name!r} in set {which!r}; it has "
                         f"{sorted(k for k in table if k not in ('_meta', 'tuned_puma'))}")
    return dict(table[name])


def make_controller(
    name: str,
    env: Any = None,
    *,
    params: str | dict[str, Any] | None = "paper",
    active_joints: int | None = None,
    control_dt: float | None = None,
    **overrides: Any,
) -> Controller:
    """Build controller ``name`` for ``env``.

    Parameters
    ----------
    name : str
        One of :func:`available`.
    env : gymnasium.Env or stable_baselines3 VecEnv, optional
        Source of ``active_joints`` and ``control_dt`` (``env.unwrapped`` or
        ``env.get_attr``), of the observation size, checked against ``5 n``, and of the
        actuator limits ``action_limits`` (``env.action_space.high``, unless overridden).
    params : {"paper", "tuned", "tuned_puma"}, dict or None
        ``"paper"``/None: Table I defaults; ``"tuned"``: the entry of
        ``controllers/tuned_params.json`` (tuned under the ``generous`` limits); ``"tuned_puma"``:
        its ``tuned_puma`` entry (tuned under the PUMA limits); a dict: overrides of the defaults.
    active_joints, control_dt : optional
        Override (or, without ``env``, give) the env's values.
    **overrides
        Parameter values, applied last (validated; see the controller's ``PARAMETERS``),
        plus ``payload_kg`` / ``inertia_scale`` for a deliberate nominal-model error and
        ``action_limits`` (None or n torques, N m; default: the env's).

    Returns
    -------
    Controller
    """
    cls = controller_class(name)
    if params is None or (isinstance(params, str) and params == "paper"):
        values: dict[str, Any] = {}
    elif isinstance(params, str) and params in TUNED_SETS:
        values = _load_tuned(name, params)
    elif isinstance(params, dict):
        values = dict(params)
    else:
        raise ValueError(f"params must be 'paper', 'tuned', 'tuned_puma', a dict or None, found {params!r}")
    values.update(overrides)
    if env is not None:
        if active_joints is None:
            active_joints = int(_env_attr(env, "active_joints"))
        if control_dt is None:
            control_dt = float(_env_attr(env, "control_dt"))
        shape = getattr(getattr(env, "observation_space", None), "shape", None)
        if shape is not None and tuple(shape)[-1:] != (5 * active_joints,):
            raise ValueError(
                f"Observation layout mismatch. Expected (5 x {active_joints},) = ({5 * active_joints},), found {shape}"
            )
        if "action_limits" not in values:
            # a gymnasium VectorEnv: the limits of one env (its action_space is batched)
            space = getattr(env, "single_action_space", None) or getattr(env, "action_space", None)
            high = getattr(space, "high", None)
            if high is not None:
                values["action_limits"] = np.array(high, dtype=np.float64).reshape(-1)
        measurement = getattr(getattr(env, "unwrapped", None), "measurement", None)
        if measurement is not None and not measurement.measures_velocity and values.get("velocity", "measured") == "measured":
            raise ValueError(
                "The env measures no velocity (measurement velocity 'none'): pass velocity='levant' or "
                "'difference' to estimate it, or give the measurement a velocity reading ('tachometer')"
            )
    if active_joints is None or control_dt is None:
        raise ValueError("Without an env, pass active_joints= and control_dt= explicitly")
    return cls(active_joints=active_joints, control_dt=control_dt, **values)
