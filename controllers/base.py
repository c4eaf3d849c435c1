"""Base class of every controller: the stable-baselines3 ``predict`` contract.

A controller is a *policy*: it satisfies SB3's ``PolicyPredictor`` protocol
(``stable_baselines3/common/type_aliases.py``)::

    action, state = controller.predict(observation, state=None,
                                       episode_start=None, deterministic=True)

so ``stable_baselines3.common.evaluation.evaluate_policy(controller, env)`` runs
it exactly as it runs a trained SB3 model.

Observation layout (fixed by ``envs``; ``n`` = number of active joints)::

    obs = [q (n), q_dot (n), q_d (n), q_dot_d (n), q_ddot_d (n)]     shape (5 n,)

Batching.  ``observation`` is ``(5 n,)`` (one env, returns an action ``(n,)``) or
``(n_envs, 5 n)`` (returns ``(n_envs, n)``).  Every env of a batch has its own
internal state (integrators, observer, adaptive weights, filters), held in arrays
of leading dimension ``n_envs``.  When the batch size changes the state is
re-allocated (and therefore reset).  ``episode_start[i] = True`` resets env ``i``
before its action is computed; this is what SB3 passes after an env's episode ends.

Discretisation.  All the paper's laws are continuous-time.  They are sampled at
the env's control period ``control_dt`` with a zero-order hold: the action at step
``k`` uses the states (integrals, observer, weights, gains) at step ``k``; those
states are then advanced to step ``k + 1`` by explicit Euler with the signals of
step ``k``.  The first step after a reset captures ``s(0)`` (so ``sigma(0) = 0``).

Velocity source.  Every controller takes ``velocity="measured"`` (default: the
observation's ``q_dot``), ``"levant"`` (Levant's robust exact differentiator [63]) or
``"difference"`` (backward difference + low-pass), with ``velocity_options`` (see
:mod:`controllers.differentiators`).  With an estimator, the observation's ``q_dot``
slice is replaced by the estimate from the observed ``q`` in :meth:`Controller.predict`,
*before* the law runs, so every law (and the compiled kernels) is unchanged; ``q_dot_d``
stays the reference's.  The estimator's state is batched and reset with the law's
(a new batch size or ``episode_start``).  :attr:`Controller.velocity_estimate` is the
velocity the law used at the last call, ``(n_envs, n)``.

Internal signals.  After every ``predict`` call, :attr:`Controller.signals` gives a
dict of copies of the signals of that step, each of shape ``(n_envs, n)``
(``n_envs = 1`` for an unbatched call).  Which keys exist depends on the
controller (see its docstring); the common ones are ``"u0"`` (nominal torque,
N m), ``"us"`` (switching torque, N m), ``"sigma"`` (sliding variable).
"""

from __future__ import annotations

import numbers
from typing import Any, ClassVar

import numpy as np

from puma560.envs.puma560_env import split_observation  # re-exported: one definition of the layout

from ._numbers import _real_numbers

__all__ = ["ANTI_WINDUP", "Controller", "ParamSpec", "check_action_limits", "split_observation"]


class ParamSpec:
    """One parameter: default, kind and a one-line description (for errors and docs).

    kinds
    -----
    ``"gain"``     per-joint gain > 0: scalar, ``(n,)`` or diagonal ``(n, n)`` -> ``(n,)``
    ``"gain0"``    per-joint gain >= 0, same shapes
    ``"pos"``      scalar > 0
    ``"pos0"``     scalar >= 0
    ``"odd"``      positive odd integer
    ``"spd"``      symmetric positive-definite ``(n, n)`` matrix (scalar or ``(n,)`` -> diagonal)
    ``"real"``     finite scalar
    ``"bool"``     True or False
    ``"choice"``   one of the strings ``choices``
    """

    def __init__(self, default: Any, kind: str, doc: str, choices: tuple[str, ...] = ()):
        self.default, self.kind, self.doc, self.choices = default, kind, doc, tuple(choices)


#: The ``anti_windup`` parameter every controller has (its scheme is named in each law's docstring).
ANTI_WINDUP = ParamSpec(True, "bool", "anti-windup under actuator saturation (False: the literal law)")


def _finite_array(name: str, value: Any) -> np.ndarray:
    if not _real_numbers(value):
        raise ValueError(f"{name} must be a real number or a list of them (not a string or a bool), found {value!r}")
    try:
        arr = np.array(value, dtype=np.float64)
    except (TypeError, ValueError, OverflowError) as exc:
        raise ValueError(f"{name} must be numeric, found {value!r}") from exc
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} must be finite, found {value!r}")
    return arr


