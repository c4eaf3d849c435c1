"""The measurement model: what the controller sees of the joint state.

By default the env observes the exact state (full-state feedback, as the paper
assumes: Remark 5).  A *measurement model* replaces ``q`` and ``qd`` of the
observation by sensor readings; the true state moves to ``info["q_true"]`` and
``info["qd_true"]``, and the reward, ``info["tracking_error"]`` and the divergence
test keep using the true state.  It is applied after the physics of a step, in one
function (:meth:`Measurement.observe`), whether the effects ran in the kernel or in the
Python path (:mod:`envs.effects`).

Spec (``Puma560Env(measurement=...)``; a JSON object, every field optional)
------------------------------------------------------------------------------

=====================  ============  =====================================================
field                  default       meaning
=====================  ============  =====================================================
``resolution``         ``"puma"``    encoder quantum per joint, rad: ``"puma"`` (below), a
                                     number, a list of n numbers, or 0 (no quantisation)
``noise_std``          0.0           Gaussian noise on the position reading, rad (std)
``delay``              false         true: one-sample transport delay (the reading of
                                     step k is the sample taken at step k - 1)
``velocity``           ``"none"``    how qd is observed: ``"none"`` (not measured: the
                                     observation's qd slot holds 0.0), ``"tachometer"``
                                     (true qd plus Gaussian noise) or ``"exact"`` (true qd)
``velocity_noise_std`` 0.01          tachometer noise, rad/s (std); only with "tachometer"
=====================  ============  =====================================================

``{}`` is therefore the encoder-only model: PUMA encoder quantisation, no noise, no
delay, no velocity measurement.  A controller must then estimate qd itself
(``velocity="levant"`` or ``"difference"``, :mod:`controllers.differentiators`).

The reading of step k, at the sample time ``t_k``::

    y_k = faults(t_k, Q(q(t_k)) + noise_k)        Q(x) = delta * round(x / delta)
    observation_k = y_{k-1} if delay else y_k     (y_{-1} = y_0 at reset)

The quantiser is mid-tread (round to the nearest count), with the count origin at
q = 0, i.e. an incremental encoder zeroed at the calibration pose.  Sensor faults
(:class:`envs.effects.SensorFault`, given in the env's ``faults`` list) act after
quantisation and noise, on the channel they name.  A sensor fault without a
measurement spec uses the *ideal* model (no quantisation, no noise, no delay, exact
qd), so that its effect can be studied alone under otherwise full-state feedback.
Noise is drawn from the env's ``np_random`` (same seed, same readings).

PUMA 560 encoder resolution (the ``"puma"`` default)
----------------------------------------------------
The PUMA 560's joints are sensed by incremental optical encoders on the motor shafts.
P. I. Corke, *Visual Control of Robots* (Research Studies Press, 1996), Ch. 2, tables
the encoder resolution as 1000 counts per motor revolution (quadrature) for joints 1
and 3, 800 for joint 2 and 500 for the wrist joints 4-6.  These counts are quoted from
that book from memory and could not be checked against a copy here.  The joint-side
quantum is ``delta_i = 2 pi / (counts_i |G_i|)``, with the gear ratios G of the
Robotics Toolbox's Puma560 (``envs.effects.TOOLBOX_FRICTION["G"]``, from
roboticstoolbox-python, Corke & Armstrong-Helouvry's consensus data):
1.004e-4, 7.284e-5, 1.170e-4, 1.653e-4, 1.747e-4, 1.639e-4 rad (about 9965, 13727,
8548, 6051, 5724, 6102 counts per joint radian).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from .effects import TOOLBOX_FRICTION

__all__ = ["Measurement", "make_measurement", "ENCODER_COUNTS_PER_REV", "PUMA_ENCODER_RESOLUTION",
           "VELOCITY_MODES"]

#: Encoder counts per motor revolution (quadrature), joints 1-6 (Corke 1996, Ch. 2; see above).
ENCODER_COUNTS_PER_REV = (1000, 800, 1000, 500, 500, 500)

#: Joint-side encoder quantum, rad: ``2 pi / (counts |G|)`` with the toolbox gear ratios.
PUMA_ENCODER_RESOLUTION = np.array(
    [2.0 * math.pi / (c * abs(g)) for c, g in zip(ENCODER_COUNTS_PER_REV, TOOLBOX_FRICTION["G"])]
)
PUMA_ENCODER_RESOLUTION.flags.writeable = False

#: How the velocity is observed.
VELOCITY_MODES = ("none", "tachometer", "exact")

_FIELDS = ("resolution", "noise_std", "delay", "velocity", "velocity_noise_std")


def _nonneg(value: Any, field: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise ValueError(f"measurement: {field} must be a non-negative number, got {value!r}")
    value = float(value)
    if not (math.isfinite(value) and value >= 0.0):
        raise ValueError(f"measurement: {field} must be a non-negative finite number, got {value!r}")
    return value


class Measurement:
    """The sensor chain of one env with ``n`` joints (see the module docstring).

    Parameters
    ----------
    n : int
        Number of active joints.
    resolution : "puma", float or sequence of n floats
        Encoder quantum per joint, rad (0: none).
    noise_std : float
        Std of the Gaussian position noise, rad.
    delay : bool
        One-sample delay of the readings.
    velocity : {"none", "tachometer", "exact"}
        How qd is observed.
    velocity_noise_std : float
        Std of the tachometer's Gaussian noise, rad/s.
    ideal : bool
        Internal: the model used for sensor faults without a measurement spec.
    """

    def __init__(self, n: int, *, resolution: Any = "puma", noise_std: Any = 0.0, delay: Any = False,
                 velocity: Any = "none", velocity_noise_std: Any = 0.01, ideal: bool = False):
        self.n = int(n)
        if isinstance(resolution, str):
            if resolution != "puma":
                raise ValueError(f"measurement: resolution must be 'puma', a number or {n} numbers (rad), got {resolution!r}")
            res = PUMA_ENCODER_RESOLUTION[:n].tolist()
        elif isinstance(resolution, Sequence) or isinstance(resolution, np.ndarray):
            if len(resolution) != n:
                raise ValueError(f"measurement: resolution must have {n} entries (one per joint, rad), got {resolution!r}")
            res = [_nonneg(r, "resolution") for r in resolution]
        else:
            res = [_nonneg(resolution, "resolution")] * n
        self.resolution = res
        self.resolution_spec = resolution if isinstance(resolution, str) else list(res)
        self.noise_std = _nonneg(noise_std, "noise_std")
        if not isinstance(delay, (bool, np.bool_)):
            raise ValueError(f"measurement: delay must be true or false, got {delay!r}")
        self.delay = bool(delay)
        if velocity not in VELOCITY_MODES:
            raise ValueError(f"measurement: velocity must be one of {list(VELOCITY_MODES)}, got {velocity!r}")
        self.velocity = velocity
        self.velocity_noise_std = _nonneg(velocity_noise_std, "velocity_noise_std")
        self.ideal = bool(ideal)
        self._previous: np.ndarray | None = None
        self._last: np.ndarray | None = None

    @classmethod
    def ideal_model(cls, n: int) -> Measurement:
        """The exact readings sensor faults act on when the env has no measurement spec."""
        return cls(n, resolution=0.0, velocity="exact", ideal=True)

    @property
    def measures_velocity(self) -> bool:
        """Whether the observation's qd slot holds a velocity reading."""
        return self.velocity != "none"

    def to_spec(self) -> dict[str, Any] | None:
        if self.ideal:
            return None
        return {"resolution": self.resolution_spec, "noise_std": self.noise_std, "delay": self.delay,
                "velocity": self.velocity, "velocity_noise_std": self.velocity_noise_std}

    def reset(self) -> None:
        self._previous = None
        self._last = None

    # -- the chain -----------------------------------------------------------------

    def _sample(self, t: float, q: list[float], qd: list[float], rng: np.random.Generator,
                sensor_faults: Sequence[Any]) -> tuple[list[float], list[float]]:
        """This step's readings ``y_k`` (positions, velocities), before the delay."""
        n = self.n
        ym = [d * round(x / d) if d > 0.0 else x for x, d in zip(q, self.resolution)]
        if self.noise_std:
            w = rng.standard_normal(n).tolist()
            ym = [y + self.noise_std * e for y, e in zip(ym, w)]
        if self.velocity == "none":
            vm = [0.0] * n
        elif self.velocity == "tachometer" and self.velocity_noise_std:
            w = rng.standard_normal(n).tolist()
            vm = [v + self.velocity_noise_std * e for v, e in zip(qd, w)]
        else:
            vm = list(qd)
        for f in sensor_faults:
            if f.channel == "q":
                f.corrupt(t, ym)
            elif self.velocity != "none":
                f.corrupt(t, vm)
        return ym, vm

    def observe(self, true_obs: np.ndarray, t: float, rng: np.random.Generator,
                sensor_faults: Sequence[Any], *, diverged: bool = False) -> np.ndarray:
        """The observation the controller gets: ``true_obs`` with q and qd replaced by
        the readings (a new array; the reference part is copied).  On a diverged step
        the last observation is returned again (a copy; nothing is sampled)."""
        n = self.n
        if diverged and self._last is not None:
            return self._last.copy()
        ym, vm = self._sample(t, true_obs[:n].tolist(), true_obs[n : 2 * n].tolist(), rng, sensor_faults)
        y = np.array(ym + vm)
        if self.delay:
            previous = self._previous
            self._previous = y
            if previous is not None:
                y = previous
        obs = true_obs.copy()
        obs[: 2 * n] = y
        self._last = obs
        return obs.copy()


def make_measurement(spec: Any, n: int) -> Measurement | None:
    """``None`` (full state), a spec mapping (see the module docstring) or a
    :class:`Measurement`."""
    if spec is None:
        return None
    if isinstance(spec, Measurement):
        if spec.n != n:
            raise ValueError(f"measurement: the model is for {spec.n} joints, the env has {n}")
        return spec
    if not isinstance(spec, Mapping):
        raise ValueError(f"measurement must be None or a JSON object with fields {list(_FIELDS)}, got {spec!r}")
    unknown = sorted(set(spec) - set(_FIELDS))
    if unknown:
        raise ValueError(f"measurement: unknown field(s) {unknown}; allowed fields: {list(_FIELDS)}")
    return Measurement(n, **spec)
