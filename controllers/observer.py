"""Disturbance observer (34) of Section IV-B.

For ``ṡ = Γ(x1, x2, u, ė, ẍ_d) + Δ(t)`` (33) the observer is (34)::

    Δ̂ = p + K_o s,        ṗ = −K_o (Γ̂ + Δ̂),

with ``Γ̂ = Λu + f + Ŵᵀψ(Z) + λė − ẍ_d``.  With ``W̃ = 0`` the error obeys
``dΔ̃/dt = −K_o Δ̃ − Δ̇`` (36)–(37), so for a constant ``Δ`` the estimate converges as
``Δ̂(t) = (I − e^{−K_o t}) Δ`` (with ``p(0) = −K_o s(0)``, i.e. ``Δ̂(0) = 0``), and (39)
needs ``λmin(K_o) > 1/2`` (40).  Discretised by explicit Euler at the control period.
"""

from __future__ import annotations

import numpy as np

__all__ = ["DisturbanceObserver", "check_observer_gain"]


def check_observer_gain(K_o: np.ndarray, name: str = "K_o") -> None:
    """Raise ValueError unless ``K_o`` is symmetric with ``λmin(K_o) > 1/2`` (40)."""
    lam = float(np.linalg.eigvalsh(K_o).min())
    if not lam > 0.5:
        raise ValueError(f"{name} must satisfy lambda_min({name}) > 1/2 (eq. 40), found lambda_min = {lam}")


class DisturbanceObserver:
    """Batched DO (34).  State ``p`` ``(n_envs, n)``.

    Parameters
    ----------
    K_o : ndarray (n, n)
        Symmetric observer gain with ``λmin > 1/2`` (40).
    dt : float
        Control period, s.
    batch : int
    """

    def __init__(self, K_o: np.ndarray, dt: float, batch: int):
        K_o = np.asarray(K_o, dtype=np.float64)
        check_observer_gain(K_o)
        self.K_o = K_o
        self.dt = float(dt)
        n = K_o.shape[0]
        self.p = np.zeros((batch, n))
        self.estimate_ = np.zeros((batch, n))
        self._diag = np.allclose(K_o, np.diag(np.diag(K_o)))
        self._kdiag = np.diag(K_o).copy()

    def _apply(self, x: np.ndarray) -> np.ndarray:
        return x * self._kdiag if self._diag else x @ self.K_o.T

    def reset(self, mask: np.ndarray, s: np.ndarray) -> None:
        """``p(0) = −K_o s(0)`` so that ``Δ̂(0) = 0`` for the envs in ``mask``."""
        self.p[mask] = -self._apply(s[mask])

    def estimate(self, s: np.ndarray) -> np.ndarray:
        """``Δ̂ = p + K_o s`` (34), ``(n_envs, n)``."""
        np.add(self.p, self._apply(s), out=self.estimate_)
        return self.estimate_

    def update(self, gamma_hat_plus_delta_hat: np.ndarray) -> None:
        """``p ← p − dt K_o (Γ̂ + Δ̂)`` (34)."""
        self.p -= self.dt * self._apply(gamma_hat_plus_delta_hat)
