"""Run one episode of any policy on any Puma560 env and record the trajectories.

The one loop under ``puma560 paper`` and ``puma560 run``::

    obs, info = env.reset(seed=seed)
    action, state = policy.predict(obs, state=state, episode_start=[True], deterministic=True)
    obs, reward, terminated, truncated, info = env.step(action)
    ...

``policy`` is anything with stable-baselines3's ``PolicyPredictor`` protocol
(``predict(observation, state=None, episode_start=None, deterministic=False)``): the
controllers of :mod:`controllers`, a trained SB3 model, or a user's own object.

Time convention
---------------
Row ``k`` of every array describes control interval ``k`` = ``[t[k] - dt, t[k])``:

* state arrays ``q, qd, q_d, qd_d`` (and the tracking error ``e = q - q_d``) are the
  values at the *end* of the interval, ``t[k] = (k + 1) dt`` (what ``env.step`` returns;
  ``info["tracking_error"]``);
* torque arrays ``tau`` (the commanded action after the env's clipping,
  ``info["commanded_torque"]``), ``applied_torque``, ``fault_torque``,
  ``friction_torque``, ``disturbance_torque`` are held over the interval (means over the
  physics sub-steps, as the env reports them), and ``fault_profile``/``fault_active``
  are gamma(t) of (4) at the start of the interval, ``t[k] - dt`` (when the env evaluated
  the fault torques of the step);
* ``signals[name][k]`` is the policy's internal signal computed by the ``predict`` call
  that produced ``tau[k]``, i.e. at the *start* of the interval, from the state
  ``q_start[k]`` (= ``q_initial`` for ``k = 0`` and ``q[k - 1]`` afterwards).

Example
-------
>>> from puma560 import controllers, envs
>>> from puma560.benchmarks.evaluate import evaluate
>>> import gymnasium as gym
>>> env = gym.make("Puma560-v0", duration=0.01)
>>> res = evaluate(controllers.make_controller("ctc", env), env, seed=0)
>>> res.q.shape, res.steps
((10, 3), 10)
"""

from __future__ import annotations

import json
import time
from dataclasses import dataclass, field, fields
from typing import Any

import numpy as np

__all__ = ["EpisodeResult", "evaluate", "evaluate_batch", "make_env"]


