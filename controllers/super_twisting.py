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
"""

from __future__ import annotations

import numpy as np

from .filters import FirstOrderLowPass

__all__ = ["AdaptiveSuperTwisting"]


class AdaptiveSuperTwisting:
    """Batched adaptive dual-layer STA; state arrays ``(n_envs, n)``."""

    def __init__(
        self,
        *,
        mu1: np.ndarray,
        v0: float,
        v1: float,
        rho0: float,
        beta_s: float,
        weq_time_constant_s: float,
        dt: float,
        batch: int,
        n: int,
        k_s0: float | None = None,
    ):
        self.mu1 = np.asarray(mu1, dtype=np.float64)
        self.v0, self.v1, self.rho0, self.beta_s = float(v0), float(v1), float(rho0), float(beta_s)
        self.k_s0 = self.v0 if k_s0 is None else float(k_s0)
        self.dt = float(dt)
        shape = (batch, n)
        self.xi = np.zeros(shape)
        self.k_s = np.full(shape, self.k_s0)
        self.rho_s = np.zeros(shape)
        self.delta_s = np.zeros(shape)
        self.weq = FirstOrderLowPass(weq_time_constant_s, dt, shape)
        self.v_ = np.zeros(shape)
        self._sgn = np.zeros(shape)

    def reset(self, mask: np.ndarray) -> None:
        self.xi[mask] = 0.0
        self.k_s[mask] = self.k_s0
        self.rho_s[mask] = 0.0
        self.delta_s[mask] = 0.0
        self.weq.reset(mask, 0.0)

    def output(self, sigma: np.ndarray) -> np.ndarray:
        """``v = μ1 |σ|^{1/2} sign σ + ξ`` (48), ``(n_envs, n)``."""
        np.sign(sigma, out=self._sgn)
        np.sqrt(np.abs(sigma), out=self.v_)
        self.v_ *= self.mu1
        self.v_ *= self._sgn
        self.v_ += self.xi
        return self.v_

    def update(self, sigma: np.ndarray) -> None:
        """Advance ξ, w_eq, k_s, ϱ_s by one period ((48)–(49)); uses sign σ of :meth:`output`."""
        dt = self.dt
        drive = self.k_s * self._sgn
        self.xi += dt * drive
        w = self.weq.step(drive)
        np.subtract(self.k_s, np.abs(w) / self.v1 + self.v0, out=self.delta_s)
        self.k_s -= dt * (self.rho0 + self.rho_s) * np.sign(self.delta_s)
        np.maximum(self.k_s, 0.0, out=self.k_s)
        self.rho_s += dt * self.beta_s * np.abs(self.delta_s)
