"""``puma560 sweep``: Monte Carlo robustness sweeps over fault and disturbance scenarios.

Every policy runs one episode on each of ``n`` scenarios drawn from a documented
distribution (:data:`envs.scenarios.DEFAULT_DISTRIBUTION`, mirrored by
``benchmarks/scenarios_default.yaml``; a YAML file overrides any key).  The
scenario of index ``i`` is drawn with a generator seeded by ``(seed, i)`` only, so it
is the same for every policy, every backend, every worker count and every ``n``
(a sweep of 200 scenarios extends a sweep of 100).

Each (scenario, policy) pair is one task, run by :func:`run_task` in a worker:
``gym.make("Puma560-v0", duration=..., faults=..., disturbances=...)`` (friction (68)
stays on; the paper's load (69) is one of the scenario's disturbances), one episode
with the episode seed of the scenario (:func:`benchmarks.evaluate.evaluate`,
``record=False``), and its metrics (:func:`benchmarks.metrics.episode_metrics`).

Results
-------
``DIR/results.csv``, append-only, one row per (scenario, policy), written as each task
finishes (one fsynced line, :func:`benchmarks.io.append_csv_row`).  Columns
(:data:`RESULT_COLUMNS`):

==================  ======================================================================
scenario_index      index ``i`` of the scenario in the sweep (0-based)
scenario_id         :func:`envs.scenario_id` of the scenario spec (SHA-256 of canonical JSON)
policy              the policy name
seed                the sweep seed
episode_seed        the env reset seed of this scenario (from ``(seed, i)``)
duration_s          episode length, s
n_steps             control steps run (fewer than ``duration / control_dt`` if it diverged)
diverged            True if the simulation diverged (the env terminated the episode)
rmse_mean           mean over the joints of the per-joint RMSE, rad
rmse_1 .. rmse_3    RMSE of ``e = q - q_d`` per joint over the steps run, rad (the paper's E1-E3;
                    :func:`benchmarks.metrics.rmse`)
max_abs_error       largest ``|e_j|`` over the episode and the joints, rad
recovery_s          worst, over the fault onsets and joints, of the time after the onset until
                    ``|e_j|`` is back within its band for good (:mod:`benchmarks.metrics`: band
                    ``max(2 x pre-fault RMSE, 1 mrad)``, window up to the next onset), s;
                    empty without a fault or when not recovered
recovered           True/False with a fault (False if a joint is outside its band at the end of
                    a window, or the run diverged); empty without a fault
n_faults            number of actuator faults of the scenario
fault_types         their types, joined by ``+`` (empty without a fault)
scenario            the scenario spec as JSON: ``{"faults": [...], "disturbances": [...]}``
stable              the stability test of :func:`benchmarks.metrics.stability` (True/False; empty
                    when not evaluated); the scenario's sine disturbances and intermittent faults
                    are declared as forced lines (:func:`scenario_forcing_hz`)
limit_cycle         True/False (empty when not evaluated)
limit_cycle_amplitude, limit_cycle_frequency_hz
                    per joint (JSON lists): the dominant unforced oscillation, rad and Hz
peak_torque         per joint (JSON list), max |commanded torque|, N m
saturation_fraction per joint (JSON list), share of the steps at the env's torque limit
over_rating         True if a peak torque is above the PUMA's rated torque
rmse_windows        JSON ``{"pre_onset", "between_onsets", "post_onset", "last_5s"}`` of per-joint
                    RMSEs (null where empty), rad
wall_s              wall time of the task (env construction, episode and metrics), s
cpu_s               CPU time of the worker process over the task, s (``wall_s / cpu_s`` well
                    above 1 means the cores were shared with other work)
error               empty, or the error that ended the task (``"ValueError: action must be
                    finite ..."``, e.g. a policy that emitted NaN); then ``n_steps``,
                    ``diverged`` and the metric columns are empty, and the sweep goes on
==================  ======================================================================

Resume: a rerun reads ``results.csv``, skips every (scenario_index, policy) already
there (after checking that the stored ``scenario_id`` is the one it would draw, so a
changed seed, duration or distribution is refused instead of mixed in) and runs the
rest.  The file is read as whole CSV records: a trailing partial record (an
interruption mid-write, cut at any byte, however many lines it spans) is dropped with a
warning and removed from the file before anything is appended, and a repeated
(scenario_index, policy) is counted once (refused if its results differ).  An
interrupted sweep therefore loses only the tasks in flight.

One process at a time owns the output folder (:func:`benchmarks.io.output_lock`, a
``filelock`` lock on ``DIR/.puma560.lock``): the configuration check, the resume and
every write happen under it, and a second sweep into the same folder exits 2 at once.

Backends
--------
``local``: a :class:`concurrent.futures.ProcessPoolExecutor` (``forkserver`` start
method where available, else ``spawn``: never ``fork`` after MuJoCo is loaded), with a
tqdm progress bar (``workers=1`` is a pool of one).  ``ray``: the same
:func:`run_task` as Ray tasks, on ``ray.init(address)`` or a local Ray
(``pip install .[ray]``; on a cluster the package must be installed on every node).
Every worker runs with one BLAS/OpenMP thread (:data:`WORKER_ENV`), so both give
bit-identical metrics for the same seed, whatever the worker count.  (In a process with
multi-threaded OpenBLAS the same episode can differ in the last bits.)

Throughput
----------
``closed-loop env steps/s`` over the whole sweep (all tasks run by this invocation,
divided by its wall time, pool start-up included).  With ``single_process_tasks=k``
the first ``k`` tasks run first on one worker process, which measures the
single-process rate in the same run; :func:`sweep_throughput` times the same task set
with 1 and with K workers.
"""

