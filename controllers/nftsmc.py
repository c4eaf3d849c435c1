"""NFTSMC: nonsingular fast terminal sliding mode control, Appendix A, (72)–(79).

``x^[a] = |x|^a sign(x)`` element-wise; ``e = q − q_d``::

    σ = e + k1 e^[λ] + k2 ė^[p/q]                                           (72)
    σ̇ = ė + k1 λ|e|^{λ−1} ė + k2 (p/q) |ė|^{p/q−1} ë                         (73)
    u = u_eq − u_s                                                          (74)
    u_eq = Λ⁻¹( −(q/(p k2)) (ė^[2−p/q] + k1 λ|e|^{λ−1} ė^[2−p/q]) − f + ẍ_d )  (75)
    u_s = Λ⁻¹ (ρ̂ + ν) σ / (|σ| + ϱ)                                        (77) + (79)
    dρ̂/dt = |σ|/k if |σ| >= a, else 0                                       (78)

Table I: ``k1, k2, λ, p, q = 10, 5, 1.4, 9, 7``; ``k, a, ϱ = 1/3, 0.01, 0.1`` (printed in
the AFISMC-DO row, but they are the parameters of (78)–(79)).

Ambiguities and choices:

* (73) prints ``Λu + f + δ + Ξ`` for the last factor; it is ``ë = q̈ − ẍ_d`` (the ``−ẍ_d``
  is dropped in print), which is what :func:`surface_derivative` uses.
* Sign of (79): (79) prints ``u_s = −Λ⁻¹(ρ̂ + ν) σ/(|σ| + ϱ)``, but with ``u = u_eq − u_s``
  (74) that gives ``σ̇ ∝ +(ρ̂ + ν) sat(σ)`` and V̇ > 0.  (79) replaces ``sign(σ)`` in (77),
  so we use ``u_s = +Λ⁻¹(ρ̂ + ν) σ/(|σ| + ϱ)`` in ``u = u_eq − u_s``, which gives
  ``σ̇ = k2 (p/q) |ė|^{p/q−1} (−(ρ̂ + ν) σ/(|σ| + ϱ) + δ + Ξ)`` and V̇ < 0 outside the layer.
* (78) is written with ``‖σ‖`` and a single ρ̂; Fig. 6 shows one gain per joint, so we
  adapt one ``ρ̂_i`` per joint with ``|σ_i|`` (``adapt_per_joint=True``, default);
  ``adapt_per_joint=False`` gives the literal scalar law with the Euclidean ``‖σ‖``.
* ``ρ̂(0)`` is not stated.  Default ``rho_hat0 = 10`` rad/s², the same known bound as
  ISMC's ρ.  The result depends strongly on it: over 40 s in normal operation, per-joint
  RMSE ≈ (0.016, 0.012, 0.053) rad with ρ̂(0) = 0, (0.005, 0.004, 0.034) with 5, and
  (0.0016, 0.0014, 0.0071) with 20, because the dead zone ``a`` and the boundary layer ``ϱ``
  stop the adaptation (78) once ``|σ| < a``.  ``ν = 0.1`` (not stated).

Anti-windup (``anti_windup=True``, default): **conditional adaptation** of (78).  While
joint ``i``'s command is saturated and raising ``ρ̂_i`` would push it further past the limit
(``∂u_i/∂ρ̂_i = −M_ii σ_i/(|σ_i| + ϱ)``, so when ``σ_i`` and the excess ``u_i − sat(u_i)`` have
opposite signs), ``ρ̂_i`` is held: the gain cannot grow on an error the actuator cannot
remove.  (78) only ever raises ``ρ̂``, so holding it keeps the Lyapunov argument's
``ρ̂ >= ρ̂(0)`` and its boundedness; outside saturation (78) is unchanged.  The scalar law
(``adapt_per_joint=False``) holds ``ρ̂`` when any joint is in that state.  ``anti_windup=False``:
the literal (78).

Parameters (Table I, and the choices above):

===============  =======  ==========================================================
name             default  meaning
===============  =======  ==========================================================
k1, k2           10, 5    gains of the surface (72)
lam              1.4      exponent λ of (72), λ > p/q
p, q             9, 7     odd integers of the exponent p/q of (72), 1 < p/q < 2
k                1/3      rate of the adaptive law (78), dρ̂/dt = |σ|/k
a                0.01     dead zone of (78)
varrho           0.1      boundary-layer width ϱ of (79)
nu               0.1      ν of (77), rad/s² (not stated)
rho_hat0         10       ρ̂(0) of (78), rad/s² (not stated)
adapt_per_joint  True     one ρ̂ per joint (True) or the scalar ‖σ‖ law (False)
anti_windup      True     conditional adaptation of (78) under saturation (above)
===============  =======  ==========================================================

Signals: ``sigma``, ``rho_hat``, ``u0`` (= u_eq, N m), ``us`` (N m, the torque *subtracted*).
"""

from __future__ import annotations

from typing import ClassVar

import numpy as np

