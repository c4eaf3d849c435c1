"""The effect kernel (envs.effects.effect_step) and the env's step built on it.

* Golden trajectories: every case of ``tests/envs/golden.py`` (every built-in effect type,
  frictions, sensor faults, measurement models, clipping, a divergence, multi-rate
  stepping, user-defined effects, effects added later) gives the SHA-256 recorded with
  the steps of dc07dac (the generic step and the generated ``envs/fast_step.py``), bit
  for bit, through the kernel and through the Python path.
* The batched kernel: B envs in one call give the bits of B single envs.
* The two actuator faults added with it, against analytic values.
"""

from __future__ import annotations

import json
import math
import pickle

import mujoco
import numpy as np
import pytest

from puma560.envs import effects as fx
from puma560.envs.model import PUMA_TORQUE_LIMITS
from puma560.envs.puma560_env import Puma560Env
import importlib.util
from pathlib import Path

_spec = importlib.util.spec_from_file_location("_golden_envs", Path(__file__).with_name("golden.py"))
golden = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(golden)

GOLDEN = json.loads(golden.GOLDEN.read_text())


@pytest.mark.parametrize("name", sorted(golden.CASES))
def test_golden_case_through_the_kernel(name):
    env = Puma560Env(**golden.CASES[name][0])
    assert env._table is not None  # only built-in effects: the kernel
    assert golden.case_hash(name) == GOLDEN[name]


def test_golden_special_cases():
    assert golden.special_hashes() == {k: GOLDEN[k] for k in golden.special_hashes()}


def test_golden_sampler():
    """The scenario sampler draws through each type's ``sample``: the same scenarios as before."""
    assert golden.sampler_hash() == GOLDEN["sampler"]


def test_golden_cases_through_the_python_path(monkeypatch):
    """The documented Python path (the env's loop over the effects' methods) gives the
    same bits as the kernel for every case."""
    monkeypatch.setattr(Puma560Env, "_kernel_enabled", False)
    assert Puma560Env()._table is None
    for name in ("every_effect_3", "every_effect_6", "friction_toolbox", "multirate", "sensor_faults",
                 "puma_limits_clipping", "random_seed5"):
        assert golden.case_hash(name) == GOLDEN[name], name


def test_user_effects_take_the_python_path():
    env = Puma560Env(faults=[fx.BiasFault(2, value=lambda t, q, qd, tau: 1.0)])
    assert env._table is None
    env = Puma560Env(faults="paper")
    assert env._table is not None

    class Sub(fx.GainFault):  # a subclass may override apply: not the kernel's
        pass

    env.add_effect(Sub(joint=1, value=0.5))
    assert env._table is None


