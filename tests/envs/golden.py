"""Golden trajectories of the env: SHA-256 of every step's output, recorded with the code
of main at dc07dac (the generic step and the generated fast step of the former
``envs/fast_step.py``, which were bit-identical), for every built-in effect type, the
frictions, sensor faults and measurement models, clipping, a divergence, multi-rate
stepping, user-defined effects and effects added mid-episode.

``tests/envs/test_golden.py`` replays each case and compares with ``golden.json``.
Re-record (only when a change of numbers is intended and explained) with
``.venv/bin/python tests/envs/golden.py --record``.
"""

from __future__ import annotations

import hashlib
import json
import math
import sys
from pathlib import Path

import numpy as np

GOLDEN = Path(__file__).with_name("golden.json")

EVERY_FAULT = [
    {"type": "paper_phi1", "joint": 1, "onset": 0.05, "rate": 20.0},
    {"type": "gain", "joint": 2, "value": 0.4, "onset": 0.08, "rate": None, "end": 0.2},
    {"type": "bias", "joint": 3, "value": -3.0, "onset": 0.02, "rate": 5.0},
    {"type": "stuck", "joint": 2, "onset": 0.25, "end": 0.3},
    {"type": "intermittent", "joint": 1, "kind": "gain", "value": 0.5, "period": 0.03, "duty": 0.4, "onset": 0.1},
]
EVERY_DISTURBANCE = [
    {"type": "paper_load"},
    {"type": "constant", "joint": 1, "value": 2.0},
    {"type": "sine", "joint": 2, "amplitude": 3.0, "frequency": 2.0},
    {"type": "step", "joint": 3, "value": -1.5, "onset": 0.1},
    {"type": "impulse", "joint": 1, "value": 20.0, "onset": 0.15, "duration": 0.01},
    {"type": "random", "joint": 2, "std": 2.0, "bandwidth": 5.0},
    {"type": "payload", "mass": 2.0, "onset": 0.12},
]
SENSOR_FAULTS = [
    {"type": "sensor_bias", "joint": 1, "value": 0.01, "onset": 0.05, "rate": 10.0},
    {"type": "sensor_drift", "joint": 2, "slope": 0.02, "onset": 0.1},
    {"type": "sensor_freeze", "joint": 3, "onset": 0.15, "end": 0.2},
    {"type": "sensor_dropout", "joint": 1, "period": 0.04, "duty": 0.5, "onset": 0.2},
]


def _single(spec):
    return {"faults": [spec], "disturbances": None}


