"""One run description (:class:`RunSpec`) and one executor (:class:`Executor`) for every
command of ``benchmarks/`` that runs episodes: ``paper``, ``sweep``, ``tune``,
``sensitivity``, ``validate``, ``video`` and the paper's report sections.

A run
-----
:class:`RunSpec` is one closed-loop episode as plain, validated data: the env id and its
keyword arguments, the policy spec (:mod:`benchmarks.policies`) with its parameter set and
overrides, the env reset seed, the episode length (s) and the actuator mode (the env's
``action_limits``: ``"generous"``, the paper's setting, or ``"puma"``, the rated torques).
It is frozen, checked at construction (ValueError naming the field and what is allowed)
and round-trips through JSON (:meth:`RunSpec.to_json`, :meth:`RunSpec.from_json`).

The executor
------------
:meth:`Executor.run` runs a list of specs and returns one :class:`RunOutcome` per spec,
**in input order**, whatever the worker count, the backend or the order of completion.
Runs of the same env configuration (everything but the scenario's ``faults`` and
``disturbances``) and the same built-in controller with the same parameters are grouped
(at most ``batch_size`` per group) and run through one batched policy,
:func:`benchmarks.evaluate.evaluate_batch`: by default only the controllers whose batched
results equal one :func:`benchmarks.evaluate.evaluate` per run bit for bit
(:data:`EXACT_BATCH_POLICIES`); when errors are kept, a group that fails is rerun one run
at a time, so that an error belongs to its own run.  ``reduce(spec, result)`` (a
module-level function) turns each :class:`benchmarks.evaluate.EpisodeResult` into what the
caller keeps, in the worker, so that only that small value crosses the process boundary.

:meth:`Executor.map` runs ``fn(item)`` for each item on the same pools, for work that is not
a single run (``puma560 tune``'s whole studies, the video's recorded episodes, the paper's
traced runs).

Backends
--------
``local`` with ``workers == 1`` and ``inline`` (the default for one worker): in the calling
process.  Otherwise a :class:`concurrent.futures.ProcessPoolExecutor` whose workers are
started by a ``forkserver`` preloaded with the benchmark's modules (or ``spawn`` where there
is none, or another one is already running; never ``fork`` once MuJoCo is loaded), each
with one BLAS/OpenMP thread (:data:`WORKER_ENV`, set before numpy loads in the worker),
one torch thread, ``SIGINT`` ignored (the parent stops them) and, with no more workers than
usable cores, a core of its own.  At most ``2 x workers`` items are queued, so an
interruption loses only the items in flight.  ``ray``: the same functions as Ray tasks on
``ray.init(address)`` or a local Ray of ``workers`` CPUs (``pip install .[ray]``), with
:data:`WORKER_ENV` as the runtime environment.

Determinism: every result is a function of its item (spec) alone (with ``batch="all"``, of
its group, which depends on the specs and ``batch_size``, never on the workers); with one
BLAS thread in every worker the backends and worker counts give bit-identical results
(``tests/benchmarks/test_executor.py``).
"""

from __future__ import annotations

import contextlib
import json
import math
import os
import time
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import asdict, dataclass, field, fields
from typing import Any

__all__ = ["RunSpec", "RunOutcome", "Executor", "WORKER_ENV", "ACTUATOR_MODES", "EXACT_BATCH_POLICIES", "run_one",
           "build_env", "build_policy"]

