"""ISMC: integral sliding mode control of Section III, (16)–(21).

Also the base of the ISMC family (FISMC → FISMC-DO → AFISMC-DO, which subclass
:class:`ISMC` the way Sections III–IV build on each other, each a configuration of the same
compiled step).

Equations (``e = q − q_d``; ``Λ = M⁻¹``, ``f = M⁻¹(−C q̇ − G)``, so ``Λ⁻¹(·) = M(·)``)::

    s = ė + λ e                                                        (16)
    σ = s − s(0) − ∫₀ᵗ (Λu0 + f + λė − ẍ_d) dt                           (18)
    u = u0 + u_s                                                       (20)
    u_s = −Λ⁻¹ (ρ + ν) sign(σ)                                         (21)

Nominal law u0 (our choice, as issue 3 asks): the backstepping law (59) without its FLS
and DO terms, ``e1 = e``, ``α1 = −K1 e1 + q̇_d`` (54), ``e2 = q̇ − α1`` (52)::

    u0 = Λ⁻¹ (−f + α̇1 − e1 − K2 e2),   α̇1 = −K1 ė + q̈_d

which gives the nominal error dynamics ``ë + (K1 + K2) ė + (I + K2 K1) e = 0``.

Implementation.  The step is compiled (:func:`controllers.compiled.family_step`), the one
step of the family: ISMC is it without the FLS and the DO; FISMC, FISMC-DO and AFISMC-DO add
their compiled pieces.  Exact algebra, not approximations:

* ``u0 = M a0 + (C q̇ + G)`` with ``a0 = α̇1 − e1 − K2 e2``; no matrix inverse is needed.
* the integrand of (18) is ``Λu0 + f + λė − ẍ_d = a0 + λė − ẍ_d``; it is accumulated by
  explicit Euler, ``σ[k] = s[k] − s[0] − dt Σ_{j<k} (a0 + λė − ẍ_d)[j]``.

Anti-windup (``anti_windup=True``, default; the same scheme in FISMC, FISMC-DO, AFISMC-DO).
With ``action_limits`` known and the command saturated, the env applies ``sat(u)`` instead of
``u``.  **Back-calculation with the applied torque**: the integrand of (18)/(27)/(42) takes the
nominal part that was actually applied, ``Λ(sat(u) − u_s)`` in place of ``Λu0``, i.e. it gains
``Λ(sat(u) − u) = −M⁻¹(u − sat(u))``.  Then, with ``ṡ = Λ sat(u) + f + Υ + λė − ẍ_d``,
``σ̇ = Λu_s + Υ`` exactly as in the unsaturated (19)/(28)/(43): the reaching condition of
(21)/(30)/(45) and the super-twisting argument of (50) still apply to σ, and the integral no
longer accumulates the torque the actuator did not deliver (that deficit is what winds a
literal integral up).  The DO of (34) and the Butterworth input of (25) likewise receive
``sat(u)`` (see FISMC-DO, FISMC), and the FLS law (60) is conditionally integrated (FISMC).
The switching states (ξ of (48), k_s and ϱ_s of (49)) need no scheme of their own: they are
driven by σ only, and σ's dynamics above no longer depend on the saturation.  Unsaturated,
every correction is skipped (the numbers are those of the literal law);
``anti_windup=False`` gives the literal law under saturation too.

Parameters (Table I has no ISMC row; we reuse AFISMC-DO's λ, K1, K2):

===========  =======  ============================================================
name         default  meaning
===========  =======  ============================================================
lam          5        λ of the surface (16), 1/s
K1           3        backstepping gain (54), 1/s (scalar, (n,) or diagonal)
K2           3        backstepping gain (59), 1/s
rho          10       known bound ρ on ‖Υ‖ = ‖δ + Ξ‖, rad/s² (our choice: above the
                      friction + load of (68)–(69), ≈ 4–7 rad/s².  It does NOT cover
                      the faults of (71): the joint-1 bias alone reaches 46 N m / M11
                      ≈ 9–17 rad/s² along the reference, and a gain fault makes Υ grow
                      with u.  Under (71) the bound assumption of (22)–(23) is violated,
                      which is the paper's own argument for Section IV.)
nu           0.1      ν of (21), rad/s²
anti_windup  True     anti-windup under saturation (above)
===========  =======  ============================================================

Signals: ``sigma``, ``s``, ``u0``, ``us`` (N m); the terms of u (N m, ``u_nominal + u_switching
= u``): ``u_nominal`` = ``Λ⁻¹(−f + α̇1 − e1 − K2 e2)``, ``u_switching`` = ``u_s``.
"""

from __future__ import annotations

from typing import ClassVar

import numpy as np

from .base import ANTI_WINDUP, Controller, ParamSpec
from .compiled import FamilyKernel

__all__ = ["ISMC"]


class ISMC(Controller):
    """Integral sliding mode control (16)–(21) with the backstepping nominal law.

    The step is the compiled one of the family (:func:`controllers.compiled.family_step`)
    without FLS and DO; FISMC, FISMC-DO and AFISMC-DO are configurations of the same step
    (``USE_FLS``, ``USE_DO``, ``SUPER_TWISTING`` and :meth:`_switch_gain`).

    Examples
    --------
    >>> import numpy as np
    >>> c = ISMC(active_joints=3, control_dt=1e-3)
    >>> action, _ = c.predict(np.zeros(15))
    >>> action.shape
    (3,)
    """

    name: ClassVar[str] = "ismc"
    PARAMETERS: ClassVar[dict[str, ParamSpec]] = {
        "lam": ParamSpec(5.0, "gain", "λ of the sliding surface s = ė + λe (16), 1/s"),
        "K1": ParamSpec(3.0, "gain", "backstepping gain K1 (54), 1/s"),
        "K2": ParamSpec(3.0, "gain", "backstepping gain K2 (59), 1/s"),
        "rho": ParamSpec(10.0, "gain0", "known bound ρ of the lumped uncertainty (21), rad/s²"),
        "nu": ParamSpec(0.1, "gain0", "ν of (21), rad/s²"),
        "anti_windup": ANTI_WINDUP,
    }
    SIGNALS: ClassVar[tuple[str, ...]] = ("sigma", "s", "u0", "us", "u_nominal", "u_switching")
    #: the FLS (24), (60) and its Butterworth input (25) (FISMC and on)
    USE_FLS: ClassVar[bool] = False
    #: the disturbance observer (34) (FISMC-DO and on)
    USE_DO: ClassVar[bool] = False
    #: the switching term is the super-twisting law (48)–(49) (AFISMC-DO), else ``_switch_gain() sign σ``
    SUPER_TWISTING: ClassVar[bool] = False

    def _switch_gain(self) -> np.ndarray:
        """``ρ + ν`` of (21), per joint (the gain of ``sign σ`` in the switching term)."""
        return self.params["rho"] + self.params["nu"]

    def _allocate(self, batch: int) -> None:
        self._kernel = FamilyKernel(self, batch)

    def _reset_envs(self, mask: np.ndarray) -> None:
        self._kernel.reset(mask)

    def _act(self, obs: np.ndarray) -> np.ndarray:
        u = self._kernel.step(obs)
        self._signals = self._kernel.signals
        return u
