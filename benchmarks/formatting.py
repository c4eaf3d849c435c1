"""How numbers are printed in the reports (shared by :mod:`benchmarks.paper.report` and the
sections and tables that render themselves)."""

from __future__ import annotations

from typing import Any

import numpy as np

__all__ = ["fmt"]


def fmt(x: Any, digits: int = 4) -> str:
    """A number with ``digits`` significant digits; ``—`` for None."""
    if x is None:
        return "—"
    if isinstance(x, bool):
        return "yes" if x else "no"
    x = float(x)
    if not np.isfinite(x):
        return "∞"
    return f"{x:.{digits}g}"