#: name -> (env kwargs, steps, action scale, reset seed)
CASES: dict[str, tuple[dict, int, float, int]] = {
    "defaults": ({}, 300, 10.0, 0),
    "paper_faults": ({"faults": "paper", "duration": 40.0}, 200, 10.0, 0),
    "every_effect_3": ({"faults": EVERY_FAULT, "disturbances": EVERY_DISTURBANCE, "duration": 0.35}, 350, 20.0, 3),
    "every_effect_6": ({"active_joints": 6, "faults": EVERY_FAULT, "disturbances": EVERY_DISTURBANCE,
                        "duration": 0.35}, 350, 20.0, 3),
    "gain_incipient": (_single({"type": "gain", "joint": 2, "value": 0.15, "onset": 0.05, "rate": 8.0, "end": 0.25}),
                       300, 10.0, 0),
    "bias_abrupt": (_single({"type": "bias", "joint": 1, "value": 12.0, "onset": 0.1}), 300, 10.0, 0),
    "phi1_abrupt": (_single({"type": "paper_phi1", "joint": 1, "onset": 0.0, "scale": 2.0}), 300, 10.0, 0),
    "stuck": (_single({"type": "stuck", "joint": 3, "onset": 0.1, "end": 0.2}), 300, 10.0, 0),
    "intermittent_bias": (_single({"type": "intermittent", "joint": 2, "kind": "bias", "value": -8.0, "period": 0.05,
                                   "duty": 0.3, "onset": 0.02, "end": 0.25}), 300, 10.0, 0),
    "paper_load_scaled": ({"disturbances": [{"type": "paper_load", "scale": 3.0}]}, 300, 10.0, 0),
    "constant": ({"disturbances": [{"type": "constant", "joint": 3, "value": -4.0}]}, 300, 10.0, 0),
    "sine": ({"disturbances": [{"type": "sine", "joint": 1, "amplitude": 5.0, "frequency": 7.0, "phase": 0.3}]},
             300, 10.0, 0),
    "step": ({"disturbances": [{"type": "step", "joint": 2, "value": 6.0, "onset": 0.1, "end": 0.2}]}, 300, 10.0, 0),
    "impulse": ({"disturbances": [{"type": "impulse", "joint": 3, "value": 30.0, "onset": 0.1, "duration": 0.02}]},
                300, 10.0, 0),
    "random_seed5": ({"disturbances": [{"type": "random", "joint": 1, "std": 3.0, "bandwidth": 2.0}]}, 300, 10.0, 5),
    "random_seed6_6j": ({"active_joints": 6, "disturbances": [{"type": "random", "joint": 5, "std": 1.0}]},
                        300, 10.0, 6),
    "payload": ({"disturbances": [{"type": "payload", "mass": 3.0, "com": [0.0, 0.05, 0.1], "onset": 0.1}]},
                300, 10.0, 0),
    "friction_toolbox": ({"friction": "toolbox", "faults": EVERY_FAULT}, 300, 10.0, 0),
    "friction_toolbox_6j": ({"active_joints": 6, "friction": {"type": "toolbox", "scale": 2.0}}, 300, 10.0, 0),
    "friction_paper_plus": ({"friction": {"type": "paper", "joint3_viscous_sign": 1.0}}, 300, 10.0, 0),
    "friction_none": ({"friction": None, "disturbances": None}, 300, 10.0, 0),
    "sensor_faults": ({"faults": SENSOR_FAULTS + EVERY_FAULT[:2], "duration": 0.3}, 300, 10.0, 1),
    "measurement_encoders": ({"measurement": {}, "faults": EVERY_FAULT}, 300, 10.0, 0),
    "measurement_full": ({"measurement": {"noise_std": 1e-4, "delay": True, "velocity": "tachometer"},
                          "faults": SENSOR_FAULTS}, 300, 10.0, 2),
    "puma_limits_clipping": ({"action_limits": "puma", "faults": EVERY_FAULT}, 300, 150.0, 0),
    "multirate": ({"control_dt": 2e-3, "physics_dt": 5e-4, "faults": EVERY_FAULT,
                   "disturbances": EVERY_DISTURBANCE, "duration": 0.6}, 300, 10.0, 3),
    "init_noise": ({"init_qpos_noise": 0.01, "init_qvel_noise": 0.1, "faults": EVERY_FAULT}, 300, 10.0, 9),
    "literal_reference": ({"reference": "literal", "faults": EVERY_FAULT}, 300, 10.0, 0),
}


def _scalar(x) -> bytes:
    """A scalar's bits, the same for a Python float and a numpy float64 (the generic and
    the generated step of dc07dac returned one or the other for the reward's terms)."""
    if isinstance(x, (float, np.floating)):
        return float(x).hex().encode()
    return repr(x).encode()


def _digest(h, out) -> None:
    if isinstance(out, tuple) and len(out) == 2:  # reset
        obs, info = out
        rest = ()
    else:
        obs, *rest, info = out
    h.update(np.asarray(obs, dtype=np.float64).tobytes())
    for x in rest:
        h.update(_scalar(x))
    for key in sorted(info):
        v = info[key]
        h.update(key.encode())
        if isinstance(v, np.ndarray):
            h.update(v.dtype.str.encode() + v.tobytes())
        else:
            h.update(_scalar(v))


def _actions(n: int, steps: int, scale: float, seed: int = 11) -> np.ndarray:
    rng = np.random.default_rng(seed)
    base = np.array([0.0, 35.0, 5.0, 0.0, 0.0, 0.0])[:n]
    return base + scale * rng.standard_normal((steps, n))


def roll(env, steps: int, scale: float, seed: int, actions=None) -> str:
    """SHA-256 over the reset and every step's output (stops at the episode's end)."""
    h = hashlib.sha256()
    _digest(h, env.reset(seed=seed))
    for a in (_actions(env.active_joints, steps, scale) if actions is None else actions):
        out = env.step(a)
        _digest(h, out)
        if out[2] or out[3]:
            h.update(b"end")
            break
    return h.hexdigest()


def case_hash(name: str) -> str:
    from puma560.envs.puma560_env import Puma560Env

    kwargs, steps, scale, seed = CASES[name]
    return roll(Puma560Env(**kwargs), steps, scale, seed)


