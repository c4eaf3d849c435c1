"""The loop mechanism of the gain fault (benchmarks.paper.mechanism): the PI identity of the DO,
the loop polynomial (L) against the paper's designed poles, the linearised loop, the
design rule and, on the 40 s sweep of actuator 2, prediction against the simulation."""

import math

import numpy as np
import pytest

from puma560.benchmarks.paper import mechanism as mech

TABLE_I = mech._params("paper")


def test_loop_poles_at_full_effectiveness_are_the_designed_ones():
    # g = 1: (L) = (s² + (K1+K2)s + 1 + K1K2)(s + K_o): the nominal error dynamics of the
    # backstepping law (59), ë + (K1+K2)ė + (I + K2K1)e = 0 (controllers/ismc.py), and the DO
    # pole of (36)-(37), dΔ̃/dt = −K_o Δ̃.  Table I: K1 = K2 = 3 -> −3 ± 1j, K_o = 5 -> −5.
    poles = mech.loop_poles(1.0, TABLE_I)
    np.testing.assert_allclose(sorted(poles, key=lambda z: (z.real, z.imag)), [-5, -3 - 1j, -3 + 1j], atol=1e-12)
    for K1, K2, K_o in ((1.0, 7.0, 0.8), (27.867, 8.1031, 16.316)):
        p = {**TABLE_I, "K1": K1, "K2": K2, "K_o": K_o}
        expect = np.concatenate([np.roots([1, K1 + K2, 1 + K1 * K2]), [-K_o]])
        np.testing.assert_allclose(np.sort_complex(mech.loop_poles(1.0, p)), np.sort_complex(expect), rtol=1e-10)


def test_loop_polynomial_routh_hurwitz_boundary():
    # Routh–Hurwitz for s³ + a2 s² + a1 s + a0: stable iff a2 a1 > a0 (all positive); at the
    # boundary g* = K_o k0/((k1+K_o)(k0+K_o k1)) a pair sits on the imaginary axis at ω² = a1.
    k1, k0, K_o = 6.0, 10.0, 5.0
    g_star = K_o * k0 / ((k1 + K_o) * (k0 + K_o * k1))
    r = np.roots(mech.loop_polynomial(g_star, k1, k0, K_o))
    lead = r[np.argmax(r.real)]
    assert abs(lead.real) < 1e-9
    assert abs(lead.imag) == pytest.approx(math.sqrt(g_star * (k0 + K_o * k1)), rel=1e-9)
    assert np.roots(mech.loop_polynomial(1.01 * g_star, k1, k0, K_o)).real.max() < 0
    assert np.roots(mech.loop_polynomial(0.99 * g_star, k1, k0, K_o)).real.max() > 0
    # g = 0.15 with Table I: stable but a nearly undamped pair (the report's numbers)
    lead = mech.loop_poles(0.15, TABLE_I)[0]
    assert lead.real == pytest.approx(-0.1538, abs=1e-4) and abs(lead.imag) == pytest.approx(2.3587, abs=1e-4)


def _sorted(z):
    z = np.asarray(z, dtype=complex)
    return z[np.lexsort((np.round(z.imag, 6), np.round(z.real, 6)))]


def test_linear_model_bare_plant_has_the_designed_poles_at_g1():
    # Exact model, no friction/load: at g = 1 the linearised 3-joint loop has (L)'s poles on
    # every joint (the exact model cancels M, C q̇ and G).
    bare = {"friction": None, "disturbances": None}
    ev = np.linalg.eigvals(mech.linear_model(1.0, 3.0, TABLE_I, env_kwargs=bare))
    expect = np.tile([-5, -3 - 1j, -3 + 1j], 3)
    np.testing.assert_allclose(_sorted(ev), _sorted(expect), atol=1e-5)
    # with the plant's own terms the linearised loop at g = 1 is still stable (friction (68)
    # moves the poles, the exact model cancels the rest)
    A = mech.linear_model(1.0, 3.0, TABLE_I)
    assert np.linalg.eigvals(A).real.max() < 0