from __future__ import annotations

import argparse
import contextlib
import difflib
import json
import math
import os
import time
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from .sweep_results import (  # noqa: F401  (re-exported: the sweep's public names)
    _JSON_COLUMNS,
    _METRIC_COLUMNS,
    DETERMINISTIC_COLUMNS,
    ENV_ID,
    N_JOINTS,
    RESULT_COLUMNS,
    ResultsRepairWarning,
    read_results,
)

HELP = "Monte Carlo robustness sweep of policies over fault/disturbance scenarios (local pool or Ray)"

__all__ = [
    "ENV_ID",
    "RESULT_COLUMNS",
    "DEFAULT_SCENARIOS_PATH",
    "load_distribution",
    "make_scenarios",
    "make_tasks",
    "run_task",
    "run_sweep",
    "read_results",
    "sweep_throughput",
    "add_arguments",
    "main",
]

DEFAULT_SCENARIOS_PATH = Path(__file__).resolve().with_name("scenarios_default.yaml")

_CONFIG_NAME = "sweep.json"
_RESULTS_NAME = "results.csv"


# --------------------------------------------------------------------------- scenarios


class _UniqueKeyLoader:
    """Builds a yaml SafeLoader subclass that rejects duplicate keys (PyYAML keeps the last silently)."""

    _cls = None

    @classmethod
    def get(cls):
        if cls._cls is None:
            import yaml

            class Loader(yaml.SafeLoader):
                pass

            def construct_mapping(loader, node, deep=False):
                seen = set()
                for key_node, _ in node.value:
                    key = loader.construct_object(key_node, deep=deep)
                    if key in seen:
                        raise ValueError(
                            f"duplicate key {key!r} (line {key_node.start_mark.line + 1}); give each key once"
                        )
                    seen.add(key)
                return yaml.SafeLoader.construct_mapping(loader, node, deep=deep)

            Loader.add_constructor(yaml.resolver.BaseResolver.DEFAULT_MAPPING_TAG, construct_mapping)
            cls._cls = Loader
        return cls._cls