#: Set in every worker before numpy loads: one BLAS/OpenMP thread per worker (the workers
#: are the parallelism), and the same thread count everywhere, because OpenBLAS's threaded
#: kernels sum in an order that depends on the thread count, which changes results in the
#: last bits (measured: the controllers' nominal-model fit).  This is what makes the
#: backends bit-identical.
WORKER_ENV = {"OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}

#: The env's named actuator modes (``Puma560Env(action_limits=...)``).
ACTUATOR_MODES = ("generous", "puma")

#: Controllers whose batched ``predict`` gives each row the bits of an unbatched call, for any
#: batch size (each row is its own compiled kernel call).  The others (PID, CTC, NFTSMC,
#: ISMC) go through numpy products of the whole batch (the nominal model's
#: ``NominalModel.fast``: ``q @ freq`` is a BLAS gemm for 3 or more rows, a gemv for one),
#: which sum in another order for another batch size: their runs are batched only with
#: ``batch="all"`` (``puma560 tune`` and ``validate``, whose numbers are defined by their
#: fixed batches).  ``tests/benchmarks/test_executor.py`` checks the list.
EXACT_BATCH_POLICIES = frozenset({"pid_joint", "fismc", "fismc_do", "afismc_do"})

#: Scenario keys of the env kwargs: runs that differ only in these share one batched policy.
_SCENARIO_KEYS = ("faults", "disturbances")

#: Relative cost of a closed-loop step per policy, for scheduling only (never for results):
#: the single-env ``predict`` cost in µs from ``puma560 perf``, rounded.  A policy not listed
#: (a trained SB3 model: a network forward pass per step) counts as the most expensive.
RELATIVE_STEP_COST = {"pid_joint": 12, "pid": 25, "ctc": 25, "nftsmc": 45, "ismc": 40, "fismc": 80,
                      "fismc_do": 90, "afismc_do": 100}


# --------------------------------------------------------------------------- the run description


def _jsonable(value: Any, name: str) -> Any:
    """``value`` as plain JSON data (a deep copy), or ValueError naming ``name``."""
    try:
        text = json.dumps(value, sort_keys=True, allow_nan=False)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{name} must be plain JSON data (dicts, lists, strings, finite numbers), "
                         f"found {value!r}: {exc}") from None
    return json.loads(text)


@dataclass(frozen=True)
class RunSpec:
    """One closed-loop episode, as data.

    Attributes
    ----------
    env_id : str
        A registered env id (``"Puma560-v0"``, ``"Puma560Fault-v0"``, ...).
    policy : str
        A policy spec (:func:`benchmarks.policies.load_policy`): a controller name, a shipped
        RL policy, a ``.zip`` path or ``package.module:factory``.
    duration : float
        Episode length, s (> 0); the env's ``duration``.
    seed : int
        The env reset seed (>= 0).
    env_kwargs : dict
        Further keyword arguments of the env (plain JSON data; not ``duration`` or
        ``action_limits``, which have their own fields).
    params : str or dict
        The policy's parameter set (``"paper"``: Table I; ``"tuned"``, ``"tuned_puma"``) or a
        dict of values.
    policy_kwargs : dict
        Overrides on top of ``params``.
    actuator_mode : {"generous", "puma"} or None
        The env's ``action_limits``; None leaves the env's default (``"generous"``).

    The dict fields are stored as deep copies; treat them as read-only.
    """

    env_id: str
    policy: str
    duration: float
    seed: int = 0
    env_kwargs: dict[str, Any] = field(default_factory=dict)
    params: str | dict[str, Any] = "paper"
    policy_kwargs: dict[str, Any] = field(default_factory=dict)
    actuator_mode: str | None = None

    def __post_init__(self) -> None:
        put = object.__setattr__
        if not isinstance(self.env_id, str) or not self.env_id:
            raise ValueError(f"RunSpec.env_id must be a registered env id such as 'Puma560-v0', found {self.env_id!r}")
        if not isinstance(self.policy, str) or not self.policy:
            raise ValueError("RunSpec.policy must be a policy spec (a controller name, a shipped RL policy, a .zip "
                             f"path or 'package.module:factory'), found {self.policy!r}")
        d = self.duration
        if isinstance(d, bool) or not isinstance(d, (int, float)) or not (math.isfinite(d) and d > 0):
            raise ValueError(f"RunSpec.duration must be a positive number of seconds, found {d!r}")
        put(self, "duration", float(d))
        s = self.seed
        if isinstance(s, bool) or not isinstance(s, int) and not _is_np_int(s) or int(s) < 0:
            raise ValueError(f"RunSpec.seed must be an integer >= 0, found {s!r}")
        put(self, "seed", int(s))
        if not isinstance(self.env_kwargs, Mapping):
            raise ValueError(f"RunSpec.env_kwargs must be a dict of env arguments, found {self.env_kwargs!r}")
        kwargs = _jsonable(dict(self.env_kwargs), "RunSpec.env_kwargs")
        for key, own in (("duration", "duration"), ("action_limits", "actuator_mode")):
            if key in kwargs:
                raise ValueError(f"RunSpec.env_kwargs must not hold {key!r}: give it as RunSpec.{own}")
        put(self, "env_kwargs", kwargs)
        if isinstance(self.params, Mapping):
            put(self, "params", _jsonable(dict(self.params), "RunSpec.params"))
        elif not isinstance(self.params, str) or not self.params:
            raise ValueError(f"RunSpec.params must be a parameter-set name ('paper', 'tuned', 'tuned_puma') or a "
                             f"dict of values, found {self.params!r}")
        if not isinstance(self.policy_kwargs, Mapping):
            raise ValueError(f"RunSpec.policy_kwargs must be a dict of parameter overrides, found {self.policy_kwargs!r}")
        put(self, "policy_kwargs", _jsonable(dict(self.policy_kwargs), "RunSpec.policy_kwargs"))
        from .policies import check_policy_spec

        check_policy_spec(self.policy)
        if self.actuator_mode is not None and self.actuator_mode not in ACTUATOR_MODES:
            raise ValueError(f"RunSpec.actuator_mode must be one of {list(ACTUATOR_MODES)} or None, "
                             f"found {self.actuator_mode!r}")

    # ------------------------------------------------------------ JSON

    def to_dict(self) -> dict[str, Any]:
        """The fields as plain JSON data."""
        return json.loads(json.dumps(asdict(self)))

    def to_json(self) -> str:
        """Canonical JSON (sorted keys, no spaces): equal specs give equal text."""
        return json.dumps(self.to_dict(), sort_keys=True, separators=(",", ":"))

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> RunSpec:
        """The spec of :meth:`to_dict`; ValueError on an unknown or missing field."""
        if not isinstance(data, Mapping):
            raise ValueError(f"a RunSpec must be a JSON object, found {type(data).__name__}")
        names = [f.name for f in fields(cls)]
        unknown = sorted(set(data) - set(names))
        if unknown:
            raise ValueError(f"RunSpec: unknown field(s) {unknown}; allowed: {names}")
        missing = [n for n in ("env_id", "policy", "duration") if n not in data]
        if missing:
            raise ValueError(f"RunSpec: missing field(s) {missing}")
        return cls(**dict(data))

    @classmethod
    def from_json(cls, text: str) -> RunSpec:
        try:
            data = json.loads(text)
        except ValueError as exc:
            raise ValueError(f"RunSpec: not valid JSON: {exc}") from None
        return cls.from_dict(data)

    def __hash__(self) -> int:
        return hash(self.to_json())

    # ------------------------------------------------------------ derived

    def env_config(self) -> dict[str, Any]:
        """The env's keyword arguments: ``env_kwargs`` with ``duration`` and ``action_limits``."""
        out = {**self.env_kwargs, "duration": self.duration}
        if self.actuator_mode is not None:
            out["action_limits"] = self.actuator_mode
        return out

    def batch_key(self) -> str:
        """Runs with equal keys can share one batched policy: the same env configuration
        apart from the scenario (``faults``, ``disturbances``), the same policy and parameters."""
        env = {k: v for k, v in self.env_kwargs.items() if k not in _SCENARIO_KEYS}
        return json.dumps([self.env_id, env, self.actuator_mode, self.policy, self.params, self.policy_kwargs],
                          sort_keys=True, separators=(",", ":"))

    def cost(self) -> float:
        """Expected relative cost, for scheduling only (longest first)."""
        top = max(RELATIVE_STEP_COST.values()) * 2
        return self.duration * RELATIVE_STEP_COST.get(self.policy, top)


