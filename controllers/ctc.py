"""Computed-torque control (the paper omits its design).  Table I: Kp, Kd = 200, 10.

::

    τ = M(q) (q̈_d − Kp e − Kd ė) + C(q, q̇)q̇ + G(q),   e = q − q_d

With the nominal model equal to the plant and no disturbance, every joint's error obeys
``ë + Kd ė + Kp e = 0``: poles ``s = −Kd/2 ± j sqrt(Kp − Kd²/4) = −5 ± 13.23j`` rad/s.

Anti-windup: CTC has no integral or adaptive state, so ``anti_windup`` (accepted like every
controller's) changes nothing; under saturation the law is the same static map.

Parameters (Table I):

===========  =======  ==================================================
name         default  meaning
===========  =======  ==================================================
Kp           200      proportional gain, 1/s²
Kd           10       derivative gain, 1/s
anti_windup  True     accepted, no effect (above)
===========  =======  ==================================================

Signals: ``u0`` (= τ), ``us`` (= 0).
"""

from __future__ import annotations

from typing import ClassVar

import numpy as np

from .base import ANTI_WINDUP, Controller, ParamSpec

__all__ = ["CTC"]


class CTC(Controller):
    """Computed-torque control."""

    name: ClassVar[str] = "ctc"
    PARAMETERS: ClassVar[dict[str, ParamSpec]] = {
        "Kp": ParamSpec(200.0, "gain", "proportional gain Kp, 1/s²"),
        "Kd": ParamSpec(10.0, "gain0", "derivative gain Kd, 1/s"),
        "anti_windup": ANTI_WINDUP,
    }

    def _allocate(self, batch: int) -> None:
        self._M = np.zeros((batch, self.n, self.n))
        self._b = np.zeros((batch, self.n))

    def _compute(self, q, qd, q_d, qd_d, qdd_d):
        p = self.params
        M, b = self.nominal.dynamics(q, qd, self._M, self._b)
        a = qdd_d - p["Kp"] * (q - q_d) - p["Kd"] * (qd - qd_d)
        u = np.einsum("bij,bj->bi", M, a) + b
        self._signals = {"u0": u, "us": np.zeros_like(u)}
        return u
