"""Actuator faults on the real env: the applied torque against the paper's formulas.

(4)  gamma(t - T_f) = 0 for t < T_f, 1 - exp(-iota (t - T_f)) after (abrupt: gamma = 1);
(6)  tau_c = Gamma tau + Delta_tau, with the profile: gain (1 + gamma (Gamma - 1)) tau, bias tau + gamma Delta_tau;
(71) phi_1 = 20 sin(q1 q2) + 14 cos(qd1 q2) + 12 cos(qd1 qd2), read as a bias torque on joint 1.

Effects are evaluated at the physics step's start time t_k (``data.time`` before mj_step) and
state (q_k, qd_k); with physics_dt = control_dt, step k reports them, and info["t"] = t_k + dt.
"""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
import pytest

from puma560.envs import FaultWrapper, time_profile
from puma560.envs.effects import BiasFault

DT = 1e-3
ONSET = 0.0105  # between two physics steps, so "t >= onset" is not decided by rounding
ACTION = np.array([10.0, 30.0, -5.0])


def gamma(t, onset, rate=None, end=None):
    """(4), written out here independently of envs.effects."""
    if t < onset or (end is not None and t >= end):
        return 0.0
    return 1.0 if rate is None else 1.0 - math.exp(-rate * (t - onset))


def make(faults, **kwargs):
    kwargs = {"duration": 0.06, "friction": None, "disturbances": None, **kwargs}
    return gym.make("Puma560-v0", faults=faults, **kwargs)


def test_step_reports_effects_at_the_step_start(run_env):
    recs = run_env(make([]), [ACTION] * 5)
    for r in recs:
        assert r["t_k"] == pytest.approx(r["info"]["t"] - DT, abs=1e-15)


def test_time_profile_function():
    """envs.time_profile is (4) at chosen times."""
    assert time_profile(0.99, onset=1.0, rate=2.0) == 0.0
    assert time_profile(1.0, onset=1.0, rate=2.0) == 0.0
    assert time_profile(1.5, onset=1.0, rate=2.0) == pytest.approx(1 - math.exp(-1.0), rel=1e-15)
    assert time_profile(1.0, onset=1.0, rate=None) == 1.0
    assert time_profile(1.0, onset=1.0, rate=math.inf) == 1.0
    # (4) asks for iota > 0; rate 0 would be gamma = 1 - e^0 = 0 for ever, not "abrupt": refused (issue 12, 4)
    with pytest.raises(ValueError, match=r"rate must be > 0 .*never develops"):
        time_profile(1.0, onset=1.0, rate=0.0)
    assert time_profile(3.0, onset=1.0, rate=2.0, end=3.0) == 0.0  # recovered at end


