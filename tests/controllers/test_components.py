"""Analytic checks of the shared pieces: nominal model, filters, FLS, DO, super-twisting."""

import math

import mujoco
import numpy as np
import pytest

from puma560.controllers import fuzzy
from puma560.controllers.filters import ButterworthLowPass, FirstOrderLowPass
from puma560.controllers.nominal import NominalModel
from puma560.controllers.observer import DisturbanceObserver, check_observer_gain
from puma560.controllers.super_twisting import AdaptiveSuperTwisting
from puma560.envs.model import load_model


def test_nominal_matches_mj_forward():
    # M(q) = mj_fullM after mj_forward, C q̇ + G = qfrc_bias (the model's own definitions).
    nom = NominalModel(3)
    rng = np.random.default_rng(1)
    q, qd = rng.normal(size=(5, 3)), rng.normal(size=(5, 3))
    M, b = nom.dynamics(q, qd)
    m = load_model(3)
    d = mujoco.MjData(m)
    for i in range(5):
        d.qpos[:], d.qvel[:] = q[i], qd[i]
        mujoco.mj_forward(m, d)
        Mf = np.zeros((3, 3))
        mujoco.mj_fullM(m, d, Mf)
        np.testing.assert_allclose(M[i], Mf, rtol=0, atol=1e-12)
        np.testing.assert_allclose(b[i], d.qfrc_bias, rtol=0, atol=1e-12)
    np.testing.assert_allclose(nom.gravity(q)[0], nom.bias(q[:1], np.zeros((1, 3)))[0], rtol=1e-12, atol=1e-12)


@pytest.mark.parametrize("kw", [{}, {"payload_kg": 2.0}, {"inertia_scale": 1.1}])
def test_nominal_regressor_equals_mujoco_calls(kw):
    # The fitted trigonometric regressor (fast path) against mj_fullM / mj_rne on the same
    # (possibly modified) model, at states it was not fitted on, including q1 != 0.
    nom = NominalModel(3, **kw)
    assert nom.regressor is not None and nom.regressor_error < 1e-12
    rng = np.random.default_rng(99)
    q, qd = rng.uniform(-4, 4, size=(50, 3)), rng.uniform(-5, 5, size=(50, 3))
    M, b = nom.dynamics(q, qd)
    M_ref, b_ref = nom.dynamics_reference(q, qd)
    np.testing.assert_allclose(M, M_ref, rtol=1e-12, atol=1e-12 * np.abs(M_ref).max())
    np.testing.assert_allclose(b, b_ref, rtol=1e-12, atol=1e-12 * np.abs(b_ref).max())
    assert NominalModel(6).regressor is None  # 6 joints: MuJoCo calls only


def test_nominal_model_errors():
    q = np.array([[0.1, -0.4, 0.3]])
    qd = np.array([[0.2, 0.1, -0.3]])
    M, b = NominalModel(3).dynamics(q, qd)
    M2, b2 = NominalModel(3, inertia_scale=1.2).dynamics(q, qd)
    np.testing.assert_allclose(M2, 1.2 * M, rtol=1e-12)
    np.testing.assert_allclose(b2, 1.2 * b, rtol=1e-12)
    Mp = NominalModel(3, payload_kg=2.0).mass_matrix(q)
    assert np.all(np.linalg.eigvalsh(Mp[0] - M[0]) > -1e-12) and np.abs(Mp - M).max() > 1e-3
    with pytest.raises(ValueError, match="payload_kg"):
        NominalModel(3, payload_kg=-1)
    with pytest.raises(ValueError, match="inertia_scale"):
        NominalModel(3, inertia_scale=float("nan"))


def test_butterworth_dc_gain_and_cutoff():
    dt, fc = 1e-3, 20.0
    f = ButterworthLowPass(fc, dt, (1, 1))
    b, a = f.b, f.a
    z = np.exp(-2j * np.pi * fc * dt)
    gain = abs((b[0] + b[1] * z + b[2] * z * z) / (1 + a[1] * z + a[2] * z * z))
    assert gain == pytest.approx(1 / math.sqrt(2), rel=1e-9)  # −3 dB at the (pre-warped) cut-off
    for _ in range(2000):
        y = f.step(np.array([[3.0]]))
    assert y[0, 0] == pytest.approx(3.0, rel=1e-9)
    f.reset(np.array([True]), 5.0)
    assert f.step(np.array([[5.0]]))[0, 0] == pytest.approx(5.0, rel=1e-12)  # steady-state reset


def test_first_order_lowpass_is_exact_zoh():
    f = FirstOrderLowPass(0.02, 1e-3, (1,))
    for _ in range(20):
        f.step(np.array([1.0]))
    assert f.output[0] == pytest.approx(1 - math.exp(-1.0), rel=1e-12)


# -- fuzzy logic system (10), (11), (60) ----------------------------------------------------


@pytest.mark.parametrize("z", [[0.0, 0.0, 0.0], [0.3, -1.2, 40.0], [-9.0, 8.0, -250.0], [6.5, 0.01, 1.0]])
def test_fls_basis_sums_to_one_and_matches_literal_11(z):
    psi = fuzzy.basis(np.array(z))
    assert psi.shape == (729,)
    assert psi.sum() == pytest.approx(1.0, abs=1e-12)
    assert np.all(psi >= 0)
    np.testing.assert_allclose(psi, fuzzy.basis_reference(np.array(z)), rtol=1e-10, atol=1e-300)


def test_memberships_are_the_papers():
    mu = fuzzy.memberships(np.array(1.0))
    np.testing.assert_allclose(mu, np.exp(-((1.0 - np.array([-7, -5, -3, -1, 0, 1, 3, 5, 7])) ** 2) / 4))