@dataclass
class EpisodeResult:
    """Trajectories of one episode (see the module docstring for the time convention).

    Attributes
    ----------
    t : ndarray, shape (T,)
        End time of each control interval, s.
    q, qd : ndarray, shape (T, n)
        Joint positions (rad) and velocities (rad/s) at ``t``.
    q_d, qd_d : ndarray, shape (T, n)
        Reference position and velocity at ``t``.
    tau : ndarray, shape (T, n)
        Commanded torque (the policy's action after the env's clipping), N m.
    applied_torque, fault_torque, friction_torque, disturbance_torque : ndarray (T, n) or None
        What the plant received, N m (``info`` of :class:`envs.Puma560Env`); None when
        ``record=False``.
    fault_profile : ndarray, shape (T, n)
        gamma(t) of (4) per joint at the start of each interval (0 where no fault is active).
    fault_active : ndarray of bool, shape (T, n)
    signals : dict of str to ndarray (T, n)
        The policy's internal signals (its ``signals`` attribute, see
        :mod:`controllers.base`); empty when the policy has none or ``record=False``.
    q_initial, qd_initial : ndarray, shape (n,)
        State after ``reset``, at t = 0.
    reward : ndarray, shape (T,)
    diverged : bool
        The env reported ``info["diverged"]`` (the arrays stop at that step).
    steps : int
        Number of control intervals recorded (``T``).
    control_dt : float
        Control period, s.
    wall_s : float
        Wall-clock time of the loop (reset to last step), s.
    policy_name, env_id : str
    env_kwargs : dict
        The keyword arguments the env was made with (when made from an id), else ``{}``.
    seed : int or None
    action_limits : ndarray (n,) or None
        The env's torque limits (``action_space.high``), N m, when it has a Box action space.
    q_measured, qd_measured : ndarray (T, n) or None
        With a measurement model on the env (``info["q_true"]`` present): the readings the
        policy observed at ``t`` (``q``/``qd`` above are then the true state, from ``info``).
    qd_estimate : ndarray (T, n) or None
        The velocity the law used for ``tau[k]`` (:attr:`controllers.base.Controller.velocity_estimate`,
        at the start of the interval, compare with ``qd_start``); for any other policy the
        observed ``qd``.  Recorded when the env has a measurement model or the controller
        estimates its velocity; None otherwise (the law used the exact ``qd``).
    """

    t: np.ndarray
    q: np.ndarray
    qd: np.ndarray
    q_d: np.ndarray
    qd_d: np.ndarray
    tau: np.ndarray
    applied_torque: np.ndarray | None
    fault_torque: np.ndarray | None
    friction_torque: np.ndarray | None
    disturbance_torque: np.ndarray | None
    fault_profile: np.ndarray
    fault_active: np.ndarray
    signals: dict[str, np.ndarray]
    q_initial: np.ndarray
    qd_initial: np.ndarray
    reward: np.ndarray
    diverged: bool
    steps: int
    control_dt: float
    wall_s: float
    policy_name: str
    env_id: str
    env_kwargs: dict[str, Any] = field(default_factory=dict)
    seed: int | None = None
    action_limits: np.ndarray | None = None
    q_measured: np.ndarray | None = None
    qd_measured: np.ndarray | None = None
    qd_estimate: np.ndarray | None = None

    @property
    def e(self) -> np.ndarray:
        """Tracking error ``q - q_d`` (T, n), rad."""
        return self.q - self.q_d

    @property
    def n(self) -> int:
        """Number of joints."""
        return self.q.shape[1]

    @property
    def q_start(self) -> np.ndarray:
        """Joint positions at the *start* of each interval (T, n): ``[q_initial, q[:-1]]``."""
        return np.vstack([self.q_initial[None, :], self.q[:-1]])

    @property
    def qd_start(self) -> np.ndarray:
        """Joint velocities at the start of each interval (T, n)."""
        return np.vstack([self.qd_initial[None, :], self.qd[:-1]])

    @property
    def diverged_at_s(self) -> float | None:
        """Time of the last recorded step if the episode diverged, else None."""
        return float(self.t[-1]) if self.diverged and self.steps else None

    # ------------------------------------------------------------ keep and reuse

    def save(self, path: str | Any) -> Any:
        """Write the result to ``path`` (``.npz``, compressed, written atomically) and return it.

        Every array is stored as it is (dtype, shape, bits), the signals as ``signals/NAME``,
        the scalars and ``env_kwargs`` as one JSON string (``__meta__``); nothing is
        pickled, so :meth:`load` reads it with ``allow_pickle=False``.  ``load(save(p))``
        equals the result bit for bit.
        """
        from pathlib import Path

        from .io import atomic_path

        path = Path(path)
        arrays: dict[str, np.ndarray] = {}
        meta: dict[str, Any] = {"format": _NPZ_FORMAT, "none": []}
        for f in fields(self):
            value = getattr(self, f.name)
            if f.name == "signals":
                for key, arr in value.items():
                    arrays[f"signals/{key}"] = np.asarray(arr)
            elif f.name in _ARRAY_FIELDS or f.name in _CONSTANT_ARRAY_FIELDS:
                if value is None:
                    meta["none"].append(f.name)
                else:
                    arrays[f.name] = np.asarray(value)
            else:
                meta[f.name] = value
        arrays["__meta__"] = np.array(json.dumps(meta))
        with atomic_path(path) as tmp, open(tmp, "wb") as fh:
            np.savez_compressed(fh, **arrays)
        return path

    @classmethod
    def load(cls, path: str | Any) -> EpisodeResult:
        """Read a result written by :meth:`save` (ValueError if the file is not one)."""
        with np.load(path, allow_pickle=False) as data:
            if "__meta__" not in data.files:
                raise ValueError(f"{path} is not an EpisodeResult file (no __meta__ entry); write one with EpisodeResult.save")
            meta = json.loads(str(data["__meta__"]))
            if meta.get("format") != _NPZ_FORMAT:
                raise ValueError(f"{path}: EpisodeResult format {meta.get('format')!r}, this version reads {_NPZ_FORMAT}")
            kwargs: dict[str, Any] = {name: None for name in meta.pop("none")}
            meta.pop("format")
            signals = {}
            for key in data.files:
                if key.startswith("signals/"):
                    signals[key[len("signals/"):]] = data[key]
                elif key != "__meta__":
                    kwargs[key] = data[key]
        return cls(**kwargs, signals=signals, **meta)

    def to_dataframe(self):
        """One row per control interval, indexed by ``t`` (s): ``q_1..q_n``, ``qd_j``, ``q_d_j``,
        ``qd_d_j``, ``e_j`` (rad, rad/s), the torques ``tau_j``, ``applied_torque_j``, ...
        (N m), ``fault_profile_j``, ``fault_active_j``, ``reward`` and each signal
        ``NAME_j``; joints are 1-based.  Needs pandas (``pip install "puma560-ftc[data]"``)."""
        try:
            import pandas as pd
        except ImportError as exc:
            raise ImportError('EpisodeResult.to_dataframe needs pandas: pip install "puma560-ftc[data]" '
                              "(or pip install pandas)") from exc
        columns: dict[str, np.ndarray] = {}
        per_joint = [(name, getattr(self, name)) for name in _ARRAY_FIELDS
                     if name not in ("t", "reward", "q_initial", "qd_initial")]
        per_joint.insert(4, ("e", self.e))
        per_joint += list(self.signals.items())
        for name, arr in per_joint:
            if arr is None:
                continue
            for j in range(arr.shape[1]):
                columns[f"{name}_{j + 1}"] = arr[:, j]
        columns["reward"] = self.reward
        return pd.DataFrame(columns, index=pd.Index(self.t, name="t"))

    def plot(self, path: str | Any | None = None, *, signals: bool = True):
        """The figure panels of one run, against time (s): joint positions q and the
        reference q_d (rad), the tracking error e (rad), the commanded torque (N m), and, when
        the policy recorded them and ``signals``, one panel per internal signal.  The
        intervals with an active fault are shaded.  Returns the matplotlib ``Figure``
        (drawn without pyplot); with ``path`` it is also saved there atomically."""
        from matplotlib.figure import Figure

        names = [k for k in self.signals] if signals else []
        panels = [("q", "position (rad)"), ("e", "tracking error (rad)"), ("tau", "commanded torque (N m)")]
        panels += [(f"signals/{k}", k) for k in names]
        fig = Figure(figsize=(9, 2.2 * len(panels) + 0.6), layout="constrained")
        axes = fig.subplots(len(panels), 1, sharex=True, squeeze=False)[:, 0]
        colors = [f"C{j}" for j in range(self.n)]
        active = np.any(self.fault_active, axis=1) if self.steps else np.zeros(0, bool)
        for ax, (key, label) in zip(axes, panels):
            data = self.signals[key[8:]] if key.startswith("signals/") else getattr(self, key)
            for j in range(data.shape[1]):
                ax.plot(self.t, data[:, j], color=colors[j], lw=1.0, label=f"joint {j + 1}")
                if key == "q":
                    ax.plot(self.t, self.q_d[:, j], color=colors[j], lw=1.0, ls="--", label=f"q_d joint {j + 1}")
            if active.any():
                ax.fill_between(self.t, 0, 1, where=active, transform=ax.get_xaxis_transform(), color="0.85",
                                zorder=0, label="fault active" if key == "q" else None)
            ax.set_ylabel(label)
            ax.grid(True, lw=0.3)
        axes[0].legend(fontsize=7, ncol=2 * self.n + 1, loc="upper right")
        axes[-1].set_xlabel("t (s)")
        title = f"{self.policy_name} on {self.env_id}, seed {self.seed}"
        fig.suptitle(title + (f" (diverged at {self.diverged_at_s:.3f} s)" if self.diverged else ""), fontsize=10)
        if path is not None:
            from pathlib import Path

            from .io import atomic_path

            path = Path(path)
            with atomic_path(path) as tmp:
                fig.savefig(tmp, dpi=110)
        return fig


