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

Input scaling (``fls_input_scaling`` of FISMC, FISMC-DO, AFISMC-DO).

* ``"paper"`` (default): ``Z_i = [q_i, q̇_i, u_f_i]`` unscaled, as Section V prints it.  Read
  literally this makes the FLS nearly inert on the paper's task: ``u_f`` is in N m (≈ 35–45 on
  joint 2 in normal operation, hundreds under (71)), so it sits on the outer membership (7) and
  ψ hardly changes with it, and ``q̇_i`` (|q̇_d| <= π/5 ≈ 0.63 rad/s) only spans the
  memberships at −1, 0, 1.
* ``"normalised"``: ``z = 7 (x − c) / h`` maps each input's operating range ``[c − h, c + h]``
  onto the universe ``[−7, 7]`` of the centres (:func:`input_scaling`).  The ranges, per joint:

  ======  ===========================  ====================================================
  input   operating range              why
  ======  ===========================  ====================================================
  q_i     c = −1, 0, −1 (joints 1–3),  the reference (70) spans [−2, 0], [−1, 1], [−2, 0] rad;
          0 (joints 4–6); h = 1.5 rad  h = 1.5× its half-amplitude so that tracking errors of
                                       up to 0.5 rad stay on the universe
  q̇_i     c = 0, h = 1 rad/s           |q̇_d| <= π/5 ≈ 0.63 rad/s (70), with margin
  u_f_i   c = 0, h = rated torque      the PUMA 560's rated torques (``envs.PUMA_TORQUE_LIMITS``,
          (97.6, 186.4, 89.4, 24.2,    the ``"puma"`` actuator limits): under them the whole
          20.1, 21.3 N m)              range of ``sat(u)`` is resolved; larger commands (generous
                                       limits) fall on the outer membership
  ======  ===========================  ====================================================

  Outside its range an input still has a well-defined ψ (the outer Gaussian dominates).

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
    "euler_coefficients",
    "input_scaling",
    "INPUT_SCALINGS",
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


#: Readings of the FLS inputs (see the module docstring).
INPUT_SCALINGS = ("paper", "normalised")
#: "normalised": operating range of q (centre per joint 1-3, then 0; half-width), rad
Q_CENTRES = (-1.0, 0.0, -1.0, 0.0, 0.0, 0.0)
Q_HALF_RANGE = 1.5
#: "normalised": half-width of the q̇ range, rad/s
QD_HALF_RANGE = 1.0


def input_scaling(reading: str, n: int) -> tuple[np.ndarray, np.ndarray]:
    """``(offset, gain)``, each ``(n, 3)``: the FLS input of joint ``i`` is
    ``z_ik = (Z_ik − offset_ik) gain_ik`` for ``Z_i = [q_i, q̇_i, u_f_i]``.

    ``"paper"``: offset 0, gain 1 (unscaled).  ``"normalised"``: offset = centre ``c`` and
    gain = ``7 / h`` of the operating ranges of the module docstring.
    """
    if reading not in INPUT_SCALINGS:
        raise ValueError(f"fls_input_scaling must be one of {list(INPUT_SCALINGS)}, found {reading!r}")
    offset = np.zeros((n, N_INPUTS))
    gain = np.ones((n, N_INPUTS))
    if reading == "normalised":
        from puma560.envs.puma560_env import PUMA_TORQUE_LIMITS

        top = float(CENTRES[-1])
        offset[:, 0] = Q_CENTRES[:n]
        gain[:, 0] = top / Q_HALF_RANGE
        gain[:, 1] = top / QD_HALF_RANGE
        gain[:, 2] = top / PUMA_TORQUE_LIMITS[:n]
    return offset, gain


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


