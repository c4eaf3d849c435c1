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

Compiled pieces (one function each, composed by :func:`controllers.compiled.family_step`).
For a product rule base the normaliser of (11) factorises, ``Σ_j Π_k μ = Π_k Σ_a μ_a(Z_k)``,
so ``ψ`` is the outer product of the three per-input normalised membership vectors
(:func:`normalised_memberships`), each computed with the largest exponent subtracted first,
so ``ψ`` stays finite (and sums to 1) even where every Gaussian underflows (e.g. ``u_f = 100``
N m).  :func:`fls_output` is ``Ŵᵀψ`` without forming ψ, :func:`fls_update` one Euler step of
(60).  The literal (10)–(11), a loop over the 729 rules, is the tests' oracle
(``tests/controllers/oracles.py``).

Weights layout: one joint's ``Ŵ`` is ``V`` ``(9, 81)`` with ``V[c, 9 a + b]`` the weight of rule
``(a, b, c)``, whose index in ψ is ``81 a + 9 b + c`` (:func:`weights_as_rules` converts).

Cost: per step and env ``3 n`` Gaussians of 9 and ``O(729 n)`` for ``Ŵᵀψ`` and the update (60).
"""

from __future__ import annotations

import math

import numpy as np

from ._compile import jit

__all__ = [
    "CENTRES",
    "WIDTH_SQUARED",
    "N_INPUTS",
    "N_RULES",
    "INPUT_SCALINGS",
    "normalised_memberships",
    "fls_output",
    "fls_update",
    "weights_as_rules",
    "euler_coefficients",
    "input_scaling",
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

_NEG_INV_WIDTH = -1.0 / WIDTH_SQUARED  # exp(−(x − c)² / 4)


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


@jit
def normalised_memberships(x, out):
    """``μ_a(x) / Σ_b μ_b(x)`` of the 9 Gaussians ``μ_a(x) = exp(−(x − c_a)² / 4)`` (Section V)
    into ``out`` ``(9,)``, the largest exponent subtracted first (no 0/0 where all underflow)."""
    dmin = math.inf
    for a in range(9):
        d = (CENTRES[a] - x) ** 2
        out[a] = d
        dmin = min(dmin, d)
    total = 0.0
    for a in range(9):
        w = math.exp((out[a] - dmin) * _NEG_INV_WIDTH)
        out[a] = w
        total += w
    for a in range(9):
        out[a] /= total


@jit
def fls_output(V, m0, m1, m2, pair, t):
    """``Ŵᵀψ(Z)`` (11) of one joint, ``ψ[81a + 9b + c] = m0[a] m1[b] m2[c]`` (the normalised
    memberships of its three inputs); ``V`` ``(9, 81)`` its weights (module docstring).

    Fills ``pair[9a + b] = m0[a] m1[b]`` (``(81,)``, for :func:`fls_update`); ``t`` ``(81,)`` is
    scratch.  Summed as ``Σ_a m0[a] Σ_b m1[b] Σ_c m2[c] V[c, 9a + b]``.
    """
    for a in range(9):
        for b in range(9):
            pair[9 * a + b] = m0[a] * m1[b]
    t[:] = 0.0
    for c in range(9):
        mc = m2[c]
        row = V[c]
        for k in range(81):
            t[k] += mc * row[k]
    y = 0.0  # Σ_k pair[k] t[k] = Σ_a m0[a] Σ_b m1[b] t[9a + b]
    for a in range(9):
        inner = 0.0
        for b in range(9):
            inner += m1[b] * t[9 * a + b]
        y += m0[a] * inner
    return y


@jit
def fls_update(V, m2, pair, decay, coef):
    """(60) by explicit Euler for one joint, ``Ŵ ← d Ŵ + c ψ`` in place, with ``d = 1 − 2γΓ_i dt``
    and ``c = Γ_i dt e2_i`` (:func:`euler_coefficients`); ψ from ``pair`` and ``m2`` of
    :func:`fls_output`."""
    for c in range(9):
        xc = coef * m2[c]
        row = V[c]
        for k in range(81):
            row[k] = decay * row[k] + xc * pair[k]


def weights_as_rules(V: np.ndarray) -> np.ndarray:
    """Weights ``(..., 9, 81)`` in the layout of :func:`fls_output` as ``(..., 729)`` in rule order
    ``81 a + 9 b + c`` (a fresh array)."""
    V = np.asarray(V)
    return np.ascontiguousarray(np.swapaxes(V, -1, -2)).reshape(*V.shape[:-2], N_RULES)


def euler_coefficients(gamma_rate: np.ndarray, leakage: float, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """``(d_i, Γ_i dt)`` of the Euler step of (60), ``Ŵ[k + 1] = d_i Ŵ[k] + Γ_i dt e2_i ψ[k]``,
    with ``d_i = 1 − 2γ Γ_i dt``; per joint."""
    return 1.0 - 2.0 * leakage * dt * gamma_rate, dt * gamma_rate
