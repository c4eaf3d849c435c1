"""A seeded distribution of fault and disturbance scenarios.

Used by :class:`envs.wrappers.RandomScenarioWrapper` (RL training), by the tuning
search and by the robustness sweeps.  Every draw is a plain dict of JSON specs
(``{"faults": [...], "disturbances": [...]}``), so a scenario can be stored,
hashed and re-run with ``gym.make(..., faults=..., disturbances=...)``.

The default distribution (:data:`DEFAULT_DISTRIBUTION`; any key can be
overridden, e.g. from a YAML file):

| key | default | meaning |
|-----|---------|---------|
| n_faults_probs | [0.1, 0.6, 0.3] | P(0, 1, 2 simultaneous faults) |
| fault_type_probs | gain 0.35, bias 0.25, stuck 0.15, intermittent 0.15, paper_phi1 0.10 | fault type |
| gain_range | [0.1, 0.9] | remaining effectiveness Gamma, uniform |
| bias_range | [-30, 30] | bias torque, N*m, uniform |
| onset_range | [0.1, 0.8] | onset as a fraction of the episode, uniform |
| abrupt_prob | 0.5 | P(abrupt); else incipient with rate ~ U(rate_range) |
| rate_range | [0.2, 5.0] | incipient development rate iota of (4), 1/s (low >= 0.001: drawn rates are rounded to 1e-3 and (4) needs iota > 0) |
| end_prob | 0.2 | P(the fault recovers) after U(duration_range) s |
| fault_duration_range | [1.0, 10.0] | s |
| period_range, duty_range | [0.5, 5.0], [0.2, 0.8] | intermittent windows, s and fraction |
| paper_load_prob | 1.0 | P(the paper's load (69) is on) |
| sine_prob, sine_amplitude_range, sine_frequency_range | 0.5, [0, 5] N*m, [0.1, 2] Hz | a sinusoidal torque on a random joint |
| random_prob, random_std_range, random_bandwidth_range | 0.3, [0, 3] N*m, [0.5, 5] Hz | band-limited noise on a random joint |
| payload_prob, payload_mass_range | 0.3, [0, 3] kg | a payload change at a random onset |
| sensor_bias_range | [-0.05, 0.05] | sensor_bias value, rad (position reading) |
| sensor_drift_range | [-0.01, 0.01] | sensor_drift slope, rad/s |
| partial_saturation_fraction_range | [0.1, 0.9] | partial_saturation fraction of the range (declared by the type) |
| dead_zone_width_range | [0.0, 10.0] | dead_zone half-width, N*m (declared by the type) |

Sensor faults (``sensor_bias``, ``sensor_drift``, ``sensor_freeze``, ``sensor_dropout``,
:class:`envs.effects.SensorFault`) are drawn only when ``fault_type_probs`` gives them a
probability (the default does not, so the default sweep is unchanged); they act on the
position reading, with the onset, abrupt/incipient rate and recovery drawn as for the
actuator faults (freeze and dropout are abrupt; dropout windows use ``period_range`` and
``duty_range``).  Without a measurement model on the env they corrupt otherwise exact
readings (:mod:`envs.measurement`).

Joints are uniform over the active joints (phi_1 is always on joint 1).

Each fault type draws its own fields (its ``sample`` in :mod:`envs.effects`).  The
actuator faults ``partial_saturation`` (fraction ~ U(``partial_saturation_fraction_range``),
default [0.1, 0.9]) and ``dead_zone`` (width ~ U(``dead_zone_width_range``), default
[0, 10] N*m) have probability 0 by default (so the default sweep is unchanged); give
them one in ``fault_type_probs`` to draw them, e.g.
``{"fault_type_probs": {"gain": 0.3, "bias": 0.2, "stuck": 0.1, "intermittent": 0.1,
"paper_phi1": 0.1, "partial_saturation": 0.1, "dead_zone": 0.1}}``.
"""

from __future__ import annotations

import copy
import json
import math
from collections.abc import Mapping
from typing import Any

import numpy as np

from .effects import FAULT_TYPES, PAYLOAD_MAX_KG, SENSOR_FAULT_TYPES

__all__ = ["ScenarioSampler", "DEFAULT_DISTRIBUTION", "scenario_id"]

#: The fault types the sampler can draw, each by its ``sample`` (envs.effects).
_SAMPLED = {**FAULT_TYPES, **SENSOR_FAULT_TYPES}