#: Array fields of EpisodeResult (the others are scalars, the signals dict and env_kwargs).
_ARRAY_FIELDS = ("t", "q", "qd", "q_d", "qd_d", "tau", "applied_torque", "fault_torque", "friction_torque",
                 "disturbance_torque", "fault_profile", "fault_active", "q_initial", "qd_initial", "reward",
                 "q_measured", "qd_measured", "qd_estimate")
#: Array fields that are not per-step trajectories (kept by save/load, not in to_dataframe).
_CONSTANT_ARRAY_FIELDS = ("action_limits",)
#: Version of the file layout written by EpisodeResult.save.
_NPZ_FORMAT = 1


def _check_env_kwargs(env_kwargs: Any) -> dict[str, Any]:
    if env_kwargs is None:
        return {}
    if not isinstance(env_kwargs, dict):
        raise ValueError(f"env_kwargs must be a dict of Puma560Env arguments, found {type(env_kwargs).__name__}")
    return dict(env_kwargs)


def make_env(env_id: str, env_kwargs: dict[str, Any] | None = None, *, duration: float | None = None):
    """``gym.make(env_id, **env_kwargs)`` with clear errors.

    Unknown ids give a ValueError listing the registered Puma560 ids; unknown or invalid
    keyword arguments give a ValueError naming the field (the env's own messages).
    """
    import gymnasium as gym

    from puma560 import envs

    kwargs = _check_env_kwargs(env_kwargs)
    if duration is not None:
        if "duration" in kwargs and kwargs["duration"] != duration:
            raise ValueError(
                f"duration is given twice, {duration!r} and env_kwargs duration {kwargs['duration']!r} "
                "(puma560 run: --duration and --env-kwargs); give it once"
            )
        kwargs["duration"] = duration
    if not isinstance(env_id, str) or env_id not in gym.registry:
        ids = sorted(envs.ENV_IDS)
        raise ValueError(f"Unknown env id {env_id!r}. Available: {ids} (or any registered gymnasium id)")
    try:
        return gym.make(env_id, **kwargs)
    except TypeError as exc:  # unexpected keyword
        import inspect

        allowed = sorted(inspect.signature(envs.Puma560Env.__init__).parameters.keys() - {"self"})
        raise ValueError(f"Invalid env kwargs for {env_id!r}: {exc}. Allowed fields: {allowed}") from None