def _is_np_int(x: Any) -> bool:
    import numpy as np

    return isinstance(x, np.integer)


@dataclass
class RunOutcome:
    """What a run gave back: ``value`` (``reduce(spec, result)``, or the EpisodeResult), or
    ``error`` (``"ValueError: ..."``, one line) when the executor was asked to keep errors.
    ``wall_s`` / ``cpu_s``: wall and worker CPU time of the run, env construction and
    ``reduce`` included, s (a batched group's times shared equally among its runs)."""

    value: Any
    error: str | None
    wall_s: float
    cpu_s: float


# --------------------------------------------------------------------------- one run, one group


def build_env(spec: RunSpec):
    """The env of ``spec`` (:func:`benchmarks.evaluate.make_env`)."""
    from .evaluate import make_env

    return make_env(spec.env_id, spec.env_config())


def build_policy(spec: RunSpec, env: Any):
    """The policy of ``spec`` for ``env`` (:func:`benchmarks.policies.load_policy`)."""
    from .policies import load_policy

    return load_policy(spec.policy, env, params=spec.params, policy_kwargs=dict(spec.policy_kwargs) or None)


def _error_text(exc: BaseException) -> str:
    return f"{type(exc).__name__}: {exc}".replace("\n", " ")[:500]


def run_one(spec: RunSpec, *, record: bool = False):
    """One episode of ``spec`` (:func:`benchmarks.evaluate.evaluate`): its EpisodeResult."""
    from .evaluate import evaluate

    env = build_env(spec)
    try:
        policy = build_policy(spec, env)
        return evaluate(policy, env, seed=spec.seed, record=record, policy_name=spec.policy)
    finally:
        env.close()


