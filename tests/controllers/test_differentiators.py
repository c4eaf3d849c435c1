"""The velocity estimators against the theory of Levant's differentiator [63].

References: A. Levant, "Higher-order sliding modes, differentiation and output-feedback
control", Int. J. Control 76(9/10), 924-941 (2003): for ``|f^(n+1)| <= L`` the n-th order
differentiator is exact after a finite transient (Theorem 5); with sampling step tau the
error of ``z_k`` is ``O(L tau^(n-k+1))``, with a measurement error of size eps it is
``O(L^(k/(n+1)) eps^((n-k+1)/(n+1)))`` (Theorems 6-7, proved by the homogeneity of the
differentiator under ``t -> kappa t``, ``eps -> kappa^(n+1) eps``).
"""

from __future__ import annotations

import numpy as np
import pytest

from puma560 import controllers
from puma560.controllers.differentiators import DifferenceLowPass, LevantDifferentiator, make_velocity_estimator


def _run(diff: LevantDifferentiator, samples: np.ndarray, level: int = 1) -> np.ndarray:
    """Feed ``samples`` (T, cols) one by one; the history of ``z[level]`` (T, cols)."""
    out = np.empty_like(samples)
    for k in range(samples.shape[0]):
        diff.step(samples[k][None, :])
        out[k] = diff.z[level, 0]
    return out


@pytest.mark.parametrize("order", [1, 2, 3])
def test_finite_time_exactness_sampling_accuracy(order):
    # f = sin t, |f^(n+1)| <= 1 <= L = 2.  After a finite transient (independent of tau)
    # the first-derivative error is O(L tau^n) (Theorem 7 with k = 1): halving tau divides
    # it by 2^n.  The estimate after the step with f_k predicts f'(t_(k+1)).
    errors, settle = [], []
    for dt in (1e-3, 5e-4, 2.5e-4):
        T = int(8.0 / dt)
        t = np.arange(T) * dt
        z1 = _run(LevantDifferentiator(order, 2.0, dt, (1, 1)), np.sin(t)[:, None])[:, 0]
        err = np.abs(z1 - np.cos(t + dt))
        errors.append(err[int(5.0 / dt):].max())
        outside = np.nonzero(err >= 0.02)[0]  # the transient: the last sample outside 0.02 rad/s
        settle.append((outside[-1] + 1) * dt)
    slope = np.polyfit(np.log([1e-3, 5e-4, 2.5e-4]), np.log(errors), 1)[0]
    assert slope == pytest.approx(order, abs=0.1)
    # a finite transient, the same whatever tau (the continuous-time reaching time of
    # Theorem 5), after which the error stays at the sampling floor
    assert max(settle) < 4.5 and max(settle) - min(settle) < 0.01


@pytest.mark.parametrize("order", [1, 2])
def test_homogeneity_gives_the_noise_exponent(order):
    # Levant's proof: under t -> kappa t, eps -> kappa^(n+1) eps the differentiator maps
    # onto itself, so z_k -> kappa^(n+1-k) z_k.  The discrete scheme (Euler + Taylor terms)
    # keeps this exactly when tau scales with t.  Signal 0, noise eps sin(omega t + 0.3):
    # the sup of |z_k| must scale as eps^((n-k+1)/(n+1)), to rounding.
    L, eps0, tau0, omega0 = 5.0, 1e-4, 1e-3, 40.0
    sups = {k: [] for k in range(1, order + 1)}
    kappas = (1.0, 0.5, 0.25)
    for kappa in kappas:
        eps, tau, omega = eps0 * kappa ** (order + 1), tau0 * kappa, omega0 / kappa
        t = np.arange(4000) * tau
        noise = (eps * np.sin(omega * t + 0.3))[:, None]
        for k in sups:
            sups[k].append(np.abs(_run(LevantDifferentiator(order, L, tau, (1, 1)), noise, level=k)).max())
    for k, values in sups.items():
        eps_ratio = np.array(kappas) ** (order + 1)
        expected = values[0] * eps_ratio ** ((order - k + 1) / (order + 1))
        np.testing.assert_allclose(values, expected, rtol=1e-9)


def test_noise_scaling_exponent_on_a_known_signal():
    # f = sin t with uniform noise of size eps at a fixed small step (tau = 1e-4, so the
    # sampling term L tau^2 ~ 1e-8 is far below the noise term): the first-derivative error
    # of the 2nd-order differentiator scales as eps^(2/3), the second's as eps^(1/3).
    dt, L = 1e-4, 2.0
    eps = np.array([1e-5, 1e-4, 1e-3, 1e-2])
    rng = np.random.default_rng(0)
    T = int(6.0 / dt)
    t = np.arange(T) * dt
    f = np.sin(t)[:, None] + eps[None, :] * rng.uniform(-1.0, 1.0, (T, eps.size))
    d = LevantDifferentiator(2, L, dt, (1, eps.size))
    z1, z2 = np.empty_like(f), np.empty_like(f)
    for k in range(T):
        d.step(f[k][None, :])
        z1[k], z2[k] = d.z[1, 0], d.z[2, 0]
    late = slice(int(3.0 / dt), None)
    e1 = np.abs(z1 - np.cos(t + dt)[:, None])[late].max(axis=0)
    e2 = np.abs(z2 + np.sin(t + dt)[:, None])[late].max(axis=0)
    assert np.polyfit(np.log(eps), np.log(e1), 1)[0] == pytest.approx(2 / 3, abs=0.06)
    assert np.polyfit(np.log(eps), np.log(e2), 1)[0] == pytest.approx(1 / 3, abs=0.08)