@pytest.mark.parametrize("rate, end", [(None, None), (100.0, None), (100.0, 0.0405), (None, 0.0305)])
def test_gain_fault(run_env, rate, end):
    """(4) + (6): joint 2 keeps Gamma = 0.15 of its torque (the 85 % loss of (71))."""
    spec = {"type": "gain", "joint": 2, "value": 0.15, "onset": ONSET, "rate": rate, "end": end}
    recs = run_env(make([spec]), [ACTION] * 50)
    assert len(recs) == 50
    for r in recs:
        info, t = r["info"], r["t_k"]
        expected = ACTION.copy()
        expected[1] *= 1.0 + gamma(t, ONSET, rate, end) * (0.15 - 1.0)
        np.testing.assert_allclose(info["applied_torque"], expected, rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(info["fault_torque"], info["applied_torque"] - info["commanded_torque"], atol=1e-12)
        g_now = gamma(t, ONSET, rate, end)  # fault state at t_k, when the torques were evaluated
        assert info["fault_profile"][1] == pytest.approx(g_now, abs=1e-12)
        assert list(info["fault_active"]) == [False, g_now > 0, False]
    # chosen times: before onset, first step after onset, and t_k = 0.0205 = onset + 1/rate ... not on
    # the grid, so t_k = 0.021: gamma = 1 - exp(-100 * 0.0105) = 0.6501...
    by_t = {round(r["t_k"], 6): r["info"]["applied_torque"][1] for r in recs}
    assert by_t[0.010] == 30.0
    if rate is None:
        assert by_t[0.011] == pytest.approx(0.15 * 30.0, rel=1e-12)
    else:
        assert by_t[0.011] == pytest.approx(30.0 * (1 - 0.85 * (1 - math.exp(-0.05))), rel=1e-12)
        assert by_t[0.021] == pytest.approx(30.0 * (1 - 0.85 * 0.6500622508888), rel=1e-9)
    if end is not None:
        assert by_t[round(end + 0.0005, 6)] == 30.0  # recovered


@pytest.mark.parametrize("rate", [None, 200.0])
def test_bias_fault(run_env, rate):
    """(6): tau_c3 = tau_3 + gamma(t) Delta_tau with Delta_tau = 10 N*m."""
    spec = {"type": "bias", "joint": 3, "value": 10.0, "onset": ONSET, "rate": rate, "end": None}
    for r in run_env(make([spec]), [ACTION] * 40):
        expected = ACTION + np.array([0.0, 0.0, 10.0 * gamma(r["t_k"], ONSET, rate)])
        np.testing.assert_allclose(r["info"]["applied_torque"], expected, rtol=1e-12, atol=1e-12)


def test_time_varying_bias_callable(run_env):
    """(6) with a time-varying Delta_tau(t) given as a plain Python callable."""
    fault = BiasFault(1, value=lambda t, q, qd, tau: 5.0 * math.sin(300.0 * t), onset=0.0)
    for r in run_env(make([fault]), [ACTION] * 20):
        expected = ACTION + np.array([5.0 * math.sin(300.0 * r["t_k"]), 0.0, 0.0])
        np.testing.assert_allclose(r["info"]["applied_torque"], expected, rtol=1e-12, atol=1e-12)


@pytest.mark.parametrize("rate", [None, 100.0])
def test_paper_phi1_fault(run_env, rate):
    """(71): phi_1 at the step's start state, as a bias torque on joint 1."""
    spec = {"type": "paper_phi1", "joint": 1, "onset": ONSET, "rate": rate, "end": None, "scale": 1.0}
    env = make([spec], init_qpos_noise=0.3, init_qvel_noise=0.5)  # q1 q2, qd1 ... away from 0
    for r in run_env(env, [ACTION] * 40, seed=3):
        (q1, q2, _), (qd1, qd2, _) = r["q_k"], r["qd_k"]
        phi1 = 20 * math.sin(q1 * q2) + 14 * math.cos(qd1 * q2) + 12 * math.cos(qd1 * qd2)
        expected = ACTION + np.array([gamma(r["t_k"], ONSET, rate) * phi1, 0.0, 0.0])
        np.testing.assert_allclose(r["info"]["applied_torque"], expected, rtol=1e-12, atol=1e-12)


def test_stuck_fault_holds_the_onset_value_until_end(run_env):
    end = 0.0305
    spec = {"type": "stuck", "joint": 2, "onset": ONSET, "end": end}
    actions = [np.array([1.0, 20.0 + k, 3.0]) for k in range(50)]
    env = make([spec])
    for episode in range(2):  # reset() clears the held value: the 2nd episode holds its own onset value
        offset = 100.0 * episode
        acts = [a + [0.0, offset, 0.0] for a in actions]
        recs = run_env(env, acts)
        held = None
        for r, a in zip(recs, acts):
            t = r["t_k"]
            got = r["info"]["applied_torque"][1]
            if ONSET <= t < end:
                held = a[1] if held is None else held
                assert got == held
            else:
                assert got == a[1]
        assert held == 20.0 + 11 + offset  # the command of the first step with t_k >= onset (t_k = 0.011)


@pytest.mark.parametrize("kind, value", [("gain", 0.4), ("bias", -7.0)])
def test_intermittent_fault_windows(run_env, kind, value):
    """Active in [onset + k period, onset + k period + duty period), until end."""
    period, duty, end = 0.004, 0.5, 0.0405
    spec = {"type": "intermittent", "joint": 1, "kind": kind, "value": value, "period": period,
            "duty": duty, "onset": ONSET, "end": end}
    recs = run_env(make([spec]), [ACTION] * 50)
    n_on = 0
    for r in recs:
        t = r["t_k"]
        on = ONSET <= t < end and ((t - ONSET) % period) < duty * period
        n_on += on
        tau1 = ACTION[0] * value if (on and kind == "gain") else ACTION[0] + (value if on else 0.0)
        assert r["info"]["applied_torque"][0] == pytest.approx(tau1, rel=1e-12), t
    assert n_on == 16  # 30 steps in [0.011, 0.040], half of them on


def test_fault_wrapper_equals_make_kwarg(run_env):
    """A fault given to FaultWrapper acts exactly like the same spec given to gym.make."""
    spec = {"type": "gain", "joint": 3, "value": 0.7, "onset": ONSET, "rate": 50.0, "end": None}
    a = run_env(make([spec]), [ACTION] * 30)
    b = run_env(FaultWrapper(make([]), faults=[spec]), [ACTION] * 30)
    for ra, rb in zip(a, b):
        np.testing.assert_array_equal(ra["obs"], rb["obs"])
        np.testing.assert_array_equal(ra["info"]["applied_torque"], rb["info"]["applied_torque"])


def test_paper_fault_scenario_at_20_and_30_seconds():
    """Puma560Fault-v0's faults (71) switch on at 20 s (phi_1) and 30 s (Gamma_2, Gamma_3), abrupt."""
    host = gym.make("Puma560Fault-v0").unwrapped
    phi1, g2, g3 = host.faults
    tau = [10.0, 10.0, 10.0]
    q, qd = [0.2, -0.4, 0.1], [0.3, -0.2, 0.5]
    phi = 20 * math.sin(q[0] * q[1]) + 14 * math.cos(qd[0] * q[1]) + 12 * math.cos(qd[0] * qd[1])
    for t, expected in [(19.999, [10, 10, 10]), (20.0, [10 + phi, 10, 10]), (29.999, [10 + phi, 10, 10]),
                        (30.0, [10 + phi, 1.5, 7.0])]:
        out = list(tau)
        for f in (phi1, g2, g3):
            f.apply(t, q, qd, out)
        np.testing.assert_allclose(out, expected, rtol=1e-12)
