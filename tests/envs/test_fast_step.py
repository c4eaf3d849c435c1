"""The unrolled step of envs.fast_step against the generic step: bit for bit.

``Puma560Env.step`` runs the generated function when there is one physics sub-step per
control period; ``Puma560Env._step_generic`` is the plain loop over joints.  Both must
give the same observations, rewards, flags and info, exactly, for every effect of the
library, clipped and malformed actions and a divergence.
"""

from __future__ import annotations

import numpy as np
import pytest

from puma560.envs.puma560_env import Puma560Env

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


def _pair(**kwargs):
    fast, generic = Puma560Env(**kwargs), Puma560Env(**kwargs)
    assert fast._step_impl is not Puma560Env._step_generic
    generic._fast_step_enabled = False  # stays generic when effects change later
    generic._on_effects_changed()
    assert generic._step_impl is Puma560Env._step_generic
    return fast, generic


def _assert_same(a, b):
    (oa, ra, ta, tra, ia), (ob, rb, tb, trb, ib) = a, b
    assert oa.tobytes() == ob.tobytes()
    assert (ra, ta, tra) == (rb, tb, trb)
    assert ia.keys() == ib.keys()
    for key in ia:
        va, vb = ia[key], ib[key]
        if isinstance(va, np.ndarray):
            assert va.dtype == vb.dtype and va.tobytes() == vb.tobytes(), key
        else:
            assert va == vb, key


def _actions(n, steps, scale, seed=0):
    rng = np.random.default_rng(seed)
    base = np.array([0.0, 35.0, 5.0, 0.0, 0.0, 0.0])[:n]
    return base + scale * rng.standard_normal((steps, n))


@pytest.mark.parametrize("active_joints", [3, 6])
def test_every_effect_bit_identical(active_joints):
    kw = dict(active_joints=active_joints, faults=EVERY_FAULT, disturbances=EVERY_DISTURBANCE, duration=0.35)
    fast, generic = _pair(**kw)
    assert fast.reset(seed=3)[0].tobytes() == generic.reset(seed=3)[0].tobytes()
    for a in _actions(active_joints, 350, 20.0):
        _assert_same(fast.step(a), generic.step(a))
    assert fast._step_count == 350  # the last step truncated in both


@pytest.mark.parametrize("friction", ["paper", "toolbox", None])
def test_frictions_and_no_effects_bit_identical(friction):
    fast, generic = _pair(friction=friction, disturbances=None, faults=None, duration=0.1)
    fast.reset(seed=0)
    generic.reset(seed=0)
    for a in _actions(3, 100, 5.0, seed=1):
        _assert_same(fast.step(a), generic.step(a))


def test_clipped_list_and_int_actions_bit_identical():
    fast, generic = _pair(action_limits="puma", faults="paper", duration=1.0)
    fast.reset(seed=0)
    generic.reset(seed=0)
    for a in ([500.0, -500.0, 10.0], (1, 2, 3), np.array([1, 200, -3]), np.float32([1.5, 2.5, -3.5]),
              np.array([[1.0, 2.0, 3.0]]).reshape(3), [97.6, -186.4, 89.4]):
        out_f, out_g = fast.step(a), generic.step(a)
        _assert_same(out_f, out_g)
    assert out_f[4]["action_clipped"] == 0
    assert fast.step([500.0, 0.0, -500.0])[4]["action_clipped"] == 2


@pytest.mark.parametrize("bad", [[np.nan, 0.0, 0.0], [0.0, np.inf, 0.0], [1.0, 2.0], "abc"])
def test_bad_actions_raise_the_same_error(bad):
    fast, generic = _pair()
    fast.reset(seed=0)
    generic.reset(seed=0)
    with pytest.raises(ValueError) as ef:
        fast.step(bad)
    with pytest.raises(ValueError) as eg:
        generic.step(bad)
    assert str(ef.value) == str(eg.value)


def test_divergence_bit_identical():
    fast, generic = _pair(faults=None, duration=5.0)
    fast.reset(seed=0)
    generic.reset(seed=0)
    a = np.array([3000.0, -3000.0, 800.0])  # within the generous limits; the arm spins up
    for k in range(2000):
        out_f, out_g = fast.step(a), generic.step(a)
        _assert_same(out_f, out_g)
        if out_f[2]:
            break
    assert out_f[2] and out_f[4]["diverged"], "the test needs a divergence"
    assert np.isfinite(out_f[0]).all()
    # issue 12, 8: the cause is in info in both steps (and equal, by _assert_same above)
    assert isinstance(out_f[4]["divergence_cause"], str) and out_f[4]["divergence_cause"]


