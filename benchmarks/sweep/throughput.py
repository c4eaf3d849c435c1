"""Sweep throughput with K workers against one process, measured in the same call
(:func:`sweep_throughput`, used by ``puma560 perf``)."""

from __future__ import annotations

import os
import tempfile
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from .results import DETERMINISTIC_COLUMNS, read_results
from .run import RESULTS_NAME as _RESULTS_NAME
from .run import run_sweep
from .scenarios import check_int

__all__ = ["sweep_throughput"]


def sweep_throughput(*, policies: Sequence[str] = ("pid", "afismc_do"), n: int = 8, duration: float = 3.0,
                     workers: int | None = None, backend: str = "local", seed: int = 0) -> dict[str, Any]:
    """Sweep throughput with ``workers`` processes against one process, measured in the same call.

    The same ``n`` scenarios x ``policies`` are swept twice into temporary folders:
    once with ``workers=1`` (a pool of one process) and once with ``workers`` (default
    ``os.cpu_count()``) on ``backend``, after a warm-up that starts the fork server.  Both
    figures include their pool's start-up (and, for Ray, ``ray.init``).

    Returns
    -------
    dict
        ``single_steps_per_s``, ``parallel_steps_per_s``, ``speedup``, ``workers``,
        ``env_steps`` (per sweep), ``*_steps_per_cpu_s`` and ``*_cpu_share`` (see
        :func:`_throughput`: a CPU share well below 1 means the cores were busy with other
        work, and the speed-up says little), ``load_average_1min`` (after the runs),
        ``identical`` (the two sweeps' metrics are equal), ``target_1_8x_met`` (only
        meaningful with 2 workers on 2 idle cores).
    """
    workers = check_int((os.cpu_count() or 1) if workers is None else workers, "workers", lo=1)
    with tempfile.TemporaryDirectory(prefix="puma560-sweep-perf-") as tmp:
        # Warm-up: start the fork server (imports) so that neither timed sweep pays for it.
        run_sweep(policies[:1], 1, out=Path(tmp) / "warm-up", duration=0.01, seed=seed, workers=1, progress=False,
                  report=False)
        one = run_sweep(policies, n, out=Path(tmp) / "one", duration=duration, seed=seed, workers=1,
                        progress=False, report=False)
        many = run_sweep(policies, n, out=Path(tmp) / "many", duration=duration, seed=seed, workers=workers,
                         backend=backend, progress=False, report=False)
        key = lambda r: (r["scenario_index"], r["policy"])  # noqa: E731
        a = sorted(read_results(Path(tmp) / "one" / _RESULTS_NAME), key=key)
        b = sorted(read_results(Path(tmp) / "many" / _RESULTS_NAME), key=key)
        identical = [{c: r[c] for c in DETERMINISTIC_COLUMNS} for r in a] == [
            {c: r[c] for c in DETERMINISTIC_COLUMNS} for r in b]
    s1, sk = one["throughput"]["steps_per_s"], many["throughput"]["steps_per_s"]
    p1, pk = one["throughput"]["parallel_phase"], many["throughput"]["parallel_phase"]
    return {"backend": backend, "workers": workers, "tasks": one["n_new"], "env_steps": one["throughput"]["env_steps"],
            "single_steps_per_s": s1, "parallel_steps_per_s": sk, "speedup": sk / s1,
            "single_steps_per_cpu_s": p1["steps_per_cpu_s"], "parallel_steps_per_cpu_s": pk["steps_per_cpu_s"],
            "single_cpu_share": p1["cpu_share"], "parallel_cpu_share": pk["cpu_share"],
            "load_average_1min": os.getloadavg()[0] if hasattr(os, "getloadavg") else None,
            "identical": identical, "target_1_8x_met": bool(sk / s1 >= 1.8)}

