"""``puma560 sweep``: Monte Carlo robustness sweeps over fault and disturbance scenarios.

Every policy runs one episode on each of ``n`` scenarios drawn from a documented
distribution (:data:`envs.scenarios.DEFAULT_DISTRIBUTION`, mirrored by
``benchmarks/scenarios_default.yaml``; a YAML file overrides any key).  The
scenario of index ``i`` is drawn with a generator seeded by ``(seed, i)`` only, so it
is the same for every policy, every backend, every worker count and every ``n``
(a sweep of 200 scenarios extends a sweep of 100).

Each (scenario, policy) pair is one task, described as a :class:`benchmarks.executor.RunSpec`
(:func:`task_spec`): ``Puma560-v0`` with ``duration``, the scenario's ``faults`` and
``disturbances`` (friction (68) stays on; the paper's load (69) is one of the scenario's
disturbances) and the episode seed of the scenario, run by the one executor of the
benchmarks (:class:`benchmarks.executor.Executor`): the runs of one policy are batched
through :func:`benchmarks.evaluate.evaluate_batch` (bit-identical to one
:func:`benchmarks.evaluate.evaluate` per run, ``record=False``), and each run's metrics
(:func:`benchmarks.metrics.episode_metrics`) are computed in the worker.

The package has a module per job: :mod:`.scenarios` (the distribution file and the
scenario draws), :mod:`.tasks` (tasks, their run specs and rows), :mod:`.run` (the
sweep: configuration check, resume, rows, run log), :mod:`.throughput`,
:mod:`.results` (the columns and the reader of ``results.csv``), :mod:`.report` (the
summary and its figures) and :mod:`.cli` (``puma560 sweep``).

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
wall_s              wall time of the task (env construction, episode and metrics), s; the runs
                    of one batched group (:mod:`benchmarks.executor`) share its time equally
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
The executor's (:mod:`benchmarks.executor`). ``local``: a process pool (``forkserver``
start method where available, else ``spawn``: never ``fork`` after MuJoCo is loaded), with
a tqdm progress bar (``workers=1`` is a pool of one).  ``ray``: the same groups of runs as
Ray tasks, on ``ray.init(address)`` or a local Ray (``pip install .[ray]``; on a cluster
the package must be installed on every node).  Every worker runs with one BLAS/OpenMP
thread (:data:`benchmarks.executor.WORKER_ENV`), so both give bit-identical metrics for the
same seed, whatever the worker count.  (In a process with multi-threaded OpenBLAS the same
episode can differ in the last bits.)

Throughput
----------
``closed-loop env steps/s`` over the whole sweep (all tasks run by this invocation,
divided by its wall time, pool start-up included).  With ``single_process_tasks=k``
the first ``k`` tasks run first on one worker process, which measures the
single-process rate in the same run; :func:`sweep_throughput` times the same task set
with 1 and with K workers.
"""

from __future__ import annotations

from .cli import HELP, add_arguments, main
from .results import (  # noqa: F401  (the sweep's public names)
    _JSON_COLUMNS,
    _METRIC_COLUMNS,
    DETERMINISTIC_COLUMNS,
    ENV_ID,
    N_JOINTS,
    RESULT_COLUMNS,
    ResultsRepairWarning,
    read_results,
)
from .run import _PAUSE_ENV, run_sweep  # noqa: F401
from .scenarios import (
    DEFAULT_SCENARIOS_PATH,
    fault_onsets,
    load_distribution,
    make_scenarios,
    scenario_forcing_hz,
    scenario_recovery,
)
from .tasks import make_tasks, run_task, task_spec
from .throughput import sweep_throughput

__all__ = [
    "HELP",
    "ENV_ID",
    "RESULT_COLUMNS",
    "DETERMINISTIC_COLUMNS",
    "ResultsRepairWarning",
    "DEFAULT_SCENARIOS_PATH",
    "load_distribution",
    "make_scenarios",
    "fault_onsets",
    "scenario_forcing_hz",
    "scenario_recovery",
    "make_tasks",
    "task_spec",
    "run_task",
    "run_sweep",
    "read_results",
    "sweep_throughput",
    "add_arguments",
    "main",
]