def load_distribution(path: str | os.PathLike | None) -> dict[str, Any]:
    """Read a scenario-distribution YAML file and validate it.

    Parameters
    ----------
    path : path or None
        A YAML mapping of overrides of :data:`envs.scenarios.DEFAULT_DISTRIBUTION`
        (any subset of its keys).  None: the documented defaults
        (``benchmarks/scenarios_default.yaml``).

    Returns
    -------
    dict
        The full validated distribution (defaults merged with the file).

    Raises
    ------
    ValueError
        Unreadable or non-YAML file, a top level that is not a mapping, a duplicate,
        non-string, empty or unknown key, or a value the sampler rejects; the message
        names the file and the key.
    """
    import yaml

    from puma560.envs.scenarios import DEFAULT_DISTRIBUTION, ScenarioSampler

    path = DEFAULT_SCENARIOS_PATH if path is None else Path(path)
    try:
        text = Path(path).read_text(encoding="utf-8")
    except OSError as exc:
        raise ValueError(f"--scenarios: cannot read {path}: {exc.strerror or exc}") from None
    try:
        data = yaml.load(text, Loader=_UniqueKeyLoader.get())  # noqa: S506 - a SafeLoader subclass
    except yaml.YAMLError as exc:
        raise ValueError(f"scenario file {path}: not valid YAML: {exc}") from None
    except ValueError as exc:
        raise ValueError(f"scenario file {path}: {exc}") from None
    if data is None:
        data = {}
    if not isinstance(data, Mapping):
        raise ValueError(
            f"scenario file {path}: the top level must be a mapping of distribution keys "
            f"(allowed: {sorted(DEFAULT_DISTRIBUTION)}), got {type(data).__name__}"
        )
    for key, value in data.items():
        if not isinstance(key, str):
            raise ValueError(f"scenario file {path}: key {key!r} must be a string; allowed: {sorted(DEFAULT_DISTRIBUTION)}")
        if key not in DEFAULT_DISTRIBUTION:
            close = difflib.get_close_matches(key, list(DEFAULT_DISTRIBUTION), n=1)
            hint = f" (did you mean {close[0]!r}?)" if close else ""
            raise ValueError(
                f"scenario file {path}: unknown key {key!r}{hint}; allowed: {sorted(DEFAULT_DISTRIBUTION)}"
            )
        if value is None:
            raise ValueError(f"scenario file {path}: {key} has no value (give {DEFAULT_DISTRIBUTION[key]!r} or similar)")
    try:
        sampler = ScenarioSampler(dict(data))
    except ValueError as exc:
        raise ValueError(f"scenario file {path}: {exc}") from None
    return sampler.distribution


def _scenario_seeds(seed: int, index: int) -> tuple[np.random.SeedSequence, int]:
    """(sampler seed sequence, env reset seed) of scenario ``index``: a function of (seed, index) only."""
    root = np.random.SeedSequence(entropy=int(seed), spawn_key=(int(index),))
    draw, episode = root.spawn(2)
    return draw, int(episode.generate_state(1, dtype=np.uint32)[0])


def make_scenarios(n: int, *, seed: int, duration: float, distribution: Mapping[str, Any] | None = None,
                   start: int = 0) -> list[dict[str, Any]]:
    """Scenarios ``start .. start + n - 1`` of a sweep.

    Scenario ``i`` is drawn by ``envs.ScenarioSampler(distribution).sample`` with a
    generator seeded by ``(seed, i)`` alone.

    Returns
    -------
    list of dict
        ``{"index", "id", "spec", "episode_seed"}`` with ``spec = {"faults": [...],
        "disturbances": [...]}`` and ``id = envs.scenario_id(spec)``.
    """
    from puma560.envs.scenarios import ScenarioSampler, scenario_id

    _check_int(n, "n", lo=0)
    _check_int(seed, "seed", lo=0)
    sampler = ScenarioSampler(distribution)
    out = []
    for i in range(start, start + n):
        draw, episode_seed = _scenario_seeds(seed, i)
        spec = sampler.sample(np.random.default_rng(draw), duration=float(duration), active_joints=N_JOINTS)
        out.append({"index": i, "id": scenario_id(spec), "spec": spec, "episode_seed": episode_seed})
    return out


def make_tasks(scenarios: Sequence[Mapping[str, Any]], policies: Sequence[str], *, seed: int,
               duration: float) -> list[dict[str, Any]]:
    """One task per (scenario, policy), scenario-major (every policy of scenario 0 first)."""
    return [
        {"scenario_index": s["index"], "scenario_id": s["id"], "scenario": s["spec"], "episode_seed": s["episode_seed"],
         "policy": p, "seed": int(seed), "duration": float(duration)}
        for s in scenarios for p in policies
    ]


# --------------------------------------------------------------------------- one task


def _make_env(scenario: Mapping[str, Any], duration: float):
    import gymnasium as gym

    from puma560 import envs  # noqa: F401 - registers the ids

    return gym.make(ENV_ID, duration=float(duration), faults=list(scenario["faults"]),
                    disturbances=list(scenario["disturbances"]))