def _validate_param(name: str, spec: ParamSpec, value: Any, n: int) -> Any:
    kind = spec.kind
    if kind in ("gain", "gain0"):
        arr = _finite_array(name, value)
        if arr.ndim == 0:
            arr = np.full(n, float(arr))
        elif arr.shape == (n, n):
            if np.any(arr != np.diag(np.diag(arr))):
                raise ValueError(f"{name} must be diagonal, found off-diagonal entries in {arr.tolist()}")
            arr = np.diag(arr).copy()
        elif arr.shape != (n,):
            raise ValueError(f"{name} has the wrong shape. Expected a scalar, {(n,)} or {(n, n)}, found {arr.shape}")
        if kind == "gain" and np.any(arr <= 0):
            raise ValueError(f"{name} must be > 0 (a positive gain), found {arr.tolist()}")
        if kind == "gain0" and np.any(arr < 0):
            raise ValueError(f"{name} must be >= 0 (a non-negative gain), found {arr.tolist()}")
        arr.flags.writeable = False
        return arr
    if kind in ("pos", "pos0", "real"):
        arr = _finite_array(name, value)
        if arr.ndim != 0:
            raise ValueError(f"{name} must be a scalar, found shape {arr.shape}")
        x = float(arr)
        if kind == "pos" and x <= 0:
            raise ValueError(f"{name} must be > 0, found {x}")
        if kind == "pos0" and x < 0:
            raise ValueError(f"{name} must be >= 0, found {x}")
        return x
    if kind == "odd":
        if isinstance(value, bool) or not isinstance(value, numbers.Integral | float | np.floating):
            raise ValueError(f"{name} must be a positive odd integer, found {value!r}")
        if not np.isfinite(value) or value != int(value) or int(value) <= 0 or int(value) % 2 == 0:
            raise ValueError(f"{name} must be a positive odd integer, found {value!r}")
        return int(value)
    if kind == "bool":
        if not isinstance(value, bool | np.bool_):
            raise ValueError(f"{name} must be True or False, found {value!r}")
        return bool(value)
    if kind == "choice":
        if not isinstance(value, str) or value not in spec.choices:
            raise ValueError(f"{name} must be one of {list(spec.choices)}, found {value!r}")
        return value
    if kind == "spd":
        arr = _finite_array(name, value)
        if arr.ndim == 0:
            arr = np.eye(n) * float(arr)
        elif arr.shape == (n,):
            arr = np.diag(arr)
        elif arr.shape != (n, n):
            raise ValueError(f"{name} has the wrong shape. Expected a scalar, {(n,)} or {(n, n)}, found {arr.shape}")
        if not np.allclose(arr, arr.T, rtol=0, atol=1e-12):
            raise ValueError(f"{name} must be symmetric, found {arr.tolist()}")
        arr = 0.5 * (arr + arr.T)
        if np.linalg.eigvalsh(arr).min() <= 0:
            raise ValueError(f"{name} must be positive definite, found eigenvalues {np.linalg.eigvalsh(arr).tolist()}")
        arr.flags.writeable = False
        return arr
    raise AssertionError(kind)  # pragma: no cover


def check_action_limits(value: Any, n: int) -> np.ndarray | None:
    """``action_limits``: None (no limits) or ``n`` positive finite torques (N m) -> read-only ``(n,)``."""
    if value is None:
        return None
    arr = None
    if _real_numbers(value):
        try:
            arr = np.array(value, dtype=np.float64)
        except (TypeError, ValueError, OverflowError):
            arr = None
    if arr is None or arr.shape != (n,) or not np.all(np.isfinite(arr)) or np.any(arr <= 0):
        raise ValueError(f"action_limits must be None or {n} positive finite torques (N m), found {value!r}")
    arr.flags.writeable = False
    return arr


