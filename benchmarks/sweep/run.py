"""The sweep itself (:func:`run_sweep`): the configuration check, the resume, the rows as the
runs finish (through :class:`benchmarks.executor.Executor`), the run log and the report;
see :mod:`benchmarks.sweep`."""

from __future__ import annotations

import json
import math
import os
import time
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from .results import ENV_ID, RESULT_COLUMNS, read_results
from .scenarios import DEFAULT_SCENARIOS_PATH, check_int, load_distribution, make_scenarios
from .tasks import check_policies, make_tasks, task_metrics, task_row, task_spec

__all__ = ["run_sweep", "RESULTS_NAME", "CONFIG_NAME"]

CONFIG_NAME = "sweep.json"
RESULTS_NAME = "results.csv"
_CONFIG_NAME, _RESULTS_NAME = CONFIG_NAME, RESULTS_NAME


def _execute(tasks: list[dict[str, Any]], executor, on_row) -> None:
    """Run ``tasks`` on ``executor``; ``on_row(row)`` as each finishes (errors kept in their rows)."""
    executor.run([task_spec(t) for t in tasks], reduce=task_metrics, errors="keep",
                 on_result=lambda i, outcome: on_row(task_row(tasks[i], outcome)))


# --------------------------------------------------------------------------- test hook
#
# One environment variable, for the tests only, makes the timing of a sweep in another
# process deterministic (tests/benchmarks/test_results_integrity.py):
#
# PUMA560_SWEEP_TEST_PAUSE="K:DIR"  after it has written K rows, the sweep's main process
#     creates DIR/paused and waits (polling, at most 300 s) until DIR/resume exists; it
#     holds its --out lock meanwhile, and a SIGINT then interrupts it exactly there.
#
# It is read nowhere else; unset (the default) it costs one dict look-up per row.

_PAUSE_ENV = "PUMA560_SWEEP_TEST_PAUSE"


def _test_hook_pause(rows_written: int) -> None:
    spec = os.environ.get(_PAUSE_ENV)
    if not spec:
        return
    k, folder = spec.split(":", 1)
    if rows_written != int(k):
        return
    folder = Path(folder)
    (folder / "paused").write_text(str(os.getpid()))
    deadline = time.monotonic() + 300.0
    while not (folder / "resume").exists() and time.monotonic() < deadline:
        time.sleep(0.01)



