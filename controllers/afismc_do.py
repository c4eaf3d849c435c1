"""AFISMC-DO: the paper's controller, Sections IV-C and IV-D in full.

Builds on :class:`~controllers.fismc_do.FISMCDO`, replacing the sign switching term (45)
by the adaptive dual-layer super-twisting algorithm (48)–(49)::

    s  = ė + λe                                                            (16)
    σ  = s − s(0) − ∫₀ᵗ (Λu0 + Π) dt,  Π = f + Ŵᵀψ(Z) + λė − ẍ_d + Δ̂       (41)–(42)
    u0 = Λ⁻¹(−f − Ŵᵀψ(Z) − Δ̂ + α̇1 − e1 − K2 e2),  α1 = −K1 e1 + q̇_d      (52)–(59)
    u_s = −Λ⁻¹(μ1 |σ|^{1/2} sign σ + ξ),  ξ̇ = k_s sign σ                   (48)
    δ_s = k_s − |w_eq|/v1 − v0,  k̇_s = −(ϱ0 + ϱ_s) sign δ_s,  ϱ̇_s = β_s|δ_s|  (49)
    Δ̂ = p + K_o s,  ṗ = −K_o(Λu + f + Ŵᵀψ(Z) + λė − ẍ_d + Δ̂)               (34)
    dŴ_i/dt = Γ_i [e2_i ψ_i(Z) − 2γ Ŵ_i]                                   (60)
    u = u0 + u_s                                                           (44)

Parameters (Table I):

===================  ==============  =====================================================
name                 default         meaning
===================  ==============  =====================================================
lam                  5               λ of the surface (16), 1/s
K1, K2               diag(3, 3, 3)   backstepping gains (54), (59), 1/s
K_o                  diag(5, 5, 5)   DO gain (34); λmin(K_o) > 1/2 (40)
mu1                  10              μ1 of (48)
v0, v1               3, 1.99         outer-layer offsets of (49)
rho0, beta_s         3, 5            ϱ0 and β_s of (49)
Gamma, gamma         2, 1            Γ_i and γ of the FLS law (60)
u_filter_cutoff_hz   20              Butterworth H_L of (25) (our choice; [62] unavailable)
weq_time_constant_s  0.02            LPF giving w_eq in (49) (our choice)
k_s0                 3 (= v0)        k_s(0) (our choice, not stated)
fls_input_scaling    "paper"         reading of the FLS inputs Z ("paper": unscaled;
                                     "normalised": :func:`controllers.fuzzy.input_scaling`)
anti_windup          True            anti-windup under saturation (below)
===================  ==============  =====================================================

(Table I also lists ``k, a, ϱ = 1/3, 0.01, 0.1`` in the AFISMC-DO row, but they are the
parameters of (78)–(79) and belong to NFTSMC.)

Ambiguities and choices:

* FLS rule base: per joint, inputs ``Z_i = [q_i, q̇_i, u_f_i]`` (unscaled, ``"paper"``, or
  mapped onto the universe, ``"normalised"``), 9 Gaussians each, full product rule base
  (729 rules per joint), see :mod:`controllers.fuzzy`.
* ``u_f``: 2nd-order Butterworth, 20 Hz, one-sample delay (:mod:`controllers.filters`).
* (42)'s ``∫_{i=0}^{n}`` is read ``∫₀ᵗ``.  Its integrand reduces exactly to
  ``α̇1 − e1 − K2 e2 + λė − ẍ_d`` (the FLS, DO and f terms cancel against u0's).
* ``w_eq`` filters ``k_s sign σ`` (the paper writes ``sign(s)``), first order, 0.02 s.
* Initial values: ``Ŵ = 0``, ``Δ̂ = 0`` (``p(0) = −K_o s(0)``), ``ξ = 0``, ``ϱ_s = 0``,
  ``k_s = v0``, ``w_eq = 0``, ``u_f = 0``; ``k_s`` is kept ``>= 0``.
* With ``v1 = 1.99`` the outer layer bounds ``k_s <= v0 / (1 − 1/v1) ≈ 5.97``
  (see :mod:`controllers.super_twisting`).

Anti-windup (``anti_windup=True``, default; with ``action_limits`` known).  Back-calculation
with the applied torque in (42) (``+Λ(sat(u) − u)`` in the integrand, :mod:`controllers.ismc`)
and in the DO (34) (``Γ̂`` with ``Λ sat(u)``, :mod:`controllers.fismc_do`); ``u_f`` filters
``sat(u)``; conditional integration of (60) (:mod:`controllers.fismc`).  With these, (43) holds
under saturation, ``σ̇ = Λu_s + Δ − Δ̂``, and the DO estimates the true Δ, so the
super-twisting states need no scheme of their own: ξ of (48) and k_s, ϱ_s of (49) are driven
by σ only, as in (50), and stay bounded with Δ − Δ̂ (freezing ξ as well would break (50)).
``anti_windup=False``: the literal law (with the env clipping u).

Signals: ``sigma``, ``s``, ``u0``, ``us`` (N m), ``fls_output`` (Ŵᵀψ, rad/s²), ``u_f``,
``disturbance_estimate`` (Δ̂, rad/s²), ``k_s``, ``xi``, ``rho_s``, ``delta_s``, ``w_eq``, and the
terms of the command, N m, ``u_nominal + u_fls + u_do + u_switching = u``:

* ``u_nominal`` = ``Λ⁻¹(−f + α̇1 − e1 − K2 e2)`` (the backstepping part of (59)),
* ``u_fls`` = ``−Λ⁻¹Ŵᵀψ(Z)``, ``u_do`` = ``−Λ⁻¹Δ̂`` (the rest of u0, (59)),
* ``u_switching`` = ``u_s`` of (48).

The step is the compiled one of the family (:mod:`controllers.compiled`); the tests hold it
against a literal, unbatched transcription of these equations (explicit ``Λ = M⁻¹``, the
729-rule loop of (11); ``tests/controllers/oracles.py``).
"""