def _is_controller(policy: Any) -> bool:
    try:
        from puma560.controllers.base import Controller
    except ImportError:  # pragma: no cover - controllers is part of this package
        return False
    return isinstance(policy, Controller) and isinstance(getattr(policy, "_signals", None), dict)


def _attr(env: Any, name: str, default: Any = None) -> Any:
    unwrapped = getattr(env, "unwrapped", env)
    return getattr(unwrapped, name, default)


def evaluate(
    policy: Any,
    env: Any,
    *,
    seed: int | None = 0,
    duration: float | None = None,
    record: bool | None = None,
    progress: bool = False,
    policy_name: str | None = None,
    env_kwargs: dict[str, Any] | None = None,
) -> EpisodeResult | list[EpisodeResult]:
    """Run one deterministic episode and return its trajectories.

    Parameters
    ----------
    policy : object with ``predict(obs, state=None, episode_start=None, deterministic=True)``
        SB3 ``PolicyPredictor``; an unbatched observation ``(5 n,)`` is passed and an
        action ``(n,)`` (or ``(1, n)``) is expected.  ``episode_start=np.array([True])``
        on the first step resets a controller's (or a recurrent policy's) state.
    env : gymnasium.Env, str or list of gymnasium.Env
        An env instance (stepped through its wrappers) or a registered id, made with
        ``env_kwargs`` (and ``duration``) by :func:`make_env` and closed afterwards.  A list
        of envs is a batch: one episode on each with the one batched policy
        (:func:`evaluate_batch`, ``record=False``), and a list of results is returned.
    seed : int, None or list
        Passed to ``env.reset(seed=seed)``.  Same seed, same trajectory, bit for bit.  With
        a batch, one seed per env (or one for all).
    duration : float, optional
        Episode length in s.  With an id it is the env's ``duration``; with an instance
        the loop stops after ``round(duration / control_dt)`` steps (or earlier if the
        env ends the episode).
    record : bool, optional
        True (the default for one env): record every array and the policy's signals.  False
        (the only choice, and the default, for a batch): only what the metrics need
        (``t, q, qd, q_d, qd_d, tau, fault_profile, fault_active``).
    progress : bool or dict
        Show a tqdm bar (updated every 500 steps); a dict gives extra tqdm arguments
        (e.g. ``{"position": 1}`` for one bar per worker process).
    policy_name : str, optional
        Name stored in the result (default: the policy's ``name`` attribute or class name).
    env_kwargs : dict, optional
        Only with an env id.

    Returns
    -------
    EpisodeResult, or a list of them for a batch
    """
    if isinstance(env, (list, tuple)):
        if record:  # None: the batch default
            raise ValueError("evaluate: a batch of envs records only what the metrics need: pass record=False "
                             "(or evaluate each env alone)")
        if duration is not None or env_kwargs or progress:
            raise ValueError("evaluate: duration, env_kwargs and progress are for one env; a batch runs each env "
                             "to its own end")
        seeds = list(seed) if isinstance(seed, (list, tuple)) else [seed] * len(env)
        return evaluate_batch(policy, list(env), seeds=seeds, policy_name=policy_name)
    record = True if record is None else bool(record)
    own_env = isinstance(env, str)
    env_id = env if own_env else getattr(getattr(env, "spec", None), "id", None) or type(getattr(env, "unwrapped", env)).__name__
    if own_env:
        kwargs = _check_env_kwargs(env_kwargs)
        env = make_env(env_id, kwargs, duration=duration)
        if duration is not None:
            kwargs["duration"] = duration
    else:
        if env_kwargs:
            raise ValueError("env_kwargs is only allowed when env is an id string (the instance is already built)")
        kwargs = dict(getattr(getattr(env, "spec", None), "kwargs", None) or {})
    if policy_name is None:
        policy_name = getattr(policy, "name", None) or type(policy).__name__
    if not callable(getattr(policy, "predict", None)):
        raise ValueError(f"policy must have a predict(observation, state, episode_start, deterministic) method, found {type(policy).__name__}")
    try:
        return _run(policy, env, seed=seed, duration=duration, record=record, progress=progress,
                    policy_name=str(policy_name), env_id=str(env_id), env_kwargs=kwargs)
    finally:
        if own_env:
            env.close()


