"""The env's contract (issue 2, section 3, and the class docstring of envs.Puma560Env)."""

from __future__ import annotations

import ast
import inspect
import math
import re
import subprocess
import sys
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest

from puma560 import envs
from puma560.envs import GENEROUS_TORQUE_LIMITS, PUMA_TORQUE_LIMITS, Puma560Env, split_observation
from puma560.envs.effects import Disturbance

ROOT = Path(__file__).resolve().parents[2]
W = math.pi / 5.0  # (70) read as cos(pi t / 5): a 10 s period (envs/reference.py)

INFO_KEYS = {"t", "tracking_error", "commanded_torque", "applied_torque", "fault_torque", "friction_torque",
             "disturbance_torque", "fault_profile", "fault_active", "action_clipped", "diverged",
             "divergence_cause", "reward_tracking", "reward_torque"}  # issue 2, section 3 "Info" / the docstring's Info section


def paper_reference(t, w=W):
    """(70): q_d = [cos(wt) - 1, cos(wt + pi/2), sin(wt + pi/2) - 1] and its derivatives."""
    a = w * t
    q = [math.cos(a) - 1, math.cos(a + math.pi / 2), math.sin(a + math.pi / 2) - 1]
    qd = [-w * math.sin(a), -w * math.sin(a + math.pi / 2), w * math.cos(a + math.pi / 2)]
    qdd = [-w * w * math.cos(a), -w * w * math.cos(a + math.pi / 2), -w * w * math.sin(a + math.pi / 2)]
    return np.array(q), np.array(qd), np.array(qdd)


# --------------------------------------------------------------------------- checkers


# Narrow, justified filters: the action is a joint torque in N*m by design (issue 2, section 3
# "Action"), not a normalised [-1, 1] box; the observation (joint states) is unbounded; and the
# spaces are float64 as the issue specifies.  Every other warning still fails the test.
CHECKER_FILTERS = [
    pytest.mark.filterwarnings("ignore:.*For Box action spaces, we recommend using a symmetric and normalized space"),
    pytest.mark.filterwarnings("ignore:.*A Box observation space minimum value is -infinity"),
    pytest.mark.filterwarnings("ignore:.*A Box observation space maximum value is infinity"),
    pytest.mark.filterwarnings("ignore:We recommend you to use a symmetric and normalized Box action space"),
    pytest.mark.filterwarnings("ignore:Your action space has dtype float64, we recommend using np.float32"),
]


def _with_filters(fn):
    for mark in CHECKER_FILTERS:
        fn = mark(fn)
    return fn


@_with_filters
@pytest.mark.parametrize("env_id", sorted(envs.ENV_IDS))
def test_gymnasium_check_env(env_id):
    from gymnasium.utils.env_checker import check_env

    env = gym.make(env_id, duration=0.05)
    check_env(env.unwrapped)  # includes rendering in every render mode of the metadata
    env.close()


@_with_filters
@pytest.mark.parametrize("env_id", sorted(envs.ENV_IDS))
def test_sb3_check_env(env_id):
    from stable_baselines3.common.env_checker import check_env

    env = gym.make(env_id, duration=0.05)
    check_env(env.unwrapped, warn=True, skip_render_check=True)
    env.close()


def test_registered_ids_and_their_effects():
    """Puma560-v0: friction (68) + load (69); Puma560Fault-v0: the same + the faults (71)."""
    normal = gym.make("Puma560-v0").unwrapped.effect_specs()
    fault = gym.make("Puma560Fault-v0").unwrapped.effect_specs()
    assert normal["friction"]["type"] == "paper_friction" and fault["friction"] == normal["friction"]
    assert [d["type"] for d in normal["disturbances"]] == ["paper_load"] == [d["type"] for d in fault["disturbances"]]
    assert normal["faults"] == []
    # (71): phi_1 on joint 1 from 20 s; Gamma_2 = 0.15 (-0.85 tau_2) and Gamma_3 = 0.7 (-0.3 tau_3) from 30 s
    assert [(f["type"], f["joint"], f.get("value"), f["onset"], f["rate"]) for f in fault["faults"]] == [
        ("paper_phi1", 1, None, 20.0, None), ("gain", 2, 0.15, 30.0, None), ("gain", 3, 0.7, 30.0, None)]


