"""The measurement model and the sensor faults (envs.measurement, envs.effects)."""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
import pytest

from puma560 import envs  # noqa: F401 - registers the ids
from puma560.envs.effects import TOOLBOX_FRICTION, make_fault
from puma560.envs.measurement import PUMA_ENCODER_RESOLUTION
from puma560.envs.puma560_env import Puma560Env


def _roll(env, steps=300, seed=0, scale=5.0):
    """Observations and infos of ``steps`` steps with a fixed random torque sequence."""
    obs, info = env.reset(seed=seed)
    rng = np.random.default_rng(7)
    base = np.array([0.0, 35.0, 5.0])
    out = [(obs, info)]
    for _ in range(steps):
        obs, r, term, trunc, info = env.step(base + scale * rng.standard_normal(3))
        out.append((obs, info))
        if term or trunc:
            break
    return out


def test_off_by_default_observation_is_the_state():
    env = Puma560Env(duration=0.1)
    assert env.measurement is None
    obs, info = env.reset(seed=0)
    assert "q_true" not in info
    obs, *_, info = env.step(np.zeros(3))
    np.testing.assert_array_equal(obs[:3], env.data.qpos)
    np.testing.assert_array_equal(obs[3:6], env.data.qvel)
    assert "q_true" not in info


def test_default_encoder_resolution_from_counts_and_gear_ratios():
    # 2 pi / (counts per motor rev * |G|), G from the toolbox (Corke & Armstrong-Helouvry)
    counts = (1000, 800, 1000, 500, 500, 500)
    expected = [2 * math.pi / (c * abs(g)) for c, g in zip(counts, TOOLBOX_FRICTION["G"])]
    np.testing.assert_allclose(PUMA_ENCODER_RESOLUTION, expected, rtol=1e-15)
    assert 1 / PUMA_ENCODER_RESOLUTION[0] == pytest.approx(9965, abs=1)  # counts per joint radian
    env = Puma560Env(measurement={})
    m = env.measurement
    assert m.resolution == PUMA_ENCODER_RESOLUTION[:3].tolist()
    assert (m.noise_std, m.delay, m.velocity) == (0.0, False, "none")


def test_encoder_readings_are_quantised_true_state_in_info():
    env = Puma560Env(measurement={}, duration=0.5)
    delta = PUMA_ENCODER_RESOLUTION[:3]
    for obs, info in _roll(env):
        q, qm = info["q_true"], obs[:3]
        counts = qm / delta
        np.testing.assert_allclose(counts, np.round(counts), atol=1e-6)  # whole counts
        assert np.all(np.abs(qm - q) <= delta / 2 * (1 + 1e-9))
        np.testing.assert_array_equal(obs[3:6], 0.0)  # velocity not measured
        np.testing.assert_array_equal(info["tracking_error"], q - obs[6:9])  # true error
    # the true state of info is the plant's
    np.testing.assert_array_equal(info["q_true"], env.data.qpos)


def test_noise_statistics_and_tachometer():
    env = Puma560Env(measurement={"resolution": 0.0, "noise_std": 1e-3, "velocity": "tachometer",
                                  "velocity_noise_std": 0.02}, duration=0.8)
    rows = _roll(env, steps=799, scale=0.0)
    assert len(rows) == 800 and not rows[-1][1]["diverged"]
    dq = np.array([o[:3] - i["q_true"] for o, i in rows])
    dv = np.array([o[3:6] - i["qd_true"] for o, i in rows])
    # sample std of 800 x 3 Gaussian draws (relative standard error 1.4 %): within 5 %
    assert dq.std() == pytest.approx(1e-3, rel=0.05) and abs(dq.mean()) < 1e-4
    assert dv.std() == pytest.approx(0.02, rel=0.05)


def test_one_sample_delay():
    plain = _roll(Puma560Env(measurement={"resolution": 0.0, "velocity": "exact"}, duration=0.2), 100)
    late = _roll(Puma560Env(measurement={"resolution": 0.0, "velocity": "exact", "delay": True}, duration=0.2), 100)
    np.testing.assert_array_equal(late[0][0][:6], plain[0][0][:6])  # at reset: no earlier sample
    for k in range(1, 101):
        np.testing.assert_array_equal(late[k][0][:6], plain[k - 1][0][:6])  # y_(k-1)
        np.testing.assert_array_equal(late[k][0][6:], plain[k][0][6:])  # the reference is not delayed


