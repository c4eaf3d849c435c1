"""Analytic checks of the compiled paper pieces: nominal model, filters, FLS, DO, super-twisting.

Each piece is one compiled function (called here from Python, one joint or env at a time);
the FLS pieces are held against the literal (10)–(11) and (60) of ``oracles.py``.
"""

import math

import mujoco
import numpy as np
import pytest

from oracles import basis_reference, memberships

from puma560.controllers import fuzzy
from puma560.controllers.filters import (
    FirstOrderLowPass,
    butterworth2_coefficients,
    butterworth_step,
    first_order_alpha,
    first_order_step,
)
from puma560.controllers.nominal import NominalModel, regressor_dynamics
from puma560.controllers.observer import check_observer_gain, observer_estimate, observer_start, observer_update
from puma560.controllers.super_twisting import super_twisting_output, super_twisting_update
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
    assert NominalModel(6).regressor_arrays() is None
    # the compiled regressor (the laws' step) on the same states
    ab, is_cos, A, mono_j, mono_k = nom.regressor_arrays()
    xx, coef, Y = np.empty(A.shape[1]), np.empty(A.shape[0] * A.shape[1]), np.empty(A.shape[2])
    Mc, bc = np.empty((3, 3)), np.empty(3)
    for i in range(50):
        regressor_dynamics(q[i], qd[i], ab, is_cos, A, mono_j, mono_k, xx, coef, Y, Mc, bc)
        np.testing.assert_allclose(Mc, M_ref[i], rtol=1e-12, atol=1e-12 * np.abs(M_ref).max())
        np.testing.assert_allclose(bc, b_ref[i], rtol=1e-12, atol=1e-12 * np.abs(b_ref).max())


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


def butterworth(cutoff_hz, dt):
    """A one-joint Butterworth (25) over :func:`butterworth_step`: ``step(x) -> y``, ``state``."""
    b, a = butterworth2_coefficients(cutoff_hz, dt)
    state = [0.0, 0.0]

    def step(x):
        y, state[0], state[1] = butterworth_step(x, state[0], state[1], b[0], b[1], b[2], a[1], a[2])
        return y

    return step, b, a


def test_butterworth_dc_gain_and_cutoff():
    dt, fc = 1e-3, 20.0
    step, b, a = butterworth(fc, dt)
    z = np.exp(-2j * np.pi * fc * dt)
    gain = abs((b[0] + b[1] * z + b[2] * z * z) / (1 + a[1] * z + a[2] * z * z))
    assert gain == pytest.approx(1 / math.sqrt(2), rel=1e-9)  # −3 dB at the (pre-warped) cut-off
    for _ in range(2000):
        y = step(3.0)
    assert y == pytest.approx(3.0, rel=1e-9)


def test_butterworth_step_is_the_difference_equation():
    # direct form II transposed = y[k] = b0 u[k] + b1 u[k-1] + b2 u[k-2] − a1 y[k-1] − a2 y[k-2]
    step, b, a = butterworth(20.0, 1e-3)
    u = np.random.default_rng(2).normal(size=300)
    y = np.zeros_like(u)
    for k in range(len(u)):
        y[k] = b[0] * u[k] + (b[1] * u[k - 1] - a[1] * y[k - 1] if k >= 1 else 0.0) \
            + (b[2] * u[k - 2] - a[2] * y[k - 2] if k >= 2 else 0.0)
        assert step(u[k]) == pytest.approx(y[k], rel=1e-12, abs=1e-14)
    with pytest.raises(ValueError, match="cutoff_hz"):
        butterworth2_coefficients(600.0, 1e-3)


def test_first_order_lowpass_is_exact_zoh():
    f = FirstOrderLowPass(0.02, 1e-3, (1,))
    y, alpha = 0.0, first_order_alpha(0.02, 1e-3)
    assert alpha == f.alpha
    for _ in range(20):
        f.step(np.array([1.0]))
        y = first_order_step(y, 1.0, alpha)
    assert f.output[0] == pytest.approx(1 - math.exp(-1.0), rel=1e-12)
    assert y == f.output[0]
    with pytest.raises(ValueError, match="time_constant_s"):
        first_order_alpha(0.0, 1e-3)