# --------------------------------------------------------------------------- determinism

TRAJECTORY_SRC = '''
import hashlib, numpy as np, gymnasium as gym, envs
def trajectory(seed):
    env = gym.make("Puma560Fault-v0", duration=0.2, init_qpos_noise=0.01, init_qvel_noise=0.01,
                   disturbances=["paper_load", {"type": "random", "joint": 2, "std": 1.0, "bandwidth": 5.0}][1:]
                   + [{"type": "paper_load"}],
                   faults=[{"type": "bias", "joint": 1, "value": 3.0, "onset": 0.05, "rate": 20.0}])
    obs, _ = env.reset(seed=seed)
    env.action_space.seed(seed)
    rows = [obs]
    for _ in range(200):
        obs, r, term, trunc, info = env.step(env.action_space.sample() * 1e-3)
        rows.append(np.r_[obs, r, info["applied_torque"], info["disturbance_torque"]])
        if term or trunc:
            break
    return np.concatenate(rows)
'''
_ns: dict = {}
exec(TRAJECTORY_SRC, _ns)
trajectory = _ns["trajectory"]


def test_same_seed_bit_identical_and_other_seed_differs():
    a, b, c = trajectory(5), trajectory(5), trajectory(6)
    assert np.array_equal(a, b)
    assert a.shape == c.shape and not np.array_equal(a, c)


def test_bit_identical_across_processes():
    code = TRAJECTORY_SRC + "\nprint(hashlib.sha256(trajectory(5).tobytes()).hexdigest())\n"
    out = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, check=True,
                         env={"PYTHONPATH": str(ROOT), "PATH": "/usr/bin:/bin"})
    import hashlib

    assert out.stdout.strip() == hashlib.sha256(trajectory(5).tobytes()).hexdigest()


def test_observations_never_share_memory():
    """dm_control's suite test: consecutive observations (and info arrays) are fresh arrays."""
    env = gym.make("Puma560Fault-v0", duration=0.01)
    prev, info_prev = env.reset(seed=0)
    for _ in range(5):
        obs, _, _, _, info = env.step(np.zeros(3))
        assert not np.may_share_memory(obs, prev)
        for key in ("applied_torque", "tracking_error"):
            assert not np.may_share_memory(obs, info[key])
        prev = obs
    obs2, _ = env.reset(seed=0)
    assert not np.may_share_memory(obs2, prev)


# --------------------------------------------------------------------------- start, reference, timing


def test_start_state_is_on_the_reference():
    """q(0) = q_d(0), qd(0) = qd_d(0) (issue 2, section 3 "Start") for (70)."""
    env = gym.make("Puma560-v0")
    obs, info = env.reset(seed=0)
    f = split_observation(obs)
    q_d, qd_d, qdd_d = paper_reference(0.0)
    np.testing.assert_array_equal(f["q"], f["q_d"])
    np.testing.assert_array_equal(f["qd"], f["qd_d"])
    np.testing.assert_allclose(f["q_d"], q_d, atol=1e-15)  # [0, 0, 0]
    np.testing.assert_allclose(f["qd_d"], qd_d, atol=1e-15)  # [0, -pi/5, 0]
    np.testing.assert_allclose(f["qdd_d"], qdd_d, atol=1e-15)  # [-(pi/5)^2, 0, -(pi/5)^2]
    assert info["t"] == 0.0 and not info["diverged"]