from __future__ import annotations

from typing import ClassVar

from .base import ParamSpec
from .fismc import _FLS_PARAMS
from .fismc_do import FISMCDO
from .ismc import ISMC

__all__ = ["AFISMCDO"]


class AFISMCDO(FISMCDO):
    """Adaptive fuzzy integral sliding mode control with disturbance observer (the paper's law)."""

    name: ClassVar[str] = "afismc_do"
    PARAMETERS: ClassVar[dict[str, ParamSpec]] = {
        "lam": ISMC.PARAMETERS["lam"],
        "K1": ISMC.PARAMETERS["K1"],
        "K2": ISMC.PARAMETERS["K2"],
        "K_o": FISMCDO.PARAMETERS["K_o"],
        "mu1": ParamSpec(10.0, "gain", "μ1 of the super-twisting term (48)"),
        "v0": ParamSpec(3.0, "pos", "v0 of the dual-layer adaptation (49)"),
        "v1": ParamSpec(1.99, "pos", "v1 of the dual-layer adaptation (49)"),
        "rho0": ParamSpec(3.0, "pos", "ϱ0 of the dual-layer adaptation (49)"),
        "beta_s": ParamSpec(5.0, "pos", "β_s of the dual-layer adaptation (49)"),
        "weq_time_constant_s": ParamSpec(0.02, "pos", "time constant of the LPF giving w_eq (49), s"),
        "k_s0": ParamSpec(3.0, "pos0", "initial super-twisting gain k_s(0)"),
        **_FLS_PARAMS,
    }
    SIGNALS: ClassVar[tuple[str, ...]] = FISMCDO.SIGNALS + ("k_s", "xi", "rho_s", "delta_s", "w_eq")
    SUPER_TWISTING: ClassVar[bool] = True