def test_same_seed_same_readings_and_no_shared_memory():
    kw = {"measurement": {"noise_std": 1e-3, "velocity": "tachometer"}}
    a, b = _roll(Puma560Env(**kw), 50, seed=3), _roll(Puma560Env(**kw), 50, seed=3)
    for (oa, _), (ob, _) in zip(a, b):
        assert oa.tobytes() == ob.tobytes()
    for (o1, _), (o2, _) in zip(a, a[1:]):
        assert not np.may_share_memory(o1, o2)


@pytest.mark.parametrize("measurement, faults", [
    ({}, None),
    ({"noise_std": 1e-4, "delay": True, "velocity": "tachometer"}, "paper"),
    (None, [{"type": "sensor_drift", "joint": 2, "slope": 0.5, "onset": 0.05, "rate": 3.0},
            {"type": "gain", "joint": 3, "value": 0.5, "onset": 0.1}]),
])
def test_kernel_and_python_path_bit_identical_with_measurement(measurement, faults):
    kw = {"measurement": measurement, "faults": faults, "duration": 0.3}
    fast, generic = Puma560Env(**kw), Puma560Env(**kw)
    generic._kernel_enabled = False
    generic._on_effects_changed()
    assert fast._table is not None and generic._table is None
    for (oa, ia), (ob, ib) in zip(_roll(fast, 299), _roll(generic, 299)):
        assert oa.tobytes() == ob.tobytes()
        assert ia.keys() == ib.keys()
        for key, va in ia.items():
            if isinstance(va, np.ndarray):
                assert va.tobytes() == ib[key].tobytes(), key
            else:
                assert va == ib[key], key


def _readings(faults, steps=400, measurement=None, dt_check=None):
    env = Puma560Env(faults=faults, measurement=measurement, duration=steps * 1e-3)
    rows = _roll(env, steps)
    t = np.array([i["t"] for _, i in rows])
    return t, np.array([o[:3] for o, _ in rows]), np.array([i["q_true"] for _, i in rows]), rows


def test_sensor_bias_with_profile_4():
    t, qm, q, rows = _readings([{"type": "sensor_bias", "joint": 2, "value": 0.01, "onset": 0.1, "rate": 20.0}])
    gamma = np.where(t >= 0.1, 1 - np.exp(-20.0 * (t - 0.1)), 0.0)
    np.testing.assert_allclose(qm[:, 1] - q[:, 1], 0.01 * gamma, atol=1e-15)
    np.testing.assert_array_equal(qm[:, [0, 2]], q[:, [0, 2]])  # ideal model: other joints exact
    # fault_profile: the profile when the reading the step's action used was taken (t - dt)
    prof = np.array([i["fault_profile"][1] for _, i in rows[1:]])
    np.testing.assert_allclose(prof, np.where(t[1:] - 1e-3 >= 0.1, 1 - np.exp(-20.0 * (t[1:] - 1e-3 - 0.1)), 0.0),
                               atol=1e-12)


def test_sensor_drift_integrates_the_profile():
    slope, onset, rate, end = 0.4, 0.05, 10.0, 0.3
    t, qm, q, _ = _readings([{"type": "sensor_drift", "joint": 1, "slope": slope, "onset": onset, "rate": rate, "end": end}])
    tau = t - onset
    expected = np.where((t >= onset) & (t < end), slope * (tau - (1 - np.exp(-rate * tau)) / rate), 0.0)
    np.testing.assert_allclose(qm[:, 0] - q[:, 0], expected, atol=1e-15)
    abrupt = make_fault({"type": "sensor_drift", "joint": 1, "slope": slope, "onset": onset})
    assert abrupt.offset(onset + 0.2) == pytest.approx(slope * 0.2)