@pytest.mark.parametrize("reading, w", [("paper", W), ("literal", 1.0 / (5.0 * math.pi))])
def test_reference_read_as_documented(reading, w):
    """(70) at t = 2.5 s (a quarter period of the pi t/5 reading: q_d = [-1, -1, -1]) and t = 5 s."""
    env = gym.make("Puma560-v0", reference=reading, control_dt=0.05, physics_dt=0.001, duration=5.0,
                   friction=None, disturbances=None)
    obs, _ = env.reset(seed=0)
    d = env.unwrapped.data
    for k in range(1, 101):
        f = split_observation(obs)  # a PD + bias hold keeps the arm near the reference
        action = d.qfrc_bias + 100.0 * (f["q_d"] - f["q"]) + 20.0 * (f["qd_d"] - f["qd"])
        obs, _, term, _, info = env.step(action)
        assert not term
        if k in (50, 100):
            t = info["t"]
            f = split_observation(obs)
            q_d, qd_d, qdd_d = paper_reference(t, w)
            np.testing.assert_allclose(f["q_d"], q_d, atol=1e-14)
            np.testing.assert_allclose(f["qd_d"], qd_d, atol=1e-14)
            np.testing.assert_allclose(f["qdd_d"], qdd_d, atol=1e-14)
            if reading == "paper" and k == 50:
                np.testing.assert_allclose(f["q_d"], [-1.0, -1.0, -1.0], atol=1e-14)


def test_reference_period_is_ten_seconds():
    ref = gym.make("Puma560-v0").unwrapped.reference
    for t in (0.3, 4.1):
        for a, b in zip(ref(t), ref(t + 10.0)):
            np.testing.assert_allclose(a, b, atol=1e-12)


def test_custom_reference_callable():
    def ref(t):
        return [0.1 * t, 0.0, 0.0], [0.1, 0.0, 0.0], [0.0, 0.0, 0.0]

    env = gym.make("Puma560-v0", reference=ref, duration=0.01)
    obs, _ = env.reset(seed=0)
    np.testing.assert_array_equal(split_observation(obs)["qd"], [0.1, 0.0, 0.0])
    obs, *_ = env.step(np.zeros(3))
    np.testing.assert_allclose(split_observation(obs)["q_d"], [1e-4, 0.0, 0.0], rtol=1e-12)


@pytest.mark.parametrize("duration, control_dt, physics_dt, steps", [
    (0.0123, 0.001, None, 12),   # round(12.3)
    (0.0127, 0.001, None, 13),   # round(12.7)
    (0.02, 0.004, 0.001, 5),     # 4 physics sub-steps per control step
])
def test_duration_truncates_at_rounded_step_count(duration, control_dt, physics_dt, steps):
    env = gym.make("Puma560-v0", duration=duration, control_dt=control_dt, physics_dt=physics_dt)
    env.reset(seed=0)
    base = env.unwrapped
    assert base.model.opt.timestep == (physics_dt or control_dt)
    for k in range(1, steps + 1):
        _, _, term, trunc, info = env.step(np.zeros(3))
        assert not term
        assert trunc == (k == steps), k
        assert info["t"] == pytest.approx(k * control_dt, abs=1e-15)
        assert base.data.time == pytest.approx(k * control_dt, abs=1e-12)  # all sub-steps were taken


# --------------------------------------------------------------------------- divergence


class NaNTorque(Disturbance):
    """A disturbance that turns NaN at ``onset``: the plant must not pass the NaN on."""

    type = "nan_after"

    def __init__(self, onset):
        self.onset = onset

    def torque(self, t, q, qd, out):
        if t >= self.onset:
            out[0] += math.nan

    def to_spec(self):
        return {"type": self.type, "onset": self.onset}


@pytest.mark.parametrize("kwargs, action, first_bad_step", [
    ({"action_limits": [1e12] * 3}, [1e12, -1e12, 1e12], 1),       # blow-up in the very first step
    ({"action_limits": [1e12] * 3}, None, 4),                        # ... and later (huge torque from step 4)
    ({"disturbances": [NaNTorque(onset=0.0045)]}, [0.0, 0.0, 0.0], 6),  # NaN from t_k = 0.005: step 6
    ({"divergence_velocity": 1e-3}, [0.0, 0.0, 0.0], 1),             # |qd2(0)| = pi/5 > 1e-3 rad/s
])
def test_divergence_terminates_with_finite_observation(kwargs, action, first_bad_step):
    env = gym.make("Puma560-v0", duration=0.05, **kwargs)
    prev, _ = env.reset(seed=0)
    for k in range(1, 11):
        a = action if action is not None else ([0.0] * 3 if k < first_bad_step else [1e12, -1e12, 1e12])
        obs, reward, term, trunc, info = env.step(np.array(a))
        assert np.all(np.isfinite(obs)) and np.isfinite(reward)
        if k < first_bad_step:
            assert not term and not info["diverged"], k
            prev = obs
            continue
        assert term and info["diverged"] and not trunc
        np.testing.assert_array_equal(obs, prev)  # the last finite observation
        assert isinstance(info["divergence_cause"], str) and info["divergence_cause"]
        break
    else:
        pytest.fail("no divergence detected")


