"""Literal per-equation oracles of the ISMC family (tests only; slow).

The package has one implementation of each law: the compiled step of
:mod:`controllers.compiled`, a composition of the compiled paper pieces.  The oracles here
are the equations of the paper transcribed one by one in numpy, unbatched and unoptimised,
so that the tests can hold the compiled laws against them:

* :func:`memberships` -- the 9 Gaussians of Section V, ``exp(−(x − c)² / 4)``;
* :func:`basis_reference` -- (10)–(11) rule by rule over the 729 rules of the product rule base;
* :class:`FamilyReference` -- ISMC (16)–(21), FISMC (24)–(30), FISMC-DO (34), (42), (45) and
  AFISMC-DO (42)–(60), one env: every ``Λ⁻¹`` is ``inv(Λ)`` with ``Λ = inv(M)``, ``M`` and
  ``C q̇ + G`` come from MuJoCo calls on the controller's ``MjData``
  (:meth:`~controllers.nominal.NominalModel.dynamics_reference`, not the fitted regressor), ψ is
  :func:`basis_reference`, ``Ŵ`` is updated by (60) as written, ``Ŵ + dt Γ (e2 ψ − 2γ Ŵ)``, the
  Butterworth filter (25) is its difference equation ``y[k] = Σ b u − Σ a y``, the DO (34), the
  super-twisting law (48)–(49) and its ``w_eq`` low-pass are their Euler steps.

With the anti-windup and ``action_limits`` (the controller's ``_limits``), ``sat(u)`` enters
(42) as ``Λ(sat(u) − u_s) + Π``, (34) as ``Λ sat(u)`` and (25) as its input, and (60) drops its
drive where ``e2_i (u_i − sat(u_i)) < 0`` (the schemes of :mod:`controllers.ismc` and
:mod:`controllers.fismc`).

Tolerance.  The compiled step and the oracle compute the same algebra in a different order
(``M x`` instead of ``inv(inv(M)) x``, a Cholesky solve instead of ``inv``, the FLS output
factorised, (60) as ``d Ŵ + c ψ``, the regressor instead of MuJoCo's calls), so they agree to
rounding: ~1e-14 relative on unsaturated steps, asserted at 1e-12.  Saturated, the
anti-windup's ``M⁻¹(u − sat u)`` adds ~1e-16 differences that AFISMC-DO's ``μ1 |σ|^{1/2}``
amplifies near ``σ = 0`` (an infinite slope), bounded at ~1e-10: asserted at 1e-8.
"""

from __future__ import annotations

import itertools

import numpy as np

from puma560.controllers.filters import butterworth2_coefficients
from puma560.controllers.fuzzy import CENTRES, WIDTH_SQUARED, input_scaling

#: rule (a, b, c) of the product rule base is index 81 a + 9 b + c
_RULES = np.array(list(itertools.product(range(9), repeat=3)))


def memberships(x: np.ndarray) -> np.ndarray:
    """``μ_a(x) = exp(−(x − c_a)² / 4)`` for the 9 Gaussians, shape ``x.shape + (9,)``."""
    x = np.asarray(x, dtype=np.float64)
    return np.exp(-((x[..., None] - CENTRES) ** 2) / WIDTH_SQUARED)


def basis_reference(z: np.ndarray) -> np.ndarray:
    """(10)–(11) rule by rule for one input vector ``z`` ``(3,)``: ψ ``(729,)``.

    The firing strengths ``Π_k μ`` are formed as exponentials of summed exponents, with the
    largest subtracted (a common factor of numerator and denominator of (11)), so the result
    is (11) exactly but without 0/0 where every Gaussian underflows.
    """
    z = np.asarray(z, dtype=np.float64)
    expo = -((z[:, None] - CENTRES) ** 2) / WIDTH_SQUARED  # (3, 9) log-memberships
    log_firing = expo[0, _RULES[:, 0]] + expo[1, _RULES[:, 1]] + expo[2, _RULES[:, 2]]
    firing = np.exp(log_firing - log_firing.max())
    return firing / firing.sum()


