"""Fuzzy logic system of Sections II-B and IV-A: Gaussian memberships, basis (11), law (60).

Memberships (Section V): on every input, 9 Gaussians centred at
``−7, −5, −3, −1, 0, 1, 3, 5, 7`` with ``μ(x) = exp(−(x − c)² / 4)``.

Rule base (our choice; the paper does not say how rules combine inputs).  One FLS per
joint ``i`` approximates ``δ_i`` from its own inputs ``Z_i = [x1_i, x2_i, u_f_i]``
(``q_i`` rad, ``q̇_i`` rad/s, ``u_f_i`` N m, unscaled as in the paper).  The rules are the
full product ("grid") rule base: every combination of one membership per input, so
``h = 9³ = 729`` rules per joint, rule ``j = (a, b, c)`` firing
``μ_a(Z_i1) μ_b(Z_i2) μ_c(Z_i3)`` (product t-norm, singleton fuzzifier, (10)).
Each joint has its own weight vector ``Ŵ_i ∈ R^729`` and adaptive law (60) with its own
``e2_i``; the Lyapunov argument (56)–(66) is unchanged since it is a sum over ``i``.

Fast path.  For a product rule base the normaliser of (11) factorises,
``Σ_j Π_k μ = Π_k Σ_a μ_a(Z_k)``, so ``ψ`` is the outer product of the three
per-input normalised membership vectors.  Each is computed with the largest exponent
subtracted first, so ``ψ`` stays finite (and sums to 1) even where every Gaussian
underflows (e.g. ``u_f = 100`` N m).  :func:`basis_reference` is the literal (11), kept
as the reference for tests.

Cost: per step and env ``3 n`` Gaussians of 9, an outer product to ``729 n`` basis values,
and ``O(729 n)`` for ``Ŵᵀψ`` and the update (60).
"""

from __future__ import annotations

import itertools

import numpy as np

__all__ = [
    "CENTRES",
    "WIDTH_SQUARED",
    "N_RULES",
    "memberships",
    "normalised_memberships",
    "basis",
    "basis_reference",
    "FuzzyApproximator",
]

#: Centres of the 9 Gaussians on every input (Section V).
CENTRES = np.array([-7.0, -5.0, -3.0, -1.0, 0.0, 1.0, 3.0, 5.0, 7.0])
CENTRES.flags.writeable = False
#: The denominator of the exponent, ``exp(−(x − c)² / 4)``.
WIDTH_SQUARED = 4.0
#: Number of inputs per joint FLS, ``Z_i = [x1_i, x2_i, u_f_i]``.
N_INPUTS = 3
#: Rules per joint FLS (full product rule base).
N_RULES = len(CENTRES) ** N_INPUTS


def memberships(x: np.ndarray) -> np.ndarray:
    """``μ_a(x)`` for the 9 Gaussians, shape ``x.shape + (9,)``."""
    x = np.asarray(x, dtype=np.float64)
    return np.exp(-((x[..., None] - CENTRES) ** 2) / WIDTH_SQUARED)


def normalised_memberships(x: np.ndarray) -> np.ndarray:
    """``μ_a(x) / Σ_b μ_b(x)``, computed without underflow; shape ``x.shape + (9,)``."""
    x = np.asarray(x, dtype=np.float64)
    expo = -((x[..., None] - CENTRES) ** 2) / WIDTH_SQUARED
    expo -= expo.max(axis=-1, keepdims=True)
    mu = np.exp(expo)
    mu /= mu.sum(axis=-1, keepdims=True)
    return mu


def basis(Z: np.ndarray) -> np.ndarray:
    """Normalised fuzzy basis ψ(Z) (11) of the product rule base.

    ``Z``: ``(..., 3)`` -> ``ψ``: ``(..., 729)``; rule ``(a, b, c)`` is index ``81 a + 9 b + c``.
    """
    mu = normalised_memberships(Z)  # (..., 3, 9)
    psi = mu[..., 0, :, None, None] * mu[..., 1, None, :, None] * mu[..., 2, None, None, :]
    return psi.reshape(*Z.shape[:-1], N_RULES)


def basis_reference(z: np.ndarray) -> np.ndarray:
    """(10)–(11) rule by rule for one input vector ``z`` ``(3,)``: a loop over the 729 rules.

    The firing strengths ``Π_k μ`` are formed as exponentials of summed exponents, with the
    largest subtracted (a common factor of numerator and denominator of (11)), so the result
    is (11) exactly but without 0/0 where every Gaussian underflows.
    """
    z = np.asarray(z, dtype=np.float64)
    expo = -((z[:, None] - CENTRES) ** 2) / WIDTH_SQUARED  # (3, 9) log-memberships
    log_firing = np.array([expo[0, a] + expo[1, b] + expo[2, c] for a, b, c in itertools.product(range(9), repeat=3)])
    firing = np.exp(log_firing - log_firing.max())
    return firing / firing.sum()


class FuzzyApproximator:
    """Per-joint FLS ``Ŵ_iᵀψ(Z_i)`` with adaptive law (60), batched over envs.

    Weights ``W`` have shape ``(n_envs, n, 729)`` and start at 0.

    (60): ``dŴ_i/dt = Γ_i [e2_i ψ_i(Z) − 2γ Ŵ_i]`` (``Γ_i = Γ I``, per joint), explicit Euler.
    """

    def __init__(self, gamma_rate: np.ndarray, leakage: float, dt: float, batch: int, n: int):
        self.Gamma = np.asarray(gamma_rate, dtype=np.float64).reshape(n)  # Γ_i, per joint
        self.gamma = float(leakage)  # γ
        self.dt = float(dt)
        self.W = np.zeros((batch, n, N_RULES))
        self.psi = np.zeros((batch, n, N_RULES))
        self.output_ = np.zeros((batch, n))
        self._decay = (1.0 - 2.0 * self.gamma * self.dt * self.Gamma)[None, :, None]
        self._tmp = np.zeros((batch, n, N_RULES))
        self._pair = np.zeros((batch, n, 9, 9))
        self._out4 = self.output_.reshape(batch, n, 1, 1)

    def reset(self, mask: np.ndarray) -> None:
        self.W[mask] = 0.0

    def output(self, Z: np.ndarray) -> np.ndarray:
        """``Ŵᵀψ(Z)`` ``(n_envs, n)`` for inputs ``Z`` ``(n_envs, n, 3)``; stores ψ.

        Same values as :func:`basis`, written into preallocated buffers.
        """
        mu = normalised_memberships(Z)  # (B, n, 3, 9)
        B, n = Z.shape[:2]
        np.multiply(mu[..., 0, :, None], mu[..., 1, None, :], out=self._pair)
        np.multiply(self._pair[..., :, :, None], mu[..., 2, None, None, :], out=self.psi.reshape(B, n, 9, 9, 9))
        np.matmul(self.W[..., None, :], self.psi[..., :, None], out=self._out4)
        return self.output_

    def update(self, e2: np.ndarray) -> None:
        """One Euler step of (60) with the ψ of the last :meth:`output` call."""
        self.W *= self._decay
        np.multiply(self.psi, (self.dt * self.Gamma * e2)[..., None], out=self._tmp)
        self.W += self._tmp