def test_difference_low_pass_on_a_ramp_and_a_sine():
    # f = 2 t: the backward difference is exactly 2; the first-order low-pass starting at 0
    # reaches 2 (1 - exp(-k dt / T_c)) with T_c = 1 / (2 pi f_c).
    dt, fc = 1e-3, 50.0
    d = DifferenceLowPass(fc, dt, (1, 1))
    out = np.array([d.step(np.array([[2.0 * k * dt]]))[0, 0] for k in range(200)])
    k = np.arange(200)
    alpha = 1.0 - np.exp(-dt * 2 * np.pi * fc)
    np.testing.assert_allclose(out, 2.0 * (1.0 - (1.0 - alpha) ** k), rtol=1e-12, atol=1e-12)
    # a sine well inside the pass band: amplitude ~ 1 / sqrt(1 + (f / f_c)^2) after the transient
    d = DifferenceLowPass(fc, dt, (1, 1))
    w = 2 * np.pi * 5.0
    out = np.array([d.step(np.array([[np.sin(w * j * dt)]]))[0, 0] for j in range(4000)])
    assert np.abs(out[2000:]).max() / w == pytest.approx(1 / np.sqrt(1 + (5.0 / fc) ** 2), rel=0.01)


def test_batched_state_and_resets_match_single_runs():
    rng = np.random.default_rng(1)
    a, b = rng.standard_normal((300, 3)).cumsum(0) * 1e-3, rng.standard_normal((300, 3)).cumsum(0) * 1e-3
    for source in ("levant", "difference"):
        single = make_velocity_estimator(source, None, 1e-3, (1, 3))
        ref_a = np.array([single.step(x[None]).copy()[0] for x in a])
        batch = make_velocity_estimator(source, None, 1e-3, (2, 3))
        both = np.array([batch.step(np.stack([x, y])).copy() for x, y in zip(a, b)])
        np.testing.assert_array_equal(both[:, 0], ref_a)
        # resetting env 1 restarts it from its next sample, env 0 is untouched
        batch.reset(np.array([False, True]))
        nxt = batch.step(np.stack([a[-1] + 1e-3, b[0]])).copy()
        fresh = make_velocity_estimator(source, None, 1e-3, (1, 3)).step(b[0][None])
        np.testing.assert_array_equal(nxt[1], fresh[0])


def test_controller_velocity_source_replaces_qd_before_the_law():
    # CTC with velocity="levant" equals CTC fed observations whose qd is the estimator's output
    n, dt = 3, 1e-3
    rng = np.random.default_rng(2)
    obs = np.zeros((50, 15))
    obs[:, :3] = rng.standard_normal((50, 3)).cumsum(0) * 1e-3
    obs[:, 3:6] = 123.0  # garbage: must be ignored
    c = controllers.make_controller("ctc", None, active_joints=n, control_dt=dt, velocity="levant",
                                    velocity_options={"lipschitz": 50.0})
    ref = controllers.make_controller("ctc", None, active_joints=n, control_dt=dt)
    est = LevantDifferentiator(2, 50.0, dt, (1, 3))
    for k, o in enumerate(obs):
        u, _ = c.predict(o, episode_start=np.array([k == 0]))
        o2 = o.copy()
        o2[3:6] = est.step(o[None, :3])[0]
        np.testing.assert_allclose(c.velocity_estimate[0], o2[3:6], rtol=0, atol=0)
        np.testing.assert_array_equal(u, ref.predict(o2)[0])
    # episode_start resets the estimator: the same first call gives the same torque again
    first = c.predict(obs[0], episode_start=np.array([True]))[0]
    c2 = controllers.make_controller("ctc", None, active_joints=n, control_dt=dt, velocity="levant",
                                     velocity_options={"lipschitz": 50.0})
    np.testing.assert_array_equal(first, c2.predict(obs[0])[0])


@pytest.mark.parametrize("name", controllers.available())
def test_every_controller_takes_a_velocity_source(name):
    for velocity in ("measured", "levant", "difference"):
        c = controllers.make_controller(name, None, active_joints=3, control_dt=1e-3, velocity=velocity)
        u, _ = c.predict(np.zeros((2, 15)))
        assert u.shape == (2, 3) and np.all(np.isfinite(u))


@pytest.mark.parametrize("kwargs, match", [
    ({"velocity": "tacho"}, "velocity must be one of"),
    ({"velocity": "levant", "velocity_options": {"order": 7}}, "order must be an integer 1-5"),
    ({"velocity": "levant", "velocity_options": {"lipschitz": -1.0}}, "lipschitz must be a positive"),
    ({"velocity": "levant", "velocity_options": {"cutoff_hz": 5.0}}, "unknown field"),
    ({"velocity": "difference", "velocity_options": {"cutoff_hz": 0.0}}, "cutoff_hz must be a positive"),
    ({"velocity": "measured", "velocity_options": {"order": 2}}, "velocity_options apply"),
])
def test_bad_velocity_arguments(kwargs, match):
    with pytest.raises(ValueError, match=match):
        controllers.make_controller("pid", None, active_joints=3, control_dt=1e-3, **kwargs)


@pytest.mark.parametrize("bad", ["5", True, 1 + 2j])
def test_lipschitz_must_be_a_real_number(bad):
    with pytest.raises(ValueError, match="lipschitz"):
        LevantDifferentiator(order=2, lipschitz=bad, dt=1e-3, shape=(1, 3))
