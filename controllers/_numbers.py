"""What counts as a real number in a parameter (shared by :mod:`controllers.base` and
:mod:`controllers.differentiators`, which would otherwise import each other)."""

from __future__ import annotations

import numbers
from typing import Any

import numpy as np


def _real_numbers(value: Any) -> bool:
    """Whether ``value`` is a real number or a (nested) sequence of them: no strings, no
    booleans (``"5"`` and ``True`` are not gains), no complex numbers."""
    if isinstance(value, np.ndarray):
        return value.dtype.kind in "iuf"
    if isinstance(value, (list, tuple)):
        return all(_real_numbers(v) for v in value)
    return isinstance(value, numbers.Real) and not isinstance(value, (bool, np.bool_))
