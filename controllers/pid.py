"""PID controllers (the paper omits their design: "well-known").  Table I: Kp, Ki, Kd = 200, 100, 10.

``"pid"`` (default) -- PID on the acceleration error inside the nominal model, i.e. the
computed-torque law plus an integral term::

    τ = M(q) (q̈_d − Kp e − Ki ∫e dt − Kd ė) + C(q, q̇)q̇ + G(q),   e = q − q_d

With a perfect model the error obeys ``e⃛ + Kd ë + Kp ė + Ki e = 0``
(``s³ + 10 s² + 200 s + 100``, stable since 10·200 > 100).

``"pid_joint"`` -- independent-joint PID, no model::

    τ = −Kp e − Ki ∫e dt − Kd ė

Which matches Table II?  Kp = 200 N m/rad against ≈ 37 N m of gravity on joint 2 only
fits the computed-torque form: independent-joint PID with Table I's gains gives errors
an order of magnitude above Table II's (see the closed-loop figures in the issue-3
report), so ``"pid"`` is the default.

The integral is explicit Euler (``∫e`` at step k sums ``e[0..k-1] dt``) and starts at 0.

Anti-windup (``anti_windup=True``, default): **conditional integration** (clamping,
Åström & Hägglund, *Advanced PID Control*, 2006, §3.5).  With ``action_limits`` known,
joint ``i``'s integral is frozen for the step while its command is saturated
(``|τ_i| > τ_max,i``) *and* integrating would push ``τ_i`` further past the limit:
``∂τ_i/∂(∫e_i) = −M_ii Ki_i`` (``−Ki_i`` for ``pid_joint``), i.e. when ``e_i`` and the excess
``τ_i − sat(τ_i)`` have opposite signs.  It integrates again as soon as the error would
unwind it.  Unsaturated, the law (and the linear closed loop above) is unchanged.
``anti_windup=False``: the literal integral.

Parameters (both laws; Table I):

===========  =======  ==================================================
name         default  meaning
===========  =======  ==================================================
Kp           200      proportional gain (1/s² for ``pid``, N m/rad for ``pid_joint``)
Ki           100      integral gain (1/s³; N m/(rad s))
Kd           10       derivative gain (1/s; N m s/rad)
anti_windup  True     conditional integration under saturation (above)
===========  =======  ==================================================

Signals: ``integral_error`` (rad s), ``u0`` (= τ), ``us`` (= 0).
"""

from __future__ import annotations

from typing import ClassVar

import numpy as np

from .base import ANTI_WINDUP, Controller, ParamSpec

__all__ = ["PID", "JointPID"]


class PID(Controller):
    """PID in computed-torque form (default ``"pid"``)."""

    name: ClassVar[str] = "pid"
    PARAMETERS: ClassVar[dict[str, ParamSpec]] = {
        "Kp": ParamSpec(200.0, "gain0", "proportional gain Kp"),
        "Ki": ParamSpec(100.0, "gain0", "integral gain Ki"),
        "Kd": ParamSpec(10.0, "gain0", "derivative gain Kd"),
        "anti_windup": ANTI_WINDUP,
    }
    SIGNALS: ClassVar[tuple[str, ...]] = ("integral_error", "u0", "us")

    def _allocate(self, batch: int) -> None:
        self._int = np.zeros((batch, self.n))
        self._M = np.zeros((batch, self.n, self.n))
        self._b = np.zeros((batch, self.n))

    def _reset_envs(self, mask) -> None:
        self._int[mask] = 0.0

    def _feedback(self, e, ed) -> np.ndarray:
        p = self.params
        return p["Kp"] * e + p["Ki"] * self._int + p["Kd"] * ed

    def _compute(self, q, qd, q_d, qd_d, qdd_d):
        e = q - q_d
        ed = qd - qd_d
        fb = self._feedback(e, ed)
        M, b = self.nominal.dynamics(q, qd, self._M, self._b)
        u = np.einsum("bij,bj->bi", M, qdd_d - fb) + b
        self._signals = {"integral_error": self._int.copy(), "u0": u, "us": np.zeros_like(u)}
        self._integrate(e, u)
        return u

    def _integrate(self, e, u) -> None:
        """``∫e += dt e``, except (anti-windup) where the step would deepen a saturation."""
        excess = self._excess(u)
        if excess is None:
            self._int += self.dt * e
        else:  # conditional integration: d τ_i / d ∫e_i < 0, so e_i excess_i < 0 deepens it
            self._int += np.where(e * excess < 0.0, 0.0, self.dt * e)


class JointPID(PID):
    """Independent-joint PID ``τ = −Kp e − Ki ∫e − Kd ė`` (``"pid_joint"``)."""

    name: ClassVar[str] = "pid_joint"
    USES_MODEL: ClassVar[bool] = False

    def _compute(self, q, qd, q_d, qd_d, qdd_d):
        e = q - q_d
        ed = qd - qd_d
        u = -self._feedback(e, ed)
        self._signals = {"integral_error": self._int.copy(), "u0": u, "us": np.zeros_like(u)}
        self._integrate(e, u)
        return u