def test_batched_kernel_equals_single_envs():
    """effect_step and finish_step over B = 3 envs with different effects (and one with
    none) give each env's bits of the single-env kernel."""
    from puma560.envs.puma560_env import finish_step

    kws = [dict(faults=golden.EVERY_FAULT, disturbances=golden.EVERY_DISTURBANCE[:-1], duration=0.3),
           dict(faults="paper", friction="toolbox"), dict(faults=None, disturbances=None, friction=None)]
    singles = [Puma560Env(**kw) for kw in kws]
    batch = [Puma560Env(**kw) for kw in kws]
    for k, (a, b) in enumerate(zip(singles, batch)):
        a.reset(seed=k)
        b.reset(seed=k)
    table = fx.EffectTable([(e._faults, [e._friction] if e._friction else [], e._disturbances) for e in batch])
    B, n = len(batch), 3
    rng = np.random.default_rng(0)
    eff = np.zeros((B, 5, n))
    qfrc, clipped, rows, out = np.zeros((B, n)), np.zeros(B, np.int64), np.zeros((B, 12, n)), np.zeros((B, 3))
    limits = np.stack([e._limits2[0] for e in batch])
    for step in range(250):
        action = np.array([0.0, 35.0, 5.0]) + 20.0 * rng.standard_normal((B, n))
        t = np.array([e.data.time for e in batch])
        qpos = np.stack([e.data.qpos for e in batch])
        qvel = np.stack([e.data.qvel for e in batch])
        fx.effect_step(action, limits, t, qpos, qvel, table.codes, table.params, table.state, table.seg,
                       table.aux, eff, qfrc, clipped)
        for b, e in enumerate(batch):
            e.data.qfrc_applied[:] = qfrc[b]
            mujoco.mj_step(e.model, e.data)
        tt = np.full(B, (step + 1) * 1e-3)
        ref = np.zeros((B, 3, n))
        finish_step(np.stack([e.data.qpos for e in batch]), np.stack([e.data.qvel for e in batch]),
                    np.full(B, math.pi / 5.0), ref, tt, eff, batch[0]._scale, batch[0]._lo, batch[0]._hi_q, 50.0,
                    rows, out)
        for b, e in enumerate(singles):
            obs, _, _, _, info = e.step(action[b])
            assert obs.tobytes() == rows[b, :5].reshape(-1).tobytes()
            assert info["applied_torque"].tobytes() == rows[b, 7].tobytes()
            assert info["disturbance_torque"].tobytes() == rows[b, 10].tobytes()
            assert info["fault_profile"].tobytes() == rows[b, 11].tobytes()
            assert info["action_clipped"] == clipped[b]
            assert -e.tracking_weight * out[b, 0] == info["reward_tracking"]


@pytest.mark.parametrize("bad", [[np.nan, 0.0, 0.0], [0.0, np.inf, 0.0], [1.0, 2.0], "abc"])
def test_bad_actions_raise_the_same_error_on_both_paths(bad, monkeypatch):
    errors = []
    for kernel in (True, False):
        monkeypatch.setattr(Puma560Env, "_kernel_enabled", kernel)
        env = Puma560Env()
        env.reset(seed=0)
        with pytest.raises(ValueError) as e:
            env.step(bad)
        errors.append(str(e.value))
    assert errors[0] == errors[1]


def test_other_dtypes_give_float64():
    env = Puma560Env()
    env.reset(seed=0)
    ref = Puma560Env()
    ref.reset(seed=0)
    for a in (np.longdouble([1.0, 2.0, 3.0]), np.float32([1.5, -2.5, 3.5]), np.array([1, 2, 3], dtype=">f8"),
              [1.0, 2.0, 3.0], (1, 2, 3)):
        out = env.step(a)
        expected = ref.step(np.array(a, dtype=np.float64))
        assert out[0].dtype == np.float64
        assert out[0].tobytes() == expected[0].tobytes()


def test_reference_assigned_later_takes_effect():
    env = Puma560Env(duration=0.1)
    env.reset(seed=0)
    env.reference = lambda t: ([0.1, 0.2, 0.3], [0.0] * 3, [0.0] * 3)
    obs = env.step(np.zeros(3))[0]
    assert obs[6:9].tolist() == [0.1, 0.2, 0.3]


def test_payload_added_mid_episode_is_applied_once():
    env = Puma560Env(duration=1.0)
    env.reset(seed=0)
    m0 = float(env.model.body_mass[env._flange])
    env.add_effect({"type": "payload", "mass": 1.0, "onset": 0.0})
    env.step(np.zeros(3))
    env.add_effect({"type": "payload", "mass": 2.0, "onset": 0.0})
    env.step(np.zeros(3))
    assert float(env.model.body_mass[env._flange]) == pytest.approx(m0 + 3.0, abs=1e-12)


def test_user_subclass_apply_is_called():
    calls = []

    class LoggingGain(fx.GainFault):
        def apply(self, t, q, qd, tau):
            calls.append(t)
            super().apply(t, q, qd, tau)

    env = Puma560Env(faults="paper")
    env.add_effect(LoggingGain(joint=3, value=0.5, onset=0.0))
    env.reset(seed=0)
    env.step(np.zeros(3))
    assert calls == [0.0]


