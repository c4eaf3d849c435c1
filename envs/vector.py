"""A native vector env: B PUMA 560 envs stepped together by one numeric core.

``gym.make_vec("Puma560Fault-v0", num_envs=B, vectorization_mode="vector_entry_point")``
(and the same for ``Puma560-v0``) returns a :class:`Puma560VectorEnv`.  Its B
simulations are the state rows of a ``mujoco.batch.Batch`` (MuJoCo 4: "results are
bit-identical to a loop over one MjData per simulation at any thread count"), stepped by
the numeric core of the single env (:class:`envs.core.StepCore`): one compiled call
evaluates the effect table of the B envs at each physics step, one computes the
observations, the reference (70), the reward terms and the bounds of the divergence test.

Each sub-env ``i`` is exactly the single env with the same arguments and seed:
``reset(seed=s)`` seeds sub-env ``i`` with ``s + i`` (Gymnasium's convention; a list gives
one seed each), and its trajectory is bit for bit that of ``gym.make(id, **kwargs)`` reset
with that seed and stepped with the same actions (``tests/envs/test_vector_env.py``).
"""

from __future__ import annotations

import copy
import math
from collections.abc import Sequence
from typing import Any

import gymnasium as gym
import mujoco
import mujoco.batch
import numba
import numpy as np
from gymnasium.utils import seeding
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from .core import BAD_STATE_WARNINGS, StepCore, divergence_cause, torque_array
from .effects import EffectTable
from .host import EffectHost
from .puma560_env import Puma560Env
from .reference import PaperReference, paper_reference

__all__ = ["Puma560VectorEnv"]

#: Keys of a step's info that a reset's info also has (the others are masked out for the
#: sub-envs that reset on a step, Gymnasium's ``_key`` masks).
_RESET_KEYS = ("t", "tracking_error", "fault_profile", "fault_active", "diverged")


@numba.njit(cache=True, nogil=True, error_model="numpy")
def _outcome(out, warnings, steps, max_steps, tracking_weight, torque_weight, resetting, reward, r_track, r_torque,
             diverged, truncated):
    """The end and reward of each sub-env's step from :func:`envs.core.finish_step`'s sums
    ``out`` (B, 3) and MuJoCo's bad-state warning counters ``warnings`` (B, 3): diverged
    where a bound was passed or MuJoCo reset the simulation (not for the sub-envs
    ``resetting`` this step); truncated at ``max_steps`` unless diverged; the reward terms
    of :class:`envs.Puma560Env`, ``-tracking_weight sum(e^2)`` and ``-torque_weight
    sum((u / tau_puma)^2)``, and their sum.  Returns the numbers of diverged and of ended
    (diverged or truncated) sub-envs."""
    count = 0
    ended = 0
    for b in range(out.shape[0]):
        bad = out[b, 2] == 0.0 or warnings[b, 0] != 0 or warnings[b, 1] != 0 or warnings[b, 2] != 0
        if resetting[b]:
            bad = False
        diverged[b] = bad
        end = steps[b] >= max_steps and not bad and not resetting[b]
        truncated[b] = end
        r_track[b] = -tracking_weight * out[b, 0]
        r_torque[b] = -torque_weight * out[b, 1]
        reward[b] = r_track[b] + r_torque[b]
        count += bad
        ended += bad or end
    return count, ended


class _SubEnv(EffectHost):
    """The per-episode Python state of one sub-env: its effects (own copies: their state
    rows and random sequences are its own) and its random generator."""

    def __init__(self, n: int, friction, disturbances, faults):
        self.np_random: np.random.Generator | None = None
        self._init_effects(n, friction=friction, disturbances=disturbances, faults=faults)

    def groups(self):
        return self._faults, [] if self._friction is None else [self._friction], self._disturbances


def _count(value: Any, name: str, lo: int) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < lo:
        raise ValueError(f"{name} must be an integer >= {lo}, got {value!r}")
    return int(value)