class FamilyReference:
    """Literal single-env transcription of ``controller``'s law (ISMC, FISMC, FISMC-DO or
    AFISMC-DO, read from its ``USE_FLS``, ``USE_DO``, ``SUPER_TWISTING`` and parameters).

    :meth:`step` takes one observation ``(5 n,)`` and returns ``u``; :attr:`last` holds the
    signals of the step under the controller's signal names, :attr:`W` the weights
    ``(n, 729)``.  :meth:`reset` restarts it (as ``episode_start``).
    """

    def __init__(self, controller):
        self.c = controller
        self.p = controller.params
        self.use_fls, self.use_do, self.sta = controller.USE_FLS, controller.USE_DO, controller.SUPER_TWISTING
        self.gain = None if self.sta else np.asarray(controller._switch_gain(), dtype=np.float64)
        if self.use_fls:
            self.bb, self.ab = butterworth2_coefficients(self.p["u_filter_cutoff_hz"], controller.dt)
            self.z_offset, self.z_gain = input_scaling(self.p["fls_input_scaling"], controller.n)
        self.limits = controller._limits
        self.reset()

    def reset(self) -> None:
        n = self.c.n
        self.first = True
        self.W = np.zeros((n, 729))
        self.xi = np.zeros(n)
        self.k_s = np.full(n, self.p["k_s0"]) if self.sta else np.zeros(n)
        self.rho_s = np.zeros(n)
        self.weq = np.zeros(n)
        self.integral = np.zeros(n)
        self.pdo = np.zeros(n)
        self.u_hist = [np.zeros(n), np.zeros(n)]  # sat(u)[k-1], sat(u)[k-2]
        self.uf_hist = [np.zeros(n), np.zeros(n)]  # u_f[k-1], u_f[k-2] (filter outputs)

    def step(self, obs: np.ndarray) -> np.ndarray:
        c, p = self.c, self.p
        n, dt = c.n, c.dt
        q, qd, q_d, qd_d, qdd_d = (obs[i * n : (i + 1) * n] for i in range(5))
        M, b = c.nominal.dynamics_reference(q[None], qd[None])  # MuJoCo calls, not the regressor
        M, b = M[0], b[0]
        Lam = np.linalg.inv(M)
        Lam_inv = np.linalg.inv(Lam)
        f = Lam @ (-b)
        lam, K1, K2 = p["lam"], np.diag(p["K1"]), np.diag(p["K2"])
        K_o = p["K_o"] if self.use_do else np.zeros((n, n))
        e = q - q_d
        ed = qd - qd_d
        s = ed + lam * e  # (16)
        if self.first:
            self.s0 = s.copy()
            self.pdo = -K_o @ s  # Δ̂(0) = 0
            self.first = False
        u_f = self.uf_hist[0]  # the filter's output for u[0..k-1] (25)
        if self.use_fls:
            psi = np.array([basis_reference((np.array([q[i], qd[i], u_f[i]]) - self.z_offset[i]) * self.z_gain[i])
                            for i in range(n)])
            fls = np.array([self.W[i] @ psi[i] for i in range(n)])  # Ŵᵀψ (11)
        else:
            fls = np.zeros(n)
        dhat = self.pdo + K_o @ s if self.use_do else np.zeros(n)  # (34)
        e1 = e
        alpha1_dot = -K1 @ ed + qdd_d  # α1 = −K1 e1 + q̇_d (54)
        e2 = qd - (-K1 @ e1 + qd_d)  # (52)
        u0 = Lam_inv @ (-f - fls - dhat + alpha1_dot - e1 - K2 @ e2)  # (59)
        Pi = f + fls + lam * ed - qdd_d + dhat  # (41)
        sigma = s - self.s0 - self.integral  # (18), (27), (42)
        if self.sta:
            v = p["mu1"] * np.sqrt(np.abs(sigma)) * np.sign(sigma) + self.xi  # (48)
        else:
            v = self.gain * np.sign(sigma)  # (21), (30), (45)
        us = -Lam_inv @ v
        u = u0 + us  # (20), (44)
        applied = u if self.limits is None else np.clip(u, -self.limits, self.limits)  # sat(u)
        self.integral = self.integral + dt * (Lam @ (applied - us) + Pi)  # = Λu0 + Π unsaturated
        if self.use_do:
            gamma_hat = Lam @ applied + f + fls + lam * ed - qdd_d
            self.pdo = self.pdo - dt * K_o @ (gamma_hat + dhat)  # (34)
        if self.use_fls:
            drive_on = (e2 * (u - applied)) >= 0.0  # (60)'s drive is dropped where it deepens the saturation
            for i in range(n):
                self.W[i] = self.W[i] + dt * p["Gamma"][i] * (drive_on[i] * e2[i] * psi[i] - 2 * p["gamma"] * self.W[i])
            # Butterworth y[k] = b0 u[k] + b1 u[k-1] + b2 u[k-2] - a1 y[k-1] - a2 y[k-2]
            bb, ab = self.bb, self.ab
            y = (bb[0] * applied + bb[1] * self.u_hist[0] + bb[2] * self.u_hist[1]
                 - ab[1] * self.uf_hist[0] - ab[2] * self.uf_hist[1])
            self.u_hist = [applied.copy(), self.u_hist[0]]
            self.uf_hist = [y, self.uf_hist[0]]
        delta_s = np.zeros(n)
        if self.sta:  # (48)–(49)
            drive = self.k_s * np.sign(sigma)
            self.xi = self.xi + dt * drive
            alpha = 1.0 - np.exp(-dt / p["weq_time_constant_s"])
            self.weq = self.weq + alpha * (drive - self.weq)
            delta_s = self.k_s - np.abs(self.weq) / p["v1"] - p["v0"]
            self.k_s = np.maximum(self.k_s - dt * (p["rho0"] + self.rho_s) * np.sign(delta_s), 0.0)
            self.rho_s = self.rho_s + dt * p["beta_s"] * np.abs(delta_s)
        all_signals = {
            "sigma": sigma, "s": s, "u0": u0, "us": us, "u_switching": us,
            "u_nominal": Lam_inv @ (-f + alpha1_dot - e1 - K2 @ e2),
            "fls_output": fls, "u_f": u_f, "u_fls": -Lam_inv @ fls,
            "disturbance_estimate": dhat, "u_do": -Lam_inv @ dhat,
            "k_s": self.k_s, "xi": self.xi, "rho_s": self.rho_s, "delta_s": delta_s, "w_eq": self.weq,
        }
        self.last = {k: np.array(all_signals[k]) for k in c.SIGNALS}
        return u


class BatchReference:
    """``batch`` :class:`FamilyReference` of one controller, stepped like its batched ``predict``
    (``episode_start`` resets the envs where True); :attr:`last` stacks the signals ``(batch, n)``."""

    def __init__(self, make_controller, batch: int):
        self.refs = [FamilyReference(make_controller()) for _ in range(batch)]

    def step(self, obs: np.ndarray, episode_start: np.ndarray | None = None) -> np.ndarray:
        if episode_start is not None:
            for ref, start in zip(self.refs, episode_start):
                if start:
                    ref.reset()
        u = np.stack([ref.step(o) for ref, o in zip(self.refs, obs)])
        self.last = {k: np.stack([ref.last[k] for ref in self.refs]) for k in self.refs[0].last}
        return u
