"""Bad input raises ValueError naming the field and what is allowed (issue 2, section 4 "Bad input")."""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
import pytest

from puma560 import envs
from puma560.envs.effects import make_disturbance, make_fault

GAIN = {"type": "gain", "joint": 2, "value": 0.15, "onset": 30.0, "rate": None}


def with_(base, **changes):
    spec = dict(base)
    spec.update(changes)
    return spec


@pytest.mark.parametrize("spec, match", [
    ({"type": "explode", "joint": 1}, r"unknown type 'explode'; allowed types: \['bias', 'dead_zone', 'gain'"),
    ({"joint": 1, "value": 0.5}, r"unknown type None; allowed types"),
    (with_(GAIN, joint=0), r"joint must be an integer joint number 1-6, got 0"),
    (with_(GAIN, joint=7), r"joint must be an integer joint number 1-6, got 7"),
    (with_(GAIN, joint=2.5), r"joint must be an integer joint number 1-6, got 2.5"),
    (with_(GAIN, joint=True), r"joint must be an integer joint number 1-6, got True"),
    (with_(GAIN, joint="2"), r"joint must be an integer"),
    (with_(GAIN, onset=-1.0), r"onset must be >= 0.0, got -1.0"),
    (with_(GAIN, value=1.2), r"gain fault: value must be <= 1.0"),
    (with_(GAIN, value=-0.1), r"gain fault: value must be >= 0.0"),
    (with_(GAIN, value=math.nan), r"value must be finite, got nan"),
    (with_(GAIN, value=math.inf), r"value must be finite"),
    (with_(GAIN, rate=-1.0), r"rate must be >= 0.0"),
    (with_(GAIN, end=30.0), r"end must be after onset \(30.0\)"),
    (with_(GAIN, end=10.0), r"end must be after onset"),
    (with_(GAIN, gain=0.3), r"unknown field\(s\) \['gain'\]; allowed fields: \['end', 'joint', 'onset', 'rate', 'value'\]"),
    ({"type": "gain", "joint": 2}, r"value"),  # a missing required field is named
    ({"type": "bias", "joint": 1, "value": [1.0, 2.0]}, r"bias fault: value must be a number"),  # wrong shape
    ({"type": "stuck", "joint": 1, "onset": 1.0, "rate": 2.0}, r"stuck fault: rate must be null"),
    ({"type": "intermittent", "joint": 1, "kind": "drift", "value": 1.0, "period": 1.0}, r"kind must be 'gain' or 'bias'"),
    ({"type": "intermittent", "joint": 1, "kind": "gain", "value": 0.5, "period": 0.0}, r"period must be >="),
    ({"type": "intermittent", "joint": 1, "kind": "gain", "value": 0.5, "period": 1.0, "duty": 2.0}, r"duty must be <= 1.0"),
    ({"type": "paper_phi1", "scale": math.nan}, r"scale must be finite"),
])
def test_bad_fault_specs(spec, match):
    with pytest.raises(ValueError, match=match):
        make_fault(spec)


@pytest.mark.parametrize("spec, match", [
    ({"type": "wind", "joint": 1}, r"unknown type 'wind'; allowed types"),
    ({"type": "constant", "joint": 8, "value": 1.0}, r"joint must be an integer joint number 1-6, got 8"),
    ({"type": "constant", "joint": 1, "value": math.nan}, r"value must be finite"),
    ({"type": "sine", "joint": 1, "amplitude": 1.0, "frequency": -1.0}, r"frequency must be >= 0.0"),
    ({"type": "step", "joint": 1, "value": 1.0, "onset": 2.0, "end": 1.0}, r"end must be after onset"),
    ({"type": "impulse", "joint": 1, "value": 1.0, "onset": -0.5}, r"onset must be >= 0.0"),
    ({"type": "random", "joint": 1, "std": -1.0}, r"std must be >= 0.0"),
    ({"type": "payload", "mass": 1.0, "com": [0.0, 0.1]}, r"com must have 3 coordinates"),  # wrong shape
    ({"type": "payload", "mass": -1.0}, r"mass must be >= 0.0"),
    ({"type": "constant", "joint": 1, "value": 1.0, "amplitude": 2.0}, r"unknown field\(s\) \['amplitude'\]"),
    ({"type": "paper_friction", "joint3_viscous_sign": 0.5}, r"joint3_viscous_sign must be -1 or \+1"),
])
def test_bad_disturbance_specs(spec, match):
    with pytest.raises(ValueError, match=match):
        make_disturbance(spec)