class Puma560VectorEnv(VectorEnv):
    r"""B :class:`envs.Puma560Env` in one: batched spaces, arrays in and out.

    ``Puma560VectorEnv(num_envs, nthread=1, **kwargs)``: ``kwargs`` are those of
    :class:`envs.Puma560Env` (validated by it), the same for every sub-env.  Not supported
    (``ValueError`` at construction, naming the argument): ``measurement`` models and
    sensor faults, payloads, user-defined effects (the Python path), a callable
    ``reference``, and rendering; the single env runs them.

    * ``observation_space``: ``Box(-inf, inf, (B, 5n))``, each row ``[q, qd, q_d, qd_d,
      qdd_d]``; ``action_space``: ``Box(-limit, limit, (B, n))`` (N m);
      ``single_observation_space`` / ``single_action_space`` are the single env's.
    * ``step(actions)`` -> ``obs`` (B, 5n), ``reward`` (B,), ``terminated`` (B,) (diverged),
      ``truncated`` (B,) (``duration`` reached), ``info``: the single env's keys as arrays
      with a leading B axis (``divergence_cause`` an object array of None or str), and
      Gymnasium's boolean ``_key`` masks.
    * Autoreset: ``metadata["autoreset_mode"]`` is ``NEXT_STEP``: the step after a sub-env's
      episode ended resets it (its action is ignored; reward 0, not terminated, not
      truncated, the reset's info keys).  The reset continues the sub-env's own generator,
      as ``env.reset()`` without a seed does.  ``reset(options={"reset_mask": mask})``
      resets the sub-envs where ``mask`` is True only.
    * Divergence (the single env's test): MuJoCo's bad-state warnings (its reset of an
      unstable simulation, read per simulation from the batch), a speed above
      ``divergence_velocity`` or a joint more than pi past its limit.  The sub-env is then
      terminated with ``info["diverged"]`` True and its last finite observation: never a
      NaN.
    * ``nthread``: the batch's threads (1: the calling thread only; 0: every CPU).  The
      result is bit-identical at any thread count (``mujoco.batch``).

    Example:
        >>> import gymnasium as gym, numpy as np; from puma560 import envs
        >>> venv = gym.make_vec("Puma560Fault-v0", num_envs=4, vectorization_mode="vector_entry_point",
        ...                     duration=0.01)
        >>> obs, info = venv.reset(seed=0)
        >>> obs.shape
        (4, 15)
        >>> obs, reward, terminated, truncated, info = venv.step(np.zeros((4, 3)))
        >>> reward.shape, info["applied_torque"].shape
        ((4,), (4, 3))
    """

    metadata = {"autoreset_mode": AutoresetMode.NEXT_STEP, "render_modes": []}
    _INFO_KEYS = ("t", "tracking_error", "commanded_torque", "applied_torque", "fault_torque", "friction_torque",
                  "disturbance_torque", "fault_profile", "fault_active", "action_clipped", "diverged",
                  "divergence_cause", "reward_tracking", "reward_torque")

    def __init__(self, num_envs: int = 1, *, nthread: int = 1, **kwargs: Any):
        B = _count(num_envs, "num_envs", 1)
        self.nthread = _count(nthread, "nthread", 0)
        if kwargs.get("render_mode") is not None:
            raise ValueError(f"render_mode: the vector env does not render; got {kwargs['render_mode']!r}, "
                             "allowed: None (render a single env, gym.make(..., render_mode=...))")
        template = Puma560Env(**kwargs)  # validates every argument
        self._check_supported(template)
        n = template.active_joints
        self.num_envs = B
        self.render_mode = None
        for name in ("active_joints", "control_dt", "physics_dt", "n_substeps", "duration", "max_steps",
                     "action_limits", "joint_limits", "init_qpos_noise", "init_qvel_noise", "tracking_weight",
                     "torque_weight", "divergence_velocity"):
            setattr(self, name, getattr(template, name))
        self.single_observation_space = template.observation_space
        self.single_action_space = template.action_space
        self.observation_space = batch_space(self.single_observation_space, B)
        self.action_space = batch_space(self.single_action_space, B)
        self.model = template.model
        self.reference = template.reference
        self._effect_specs = template.effect_specs()
        groups = (template._friction, template._disturbances, template._faults)
        self._subs = [_SubEnv(n, *copy.deepcopy(groups)) for _ in range(B)]

        # the plant: B simulations, the rows of a mujoco.batch.Batch
        batch = self._batch = mujoco.batch.Batch(self.model, nsim=B, nthread=self.nthread)
        self._qpos, self._qvel = batch.bind("qpos"), batch.bind("qvel")
        self._time = batch.bind("time")
        w0, w1 = min(BAD_STATE_WARNINGS), max(BAD_STATE_WARNINGS)
        assert BAD_STATE_WARNINGS == tuple(range(w0, w1 + 1))
        self._warning_counts = batch.warning[:, w0 : w1 + 1, 1]  # a live (B, 3) view of MuJoCo's counters
        core = self._core = StepCore(B, n, action_limits=template.action_limits, n_substeps=template.n_substeps,
                                     scale=template._scale, lo=template._lo, hi=template._hi_q,
                                     divergence_velocity=template.divergence_velocity)
        core.bind(self._qpos, self._qvel, batch.bind("qfrc_applied"), batch.step, t=self._time)
        core.omega[:] = template.reference.omega
        self._q_lo, self._q_hi = template._q_lo, template._q_hi
        self._time_tolerance = template._time_tolerance
        self._divergence_reward = template._divergence_reward
        self._steps = np.zeros(B, dtype=np.int64)
        self._last_obs = np.zeros((B, 5 * n))
        self._needs_reset = np.ones(B, dtype=bool)  # before the first reset: ResetNeeded
        self._autoreset = np.zeros(B, dtype=bool)
        self._any_autoreset = False
        self._any_needs_reset = True
        self._action = np.zeros((B, n))
        self._all = np.ones(B, dtype=bool)
        self._no_causes = np.full(B, None, dtype=object)
        self._mask_keys = [f"_{key}" for key in self._INFO_KEYS]
        template.close()

    @staticmethod
    def _check_supported(env: Puma560Env) -> None:
        """ValueError, naming the argument, for what only the single env runs."""
        if env.measurement is not None:
            raise ValueError("measurement: the vector env observes the exact state; allowed: None "
                             "(use the single env, gym.make(..., measurement=...), for a measurement model)")
        if env.sensor_faults:
            raise ValueError(f"faults: the vector env has no measurement model, so no sensor faults "
                             f"({[f.type for f in env.sensor_faults]}); allowed: the actuator fault types")
        if env._payloads:
            raise ValueError("disturbances: the vector env does not change the plant model: no 'payload'; "
                             "allowed: the torque disturbance types")
        if not isinstance(env.reference, PaperReference):
            raise ValueError(f"reference: the vector env computes (70) in its kernel; allowed: 'paper', "
                             f"'pi_t_over_5', 'literal'; got {env.reference!r}")
        for field, effects in (("faults", env._faults), ("disturbances", env._disturbances),
                               ("friction", [] if env._friction is None else [env._friction])):
            for e in effects:
                if e.kernel_code() is None:
                    raise ValueError(f"{field}: the vector env evaluates the built-in effect types in its "
                                     f"kernel; a {type(e).__name__} (type {e.type!r}) is user-defined or has a "
                                     "callable value (the Python path of the single env)")

    # ------------------------------------------------------------------ gym API

    def reset(self, *, seed: int | Sequence[int | None] | None = None, options: dict[str, Any] | None = None):
        """Reset every sub-env (or those of ``options["reset_mask"]``): sub-env ``i`` as
        ``Puma560Env.reset(seed=seeds[i])``, ``seeds = [seed + i]`` for an int ``seed``."""
        B = self.num_envs
        if seed is None:
            seeds: list[int | None] = [None] * B
        elif isinstance(seed, (int, np.integer)) and not isinstance(seed, bool):
            seeds = [int(seed) + i for i in range(B)]
        elif isinstance(seed, Sequence) and not isinstance(seed, str) and len(seed) == B:
            seeds = list(seed)
        else:
            raise ValueError(f"seed must be None, an int or a list of {B} seeds (int or None), got {seed!r}")
        mask = self._all
        if options and "reset_mask" in options:
            mask = np.asarray(options["reset_mask"])
            if mask.shape != (B,) or mask.dtype != np.bool_:
                raise ValueError(f"options['reset_mask'] must be a bool array of shape ({B},), got {options['reset_mask']!r}")
        ids = np.flatnonzero(mask)
        obs, info = self._reset_envs(ids, seeds)
        self._autoreset[ids] = False
        self._any_autoreset = bool(self._autoreset.any())
        return obs, info

    def step(self, actions):
        if self._any_needs_reset:
            raise gym.error.ResetNeeded(f"call reset() before step() (sub-envs {np.flatnonzero(self._needs_reset).tolist()})")
        B, n = self.num_envs, self.active_joints
        action = self._as_actions(actions)
        core = self._core
        resetting = self._autoreset
        any_reset = self._any_autoreset
        if any_reset:  # their action is ignored: they are reset after the physics
            action = action.copy()
            action[resetting] = 0.0
        if not core.advance(action):
            bad = np.flatnonzero(core.clipped < 0).tolist()
            raise ValueError(f"actions must be finite (N*m); not finite for sub-envs {bad}: {actions!r}")
        k = self._steps = self._steps + 1
        t = k * self.control_dt
        core.t_after[:] = t
        rows = np.empty((B, 12, n))
        reward, r_track, r_torque = np.empty(B), np.empty(B), np.empty(B)
        diverged, truncated = np.empty(B, dtype=bool), np.empty(B, dtype=bool)
        n_diverged, n_ended = _outcome(core.finish(rows), self._warning_counts, k, self.max_steps, self.tracking_weight,
                              self.torque_weight, resetting, reward, r_track, r_torque, diverged, truncated)
        causes = self._no_causes.copy()
        if n_diverged:
            ids = np.flatnonzero(diverged)
            drows, dout = core.diverged_rows(self._last_obs[ids], ids)
            rows[ids] = drows
            r_track[ids] = -self.tracking_weight * dout[:, 0]
            r_torque[ids] = -self.torque_weight * dout[:, 1]
            reward[ids] = self._divergence_reward
            for b in ids.tolist():
                causes[b] = self._divergence_cause(b, float(t[b]))
        obs = self._last_obs = rows[:, :5].reshape(B, 5 * n)  # a copy (rows[:, :5] is not contiguous)
        terminated = diverged
        info = {
            "t": t,
            "tracking_error": rows[:, 5],
            "commanded_torque": rows[:, 6],
            "applied_torque": rows[:, 7],
            "fault_torque": rows[:, 8],
            "friction_torque": rows[:, 9],
            "disturbance_torque": rows[:, 10],
            "fault_profile": rows[:, 11],
            "fault_active": rows[:, 11] > 0.0,
            "action_clipped": core.clipped.copy(),
            "diverged": diverged,
            "divergence_cause": causes,
            "reward_tracking": r_track,
            "reward_torque": r_torque,
        }
        if any_reset:
            ids = np.flatnonzero(resetting)
            robs, rinfo = self._reset_envs(ids, [None] * B)
            obs[ids] = robs[ids]
            reward[ids] = 0.0
            terminated = terminated.copy()
            truncated[ids] = False
            stepped = ~resetting
            for key in list(info):
                if key in _RESET_KEYS:
                    info[key][ids] = rinfo[key][ids]
                    info["_" + key] = self._all.copy()
                else:
                    info[key][ids] = None if key == "divergence_cause" else 0
                    info["_" + key] = stepped
        else:
            info.update(zip(self._mask_keys, [self._all.copy()] * len(self._mask_keys)))
        self._autoreset = terminated | truncated
        self._any_autoreset = n_ended > 0
        return obs, reward, terminated, truncated, info

    def close_extras(self, **kwargs: Any) -> None:
        self._batch = None

    # ------------------------------------------------------------------ helpers

    def _as_actions(self, actions) -> np.ndarray:
        shape = (self.num_envs, self.active_joints)
        if type(actions) is np.ndarray and actions.dtype == np.float64 and actions.shape == shape:
            return actions
        return torque_array(actions, shape, "actions", shape)

    def _reset_envs(self, ids: np.ndarray, seeds: list[int | None]):
        """Reset the sub-envs ``ids`` as ``Puma560Env.reset`` does (the same draws, in the same
        order, from each one's generator); returns the (B, ...) observation and info."""
        B, n = self.num_envs, self.active_joints
        batch = self._batch
        if len(ids):
            batch.reset(ids=ids, stage=mujoco.mjtStage.mjSTAGE_NONE)  # also clears the warning counters
        ref0 = np.empty((3, n))
        paper_reference(self.reference.omega, 0.0, ref0)
        profile = np.zeros((B, n))
        for b in ids.tolist():
            sub = self._subs[b]
            if seeds[b] is not None or sub.np_random is None:
                sub.np_random, _ = seeding.np_random(seeds[b])
            rng = sub.np_random
            sub._reset_effects(rng, self.physics_dt, self.max_steps * self.n_substeps)
            q0, qd0 = ref0[0].copy(), ref0[1].copy()
            if self.init_qpos_noise:
                q0 = q0 + self.init_qpos_noise * rng.standard_normal(n)
            if self.init_qvel_noise:
                qd0 = qd0 + self.init_qvel_noise * rng.standard_normal(n)
            self._qpos[b] = q0
            self._qvel[b] = qd0
            profile[b] = sub._fault_profile(0.0)
            self._last_obs[b] = np.concatenate([self._qpos[b], self._qvel[b], ref0.reshape(-1)])
        if len(ids):
            self._core.table = EffectTable([sub.groups() for sub in self._subs])
            self._steps[ids] = 0
            self._needs_reset[ids] = False
            self._any_needs_reset = bool(self._needs_reset.any())
        obs = self._last_obs.copy()
        mask = np.zeros(B, dtype=bool)
        mask[ids] = True
        info = {"t": np.zeros(B), "tracking_error": obs[:, :n] - obs[:, 2 * n : 3 * n], "fault_profile": profile,
                "fault_active": profile > 0.0, "diverged": np.zeros(B, dtype=bool)}
        for key in list(info):
            info["_" + key] = mask
        return obs, info

    def _divergence_cause(self, b: int, t: float) -> str:
        w = self._batch.warning[b]
        warnings = [(i, int(w[i, 1]), int(w[i, 0])) for i in BAD_STATE_WARNINGS]
        return divergence_cause(warnings, float(self._time[b]), t, self._time_tolerance, self._qpos[b].tolist(),
                                self._qvel[b].tolist(), self.divergence_velocity, self._q_lo, self._q_hi)

    def effect_specs(self) -> dict[str, Any]:
        """JSON-serialisable specs of the effects (the same for every sub-env)."""
        return copy.deepcopy(self._effect_specs)

    def __repr__(self) -> str:
        return f"Puma560VectorEnv(num_envs={self.num_envs}, effects={self._effect_specs})"
