"""Velocity estimation from sampled positions, batched over envs and joints.

Remark 5 of the paper: the method presumes the full state; without a velocity
measurement "the robust exact differentiator method proposed in [63]" can be used.
This module gives that differentiator and the baseline an engineer would try first.
Both take the sampled position ``f_k = q(t_k)`` (shape ``(batch, n)``) once per control
period ``tau`` and return the velocity estimate used by the law at ``t_k``.

:class:`LevantDifferentiator` -- the arbitrary-order robust exact differentiator
    (A. Levant, "Higher-order sliding modes, differentiation and output-feedback
    control", Int. J. Control 76(9/10):924-941, 2003: ref [63] of the paper), in its
    recursive form, order ``n`` (``order``), for signals with ``|f^(n+1)| <= L``
    (``lipschitz``, rad/s^(n+1))::

        z0' = v0,   v0 = -lam_n L^(1/(n+1)) |z0 - f|^(n/(n+1)) sign(z0 - f) + z1
        zi' = vi,   vi = -lam_(n-i) L^(1/(n+1-i)) |zi - v(i-1)|^((n-i)/(n-i+1)) sign(zi - v(i-1)) + z(i+1)
        zn' = -lam_0 L sign(zn - v(n-1))

    with Levant's (2003) gains ``lam_0..lam_5 = 1.1, 1.5, 2, 3, 5, 8``.  Without noise
    ``zi = f^(i)`` after a finite transient (Theorem 5 there); with a measurement error of
    size eps the error is ``|zi - f^(i)| <= mu_i L^(i/(n+1)) eps^((n-i+1)/(n+1))``, and
    with sampling step tau, ``<= mu_i L tau^(n-i+1)`` (Theorem 7).

    *Discretisation*: explicit Euler of the recursive form plus the Taylor terms of the
    higher states, ``zi <- zi + tau vi + sum_{j=2}^{n-i} tau^j / j! z(i+j)`` (the
    "homogeneous discrete differentiator" of Livne & Levant, Automatica 50, 2014,
    which keeps the accuracy orders above and is exact for polynomials of degree <= n
    once the error is 0).  At sample k the corrections use ``z(k) - f_k`` and the state
    advances to ``z(k+1)``; the estimate returned (and used by the law at t_k) is the
    updated ``z1(k+1)``, which is built from the samples up to ``f_k`` and predicts
    ``f'(t_(k+1))``.  Used at t_k it carries a lead of about ``tau f''``: 1e-3 rad/s per
    rad/s^2 at 1 kHz, below the error the encoder quantisation causes (see the tests).
    Compiled with numba (:func:`_levant_step`, one loop over envs and joints).

:class:`DifferenceLowPass` -- the backward difference ``(f_k - f_(k-1)) / tau`` through
    the first-order low-pass of :class:`controllers.filters.FirstOrderLowPass`
    (cut-off ``cutoff_hz``, exact zero-order-hold discretisation).

State.  Each estimator holds its state in arrays of leading dimension ``batch`` (one
row per env of a batched ``predict``) and is reset per env with a boolean mask, as the
controllers' own states are (:mod:`controllers.base`).  A reset env starts at its first
sample: ``z0 = f_0``, ``z1`` = the initial velocity given to :meth:`step` (``init``) and
the higher derivatives 0; the difference likewise starts its filter at that velocity.
The controllers pass (``velocity_options["init"]``) either ``"reference"`` (default):
the reference velocity ``q_dot_d(0)`` of the first observation, which is the plant's
initial velocity in this benchmark's episodes (the env starts on the reference, as the
paper's runs do), or ``"zero"``: no prior knowledge, with a transient of the size of the
initial speed (0.63 rad/s on joint 2 for (70)).
"""

from __future__ import annotations

import math
from typing import Any

import numba
import numpy as np

from .filters import FirstOrderLowPass

__all__ = ["LevantDifferentiator", "DifferenceLowPass", "LEVANT_GAINS", "make_velocity_estimator",
           "VELOCITY_SOURCES", "DEFAULT_VELOCITY_OPTIONS"]

#: Levant (2003)'s gains lam_0..lam_5 of the recursive form (orders up to 5).
LEVANT_GAINS = (1.1, 1.5, 2.0, 3.0, 5.0, 8.0)

