"""FISMC: fuzzy integral sliding mode control, Section IV-A, (24)–(30), with FLS law (60).

Builds on :class:`~controllers.ismc.ISMC` by approximating ``δ`` with a FLS (24)::

    δ = Wᵀψ(Z) + ζ,   Z = [x1, x2, u_f],   u_f = H_L(s) u                  (24)–(25)
    Σ = f + Ŵᵀψ(Z) + λė − ẍ_d
    σ = s − s(0) − ∫₀ᵗ (Λu0 + Σ) dt                                       (27)
    u = u0 + u_s,  u_s = −Λ⁻¹ (ϑ + ν) sign(σ),  ‖ζ + Ξ‖ ≤ ϑ               (29)–(30)
    u0 = Λ⁻¹(−f − Ŵᵀψ(Z) + α̇1 − e1 − K2 e2)       ((59) without the DO term)
    dŴ_i/dt = Γ_i [e2_i ψ_i(Z) − 2γ Ŵ_i]                                   (60)

Choices: the FLS rule base (per joint, 729 product rules) and the Butterworth filter
(2nd order, 20 Hz, one-sample delay) are documented in :mod:`controllers.fuzzy` and
:mod:`controllers.filters`.  The paper states (27) with ``W`` but (60) adapts ``Ŵ``; we
use ``Ŵ`` everywhere (the only implementable reading).  ``Ŵ(0) = 0``, ``u_f(0) = 0``.
The integrand of (27) reduces exactly to that of (18) (the FLS term cancels with u0's).

Parameters (defaults: Table I's AFISMC-DO values where they exist):

=========================  =======  ==================================================
name                       default  meaning
=========================  =======  ==================================================
lam, K1, K2                5, 3, 3  as ISMC
vartheta                   8        ϑ, bound on ‖ζ + Ξ‖ (30), rad/s² (our choice; Ξ alone reaches ≈ 6.7 on joint 3)
nu                         0.1      ν of (30), rad/s²
Gamma                      2        Γ_i of (60) (per joint)
gamma                      1        γ of (60) (leakage)
u_filter_cutoff_hz         20       cut-off of the Butterworth H_L (25), Hz
fls_input_scaling          "paper"  reading of Z: "paper" (unscaled) or "normalised"
                                    (:mod:`controllers.fuzzy`)
anti_windup                True     anti-windup under saturation (below, and ISMC)
=========================  =======  ==================================================

Anti-windup (``anti_windup=True``): σ's integral (27) is back-calculated with the applied
``sat(u)`` as in :mod:`controllers.ismc`; the filter (25) is fed ``sat(u)`` (the torque the
fault of δ acts on); and (60) is **conditionally integrated**: while joint ``i`` is saturated
and the drive ``Γ_i e2_i ψ`` would raise the command further past its limit (``∂u_i/∂(Ŵ_iᵀψ)
= −M_ii``, so when ``e2_i`` and the excess ``u_i − sat(u_i)`` have opposite signs), the drive is
dropped for the step and only the leakage ``−2γΓ_iŴ_i`` acts.  The leakage term can only
decrease ``‖Ŵ_i‖``, so the boundedness of Ŵ that (60)'s σ-modification gives in (56)–(66) is
kept.  Unsaturated, (60) is unchanged.

Signals: ``sigma``, ``s``, ``u0``, ``us``, ``fls_output`` (Ŵᵀψ(Z), rad/s²), ``u_f`` (N m), and the
terms of u (N m): ``u_nominal``, ``u_fls`` (``−Λ⁻¹Ŵᵀψ``), ``u_switching`` (``u_s``).
"""

from __future__ import annotations

from typing import ClassVar

import numpy as np

from .base import ANTI_WINDUP, ParamSpec
from .fuzzy import INPUT_SCALINGS, weights_as_rules
from .ismc import ISMC

__all__ = ["FISMC"]

_FLS_PARAMS = {
    "Gamma": ParamSpec(2.0, "gain", "adaptation rate Γ_i of the FLS law (60)"),
    "gamma": ParamSpec(1.0, "pos0", "leakage γ of the FLS law (60)"),
    "u_filter_cutoff_hz": ParamSpec(20.0, "pos", "cut-off of the Butterworth LPF H_L(s) of (25), Hz"),
    "fls_input_scaling": ParamSpec("paper", "choice", "reading of the FLS inputs Z: 'paper' (unscaled) or "
                                   "'normalised' (operating ranges onto [−7, 7], controllers.fuzzy)",
                                   choices=INPUT_SCALINGS),
    "anti_windup": ANTI_WINDUP,
}


class FISMC(ISMC):
    """ISMC + adaptive FLS approximation of δ (Section IV-A)."""

    name: ClassVar[str] = "fismc"
    PARAMETERS: ClassVar[dict[str, ParamSpec]] = {
        "lam": ISMC.PARAMETERS["lam"],
        "K1": ISMC.PARAMETERS["K1"],
        "K2": ISMC.PARAMETERS["K2"],
        "vartheta": ParamSpec(8.0, "gain0", "ϑ, bound on the FLS error + disturbance (30), rad/s²"),
        "nu": ISMC.PARAMETERS["nu"],
        **_FLS_PARAMS,
    }
    SIGNALS: ClassVar[tuple[str, ...]] = ISMC.SIGNALS + ("fls_output", "u_f", "u_fls")
    USE_FLS: ClassVar[bool] = True

    def _check_params(self, p) -> None:
        super()._check_params(p)
        if not p["u_filter_cutoff_hz"] < 0.5 / self.dt:
            raise ValueError(
                f"u_filter_cutoff_hz must be below the Nyquist frequency {0.5 / self.dt} Hz, "
                f"found {p['u_filter_cutoff_hz']}"
            )

    def _switch_gain(self) -> np.ndarray:
        """``ϑ + ν`` of (30), per joint."""
        return self.params["vartheta"] + self.params["nu"]

    @property
    def fls_weights(self) -> np.ndarray | None:
        """The FLS weights ``Ŵ`` after the last step, ``(n_envs, n, 729)`` in rule order
        ``81 a + 9 b + c`` (:mod:`controllers.fuzzy`; a copy), or None before the first ``predict``."""
        if self._batch == 0:
            return None
        return weights_as_rules(self._kernel.V)