def test_not_a_spec():
    with pytest.raises(ValueError, match="a fault must be a spec dict or an ActuatorFault"):
        make_fault("gain")
    with pytest.raises(ValueError, match="a disturbance must be a spec dict or a Disturbance"):
        make_disturbance(3.0)


@pytest.fixture(scope="module")
def env():
    e = gym.make("Puma560-v0", duration=0.01)
    e.reset(seed=0)
    return e


@pytest.mark.parametrize("action, match", [
    (np.array([np.nan, 0.0, 0.0]), r"action must be finite"),
    (np.array([0.0, np.inf, 0.0]), r"action must be finite"),
    (np.array([-np.inf, np.inf, 0.0]), r"action must be finite"),
    (np.zeros(2), r"Action dimension mismatch. Expected \(3,\), found \(2,\)"),
    (np.zeros((1, 3)), r"Action dimension mismatch. Expected \(3,\), found \(1, 3\)"),
    ([0.0, 0.0, 0.0, 0.0], r"Action dimension mismatch"),
    ("abc", r"action must be 3 real numbers"),
    # issue 12, 6: complex numbers, strings, booleans and ints beyond float64 were accepted or overflowed
    ([1 + 2j, 0.0, 0.0], r"action must be 3 real numbers"),
    (np.array([1.0, 0.0, 0.0], dtype=complex), r"action must be 3 real numbers"),
    (["1", "2", "3"], r"action must be 3 real numbers"),
    ([True, False, True], r"action must be 3 real numbers"),
    ([10**400, 0, 0], r"action must be 3 real numbers \(N\*m\) within the float64 range"),
])
def test_bad_actions(env, action, match):
    with pytest.raises(ValueError, match=match):
        env.step(action)


@pytest.mark.parametrize("kernel", [True, False])
@pytest.mark.parametrize("action", [[1e308] * 3, [-1e308, 1e308, 1.7976931348623157e308], np.full(3, 1e308)])
def test_huge_finite_actions_are_clipped(action, kernel, monkeypatch):
    """Issue 12, 6: [1e308]*3 sums to inf but every value is finite: clipped to the limits, not refused."""
    from puma560.envs.puma560_env import GENEROUS_TORQUE_LIMITS

    monkeypatch.setattr(envs.Puma560Env, "_kernel_enabled", kernel)
    e = envs.Puma560Env(duration=0.01)
    e.reset(seed=0)
    _, _, _, _, info = e.step(action)
    assert info["action_clipped"] == 3
    np.testing.assert_array_equal(np.abs(info["commanded_torque"]), GENEROUS_TORQUE_LIMITS[:3])
    np.testing.assert_array_equal(np.sign(info["commanded_torque"]), np.sign(action))


def test_step_before_reset():
    with pytest.raises(gym.error.ResetNeeded):
        envs.Puma560Env(duration=0.01).step(np.zeros(3))


