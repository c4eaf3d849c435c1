"""Training wrappers for the RL baselines: a slower RL control period over the 1 kHz plant.

Design
------
* **Control period.**  The plant, the friction/disturbance/fault effects and the
  optional base controller all run at the env's ``control_dt`` (1 ms).  The RL
  network acts every ``hold_steps`` env steps (``control_period = hold_steps *
  control_dt``, 10 ms for the shipped policies): its output is held (zero-order
  hold) in between.  One RL step of :class:`RLControlWrapper` is ``hold_steps``
  env steps.
* **Residual.**  With ``residual_base="pid"`` (or any name of
  :func:`controllers.make_controller`), the base controller computes at *every*
  1 ms step and the torque sent to the plant is ``tau = tau_base + a * action_scale``
  with the held network action ``a`` in ``[-1, 1]^n``.  Without a base (pure
  policy) ``tau = a * action_scale``.
* **Observation for the network** (``float32``, every entry scaled to O(1) and
  clipped to +-``clip``; ``e = q - q_d``, ``z`` the leaky integral of ``e``):

  ============  ==========================  ====================================
  block         value                       scale
  ============  ==========================  ====================================
  e_fine        e / 0.01 rad                resolves the mrad errors of good tracking
  e_coarse      e / 0.1 rad                 large errors stay distinguishable
  ed            (qd - qd_d) / 0.1 rad/s
  z             z / 0.01 rad s              ``z' = e - z / integral_time`` (leaky, 1 s)
  q, qd         q / pi, qd / 2 rad/s
  q_d, qd_d     q_d / pi, qd_d / 2 rad/s
  qdd_d         qdd_d / 5 rad/s^2
  tau_base      tau_base / base_scale       residual only (N m; default 20, 50, 15)
  a_prev        held action, [-1, 1]        the action of the previous period
  ============  ==========================  ====================================

  The integral is updated at every 1 ms step (explicit Euler, including the
  current error), so the features see the whole period, not only its samples.
  No VecNormalize: the fixed scaling is part of the policy (saved in NAME.json),
  which keeps :func:`benchmarks.rl.policy.load_rl_policy` free of running statistics.
* **Reward** (per RL step, the mean over its ``hold_steps`` env steps)::

      r = -mean_j min(|e_j| / error_scale, error_clip) - action_penalty * mean_j a_j^2
          - action_rate_penalty * mean_j (a_j - a_prev_j)^2

  On divergence (``info["diverged"]``) the episode terminates with an extra
  ``-error_clip / (1 - gamma)``, the value of the worst reward held forever, so that
  ending an episode is never better than tracking badly.

:class:`ControlCore` holds all of this for a batch of envs; the training wrapper
and the evaluation policy (:mod:`benchmarks.rl.policy`) both use it, so the
network sees the same features in training and evaluation, bit for bit.

Training episodes are fault-randomised with :class:`envs.RandomScenarioWrapper`
and :class:`envs.ScenarioSampler` (re-exported here): type, joint, magnitude,
onset inside the episode, abrupt or incipient, plus random disturbances.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from puma560.envs import RandomScenarioWrapper, ScenarioSampler

__all__ = [
    "ControlCore",
    "RLControlWrapper",
    "RandomScenarioWrapper",
    "ScenarioSampler",
    "make_training_env",
    "CORE_DEFAULTS",
]

#: Defaults of :class:`ControlCore` (all stored in NAME.json).
CORE_DEFAULTS: dict[str, Any] = {
    "hold_steps": 10,
    "residual_base": None,
    "base_params": "paper",
    "action_scale": [100.0, 300.0, 100.0],
    "base_scale": [20.0, 50.0, 15.0],
    "integral_time": 1.0,
    "clip": 5.0,
}

_E_FINE, _E_COARSE, _ED, _Z = 0.01, 0.1, 0.1, 0.01
_QD, _QDD = 2.0, 5.0


def _per_joint(value: Any, n: int, name: str) -> np.ndarray:
    arr = np.asarray(value, dtype=np.float64)
    if arr.ndim == 0:
        arr = np.full(n, float(arr))
    if arr.shape != (n,) or not np.all(np.isfinite(arr)) or not np.all(arr > 0):
        raise ValueError(f"{name} must be a positive number or {n} positive numbers (N*m), got {value!r}")
    return arr


class ControlCore:
    """Features, hold and torque of an RL policy over a 1 kHz plant, for ``batch`` envs.

    Parameters
    ----------
    active_joints : int
        ``n`` (3 or 6).
    control_dt : float
        The env's control period, s (1e-3).
    hold_steps : int
        Env steps per RL action (the RL control period is ``hold_steps * control_dt``).
    residual_base : str or None
        Base controller name (:func:`controllers.make_controller`), or None for a pure policy.
    base_params : "paper", "tuned" or dict
        The base controller's parameters.
    action_scale : float or (n,) array
        N m per unit action: the torque range (pure) or the residual bound (residual).
    base_scale : float or (n,) array
        N m: scaling of the base torque in the features.
    integral_time : float
        Leak time constant of the error integral ``z``, s.
    clip : float
        Every feature is clipped to ``[-clip, clip]``.
    """

    def __init__(self, *, active_joints: int, control_dt: float, hold_steps: int = 10,
                 residual_base: str | None = None, base_params: Any = "paper",
                 action_scale: Any = (100.0, 300.0, 100.0), base_scale: Any = (20.0, 50.0, 15.0),
                 integral_time: float = 1.0, clip: float = 5.0):
        if isinstance(hold_steps, bool) or not isinstance(hold_steps, (int, np.integer)) or hold_steps < 1:
            raise ValueError(f"hold_steps must be an integer >= 1, got {hold_steps!r}")
        if not (isinstance(integral_time, (int, float)) and math.isfinite(integral_time) and integral_time > 0):
            raise ValueError(f"integral_time must be a positive number of seconds, got {integral_time!r}")
        if not (isinstance(clip, (int, float)) and math.isfinite(clip) and clip > 0):
            raise ValueError(f"clip must be a positive number, got {clip!r}")
        self.n = n = int(active_joints)
        self.dt = float(control_dt)
        self.hold_steps = int(hold_steps)
        self.control_period = self.hold_steps * self.dt
        self.action_scale = _per_joint(action_scale, n, "action_scale")
        self.base_scale = _per_joint(base_scale, n, "base_scale")
        self.integral_time = float(integral_time)
        self.clip = float(clip)
        self.residual_base = residual_base
        self.base_params = base_params
        self.base = None
        if residual_base is not None:
            from puma560 import controllers

            if residual_base not in controllers.available():
                raise ValueError(f"residual_base must be one of {controllers.available()} or None, got {residual_base!r}")
            self.base = controllers.make_controller(residual_base, None, params=base_params,
                                                    active_joints=n, control_dt=self.dt)
        self.n_features = (11 if self.base is not None else 10) * n
        self._decay = 1.0 - self.dt / self.integral_time
        self.batch = 0

    # -- state ---------------------------------------------------------------------
    def allocate(self, batch: int) -> None:
        self.batch = batch
        self.z = np.zeros((batch, self.n))
        self.action = np.zeros((batch, self.n))
        self.counter = np.zeros(batch, dtype=np.int64)
        if self.base is not None:
            self.base.reset()

    def reset(self, mask: np.ndarray) -> None:
        self.z[mask] = 0.0
        self.action[mask] = 0.0
        self.counter[mask] = 0

    def config(self) -> dict[str, Any]:
        """The constructor arguments (JSON-able), as stored in NAME.json."""
        return {"hold_steps": self.hold_steps, "residual_base": self.residual_base, "base_params": self.base_params,
                "action_scale": self.action_scale.tolist(), "base_scale": self.base_scale.tolist(),
                "integral_time": self.integral_time, "clip": self.clip}

    # -- one 1 ms step ------------------------------------------------------------
    def observe(self, obs: np.ndarray, episode_start: np.ndarray | None = None) -> np.ndarray:
        """Take the raw env observations ``(batch, 5n)``: reset where ``episode_start``,
        advance the error integral and the base controller; return the base torque ``(batch, n)``."""
        batch = obs.shape[0]
        if batch != self.batch:
            self.allocate(batch)
            episode_start = np.ones(batch, dtype=bool)
        elif episode_start is not None and episode_start.any():
            self.reset(episode_start)
        n = self.n
        e = obs[:, :n] - obs[:, 2 * n : 3 * n]
        self.z *= self._decay
        self.z += self.dt * e
        if self.base is None:
            return np.zeros((batch, n))
        tau, _ = self.base.predict(obs, episode_start=episode_start)
        return tau

    def features(self, obs: np.ndarray, base_torque: np.ndarray) -> np.ndarray:
        """The network's observation ``(batch, n_features)``, float32 (see the module docstring)."""
        n = self.n
        q, qd, q_d, qd_d, qdd_d = (obs[:, i * n : (i + 1) * n] for i in range(5))
        e = q - q_d
        blocks = [e / _E_FINE, e / _E_COARSE, (qd - qd_d) / _ED, self.z / _Z, q / math.pi, qd / _QD,
                  q_d / math.pi, qd_d / _QD, qdd_d / _QDD]
        if self.base is not None:
            blocks.append(base_torque / self.base_scale)
        blocks.append(self.action)
        out = np.concatenate(blocks, axis=1)
        np.clip(out, -self.clip, self.clip, out=out)
        return out.astype(np.float32)

    def torque(self, base_torque: np.ndarray) -> np.ndarray:
        """The torque of this 1 ms step: ``base + a * action_scale`` (pure: ``a * action_scale``)."""
        return base_torque + self.action * self.action_scale