def test_sensor_freeze_and_dropout_hold_the_last_reading():
    t, qm, q, _ = _readings([{"type": "sensor_freeze", "joint": 3, "onset": 0.1, "end": 0.2}])
    k0 = int(np.argmax(t >= 0.1 - 1e-12))
    frozen = (t >= 0.1 - 1e-12) & (t < 0.2 - 1e-12)
    assert np.all(qm[frozen, 2] == q[k0 - 1, 2])  # the last value before the onset
    assert np.ptp(q[frozen, 2]) > 1e-3  # while the joint moves
    np.testing.assert_array_equal(qm[~frozen, 2], q[~frozen, 2])
    period, duty, onset = 0.05, 0.4, 0.1
    t, qm, q, _ = _readings([{"type": "sensor_dropout", "joint": 2, "period": period, "duty": duty, "onset": onset}])
    phase = np.fmod(t - onset, period)
    out = (t >= onset) & (phase < duty * period)
    for k in range(1, len(t)):
        if out[k]:
            start = k
            while out[start - 1]:
                start -= 1
            assert qm[k, 1] == q[start - 1, 1]
        else:
            assert qm[k, 1] == q[k, 1]


def test_sensor_fault_on_velocity_channel_and_spec_round_trip():
    spec = {"type": "sensor_bias", "joint": 1, "value": 0.2, "onset": 0.0, "rate": None, "end": None, "channel": "qd"}
    env = Puma560Env(faults=[spec], measurement={"velocity": "exact", "resolution": 0.0})
    obs, info = env.reset(seed=0)
    assert obs[3] - info["qd_true"][0] == pytest.approx(0.2)
    assert env.effect_specs()["faults"] == [spec]
    assert env.faults == ()  # not an actuator fault
    assert [f.to_spec() for f in env.sensor_faults] == [spec]


def test_make_controller_refuses_measured_velocity_without_a_reading():
    from puma560 import controllers

    env = gym.make("Puma560Fault-v0", measurement={})
    with pytest.raises(ValueError, match="measures no velocity"):
        controllers.make_controller("afismc_do", env)
    assert controllers.make_controller("afismc_do", env, velocity="levant").velocity == "levant"


@pytest.mark.parametrize("measurement, match", [
    ("puma", "measurement must be None or a JSON object"),
    ({"resolution": -1e-4}, "resolution must be a non-negative"),
    ({"resolution": [1e-4, 1e-4]}, "resolution must have 3 entries"),
    ({"noise": 0.1}, "unknown field"),
    ({"delay": 1}, "delay must be true or false"),
    ({"velocity": "encoder"}, "velocity must be one of"),
    ({"velocity_noise_std": float("nan")}, "velocity_noise_std must be a non-negative finite"),
])
def test_bad_measurement_specs(measurement, match):
    with pytest.raises(ValueError, match=match):
        Puma560Env(measurement=measurement)


@pytest.mark.parametrize("spec, match", [
    ({"type": "sensor_bias", "joint": 1}, "missing|required"),
    ({"type": "sensor_bias", "joint": 1, "value": 0.1, "channel": "tau"}, "channel must be 'q'"),
    ({"type": "sensor_freeze", "joint": 1, "rate": 2.0}, "rate must be null"),
    ({"type": "sensor_dropout", "joint": 1, "period": 0.0}, "period must be >="),
    ({"type": "sensor_drift", "joint": 9, "slope": 1.0}, "joint must be an integer joint number 1-6"),
])
def test_bad_sensor_fault_specs(spec, match):
    with pytest.raises(ValueError, match=match):
        make_fault(spec)


@pytest.mark.parametrize("spec", [
    {"type": "sensor_bias", "joint": 1, "value": 1e308, "onset": 0.0},
    {"type": "sensor_drift", "joint": 1, "slope": -1e308, "onset": 0.0},
])
def test_sensor_offsets_are_bounded_so_readings_stay_finite(spec):
    # two biases of 1e308 summed to inf in the observation (review of issue 18)
    with pytest.raises(ValueError, match=r"must be (<=|>=) -?100"):
        Puma560Env(faults=[spec, spec])
