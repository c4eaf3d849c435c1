"""Discrete low-pass filters.

* :func:`butterworth_step` -- one sample of the Butterworth LPF ``H_L(s)`` of (25) that gives the FLS
  input ``u_f ≈ u``.  The paper takes its parameters from [62], which is not available;
  we use a **second-order** Butterworth with cut-off **20 Hz** by default (two decades
  above the 0.1 Hz reference (70), well below the 500 Hz Nyquist frequency at 1 kHz), so
  ``u_f`` follows the torque but not the switching chatter.  Discretised by the bilinear
  (Tustin) transform with the cut-off pre-warped.  To avoid the algebraic loop (25) is
  there for, the controller uses the output *before* the current ``u`` is fed in, i.e.
  ``u_f[k]`` is the filter output for ``u[0..k-1]`` (one-sample delay).  Compiled, one
  joint's sample (:mod:`controllers.compiled` composes it).
* :func:`first_order_step` -- ``τ ẏ = x − y`` discretised exactly under a zero-order hold,
  ``y ← y + α (x − y)`` with ``α = 1 − e^{−dt/τ}`` (:func:`first_order_alpha`); compiled, for
  ``w_eq`` in (49).  :class:`FirstOrderLowPass` steps it on arrays (the velocity estimator
  of :mod:`controllers.differentiators`).
"""

from __future__ import annotations

import math

import numpy as np

from ._compile import jit

__all__ = ["FirstOrderLowPass", "butterworth2_coefficients", "butterworth_step", "first_order_alpha",
           "first_order_step"]


def butterworth2_coefficients(cutoff_hz: float, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """``(b, a)`` of the Tustin-discretised 2nd-order Butterworth, ``a[0] = 1``.

    ``H(s) = ωc² / (s² + √2 ωc s + ωc²)`` with ``ωc`` pre-warped so that the digital
    filter's −3 dB point is exactly ``cutoff_hz``.
    """
    if not (np.isfinite(cutoff_hz) and 0 < cutoff_hz < 0.5 / dt):
        raise ValueError(f"cutoff_hz must lie in (0, Nyquist = {0.5 / dt} Hz), found {cutoff_hz!r}")
    k = math.tan(math.pi * cutoff_hz * dt)
    norm = 1.0 / (1.0 + math.sqrt(2.0) * k + k * k)
    b0 = k * k * norm
    b = np.array([b0, 2 * b0, b0])
    a = np.array([1.0, 2 * (k * k - 1) * norm, (1 - math.sqrt(2.0) * k + k * k) * norm])
    return b, a


@jit
def butterworth_step(x, z1, z2, b0, b1, b2, a1, a2):
    """One sample of the filter ``(b, a)`` of :func:`butterworth2_coefficients` (``a0 = 1``),
    direct form II transposed: returns ``(y, z1, z2)``, the output for input ``x`` and the new
    state.  ``y = b0 x + z1``, ``z1 ← b1 x − a1 y + z2``, ``z2 ← b2 x − a2 y``."""
    y = b0 * x + z1
    return y, b1 * x - a1 * y + z2, b2 * x - a2 * y


def first_order_alpha(time_constant_s: float, dt: float) -> float:
    """``α = 1 − e^{−dt/τ}`` of the exact ZOH discretisation of ``τ ẏ = x − y``."""
    if not (np.isfinite(time_constant_s) and time_constant_s > 0):
        raise ValueError(f"time_constant_s must be > 0, found {time_constant_s!r}")
    return 1.0 - math.exp(-dt / float(time_constant_s))


@jit
def first_order_step(y, x, alpha):
    """``y + α (x − y)``: one sample of ``τ ẏ = x − y`` (:func:`first_order_alpha`)."""
    return y + alpha * (x - y)


@jit
def _first_order_arrays(y, x, alpha):
    for k in range(y.shape[0]):
        y[k] = first_order_step(y[k], x[k], alpha)


class FirstOrderLowPass:
    """``τ ẏ = x − y``, exact ZOH discretisation, on arrays of shape ``shape`` (per element
    :func:`first_order_step`)."""

    def __init__(self, time_constant_s: float, dt: float, shape: tuple[int, ...]):
        self.alpha = first_order_alpha(time_constant_s, dt)
        self.time_constant_s = float(time_constant_s)
        self.output = np.zeros(shape)

    def reset(self, mask: np.ndarray, value: float | np.ndarray = 0.0) -> None:
        self.output[mask] = np.broadcast_to(np.asarray(value, dtype=np.float64), self.output.shape)[mask]

    def step(self, x: np.ndarray) -> np.ndarray:
        """Feed ``x`` (the shape of :attr:`output`); returns (and stores in :attr:`output`) the new output."""
        x = np.ascontiguousarray(np.broadcast_to(np.asarray(x, dtype=np.float64), self.output.shape))
        _first_order_arrays(self.output.reshape(-1), x.reshape(-1), self.alpha)
        return self.output