class RLControlWrapper(gym.Wrapper, gym.utils.RecordConstructorArgs):
    """One RL step = ``hold_steps`` env steps with the network's action held (see the module docstring).

    Observation: ``Box(-clip, clip, (n_features,), float32)``; action: ``Box(-1, 1, (n,), float32)``.

    Parameters
    ----------
    env : gym.Env
        A Puma560 env (possibly wrapped, e.g. by :class:`envs.RandomScenarioWrapper`).
    error_scale : float
        rad; the reward's error unit.
    error_clip : float
        The per-joint error term is clipped at this many ``error_scale``.
    action_penalty : float
        Weight of ``mean(a^2)`` in the reward.
    action_rate_penalty : float
        Weight of ``mean((a - a_prev)^2)`` (the change of the held action): discourages
        bang-bang torques.
    gamma : float
        Discount used for the divergence penalty ``-error_clip / (1 - gamma)``.
    **core
        :class:`ControlCore` arguments (``hold_steps``, ``residual_base``, ...).

    Example:
        >>> import gymnasium as gym; from puma560 import envs
        >>> env = RLControlWrapper(gym.make("Puma560-v0", duration=0.1), residual_base="pid")
        >>> obs, info = env.reset(seed=0)
        >>> obs.shape, env.action_space.shape
        ((33,), (3,))
        >>> obs, r, term, trunc, info = env.step(env.action_space.sample() * 0)
        >>> round(info["t"], 3)
        0.01
    """

    def __init__(self, env: gym.Env, *, error_scale: float = 0.01, error_clip: float = 10.0,
                 action_penalty: float = 0.0, action_rate_penalty: float = 0.0, gamma: float = 0.98,
                 **core: Any):
        gym.utils.RecordConstructorArgs.__init__(self, error_scale=error_scale, error_clip=error_clip,
                                                 action_penalty=action_penalty,
                                                 action_rate_penalty=action_rate_penalty, gamma=gamma, **core)
        gym.Wrapper.__init__(self, env)
        for name, value in (("error_scale", error_scale), ("error_clip", error_clip)):
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
                raise ValueError(f"{name} must be a positive number, got {value!r}")
        for name, value in (("action_penalty", action_penalty), ("action_rate_penalty", action_rate_penalty)):
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value >= 0):
                raise ValueError(f"{name} must be a non-negative number, got {value!r}")
        if not (isinstance(gamma, (int, float)) and 0 <= gamma < 1):
            raise ValueError(f"gamma must be in [0, 1), got {gamma!r}")
        unknown = sorted(set(core) - set(CORE_DEFAULTS))
        if unknown:
            raise ValueError(f"RLControlWrapper: unknown argument(s) {unknown}; allowed: {sorted(CORE_DEFAULTS)}")
        base = env.unwrapped
        self.core = ControlCore(active_joints=base.active_joints, control_dt=base.control_dt, **core)
        self.error_scale = float(error_scale)
        self.error_clip = float(error_clip)
        self.action_penalty = float(action_penalty)
        self.action_rate_penalty = float(action_rate_penalty)
        self.divergence_penalty = -self.error_clip / (1.0 - gamma)
        n = self.core.n
        c = self.core.clip
        self.observation_space = spaces.Box(-c, c, shape=(self.core.n_features,), dtype=np.float32)
        self.action_space = spaces.Box(-1.0, 1.0, shape=(n,), dtype=np.float32)
        self._obs: np.ndarray | None = None
        self._base_tau: np.ndarray | None = None

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        obs, info = self.env.reset(seed=seed, options=options)
        core = self.core
        obs2 = obs[None, :]
        self._base_tau = core.observe(obs2, np.ones(1, dtype=bool))
        self._obs = obs
        return core.features(obs2, self._base_tau)[0], info

    def step(self, action):
        if self._obs is None:
            raise gym.error.ResetNeeded("call reset() before step()")
        a = np.asarray(action, dtype=np.float64).reshape(1, -1)
        if a.shape[1] != self.core.n or not np.all(np.isfinite(a)):
            raise ValueError(f"action must be {self.core.n} finite numbers in [-1, 1], got {action!r}")
        core = self.core
        a = np.clip(a, -1.0, 1.0)
        rate_cost = float(np.mean((a - core.action) ** 2))
        core.action[:] = a
        cost = 0.0
        k = 0
        terminated = truncated = False
        info: dict[str, Any] = {}
        obs = self._obs
        scale, eclip = self.error_scale, self.error_clip
        for k in range(1, core.hold_steps + 1):
            tau = core.torque(self._base_tau)[0]
            obs, _, terminated, truncated, info = self.env.step(tau)
            cost += float(np.minimum(np.abs(info["tracking_error"]) / scale, eclip).mean())
            self._base_tau = core.observe(obs[None, :])
            if terminated or truncated:
                break
        core.counter += k
        self._obs = obs
        reward = (-cost / k - self.action_penalty * float(np.mean(core.action**2))
                  - self.action_rate_penalty * rate_cost)
        if info.get("diverged", False):
            reward += self.divergence_penalty
        return core.features(obs[None, :], self._base_tau)[0], reward, terminated, truncated, info


def make_training_env(env_id: str, *, env_kwargs: Mapping[str, Any] | None = None,
                      scenario_distribution: Mapping[str, Any] | None = None,
                      wrapper_kwargs: Mapping[str, Any] | None = None) -> gym.Env:
    """The fault-randomised training env: ``gym.make(env_id)`` with its own faults and
    disturbances removed, a fresh :class:`envs.ScenarioSampler` draw at every reset
    (faults inside the episode, random disturbances, the paper's load with the
    sampler's ``paper_load_prob``), and :class:`RLControlWrapper` on top.
    """
    from puma560 import envs  # noqa: F401 - registers the ids

    kwargs = dict(env_kwargs or {})
    for key in ("faults", "disturbances"):
        if key in kwargs:
            raise ValueError(f"env_kwargs must not set {key!r}: training draws them from the scenario distribution")
    kwargs.update(faults=None, disturbances=None)
    env = gym.make(env_id, **kwargs)
    env = RandomScenarioWrapper(env, ScenarioSampler(scenario_distribution))
    return RLControlWrapper(env, **dict(wrapper_kwargs or {}))

