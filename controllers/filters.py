"""Discrete low-pass filters, batched over envs and joints.

* :class:`ButterworthLowPass` -- the Butterworth LPF ``H_L(s)`` of (25) that gives the FLS
  input ``u_f ≈ u``.  The paper takes its parameters from [62], which is not available;
  we use a **second-order** Butterworth with cut-off **20 Hz** by default (two decades
  above the 0.1 Hz reference (70), well below the 500 Hz Nyquist frequency at 1 kHz), so
  ``u_f`` follows the torque but not the switching chatter.  Discretised by the bilinear
  (Tustin) transform with the cut-off pre-warped.  To avoid the algebraic loop (25) is
  there for, the controller uses the output *before* the current ``u`` is fed in, i.e.
  ``u_f[k]`` is the filter output for ``u[0..k-1]`` (one-sample delay).
* :class:`FirstOrderLowPass` -- ``τ ẏ = x − y`` discretised exactly under a zero-order hold
  (``y ← y + (1 − e^{−dt/τ})(x − y)``); used for ``w_eq`` in (49).
"""

from __future__ import annotations

import math

import numpy as np

__all__ = ["ButterworthLowPass", "FirstOrderLowPass", "butterworth2_coefficients"]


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


class ButterworthLowPass:
    """2nd-order Butterworth LPF on arrays of shape ``shape`` (e.g. ``(n_envs, n)``).

    Direct form II transposed.  :attr:`output` is the last output.
    """

    order = 2

    def __init__(self, cutoff_hz: float, dt: float, shape: tuple[int, ...]):
        self.cutoff_hz = float(cutoff_hz)
        self.b, self.a = butterworth2_coefficients(self.cutoff_hz, dt)
        self.z1 = np.zeros(shape)
        self.z2 = np.zeros(shape)
        self.output = np.zeros(shape)

    def reset(self, mask: np.ndarray, value: float | np.ndarray = 0.0) -> None:
        """Set the envs in ``mask`` to the steady state of a constant input ``value``."""
        b, a = self.b, self.a
        v = np.broadcast_to(np.asarray(value, dtype=np.float64), self.z1.shape)[mask]
        self.output[mask] = v
        self.z1[mask] = (1.0 - b[0]) * v
        self.z2[mask] = (b[2] - a[2]) * v

    def step(self, x: np.ndarray) -> np.ndarray:
        """Feed ``x`` (one sample); returns (and stores in :attr:`output`) the new output."""
        b, a = self.b, self.a
        y = self.output
        np.multiply(b[0], x, out=y)
        y += self.z1
        # z1 <- b1 x - a1 y + z2 ; z2 <- b2 x - a2 y
        self.z1[...] = b[1] * x - a[1] * y + self.z2
        self.z2[...] = b[2] * x - a[2] * y
        return y


class FirstOrderLowPass:
    """``τ ẏ = x − y``, exact ZOH discretisation, on arrays of shape ``shape``."""

    def __init__(self, time_constant_s: float, dt: float, shape: tuple[int, ...]):
        if not (np.isfinite(time_constant_s) and time_constant_s > 0):
            raise ValueError(f"time_constant_s must be > 0, found {time_constant_s!r}")
        self.time_constant_s = float(time_constant_s)
        self.alpha = 1.0 - math.exp(-dt / self.time_constant_s)
        self.output = np.zeros(shape)

    def reset(self, mask: np.ndarray, value: float | np.ndarray = 0.0) -> None:
        self.output[mask] = np.broadcast_to(np.asarray(value, dtype=np.float64), self.output.shape)[mask]

    def step(self, x: np.ndarray) -> np.ndarray:
        self.output += self.alpha * (x - self.output)
        return self.output
