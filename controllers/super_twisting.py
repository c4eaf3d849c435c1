"""Adaptive dual-layer super-twisting switching term (48)–(49) of Section IV-C.

Written in acceleration units (the torque is ``u_s = −Λ⁻¹ v = −M(q) v``)::

    v   = μ1 |σ|^{1/2} sign(σ) + ξ,          dξ/dt = k_s(t) sign(σ)            (48)
    δ_s = k_s − |w_eq| / v1 − v0
    dk_s/dt = −(ϱ0 + ϱ_s) sign(δ_s),         dϱ_s/dt = β_s |δ_s|               (49)

``w_eq`` is a low-pass filtered ``k_s sign(σ)``.  Choices (the paper is silent or
inconsistent):

* (49) says "``k_s sign(s)``"; we filter ``k_s sign(σ)``, the discontinuous term that
  actually enters (48) (Edwards & Shtessel's equivalent-control estimate).
* The filter is first order, time constant ``weq_time_constant_s`` = 0.02 s (default).
* Initial values: ``ξ(0) = 0``, ``ϱ_s(0) = 0``, ``k_s(0) = v0`` (the lower bound of the
  outer layer), ``w_eq(0) = 0``.
* ``k_s`` is kept ``>= 0`` (a negative super-twisting gain is never meant).

Note (a consequence of Table I as printed): with ``v1 = 1.99 > 1`` and
``|w_eq| <= k_s``, ``δ_s >= k_s (1 − 1/v1) − v0``, so ``k_s`` cannot rise above
``v0 / (1 − 1/v1) ≈ 5.97``; the outer layer keeps ``k_s`` in about ``[v0, 6]``.

Discretisation: explicit Euler at the control period, the output ``v[k]`` using the state
at step ``k``.

Compiled, per joint: :func:`super_twisting_output` (48) and :func:`super_twisting_update`
(48)–(49), composed by :mod:`controllers.compiled`.
"""

from __future__ import annotations

import math

from ._compile import jit, sign
from .filters import first_order_step

__all__ = ["super_twisting_output", "super_twisting_update"]


@jit
def super_twisting_output(mu1, sigma, xi):
    """``v = μ1 |σ|^{1/2} sign σ + ξ`` (48) of one joint (acceleration; ``u_s = −Λ⁻¹ v``)."""
    return mu1 * math.sqrt(abs(sigma)) * sign(sigma) + xi


@jit
def super_twisting_update(sigma, xi, k_s, rho_s, w_eq, dt, v0, v1, rho0, beta_s, alpha):
    """One period of (48)–(49) for one joint; returns the new ``(ξ, k_s, ϱ_s, δ_s, w_eq)``.

    ``ξ ← ξ + dt k_s sign σ``; ``w_eq`` low-passes ``k_s sign σ`` (``alpha`` of
    :func:`controllers.filters.first_order_alpha`); ``δ_s = k_s − (|w_eq|/v1 + v0)`` with the new
    ``w_eq``; ``k_s ← max(k_s − dt (ϱ0 + ϱ_s) sign δ_s, 0)``; ``ϱ_s ← ϱ_s + dt β_s |δ_s|``.
    """
    drive = k_s * sign(sigma)
    xi = xi + dt * drive
    w_eq = first_order_step(w_eq, drive, alpha)
    delta = k_s - (abs(w_eq) / v1 + v0)
    k_s = max(k_s - dt * (rho0 + rho_s) * sign(delta), 0.0)
    rho_s = rho_s + dt * beta_s * abs(delta)
    return xi, k_s, rho_s, delta, w_eq