def _make_policy(name: str, env, options: Mapping[str, Any] | None = None):
    from puma560.benchmarks.policies import load_policy

    options = options or {}
    return load_policy(name, env, params=options.get("params", "paper"), policy_kwargs=options.get("policy_kwargs"))


def _fault_onsets(scenario: Mapping[str, Any]) -> list[float]:
    """Distinct onsets of the scenario's faults, s (from the spec, so an intermittent
    fault's later windows are not counted as new faults)."""
    return sorted({float(f.get("onset", 0.0) or 0.0) for f in scenario["faults"]})


def scenario_forcing_hz(scenario: Mapping[str, Any]) -> list[float]:
    """Forced lines of a scenario beyond the reference (70) and the load (69), Hz: each sine
    disturbance's frequency, and ``k / period`` (k = 1..10) of each intermittent fault (a
    periodic on/off window)."""
    from puma560.benchmarks.metrics import FORCED_HARMONICS
    from puma560.envs.effects import forcing_hz

    return forcing_hz(scenario, FORCED_HARMONICS)  # each type's lines (envs.effects)


def scenario_recovery(metrics: Mapping[str, Any]) -> tuple[float | None, bool | None]:
    """(recovery_s, recovered) of a scenario from :func:`benchmarks.metrics.episode_metrics`.

    ``recovery_s`` is the worst, over the fault onsets and the joints, of the metrics'
    recovery time (the time after an onset until ``|e_j|`` is back within its band for
    good; band ``max(2 x pre-fault RMSE, 1 mrad)``, see :mod:`benchmarks.metrics`).
    ``(None, None)`` without a fault; ``(None, False)`` if some joint did not recover
    before the next onset or the end, or the run diverged.
    """
    faults = metrics["faults"]
    if not faults:
        return None, None
    times = [x for f in faults for x in f["recovery_s"]]
    if metrics["diverged"] or any(x is None for x in times):
        return None, False
    return float(max(times)), True


def run_task(task: Mapping[str, Any]) -> dict[str, Any]:
    """Run one (scenario, policy) task and return its results row (see :data:`RESULT_COLUMNS`).

    A plain module-level function of plain data, so the local pool and Ray run the
    very same code.
    """
    from puma560.benchmarks.evaluate import evaluate
    from puma560.benchmarks.metrics import episode_metrics

    t0, c0 = time.perf_counter(), time.process_time()
    scenario = task["scenario"]
    env = _make_env(scenario, task["duration"])
    error = None
    try:
        policy = _make_policy(task["policy"], env, task.get("policy_options"))
        result = evaluate(policy, env, seed=int(task["episode_seed"]), record=False, policy_name=task["policy"])
    except Exception as exc:  # noqa: BLE001 - e.g. a policy that emits NaN: recorded in its row, the sweep goes on
        error = f"{type(exc).__name__}: {exc}".replace("\n", " ")[:500]
    finally:
        env.close()
    row = {
        "scenario_index": int(task["scenario_index"]),
        "scenario_id": task["scenario_id"],
        "policy": task["policy"],
        "seed": int(task["seed"]),
        "episode_seed": int(task["episode_seed"]),
        "duration_s": float(task["duration"]),
        **dict.fromkeys(("n_steps", "diverged", "rmse_mean", *(f"rmse_{j + 1}" for j in range(N_JOINTS)),
                         "max_abs_error", "recovery_s", "recovered")),
        "n_faults": len(scenario["faults"]),
        "fault_types": "+".join(f["type"] for f in scenario["faults"]),
        "scenario": json.dumps(scenario, sort_keys=True, separators=(",", ":")),
        **dict.fromkeys(("stable", "limit_cycle", *_JSON_COLUMNS, "over_rating")),
        "error": error,
    }
    if error is None:
        m = episode_metrics(result, fault_onsets=_fault_onsets(scenario), forcing_hz=scenario_forcing_hz(scenario))
        recovery_s, recovered = scenario_recovery(m)
        row.update({
            "stable": m["stable"],
            "limit_cycle": m["limit_cycle"],
            **{k: m[k] for k in _JSON_COLUMNS},
            "over_rating": m["over_rating"],
            "n_steps": int(m["steps"]),
            "diverged": bool(m["diverged"]),
            "rmse_mean": m["rmse_mean"],
            **{f"rmse_{j + 1}": float(m["rmse"][j]) for j in range(N_JOINTS)},
            "max_abs_error": float(max(m["max_abs_error"])),
            "recovery_s": recovery_s,
            "recovered": recovered,
        })
    row["wall_s"] = time.perf_counter() - t0
    row["cpu_s"] = time.process_time() - c0
    return row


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


