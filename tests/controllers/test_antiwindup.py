"""Saturation handling of every law (issue 13, item 1): analytic saturated cases.

The schemes are named in each law's docstring: conditional integration (PID, FLS law (60),
NFTSMC's (78)), back-calculation with the applied torque ``sat(u)`` (the integral of
(18)/(27)/(42) and the DO (34)).
"""

import math

import gymnasium as gym
import numpy as np
import pytest

from puma560 import controllers
from puma560 import envs  # noqa: F401  (registers the ids)
from puma560.envs.puma560_env import GENEROUS_TORQUE_LIMITS, PUMA_TORQUE_LIMITS

DT = 1e-3
NAMES = controllers.available()


def make(name, **kw):
    return controllers.make_controller(name, None, active_joints=3, control_dt=DT, **kw)


# -- a saturated double integrator: PID windup --------------------------------------------


def run_double_integrator(anti_windup, *, limit=1.0, target=1.0, duration=20.0, **gains):
    """``q̈ = sat(τ)`` (unit inertia, 3 decoupled joints) under pid_joint, a step to ``target``.

    Semi-implicit Euler at the control period.  Returns ``(q, integral_error, excess)``."""
    c = make("pid_joint", action_limits=[limit] * 3, anti_windup=anti_windup, **gains)
    q = np.zeros(3)
    qd = np.zeros(3)
    ref = np.array([target, target, target])
    Q, INT, EXC = [], [], []
    for _ in range(int(duration / DT)):
        u, _ = c.predict(np.concatenate([q, qd, ref, np.zeros(3), np.zeros(3)]))
        INT.append(c.signals["integral_error"][0, 0])
        applied = np.clip(u, -limit, limit)
        EXC.append((u - applied)[0])
        qd = qd + DT * applied
        q = q + DT * qd
        Q.append(q[0])
    return np.array(Q), np.array(INT), np.array(EXC)


def test_pid_windup_of_the_literal_integral_and_conditional_integration():
    # Table I gains (Kp, Ki, Kd = 200, 100, 10), |τ| <= 1 N m, step of 1 rad from rest: the
    # command starts at 200 N m, so the plant is q̈ = 1 and q = t²/2 until q reaches 1 at
    # t* = sqrt(2) s.  The literal integral then holds ∫₀^t* (t²/2 − 1) dt = −(2/3) t* = −0.943 rad s
    # (analytic), which keeps pushing after the target is reached: overshoot.
    # Ki = 100 then never unwinds it: a saturated oscillation, still 10 rad off after 20 s.
    q_lit, int_lit, _ = run_double_integrator(False)
    k_star = int(np.argmax(q_lit >= 1.0))
    assert k_star * DT == pytest.approx(math.sqrt(2.0), abs=2e-3)
    assert int_lit[k_star] == pytest.approx(-2.0 / 3.0 * math.sqrt(2.0), rel=5e-3)
    assert np.abs(int_lit).max() > 10.0 and abs(q_lit[-1] - 1.0) > 1.0
    # anti-windup: while saturated with e·excess < 0 the integral is frozen (here: exactly 0);
    # the overshoot left is the saturated PD's (braking at 1 N m), and it settles
    q_aw, int_aw, exc_aw = run_double_integrator(True)
    assert exc_aw[0] > 0.0
    sat_phase = np.arange(int(np.argmax(exc_aw == 0.0)))  # the first saturated stretch
    assert sat_phase.size > 1000
    np.testing.assert_array_equal(int_aw[sat_phase], 0.0)
    assert np.abs(int_aw).max() < 0.01
    assert abs(q_aw[-1] - 1.0) < 0.01
    # gains whose PD part brakes in time (s³ + 5s² + 10s + 5, stable): the windup overshoot alone
    gains = {"Kp": 10.0, "Ki": 5.0, "Kd": 5.0}
    over_lit = run_double_integrator(False, **gains)[0].max() - 1.0
    over_aw = run_double_integrator(True, **gains)[0].max() - 1.0
    assert over_lit > 0.5 and over_aw < 0.25 * over_lit