# -- fuzzy logic system (10), (11), (60) ----------------------------------------------------


def fls_basis(z):
    """ψ(z) ``(729,)`` from the compiled memberships (the outer product of the three)."""
    mu = np.empty((3, 9))
    for k in range(3):
        fuzzy.normalised_memberships(z[k], mu[k])
    return (mu[0][:, None, None] * mu[1][None, :, None] * mu[2][None, None, :]).reshape(729), mu


@pytest.mark.parametrize("z", [[0.0, 0.0, 0.0], [0.3, -1.2, 40.0], [-9.0, 8.0, -250.0], [6.5, 0.01, 1.0]])
def test_fls_basis_sums_to_one_and_matches_literal_11(z):
    psi, mu = fls_basis(np.array(z))
    assert psi.sum() == pytest.approx(1.0, abs=1e-12)
    assert np.all(psi >= 0)
    np.testing.assert_allclose(psi, basis_reference(np.array(z)), rtol=1e-10, atol=1e-300)
    if abs(z[2]) < 20:  # no underflow: the memberships are the paper's Gaussians, normalised
        np.testing.assert_allclose(mu, memberships(np.array(z)) / memberships(np.array(z)).sum(axis=1, keepdims=True),
                                   rtol=1e-14)


def test_memberships_are_the_papers():
    mu = memberships(np.array(1.0))
    np.testing.assert_allclose(mu, np.exp(-((1.0 - np.array([-7, -5, -3, -1, 0, 1, 3, 5, 7])) ** 2) / 4))
    np.testing.assert_array_equal(fuzzy.CENTRES, [-7, -5, -3, -1, 0, 1, 3, 5, 7])


def test_fls_output_and_update_equal_literal_11_and_60():
    # 40 steps of one joint's FLS against Ŵ ← Ŵ + dt Γ (e2 ψ − 2γ Ŵ) with the literal ψ of (11)
    rng = np.random.default_rng(4)
    Gamma, gamma, dt = 1.5, 1.0, 1e-3
    decay, gain = fuzzy.euler_coefficients(np.array([Gamma]), gamma, dt)
    V = np.zeros((9, 81))
    W = rng.normal(size=729)
    V[...] = W.reshape(81, 9).T  # rule (a, b, c) = 81 a + 9 b + c at V[c, 9 a + b]
    np.testing.assert_array_equal(fuzzy.weights_as_rules(V), W)
    pair, t = np.empty(81), np.empty(81)
    for _ in range(40):
        z = rng.normal(scale=2.0, size=3)
        psi = basis_reference(z)
        _, mu = fls_basis(z)
        out = fuzzy.fls_output(V, mu[0], mu[1], mu[2], pair, t)
        assert out == pytest.approx(W @ psi, rel=1e-12, abs=1e-15)
        e2 = rng.normal()
        fuzzy.fls_update(V, mu[2], pair, decay[0], gain[0] * e2)
        W = W + dt * Gamma * (e2 * psi - 2 * gamma * W)
        np.testing.assert_allclose(fuzzy.weights_as_rules(V), W, rtol=1e-12, atol=1e-15)


# -- disturbance observer (34), (39), (40) ---------------------------------------------------


def test_do_converges_to_constant_disturbance_at_rate_K_o():
    # ṡ = Γ + Δ (33) with W̃ = 0 and constant Δ: dΔ̃/dt = −K_o Δ̃ (37), so Δ̂ = (1 − e^{−K_o t}) Δ.
    dt, K = 1e-4, np.diag([5.0, 2.0, 9.0])
    delta = np.array([1.5, -3.0, 0.7])
    s = np.array([0.2, -0.1, 0.05])
    p, dhat = np.empty(3), np.empty(3)
    observer_start(K, s, p)
    rng = np.random.default_rng(0)
    for k in range(int(1.0 / dt)):
        gamma = rng.normal(size=3)  # any known part
        observer_estimate(K, p, s, dhat)
        if k == 0:
            np.testing.assert_allclose(dhat, 0.0, atol=1e-15)
        observer_update(K, p, gamma + dhat, dt)
        s = s + dt * (gamma + delta)
    t = 1.0
    observer_estimate(K, p, s, dhat)
    np.testing.assert_allclose(dhat, delta * (1 - np.exp(-np.diag(K) * t)), rtol=2e-3)  # O(dt) Euler error
    # discrete form: exactly (1 − (1 − K dt)^N) Δ
    np.testing.assert_allclose(dhat, delta * (1 - (1 - np.diag(K) * dt) ** int(t / dt)), rtol=1e-8)