#: The velocity a controller can use.
VELOCITY_SOURCES = ("measured", "levant", "difference")

#: Defaults of ``velocity_options`` per source (see :func:`make_velocity_estimator`).
DEFAULT_VELOCITY_OPTIONS: dict[str, dict[str, Any]] = {
    "levant": {"order": 2, "lipschitz": 1000.0, "init": "reference"},
    "difference": {"cutoff_hz": 50.0, "init": "reference"},
}


def _positive_per_joint(value: Any, name: str, n: int) -> np.ndarray:
    from ._numbers import _real_numbers

    if not _real_numbers(value):  # "5", True and complex numbers are not Lipschitz constants
        raise ValueError(f"{name} must be a positive number or {n} positive numbers, found {value!r}")
    try:
        arr = np.array(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a positive number or {n} positive numbers, found {value!r}") from None
    if arr.ndim == 0:
        arr = np.full(n, float(arr))
    if arr.shape != (n,) or not np.all(np.isfinite(arr)) or not np.all(arr > 0):
        raise ValueError(f"{name} must be a positive finite number or {n} of them, found {value!r}")
    return arr


class LevantDifferentiator:
    """Levant's recursive robust exact differentiator of order ``order`` (see the module
    docstring for the equations, gains and discretisation).

    Parameters
    ----------
    order : int
        Differentiator order n, 1-5 (n = 1 is the super-twisting differentiator).
    lipschitz : float or (n_joints,) array
        L, the bound on ``|f^(order+1)|``, rad/s^(order+1).
    dt : float
        Sampling step tau, s.
    shape : (batch, n_joints)

    Attributes
    ----------
    z : ndarray, shape (order + 1, batch, n_joints)
        ``z[i]`` estimates ``f^(i)`` at the last sample.
    """

    def __init__(self, order: int, lipschitz: Any, dt: float, shape: tuple[int, int]):
        if isinstance(order, bool) or not isinstance(order, (int, np.integer)) or not 1 <= int(order) <= 5:
            raise ValueError(f"levant order must be an integer 1-5, found {order!r}")
        self.order = int(order)
        self.lipschitz = _positive_per_joint(lipschitz, "levant lipschitz", shape[-1])
        self.dt = float(dt)
        m = self.order
        L = self.lipschitz
        # per equation i (0..m): gain lam_(m-i) L^(1/(m+1-i)) and exponent (m-i)/(m-i+1)
        self._gain = np.array([LEVANT_GAINS[m - i] * L ** (1.0 / (m + 1 - i)) for i in range(m + 1)])
        self._power = np.array([(m - i) / (m - i + 1) for i in range(m + 1)])
        # Taylor terms tau^j / j! of the homogeneous discrete differentiator
        self._taylor = np.array([self.dt**j / math.factorial(j) for j in range(m + 1)])
        self.z = np.zeros((m + 1, *shape))
        self._fresh = np.ones(shape[0], dtype=bool)

    def reset(self, mask: np.ndarray) -> None:
        """Envs in ``mask`` restart: the next sample initialises ``z0``, the derivatives 0."""
        self.z[:, mask] = 0.0
        self._fresh[mask] = True

    def step(self, f: np.ndarray, init: np.ndarray | None = None) -> np.ndarray:
        """Feed the sample ``f_k`` (batch, n_joints); returns the velocity estimate
        ``z1`` after the update (a view of the state; copy it to keep it).  ``init``
        (batch, n_joints): the initial velocity of the envs that start at this sample
        (default 0)."""
        fresh = self._fresh
        if fresh.any():
            self.z[0, fresh] = f[fresh]
            if init is not None:
                self.z[1, fresh] = init[fresh]
            fresh[:] = False
        _levant_step(self.z, np.ascontiguousarray(f, dtype=np.float64), self._gain, self._power, self._taylor, self.dt)
        return self.z[1]


@numba.njit(cache=True, nogil=True)
def _levant_step(z, f, gain, power, taylor, dt):  # pragma: no cover - compiled
    """One step of the discrete recursive differentiator, in place on ``z`` (m+1, B, n):
    ``v_i`` of the recursive form from ``z(k)`` and ``f_k``, then
    ``z_i <- z_i + dt v_i + sum_{j>=2} dt^j/j! z_(i+j)`` (all from ``z(k)``)."""
    m = z.shape[0] - 1
    v = np.empty(m + 1)
    for b in range(z.shape[1]):
        for c in range(z.shape[2]):
            prev = f[b, c]
            for i in range(m + 1):
                d = z[i, b, c] - prev
                sgn = 1.0 if d > 0.0 else (-1.0 if d < 0.0 else 0.0)
                if i < m:
                    vi = -gain[i, c] * abs(d) ** power[i] * sgn + z[i + 1, b, c]
                else:
                    vi = -gain[i, c] * sgn
                v[i] = vi
                prev = vi
            for i in range(m + 1):  # ascending i: z_(i+j), j >= 1, still holds z(k)
                zi = z[i, b, c] + dt * v[i]
                for j in range(2, m - i + 1):
                    zi += taylor[j] * z[i + j, b, c]
                z[i, b, c] = zi


class DifferenceLowPass:
    """Backward difference ``(f_k - f_(k-1)) / dt`` through a first-order low-pass of
    cut-off ``cutoff_hz`` (time constant ``1 / (2 pi cutoff_hz)``; exact ZOH,
    :class:`controllers.filters.FirstOrderLowPass`).  The first sample after a reset
    gives 0."""

    def __init__(self, cutoff_hz: float, dt: float, shape: tuple[int, int]):
        if isinstance(cutoff_hz, bool) or not isinstance(cutoff_hz, (int, float, np.integer, np.floating)) \
                or not (math.isfinite(cutoff_hz) and cutoff_hz > 0):
            raise ValueError(f"difference cutoff_hz must be a positive number of Hz, found {cutoff_hz!r}")
        self.cutoff_hz = float(cutoff_hz)
        self.dt = float(dt)
        self.filter = FirstOrderLowPass(1.0 / (2.0 * math.pi * self.cutoff_hz), self.dt, shape)
        self._previous = np.zeros(shape)
        self._fresh = np.ones(shape[0], dtype=bool)

    def reset(self, mask: np.ndarray) -> None:
        self.filter.reset(mask, 0.0)
        self._fresh[mask] = True

    def step(self, f: np.ndarray, init: np.ndarray | None = None) -> np.ndarray:
        """Feed ``f_k``; returns the filtered difference (a view).  ``init``: as
        :meth:`LevantDifferentiator.step` (the filter starts there, the first difference is
        replaced by it)."""
        fresh = self._fresh
        if fresh.any():
            v0 = np.zeros(f.shape) if init is None else init
            self._previous[fresh] = f[fresh] - self.dt * v0[fresh]
            self.filter.output[fresh] = v0[fresh]
            fresh[:] = False
        raw = (f - self._previous) / self.dt
        self._previous[...] = f
        return self.filter.step(raw)


def make_velocity_estimator(source: str, options: dict[str, Any] | None, dt: float, shape: tuple[int, int]):
    """The estimator of ``source`` (``"levant"`` or ``"difference"``; None for
    ``"measured"``) with ``options`` over :data:`DEFAULT_VELOCITY_OPTIONS`:
    ``{"order", "lipschitz", "init"}`` (Levant) or ``{"cutoff_hz", "init"}`` (difference);
    ``init`` ("reference" or "zero") is read by the controller (:mod:`controllers.base`)."""
    if source not in VELOCITY_SOURCES:
        raise ValueError(f"velocity must be one of {list(VELOCITY_SOURCES)}, found {source!r}")
    if source == "measured":
        if options:
            raise ValueError(f"velocity_options apply to 'levant' or 'difference', found {options!r} with velocity='measured'")
        return None
    opts = dict(DEFAULT_VELOCITY_OPTIONS[source])
    if options is not None:
        if not isinstance(options, dict):
            raise ValueError(f"velocity_options must be a dict, found {options!r}")
        unknown = sorted(set(options) - set(opts))
        if unknown:
            raise ValueError(f"velocity_options for {source!r}: unknown field(s) {unknown}; allowed: {sorted(opts)}")
        opts.update(options)
    if opts["init"] not in ("reference", "zero"):
        raise ValueError(f"velocity_options init must be 'reference' or 'zero', found {opts['init']!r}")
    if source == "levant":
        est = LevantDifferentiator(opts["order"], opts["lipschitz"], dt, shape)
    else:
        est = DifferenceLowPass(opts["cutoff_hz"], dt, shape)
    est.init = opts["init"]
    return est