@pytest.mark.parametrize("kwargs, match", [
    ({"active_joints": 4}, r"active_joints must be 3 or 6, got 4"),
    ({"active_joints": True}, r"active_joints must be 3 or 6"),
    ({"control_dt": -1}, r"control_dt must be a positive finite number"),
    ({"control_dt": math.nan}, r"control_dt must be a positive finite number"),
    ({"physics_dt": 0.0003}, r"physics_dt \(0.0003\) must divide control_dt \(0.001\)"),
    ({"physics_dt": 0.002}, r"physics_dt \(0.002\) must not exceed control_dt"),
    ({"duration": 0.0}, r"duration must be a positive"),
    ({"duration": 1e-5}, r"duration .* must be at least one control period"),
    ({"action_limits": [100.0, 100.0]}, r"action_limits must be 'generous', 'puma' or 3 positive finite numbers"),
    ({"action_limits": [100.0, -1.0, 100.0]}, r"action_limits must be"),
    ({"action_limits": "huge"}, r"action_limits must be 'generous', 'puma'"),
    ({"camera": "drone"}, r"camera must be a camera of the model or None, got 'drone'"),
    ({"reference": "cos(t)"}, r"reference reading must be one of \['literal', 'pi_t_over_5'\]"),
    ({"reference": 3.0}, r"reference must be 'paper'"),
    ({"reference": lambda t: ([0.0] * 2, [0.0] * 3, [0.0] * 3)}, r"custom reference q_d must have shape \(3,\)"),
    ({"friction": "coulomb"}, r"friction must be one of None, 'paper', 'toolbox'"),
    ({"disturbances": "wind"}, r"disturbances must be None, 'paper' or a list of specs"),
    ({"disturbances": {"type": "constant", "joint": 1, "value": 1.0}}, r"disturbances must be None, 'paper' or a list"),
    ({"faults": "all"}, r"faults must be None, 'paper' or a list of fault specs"),
    ({"faults": [{"type": "gain", "joint": 5, "value": 0.5}]}, r"joint 5, but the env has only 3 active joints"),
    ({"disturbances": [{"type": "sine", "joint": 4, "amplitude": 1.0, "frequency": 1.0}]}, r"only 3 active joints"),
    ({"joint_limits": "yes"}, r"joint_limits must be True or False"),
    ({"init_qpos_noise": -0.1}, r"init_qpos_noise must be a non-negative"),
    ({"divergence_velocity": 0}, r"divergence_velocity must be a positive"),
    ({"width": 4}, r"width must be an integer >= 16"),
])
def test_bad_env_kwargs(kwargs, match):
    with pytest.raises(ValueError, match=match):
        gym.make("Puma560-v0", **kwargs)


def test_bad_render_mode():
    # constructed directly: gym.make warns about an unknown mode first ("human" is supported now)
    with pytest.raises(ValueError, match=r"render_mode must be None or one of \['human', 'rgb_array', "
                                         r"'rgb_array_list'\], got 'ansi'"):
        envs.Puma560Env(render_mode="ansi")


# --------------------------------------------------------------------------- issue 12


@pytest.mark.parametrize("spec, match", [
    # (4): iota > 0; rate 0 would be gamma = 1 - e^0 = 0 for ever (the sampler's rounding could draw it)
    ({"type": "gain", "joint": 2, "value": 0.5, "onset": 0.0, "rate": 0}, r"fault: rate must be > 0 .*never develops"),
    ({"type": "bias", "joint": 1, "value": 1.0, "onset": 0.0, "rate": 0.0}, r"rate must be > 0"),
    ({"type": "paper_phi1", "joint": 1, "onset": 0.0, "rate": 0.0}, r"rate must be > 0"),
])
def test_rate_zero_is_refused(spec, match):
    with pytest.raises(ValueError, match=match):
        make_fault(spec)


def test_abrupt_is_a_null_or_infinite_rate():
    for rate in (None, math.inf):
        f = make_fault({"type": "gain", "joint": 2, "value": 0.5, "onset": 1.0, "rate": rate})
        assert f.rate is None and f.profile(1.0) == 1.0 and f.profile(0.999) == 0.0


@pytest.mark.parametrize("spec, match", [
    ({"type": "payload", "mass": 1.0, "com": [1e300, 0.0, 0.0]}, r"payload: com must be <= 1.0"),
    ({"type": "payload", "mass": 1.0, "com": [0.0, -2.0, 0.0]}, r"payload: com must be >= -1.0"),
    ({"type": "payload", "mass": 1e300, "com": [0.0, 0.0, 0.1]}, r"payload: mass must be <= 100 kg"),
    ({"type": "payload", "mass": 1.0, "com": "abc"}, r"payload: com must have 3 coordinates"),
])
def test_payload_out_of_range_is_refused_at_construction(spec, match):
    """Issue 12, 7: com [1e300, 0, 0] passed and then raised LinAlgError inside step."""
    with pytest.raises(ValueError, match=match):
        make_disturbance(spec)
    with pytest.raises(ValueError, match=match):
        envs.Puma560Env(disturbances=[spec])


def test_largest_payload_steps_finite():
    env = envs.Puma560Env(duration=0.01, disturbances=[{"type": "payload", "mass": 100.0, "com": [1.0, -1.0, 1.0]}])
    env.reset(seed=0)
    for _ in range(10):
        obs, reward, term, trunc, _ = env.step(np.zeros(3))
        assert np.isfinite(obs).all() and np.isfinite(reward)