def test_linear_model_matches_the_discrete_closed_loop_jacobian():
    # Independent check of A: finite differences of one control step of the real loop,
    # MuJoCo's mj_step with the controller law (backstepping + DO, no STA/FLS) on the env's
    # model, J ≈ I + A dt to O(dt).
    import mujoco

    from puma560.envs.model import load_model

    g, t, dt, n = 0.15, 3.0, 1e-3, 3
    p = TABLE_I
    model = load_model(3, timestep=dt, joint_limits=False)
    data = mujoco.MjData(model)
    lm = mech._LoopModel({"friction": None, "disturbances": None})
    q_d, qd_d, qdd_d = (np.asarray(x) for x in lm.env.reference(t))
    k1, k0, K_o = 6.0, 10.0, 5.0
    G = np.diag([1.0, g, 1.0])

    def step(x):
        e, ed, sigma = x[:n], x[n:2 * n], x[2 * n:]
        q, qd = q_d + e, qd_d + ed
        M, b = lm.Mb(q, qd)
        a = qdd_d - k1 * ed - k0 * e - K_o * sigma
        data.qpos[:], data.qvel[:] = q, qd
        data.qfrc_applied[:] = G @ (M @ a + b)
        data.time = t
        mujoco.mj_step(model, data)
        # σ[k+1] = σ[k] + dt(ë + k1 ė + k0 e) with the reference frozen (q̈_d of the step)
        e1, ed1 = data.qpos - q_d - qd_d * dt, data.qvel - qd_d - qdd_d * dt
        return np.concatenate([e1, ed1, sigma + (ed1 - ed) + dt * (k1 * ed + k0 * e)])

    # linearise about the operating point of the fault: σ* with q̈ = q̈_d at e = 0
    M, b = lm.Mb(q_d, qd_d)
    u_star = np.linalg.solve(G, M @ qdd_d + b)
    sigma_star = (qdd_d - np.linalg.solve(M, u_star - b)) / K_o
    x0 = np.concatenate([np.zeros(2 * n), sigma_star])
    J = np.empty((3 * n, 3 * n))
    eps = 1e-6
    for j in range(3 * n):
        d = np.zeros(3 * n)
        d[j] = eps
        J[:, j] = (step(x0 + d) - step(x0 - d)) / (2 * eps)
    A = lm.A(t, g, p)
    lm.close()
    # O(dt) agreement: measured 1e-3 of max|A| (13.5) at dt = 1 ms
    np.testing.assert_allclose((J - np.eye(3 * n)) / dt, A, atol=5e-3 * np.abs(A).max())


def test_pi_identity_on_a_closed_loop_run():
    # (34) + (42) + (59): Δ̂ = K_o(σ + ∫v dt) exactly (to rounding) in the discretised law,
    # with v = μ1|σ|^½ sign σ + ξ (48) rebuilt from the recorded signals; v read back
    # independently from u_s = −Λ⁻¹v must agree as well.
    chk = mech._identity_run("paper", seed=0, duration=1.5, onset=0.3)
    assert chk["steps"] == 1500 and chk["clipped_samples"] == 0
    assert chk["max_abs_dhat"] > 1.0  # the fault makes the DO work
    assert chk["relative_error"] < 1e-11
    assert chk["v_from_us_max_difference"] < 1e-9


def test_pi_identity_check_detects_a_wrong_observer():
    # the check must fail on data that does not obey (PI): scale Δ̂ by 1 %.
    from puma560.benchmarks.evaluate import evaluate, make_env

    from puma560 import controllers

    env = make_env("Puma560-v0", {"faults": [{"type": "gain", "joint": 2, "value": 0.15, "onset": 0.2}]}, duration=0.6)
    pol = controllers.make_controller("afismc_do", env, params="paper")
    res = evaluate(pol, env, seed=0, record=True)
    env.close()
    assert mech.pi_identity_check(res, pol.params, 1e-3)["relative_error"] < 1e-11
    res.signals["disturbance_estimate"] = res.signals["disturbance_estimate"] * 1.01
    assert mech.pi_identity_check(res, pol.params, 1e-3)["relative_error"] > 1e-3


def test_describing_function_reduces_to_the_linear_loop_and_mu1_acts_only_through_the_sta():
    # at a huge σ amplitude the STA's describing-function gains vanish: the poles tend to (L)
    # (plus the two integrators ξ and ∫v at 0)
    big = mech.describing_function_poles(0.15, TABLE_I, sigma_amplitude=1e12, k_s=3.0)
    lead = mech.loop_poles(0.15, TABLE_I)[0]
    assert any(abs(z - lead) < 1e-3 for z in big)
    # μ1 is not in (L): same linear poles for any μ1 ...
    p3 = {**TABLE_I, "mu1": TABLE_I["mu1"] * 3}
    np.testing.assert_allclose(mech.loop_poles(0.15, p3), mech.loop_poles(0.15, TABLE_I))
    # ... but in the describing-function loop at σ amplitude 3 (the measured order after the
    # onset at g = 0.15) Table I's μ1 is unstable and 3 μ1 stable.
    assert mech.describing_function_poles(0.15, TABLE_I, sigma_amplitude=3.0, k_s=3.0)[0].real > 0
    assert mech.describing_function_poles(0.15, p3, sigma_amplitude=3.0, k_s=3.0)[0].real < 0
    with pytest.raises(ValueError, match="sigma_amplitude"):
        mech.describing_function_poles(0.15, TABLE_I, sigma_amplitude=0.0, k_s=3.0)


