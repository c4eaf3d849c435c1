"""The PUMA 560 trajectory-tracking env with faults and disturbances."""

from __future__ import annotations

import dataclasses
import logging
import math
import os
import sys
from collections.abc import Sequence
from typing import Any

os.environ.setdefault("MUJOCO_GL", "egl")  # offscreen by default; must precede `import mujoco`

import gymnasium as gym
import mujoco
import numpy as np
from gymnasium import spaces

from .core import _EMPTY, BAD_STATE_WARNINGS, StepCore, _finish_work, divergence_cause, finish_step, torque_array
from .effects import (
    CMD,
    EXT,
    FRICTION,
    PROFILE,
    TAU,
    BiasFault,
    EffectTable,
    paper_disturbances,
    paper_faults,
)
from .host import EffectHost
from .measurement import Measurement, make_measurement
from .model import JOINT_LIMITS, JOINT_NAMES, PUMA_TORQUE_LIMITS, load_model
from .reference import PaperReference, make_reference

__all__ = ["Puma560Env", "PUMA_TORQUE_LIMITS", "GENEROUS_TORQUE_LIMITS", "split_observation", "observation_slices",
           "finish_step"]

#: The default action bound: 10x the PUMA limits.  The paper has no input limits
#: (Section VI); these are far above any torque its Fig. 8 shows.
GENEROUS_TORQUE_LIMITS = 10.0 * PUMA_TORQUE_LIMITS
GENEROUS_TORQUE_LIMITS.flags.writeable = False

_FIELDS = ("q", "qd", "q_d", "qd_d", "qdd_d")

_F64 = np.dtype(np.float64)
_BOOL = np.dtype(np.bool_)
_NDARRAY = np.ndarray
_empty = np.empty  # the step's hot path: module globals, not attribute lookups


def observation_slices(n: int) -> dict[str, slice]:
    """Slices of the observation ``[q, qd, q_d, qd_d, qdd_d]`` for ``n`` joints."""
    return {name: slice(i * n, (i + 1) * n) for i, name in enumerate(_FIELDS)}


def split_observation(obs: np.ndarray, n: int | None = None) -> dict[str, np.ndarray]:
    """Split an observation (``(5n,)`` or batched ``(batch, 5n)``) into its fields.

    Returns views with keys ``q, qd, q_d, qd_d, qdd_d``.
    """
    obs = np.asarray(obs)
    if n is None:
        if obs.shape[-1] % 5:
            raise ValueError(f"observation length must be 5 * n_joints, got {obs.shape[-1]}")
        n = obs.shape[-1] // 5
    if obs.shape[-1] != 5 * n:
        raise ValueError(f"observation length must be {5 * n} for {n} joints, got {obs.shape[-1]}")
    return {name: obs[..., s] for name, s in observation_slices(n).items()}


def _bool_arg(value: Any, name: str) -> bool:
    if not isinstance(value, (bool, np.bool_)):
        raise ValueError(f"{name} must be True or False, got {value!r}")
    return bool(value)