def _run_batch(specs: Sequence[RunSpec]):
    from .evaluate import evaluate_batch

    envs = []
    try:
        for s in specs:
            envs.append(build_env(s))
        policy = build_policy(specs[0], envs[0])
        return evaluate_batch(policy, envs, seeds=[s.seed for s in specs], policy_name=specs[0].policy)
    finally:
        for e in envs:
            e.close()


def _batchable(spec: RunSpec, record: bool, batch: str) -> bool:
    from .policies import is_controller

    if record or batch == "none" or not is_controller(spec.policy):
        return False
    return batch == "all" or spec.policy in EXACT_BATCH_POLICIES


@dataclass
class _Group:
    specs: list[RunSpec]
    reduce: Callable[[RunSpec, Any], Any] | None
    record: bool
    keep_errors: bool


def _run_group(group: _Group) -> list[RunOutcome]:
    """Run one group (a worker's unit of work): batched when it has more than one run.  A
    failure of the batch is raised, or, when errors are kept, the group is rerun one run at
    a time (so that each error belongs to its run)."""
    reduce = group.reduce
    if len(group.specs) > 1:
        t0, c0 = time.perf_counter(), time.process_time()
        try:
            results = _run_batch(group.specs)
            values = [r if reduce is None else reduce(s, r) for s, r in zip(group.specs, results)]
        except Exception:
            if not group.keep_errors:
                raise
            values = None  # rerun alone below, so that the error is kept in its own run's outcome
        if values is not None:
            b = len(values)
            wall, cpu = (time.perf_counter() - t0) / b, (time.process_time() - c0) / b
            return [RunOutcome(v, None, wall, cpu) for v in values]
    out = []
    for spec in group.specs:
        t0, c0 = time.perf_counter(), time.process_time()
        try:
            res = run_one(spec, record=group.record)
            value, error = (res if reduce is None else reduce(spec, res)), None
        except Exception as exc:  # noqa: BLE001 - e.g. a policy that emits NaN
            if not group.keep_errors:
                raise
            value, error = None, _error_text(exc)
        out.append(RunOutcome(value, error, time.perf_counter() - t0, time.process_time() - c0))
    return out


# --------------------------------------------------------------------------- worker processes

_forkserver_ours = False

#: Modules the fork server imports once, so that every worker forks from them loaded
#: (worker_preload also loads the compiled controller and env steps).
PRELOAD = ["puma560.benchmarks.executor", "puma560.benchmarks.evaluate", "puma560.benchmarks.metrics",
           "puma560.benchmarks.policies", "puma560.envs", "puma560.controllers", "puma560.benchmarks.worker_preload"]