def test_do_with_a_full_gain_is_34():
    K = np.array([[5.0, 1.0, 0.0], [1.0, 4.0, 0.5], [0.0, 0.5, 6.0]])
    rng = np.random.default_rng(1)
    s, g = rng.normal(size=3), rng.normal(size=3)
    p, dhat = np.empty(3), np.empty(3)
    observer_start(K, s, p)
    np.testing.assert_allclose(p, -K @ s, rtol=1e-15)
    observer_update(K, p, g, 1e-3)
    np.testing.assert_allclose(p, -K @ s - 1e-3 * K @ g, rtol=1e-14)
    observer_estimate(K, p, s, dhat)
    np.testing.assert_allclose(dhat, p + K @ s, rtol=1e-14)


def test_do_gain_condition_40():
    check_observer_gain(np.diag([0.51, 1, 1]))
    with pytest.raises(ValueError, match="1/2"):
        check_observer_gain(np.diag([0.5, 5, 5]))


# -- super-twisting (48)–(49) --------------------------------------------------------------


def test_super_twisting_reaches_zero_in_finite_time():
    # Scalar σ̇ = −v + d(t), d = 0.5 sin(t) + 1 (|ḋ| <= 0.5 < k_s): (50) reaches σ = 0 in finite
    # time; after that |σ| stays at the discretisation level O(dt²)-O(dt).
    dt = 1e-4
    alpha = first_order_alpha(0.02, dt)
    sigma, xi, k_s, rho_s, w_eq = 2.0, 0.0, 3.0, 0.0, 0.0
    hist, ks = [], []
    for k in range(int(4.0 / dt)):
        t = k * dt
        v = super_twisting_output(10.0, sigma, xi)
        xi, k_s, rho_s, delta_s, w_eq = super_twisting_update(sigma, xi, k_s, rho_s, w_eq, dt, 3.0, 1.99, 3.0, 5.0,
                                                              alpha)
        sigma = sigma + dt * (-v + 0.5 * math.sin(t) + 1.0)
        hist.append(abs(sigma))
        ks.append(k_s)
    hist = np.array(hist)
    t_reach = np.argmax(hist < 1e-4) * dt
    assert 0 < t_reach < 1.0  # finite-time bound ~ 2 sqrt(|σ0|)/μ1 + ... well under 1 s
    assert hist[int(1.5 / dt):].max() < 1e-4  # and it stays there
    assert 2.9 <= min(ks) and max(ks) <= 3.0 / (1 - 1 / 1.99) + 0.1


def test_super_twisting_one_step_is_48_49():
    sigma, xi, k_s, rho_s, w_eq, dt, alpha = -0.25, 0.3, 4.0, 0.2, 1.0, 1e-3, 0.05
    assert super_twisting_output(10.0, sigma, xi) == pytest.approx(-10.0 * 0.5 + 0.3, rel=1e-15)
    drive = -k_s
    w_new = w_eq + alpha * (drive - w_eq)
    delta = k_s - abs(w_new) / 1.99 - 3.0
    expected = (xi + dt * drive, max(k_s - dt * (3.0 + rho_s) * np.sign(delta), 0.0), rho_s + dt * 5.0 * abs(delta),
                delta, w_new)
    got = super_twisting_update(sigma, xi, k_s, rho_s, w_eq, dt, 3.0, 1.99, 3.0, 5.0, alpha)
    np.testing.assert_allclose(got, expected, rtol=1e-14)