def test_design_rule_within_40_and_restores_the_loop():
    rule = mech.design_rule_k_o(0.15, TABLE_I)
    np.testing.assert_allclose(rule, np.eye(3) * 5.0 / 0.15)
    assert np.linalg.eigvalsh(rule).min() > 0.5  # (40)
    # at g_min the faulted polynomial is the designed one minus (1 − g)(k1 s² + k0 s)
    k1, k0, g = 6.0, 10.0, 0.15
    designed = np.polymul([1, k1, k0], [1, 5.0])
    faulted = mech.loop_polynomial(g, k1, k0, 5.0 / g)
    np.testing.assert_allclose(faulted, designed - (1 - g) * np.array([0, k1, k0, 0]), rtol=1e-12)
    assert mech.loop_poles(g, {**TABLE_I, "K_o": rule})[0].real < -1.5
    np.testing.assert_allclose(mech.design_rule_k_o(1.0, TABLE_I), TABLE_I["K_o"])
    for bad in (0.0, -0.1, 1.5, True, "0.15", float("nan")):
        with pytest.raises(ValueError, match="g_min"):
            mech.design_rule_k_o(bad, TABLE_I)


def test_measure_oscillation_on_a_known_signal():
    t = np.arange(0, 10, 1e-3)
    x = 0.3 * np.exp(0.25 * t) * np.sin(2 * np.pi * 0.6 * t) + 0.5 * np.cos(2 * np.pi * 0.1 * t)
    m = mech.measure_oscillation(t, x, start=2.0, end=9.0)
    assert m["frequency_hz"] == pytest.approx(0.6, rel=0.05)
    assert m["fft_peak_hz"] == pytest.approx(0.6, rel=0.05)
    # a second component is found as the second spectral peak
    y = x + 0.3 * np.exp(0.25 * t) * np.sin(2 * np.pi * 1.7 * t)
    peaks = mech.measure_oscillation(t, y, start=2.0, end=9.0)["fft_peaks"]
    assert sorted(round(f, 1) for f, _ in peaks) == [0.6, 1.7]
    assert m["growth_per_s"] == pytest.approx(0.25, abs=0.05)


def _fake_mech(diverged_at_015: bool, rule_rmse: float) -> dict:
    rows = []
    for g, div in ((1.0, False), (0.15, diverged_at_015)):
        poles = mech.loop_poles(g, TABLE_I)
        rows.append({"variant": "sweep", "effectiveness": g, "overrides": {}, "K_o_min": 5.0, "mu1": 10.0,
                     "do_pole_per_s": 5 * g, "loop_poles": [[z.real, z.imag] for z in poles],
                     "loop_max_real": poles[0].real, "loop_frequency_hz": abs(poles[0].imag) / 2 / np.pi,
                     "loop_damping_ratio": -poles[0].real / abs(poles[0]), "floquet_exponent": -0.15,
                     "frozen": {"max_real_max": 0.49 if g < 1 else -1.8, "max_real_min": -0.65, "unstable_fraction": 0.4,
                                "frequency_hz_at_max": 0.24, "t_at_max": 7.9},
                     "df_poles": [[0.3, 3.9], [0.3, -3.9]], "df_max_real": 0.3, "df_frequency_hz": 0.62, "k_s_mean": 3.0,
                     "measured_e2": {"amplitude": 0.5 if g < 1 else 1e-6, "fft_peak_hz": 0.27, "frequency_hz": 0.3,
                                     "fft_peaks": [[0.58, 1.0], [0.21, 0.9]], "growth_per_s": 0.4},
                     "measured_sigma2": {"amplitude": 3.0, "fft_peak_hz": 0.53, "frequency_hz": 0.6,
                                         "fft_peaks": [[0.21, 1.0], [0.57, 0.9]], "growth_per_s": 0.4},
                     "rmse_after_onset": 1.0, "diverged": div and g < 1, "diverged_at_s": 39.2 if div and g < 1 else None,
                     "stable": None})
    ev = [{"actuator_limits": m, "gains": gl, "K_o": (np.eye(3) * k).tolist(), "rmse": [rule_rmse] * 3,
           "rmse_max": rule_rmse, "rmse_mean": rule_rmse, "max_abs_error": [0.1] * 3, "diverged": False,
           "diverged_at_s": None, "stable": True, "peak_torque": None}
          for m in ("generous", "puma") for gl, k in (("Table I", 5.0), ("Table I + rule", 33.3))]
    return {"policy": "afismc_do", "params": "paper", "joint": 2, "onset_s": 30.0, "duration_s": 40.0, "seed": 0,
            "reference_period_s": 10.0, "gains": {"k1": 6.0, "k0": 10.0, "K_o": 5.0, "lam": 5.0, "mu1": 10.0},
            "routh_g_critical": 0.1136, "pi_identity": {"duration_s": 3.0, "g": 0.15, "onset_s": 0.5,
                                                       "max_abs_error": 2e-13, "max_abs_dhat": 70.0,
                                                       "relative_error": 3e-15, "clipped_samples": 0},
            "rows": rows, "design_rule": {"g_min": 0.15, "formula": "K_o = K_o,design / g_min", "K_o": [[33.3]],
                                          "lambda_min": 33.3, "loop_poles_at_g_min": [[-1.88, 4.46], [-1.88, -4.46]]},
            "evidence": ev}