def _run(policy, env, *, seed, duration, record, progress, policy_name, env_id, env_kwargs) -> EpisodeResult:
    dt = float(_attr(env, "control_dt", None) or getattr(env, "dt", None) or 0.0)
    if dt <= 0:
        raise ValueError(f"Cannot read the control period of {env_id}: it has no control_dt attribute")
    max_steps = _attr(env, "max_steps", None)
    if duration is not None:
        if not (isinstance(duration, (int, float)) and not isinstance(duration, bool) and np.isfinite(duration) and duration > 0):
            raise ValueError(f"duration must be a positive number of seconds, found {duration!r}")
        T = int(round(duration / dt))
        if max_steps is not None:
            T = min(T, int(max_steps))
    elif max_steps is not None:
        T = int(max_steps)
    else:
        spec_steps = getattr(getattr(env, "spec", None), "max_episode_steps", None)
        if spec_steps is None:
            raise ValueError(f"{env_id} has no max_steps or max_episode_steps: pass duration=")
        T = int(spec_steps)
    T = max(T, 1)

    start = time.perf_counter()
    obs, info = env.reset(seed=seed)
    obs = np.asarray(obs, dtype=np.float64)
    if obs.ndim != 1 or obs.shape[0] % 5:
        raise ValueError(f"Observation must be (5 n,) = [q, qd, q_d, qd_d, qdd_d], found shape {obs.shape}")
    n = obs.shape[0] // 5
    q_initial, qd_initial = obs[:n].copy(), obs[n : 2 * n].copy()
    # A measurement model: the observation holds readings, the true state is in info.
    measured = "q_true" in info
    if measured:
        q_initial, qd_initial = np.array(info["q_true"], dtype=np.float64), np.array(info["qd_true"], dtype=np.float64)
    estimating = _is_controller(policy) and getattr(policy, "velocity", "measured") != "measured"
    track_velocity = measured or estimating

    def arr():
        return np.empty((T, n))

    t = np.empty(T)
    reward = np.empty(T)
    Q, QD, QR, QDR, TAU = arr(), arr(), arr(), arr(), arr()
    PROF = arr()
    if record:
        APP, FLT, FRI, DIS = arr(), arr(), arr(), arr()
    if measured:
        QM, QDM = arr(), arr()
    if track_velocity:
        VEL = arr()
    signals: dict[str, np.ndarray] = {}
    has_signals = record and isinstance(getattr(policy, "signals", None), dict)
    # controllers.Controller.signals copies every array; read the dict it copies from
    # instead (we copy into the preallocated rows anyway).
    raw_signals = has_signals and _is_controller(policy)

    bar = None
    if progress:
        from tqdm import tqdm

        opts = {"desc": f"{policy_name} | {env_id}", "unit": "step", "unit_scale": True, "leave": False, "mininterval": 0.5}
        if isinstance(progress, dict):
            opts.update(progress)
        bar = tqdm(total=T, **opts)

    state = None
    episode_start = np.ones(1, dtype=bool)
    not_start = np.zeros(1, dtype=bool)
    predict = policy.predict
    step = env.step
    diverged = False
    k = 0
    s1, s2, s3, s4 = slice(0, n), slice(n, 2 * n), slice(2 * n, 3 * n), slice(3 * n, 4 * n)
    while k < T:
        action, state = predict(obs, state=state, episode_start=episode_start, deterministic=True)
        episode_start = not_start
        if has_signals:
            sig = policy._signals if raw_signals else policy.signals
            if k == 0:
                signals = {key: np.empty((T, n)) for key, v in sig.items() if np.size(v) == n}
            for key, buf in signals.items():
                buf[k] = np.reshape(sig[key], n)
        if track_velocity:
            VEL[k] = policy._velocity_used[0] if _is_controller(policy) else obs[s2]
        action = np.asarray(action, dtype=np.float64)
        if action.shape != (n,):
            action = action.reshape(n)
        obs, r, terminated, truncated, info = step(action)
        t[k] = info["t"]
        reward[k] = r
        if measured:
            Q[k] = info["q_true"]
            QD[k] = info["qd_true"]
            QM[k] = obs[s1]
            QDM[k] = obs[s2]
        else:
            Q[k] = obs[s1]
            QD[k] = obs[s2]
        QR[k] = obs[s3]
        QDR[k] = obs[s4]
        TAU[k] = info["commanded_torque"]
        PROF[k] = info["fault_profile"]
        if record:
            APP[k] = info["applied_torque"]
            FLT[k] = info["fault_torque"]
            FRI[k] = info["friction_torque"]
            DIS[k] = info["disturbance_torque"]
        k += 1
        if bar is not None and k % 500 == 0:
            bar.update(500)
        if terminated or truncated:
            diverged = bool(info.get("diverged", False))
            break
    wall_s = time.perf_counter() - start
    high = getattr(getattr(env, "action_space", None), "high", None)
    action_limits = np.asarray(high, dtype=np.float64).reshape(-1).copy() if high is not None and np.size(high) == n else None
    if bar is not None:
        bar.update(k - bar.n)
        bar.close()
    sl = slice(0, k)
    return EpisodeResult(
        t=t[sl],
        q=Q[sl],
        qd=QD[sl],
        q_d=QR[sl],
        qd_d=QDR[sl],
        tau=TAU[sl],
        applied_torque=APP[sl] if record else None,
        fault_torque=FLT[sl] if record else None,
        friction_torque=FRI[sl] if record else None,
        disturbance_torque=DIS[sl] if record else None,
        fault_profile=PROF[sl],
        fault_active=PROF[sl] > 0.0,
        signals={key: v[sl] for key, v in signals.items()},
        q_initial=q_initial,
        qd_initial=qd_initial,
        reward=reward[sl],
        diverged=diverged,
        steps=k,
        control_dt=dt,
        wall_s=wall_s,
        policy_name=policy_name,
        env_id=env_id,
        env_kwargs=json.loads(json.dumps(env_kwargs, default=str)),
        seed=seed,
        action_limits=action_limits,
        q_measured=QM[sl] if measured else None,
        qd_measured=QDM[sl] if measured else None,
        qd_estimate=VEL[sl] if track_velocity else None,
    )