# --------------------------------------------------------------------------- backends


#: Set in every worker before numpy loads: one BLAS/OpenMP thread per worker (the workers
#: are the parallelism), and the same thread count everywhere, because OpenBLAS's threaded
#: kernels sum in an order that depends on the thread count, which changes results in the
#: last bits (measured: the controllers' nominal-model fit).  This is what makes the
#: backends bit-identical.
WORKER_ENV = {"OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}

_forkserver_ours = False


def _worker_init(counter=None, workers: int = 1) -> None:
    """Per worker process: one torch thread and, where the OS allows, a core of its own.

    ``counter`` (a shared ``multiprocessing.Value``) numbers the workers 0, 1, ...; when
    there are no more workers than usable cores, worker ``i`` is pinned to the ``i``-th.
    Measured on this 2-core VM with two CPU-bound processes: unpinned, each got about
    89 % of a core (the scheduler moves and interleaves them); pinned, about 98 %.
    """
    import sys

    if "torch" in sys.modules:
        sys.modules["torch"].set_num_threads(1)
    if counter is not None and hasattr(os, "sched_setaffinity"):
        with counter.get_lock():
            index = counter.value
            counter.value += 1
        cpus = sorted(os.sched_getaffinity(0))
        if workers <= len(cpus):
            with contextlib.suppress(OSError):
                os.sched_setaffinity(0, {cpus[index % len(cpus)]})


@contextlib.contextmanager
def _worker_environment():
    """``os.environ`` with :data:`WORKER_ENV` while worker processes are started."""
    saved = {k: os.environ.get(k) for k in WORKER_ENV}
    os.environ.update(WORKER_ENV)
    try:
        yield
    finally:
        for k, v in saved.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v


def _local_context():
    """``forkserver`` (preloaded with the sweep's modules) or ``spawn``; never ``fork``.

    A fork server that someone else started may have loaded numpy with other thread
    settings, so then ``spawn`` is used.
    """
    import multiprocessing as mp
    from multiprocessing import forkserver

    global _forkserver_ours
    if "forkserver" in mp.get_all_start_methods():
        running = getattr(getattr(forkserver, "_forkserver", None), "_forkserver_pid", None) is not None
        if not running or _forkserver_ours:
            ctx = mp.get_context("forkserver")
            # The fork server imports these once; every worker forks from it, already loaded
            # (worker_preload also loads the compiled controller step).
            ctx.set_forkserver_preload(["puma560.benchmarks.sweep", "puma560.benchmarks.evaluate", "puma560.benchmarks.metrics",
                                        "puma560.benchmarks.policies", "puma560.envs", "puma560.controllers",
                                        "puma560.benchmarks.worker_preload"])
            _forkserver_ours = True
            return ctx
    return mp.get_context("spawn")


#: Relative cost of a closed-loop step per policy, for scheduling only (never for results):
#: the single-env ``predict`` cost in µs from ``puma560 perf``, rounded.  A policy not listed
#: (a trained SB3 model: a network forward pass per step) counts as the most expensive.
RELATIVE_STEP_COST = {"pid_joint": 12, "pid": 25, "ctc": 25, "nftsmc": 45, "ismc": 40, "fismc": 80,
                      "fismc_do": 90, "afismc_do": 100}


def _longest_first(tasks: list[dict]) -> list[dict]:
    """``tasks`` in descending order of their expected cost (stable for ties).

    Longest-processing-time-first scheduling: with the long tasks started first, the
    workers run out of work at nearly the same time instead of one of them finishing a
    long task alone at the end.  The order of the rows in ``results.csv`` is the order
    of completion in any case; nothing else depends on it.
    """
    top = max(RELATIVE_STEP_COST.values()) * 2
    return sorted(tasks, key=lambda t: -t["duration"] * RELATIVE_STEP_COST.get(t["policy"], top))


def _run_local(tasks: list[dict], workers: int, on_row) -> None:
    """Run ``tasks`` on a pool of ``workers`` processes (also for 1: the same process set-up)."""
    from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait

    tasks = _longest_first(tasks)

    with _worker_environment():
        ctx = _local_context()
        pool = ProcessPoolExecutor(max_workers=workers, mp_context=ctx, initializer=_worker_init,
                                   initargs=(ctx.Value("i", 0), workers))
        try:
            # At most 2 tasks per worker queued: an interruption loses only those in flight.
            pending: set = set()
            it = iter(tasks)
            for task in it:
                pending.add(pool.submit(run_task, task))
                if len(pending) >= 2 * workers:
                    break
            while pending:
                done, pending = wait(pending, return_when=FIRST_COMPLETED)
                for fut in done:
                    on_row(fut.result())
                    task = next(it, None)
                    if task is not None:
                        pending.add(pool.submit(run_task, task))
        except BaseException:
            # Interrupted (Ctrl-C) or a task failed: stop now; the rows already written
            # stay, only the tasks in flight are lost.
            for proc in list(getattr(pool, "_processes", {}).values()):
                with contextlib.suppress(Exception):
                    proc.terminate()
            pool.shutdown(wait=False, cancel_futures=True)
            raise
        pool.shutdown(wait=True)


def _run_ray(tasks: list[dict], workers: int, address: str | None, on_row) -> None:
    try:
        import ray
    except ModuleNotFoundError:
        raise ValueError("--backend ray needs Ray: pip install '.[ray]' (or pip install 'ray>=2.30')") from None
    started = False
    if not ray.is_initialized():
        runtime_env = {"env_vars": dict(WORKER_ENV)}
        if address:
            ray.init(address=address, log_to_driver=False, runtime_env=runtime_env)
        else:
            ray.init(num_cpus=workers, include_dashboard=False, log_to_driver=False, runtime_env=runtime_env)
        started = True
    try:
        remote = ray.remote(num_cpus=1, max_retries=0)(run_task)
        pending = [remote.remote(t) for t in _longest_first(tasks)]
        try:
            while pending:
                done, pending = ray.wait(pending, num_returns=1)
                on_row(ray.get(done[0]))
        except BaseException:
            for ref in pending:
                with contextlib.suppress(Exception):
                    ray.cancel(ref, force=True)
            raise
    finally:
        if started:
            ray.shutdown()


# --------------------------------------------------------------------------- the sweep


def _check_int(value: Any, name: str, *, lo: int) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < lo:
        raise ValueError(f"{name} must be an integer >= {lo}, got {value!r}")
    return int(value)


def _check_policies(policies: Sequence[str] | str, duration: float,
                    options: Mapping[str, Mapping[str, Any]] | None = None) -> list[str]:
    if isinstance(policies, str):
        policies = [p.strip() for p in policies.split(",")]
    policies = [p for p in policies if p]
    if not policies:
        raise ValueError("policies must name at least one policy (e.g. --policies pid,afismc_do)")
    if len(set(policies)) != len(policies):
        raise ValueError(f"policies must not repeat a name, got {policies}")
    env = _make_env({"faults": [], "disturbances": []}, duration)
    try:
        for p in policies:  # fail here, with the list of names, not inside a worker
            _make_policy(p, env, (options or {}).get(p))
    finally:
        env.close()
    return list(policies)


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
        Write the summary report and figures (:mod:`benchmarks.sweep_report`).
    success_rmse : float, optional
        Success threshold on ``rmse_mean`` for the report, rad (default
        :data:`benchmarks.sweep_report.SUCCESS_RMSE`, 0.05).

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
    n = _check_int(n, "n", lo=1)
    seed = _check_int(seed, "seed", lo=0)
    if isinstance(duration, bool) or not isinstance(duration, (int, float)) or not (math.isfinite(duration) and duration > 0):
        raise ValueError(f"duration must be a positive number of seconds, got {duration!r}")
    if backend not in ("local", "ray"):
        raise ValueError(f"backend must be 'local' or 'ray', got {backend!r}")
    workers = _check_int((os.cpu_count() or 1) if workers is None else workers, "workers", lo=1)
    single_process_tasks = _check_int(single_process_tasks, "single_process_tasks", lo=0)
    if max_tasks is not None:
        max_tasks = _check_int(max_tasks, "max_tasks", lo=0)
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
    policies = _check_policies(policies, float(duration), policy_options)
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
            _run_local(tasks[:k], 1, on_row)
            # Rate from the tasks' own wall times (the pool start-up excluded), which can only
            # flatter the single process: the speed-up below is, if anything, an underestimate.
            single = {"tasks": k, "steps": timing["steps"], "wall_s": timing["task_wall_s"],
                      "cpu_s": timing["task_cpu_s"], "processes": 1}
        rest = tasks[k:]
        t_par = time.perf_counter()
        steps_before, cpu_before = timing["steps"], timing["task_cpu_s"]
        if rest:
            if backend == "local":
                _run_local(rest, workers, on_row)
            else:
                _run_ray(rest, workers, ray_address, on_row)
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
        from puma560.benchmarks.sweep_report import write_report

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
        ``identical`` (the two sweeps' metrics are equal), ``target_1_7x_met`` (only
        meaningful with 2 workers on 2 idle cores).
    """
    import tempfile

    workers = _check_int((os.cpu_count() or 1) if workers is None else workers, "workers", lo=1)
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
            "identical": identical, "target_1_7x_met": bool(sk / s1 >= 1.7)}


# --------------------------------------------------------------------------- CLI


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--policies", required=True,
                        help="comma-separated policy specs, e.g. pid,nftsmc,afismc_do or examples.my_controller:make")
    from .policies import add_policy_options

    add_policy_options(parser)
    parser.add_argument("--n", type=int, required=True, help="number of scenarios")
    parser.add_argument("--scenarios", help="YAML distribution overrides (default: benchmarks/scenarios_default.yaml)")
    parser.add_argument("--duration", type=float, default=10.0, help="episode length, s (default 10)")
    parser.add_argument("--seed", type=int, default=0, help="sweep seed (default 0)")
    parser.add_argument("--backend", choices=("local", "ray"), default="local", help="process pool or Ray (default local)")
    parser.add_argument("--ray-address", help="address of a running Ray cluster (default: start a local Ray)")
    parser.add_argument("--workers", type=int, help="worker processes / local Ray CPUs (default: all cores)")
    parser.add_argument("--out", default="results/sweep", help="output folder (default results/sweep)")
    parser.add_argument("--single-process-tasks", type=int, default=None,
                        help="run this many tasks on one process first to measure the single-process rate "
                             "(default: one per policy when workers > 1)")
    parser.add_argument("--success-rmse", type=float, default=None,
                        help="success threshold on the mean joint RMSE, rad (default 0.05)")
    from .cli import add_progress_argument

    add_progress_argument(parser, default=True)


def _policy_args(args: argparse.Namespace) -> dict[str, Any]:
    from .policies import policy_options

    params, kwargs = policy_options(args)
    return {"params": params, "policy_kwargs": kwargs}


def main(args: argparse.Namespace) -> int:
    workers = args.workers if args.workers is not None else (os.cpu_count() or 1)
    single = args.single_process_tasks
    if single is None:
        single = len([p for p in args.policies.split(",") if p.strip()]) if workers > 1 else 0
    try:
        summary = run_sweep(args.policies, args.n, out=args.out, scenarios=args.scenarios, duration=args.duration,
                            seed=args.seed, backend=args.backend, workers=workers, ray_address=args.ray_address,
                            single_process_tasks=single, progress=args.progress,
                            success_rmse=args.success_rmse, **_policy_args(args))
    except KeyboardInterrupt:
        import sys

        print(f"puma560 sweep: interrupted; the finished runs are in {args.out}/results.csv, "
              "rerun the same command to resume", file=sys.stderr)
        return 130
    tp = summary["throughput"]
    print(f"{summary['n_new']} runs done now, {summary['n_skipped']} skipped (already in {args.out}/results.csv)")
    if tp["steps_per_s"]:
        line = f"throughput: {tp['steps_per_s']:,.0f} closed-loop steps/s over the sweep ({tp['backend']}, {tp['workers']} workers)"
        if "speedup_parallel_over_single" in tp:
            line += (f"; single process {tp['single_process']['steps_per_s']:,.0f} steps/s, parallel phase "
                     f"{tp['parallel_phase']['steps_per_s']:,.0f} steps/s = {tp['speedup_parallel_over_single']:.2f}x")
        print(line)
    print(f"report: {summary['report']}")
    return 0