def _worker_init(counter=None, workers: int = 1) -> None:
    """Per worker process: SIGINT ignored (the parent stops the pool), one torch thread and,
    where the OS allows, a core of its own.

    ``counter`` (a shared ``multiprocessing.Value``) numbers the workers 0, 1, ...; when
    there are no more workers than usable cores, worker ``i`` is pinned to the ``i``-th.
    Measured on a 2-core VM with two CPU-bound processes: unpinned, each got about 89 % of
    a core (the scheduler moves and interleaves them); pinned, about 98 %.
    """
    import signal
    import sys

    with contextlib.suppress(ValueError, OSError):
        signal.signal(signal.SIGINT, signal.SIG_IGN)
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
    """``forkserver`` (preloaded with :data:`PRELOAD`) or ``spawn``; never ``fork``.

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
            ctx.set_forkserver_preload(PRELOAD)
            _forkserver_ours = True
            return ctx
    return mp.get_context("spawn")


def _call(fn: Callable[[Any], Any], item: Any) -> Any:
    """``fn(item)``: the one Ray task, whatever ``fn`` is."""
    return fn(item)


def _check_workers(workers: Any) -> int:
    if isinstance(workers, bool) or not isinstance(workers, int) and not _is_np_int(workers) or int(workers) < 1:
        raise ValueError(f"workers must be an integer >= 1, found {workers!r}")
    return int(workers)


class Executor:
    """Runs items in order-preserving, deterministic fashion on one of the backends
    (module docstring).

    Parameters
    ----------
    workers : int
        Worker processes (local) or CPUs of a local Ray (>= 1).
    backend : {"local", "ray"}
    ray_address : str, optional
        Connect to this Ray cluster instead of starting a local one.
    inline : bool, optional
        Run in the calling process (only with ``backend="local"`` and one worker).  Default:
        True for one local worker.  ``inline=False`` with one worker is a pool of one (the
        worker set-up of any pool, e.g. to measure the single-process rate).
    progress : bool or str
        A tqdm bar of finished items (a string is its description).

    Notes
    -----
    The local pool starts its workers with ``forkserver`` (or ``spawn``), which re-imports
    the main module: call it from a script under ``if __name__ == "__main__":``.
    """

    def __init__(self, workers: int = 1, *, backend: str = "local", ray_address: str | None = None,
                 inline: bool | None = None, progress: bool | str = False):
        self.workers = _check_workers(workers)
        if backend not in ("local", "ray"):
            raise ValueError(f"backend must be 'local' or 'ray', found {backend!r}")
        self.backend = backend
        if ray_address is not None and backend != "ray":
            raise ValueError("ray_address needs backend='ray'")
        self.ray_address = ray_address
        if inline is None:
            inline = backend == "local" and self.workers == 1
        if inline and (backend != "local" or self.workers != 1):
            raise ValueError(f"inline=True needs backend='local' and workers=1, found {backend!r} and {self.workers}")
        self.inline = bool(inline)
        self.progress = progress

    # ------------------------------------------------------------ generic

    def map(self, fn: Callable[[Any], Any], items: Iterable[Any], *,
            on_result: Callable[[int, Any], None] | None = None,
            key: Callable[[Any], Any] | None = None, weight: Callable[[Any], int] | None = None) -> list[Any]:
        """``[fn(item) for item in items]``, on the executor's backend.

        ``fn`` must be a module-level function (it is pickled) of one picklable item.
        ``on_result(index, value)`` is called in this process as each item finishes (in
        order of completion: e.g. to append a row to a file at once).  ``key`` orders the
        submission (ascending, stable; e.g. the longest items first), never the result.
        ``weight(item)``: how far an item moves the progress bar (default 1).
        The first exception of ``fn`` stops the pool and is raised here.
        """
        items = list(items)
        order = list(range(len(items)))
        if key is not None:
            order.sort(key=lambda i: key(items[i]))
        results: list[Any] = [None] * len(items)
        bar = self._bar(sum(weight(x) for x in items) if weight is not None else len(items))

        def done(i: int, value: Any) -> None:
            results[i] = value
            if on_result is not None:
                on_result(i, value)
            if bar is not None:
                bar.update(1 if weight is None else weight(items[i]))

        try:
            if not items:
                pass
            elif self.inline:
                for i in order:
                    done(i, fn(items[i]))
            elif self.backend == "local":
                self._map_local(fn, items, order, done)
            else:
                self._map_ray(fn, items, order, done)
        finally:
            if bar is not None:
                bar.close()
        return results

    def _bar(self, total: int):
        if not self.progress or not total:
            return None
        from tqdm import tqdm

        desc = self.progress if isinstance(self.progress, str) else "runs"
        return tqdm(total=total, desc=f"{desc} ({self.backend}, {self.workers} workers)", unit="run")

    def _map_local(self, fn, items, order, done) -> None:
        from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait

        # The workers start at the first submit: the whole pool's life is inside
        # _worker_environment, so that they (and a fork server started now) get WORKER_ENV.
        with _worker_environment():
            ctx = _local_context()
            pool = ProcessPoolExecutor(max_workers=self.workers, mp_context=ctx, initializer=_worker_init,
                                       initargs=(ctx.Value("i", 0), self.workers))
            try:
                # At most 2 items per worker queued: an interruption loses only those in flight.
                pending: dict = {}
                it = iter(order)
                for i in it:
                    pending[pool.submit(fn, items[i])] = i
                    if len(pending) >= 2 * self.workers:
                        break
                while pending:
                    finished, _ = wait(set(pending), return_when=FIRST_COMPLETED)
                    for fut in sorted(finished, key=lambda f: pending[f]):
                        i = pending.pop(fut)
                        done(i, fut.result())
                        j = next(it, None)
                        if j is not None:
                            pending[pool.submit(fn, items[j])] = j
            except BaseException:
                # Interrupted (Ctrl-C) or an item failed: stop now; what was handed to
                # on_result stays, only the items in flight are lost.
                for proc in list(getattr(pool, "_processes", {}).values()):
                    with contextlib.suppress(Exception):
                        proc.terminate()
                pool.shutdown(wait=False, cancel_futures=True)
                raise
            pool.shutdown(wait=True)

    def _map_ray(self, fn, items, order, done) -> None:
        try:
            import ray
        except ModuleNotFoundError:
            raise ValueError("--backend ray needs Ray: pip install '.[ray]' (or pip install 'ray>=2.30')") from None
        started = False
        if not ray.is_initialized():
            runtime_env = {"env_vars": dict(WORKER_ENV)}
            if self.ray_address:
                ray.init(address=self.ray_address, log_to_driver=False, runtime_env=runtime_env)
            else:
                ray.init(num_cpus=self.workers, include_dashboard=False, log_to_driver=False, runtime_env=runtime_env)
            started = True
        try:
            remote = ray.remote(num_cpus=1, max_retries=0)(_call)  # any picklable fn, builtins too
            refs = {}
            for i in order:
                refs[remote.remote(fn, items[i])] = i
            pending = list(refs)
            try:
                while pending:
                    finished, pending = ray.wait(pending, num_returns=1)
                    done(refs[finished[0]], ray.get(finished[0]))
            except BaseException:
                for ref in pending:
                    with contextlib.suppress(Exception):
                        ray.cancel(ref, force=True)
                raise
        finally:
            if started:
                ray.shutdown()

    # ------------------------------------------------------------ runs

    def run(self, specs: Iterable[RunSpec], *, reduce: Callable[[RunSpec, Any], Any] | None = None,
            record: bool = False, errors: str = "raise", batch: str = "exact", batch_size: int | None = None,
            on_result: Callable[[int, RunOutcome], None] | None = None) -> list[RunOutcome]:
        """Run every spec; one :class:`RunOutcome` per spec, in input order.

        Parameters
        ----------
        reduce : callable, optional
            ``reduce(spec, result) -> value``, a module-level function run in the worker;
            default: the EpisodeResult itself.
        record : bool
            Record every array and the policy's signals (:func:`benchmarks.evaluate.evaluate`);
            such runs are not batched.
        errors : {"raise", "keep"}
            ``"raise"``: the first failed run stops the executor and its exception is raised here.
            ``"keep"``: a failed run's outcome has ``error`` set and the others go on.
        batch : {"exact", "all", "none"}
            Which runs are batched: ``"exact"``, those of the controllers whose batched
            results equal their single runs bit for bit (:data:`EXACT_BATCH_POLICIES`), so
            that nothing depends on the batching; ``"all"``, every built-in controller's
            (the results of the others then depend on ``batch_size`` and on the order of
            the specs, never on the workers); ``"none"``.
        batch_size : int, optional
            Most runs in one batched group (1: no batching).  Default: enough groups for the
            workers to share the work (about four per worker), at most 16 runs each.  The
            results do not depend on it.
        on_result : callable, optional
            ``on_result(index, outcome)`` as each run finishes (a group's runs together).
        """
        specs = list(specs)
        for i, s in enumerate(specs):
            if not isinstance(s, RunSpec):
                raise ValueError(f"specs[{i}] must be a RunSpec, found {type(s).__name__}")
        if errors not in ("raise", "keep"):
            raise ValueError(f"errors must be 'raise' or 'keep', found {errors!r}")
        if batch not in ("exact", "all", "none"):
            raise ValueError(f"batch must be 'exact', 'all' or 'none', found {batch!r}")
        if batch_size is None:
            batch_size = max(1, min(16, len(specs) // (4 * self.workers)))
        if isinstance(batch_size, bool) or not isinstance(batch_size, int) or batch_size < 1:
            raise ValueError(f"batch_size must be an integer >= 1, found {batch_size!r}")
        groups: list[list[int]] = []
        open_groups: dict[str, list[int]] = {}
        for i, s in enumerate(specs):
            if batch_size == 1 or not _batchable(s, record, batch):
                groups.append([i])
                continue
            k = s.batch_key()
            g = open_groups.get(k)
            if g is None or len(g) >= batch_size:
                g = open_groups[k] = []
                groups.append(g)
            g.append(i)
        jobs = [_Group([specs[i] for i in g], reduce, record, errors == "keep") for g in groups]
        outcomes: list[RunOutcome | None] = [None] * len(specs)

        def group_done(gi: int, values: list[RunOutcome]) -> None:
            for i, o in zip(groups[gi], values):
                outcomes[i] = o
                if on_result is not None:
                    on_result(i, o)

        self.map(_run_group, jobs, on_result=group_done, key=lambda g: -sum(s.cost() for s in g.specs),
                 weight=lambda g: len(g.specs))
        return outcomes  # type: ignore[return-value]