def test_pickled_env_steps_as_the_original():
    env = Puma560Env(faults=golden.EVERY_FAULT, disturbances=golden.EVERY_DISTURBANCE, duration=0.4)
    env.reset(seed=0)
    actions = golden._actions(3, 300, 15.0)
    for a in actions[:280]:  # the stuck fault (0.25-0.3 s) holds its value in the table's state
        env.step(a)
    copy = pickle.loads(pickle.dumps(env))
    assert copy._qpos.base is not env._qpos.base  # views of the copy's own MjData
    for a in actions[280:]:
        x, y = env.step(a), copy.step(a)
        assert x[0].tobytes() == y[0].tobytes() and x[4]["applied_torque"].tobytes() == y[4]["applied_torque"].tobytes()


# --------------------------------------------------------------------------- the two faults added


def _through(fault: dict, u: float, t: float, joint: int = 2) -> float:
    """The applied torque of ``joint`` for the constant command ``u`` at time ``t``."""
    f = fx.make_fault(fault)
    f.bind(3)
    tau = [0.0, 0.0, 0.0]
    tau[joint - 1] = u
    f.apply(t, [0.1, 0.2, 0.3], [0.0, 0.0, 0.0], tau)
    return tau[joint - 1]


def test_partial_saturation_clips_to_the_fraction_of_the_puma_range():
    spec = {"type": "partial_saturation", "joint": 2, "fraction": 0.3, "onset": 1.0}
    bound = 0.3 * 186.4  # the rated torque of joint 2 (PUMA_TORQUE_LIMITS)
    assert _through(spec, 150.0, 0.5) == 150.0  # before onset
    assert _through(spec, 150.0, 1.0) == pytest.approx(bound, rel=1e-15)
    assert _through(spec, -150.0, 2.0) == pytest.approx(-bound, rel=1e-15)
    assert _through(spec, 40.0, 2.0) == 40.0  # within the range: untouched
    assert _through({**spec, "limit": 1000.0}, 500.0, 2.0) == pytest.approx(300.0, rel=1e-15)


def test_partial_saturation_incipient_profile_4():
    rate, onset, fraction, limit = 2.0, 1.0, 0.3, 186.4
    spec = {"type": "partial_saturation", "joint": 2, "fraction": fraction, "onset": onset, "rate": rate, "end": 5.0}
    assert _through(spec, 500.0, onset) == 500.0  # gamma(onset) = 0: not active yet
    for t in (1.001, 1.1, 1.5, 3.0):
        gamma = 1.0 - math.exp(-rate * (t - onset))  # (4)
        bound = limit * (1.0 - gamma * (1.0 - fraction))
        assert _through(spec, 500.0, t) == pytest.approx(bound, rel=1e-14)
    assert _through(spec, 500.0, 5.0) == 500.0  # recovered at end


def test_dead_zone_standard_form():
    spec = {"type": "dead_zone", "joint": 1, "width": 4.0, "onset": 0.0}
    # Tao & Kokotovic (1994): 0 inside [-w, w], u - sign(u) w outside
    assert _through(spec, 10.0, 1.0, joint=1) == 6.0
    assert _through(spec, -10.0, 1.0, joint=1) == -6.0
    assert _through(spec, 3.0, 1.0, joint=1) == 0.0
    assert _through(spec, -4.0, 1.0, joint=1) == 0.0


def test_dead_zone_incipient_profile_4():
    rate, onset, width = 0.5, 2.0, 8.0
    spec = {"type": "dead_zone", "joint": 3, "width": width, "onset": onset, "rate": rate}
    for t in (2.5, 4.0, 10.0):
        w = (1.0 - math.exp(-rate * (t - onset))) * width  # (4)
        assert _through(spec, 20.0, t, joint=3) == pytest.approx(20.0 - w, rel=1e-14)
    assert _through(spec, 20.0, 1.9, joint=3) == 20.0