def test_render_wording_follows_the_numbers():
    text = "\n".join(mech.render_loop_mechanism(_fake_mech(True, 0.004)))
    assert "PI action on σ" in text and "| 0.15 | sweep |" in text
    assert "1 of 2 sweep runs diverged" in text
    assert "Floquet exponent agrees with the divergence flag in 1 of 2" in text
    assert "does not explain the divergence alone" in text
    assert "Table I + the rule meets the worst-joint RMSE" in text
    text = "\n".join(mech.render_loop_mechanism(_fake_mech(False, 0.02)))
    assert "0 of 2 sweep runs diverged" in text and "agrees with the divergence flag in 2 of 2" in text
    assert "Table I + the rule misses" in text
    assert mech.render_loop_mechanism({}) == []


@pytest.fixture(scope="module")
def sweep40():
    # the paper's 40 s runs, fault at 30 s, the four g of the sweep (no counter-tests here)
    return mech.run_loop_mechanism(duration=40.0, seed=0, workers=2, effectiveness=(1.0, 0.5, 0.3, 0.15),
                                   evidence=False, counter_tests=False)


@pytest.mark.slow
def test_sweep_prediction_against_the_simulation(sweep40):
    rows = {r["effectiveness"]: r for r in sweep40["rows"]}
    # the simulation: Table I AFISMC-DO diverges at g = 0.15 only
    assert [rows[g]["diverged"] for g in (1.0, 0.5, 0.3, 0.15)] == [False, False, False, True]
    # the linear loop without the STA is stable at every g, weakly so at 0.15: it does not
    # predict the divergence (the honest negative the report states) ...
    assert all(rows[g]["floquet_exponent"] < 0 for g in rows)
    assert rows[0.15]["floquet_exponent"] > -0.3
    # ... its frozen-time maximum and the describing-function loop at the measured σ₂
    # amplitude are positive exactly where the simulation diverges
    for g, r in rows.items():
        assert (r["frozen"]["max_real_max"] > 0) == r["diverged"], g
    r = rows[0.15]
    assert r["df_max_real"] > 0
    # one of the two spectral peaks of σ₂ before the divergence is at the describing-function
    # pole's frequency, and σ₂ grows at a rate of the same order
    assert min(abs(f - r["df_frequency_hz"]) for f, _ in r["measured_sigma2"]["fft_peaks"]) < 0.25 * r["df_frequency_hz"]
    assert 0 < r["measured_sigma2"]["growth_per_s"] < 3 * r["df_max_real"]
    text = "\n".join(mech.render_loop_mechanism(sweep40))
    assert "does not explain the divergence alone" in text


def test_torque_budget_against_gravity_at_rest():
    # independent reference: (70) gives q_d(0) = 0 and q̇_d(0) = [0, −π/5, 0]; the peak over a
    # short window must be at least the gravity torque of joint 2 at q_d(0) (toolbox-style
    # G(q) from the nominal model, q̇_d small) and scale as 1/g for the command.
    from puma560.controllers.nominal import NominalModel

    tb = mech.torque_budget(0.15, t_from=0.0, t_to=0.05)
    lm = mech._LoopModel()
    q0 = np.asarray(lm.env.reference(0.0)[0])
    lm.close()
    grav = abs(NominalModel(3).gravity(q0[None])[0][1])
    assert tb["needed_peak_nm"] == pytest.approx(grav, rel=0.2)
    assert tb["command_needed_nm"] == pytest.approx(tb["needed_peak_nm"] / 0.15)
    assert tb["deliverable_nm"]["puma"] == pytest.approx(0.15 * 186.4)
    assert tb["feasible"]["generous"] is True


def test_describing_function_gain_of_the_square_root_term():
    # first harmonic of |x|^½ sign x for x = A sin θ, by quadrature: b1 = (1/π)∫ y sin θ dθ
    th = np.linspace(0, 2 * np.pi, 200001)
    for A in (0.3, 4.0):
        y = np.sqrt(np.abs(A * np.sin(th))) * np.sign(np.sin(th))
        b1 = np.trapezoid(y * np.sin(th), th) / np.pi
        assert b1 / A == pytest.approx(mech._DF_SQRT / np.sqrt(A), rel=1e-6)