@pytest.mark.parametrize("kernel", [True, False])
def test_divergence_cause_is_in_info(kernel, monkeypatch):
    """Issue 12, 8: MuJoCo's bad-state warning (printed on stderr) is also info["divergence_cause"],
    in the kernel and in the Python path; None on every step that did not diverge."""
    monkeypatch.setattr(envs.Puma560Env, "_kernel_enabled", kernel)
    env = envs.Puma560Env(duration=0.05, action_limits=[1e12] * 3)
    env.reset(seed=0)
    _, _, term, _, info = env.step(np.zeros(3))
    assert not term and info["divergence_cause"] is None
    _, _, term, _, info = env.step(np.array([1e12, -1e12, 1e12]))  # qacc ~ 1e12: MuJoCo resets the data
    assert term and info["diverged"]
    assert info["divergence_cause"].startswith("MuJoCo: Nan, Inf or huge value in QACC at DOF ")
    # a divergence MuJoCo does not see: the speed bound
    env = envs.Puma560Env(duration=0.05, divergence_velocity=1e-3)
    env.reset(seed=0)
    _, _, term, _, info = env.step(np.zeros(3))
    assert term and "beyond divergence_velocity=0.001 rad/s" in info["divergence_cause"]


def test_action_clipping_is_counted():
    env = gym.make("Puma560-v0", action_limits="puma", duration=0.01)
    env.reset(seed=0)
    _, _, _, _, info = env.step(np.array([200.0, 10.0, -100.0]))
    assert info["action_clipped"] == 2
    np.testing.assert_array_equal(info["commanded_torque"], [PUMA_TORQUE_LIMITS[0], 10.0, -PUMA_TORQUE_LIMITS[2]])
    _, _, _, _, info = env.step(np.array([1.0, 2.0, 3.0]))
    assert info["action_clipped"] == 0
    np.testing.assert_array_equal(info["commanded_torque"], [1.0, 2.0, 3.0])


# --------------------------------------------------------------------------- vector envs, 6 joints


@pytest.mark.parametrize("mode", ["sync", "async"])
def test_make_vec_matches_single_envs(mode):
    kwargs = dict(duration=0.05, disturbances=[{"type": "paper_load"}, {"type": "random", "joint": 1, "std": 2.0}])
    vec = gym.make_vec("Puma560Fault-v0", num_envs=2, vectorization_mode=mode, **kwargs)
    try:
        obs, _ = vec.reset(seed=[11, 12])
        singles = [gym.make("Puma560Fault-v0", **kwargs) for _ in range(2)]
        single_obs = [e.reset(seed=s)[0] for e, s in zip(singles, (11, 12))]
        np.testing.assert_array_equal(obs, np.stack(single_obs))
        actions = np.array([[1.0, 40.0, 2.0], [-1.0, 30.0, 0.5]])
        for _ in range(10):
            obs, rew, term, trunc, info = vec.step(actions)
            outs = [e.step(a) for e, a in zip(singles, actions)]
            np.testing.assert_array_equal(obs, np.stack([o[0] for o in outs]))
            np.testing.assert_array_equal(rew, [o[1] for o in outs])
            np.testing.assert_array_equal(info["disturbance_torque"], np.stack([o[4]["disturbance_torque"] for o in outs]))
        assert not np.array_equal(obs[0], obs[1])
    finally:
        vec.close()