DEFAULT_DISTRIBUTION: dict[str, Any] = {
    "n_faults_probs": [0.1, 0.6, 0.3],
    "fault_type_probs": {"gain": 0.35, "bias": 0.25, "stuck": 0.15, "intermittent": 0.15, "paper_phi1": 0.10},
    "gain_range": [0.1, 0.9],
    "bias_range": [-30.0, 30.0],
    "onset_range": [0.1, 0.8],
    "abrupt_prob": 0.5,
    "rate_range": [0.2, 5.0],
    "end_prob": 0.2,
    "fault_duration_range": [1.0, 10.0],
    "period_range": [0.5, 5.0],
    "duty_range": [0.2, 0.8],
    "paper_load_prob": 1.0,
    "sine_prob": 0.5,
    "sine_amplitude_range": [0.0, 5.0],
    "sine_frequency_range": [0.1, 2.0],
    "random_prob": 0.3,
    "random_std_range": [0.0, 3.0],
    "random_bandwidth_range": [0.5, 5.0],
    "payload_prob": 0.3,
    "payload_mass_range": [0.0, 3.0],
    "sensor_bias_range": [-0.05, 0.05],
    "sensor_drift_range": [-0.01, 0.01],
}
#: The keys of the types that declare their own (``distribution`` in envs.effects):
#: ranges of the types the default draws with probability 0.
_TYPE_BOUNDS: dict[str, tuple[float | None, float | None]] = {}
for _cls in _SAMPLED.values():
    for _key, (_default, _bounds) in _cls.distribution.items():
        DEFAULT_DISTRIBUTION[_key] = list(_default)
        _TYPE_BOUNDS[_key] = _bounds

_FAULT_TYPES = tuple(_SAMPLED)


class _Draw:
    """What a type's ``sample`` reads: the drawn joint, onset, rate and end, ``u(key)``
    (uniform on a range of the distribution) and the generator."""

    def __init__(self, rng, distribution, joint, onset, rate, end):
        self.rng, self._d = rng, distribution
        self.joint, self.onset, self.rate, self.end = joint, onset, rate, end

    def u(self, key: str) -> float:
        return float(self.rng.uniform(*self._d[key]))


def _check_prob(value: Any, key: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not 0.0 <= float(value) <= 1.0:
        raise ValueError(f"scenario distribution: {key} must be a probability in [0, 1], got {value!r}")
    return float(value)


def _check_range(value: Any, key: str, lo: float | None = None, hi: float | None = None) -> list[float]:
    ok = isinstance(value, (list, tuple)) and len(value) == 2 and all(
        isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) for v in value
    )
    if not ok or value[0] > value[1]:
        raise ValueError(f"scenario distribution: {key} must be [low, high] with low <= high, got {value!r}")
    if (lo is not None and value[0] < lo) or (hi is not None and value[1] > hi):
        raise ValueError(f"scenario distribution: {key} must lie within [{lo}, {hi}], got {value!r}")
    return [float(value[0]), float(value[1])]


def _check_probs(value: Any, key: str, n: int | None = None) -> list[float]:
    if not isinstance(value, (list, tuple)) or (n is not None and len(value) != n) or not value:
        raise ValueError(f"scenario distribution: {key} must be a list of probabilities, got {value!r}")
    probs = [_check_prob(v, key) for v in value]
    if abs(sum(probs) - 1.0) > 1e-9:
        raise ValueError(f"scenario distribution: {key} must sum to 1, got {value!r}")
    return probs