from .base import ANTI_WINDUP, Controller, ParamSpec

__all__ = ["NFTSMC", "surface", "surface_derivative", "signed_power"]


def signed_power(x: np.ndarray, a: float) -> np.ndarray:
    """``x^[a] = |x|^a sign(x)``."""
    return np.abs(x) ** a * np.sign(x)


def surface(e, ed, *, k1, k2, lam, p, q):
    """σ of (72)."""
    return e + k1 * signed_power(e, lam) + k2 * signed_power(ed, p / q)


def surface_derivative(e, ed, edd, *, k1, k2, lam, p, q):
    """σ̇ of (73), with ``edd = ë``."""
    return ed + k1 * lam * np.abs(e) ** (lam - 1) * ed + k2 * (p / q) * np.abs(ed) ** (p / q - 1) * edd


class NFTSMC(Controller):
    """Nonsingular fast terminal SMC with adaptive gain (78) and boundary layer (79)."""

    name: ClassVar[str] = "nftsmc"
    PARAMETERS: ClassVar[dict[str, ParamSpec]] = {
        "k1": ParamSpec(10.0, "gain", "k1 of the surface (72)"),
        "k2": ParamSpec(5.0, "gain", "k2 of the surface (72)"),
        "lam": ParamSpec(1.4, "pos", "exponent λ of (72), λ > p/q"),
        "p": ParamSpec(9, "odd", "odd numerator p of the exponent p/q in (72)"),
        "q": ParamSpec(7, "odd", "odd denominator q of the exponent p/q in (72)"),
        "k": ParamSpec(1.0 / 3.0, "pos", "k of the adaptive law (78): dρ̂/dt = |σ|/k"),
        "a": ParamSpec(0.01, "pos0", "dead zone a of the adaptive law (78)"),
        "varrho": ParamSpec(0.1, "pos", "boundary-layer width ϱ of (79)"),
        "nu": ParamSpec(0.1, "pos0", "ν of (77), rad/s²"),
        "rho_hat0": ParamSpec(10.0, "gain0", "initial estimate ρ̂(0) of (78), rad/s²"),
        "adapt_per_joint": ParamSpec(True, "bool", "one ρ̂ per joint (True) or the scalar ‖σ‖ law (False)"),
        "anti_windup": ANTI_WINDUP,
    }
    SIGNALS: ClassVar[tuple[str, ...]] = ("sigma", "rho_hat", "u0", "us")

    def _check_params(self, p) -> None:
        r = p["p"] / p["q"]
        if not 1 < r < 2:
            raise ValueError(f"p/q must satisfy 1 < p/q < 2 (Appendix A), found p={p['p']}, q={p['q']} (p/q={r})")
        if not p["lam"] > r:
            raise ValueError(f"lam must satisfy lam > p/q = {r} (Appendix A), found lam={p['lam']}")

    def _allocate(self, batch: int) -> None:
        self._M = np.zeros((batch, self.n, self.n))
        self._b = np.zeros((batch, self.n))
        self.rho_hat = np.zeros((batch, self.n))

    def _reset_envs(self, mask) -> None:
        self.rho_hat[mask] = self.params["rho_hat0"]

    def _compute(self, q, qd, q_d, qd_d, qdd_d):
        P = self.params
        k1, k2, lam, r = P["k1"], P["k2"], P["lam"], P["p"] / P["q"]
        e = q - q_d
        ed = qd - qd_d
        sigma = surface(e, ed, k1=k1, k2=k2, lam=lam, p=P["p"], q=P["q"])  # (72)
        M, b = self.nominal.dynamics(q, qd, self._M, self._b)
        ed_pow = signed_power(ed, 2.0 - r)
        a_eq = qdd_d - (1.0 / (r * k2)) * (ed_pow + k1 * lam * np.abs(e) ** (lam - 1) * ed_pow)  # (75), + f
        a_s = (self.rho_hat + P["nu"]) * sigma / (np.abs(sigma) + P["varrho"])  # (77) with (79)
        u_eq = np.einsum("bij,bj->bi", M, a_eq) + b
        u_s = np.einsum("bij,bj->bi", M, a_s)
        u = u_eq - u_s  # (74)
        self._signals = {"sigma": sigma, "rho_hat": self.rho_hat.copy(), "u0": u_eq, "us": u_s}
        # (78)
        if P["adapt_per_joint"]:
            mag = np.abs(sigma)
        else:
            mag = np.broadcast_to(np.linalg.norm(sigma, axis=1, keepdims=True), sigma.shape)
        rate = np.where(mag >= P["a"], mag / P["k"], 0.0)
        excess = self._excess(u)
        if excess is not None:  # conditional adaptation: hold ρ̂ where it would deepen a saturation
            deepens = sigma * excess < 0.0
            if not P["adapt_per_joint"]:
                deepens = np.broadcast_to(deepens.any(axis=1, keepdims=True), sigma.shape)
            rate = np.where(deepens, 0.0, rate)
        self.rho_hat += self.dt * rate
        return u
