"""Disturbance observer (34) of Section IV-B.

For ``ṡ = Γ(x1, x2, u, ė, ẍ_d) + Δ(t)`` (33) the observer is (34)::

    Δ̂ = p + K_o s,        ṗ = −K_o (Γ̂ + Δ̂),

with ``Γ̂ = Λu + f + Ŵᵀψ(Z) + λė − ẍ_d``.  With ``W̃ = 0`` the error obeys
``dΔ̃/dt = −K_o Δ̃ − Δ̇`` (36)–(37), so for a constant ``Δ`` the estimate converges as
``Δ̂(t) = (I − e^{−K_o t}) Δ`` (with ``p(0) = −K_o s(0)``, i.e. ``Δ̂(0) = 0``), and (39)
needs ``λmin(K_o) > 1/2`` (40).  Discretised by explicit Euler at the control period.

Compiled, one env's ``n`` joints per call: :func:`observer_start` (``p(0)``),
:func:`observer_estimate` (``Δ̂``) and :func:`observer_update` (``p`` by one period), composed by
:mod:`controllers.compiled`.
"""

from __future__ import annotations

import numpy as np

from ._compile import jit

__all__ = ["check_observer_gain", "observer_estimate", "observer_start", "observer_update"]


def check_observer_gain(K_o: np.ndarray, name: str = "K_o") -> None:
    """Raise ValueError unless ``K_o`` is symmetric with ``λmin(K_o) > 1/2`` (40)."""
    lam = float(np.linalg.eigvalsh(K_o).min())
    if not lam > 0.5:
        raise ValueError(f"{name} must satisfy lambda_min({name}) > 1/2 (eq. 40), found lambda_min = {lam}")


@jit
def observer_start(K_o, s, p):
    """``p(0) = −K_o s(0)``, so that ``Δ̂(0) = 0`` (34); ``p`` ``(n,)`` in place."""
    n = s.shape[0]
    for i in range(n):
        acc = 0.0
        for j in range(n):
            acc += K_o[i, j] * s[j]
        p[i] = -acc


@jit
def observer_estimate(K_o, p, s, out):
    """``Δ̂ = p + K_o s`` (34) into ``out`` ``(n,)``."""
    n = s.shape[0]
    for i in range(n):
        acc = 0.0
        for j in range(n):
            acc += K_o[i, j] * s[j]
        out[i] = p[i] + acc


@jit
def observer_update(K_o, p, gamma_hat_plus_delta_hat, dt):
    """``p ← p − dt K_o (Γ̂ + Δ̂)`` (34), explicit Euler; ``p`` in place."""
    g = gamma_hat_plus_delta_hat
    n = g.shape[0]
    for i in range(n):
        acc = 0.0
        for j in range(n):
            acc += K_o[i, j] * g[j]
        p[i] -= dt * acc