def special_hashes() -> dict[str, str]:
    """The cases that are not just kwargs: divergence, user effects, effects added later."""
    from puma560.envs.effects import BiasFault, Disturbance, GainFault
    from puma560.envs.puma560_env import Puma560Env

    out = {}
    env = Puma560Env(faults=None, duration=5.0)
    out["divergence"] = roll(env, 0, 0.0, 0, actions=np.tile([3000.0, -3000.0, 800.0], (2000, 1)))

    env = Puma560Env(faults=[BiasFault(2, value=lambda t, q, qd, tau: 3.0 * math.sin(q[0]) - 0.1 * tau[1],
                                       onset=0.05, rate=4.0)])
    out["bias_callable"] = roll(env, 300, 10.0, 0)

    class HalfGain(GainFault):  # a user subclass with its own apply
        def apply(self, t, q, qd, tau):
            super().apply(t, q, qd, tau)
            tau[self.index] *= 0.5

    class Spring(Disturbance):  # a user disturbance
        type = "spring"

        def __init__(self, joint, k):
            self.joint, self.k = joint, k

        def torque(self, t, q, qd, out):
            out[self.index] -= self.k * q[self.index]

        def to_spec(self):
            return {"type": self.type, "joint": self.joint, "k": self.k}

    env = Puma560Env(faults=[EVERY_FAULT[0], HalfGain(joint=3, value=0.8, onset=0.1), EVERY_FAULT[2]],
                     disturbances=[{"type": "paper_load"}, Spring(2, 20.0), {"type": "sine", "joint": 2,
                                                                                "amplitude": 1.0, "frequency": 3.0}])
    out["user_effects"] = roll(env, 300, 10.0, 0)

    env = Puma560Env(faults=None, duration=0.3,
                     reference=lambda t: ([0.1 * t, -0.2, 0.0], [0.1, 0.0, 0.0], [0.0, 0.0, 0.0]))
    h = hashlib.sha256()
    _digest(h, env.reset(seed=0))
    added = None
    for k, a in enumerate(_actions(3, 300, 10.0)):
        if k == 50:
            added = env.add_effect({"type": "gain", "joint": 1, "value": 0.5, "onset": 0.1})
            env.set_friction("toolbox")
        if k == 200:
            env.remove_effect(added)
        if k == 250:
            env.reference = "paper"
        _digest(h, env.step(a))
    _digest(h, env.reset(seed=4))
    for a in _actions(3, 100, 10.0, seed=3):
        _digest(h, env.step(a))
    out["added_later"] = h.hexdigest()

    # two episodes on one env (the effects' per-episode state is reset)
    env = Puma560Env(faults=EVERY_FAULT, disturbances=EVERY_DISTURBANCE, duration=0.3)
    h = hashlib.sha256()
    for seed in (1, 2):
        h.update(roll(env, 300, 15.0, seed).encode())
    out["two_episodes"] = h.hexdigest()
    return out


def sampler_hash() -> str:
    """SHA-256 of 1000 scenarios of envs.ScenarioSampler (the default distribution and one
    with every sensor fault), as JSON in the order the sampler writes the keys."""
    from puma560.envs.scenarios import ScenarioSampler

    out = []
    for dist in (None, {"fault_type_probs": {"gain": 0.2, "sensor_bias": 0.2, "sensor_drift": 0.2,
                                             "sensor_freeze": 0.2, "sensor_dropout": 0.2}}):
        s = ScenarioSampler(dist)
        rng = np.random.default_rng(5)
        for k in range(500):
            out.append(s.sample(rng, duration=40.0, active_joints=3 if k % 2 else 6))
    return hashlib.sha256(json.dumps(out).encode()).hexdigest()


def all_hashes() -> dict[str, str]:
    out = {name: case_hash(name) for name in CASES}
    out.update(special_hashes())
    out["sampler"] = sampler_hash()
    return out


if __name__ == "__main__":
    hashes = all_hashes()
    if "--record" in sys.argv:
        GOLDEN.write_text(json.dumps(hashes, indent=1, sort_keys=True) + "\n")
        print(f"recorded {len(hashes)} cases in {GOLDEN}")
    else:
        golden = json.loads(GOLDEN.read_text())
        bad = [k for k in golden if hashes.get(k) != golden[k]]
        print("differ:", bad or "none")
        sys.exit(1 if bad else 0)