def test_anti_windup_is_a_no_op_without_saturation():
    # generous limits (never reached by these observations), or no limits: bit-identical to the literal law
    rng = np.random.default_rng(2)
    seq = [rng.normal(scale=0.1, size=(2, 15)) for _ in range(30)]
    for name in NAMES:
        outs = []
        for kw in ({"anti_windup": False}, {"anti_windup": True, "action_limits": GENEROUS_TORQUE_LIMITS[:3]},
                   {"anti_windup": True}):
            c = make(name, **kw)
            outs.append(np.array([c.predict(o)[0] for o in seq]))
        assert np.all(np.abs(outs[0]) < GENEROUS_TORQUE_LIMITS[:3])
        np.testing.assert_array_equal(outs[0], outs[1], err_msg=name)
        np.testing.assert_array_equal(outs[0], outs[2], err_msg=name)


def test_make_controller_reads_the_limits_and_validates():
    env = gym.make("Puma560-v0", duration=0.01, action_limits="puma")
    for name in NAMES:
        c = controllers.make_controller(name, env)
        np.testing.assert_array_equal(c.action_limits, PUMA_TORQUE_LIMITS[:3])
        assert c.params["anti_windup"] is True
    c = controllers.make_controller("pid", env, action_limits=None)
    assert c.action_limits is None
    with pytest.raises(ValueError, match="anti_windup must be True or False"):
        make("pid", anti_windup=1)
    for bad in ([1.0, 2.0], [1.0, -2.0, 3.0], [1.0, float("inf"), 3.0], "puma", [True, 1.0, 1.0]):
        with pytest.raises(ValueError, match="action_limits"):
            make("afismc_do", action_limits=bad)


# -- the DO under saturation (34) ----------------------------------------------------------

# joint 2 loses half its effectiveness at 0.5 s and may deliver only 60 N m: the command
# (≈ 80–100 N m needed) stays saturated from then on
SAT_FAULTS = [{"type": "gain", "joint": 2, "value": 0.5, "onset": 0.5}]
SAT_LIMITS = [97.6, 60.0, 89.4]


def run_saturated(name, anti_windup, duration=3.0, **kw):
    from puma560.benchmarks.evaluate import evaluate

    env = gym.make("Puma560Fault-v0", duration=duration, faults=SAT_FAULTS, action_limits=SAT_LIMITS)
    c = controllers.make_controller(name, env, anti_windup=anti_windup, **kw)
    return evaluate(c, env, seed=0, record=True, policy_name=name)


@pytest.mark.parametrize("name", ["fismc_do", "afismc_do"])
def test_do_fed_the_applied_torque_estimates_the_true_disturbance(name):
    # Δ = ζ + Ξ of (33): the true lumped disturbance from the env's torques (friction, load,
    # fault torque on top of the clipped command), M⁻¹(...) − Ŵᵀψ (benchmarks.paper).
    from puma560.benchmarks.paper import lumped_disturbance

    res = {}
    for aw in (True, False):
        r = run_saturated(name, aw)
        truth = lumped_disturbance(r) - r.signals["fls_output"]
        err = r.signals["disturbance_estimate"] - truth
        excess = np.abs(r.signals["u0"] + r.signals["us"]) > np.array(SAT_LIMITS)
        window = (r.t > 1.0) & excess[:, 1]  # saturated, 0.5 s after the onset (DO pole K_o = 5 1/s)
        res[aw] = (r, np.sqrt(np.mean(err[window, 1] ** 2)), np.sqrt(np.mean(truth[window, 1] ** 2)), window.sum())
    r_aw, err_aw, truth_aw, n_aw = res[True]
    assert n_aw > 400  # saturated for 0.5 s and more
    assert not r_aw.diverged
    assert err_aw < 0.1 * truth_aw  # Δ̂ ≈ Δ: (35)–(40) hold for the applied torque
    # fed the command u, the DO adds the undelivered Λ(sat(u) − u) to its estimate
    r_lit, err_lit, _, n_lit = res[False]
    assert r_lit.diverged or err_lit > 10 * err_aw