class ScenarioSampler:
    """Draws fault and disturbance scenarios from a documented distribution.

    Parameters
    ----------
    distribution : mapping, optional
        Overrides of :data:`DEFAULT_DISTRIBUTION` (unknown keys raise ``ValueError``).

    Example:
        >>> s = ScenarioSampler({"n_faults_probs": [0, 1, 0]})
        >>> scen = s.sample(np.random.default_rng(0), duration=40.0, active_joints=3)
        >>> len(scen["faults"])
        1
    """

    def __init__(self, distribution: Mapping[str, Any] | None = None):
        dist = copy.deepcopy(DEFAULT_DISTRIBUTION)
        if distribution is not None:
            if not isinstance(distribution, Mapping):
                raise ValueError(f"scenario distribution must be a mapping, got {distribution!r}")
            unknown = sorted(set(distribution) - set(dist))
            if unknown:
                raise ValueError(f"scenario distribution: unknown key(s) {unknown}; allowed: {sorted(dist)}")
            for k, v in distribution.items():
                dist[k] = copy.deepcopy(v)
        dist["n_faults_probs"] = _check_probs(dist["n_faults_probs"], "n_faults_probs")
        ftp = dist["fault_type_probs"]
        if not isinstance(ftp, Mapping) or set(ftp) - set(_FAULT_TYPES):
            raise ValueError(
                f"scenario distribution: fault_type_probs must map fault types {list(_FAULT_TYPES)} to probabilities, got {ftp!r}"
            )
        self._fault_types = list(ftp)
        self._fault_probs = _check_probs([ftp[k] for k in self._fault_types], "fault_type_probs")
        for key in ("abrupt_prob", "end_prob", "paper_load_prob", "sine_prob", "random_prob", "payload_prob"):
            dist[key] = _check_prob(dist[key], key)
        bounds = {"gain_range": (0.0, 1.0), "onset_range": (0.0, 1.0), "duty_range": (0.0, 1.0),
                  "rate_range": (0.001, None), "fault_duration_range": (0.0, None), "period_range": (1e-6, None),
                  "sine_amplitude_range": (None, None), "sine_frequency_range": (0.0, None),
                  "random_std_range": (0.0, None), "random_bandwidth_range": (1e-6, None),
                  "payload_mass_range": (0.0, PAYLOAD_MAX_KG), "bias_range": (None, None),
                  "sensor_bias_range": (None, None), "sensor_drift_range": (None, None), **_TYPE_BOUNDS}
        for key, (lo, hi) in bounds.items():
            dist[key] = _check_range(dist[key], key, lo, hi)
        self.distribution = dist

    def sample(self, rng: np.random.Generator, *, duration: float, active_joints: int = 3) -> dict[str, list]:
        """One scenario: ``{"faults": [specs], "disturbances": [specs]}``."""
        d = self.distribution
        u = lambda key: float(rng.uniform(*d[key]))  # noqa: E731
        n_faults = int(rng.choice(len(d["n_faults_probs"]), p=d["n_faults_probs"]))
        faults = []
        for _ in range(n_faults):
            kind = self._fault_types[int(rng.choice(len(self._fault_types), p=self._fault_probs))]
            joint = int(rng.integers(1, active_joints + 1)) if _SAMPLED[kind].sample_joint else 1
            onset = round(u("onset_range") * duration, 3)
            end = None
            if rng.uniform() < d["end_prob"]:
                # at least 1 ms after the onset (a fault needs end > onset; a duration range
                # reaching 0 would otherwise give end == onset after the rounding)
                end = round(onset + max(u("fault_duration_range"), 1e-3), 3)
            rate = None if rng.uniform() < d["abrupt_prob"] else round(u("rate_range"), 3)
            faults.append(_SAMPLED[kind].sample(_Draw(rng, d, joint, onset, rate, end)))
        disturbances = []
        if rng.uniform() < d["paper_load_prob"]:
            disturbances.append({"type": "paper_load", "scale": 1.0})
        if rng.uniform() < d["sine_prob"]:
            disturbances.append({"type": "sine", "joint": int(rng.integers(1, active_joints + 1)),
                                 "amplitude": round(u("sine_amplitude_range"), 3),
                                 "frequency": round(u("sine_frequency_range"), 3),
                                 "phase": round(float(rng.uniform(0, 2 * math.pi)), 3)})
        if rng.uniform() < d["random_prob"]:
            disturbances.append({"type": "random", "joint": int(rng.integers(1, active_joints + 1)),
                                 "std": round(u("random_std_range"), 3),
                                 "bandwidth": round(u("random_bandwidth_range"), 3)})
        if rng.uniform() < d["payload_prob"]:
            disturbances.append({"type": "payload", "mass": round(u("payload_mass_range"), 3),
                                 "com": [0.0, 0.0, 0.1], "onset": round(u("onset_range") * duration, 3)})
        return {"faults": faults, "disturbances": disturbances}


def scenario_id(scenario: Mapping[str, Any]) -> str:
    """A short stable hash of a scenario spec (canonical JSON, SHA-256)."""
    import hashlib

    text = json.dumps(scenario, sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(text.encode()).hexdigest()[:16]