def evaluate_batch(policy: Any, envs: list[Any], *, seeds: list[int | None], policy_name: str | None = None) -> list[EpisodeResult]:
    """Run one deterministic episode on each of ``envs`` with ONE batched policy: the loop of
    :func:`evaluate` (``record=False``), with the policy called once per step on the stacked
    observations ``(B, 5 n)`` (SB3's batched ``predict``; a controller keeps per-env state, see
    :mod:`controllers.base`).  Used by ``puma560 tune`` and ``puma560 validate``, whose cost is
    dominated by many short episodes: a numpy law's call costs about the same for 1 and for 16
    rows, so batching the scenarios of a candidate divides its share of the step time by B.

    Each env stops at its own end (truncation or divergence); a finished env's row keeps being
    fed its last observation, and its actions are ignored.  The results equal those of
    :func:`evaluate` ``(record=False)`` on each env (``tests/benchmarks/test_evaluate.py``
    checks it bit for bit).  Envs with a measurement model (``info["q_true"]``) are refused:
    use :func:`evaluate`.
    """
    envs = list(envs)
    seeds = list(seeds)
    if not envs or len(seeds) != len(envs):
        raise ValueError(f"evaluate_batch needs a non-empty list of envs and one seed per env, found {len(envs)} envs "
                         f"and {len(seeds)} seeds")
    if not callable(getattr(policy, "predict", None)):
        raise ValueError(f"policy must have a predict(observation, state, episode_start, deterministic) method, found {type(policy).__name__}")
    if policy_name is None:
        policy_name = getattr(policy, "name", None) or type(policy).__name__
    B = len(envs)
    starts = [time.perf_counter()] * B
    obs0 = []
    T = []
    for env, seed in zip(envs, seeds):
        o, info = env.reset(seed=seed)
        if "q_true" in info:
            raise ValueError("evaluate_batch does not support envs with a measurement model; use evaluate()")
        obs0.append(np.asarray(o, dtype=np.float64))
        max_steps = _attr(env, "max_steps", None)
        if max_steps is None:
            raise ValueError("evaluate_batch needs envs with max_steps (Puma560Env)")
        T.append(max(int(max_steps), 1))
    n = obs0[0].shape[0] // 5
    if any(o.shape != (5 * n,) for o in obs0):
        raise ValueError("evaluate_batch: every env must have the same observation layout (5 n,)")
    obs = np.stack(obs0)
    bufs = [{key: np.empty((T[i], n)) for key in ("q", "qd", "q_d", "qd_d", "tau", "prof")} for i in range(B)]
    times = [np.empty(T[i]) for i in range(B)]
    rewards = [np.empty(T[i]) for i in range(B)]
    steps = [0] * B
    diverged = [False] * B
    walls = [0.0] * B
    active = list(range(B))
    state = None
    episode_start = np.ones(B, dtype=bool)
    not_start = np.zeros(B, dtype=bool)
    predict = policy.predict
    s1, s2, s3, s4 = slice(0, n), slice(n, 2 * n), slice(2 * n, 3 * n), slice(3 * n, 4 * n)
    while active:
        actions, state = predict(obs, state=state, episode_start=episode_start, deterministic=True)
        episode_start = not_start
        actions = np.asarray(actions, dtype=np.float64).reshape(B, n)
        still = []
        for i in active:
            o, r, terminated, truncated, info = envs[i].step(actions[i])
            k = steps[i]
            b = bufs[i]
            times[i][k] = info["t"]
            rewards[i][k] = r
            b["q"][k] = o[s1]
            b["qd"][k] = o[s2]
            b["q_d"][k] = o[s3]
            b["qd_d"][k] = o[s4]
            b["tau"][k] = info["commanded_torque"]
            b["prof"][k] = info["fault_profile"]
            obs[i] = o
            steps[i] = k + 1
            if terminated or truncated or steps[i] >= T[i]:
                diverged[i] = bool(info.get("diverged", False))
                walls[i] = time.perf_counter() - starts[i]
            else:
                still.append(i)
        active = still
    out = []
    for i, env in enumerate(envs):
        k = steps[i]
        b = bufs[i]
        high = getattr(getattr(env, "action_space", None), "high", None)
        limits = np.asarray(high, dtype=np.float64).reshape(-1).copy() if high is not None and np.size(high) == n else None
        kwargs = dict(getattr(getattr(env, "spec", None), "kwargs", None) or {})
        env_id = getattr(getattr(env, "spec", None), "id", None) or type(getattr(env, "unwrapped", env)).__name__
        out.append(EpisodeResult(
            t=times[i][:k], q=b["q"][:k], qd=b["qd"][:k], q_d=b["q_d"][:k], qd_d=b["qd_d"][:k], tau=b["tau"][:k],
            applied_torque=None, fault_torque=None, friction_torque=None, disturbance_torque=None,
            fault_profile=b["prof"][:k], fault_active=b["prof"][:k] > 0.0, signals={},
            q_initial=obs0[i][s1].copy(), qd_initial=obs0[i][s2].copy(), reward=rewards[i][:k], diverged=diverged[i],
            steps=k, control_dt=float(_attr(env, "control_dt")), wall_s=walls[i], policy_name=str(policy_name),
            env_id=str(env_id), env_kwargs=json.loads(json.dumps(kwargs, default=str)), seed=seeds[i],
            action_limits=limits))
    return out