def test_new_faults_in_the_env_and_the_registry():
    faults = [{"type": "partial_saturation", "joint": 2, "fraction": 0.2, "onset": 0.0},
              {"type": "dead_zone", "joint": 3, "width": 3.0, "onset": 0.0}]
    env = Puma560Env(faults=faults, friction=None, disturbances=None, duration=0.01)
    assert env._table is not None
    env.reset(seed=0)
    info = env.step(np.array([0.0, 100.0, 2.0]))[4]
    np.testing.assert_allclose(info["applied_torque"], [0.0, 0.2 * PUMA_TORQUE_LIMITS[1], 0.0], rtol=1e-15)
    assert info["fault_profile"].tolist() == [0.0, 1.0, 1.0]
    assert env.effect_specs()["faults"][0] == {"type": "partial_saturation", "joint": 2, "fraction": 0.2,
                                                "onset": 0.0, "rate": None, "end": None, "limit": None}
    assert fx.fault_label(faults[0]) == "saturation at 20% of range"
    assert fx.fault_magnitude(faults[1], 40.0) == ("dead zone: width (N m)", 3.0)
    with pytest.raises(ValueError, match="partial_saturation fault: fraction must be <= 1.0"):
        fx.make_fault({**faults[0], "fraction": 1.5})
    with pytest.raises(ValueError, match="dead_zone fault: width must be >= 0.0"):
        fx.make_fault({**faults[1], "width": -1.0})
    with pytest.raises(ValueError, match=r"unknown field\(s\) \['value'\]"):
        fx.make_fault({**faults[1], "value": 1.0})


def test_sampler_draws_the_new_types_only_when_asked():
    from puma560.envs.scenarios import DEFAULT_DISTRIBUTION, ScenarioSampler

    assert "partial_saturation" not in DEFAULT_DISTRIBUTION["fault_type_probs"]
    s = ScenarioSampler({"n_faults_probs": [0.0, 1.0], "fault_type_probs": {"partial_saturation": 0.5,
                                                                            "dead_zone": 0.5}})
    rng = np.random.default_rng(0)
    kinds = set()
    for _ in range(20):
        (spec,) = s.sample(rng, duration=10.0)["faults"]
        kinds.add(spec["type"])
        fx.make_fault(spec)  # a valid spec
        if spec["type"] == "partial_saturation":
            assert 0.1 <= spec["fraction"] <= 0.9
        else:
            assert 0.0 <= spec["width"] <= 10.0
    assert kinds == {"partial_saturation", "dead_zone"}


def test_registry_answers_for_every_type():
    """What the rest of the code asks of a type comes from its declaration: the labels of
    the video, the sweep report's magnitudes and the forced lines of the sweep."""
    assert fx.fault_label({"type": "gain", "joint": 2, "value": 0.15}) == "gain x0.15 (85% loss)"
    assert fx.fault_label({"type": "bias", "value": -3}) == "bias -3 N*m"
    assert fx.fault_label({"type": "stuck"}) == "stuck"
    assert fx.fault_label({"type": "no_such"}) == "no_such"
    assert fx.fault_magnitude({"type": "stuck", "onset": 10.0, "end": None}, 40.0) == ("stuck: time stuck (s)", 30.0)
    label, mag = fx.fault_magnitude({"type": "no_such"}, 40.0)
    assert label == "no_such" and math.isnan(mag)
    scenario = {"faults": [{"type": "intermittent", "period": 0.5}, {"type": "gain"}],
                "disturbances": [{"type": "sine", "frequency": 2.0}, {"type": "paper_load"}]}
    assert fx.forcing_hz(scenario, 3) == [2.0, 2.0, 4.0, 6.0]
    for cls in fx.FAULT_TYPES.values():  # every actuator fault type can be drawn and labelled
        assert cls.sample is not fx.ActuatorFault.sample and cls.code is not None
