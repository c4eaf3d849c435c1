"""Reference trajectories q_d(t), qd_d(t), qdd_d(t).

The paper's reference (70) is printed as

    x_d = [cos(t/5pi) - 1, cos(t/5pi + pi/2), sin(t/5pi + pi/2) - 1]^T.

We read ``cos(t/5pi)`` as ``cos(pi t / 5)``: a 10 s period, so the 40 s runs of
Figs. 3-5 show four periods, as the figures do.  The literal reading
``cos(t / (5 pi))`` (a period of 10 pi^2 ~ 98.7 s, less than half a period in
a 40 s run) is offered as ``reading="literal"``.

A custom reference is any callable ``ref(t) -> (q_d, qd_d, qdd_d)`` returning
three sequences of ``active_joints`` floats (rad, rad/s, rad/s^2).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

import numba
import numpy as np

__all__ = ["PaperReference", "make_reference", "paper_reference", "READINGS"]

#: angular frequency (rad/s) of each reading of (70)
READINGS = {"pi_t_over_5": math.pi / 5.0, "literal": 1.0 / (5.0 * math.pi)}


@numba.njit(cache=True, nogil=True, error_model="numpy")
def paper_reference(w, t, out):
    """(70) at time ``t`` with angular frequency ``w`` into ``out`` (3, n): rows q_d, qd_d,
    qdd_d; joints 4-6 (if any) at 0.  Compiled, so that the env's step kernel calls it."""
    a = w * t
    c, s = math.cos(a), math.sin(a)
    # cos(a + pi/2) = -sin a, sin(a + pi/2) = cos a
    out[0, 0], out[0, 1], out[0, 2] = c - 1.0, -s, c - 1.0
    out[1, 0], out[1, 1], out[1, 2] = -w * s, -w * c, -w * s
    w2 = w * w
    out[2, 0], out[2, 1], out[2, 2] = -w2 * c, w2 * s, -w2 * c
    for i in range(3, out.shape[1]):
        out[0, i] = 0.0
        out[1, i] = 0.0
        out[2, i] = 0.0


class PaperReference:
    """The reference (70), for joints 1-3; joints 4-6 (if active) are held at 0.

    ``q_d = [cos(w t) - 1, cos(w t + pi/2), sin(w t + pi/2) - 1]`` with
    ``w = pi/5`` rad/s (``reading="pi_t_over_5"``, the default) or
    ``w = 1/(5 pi)`` (``reading="literal"``).  Derivatives are analytic.
    """

    def __init__(self, reading: str = "pi_t_over_5", active_joints: int = 3):
        if reading not in READINGS:
            raise ValueError(f"reference reading must be one of {sorted(READINGS)}, got {reading!r}")
        self.reading = reading
        self.omega = READINGS[reading]
        self.active_joints = active_joints

    def __call__(self, t: float) -> tuple[list[float], list[float], list[float]]:
        out = np.empty((3, self.active_joints))
        paper_reference(self.omega, float(t), out)
        q, qd, qdd = out.tolist()
        return q, qd, qdd

    def __repr__(self) -> str:
        return f"PaperReference(reading={self.reading!r})"


class _CallableReference:
    def __init__(self, fn: Callable[[float], Any], n: int):
        self.fn = fn
        self.n = n

    def __call__(self, t):
        out = self.fn(t)
        if not isinstance(out, (tuple, list)) or len(out) != 3:
            raise ValueError("a custom reference must return (q_d, qd_d, qdd_d)")
        arrays = []
        for name, x in zip(("q_d", "qd_d", "qdd_d"), out):
            x = np.asarray(x, dtype=np.float64).reshape(-1)
            if x.shape != (self.n,):
                raise ValueError(f"custom reference {name} must have shape ({self.n},), got {x.shape}")
            if not np.isfinite(x).all():
                raise ValueError(f"custom reference {name} is not finite at t={t}: {x}")
            arrays.append(x.tolist())
        return tuple(arrays)


def make_reference(reference: Any, active_joints: int):
    """``"paper"`` / ``"pi_t_over_5"`` / ``"literal"`` or a callable ``ref(t)``."""
    if reference in ("paper", None):
        return PaperReference("pi_t_over_5", active_joints)
    if isinstance(reference, str):
        return PaperReference(reference, active_joints)
    if isinstance(reference, PaperReference):
        return PaperReference(reference.reading, active_joints)
    if callable(reference):
        wrapped = _CallableReference(reference, active_joints)
        wrapped(0.0)  # validate shapes at construction
        return wrapped
    raise ValueError(
        f"reference must be 'paper', one of {sorted(READINGS)} or a callable ref(t) -> (q_d, qd_d, qdd_d), got {reference!r}"
    )