def _positive(value: Any, name: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise ValueError(f"{name} must be a positive number, got {value!r}")
    value = float(value)
    if not (math.isfinite(value) and value > 0):
        raise ValueError(f"{name} must be a positive finite number, got {value!r}")
    return value


def _nonnegative(value: Any, name: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise ValueError(f"{name} must be a non-negative number, got {value!r}")
    value = float(value)
    if not (math.isfinite(value) and value >= 0):
        raise ValueError(f"{name} must be a non-negative finite number, got {value!r}")
    return value


class Puma560Env(EffectHost, gym.Env):
    r"""Joint-space trajectory tracking of a PUMA 560 with actuator faults and disturbances.

    The plant is ``models/puma560.xml`` in MuJoCo (dynamics equal to the Robotics
    Toolbox's Puma560 to 1e-6).  The paper's task (Section V of Van, Ge & Ceglarek,
    *AFISMC-DO*) is the default: joints 1-3 are actuated and joints 4-6 are removed
    from the model (held at 0 exactly).  The plant is (1) with the fault at the
    actuator, (6): ``M qdd + C qd + G = tau_c - F(q, qd) - tau_d``.

    ## Action space

    ``Box(-limit, limit, (n,), float64)``: joint torques in N*m, n = ``active_joints``.

    | index | joint  | unit | range (default ``"generous"``) | range (``"puma"``) |
    |-------|--------|------|--------------------------------|--------------------|
    | 0     | joint1 | N*m  | +-976                          | +-97.6             |
    | 1     | joint2 | N*m  | +-1864                         | +-186.4            |
    | 2     | joint3 | N*m  | +-894                          | +-89.4             |
    | 3-5   | joint4-6 (``active_joints=6``) | N*m | +-242, +-201, +-213 | +-24.2, +-20.1, +-21.3 |

    ``"puma"`` is the approximate torque capacity of the real arm (literature values);
    ``"generous"`` (10x) is the default since the paper has no input limits.  Any
    array of n positive limits is accepted.  Out-of-range actions are clipped, as an
    actuator saturates, and counted in ``info["action_clipped"]`` (any finite float64,
    up to +-1.8e308, is clipped).  A NaN/inf action, one of the wrong shape, or one that
    is not real numbers (strings, booleans, complex numbers, integers beyond the float64
    range) raises ``ValueError``.

    ## Observation space

    ``Box(-inf, inf, (5n,), float64)``, laid out as ``[q, qd, q_d, qd_d, qdd_d]``
    (see :func:`split_observation`):

    | slice      | field  | meaning                       | unit    |
    |------------|--------|-------------------------------|---------|
    | 0:n        | q      | joint positions               | rad     |
    | n:2n       | qd     | joint velocities              | rad/s   |
    | 2n:3n      | q_d    | reference position at t       | rad     |
    | 3n:4n      | qd_d   | reference velocity            | rad/s   |
    | 4n:5n      | qdd_d  | reference acceleration        | rad/s^2 |

    Friction, disturbance and fault torques are never observed; they are in ``info``.

    With a ``measurement`` model (:mod:`envs.measurement`; off by default: full-state
    feedback, as in the paper) ``q`` is the encoder reading (quantised, noisy, optionally
    delayed by one sample, corrupted by sensor faults) and ``qd`` is a velocity reading
    or, with ``"velocity": "none"`` (the default of ``{}``), 0.0 (not measured); the
    reference slices stay exact.  The true state is then in ``info["q_true"]`` and
    ``info["qd_true"]``; reward, tracking error and divergence use the true state.

    ## Reward

    ``r = -(tracking_weight * sum(e**2) + torque_weight * sum((tau / tau_puma)**2))``
    with ``e = q - q_d`` after the step and ``tau`` the applied command (after clipping),
    normalised by the PUMA limits.  A diverged step gets ``-tracking_weight * 10 * n``
    (as if every joint were off by sqrt(10) rad).  Defaults: ``tracking_weight = 100`` (1/rad^2),
    ``torque_weight = 1e-3``.  The two terms are ``info["reward_tracking"]`` and
    ``info["reward_torque"]``.

    ## Starting state

    On the reference, ``q(0) = q_d(0)``, ``qd(0) = qd_d(0)``, as in the paper's runs,
    plus optional Gaussian noise of std ``init_qpos_noise`` (rad) and
    ``init_qvel_noise`` (rad/s) from ``np_random`` (off by default).

    ## Episode end

    * Truncation at ``duration`` s (40 by default: the faults of (71) come at 20 s and 30 s).
    * Termination with ``info["diverged"] = True`` if the simulation diverges:
      MuJoCo's bad-acceleration warning, a non-finite state, a joint speed above
      ``divergence_velocity`` (rad/s) or a joint more than pi past its limit.  The
      observation is never NaN: on divergence the last finite one is returned (and
      non-finite torques in ``info`` read 0).  Call ``reset()`` after it: MuJoCo has
      reset the state itself, so further steps are meaningless.

    ## Info

    ``t`` (s), ``tracking_error`` (rad, q - q_d), ``commanded_torque`` (the clipped
    action), ``applied_torque`` (after the actuator faults), ``fault_torque``
    (applied - commanded), ``friction_torque`` and ``disturbance_torque`` (the
    generalised torques the plant received: ``-F`` and ``-tau_d`` etc.), all N*m and
    averaged over the physics sub-steps of the control period; ``fault_profile``
    (gamma(t) of (4) per joint, the largest of the joint's faults, at the start of the
    control interval, when this step's fault torques were evaluated), ``fault_active``
    (``fault_profile > 0``), ``action_clipped``
    (joints clipped this step), ``diverged``, ``divergence_cause`` (None, or on a
    diverged step what was seen: MuJoCo's warning, e.g. ``"MuJoCo: Nan, Inf or huge
    value in QACC at DOF 0"``, or the speed or joint bound passed), ``reward_tracking``,
    ``reward_torque``; with a measurement model or sensor faults also ``q_true`` and
    ``qd_true`` (rad, rad/s), and ``fault_profile`` then includes the sensor faults'
    gamma(t) at the time the reading this step's action used was sampled (the start of
    the interval).

    ## Arguments

    | argument           | default          | meaning |
    |--------------------|------------------|---------|
    | active_joints      | 3                | 3 (paper task) or 6 (full arm) |
    | control_dt         | 0.001            | control period, s |
    | physics_dt         | None             | physics step, s (None: control_dt); must divide control_dt |
    | duration           | 40.0             | episode length, s |
    | reference          | "paper"          | (70) read as cos(pi t/5); "literal" for cos(t/(5 pi)); or a callable |
    | friction           | "paper"          | None, "paper" (68), "toolbox" (viscous+Coulomb), spec dict |
    | disturbances       | "paper"          | None, "paper" (the load (69)), or a list of specs |
    | faults             | None             | None, "paper" (71), or a list of fault specs (actuator or sensor faults) |
    | measurement        | None             | None (exact state) or a measurement spec (envs.measurement); ``{}``: PUMA encoders only |
    | action_limits      | "generous"       | "generous", "puma" or an array of n limits (N*m) |
    | joint_limits       | False            | enforce the toolbox joint ranges (the paper's q2 reference goes to -1 rad, past -45 deg) |
    | init_qpos_noise    | 0.0              | rad |
    | init_qvel_noise    | 0.0              | rad/s |
    | tracking_weight    | 100.0            | reward weight |
    | torque_weight      | 0.001            | reward weight |
    | divergence_velocity| 50.0             | rad/s |
    | render_mode        | None             | None, "rgb_array" (offscreen; MUJOCO_GL defaults to egl), "rgb_array_list" or "human" (see Rendering) |
    | render_fps         | 50.0             | frame rate of the real-time frames, 1/s (see Rendering) |
    | width, height      | 480, 480         | frame size, pixels |
    | camera             | "front"          | a camera name of the model, or None for the free camera |

    ## Rendering

    A control step is 1 ms, far shorter than a video frame, so frames are taken every
    ``k``-th step, ``k = max(1, round(1 / (render_fps * control_dt)))`` (20 at 50 fps and
    1 ms), and ``metadata["render_fps"]`` is the real-time rate of those frames,
    ``1 / (k * control_dt)`` (exactly ``render_fps`` when it divides ``1/control_dt``).

    * ``"rgb_array"``: ``render()`` draws the current state, every time it is called
      (Gymnasium's contract); call it every ``render_every`` steps for real time.
      ``gymnasium.wrappers.RecordVideo`` calls it after *every* step, so in this mode its
      clips are slow motion (``k`` x).
    * ``"rgb_array_list"``: the env takes a frame at ``reset`` and after every ``k``-th
      step before the last one (frame ``i`` shows ``t = i k control_dt``, the video
      convention: a T-second episode gives ``T / (k control_dt)`` frames); ``render()``
      returns the frames taken since its last call (often ``[]``).  ``RecordVideo`` writes
      them at ``metadata["render_fps"]``: a real-time clip, 2 s for a 2 s episode (it logs
      a Gymnasium warning, "Trying to capture render frame ...", on the steps without a
      new frame; moviepy 1.0.3 may repeat the last frame, one frame longer).
    * ``"human"``: an interactive ``mujoco.viewer`` window (passive mode), synchronised at
      reset and every ``k``-th step; it needs a display (``MUJOCO_GL`` other than ``egl``
      or ``osmesa``, e.g. ``glfw``); without one the env logs a warning and runs unrendered.

    ## Registered ids

    * ``Puma560-v0``: friction (68) and load disturbance (69), no faults.
    * ``Puma560Fault-v0``: the same plus the faults (71).

    ``gym.make_vec(id, num_envs=B, vectorization_mode="vector_entry_point")`` gives B of
    them in one :class:`envs.vector.Puma560VectorEnv`, each sub-env bit for bit this env.

    ## Implementation

    The numbers of a step, the effects (6), (68), (69), (71) at each physics sub-step, the
    observation with the reference (70), the reward terms and the divergence bounds, come
    from the numeric core :class:`envs.core.StepCore` with B = 1, the core of the vector env
    too.  This class adds what is per-env Python: the measurement model and sensor faults,
    user-defined effects (the Python path, :meth:`_python_effects`), the payload schedule,
    rendering, and MuJoCo's step-1 and clock tests of a reset simulation.

    ## Version history

    * v0: initial release.
    """

    #: ``render_fps`` is per instance (``self.metadata``), the real-time rate of every k-th step.
    metadata = {"render_modes": ["human", "rgb_array", "rgb_array_list"], "render_fps": 50}

    def __init__(
        self,
        *,
        active_joints: int = 3,
        control_dt: float = 1e-3,
        physics_dt: float | None = None,
        duration: float = 40.0,
        reference: Any = "paper",
        friction: Any = "paper",
        disturbances: Any = "paper",
        faults: Any = None,
        measurement: Any = None,
        action_limits: Any = "generous",
        joint_limits: bool = False,
        init_qpos_noise: float = 0.0,
        init_qvel_noise: float = 0.0,
        tracking_weight: float = 100.0,
        torque_weight: float = 1e-3,
        divergence_velocity: float = 50.0,
        render_mode: str | None = None,
        render_fps: float = 50.0,
        width: int = 480,
        height: int = 480,
        camera: str | None = "front",
    ):
        if isinstance(active_joints, bool) or active_joints not in (3, 6):
            raise ValueError(f"active_joints must be 3 or 6, got {active_joints!r}")
        n = int(active_joints)
        self.active_joints = n
        self.control_dt = _positive(control_dt, "control_dt")
        self.physics_dt = self.control_dt if physics_dt is None else _positive(physics_dt, "physics_dt")
        if self.physics_dt > self.control_dt * (1 + 1e-12):
            raise ValueError(f"physics_dt ({self.physics_dt}) must not exceed control_dt ({self.control_dt})")
        ratio = self.control_dt / self.physics_dt
        self.n_substeps = int(round(ratio))
        if abs(ratio - self.n_substeps) > 1e-9 * ratio:
            raise ValueError(f"physics_dt ({self.physics_dt}) must divide control_dt ({self.control_dt}) exactly")
        self.duration = _positive(duration, "duration")
        self.max_steps = int(round(self.duration / self.control_dt))
        if self.max_steps < 1:
            raise ValueError(f"duration ({duration}) must be at least one control period ({self.control_dt})")
        self.joint_limits = _bool_arg(joint_limits, "joint_limits")
        self.init_qpos_noise = _nonnegative(init_qpos_noise, "init_qpos_noise")
        self.init_qvel_noise = _nonnegative(init_qvel_noise, "init_qvel_noise")
        self.tracking_weight = _nonnegative(tracking_weight, "tracking_weight")
        self.torque_weight = _nonnegative(torque_weight, "torque_weight")
        self.divergence_velocity = _positive(divergence_velocity, "divergence_velocity")
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode must be None or one of {self.metadata['render_modes']}, got {render_mode!r}")
        self.render_mode = render_mode
        fps = _positive(render_fps, "render_fps")
        #: Steps between two real-time frames (see Rendering).
        self.render_every = max(1, int(round(1.0 / (fps * self.control_dt))))
        self.metadata = {**type(self).metadata, "render_fps": 1.0 / (self.render_every * self.control_dt)}
        self._frames: list[np.ndarray] = []
        self._collect_frames = render_mode in ("rgb_array_list", "human")
        self._viewer = None
        if isinstance(width, bool) or not isinstance(width, (int, np.integer)) or width < 16:
            raise ValueError(f"width must be an integer >= 16 pixels, got {width!r}")
        if isinstance(height, bool) or not isinstance(height, (int, np.integer)) or height < 16:
            raise ValueError(f"height must be an integer >= 16 pixels, got {height!r}")
        self.width, self.height = int(width), int(height)

        # -- plant
        self.model = load_model(n, timestep=self.physics_dt, joint_limits=self.joint_limits)
        self.data = mujoco.MjData(self.model)
        if camera is not None and mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_CAMERA, camera) < 0:
            raise ValueError(f"camera must be a camera of the model or None, got {camera!r}")
        self.camera = camera
        self._flange = self.model.body("link6").id
        self._nominal_flange = (
            float(self.model.body_mass[self._flange]),
            self.model.body_ipos[self._flange].copy(),
            self.model.body_inertia[self._flange].copy(),
            self.model.body_iquat[self._flange].copy(),
            int(self.model.body_sameframe[self._flange]),
        )
        self._reference = make_reference(reference, n)

        # -- effects
        if isinstance(disturbances, str):
            if disturbances != "paper":
                raise ValueError(f"disturbances must be None, 'paper' or a list of specs, got {disturbances!r}")
            disturbances = paper_disturbances()
        if isinstance(faults, str):
            if faults != "paper":
                raise ValueError(f"faults must be None, 'paper' or a list of fault specs, got {faults!r}")
            faults = paper_faults()
        for name, value in (("disturbances", disturbances), ("faults", faults)):
            if value is not None and (isinstance(value, (dict, str)) or not isinstance(value, Sequence)):
                raise ValueError(f"{name} must be None, 'paper' or a list of specs, got {value!r}")
        self._measurement = make_measurement(measurement, n)
        self._init_effects(n, friction=friction, disturbances=disturbances or (), faults=faults or ())

        # -- spaces
        if isinstance(action_limits, str):
            if action_limits not in ("generous", "puma"):
                raise ValueError(f"action_limits must be 'generous', 'puma' or {n} positive numbers, got {action_limits!r}")
            limits = (GENEROUS_TORQUE_LIMITS if action_limits == "generous" else PUMA_TORQUE_LIMITS)[:n]
        else:
            limits = np.asarray(action_limits, dtype=np.float64)
            if limits.shape != (n,) or not np.all(np.isfinite(limits)) or not np.all(limits > 0):
                raise ValueError(
                    f"action_limits must be 'generous', 'puma' or {n} positive finite numbers (N*m), got {action_limits!r}"
                )
        self.action_limits = np.array(limits, dtype=np.float64)
        self.action_space = spaces.Box(-self.action_limits, self.action_limits, dtype=np.float64)
        self.observation_space = spaces.Box(-np.inf, np.inf, shape=(5 * n,), dtype=np.float64)
        self._action_shape = (n,)
        self._limits2 = self.action_limits.reshape(1, n).copy()
        self._scale = np.array([1.0 / (x * x) for x in PUMA_TORQUE_LIMITS[:n]])
        self._q_lo = (JOINT_LIMITS[:n, 0] - math.pi).tolist()
        self._q_hi = (JOINT_LIMITS[:n, 1] + math.pi).tolist()
        self._lo, self._hi_q = np.array(self._q_lo), np.array(self._q_hi)
        self._obs_size = 5 * n
        self._rows_size = 12 * n
        # the info rows in the flat rows of envs.core._finish_work (after q, qd, q_d, qd_d, qdd_d)
        self._row_slices = tuple(slice(k * n, (k + 1) * n) for k in range(5, 12))
        self._divergence_reward = -self.tracking_weight * 10.0 * n
        self._time_tolerance = 0.5 * self.physics_dt
        self._bind_data()

        self._renderer: mujoco.Renderer | None = None
        self._step_count = 0
        self._last_obs: np.ndarray | None = None
        self._payload_pending: list = []

    # ------------------------------------------------------------------ gym API

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        super().reset(seed=seed)
        m, d = self.model, self.data
        mujoco.mj_resetData(m, d)
        self._restore_plant()
        self._reset_effects(self.np_random, self.physics_dt, self.max_steps * self.n_substeps)
        self._on_effects_changed()  # the table with the episode's state and random sequences
        q_d, qd_d, _ = self.reference(0.0)
        q0 = np.asarray(q_d, dtype=np.float64)
        qd0 = np.asarray(qd_d, dtype=np.float64)
        if self.init_qpos_noise:
            q0 = q0 + self.init_qpos_noise * self.np_random.standard_normal(self.active_joints)
        if self.init_qvel_noise:
            qd0 = qd0 + self.init_qvel_noise * self.np_random.standard_normal(self.active_joints)
        d.qpos[:] = q0
        d.qvel[:] = qd0
        mujoco.mj_forward(m, d)
        self._step_count = 0
        self._payload_pending = sorted(self._payloads, key=lambda p: p.onset)
        self._apply_due_payloads(0.0)
        obs = self._observation(0.0)
        self._last_obs = obs
        if self._collect_frames:
            self._frames = []
            self._take_frame()
        profile = np.array(self._fault_profile(0.0))
        n = self.active_joints
        info = {"t": 0.0, "tracking_error": obs[:n] - obs[2 * n : 3 * n],
                "fault_profile": profile, "fault_active": profile > 0.0, "diverged": False}
        measurement = self._sensing()
        if measurement is not None:
            measurement.reset()
            obs = self._measure(measurement, obs, info, 0.0, False)
        return obs, info

    def step(self, action):
        # The physics of the control period by the numeric core (envs.core.StepCore, B = 1):
        # the effects of the table in one compiled call per physics step, or the Python
        # path where an effect is user-defined, and the payload schedule between sub-steps;
        # then the observation, reward and info, and the readings of the measurement
        # model, if any.
        if self._last_obs is None:
            raise gym.error.ResetNeeded("call reset() before step()")
        if not (type(action) is _NDARRAY and action.shape == self._action_shape and action.dtype is _F64):
            given, action = action, np.array(self._action_values(action))
        else:
            given = action
        if not self._advance(action, self._slow_effects,
                             self._due_payloads if self._payload_pending else None):
            raise ValueError(f"action must be finite (N*m), got {given!r}")
        k = self._step_count = self._step_count + 1
        t = k * self.control_dt
        # the observation, reward and info after the physics of step k (time t); the
        # observation and info's arrays are views of one fresh buffer per step
        rows = _empty(self._rows_size)
        active = _empty(self.active_joints, _BOOL)
        if self._custom_reference:
            self._core.ref[0] = self._reference(t)
        err2, cost, ok = _finish_work(t, self._qpos2, self._qvel2, self._work, rows, active)
        diverged, cause = False, None
        if not ok or k == 1 or abs(self.data.time - t) > self._time_tolerance:
            # the bounds, the step-1 warning test or the clock: the full test decides
            qpos, qvel = self._qpos.tolist(), self._qvel.tolist()
            if self._diverged(qpos, qvel, t):
                # the last finite observation and the error it shows, non-finite torques of
                # the blow-up read 0 (StepCore.diverged_rows)
                drows, out = self._core.diverged_rows(self._last_obs.reshape(1, -1))
                err2, cost, _ = out[0].tolist()
                rows = drows.reshape(-1)
                active = rows[self._row_slices[-1]] > 0.0
                diverged, cause = True, self._divergence_cause(qpos, qvel, t)
        obs = self._last_obs = rows[: self._obs_size]
        r_track = -self.tracking_weight * err2
        r_torque = -self.torque_weight * cost
        e, cmd, app, fault, fr, dist, prof = self._row_slices  # the info rows of finish_step
        info = {
            "t": t,
            "tracking_error": rows[e],
            "commanded_torque": rows[cmd],
            "applied_torque": rows[app],
            "fault_torque": rows[fault],
            "friction_torque": rows[fr],
            "disturbance_torque": rows[dist],
            "fault_profile": rows[prof],
            "fault_active": active,
            "action_clipped": self._clipped.item(),
            "diverged": diverged,
            "divergence_cause": cause,
            "reward_tracking": r_track,
            "reward_torque": r_torque,
        }
        sensing = self._sensing_model
        if sensing is not None:  # the readings, sampled at the start of the interval
            obs = self._measure(sensing, obs, info, t - self.control_dt, diverged)
        if self._collect_frames and k % self.render_every == 0 and k < self.max_steps:
            self._take_frame()
        if diverged:
            return obs, self._divergence_reward, True, False, info
        return obs, r_track + r_torque, False, k >= self.max_steps, info

    # ------------------------------------------------------------------ measurement

    @property
    def measurement(self) -> Measurement | None:
        """The measurement model (None: the observation is the exact state)."""
        return self._measurement

    def _sensing(self) -> Measurement | None:
        """The model the readings go through: the measurement spec's, else the ideal
        one if there are sensor faults, else None (full state, nothing to do)."""
        if self._measurement is not None:
            return self._measurement
        if self._sensor_faults:
            ideal = self.__dict__.get("_ideal_measurement")
            if ideal is None:
                ideal = self._ideal_measurement = Measurement.ideal_model(self.active_joints)
            return ideal
        return None

    def _measure(self, measurement: Measurement, obs: np.ndarray, info: dict[str, Any], t_faults: float,
                 diverged: bool) -> np.ndarray:
        """The measured observation after a step (or reset) whose true observation is
        ``obs``; adds the true state and the sensor faults' profile to ``info``."""
        n = self.active_joints
        info["q_true"] = obs[:n]
        info["qd_true"] = obs[n : 2 * n]
        sensor = self._sensor_faults
        if sensor:
            profile = info["fault_profile"].copy()
            for f in sensor:
                g = f.profile(t_faults)
                if g > profile[f.index]:
                    profile[f.index] = g
            info["fault_profile"] = profile
            info["fault_active"] = profile > 0.0
        return measurement.observe(obs, info["t"], self.np_random, sensor, diverged=diverged)

    def _due_payloads(self) -> None:
        if self._payload_pending:
            self._apply_due_payloads(self._tbuf[0])

    def _effects(self, action: np.ndarray, eff: np.ndarray) -> None:
        """The Python path (the core's effect function when the table is None): the clipping
        of the kernel (with no effects), then the effects one by one at ``self._tbuf[0]``."""
        self._core.effects(action, eff, _EMPTY)
        if self._clipped[0] >= 0:
            self._python_effects(float(self._tbuf[0]), eff)

    def _python_effects(self, t: float, eff: np.ndarray) -> None:
        """The Python path, for envs with a user-defined effect (a subclass, a callable
        bias): the effect objects' methods in the order of :func:`envs.effects.effect_step`
        (the built-in ones run their compiled function), into ``eff`` and ``qfrc_applied``."""
        n = self.active_joints
        q = self._qpos.tolist()
        qd = self._qvel.tolist()
        tau = eff[0, CMD].tolist()
        profile = [0.0] * n
        for f in self._faults:
            f.apply(t, q, qd, tau)
            g = f.profile(t)
            i = f.index
            if g > profile[i]:
                profile[i] = g
        # friction and the disturbances add into one list; the friction part is kept for info
        ext = [0.0] * n
        if self._friction is not None:
            self._friction.torque(t, q, qd, ext)
        fr = ext.copy()
        for dd in self._disturbances:
            dd.torque(t, q, qd, ext)
        eff[0, TAU], eff[0, FRICTION], eff[0, EXT], eff[0, PROFILE] = tau, fr, ext, profile
        self._qfrc[:] = [a + b for a, b in zip(tau, ext)]

    def render(self):
        """``rgb_array``: the current frame; ``rgb_array_list``: the frames taken since the
        last call (reset and every ``render_every``-th step); ``human``: syncs the viewer."""
        if self.render_mode == "rgb_array":
            return self._draw()
        if self.render_mode == "rgb_array_list":
            frames, self._frames = self._frames, []
            return frames
        if self.render_mode == "human":
            self._take_frame()
        return None

    def _draw(self) -> np.ndarray:
        if self._renderer is None:
            self._renderer = make_renderer(self.model, self.height, self.width)
        self._renderer.update_scene(self.data, camera=self.camera if self.camera is not None else -1)
        return self._renderer.render()

    def _take_frame(self) -> None:
        if self.render_mode == "rgb_array_list":
            self._frames.append(self._draw())
        elif self.render_mode == "human":
            if self._viewer is None:
                self._viewer = open_viewer(self.model, self.data)
            if self._viewer is not False and self._viewer.is_running():
                self._viewer.sync()

    def close(self):
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None
        if self._viewer:
            self._viewer.close()
        self._viewer = None

    @property
    def spec(self):
        """The ``EnvSpec`` ``gym.make`` set, with ``max_episode_steps`` equal to this env's
        horizon ``max_steps = round(duration / control_dt)`` (40 000 for the registered ids'
        defaults).  The registry entries carry no ``max_episode_steps`` on purpose: gym.make
        would wrap every env in a ``TimeLimit`` of that fixed length, which contradicts
        any other ``duration``; the env truncates itself at ``duration``."""
        return self.__dict__.get("_spec")

    @spec.setter
    def spec(self, value) -> None:
        if value is not None and value.max_episode_steps != self.max_steps:
            value = dataclasses.replace(value, max_episode_steps=self.max_steps)
        self.__dict__["_spec"] = value

    # ------------------------------------------------------------------ helpers

    @property
    def reference(self):
        """The reference ``ref(t) -> (q_d, qd_d, qdd_d)``; assigning one (anything
        ``reference=`` accepts) takes effect from the next step."""
        return self._reference

    @reference.setter
    def reference(self, value) -> None:
        self._reference = make_reference(value, self.active_joints)
        self._on_effects_changed()

    @property
    def t(self) -> float:
        """Simulation time of the current observation, s."""
        return self._step_count * self.control_dt

    @property
    def joint_names(self) -> tuple[str, ...]:
        return JOINT_NAMES[: self.active_joints]

    def _action_values(self, action) -> list[float]:
        """A non-ndarray (or mis-shaped) action as a list of ``n`` floats, or ValueError."""
        n = self.active_joints
        return torque_array(action, (n,), "action", n).tolist()

    def _observation(self, t: float) -> np.ndarray:
        q_d, qd_d, qdd_d = self.reference(t)
        d = self.data
        return np.array(d.qpos.tolist() + d.qvel.tolist() + list(q_d) + list(qd_d) + list(qdd_d))

    def _diverged(self, qpos: list[float], qvel: list[float], t: float) -> bool:
        """MuJoCo's instability reset, a non-finite state, a speed above
        ``divergence_velocity`` or a joint far past its limits."""
        # On a NaN/inf/huge qpos, qvel or qacc MuJoCo warns and resets the data,
        # which sets the time back to 0: the cheapest test for it is the clock.
        if abs(self.data.time - t) > self._time_tolerance:
            return True
        # ...except in the first control step, where the reset-then-step clock reads the
        # expected time again: there, read MuJoCo's bad-state warning counters (cleared by
        # mj_resetData in reset()).  Only checked at step 1, so the hot path is unchanged.
        if self._step_count == 1:
            w = self.data.warning
            if any(w[i].number for i in BAD_STATE_WARNINGS):
                return True
        vmax = self.divergence_velocity
        if not (-vmax < min(qvel) and max(qvel) < vmax):  # NaN compares False
            return True
        lo, hi = self._q_lo, self._q_hi
        for i, x in enumerate(qpos):
            if not lo[i] < x < hi[i]:  # NaN compares False
                return True
        return False

    def _divergence_cause(self, qpos: list[float], qvel: list[float], t: float) -> str:
        """What :meth:`_diverged` saw, in words (only called on a diverged step):
        :func:`envs.core.divergence_cause` with MuJoCo's warning counters (cleared by
        ``mj_resetData`` in ``reset()``) and clock."""
        w = self.data.warning
        warnings = [(i, w[i].number, w[i].lastinfo) for i in BAD_STATE_WARNINGS]
        return divergence_cause(warnings, self.data.time, t, self._time_tolerance, qpos, qvel,
                                self.divergence_velocity, self._q_lo, self._q_hi)

    def _restore_plant(self) -> None:
        mass, ipos, inertia, iquat, sameframe = self._nominal_flange
        m = self.model
        m.body_mass[self._flange] = mass
        m.body_ipos[self._flange] = ipos
        m.body_inertia[self._flange] = inertia
        m.body_iquat[self._flange] = iquat
        m.body_sameframe[self._flange] = sameframe

    #: Attributes derived from ``self.data`` and the effects, rebuilt after unpickling.
    _DERIVED = ("_qpos", "_qvel", "_qfrc", "_qpos2", "_qvel2", "_qfrc2", "_core", "_eff", "_tbuf", "_clipped",
                "_sensing_model", "_slow_effects", "_advance", "_work")

    def _bind_data(self) -> None:
        # The numeric core of one env (envs.core.StepCore, B = 1), on views into self.data
        # (a `data.qpos` access builds a new view every time): the (1, n) ones are its batch.
        n = self.active_joints
        d, m = self.data, self.model
        self._qpos, self._qvel, self._qfrc = d.qpos, d.qvel, d.qfrc_applied
        self._qpos2, self._qvel2, self._qfrc2 = (x.reshape(1, n) for x in (self._qpos, self._qvel, self._qfrc))
        core = self._core = StepCore(1, n, action_limits=self._limits2, n_substeps=self.n_substeps,
                                     scale=self._scale, lo=self._lo, hi=self._hi_q,
                                     divergence_velocity=self.divergence_velocity)
        core.bind(self._qpos2, self._qvel2, self._qfrc2, model=m, data=d)
        self._eff, self._tbuf, self._clipped = core.eff, core.t, core.clipped
        self._advance, self._work = core.advance, core.work
        self._on_effects_changed()

    @property
    def _table(self) -> EffectTable | None:
        """The effect table of the core (None: a user-defined effect, the Python path)."""
        return self._core.table

    def __getstate__(self) -> dict[str, Any]:
        state = self.__dict__.copy()
        for key in self._DERIVED:
            state.pop(key, None)
        return state

    def __setstate__(self, state: dict[str, Any]) -> None:
        self.__dict__.update(state)
        self._bind_data()

    #: Whether the built-in effects run in the kernel (False: always the Python path; the
    #: tests compare the two).
    _kernel_enabled = True

    def _on_effects_changed(self) -> None:
        # The effect table of the kernel (None: a user-defined effect, the Python path),
        # rebuilt whenever the effects change and at every reset.
        if "_core" not in self.__dict__:
            return  # still in __init__: _bind_data builds it once, at the end
        groups = (self._faults, [] if self._friction is None else [self._friction], self._disturbances)
        kernel = self._kernel_enabled and all(e.kernel_code() is not None for part in groups for e in part)
        core = self._core
        core.table = EffectTable([groups]) if kernel else None
        core.omega[0] = self._reference.omega if isinstance(self._reference, PaperReference) else math.nan
        self._custom_reference = not isinstance(self._reference, PaperReference)
        self._slow_effects = None if kernel else self._effects
        self._sensing_model = self._sensing()  # the model step() applies (None: the exact state)

    def _on_payloads_changed(self) -> None:
        # Back to the nominal flange, and every installed payload queued again: the due
        # ones are re-applied at the next physics step (re-queueing without the restore
        # would add the payloads already applied a second time).
        self._restore_plant()
        self._payload_pending = sorted(self._payloads, key=lambda p: p.onset)

    def _apply_due_payloads(self, t: float) -> None:
        """Add the payloads whose onset has come to the flange body (point masses)."""
        m = self.model
        b = self._flange
        while self._payload_pending and self._payload_pending[0].onset <= t:
            p = self._payload_pending.pop(0)
            if p.mass <= 0.0:
                continue
            m0, c0 = float(m.body_mass[b]), m.body_ipos[b].copy()
            # The flange's inertia tensor in the body frame, about its COM c0.
            rot = np.zeros(9)
            mujoco.mju_quat2Mat(rot, m.body_iquat[b])
            rot = rot.reshape(3, 3)
            i0 = rot @ np.diag(m.body_inertia[b]) @ rot.T
            c1 = np.asarray(p.com, dtype=np.float64)
            mt = m0 + p.mass
            c = (m0 * c0 + p.mass * c1) / mt

            def shift(mass, r):  # parallel-axis term about the new COM c (full tensor)
                dx = r - c
                return mass * (dx @ dx * np.eye(3) - np.outer(dx, dx))

            total = i0 + shift(m0, c0) + shift(p.mass, c1)
            # MuJoCo stores principal moments and the principal axes' orientation.
            moments, axes = np.linalg.eigh(total)
            if np.linalg.det(axes) < 0:
                axes[:, 0] = -axes[:, 0]
            quat = np.zeros(4)
            mujoco.mju_mat2Quat(quat, axes.reshape(-1))
            m.body_mass[b] = mt
            m.body_ipos[b] = c
            m.body_inertia[b] = moments
            m.body_iquat[b] = quat
            # The compiler flagged the inertial frame as aligned with the body frame, and
            # MuJoCo then ignores body_iquat: the rotated principal axes need the general path.
            m.body_sameframe[b] = int(mujoco.mjtSameFrame.mjSAMEFRAME_NONE)


def warm_up() -> None:
    """Load (or compile) the env's compiled functions: a reset and a step of an env with
    every kind of effect table, so that a worker's first episode does not pay for it."""
    env = Puma560Env(faults="paper", duration=0.002)
    env.reset(seed=0)
    env.step(np.zeros(3))
    env.add_effect(BiasFault(1, value=lambda t, q, qd, tau: 0.0))  # the Python path
    env.reset(seed=0)
    env.step(np.zeros(3))


def open_viewer(model: mujoco.MjModel, data: mujoco.MjData):
    """A passive ``mujoco.viewer`` window, or False (with a logged warning, once per env) where
    there is no display or MuJoCo uses an offscreen GL backend: the episode then runs unrendered."""
    backend = os.environ.get("MUJOCO_GL", "")
    if backend in ("egl", "osmesa") or not (os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")
                                             or sys.platform in ("darwin", "win32")):
        logging.getLogger(__name__).warning(
            "render_mode='human' needs a display and an on-screen GL backend (MUJOCO_GL=%s, DISPLAY=%s): "
            "not rendering.  Set MUJOCO_GL=glfw (before importing envs or mujoco) on a desktop, or use "
            "render_mode='rgb_array' / 'rgb_array_list' for offscreen frames",
            backend or "(unset)", os.environ.get("DISPLAY", "(unset)"))
        return False
    import mujoco.viewer

    return mujoco.viewer.launch_passive(model, data)


def make_renderer(model: mujoco.MjModel, height: int, width: int) -> mujoco.Renderer:
    """An offscreen renderer, with a clear error when no GL backend works."""
    try:
        return mujoco.Renderer(model, height=height, width=width)
    except Exception as exc:  # noqa: BLE001 - re-raised with what to install
        backend = os.environ.get("MUJOCO_GL", "(unset)")
        raise RuntimeError(
            f"offscreen rendering failed with MUJOCO_GL={backend}: {exc}. Install Mesa's EGL "
            "(Debian: apt-get install libegl1 libegl-mesa0 libgl1-mesa-dri) or OSMesa "
            "(apt-get install libosmesa6 and set MUJOCO_GL=osmesa)."
        ) from exc
