"""The one numba decorator of the compiled controller pieces, and their ``sign``.

Every paper piece (:mod:`~controllers.fuzzy`, :mod:`~controllers.filters`,
:mod:`~controllers.observer`, :mod:`~controllers.super_twisting`, the regressor of
:mod:`~controllers.nominal`) is one function compiled with :data:`jit`, and the laws'
step (:mod:`~controllers.compiled`) composes them.  ``cache=True`` keeps the machine code in
``__pycache__``; ``error_model="numpy"`` gives IEEE results (inf, nan) instead of exceptions,
as the numpy formulas did; no ``fastmath``, so the rounding is that of the source's order of
operations (the golden runs are bit-identical).
"""

from __future__ import annotations

import numba

__all__ = ["jit", "sign"]

jit = numba.njit(cache=True, nogil=True, error_model="numpy")


@jit
def sign(x):
    """``sign(x)`` in {−1, 0, 1} (0 at 0, as ``np.sign``)."""
    return (x > 0.0) - (x < 0.0)