def test_fls_one_step_of_60():
    rng = np.random.default_rng(0)
    fls = fuzzy.FuzzyApproximator(np.array([2.0, 2.0, 2.0]), 1.0, 1e-3, batch=2, n=3)
    fls.W = rng.normal(size=fls.W.shape)
    W0 = fls.W.copy()
    Z = rng.normal(size=(2, 3, 3))
    out = fls.output(Z)
    psi = np.stack([[fuzzy.basis_reference(Z[b, i]) for i in range(3)] for b in range(2)])
    np.testing.assert_allclose(out, np.einsum("bnr,bnr->bn", W0, psi), rtol=1e-10)
    e2 = rng.normal(size=(2, 3))
    fls.update(e2)
    # (60): dŴ_i/dt = Γ_i [e2_i ψ_i − 2γ Ŵ_i], Γ = 2, γ = 1, explicit Euler dt = 1e-3
    expected = W0 + 1e-3 * 2.0 * (e2[..., None] * psi - 2 * 1.0 * W0)
    np.testing.assert_allclose(fls.W, expected, rtol=1e-12, atol=1e-15)


def test_fls_many_steps_equal_literal_60():
    # 40 steps (two flushes of the 16 factored terms plus 8 pending) and a reset of env 1,
    # against W <- W + dt Γ (e2 ψ − 2γ W) with the literal ψ of (11).
    rng = np.random.default_rng(4)
    Gamma = np.array([2.0, 1.5, 3.0])
    fls = fuzzy.FuzzyApproximator(Gamma, 1.0, 1e-3, batch=2, n=3)
    W = np.zeros((2, 3, 729))
    for k in range(40):
        if k == 25:
            fls.reset(np.array([False, True]))
            W[1] = 0.0
        Z = rng.normal(scale=2.0, size=(2, 3, 3))
        psi = np.stack([[fuzzy.basis_reference(Z[b, i]) for i in range(3)] for b in range(2)])
        out = fls.output(Z)
        np.testing.assert_allclose(out, np.einsum("bnr,bnr->bn", W, psi), rtol=1e-12, atol=1e-15)
        np.testing.assert_allclose(fls.psi, psi, rtol=1e-12, atol=1e-300)
        e2 = rng.normal(size=(2, 3))
        fls.update(e2)
        W = W + 1e-3 * Gamma[:, None] * (e2[..., None] * psi - 2 * 1.0 * W)
        np.testing.assert_allclose(fls.W, W, rtol=1e-12, atol=1e-15)


# -- disturbance observer (34), (39), (40) ---------------------------------------------------


def test_do_converges_to_constant_disturbance_at_rate_K_o():
    # ṡ = Γ + Δ (33) with W̃ = 0 and constant Δ: dΔ̃/dt = −K_o Δ̃ (37), so Δ̂ = (1 − e^{−K_o t}) Δ.
    dt, K = 1e-4, np.diag([5.0, 2.0, 9.0])
    obs = DisturbanceObserver(K, dt, batch=1)
    delta = np.array([[1.5, -3.0, 0.7]])
    s = np.array([[0.2, -0.1, 0.05]])
    obs.reset(np.array([True]), s)
    rng = np.random.default_rng(0)
    for k in range(int(1.0 / dt)):
        gamma = rng.normal(size=(1, 3))  # any known part
        dhat = obs.estimate(s).copy()
        if k == 0:
            np.testing.assert_allclose(dhat, 0.0, atol=1e-15)
        obs.update(gamma + dhat)
        s = s + dt * (gamma + delta)
    t = 1.0
    exact = delta * (1 - np.exp(-np.diag(K) * t))
    np.testing.assert_allclose(obs.estimate(s), exact, rtol=2e-3)  # O(dt) Euler error
    # discrete form: exactly (1 − (1 − K dt)^N) Δ
    np.testing.assert_allclose(obs.estimate(s), delta * (1 - (1 - np.diag(K) * dt) ** int(t / dt)), rtol=1e-8)


def test_do_gain_condition_40():
    check_observer_gain(np.diag([0.51, 1, 1]))
    with pytest.raises(ValueError, match="1/2"):
        check_observer_gain(np.diag([0.5, 5, 5]))


# -- super-twisting (48)–(49) --------------------------------------------------------------


def test_super_twisting_reaches_zero_in_finite_time():
    # Scalar σ̇ = −v + d(t), d = 0.5 sin(t) + 1 (|ḋ| <= 0.5 < k_s): (50) reaches σ = 0 in finite
    # time; after that |σ| stays at the discretisation level O(dt²)-O(dt).
    dt = 1e-4
    sta = AdaptiveSuperTwisting(mu1=np.array([10.0]), v0=3, v1=1.99, rho0=3, beta_s=5,
                                weq_time_constant_s=0.02, dt=dt, batch=1, n=1)
    sigma = np.array([[2.0]])
    hist = []
    for k in range(int(4.0 / dt)):
        t = k * dt
        v = sta.output(sigma).copy()
        sta.update(sigma)
        sigma = sigma + dt * (-v + 0.5 * math.sin(t) + 1.0)
        hist.append(abs(sigma[0, 0]))
    hist = np.array(hist)
    t_reach = np.argmax(hist < 1e-4) * dt
    assert 0 < t_reach < 1.0  # finite-time bound ~ 2 sqrt(|σ0|)/μ1 + ... well under 1 s
    assert hist[int(1.5 / dt):].max() < 1e-4  # and it stays there
    assert 2.9 <= sta.k_s.min() and sta.k_s.max() <= 3.0 / (1 - 1 / 1.99) + 0.1