def test_multirate_uses_the_generic_step():
    env = Puma560Env(control_dt=2e-3, physics_dt=1e-3)
    assert env._step_impl is Puma560Env._step_generic


def test_effects_added_later_and_custom_reference_bit_identical():
    ref = lambda t: ([0.1 * t, -0.2, 0.0], [0.1, 0.0, 0.0], [0.0, 0.0, 0.0])  # noqa: E731
    fast, generic = _pair(reference=ref, faults=None, duration=0.3)
    for env in (fast, generic):
        env.reset(seed=0)
    for k, a in enumerate(_actions(3, 300, 10.0, seed=2)):
        if k == 50:  # as a wrapper installs its effect: the fast step is regenerated
            effects = [env.add_effect({"type": "gain", "joint": 1, "value": 0.5, "onset": 0.1}) for env in (fast, generic)]
            fast.set_friction("toolbox")
            generic.set_friction("toolbox")
        if k == 200:
            fast.remove_effect(effects[0])
            generic.remove_effect(effects[1])
        assert generic._step_impl is Puma560Env._step_generic
        _assert_same(fast.step(a), generic.step(a))


@pytest.mark.parametrize("position", [0, 1, 2])
@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
def test_non_finite_action_anywhere_raises_in_both_steps(position, bad):
    for env in _pair() + (Puma560Env(control_dt=2e-3, physics_dt=1e-3),):
        env.reset(seed=0)
        action = np.zeros(3)
        action[position] = bad
        with pytest.raises(ValueError, match="action must be finite"):
            env.step(action)


def test_other_dtypes_give_float64_in_both_steps():
    fast, generic = _pair()
    fast.reset(seed=0)
    generic.reset(seed=0)
    for a in (np.longdouble([1.0, 2.0, 3.0]), np.float32([1.5, -2.5, 3.5]), np.array([1, 2, 3], dtype=">f8")):
        out_f, out_g = fast.step(a), generic.step(a)
        assert out_f[0].dtype == out_g[0].dtype == np.float64
        _assert_same(out_f, out_g)


def test_reference_assigned_later_takes_effect():
    fast, generic = _pair(duration=0.1)
    for env in (fast, generic):
        env.reset(seed=0)
        env.reference = lambda t: ([0.1, 0.2, 0.3], [0.0] * 3, [0.0] * 3)
    out = fast.step(np.zeros(3))
    _assert_same(out, generic.step(np.zeros(3)))
    assert out[0][6:9].tolist() == [0.1, 0.2, 0.3]


def test_payload_added_mid_episode_is_applied_once():
    env = Puma560Env(duration=1.0)
    env.reset(seed=0)
    flange = env._flange
    m0 = float(env.model.body_mass[flange])
    env.add_effect({"type": "payload", "mass": 1.0, "onset": 0.0})
    env.step(np.zeros(3))
    env.add_effect({"type": "payload", "mass": 2.0, "onset": 0.0})
    env.step(np.zeros(3))
    assert float(env.model.body_mass[flange]) == pytest.approx(m0 + 3.0, abs=1e-12)


def test_inlined_effects_and_subclasses_called():
    from puma560.envs.effects import GainFault

    calls = []

    class LoggingGain(GainFault):  # a user subclass: its own apply must run
        def apply(self, t, q, qd, tau):
            calls.append(t)
            super().apply(t, q, qd, tau)

    env = Puma560Env(faults="paper")
    src = __import__("puma560.envs.fast_step", fromlist=["step_source"]).step_source(env)
    assert ".apply(" not in src and ".torque(" not in src and "self.reference(" not in src  # all inline
    env.add_effect(LoggingGain(joint=3, value=0.5, onset=0.0))
    env.reset(seed=0)
    env.step(np.zeros(3))
    assert calls == [0.0]


def test_pickled_env_steps_as_the_original():
    import pickle

    env = Puma560Env(faults="paper", duration=0.2)
    env.reset(seed=0)
    actions = _actions(3, 100, 5.0, seed=4)
    for a in actions[:50]:
        env.step(a)
    copy = pickle.loads(pickle.dumps(env))
    assert copy._qpos.base is not env._qpos.base  # views of the copy's own MjData
    for a in actions[50:]:
        _assert_same(env.step(a), copy.step(a))