@pytest.mark.parametrize("name", ["ismc", "fismc", "fismc_do", "afismc_do"])
def test_sigma_dynamics_under_saturation_are_those_of_43(name):
    # With the back-calculated integral, σ̇ = Λu_s + Δ − Δ̂ whether or not u saturates:
    # σ[k+1] − σ[k] = dt (−v[k] + Δ[k] − Δ̂[k]) with u_s = −Λ⁻¹ v, to O(dt²) per step.
    from puma560.benchmarks.paper import lumped_disturbance
    from puma560.controllers.nominal import NominalModel

    r = run_saturated(name, True, duration=1.5)
    nom = NominalModel(3)
    sig = r.signals
    lumped = lumped_disturbance(r)
    M = nom.mass_matrix(r.q_start)
    v = -np.linalg.solve(M, sig["us"][..., None])[..., 0]
    dhat = sig.get("disturbance_estimate", np.zeros_like(v))
    fls = sig.get("fls_output", np.zeros_like(v))
    predicted = DT * (-v + lumped - fls - dhat)
    dsigma = np.diff(sig["sigma"], axis=0)
    sat = (np.abs(sig["u0"] + sig["us"]) > np.array(SAT_LIMITS)).any(axis=1)[:-1]
    assert sat.sum() > 500
    scale = np.abs(predicted[:-1][sat]).max()
    np.testing.assert_allclose(dsigma[sat], predicted[:-1][sat], atol=0.02 * scale)


@pytest.mark.parametrize("name", ["fismc", "afismc_do"])
def test_fls_adaptation_is_conditional_under_saturation(name):
    # (60) by Euler: Ŵ[k+1] = d Ŵ[k] + Γ dt e2 ψ, d = 1 − 2γΓ dt.  On the steps where joint 2 is
    # saturated and e2·(u − sat u) < 0 the drive is dropped: Ŵ[k+1] = d Ŵ[k] exactly (leakage
    # only); elsewhere (60) is unchanged.  Checked on the compiled step's weights.
    from puma560.controllers.fuzzy import euler_coefficients

    env = gym.make("Puma560Fault-v0", duration=1.5, faults=SAT_FAULTS, action_limits=SAT_LIMITS)
    c = controllers.make_controller(name, env, fls_input_scaling="normalised")
    decay = euler_coefficients(c.params["Gamma"], c.params["gamma"], DT)[0][1]
    obs, _ = env.reset(seed=0)
    gated = driven = 0
    u, _ = c.predict(obs)
    for _ in range(1500):
        obs, *_ = env.step(u)
        W = c.fls_weights[0, 1]
        u, _ = c.predict(obs)
        W_next = c.fls_weights[0, 1]
        e2 = obs[4] - obs[10] + c.params["K1"][1] * (obs[1] - obs[7])  # e2 = ė + K1 e (52), (54)
        excess = u[1] - np.clip(u[1], -SAT_LIMITS[1], SAT_LIMITS[1])
        if excess != 0.0 and e2 * excess < 0.0:
            np.testing.assert_allclose(W_next, decay * W, rtol=1e-12, atol=1e-300)
            gated += 1
        elif abs(e2) > 1e-4:
            assert np.abs(W_next - decay * W).max() > 1e-12
            driven += 1
    assert gated > 200 and driven > 100


def test_super_twisting_states_stay_bounded_under_saturation():
    r = run_saturated("afismc_do", True)
    assert np.abs(r.signals["xi"]).max() < 50.0
    assert r.signals["k_s"].max() <= 3.0 / (1 - 1 / 1.99) + 0.1  # the outer layer's bound (49)