class Controller:
    """Base of all controllers (see the module docstring for the contract).

    Parameters
    ----------
    active_joints : int
        Number ``n`` of actuated joints (3 or 6); the observation has ``5 n`` entries.
    control_dt : float
        Control period in s (the env's ``control_dt``).
    action_limits : None or array of n positive floats
        The actuator limits ``|τ_i| <= action_limits[i]`` (N m) the env clips the action to
        (its ``action_space.high``; :func:`controllers.make_controller` passes them).  The
        action returned is the law's unsaturated ``u``; with ``anti_windup=True`` (every
        controller's default) the integral and adaptive states use ``sat(u)``, the torque
        the env applies (each law's docstring names its scheme).  None: no limits known.
    velocity : {"measured", "levant", "difference"}
        Where the law's ``q_dot`` comes from: the observation, or an estimate from the
        observed ``q`` (:mod:`controllers.differentiators`; see the module docstring).
    velocity_options : dict, optional
        Options of the estimator (``order``, ``lipschitz``, ``init`` for Levant's;
        ``cutoff_hz``, ``init`` for the difference).
    **params
        Law parameters; the allowed names and defaults are in the subclass's
        :attr:`PARAMETERS` (Table I of the paper).

    Attributes
    ----------
    params : dict
        The validated parameters (per-joint gains as ``(n,)`` arrays).
    signals : dict of ndarray
        Copies of the internal signals of the last ``predict`` call, each ``(n_envs, n)``.
    """

    #: Name used by :func:`controllers.make_controller`.
    name: ClassVar[str] = "base"
    #: Parameter table: name -> :class:`ParamSpec`.
    PARAMETERS: ClassVar[dict[str, ParamSpec]] = {}
    #: Whether the law uses the nominal model (then ``payload_kg``/``inertia_scale`` are accepted).
    USES_MODEL: ClassVar[bool] = True
    #: Names of the signals exposed in :attr:`signals`.
    SIGNALS: ClassVar[tuple[str, ...]] = ("u0", "us")

    def __init__(self, *, active_joints: int = 3, control_dt: float = 1e-3, action_limits: Any = None,
                 velocity: str = "measured", velocity_options: dict[str, Any] | None = None, **params: Any):
        if active_joints not in (3, 6) or isinstance(active_joints, bool):
            raise ValueError(f"active_joints must be 3 or 6, found {active_joints!r}")
        if not (isinstance(control_dt, numbers.Real) and np.isfinite(control_dt) and control_dt > 0):
            raise ValueError(f"control_dt must be a positive finite number of seconds, found {control_dt!r}")
        self.n = int(active_joints)
        self.dt = float(control_dt)
        self.action_limits = check_action_limits(action_limits, self.n)
        model_keys = {"payload_kg", "inertia_scale"} if self.USES_MODEL else set()
        allowed = set(self.PARAMETERS) | model_keys
        unknown = sorted(set(params) - allowed)
        if unknown:
            raise ValueError(
                f"Unknown parameter(s) {unknown} for controller {self.name!r}. Allowed: {sorted(allowed)}"
            )
        self.params: dict[str, Any] = {}
        for key, spec in self.PARAMETERS.items():
            self.params[key] = _validate_param(key, spec, params.get(key, spec.default), self.n)
        self._check_params(self.params)
        #: limits used by the anti-windup (None: the literal law, or no limits known)
        self._limits = self.action_limits if self.params.get("anti_windup", False) else None
        self.nominal = None
        if self.USES_MODEL:
            from .nominal import NominalModel

            self.nominal = NominalModel(
                self.n,
                payload_kg=params.get("payload_kg", 0.0),
                inertia_scale=params.get("inertia_scale", 1.0),
            )
        self._batch = 0
        self._signals: dict[str, np.ndarray] = {}
        self._init_velocity(velocity, velocity_options)
        self._setup()

    # -- hooks for subclasses ---------------------------------------------------------
    def _check_params(self, p: dict[str, Any]) -> None:
        """Cross-field checks; raise ValueError naming the field."""

    def _setup(self) -> None:
        """Build the fixed pieces (after params are validated)."""

    def _allocate(self, batch: int) -> None:
        """Allocate the per-env state for ``batch`` envs (called on batch-size change)."""

    def _reset_envs(self, mask: np.ndarray) -> None:
        """Reset the state of the envs where ``mask`` (bool, ``(batch,)``) is True."""

    def _compute(self, q, qd, q_d, qd_d, qdd_d) -> np.ndarray:  # pragma: no cover
        """Return the torques ``(batch, n)`` and advance the state by one control period."""
        raise NotImplementedError

    def _excess(self, u: np.ndarray) -> np.ndarray | None:
        """``u − sat(u)`` ``(batch, n)`` (N m; ``sat`` clips to :attr:`action_limits`, as the env
        does), or None when the anti-windup is off, no limits are known or no joint saturates."""
        lim = self._limits
        if lim is None or not np.any(np.abs(u) > lim):
            return None
        return u - np.clip(u, -lim, lim)

    # -- public API ----------------------------------------------------------------
    def reset(self) -> None:
        """Forget all internal state (every env restarts at its next ``predict``)."""
        self._batch = 0
        self._signals = {}
        self._velocity_batch = 0

    def predict(
        self,
        observation: np.ndarray,
        state: tuple[np.ndarray, ...] | None = None,
        episode_start: np.ndarray | None = None,
        deterministic: bool = True,
    ) -> tuple[np.ndarray, tuple[np.ndarray, ...] | None]:
        """Torque for one control period (SB3 ``PolicyPredictor`` protocol).

        Parameters
        ----------
        observation : ndarray, shape (5 n,) or (n_envs, 5 n)
            ``[q, q_dot, q_d, q_dot_d, q_ddot_d]`` in rad, rad/s, rad/s^2.
        state : ignored
            The internal state lives in the controller; ``state`` is passed back unchanged.
        episode_start : ndarray of bool, shape (n_envs,), optional
            Where True, the state of that env is reset before acting.
        deterministic : bool
            Ignored: every law here is deterministic.

        Returns
        -------
        action : ndarray, shape (n,) or (n_envs, n)
            Joint torques, N m.
        state : same object as the ``state`` argument
        """
        obs = np.asarray(observation, dtype=np.float64)
        single = obs.ndim == 1
        if single:
            obs = obs[None, :]
        if obs.ndim != 2 or obs.shape[1] != 5 * self.n:
            raise ValueError(
                f"Observation shape mismatch. Expected {(5 * self.n,)} or (n_envs, {5 * self.n}), "
                f"found {np.shape(observation)}"
            )
        batch = obs.shape[0]
        if batch != self._batch:
            self._batch = batch
            self._allocate(batch)
            self._reset_envs(np.ones(batch, dtype=bool))
        elif episode_start is not None:
            mask = np.asarray(episode_start, dtype=bool).reshape(-1)
            if mask.shape != (batch,):
                raise ValueError(f"episode_start shape mismatch. Expected {(batch,)}, found {mask.shape}")
            if mask.any():
                self._reset_envs(mask)
        if self._velocity_estimator is not None:
            obs = self._estimate_velocity(obs, batch, episode_start)
        self._velocity_used = obs[:, self.n : 2 * self.n].copy()  # not a view of the caller's buffer
        u = self._act(obs)
        action = u[0].copy() if single else u.copy()
        return action, state

    # -- velocity source (controllers.differentiators) --------------------------------
    def _init_velocity(self, velocity: Any, options: Any) -> None:
        from .differentiators import VELOCITY_SOURCES, make_velocity_estimator

        if not isinstance(velocity, str) or velocity not in VELOCITY_SOURCES:
            raise ValueError(f"velocity must be one of {list(VELOCITY_SOURCES)}, found {velocity!r}")
        make_velocity_estimator(velocity, options, self.dt, (1, self.n))  # validates the options
        self.velocity = velocity
        self.velocity_options = None if options is None else dict(options)
        self._velocity_estimator = None if velocity == "measured" else False  # built at the first predict
        self._velocity_batch = 0
        self._velocity_used: np.ndarray | None = None

    def _estimate_velocity(self, obs: np.ndarray, batch: int, episode_start: Any) -> np.ndarray:
        """``obs`` with its ``q_dot`` slice replaced by the estimate from its ``q`` (a copy)."""
        from .differentiators import make_velocity_estimator

        n = self.n
        if batch != self._velocity_batch:  # (re)allocated, every env fresh
            self._velocity_estimator = make_velocity_estimator(self.velocity, self.velocity_options, self.dt, (batch, n))
            self._velocity_batch = batch
        elif episode_start is not None:
            mask = np.asarray(episode_start, dtype=bool).reshape(-1)
            if mask.any():
                self._velocity_estimator.reset(mask)
        est = self._velocity_estimator
        init = obs[:, 3 * n : 4 * n] if est.init == "reference" else None  # q_dot_d at a fresh env's first sample
        obs = obs.copy()
        obs[:, n : 2 * n] = est.step(obs[:, :n], init)
        return obs

    @property
    def velocity_estimate(self) -> np.ndarray | None:
        """The velocity the law used at the last ``predict`` (a copy), ``(n_envs, n)``, rad/s."""
        return None if self._velocity_used is None else self._velocity_used.copy()

    def _act(self, obs: np.ndarray) -> np.ndarray:
        """Torques ``(batch, n)`` for validated observations ``(batch, 5 n)``: split, then :meth:`_compute`."""
        n = self.n
        return self._compute(obs[:, :n], obs[:, n : 2 * n], obs[:, 2 * n : 3 * n], obs[:, 3 * n : 4 * n], obs[:, 4 * n :])

    @property
    def signals(self) -> dict[str, np.ndarray]:
        """Copies of the internal signals of the last step, each ``(n_envs, n)``."""
        return {k: np.array(v, copy=True) for k, v in self._signals.items()}

    def __repr__(self) -> str:
        return f"{type(self).__name__}(active_joints={self.n}, control_dt={self.dt})"