def run_sweep(
    policies: Sequence[str] | str,
    n: int,
    *,
    out: str | os.PathLike,
    scenarios: str | os.PathLike | Mapping[str, Any] | None = None,
    duration: float = 10.0,
    seed: int = 0,
    backend: str = "local",
    workers: int | None = None,
    ray_address: str | None = None,
    single_process_tasks: int = 0,
    progress: bool = True,
    max_tasks: int | None = None,
    report: bool = True,
    success_rmse: float | None = None,
    params: str = "paper",
    policy_kwargs: Mapping[str, Any] | None = None,
) -> dict[str, Any]:
    """Run (or resume) a sweep and write ``out/results.csv``, ``out/sweep.json`` and the report.

    Parameters
    ----------
    policies : list of str or comma-separated str
        Policy specs (:mod:`benchmarks.policies`: a controller, a shipped RL name, a ``.zip``
        or ``package.module:factory``).
    params, policy_kwargs :
        The controllers' parameter set and overrides (:func:`benchmarks.policies.load_policy`;
        ``policy_kwargs`` for every policy or ``{spec: {...}}`` per policy).  They are part of
        the folder's configuration (``sweep.json``): resuming with other options is refused.
    n : int
        Number of scenarios (indices ``0 .. n-1``).
    out : path
        Output folder.
    scenarios : path, mapping or None
        A distribution YAML file (see :func:`load_distribution`), a mapping of overrides,
        or None for the defaults.
    duration : float
        Episode length, s.
    seed : int
        Sweep seed: scenario ``i`` and its env seed depend only on ``(seed, i)``.
    backend : {"local", "ray"}
    workers : int, optional
        Processes (local) or Ray CPUs of a local Ray; default ``os.cpu_count()``.
    ray_address : str, optional
        Connect to this Ray cluster instead of starting a local one.
    single_process_tasks : int
        Run the first this-many pending tasks on one worker process before the parallel phase,
        to measure the single-process rate in the same run (their rows are kept).
    progress : bool
        Show a tqdm progress bar.
    max_tasks : int, optional
        Stop after this many new tasks (a partial sweep; used to test resuming).
    report : bool
        Write the summary report and figures (:mod:`benchmarks.sweep.report`).
    success_rmse : float, optional
        Success threshold on ``rmse_mean`` for the report, rad (default
        :data:`benchmarks.sweep.report.SUCCESS_RMSE`, 0.05).

    Returns
    -------
    dict
        ``n_done`` (rows now in results.csv), ``n_new`` (tasks run now), ``n_skipped``,
        ``throughput`` (see :func:`_throughput`), ``out``, ``report`` (the summary's path).

    Notes
    -----
    The local pool starts its workers with ``forkserver`` (or ``spawn``), which re-imports
    the main module: call ``run_sweep`` from a script under ``if __name__ == "__main__":``.

    Besides ``results.csv`` the folder holds ``sweep.json`` (env, seed, duration, the full
    distribution and the package versions; a rerun with other values is refused) and
    ``runs.json`` (every invocation's measured throughput, read by the report).
    """
    from puma560.benchmarks.io import check_out_dir, output_lock

    out = check_out_dir(out)  # first: a bad --out is reported before anything else
    n = check_int(n, "n", lo=1)
    seed = check_int(seed, "seed", lo=0)
    if isinstance(duration, bool) or not isinstance(duration, (int, float)) or not (math.isfinite(duration) and duration > 0):
        raise ValueError(f"duration must be a positive number of seconds, got {duration!r}")
    if backend not in ("local", "ray"):
        raise ValueError(f"backend must be 'local' or 'ray', got {backend!r}")
    workers = check_int((os.cpu_count() or 1) if workers is None else workers, "workers", lo=1)
    single_process_tasks = check_int(single_process_tasks, "single_process_tasks", lo=0)
    if max_tasks is not None:
        max_tasks = check_int(max_tasks, "max_tasks", lo=0)
    if isinstance(scenarios, Mapping):
        from puma560.envs.scenarios import ScenarioSampler

        distribution = ScenarioSampler(scenarios).distribution
        scenarios_source = "mapping"
    else:
        distribution = load_distribution(scenarios)
        scenarios_source = str(scenarios) if scenarios is not None else str(DEFAULT_SCENARIOS_PATH)
    from puma560.benchmarks.policies import kwargs_for

    policy_options = None
    if params != "paper" or policy_kwargs:
        names = list(policies.split(",") if isinstance(policies, str) else policies)
        names = [p.strip() for p in names if p.strip()]
        policy_options = {p: {"params": params, "policy_kwargs": kwargs_for(p, dict(policy_kwargs or {}), names)}
                          for p in names}
    policies = check_policies(policies, float(duration), policy_options)
    # One process owns the folder from here on: the configuration check, the resume and
    # every write happen under its lock (a second sweep into it is refused, exit 2).
    with output_lock(out):
        return _run_sweep_locked(policies, n, out=out, distribution=distribution, scenarios_source=scenarios_source,
                                 duration=float(duration), seed=seed, backend=backend, workers=workers,
                                 ray_address=ray_address, single_process_tasks=single_process_tasks,
                                 progress=progress, max_tasks=max_tasks, report=report, success_rmse=success_rmse,
                                 policy_options=policy_options)


