"""FISMC-DO: FISMC + disturbance observer, Section IV-B and (41)–(47).

Builds on :class:`~controllers.fismc.FISMC` with the DO (34) for ``Δ = ζ + Ξ`` (33)::

    Δ̂ = p + K_o s,  ṗ = −K_o (Γ̂ + Δ̂),  Γ̂ = Λu + f + Ŵᵀψ(Z) + λė − ẍ_d      (34)
    Π = f + Ŵᵀψ(Z) + λė − ẍ_d + Δ̂                                          (41)
    σ = s − s(0) − ∫₀ᵗ (Λu0 + Π) dt                                         (42)
    u0 = Λ⁻¹(−f − Ŵᵀψ(Z) − Δ̂ + α̇1 − e1 − K2 e2)                            (59)
    u = u0 + u_s,  u_s = −Λ⁻¹ (ε̄ + ν) sign(σ)                               (44)–(45)

Choices: (42)'s integral is printed ``∫_{i=0}^{n}``; we read it as ``∫₀ᵗ`` like (18) and
(27).  ``Γ̂`` uses the commanded ``u`` (the controller cannot see a fault's ``τ_c``), the
nominal model and ``Ŵ``.  ``p(0) = −K_o s(0)`` so ``Δ̂(0) = 0``.  ``u`` in ``Γ̂`` is exactly
``M(a0 − v) + C q̇ + G``, so ``Λu + f = a0 − v`` is computed without a matrix inverse.

Parameters (those of FISMC with ``K_o`` and ``eps_bar`` in place of ``vartheta``):

=========================  ===============  ==========================================
name                       default          meaning
=========================  ===============  ==========================================
lam, K1, K2                5, 3, 3          as ISMC
K_o                        diag(5, 5, 5)    DO gain (34), symmetric, λmin(K_o) > 1/2
                                            (40), 1/s
eps_bar                    1                ε̄, bound on the DO error (45), rad/s²
                                            (our choice)
nu                         0.1              ν of (45), rad/s²
Gamma, gamma               2, 1             Γ_i and γ of the FLS law (60), as FISMC
u_filter_cutoff_hz         20               Butterworth H_L of (25), Hz, as FISMC
fls_input_scaling          "paper"          reading of Z, as FISMC
anti_windup                True             anti-windup under saturation (below)
=========================  ===============  ==========================================

Anti-windup (``anti_windup=True``): as FISMC, and the DO (34) is fed the applied torque,
``Γ̂ = Λ sat(u) + f + Ŵᵀψ(Z) + λė − ẍ_d``.  Fed the command ``u`` instead, the DO takes the
undelivered ``Λ(sat(u) − u)`` for a disturbance, Δ̂ tracks it at the rate K_o and u0's
``−Λ⁻¹Δ̂`` adds it back to the command: the excess grows like ``e^{K_o t}`` while saturated (the
windup loop).  Fed ``sat(u)``, (35)–(40) hold for the true Δ, so Δ̂ estimates the disturbance
the plant actually sees.

Signals: as FISMC plus ``disturbance_estimate`` (Δ̂, rad/s²) and ``u_do`` (``−Λ⁻¹Δ̂``, N m).
"""

from __future__ import annotations

from typing import ClassVar

import numpy as np

from .base import ParamSpec
from .fismc import _FLS_PARAMS, FISMC
from .ismc import ISMC
from .observer import check_observer_gain

__all__ = ["FISMCDO"]


class FISMCDO(FISMC):
    """FISMC + disturbance observer (34) + sign switching term (45)."""

    name: ClassVar[str] = "fismc_do"
    PARAMETERS: ClassVar[dict[str, ParamSpec]] = {
        "lam": ISMC.PARAMETERS["lam"],
        "K1": ISMC.PARAMETERS["K1"],
        "K2": ISMC.PARAMETERS["K2"],
        "K_o": ParamSpec(5.0, "spd", "disturbance-observer gain K_o (34), λmin > 1/2 (40), 1/s"),
        "eps_bar": ParamSpec(1.0, "gain0", "ε̄, bound on the DO estimation error (45), rad/s²"),
        "nu": ISMC.PARAMETERS["nu"],
        **_FLS_PARAMS,
    }
    SIGNALS: ClassVar[tuple[str, ...]] = FISMC.SIGNALS + ("disturbance_estimate", "u_do")
    USE_DO: ClassVar[bool] = True

    def _check_params(self, p) -> None:
        super()._check_params(p)
        check_observer_gain(p["K_o"])

    def _switch_gain(self) -> np.ndarray:
        """``ε̄ + ν`` of (45), per joint."""
        return self.params["eps_bar"] + self.params["nu"]