def euler_coefficients(gamma_rate: np.ndarray, leakage: float, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """``(d_i, Γ_i dt)`` of the Euler step of (60), ``Ŵ[k + 1] = d_i Ŵ[k] + Γ_i dt e2_i ψ[k]``,
    with ``d_i = 1 − 2γ Γ_i dt``; per joint."""
    return 1.0 - 2.0 * leakage * dt * gamma_rate, dt * gamma_rate


class FuzzyApproximator:
    """Per-joint FLS ``Ŵ_iᵀψ(Z_i)`` with adaptive law (60), batched over envs.

    Weights :attr:`W` have shape ``(n_envs, n, 729)`` and start at 0.

    (60): ``dŴ_i/dt = Γ_i [e2_i ψ_i(Z) − 2γ Ŵ_i]`` (``Γ_i = Γ I``, per joint), explicit Euler:
    ``Ŵ[k + 1] = d_i Ŵ[k] + c[k] ψ[k]`` with ``d_i = 1 − 2γ Γ_i dt`` and ``c = Γ_i dt e2_i``.

    Fast evaluation (exact algebra; only the rounding order differs from the literal
    update, by ~1e-16 relative).  Every update is a decay plus a rank-1 term whose ψ is the
    outer product of the three normalised membership vectors ``m0 ⊗ m1 ⊗ m2``.  The
    weights are held as ``Ŵ = D V + Σ_j w_j ψ_j`` over at most ``pending`` recent steps
    ``j`` kept in factored form (their memberships and coefficients ``w_j``), with the
    common decay ``D = Π d`` since the last flush, so

    * ``Ŵᵀψ = D (Vᵀψ) + Σ_j w_j Π_k (m_k,j · m_k)``, and ``Vᵀψ`` is two small matrix
      products of ``V`` viewed as ``(81, 9)`` with ``m2`` and ``m0 ⊗ m1`` (ψ is never formed);
    * an update multiplies ``D`` and the ``w_j`` by ``d`` and appends one factored term;
    * every ``pending`` steps the terms are folded into ``V`` with one batched matrix
      product (``(81, P) @ (P, 9)`` per joint and env).
    """

    def __init__(self, gamma_rate: np.ndarray, leakage: float, dt: float, batch: int, n: int, *, pending: int = 16):
        self.Gamma = np.asarray(gamma_rate, dtype=np.float64).reshape(n)  # Γ_i, per joint
        self.gamma = float(leakage)  # γ
        self.dt = float(dt)
        self.batch, self.n, self.pending = int(batch), int(n), int(pending)
        Bn = self.batch * self.n
        self._decay, self._gain = euler_coefficients(self.Gamma, self.gamma, self.dt)  # d_i, Γ_i dt, (n,)
        self._decay_r = np.tile(self._decay, self.batch)  # per (env, joint) row
        self._V = np.zeros((Bn, 9, 81))  # [row = (env, joint), c, 9 a + b]: ψ index 81 a + 9 b + c
        self._D = np.ones(Bn)
        self._hp = np.zeros((Bn, self.pending, 81))  # m0 ⊗ m1 of the pending terms
        self._h2 = np.zeros((Bn, self.pending, 9))  # m2 of the pending terms
        self._w = np.zeros((Bn, self.pending))
        self._m = 0
        self._pair = np.full((Bn, 81), 1.0 / 81.0)
        self._m2 = np.full((Bn, 9), 1.0 / 9.0)
        self.output_ = np.zeros((batch, n))

    # -- state -------------------------------------------------------------------------
    def _pending_sum(self) -> np.ndarray:
        """``Σ_j w_j ψ_j`` in the layout of ``V``, ``(batch n, 9, 81)``."""
        m = self._m
        H = np.ascontiguousarray((self._h2[:, :m] * self._w[:, :m, None]).transpose(0, 2, 1))  # (Bn, 9, m)
        return H @ self._hp[:, :m]

    def _flush(self) -> None:
        self._V *= self._D[:, None, None]
        if self._m:
            self._V += self._pending_sum()
        self._D[:] = 1.0
        self._w[:] = 0.0
        self._m = 0

    @property
    def W(self) -> np.ndarray:
        """The weights ``Ŵ`` ``(n_envs, n, 729)`` (a fresh array)."""
        W = self._V * self._D[:, None, None]
        if self._m:
            W += self._pending_sum()
        return np.ascontiguousarray(W.transpose(0, 2, 1)).reshape(self.batch, self.n, N_RULES)

    @W.setter
    def W(self, value: np.ndarray) -> None:
        W = np.asarray(value, dtype=np.float64).reshape(self.batch * self.n, 81, 9)
        self._V[...] = W.transpose(0, 2, 1)
        self._D[:] = 1.0
        self._w[:] = 0.0
        self._m = 0

    @property
    def psi(self) -> np.ndarray:
        """ψ(Z) of the last :meth:`output` call, ``(n_envs, n, 729)`` (a fresh array)."""
        psi = self._pair[:, :, None] * self._m2[:, None, :]
        return psi.reshape(self.batch, self.n, N_RULES)

    def reset(self, mask: np.ndarray) -> None:
        rows = np.repeat(np.asarray(mask, dtype=bool), self.n)
        self._V[rows] = 0.0
        self._w[rows] = 0.0

    # -- the law -----------------------------------------------------------------------
    def output(self, Z: np.ndarray) -> np.ndarray:
        """``Ŵᵀψ(Z)`` ``(n_envs, n)`` for inputs ``Z`` ``(n_envs, n, 3)``; keeps the memberships."""
        Bn = self.batch * self.n
        # normalised memberships as in normalised_memberships, bit for bit, centres first
        d2 = CENTRES[:, None] - Z.reshape(1, Bn * N_INPUTS)  # (9, Bn 3)
        np.square(d2, out=d2)
        d2 -= d2.min(axis=0)
        d2 *= -1.0 / WIDTH_SQUARED
        mu = np.exp(d2, out=d2)
        mu /= mu.sum(axis=0)
        mu = mu.reshape(9, Bn, N_INPUTS)
        pair = np.ascontiguousarray((mu[:, None, :, 0] * mu[None, :, :, 1]).reshape(81, Bn).T)  # [bn, 9a+b]
        self._pair = pair
        self._m2 = m2 = np.ascontiguousarray(mu[:, :, 2].T)  # (Bn, 9)
        y = np.vecdot(np.vecdot(self._V, pair[:, None, :]), m2)  # Vᵀψ, (Bn,)
        y *= self._D
        m = self._m
        if m:
            # Σ_j w_j ψ_j·ψ = Σ_j w_j (pair_j · pair)(m2_j · m2)
            y += np.vecdot(self._w[:, :m] * np.vecdot(self._hp[:, :m], pair[:, None, :]),
                           np.vecdot(self._h2[:, :m], m2[:, None, :]))
        y = y.reshape(self.batch, self.n)
        self.output_ = y
        return y

    def update(self, e2: np.ndarray) -> None:
        """One Euler step of (60) with the memberships of the last :meth:`output` call."""
        m = self._m
        self._D *= self._decay_r
        if m:
            self._w[:, :m] *= self._decay_r[:, None]
        np.multiply(self._gain, e2, out=self._w[:, m].reshape(self.batch, self.n))
        self._hp[:, m] = self._pair
        self._h2[:, m] = self._m2
        self._m = m + 1
        if self._m == self.pending:
            self._flush()