def _run_sweep_locked(policies: list[str], n: int, *, out: Path, distribution: dict[str, Any], scenarios_source: str,
                      duration: float, seed: int, backend: str, workers: int, ray_address: str | None,
                      single_process_tasks: int, progress: bool, max_tasks: int | None, report: bool,
                      success_rmse: float | None, policy_options: dict[str, Any] | None) -> dict[str, Any]:
    from puma560.benchmarks.executor import Executor
    from puma560.benchmarks.io import append_csv_row, atomic_write_json, read_json, versions

    results_path = out / _RESULTS_NAME
    config_path = out / _CONFIG_NAME
    runs_path = out / "runs.json"
    config = {"env": ENV_ID, "seed": seed, "duration_s": float(duration), "distribution": distribution}
    if policy_options is not None:
        config["policy_options"] = policy_options
    old = read_json(config_path, "sweep configuration") if config_path.exists() else None
    if old is not None:
        if not isinstance(old, dict):
            raise ValueError(f"sweep configuration {config_path}: not a JSON object; repair or delete it")
        for key in ("env", "seed", "duration_s", "distribution", "policy_options"):
            if old.get(key) != json.loads(json.dumps(config.get(key))):
                raise ValueError(
                    f"{out} holds a sweep with a different {key} ({old.get(key)!r}, now {config.get(key)!r}); "
                    "use another --out, or the same settings to resume"
                )
    # The run log is read now, so that a damaged one is reported before any task runs.
    prev = read_json(runs_path, "sweep run log") if runs_path.exists() else []
    if not isinstance(prev, list):
        raise ValueError(f"sweep run log {runs_path}: not a JSON list; repair or delete it")
    existing = read_results(results_path, repair=True)

    scen = make_scenarios(n, seed=seed, duration=float(duration), distribution=distribution)
    ids = {s["index"]: s["id"] for s in scen}
    done: set[tuple[int, str]] = set()
    for row in existing:
        i = row["scenario_index"]
        if i in ids and ids[i] != row["scenario_id"]:
            raise ValueError(
                f"{results_path}: scenario {i} has id {row['scenario_id']} but this sweep draws {ids[i]}; "
                "the file was made with other settings; use another --out"
            )
        done.add((i, row["policy"]))
    tasks = [t if policy_options is None else {**t, "policy_options": policy_options[t["policy"]]}
             for t in make_tasks(scen, policies, seed=seed, duration=float(duration))
             if (t["scenario_index"], t["policy"]) not in done]
    n_skipped = len(policies) * n - len(tasks)
    if max_tasks is not None:
        tasks = tasks[:max_tasks]

    started = time.strftime("%Y-%m-%dT%H:%M:%S%z")
    created = old.get("created", started) if old is not None else started
    atomic_write_json(config_path, {**config, "scenarios_source": scenarios_source, "created": created,
                                    "updated": started, "versions": versions()})

    bar = None
    if progress and tasks:
        from tqdm import tqdm

        bar = tqdm(total=len(tasks), desc=f"sweep ({backend}, {workers} workers)", unit="run")
    timing = {"steps": 0, "tasks": 0, "task_wall_s": 0.0, "task_cpu_s": 0.0}

    def on_row(row: dict) -> None:
        append_csv_row(results_path, row, RESULT_COLUMNS)
        timing["steps"] += row["n_steps"] or 0
        timing["tasks"] += 1
        timing["task_wall_s"] += row["wall_s"]
        timing["task_cpu_s"] += row["cpu_s"]
        if bar is not None:
            bar.update(1)
        _test_hook_pause(timing["tasks"])

    t_start = time.perf_counter()
    single = None
    try:
        k = min(single_process_tasks, len(tasks))
        if k:
            _execute(tasks[:k], Executor(1, inline=False), on_row)
            # Rate from the tasks' own wall times (the pool start-up excluded), which can only
            # flatter the single process: the speed-up below is, if anything, an underestimate.
            single = {"tasks": k, "steps": timing["steps"], "wall_s": timing["task_wall_s"],
                      "cpu_s": timing["task_cpu_s"], "processes": 1}
        rest = tasks[k:]
        t_par = time.perf_counter()
        steps_before, cpu_before = timing["steps"], timing["task_cpu_s"]
        if rest:
            _execute(rest, Executor(workers, backend=backend, ray_address=ray_address if backend == "ray" else None,
                                    inline=False), on_row)
        parallel = {"tasks": len(rest), "steps": timing["steps"] - steps_before, "wall_s": time.perf_counter() - t_par,
                    "cpu_s": timing["task_cpu_s"] - cpu_before, "processes": workers}
    finally:
        if bar is not None:
            bar.close()
    wall = time.perf_counter() - t_start
    throughput = _throughput(timing["steps"], wall, backend=backend, workers=workers, single=single,
                             parallel=parallel, tasks=timing["tasks"])
    summary = {"out": str(out), "n_new": timing["tasks"], "n_skipped": n_skipped,
               "n_done": len(read_results(results_path)), "throughput": throughput}
    # The run log keeps every invocation's measured throughput.
    prev.append({"started": started, "policies": policies, "n": n, **{k: v for k, v in summary.items() if k != "out"}})
    atomic_write_json(runs_path, prev)
    if report:
        from .report import write_report

        kw = {} if success_rmse is None else {"success_rmse": success_rmse}
        summary["report"] = str(write_report(out, **kw))
    return summary


def _throughput(steps: int, wall: float, *, backend: str, workers: int, single: dict | None,
                parallel: dict, tasks: int) -> dict[str, Any]:
    """Measured closed-loop steps/s of this invocation (None where nothing ran).

    Per phase also ``steps_per_cpu_s`` (the cost of a step, independent of contention) and
    ``cpu_share`` = task CPU time / (wall time x processes): below 1 when the cores were
    shared with other work (or the pool was starting up).
    """
    def phase(d):
        ok = d and d["steps"] and d["wall_s"] > 0
        return {**d, "steps_per_s": d["steps"] / d["wall_s"] if ok else None,
                "steps_per_cpu_s": d["steps"] / d["cpu_s"] if ok and d["cpu_s"] > 0 else None,
                "cpu_share": d["cpu_s"] / (d["wall_s"] * d["processes"]) if ok else None}

    out = {"backend": backend, "workers": workers, "tasks": tasks, "env_steps": steps, "wall_s": wall,
           "steps_per_s": steps / wall if steps and wall > 0 else None, "parallel_phase": phase(parallel)}
    if single is not None:
        out["single_process"] = phase(single)
        if out["parallel_phase"]["steps_per_s"] and out["single_process"]["steps_per_s"]:
            out["speedup_parallel_over_single"] = out["parallel_phase"]["steps_per_s"] / out["single_process"]["steps_per_s"]
    return out