def test_nftsmc_gain_is_held_while_saturated():
    aw = run_saturated("nftsmc", True)
    lit = run_saturated("nftsmc", False)
    # (78) raises ρ̂ at |σ|/k while |σ| >= a; held where it deepens the saturation
    assert aw.signals["rho_hat"][-1, 1] < 0.5 * lit.signals["rho_hat"][lit.steps - 1, 1]
    sat = np.abs(aw.signals["u0"] - aw.signals["us"])[:, 1] > SAT_LIMITS[1]
    deepen = sat & (aw.signals["sigma"][:, 1] * (aw.signals["u0"] - aw.signals["us"])[:, 1] < 0)
    steps = np.flatnonzero(deepen[:-1])
    assert steps.size > 100
    np.testing.assert_array_equal(aw.signals["rho_hat"][steps + 1, 1], aw.signals["rho_hat"][steps, 1])


# -- the acceptance case of issue 13: PUMA limits, (71), Table I ---------------------------


@pytest.mark.slow
def test_afismc_do_does_not_diverge_under_puma_limits_in_71():
    # Under (71) after 30 s joint 2 can deliver at most 0.15 x 186.4 ≈ 28 N m while the reference
    # needs ≈ 45 N m, so tracking is impossible there; the literal law winds up (the DO's
    # e^{K_o t} loop) and diverges, the anti-windup law does not.
    from puma560.benchmarks.evaluate import evaluate

    out = {}
    for aw in (True, False):
        env = gym.make("Puma560Fault-v0", action_limits="puma")
        c = controllers.make_controller("afismc_do", env, anti_windup=aw)
        out[aw] = evaluate(c, env, seed=0, record=False, policy_name="afismc_do")
    assert not out[True].diverged and out[True].steps == 40000
    assert out[False].diverged
    assert np.all(np.isfinite(out[True].q))


# -- the terms of the command (issue 13, item 4) -------------------------------------------


@pytest.mark.parametrize("name", ["ismc", "fismc", "fismc_do", "afismc_do"])
def test_terms_of_u_sum_to_u(name):
    # u_nominal = M(α̇1 − e1 − K2 e2) + C q̇ + G, u_fls = −M Ŵᵀψ, u_do = −M Δ̂, u_switching = u_s (59), (44)
    from puma560.controllers.nominal import NominalModel

    terms = {"ismc": ("u_nominal", "u_switching"), "fismc": ("u_nominal", "u_fls", "u_switching"),
             "fismc_do": ("u_nominal", "u_fls", "u_do", "u_switching"),
             "afismc_do": ("u_nominal", "u_fls", "u_do", "u_switching")}[name]
    env = gym.make("Puma560Fault-v0", duration=0.5, faults=SAT_FAULTS, action_limits=SAT_LIMITS)
    c = controllers.make_controller(name, env, fls_input_scaling="normalised", Gamma=50.0) if name != "ismc" \
        else controllers.make_controller(name, env)
    nom = NominalModel(3)
    obs, _ = env.reset(seed=0)
    for _ in range(500):
        u, _ = c.predict(obs)
        sig = c.signals
        assert set(terms) <= set(sig)
        np.testing.assert_allclose(sum(sig[k][0] for k in terms), u, rtol=1e-12, atol=1e-9)
        q, qd, q_d, qd_d, qdd_d = (obs[3 * i: 3 * i + 3] for i in range(5))
        M, b = nom.dynamics(q[None], qd[None], np.zeros((1, 3, 3)), np.zeros((1, 3)))
        e, ed = q - q_d, qd - qd_d
        K1, K2 = c.params["K1"], c.params["K2"]
        a_nom = -K1 * ed + qdd_d - e - K2 * (ed + K1 * e)
        np.testing.assert_allclose(sig["u_nominal"][0], M[0] @ a_nom + b[0], rtol=1e-10, atol=1e-9)
        if "u_fls" in terms:
            np.testing.assert_allclose(sig["u_fls"][0], -M[0] @ sig["fls_output"][0], rtol=1e-10, atol=1e-12)
        if "u_do" in terms:
            np.testing.assert_allclose(sig["u_do"][0], -M[0] @ sig["disturbance_estimate"][0], rtol=1e-10, atol=1e-12)
        obs, *_ = env.step(u)
    assert np.abs(sig["u_switching"]).max() > 0