def test_six_active_joints():
    env = gym.make("Puma560Fault-v0", active_joints=6, duration=0.01)
    obs, _ = env.reset(seed=0)
    assert env.observation_space.shape == (30,) and obs.shape == (30,)
    assert env.action_space.shape == (6,)
    np.testing.assert_array_equal(env.action_space.high, GENEROUS_TORQUE_LIMITS)
    f = split_observation(obs)
    np.testing.assert_array_equal(f["q_d"][3:], 0.0)  # joints 4-6 follow q_d = 0
    obs, _, term, _, info = env.step(np.zeros(6))
    assert not term and info["applied_torque"].shape == (6,)


# --------------------------------------------------------------------------- reward and docs


def test_reward_is_the_documented_formula():
    """r = -(w_e sum(e^2) + w_tau sum((tau / tau_puma)^2)), e = q - q_d after the step (docstring)."""
    env = gym.make("Puma560-v0", duration=0.01, tracking_weight=7.0, torque_weight=0.3, action_limits="puma")
    env.reset(seed=0)
    for action in ([50.0, -300.0, 20.0], [1.0, 2.0, 3.0]):
        obs, reward, _, _, info = env.step(np.array(action))
        f = split_observation(obs)
        e = f["q"] - f["q_d"]
        tau = np.clip(action, -PUMA_TORQUE_LIMITS[:3], PUMA_TORQUE_LIMITS[:3])
        np.testing.assert_array_equal(info["tracking_error"], e)
        assert info["reward_tracking"] == pytest.approx(-7.0 * np.sum(e**2), rel=1e-12)
        assert info["reward_torque"] == pytest.approx(-0.3 * np.sum((tau / PUMA_TORQUE_LIMITS[:3]) ** 2), rel=1e-12)
        assert reward == pytest.approx(info["reward_tracking"] + info["reward_torque"], rel=1e-12)
        assert set(info) == INFO_KEYS


def _documented_arguments() -> dict:
    """The class docstring's Arguments table as {name: default}."""
    doc = inspect.getdoc(Puma560Env)
    section = doc.split("## Arguments", 1)[1].split("##", 1)[0]
    documented = {}
    for line in section.splitlines():
        cells = [c.strip() for c in line.strip().strip("|").split("|")]
        if len(cells) < 3 or cells[0] in ("argument", "") or set(cells[0]) <= {"-"}:
            continue
        names = [n.strip() for n in cells[0].split(",")]
        values = ast.literal_eval(f"({cells[1]},)")
        assert len(values) == len(names), line
        documented.update(zip(names, values))
    return documented


def test_docstring_arguments_table_matches_signature():
    documented = _documented_arguments()
    params = inspect.signature(Puma560Env.__init__).parameters
    signature = {k: p.default for k, p in params.items() if k != "self"}
    assert set(documented) == set(signature)
    for name, value in documented.items():
        assert signature[name] == value, f"{name}: docstring {value!r}, signature {signature[name]!r}"
    # the Reward section's defaults, too
    doc = inspect.getdoc(Puma560Env)
    assert float(re.search(r"tracking_weight = ([0-9.e-]+)", doc).group(1)) == signature["tracking_weight"]
    assert float(re.search(r"torque_weight = ([0-9.e-]+)", doc).group(1)) == signature["torque_weight"]


def test_docstring_action_table_matches_limits():
    doc = inspect.getdoc(Puma560Env)
    table = doc.split("## Action space", 1)[1].split("##", 1)[0]
    for i, line in enumerate(l for l in table.splitlines() if re.match(r"\|\s*[0-2]\s*\|", l)):
        generous, puma = re.findall(r"\+-([0-9.]+)", line)
        assert float(generous) == GENEROUS_TORQUE_LIMITS[i] and float(puma) == PUMA_TORQUE_LIMITS[i]


def test_env_from_documented_defaults():
    documented = _documented_arguments()
    env = Puma560Env(**documented)
    default = Puma560Env()
    obs, _ = env.reset(seed=0)
    assert obs.shape == (15,) and env.max_steps == 40000 and env.physics_dt == 1e-3
    np.testing.assert_array_equal(env.action_space.high, GENEROUS_TORQUE_LIMITS[:3])
    assert env.effect_specs() == default.effect_specs()
    a, b = env.step(np.ones(3)), (default.reset(seed=0), default.step(np.ones(3)))[1]
    np.testing.assert_array_equal(a[0], b[0])
