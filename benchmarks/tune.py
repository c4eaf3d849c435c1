"""``puma560 tune``: Optuna gain search of every controller, one study per (controller, actuator mode).

The paper chose its gains "based on trial and error" and names "obtaining the optimal
parameters" as future work (Section VI).  This is that search, run the same way for every
controller so that the ``tuned`` comparison stays fair.

Studies
    One Optuna study per controller and actuator mode (``generous``: the ``tuned`` set, 10x the
    PUMA's rated torques, the paper's setting; ``puma``: the ``tuned_puma`` set, the rated
    torques), named ``<controller>-<mode>``, all in one database: by default the SQLite file
    ``<out>/tune.db`` (``--storage URL`` for a shared one, e.g. PostgreSQL: workers on several
    machines then tune the same studies).  A rerun continues every study up to ``--trials``
    finished trials (``optuna-dashboard sqlite:///results/tune/tune.db`` opens it).  The studies
    are independent and distributed over ``--workers`` processes; each study is sequential.
Shared storage
    With ``--storage URL`` (PostgreSQL needs the ``postgres`` extra: ``pip install
    'puma560-ftc[postgres]'``, URL ``postgresql+psycopg://user@host/db``), several runs, on this
    machine or others, work on the same studies: each keeps drawing and scoring trials until the
    study has ``--trials`` finished ones (so it may end a few above).  Trials carry a heartbeat
    (:data:`HEARTBEAT_S`); one whose worker died is failed by the next worker after
    :data:`GRACE_S` (Optuna's ``fail_stale_trials``), never while its worker runs.  In the default
    local database (owned by the run through the output folder's lock) a trial left running by
    an interrupted run is failed at the start of the next one.  Several workers on one study
    make it depend on their timing: only a study run by one worker at a time is deterministic.
Sampler
    TPE (default), CMA-ES or random (``--sampler``).  The trial drawn after ``k`` finished
    (complete or pruned) trials uses a sampler seeded with ``(seed, controller, mode, k)``
    (:func:`trial_seed`), so a study is deterministic for a given seed, and resuming it draws
    exactly what an uninterrupted run would (a trial an interruption left unfinished is failed,
    and failed trials neither count nor enter the sampler's history).
    Trial 0 is the ``paper`` set (Table I, or the documented default), enqueued.
Budget
    The same for every controller: ``--trials`` (default 150) finished trials (complete or
    pruned) on the same training suite.
Search ranges
    :data:`SEARCH_SPACE`: log-uniform ranges, mostly ``[x/10, 10x]`` around the paper value
    ``x``; the observer gain ``K_o`` spans ``[0.55, 250]`` (the floor is (40)'s
    ``lambda_min(K_o) > 1/2``; the ceiling contains the design rule ``K_o,design / g_min``
    of :func:`benchmarks.paper.mechanism.design_rule_k_o`: 33.3 at ``g_min = 0.15``, 50 at the
    suite's ``g_min = 0.1``, with room above).  Every other parameter stays at its paper value.
Training suite
    :func:`training_suite`: 16 scenarios of ``--duration`` s (default 5), one per stratum of
    :data:`STRATA`, each drawn from :class:`envs.ScenarioSampler` with the stratum's overrides of
    the default distribution and the seed ``[seed + 1, stratum index, attempt]``.  Fault onsets
    lie in ``[0.3, 1.0]`` s, so that the stability test's window (from 2 s after the last onset
    to the end, :func:`benchmarks.metrics.stability`) is at least 2 s long.
Objective (minimised, rad)
    Per scenario ``s``: ``r_s`` = the worst-joint RMSE (``rmse_max``), capped at 1 rad (a
    diverged run scores 1 rad); ``u_s`` = 1 if the run is not ``stable``; ``c_s`` = the
    chattering, the largest over the joints of the mean ``|Δτ_j|`` per control step divided
    by the joint's rated torque (:data:`envs.puma560_env.PUMA_TORQUE_LIMITS`).  Over the
    scenarios scored::

        J = 0.5 mean(r) + 0.5 CVaR_0.25(r) + W_UNSTABLE mean(u) + W_CHATTER max(0, mean(c) / C_BOUND - 1)

    ``CVaR_0.25`` is the mean of the worst quarter of ``r`` (rounded up), ``W_UNSTABLE`` =
    0.2 rad, ``C_BOUND`` = 0.01 (a mean step of 1 % of the rated torque per millisecond),
    ``W_CHATTER`` = 0.01 rad.  A candidate the law rejects at construction scores
    :data:`FAILED_OBJECTIVE`.
Pruning
    The suite is scored in rungs (:data:`RUNGS`: 1, 3, 4 and 8 scenarios, the hardest first),
    each rung's scenarios in one batched loop (:func:`benchmarks.evaluate.evaluate_batch`).
    After each rung the running ``J`` is reported; the trial is pruned (a) by Optuna's
    ``PercentilePruner`` (10th percentile, 5 start-up trials: worse than nine tenths of
    the trials at the same rung), or (b) by the hard rule: it had more diverged or limit-cycle
    episodes so far than the best complete trial of the study on the same scenarios.
Result
    ``<out>/tuned_params.json`` (or ``--params-file``, e.g. ``controllers/tuned_params.json``,
    which ``make_controller(name, env, params="tuned" | "tuned_puma")`` loads): each
    controller's best complete trial per mode, and ``_meta`` per set and controller (sampler,
    trials, seed, the suite, the objective, wall time, versions).  ``<out>/trials.json``: every
    trial's per-scenario scores; ``<out>/pareto.json`` (:func:`pareto_points`: tracking and
    chattering of every complete trial, small enough to commit: ``--pareto-file
    benchmarks/tune_pareto.json``, from which ``puma560 paper`` draws the figure) and
    ``<out>/pareto.png`` (:func:`pareto_figure`).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import time
import warnings
import zlib
from pathlib import Path
from typing import Any

import numpy as np

HELP = "Optuna gain search of every controller (one study per controller and actuator mode) on a stratified fault suite"

__all__ = ["SEARCH_SPACE", "STRATA", "RUNGS", "ACTUATOR_MODES", "SET_NAMES", "training_suite", "suite_scenarios",
           "paper_values", "scenario_spec", "score_result", "score_scenarios", "objective", "run_study", "tune",
           "pareto_points", "pareto_figure", "PARETO_PATH", "trial_seed",
           "add_arguments", "main"]

#: controller -> {parameter: (low, high)}, each searched log-uniformly.  Mostly [x/10, 10x]
#: around the paper value x (Table I, or the documented default); K_o spans [0.55, 250]
#: (module docstring).
SEARCH_SPACE: dict[str, dict[str, tuple[float, float]]] = {
    "pid": {"Kp": (20.0, 20000.0), "Ki": (1.0, 10000.0), "Kd": (1.0, 300.0)},
    "pid_joint": {"Kp": (20.0, 20000.0), "Ki": (1.0, 10000.0), "Kd": (1.0, 300.0)},
    "ctc": {"Kp": (20.0, 20000.0), "Kd": (1.0, 300.0)},
    "nftsmc": {"k1": (1.0, 100.0), "k2": (0.5, 50.0), "rho_hat0": (1.0, 100.0), "nu": (0.01, 1.0)},
    "ismc": {"lam": (0.5, 50.0), "K1": (0.3, 30.0), "K2": (0.3, 30.0), "rho": (1.0, 100.0)},
    "fismc": {"lam": (0.5, 50.0), "K1": (0.3, 30.0), "K2": (0.3, 30.0), "vartheta": (0.8, 80.0), "Gamma": (0.2, 20.0)},
    "fismc_do": {"lam": (0.5, 50.0), "K1": (0.3, 30.0), "K2": (0.3, 30.0), "K_o": (0.55, 250.0), "eps_bar": (0.1, 10.0)},
    "afismc_do": {"lam": (0.5, 50.0), "K1": (0.3, 30.0), "K2": (0.3, 30.0), "K_o": (0.55, 250.0), "mu1": (1.0, 100.0),
                  "v0": (0.3, 30.0)},
}

#: actuator mode (the env's ``action_limits``) -> the parameter set it tunes
ACTUATOR_MODES = ("generous", "puma")
SET_NAMES = {"generous": "tuned", "puma": "tuned_puma"}

#: Onsets of the training faults, s (module docstring: the stability window stays >= 2 s).
ONSET_S = (0.3, 1.0)
#: Development rates of the incipient faults (4), 1/s: at 1.5 1/s a fault reaches 95 % of its
#: size 2 s after its onset, inside a 5-s episode.
RATE_RANGE = (1.5, 5.0)

#: The strata of the training suite, in scoring order (hardest first: the rungs prune on them):
#: name -> (overrides of envs.scenarios.DEFAULT_DISTRIBUTION, the joint every fault must be on
#: or None).  Every stratum keeps the default's paper load (69) (``paper_load_prob`` 1) and the
#: plant's friction (68); its sine/noise disturbances are the default's unless overridden.
_ONE = [0.0, 1.0, 0.0]
_TWO = [0.0, 0.0, 1.0]
STRATA: dict[str, tuple[dict[str, Any], int | None]] = {
    "loe_j2_abrupt": ({"n_faults_probs": _ONE, "fault_type_probs": {"gain": 1.0}, "gain_range": [0.1, 0.2],
                       "abrupt_prob": 1.0, "end_prob": 0.0}, 2),
    "combo_loe_bias": ({"n_faults_probs": _TWO, "fault_type_probs": {"gain": 0.5, "bias": 0.5},
                        "gain_range": [0.1, 0.5], "bias_range": [-50.0, 50.0], "end_prob": 0.0}, None),
    "loe_j1_abrupt": ({"n_faults_probs": _ONE, "fault_type_probs": {"gain": 1.0}, "gain_range": [0.1, 0.2],
                       "abrupt_prob": 1.0, "end_prob": 0.0}, 1),
    "loe_j3_abrupt": ({"n_faults_probs": _ONE, "fault_type_probs": {"gain": 1.0}, "gain_range": [0.1, 0.2],
                       "abrupt_prob": 1.0, "end_prob": 0.0}, 3),
    "loe_j2_incipient": ({"n_faults_probs": _ONE, "fault_type_probs": {"gain": 1.0}, "gain_range": [0.1, 0.2],
                          "abrupt_prob": 0.0, "rate_range": [1.5, 5.0], "end_prob": 0.0}, 2),
    "bias_pos": ({"n_faults_probs": _ONE, "fault_type_probs": {"bias": 1.0}, "bias_range": [30.0, 50.0],
                  "end_prob": 0.0}, None),
    "bias_neg": ({"n_faults_probs": _ONE, "fault_type_probs": {"bias": 1.0}, "bias_range": [-50.0, -30.0],
                  "end_prob": 0.0}, None),
    "stuck": ({"n_faults_probs": _ONE, "fault_type_probs": {"stuck": 1.0}, "end_prob": 1.0,
               "fault_duration_range": [0.2, 1.0]}, None),
    "loe_j1_incipient": ({"n_faults_probs": _ONE, "fault_type_probs": {"gain": 1.0}, "gain_range": [0.1, 0.2],
                          "abrupt_prob": 0.0, "rate_range": [1.5, 5.0], "end_prob": 0.0}, 1),
    "loe_j3_incipient": ({"n_faults_probs": _ONE, "fault_type_probs": {"gain": 1.0}, "gain_range": [0.1, 0.2],
                          "abrupt_prob": 0.0, "rate_range": [1.5, 5.0], "end_prob": 0.0}, 3),
    "intermittent": ({"n_faults_probs": _ONE, "fault_type_probs": {"intermittent": 1.0}, "gain_range": [0.1, 0.5],
                      "bias_range": [-50.0, 50.0], "period_range": [0.5, 2.0], "end_prob": 0.0}, None),
    "combo_phi1_loe": ({"n_faults_probs": _TWO, "fault_type_probs": {"paper_phi1": 0.5, "gain": 0.5},
                        "gain_range": [0.1, 0.5], "end_prob": 0.0}, None),
    "combo_any": ({"n_faults_probs": _TWO, "fault_type_probs": {"gain": 0.3, "bias": 0.3, "stuck": 0.2,
                                                                 "intermittent": 0.2},
                   "gain_range": [0.1, 0.9], "bias_range": [-50.0, 50.0], "end_prob": 0.5,
                   "fault_duration_range": [0.2, 1.0], "period_range": [0.5, 2.0]}, None),
    "payload_loe": ({"n_faults_probs": _ONE, "fault_type_probs": {"gain": 1.0}, "gain_range": [0.3, 0.9],
                     "end_prob": 0.0, "payload_prob": 1.0, "payload_mass_range": [1.0, 3.0]}, None),
    "payload": ({"n_faults_probs": [1.0, 0.0, 0.0], "payload_prob": 1.0, "payload_mass_range": [1.0, 3.0]}, None),
    "load_sine": ({"n_faults_probs": [1.0, 0.0, 0.0], "sine_prob": 1.0, "payload_prob": 0.0}, None),
}

#: Scenarios scored per rung (the suite in :data:`STRATA` order); sums to len(STRATA).
RUNGS = (1, 3, 4, 8)

#: Objective weights (module docstring).
W_UNSTABLE = 0.2
W_CHATTER = 0.01
C_BOUND = 0.01
CVAR_ALPHA = 0.25
#: Worst-joint RMSE cap and the score of a diverged run, rad.
RMSE_CAP = 1.0
#: Objective of a candidate the law rejects at construction (e.g. (40)), rad.
FAILED_OBJECTIVE = 2.0
#: Pruner: the PercentilePruner's percentile and start-up trials (module docstring).
PRUNE_PERCENTILE = 10.0
PRUNE_STARTUP = 5
#: Default training episode length, s.
DEFAULT_DURATION = 5.0
DEFAULT_TRIALS = 150


def paper_values(name: str) -> dict[str, float]:
    """The paper (Table I or default) value of each searched parameter of ``name``."""
    from puma560 import controllers

    cls = controllers.controller_class(name)
    if name not in SEARCH_SPACE:
        raise ValueError(f"no search space for controller {name!r}; tunable: {sorted(SEARCH_SPACE)}")
    return {key: float(np.asarray(cls.PARAMETERS[key].default, dtype=float).reshape(-1)[0]) for key in SEARCH_SPACE[name]}


def _is_paper_scenario(scen: dict[str, Any]) -> bool:
    """True when the scenario is one of the paper's two evaluation scenarios (Puma560-v0:
    the load (69) alone; Puma560Fault-v0: the load and the faults (71))."""
    from puma560.envs.effects import paper_faults

    key = lambda specs: sorted(json.dumps(s, sort_keys=True) for s in specs)  # noqa: E731
    load_only = key(scen["disturbances"]) == key([{"type": "paper_load", "scale": 1.0}])
    return load_only and (not scen["faults"] or key(scen["faults"]) == key(paper_faults()))


def suite_scenarios(strata: dict[str, tuple[dict[str, Any], int | None]], seed: int, duration: float,
                    per_stratum: int = 1, onset_s: tuple[float, float] = ONSET_S) -> list[dict[str, Any]]:
    """``per_stratum`` draws of each stratum: ``{"name", "stratum", "duration", "faults",
    "disturbances"}``.  Draw ``i`` of stratum number ``j`` is the first of
    ``ScenarioSampler(overrides).sample(default_rng([seed, j, i, attempt]))``, attempt = 0, 1, ...,
    whose faults are all on the stratum's joint (if it has one) and that is not a paper
    evaluation scenario.  The onsets (faults and payloads) lie in ``onset_s`` (s)."""
    from puma560 import envs

    if not (isinstance(duration, (int, float)) and math.isfinite(duration) and 0 < duration <= 20.0):
        raise ValueError(f"duration must be in (0, 20] s, found {duration!r}")
    lo, hi = onset_s
    if not (0 <= lo <= hi < duration):
        raise ValueError(f"onset_s must satisfy 0 <= low <= high < duration, found {onset_s!r}")
    out = []
    for j, (stratum, (overrides, joint)) in enumerate(strata.items()):
        sampler = envs.ScenarioSampler({"onset_range": [lo / duration, hi / duration], "rate_range": list(RATE_RANGE),
                                        **overrides})
        for i in range(per_stratum):
            for attempt in range(1000):
                scen = sampler.sample(np.random.default_rng([seed, j, i, attempt]), duration=duration, active_joints=3)
                if joint is not None and any(f["joint"] != joint for f in scen["faults"]):
                    continue
                if _is_paper_scenario(scen):
                    continue
                break
            else:  # pragma: no cover - the strata are drawable
                raise ValueError(f"stratum {stratum!r}: no admissible draw in 1000 attempts")
            out.append({"name": f"{stratum}#{i}", "stratum": stratum, "duration": float(duration), **scen})
    return out


def training_suite(seed: int = 0, duration: float = DEFAULT_DURATION) -> list[dict[str, Any]]:
    """The 16-scenario training suite (one draw per stratum of :data:`STRATA`), seeded from ``seed + 1``."""
    return suite_scenarios(STRATA, seed + 1, duration)


def scenario_score(metrics: dict[str, Any], dt: float) -> dict[str, Any]:
    """``{"rmse", "unstable", "limit_cycle", "diverged", "chatter"}`` of one episode's metrics
    (:func:`benchmarks.metrics.episode_metrics`); see the module docstring."""
    from puma560.envs.puma560_env import PUMA_TORQUE_LIMITS

    diverged = bool(metrics["diverged"])
    r = float(metrics["rmse_max"])
    r = RMSE_CAP if diverged or not math.isfinite(r) else min(r, RMSE_CAP)
    ch = np.asarray(metrics["chattering"], dtype=float)
    ch = ch * dt / PUMA_TORQUE_LIMITS[: ch.size]
    c = float(np.max(ch)) if np.all(np.isfinite(ch)) else 1.0
    return {"rmse": r, "unstable": metrics["stable"] is False, "limit_cycle": bool(metrics["limit_cycle"]),
            "diverged": diverged, "chatter": c, "stable": metrics["stable"]}


def objective(scores: list[dict[str, Any]]) -> float:
    """``J`` of the module docstring over the scenarios scored so far."""
    r = np.array([s["rmse"] for s in scores])
    u = np.array([float(s["unstable"]) for s in scores])
    c = np.array([s["chatter"] for s in scores])
    worst = np.sort(r)[::-1][: max(1, math.ceil(round(CVAR_ALPHA * r.size, 9)))]
    return float(0.5 * r.mean() + 0.5 * worst.mean() + W_UNSTABLE * u.mean()
                 + W_CHATTER * max(0.0, c.mean() / C_BOUND - 1.0))


def scenario_spec(name: str, params: dict[str, Any] | str, scen: dict[str, Any], mode: str, seed: int = 0):
    """The run of controller ``name`` with ``params`` on a suite scenario
    (:class:`benchmarks.executor.RunSpec`): ``Puma560-v0``'s plant (friction (68)) with its faults
    and disturbances, ``scen["duration"]`` s, actuator limits ``mode``."""
    from .executor import RunSpec

    return RunSpec(env_id="Puma560-v0", policy=name, params=params, duration=scen["duration"], seed=seed,
                   env_kwargs={"faults": scen["faults"], "disturbances": scen["disturbances"]}, actuator_mode=mode)


def score_result(spec: Any, result: Any) -> dict[str, Any]:
    """:func:`scenario_score` of a run of :func:`scenario_spec` and its per-joint RMSE (the
    executor's ``reduce``)."""
    from .metrics import episode_metrics
    from .sweep.scenarios import fault_onsets, scenario_forcing_hz

    scen = {"faults": spec.env_kwargs["faults"], "disturbances": spec.env_kwargs["disturbances"]}
    m = episode_metrics(result, fault_onsets=fault_onsets(scen), forcing_hz=scenario_forcing_hz(scen))
    return {**scenario_score(m, result.control_dt),
            "rmse_joints": [None if not math.isfinite(x) else float(x) for x in m["rmse"]]}


def score_scenarios(name: str, params: dict[str, Any] | str, scenarios: list[dict[str, Any]], mode: str,
                    seed: int = 0) -> list[dict[str, Any]]:
    """Run ``name`` with ``params`` on ``scenarios`` in one batched loop (the executor, in this
    process) and score each (:func:`score_result`).  ValueError if the law rejects the parameters."""
    from .executor import Executor

    specs = [scenario_spec(name, params, s, mode, seed) for s in scenarios]
    outcomes = Executor(1).run(specs, reduce=score_result, batch="all", batch_size=max(1, len(specs)))
    return [{**o.value, "scenario": scen["name"]} for scen, o in zip(scenarios, outcomes)]


def trial_seed(seed: int, name: str, mode: str, number: int) -> int:
    """The sampler seed of trial ``number`` of study ``name-mode``."""
    return int(np.random.SeedSequence([seed, zlib.crc32(f"{name}-{mode}".encode()), number]).generate_state(1)[0])


def _sampler(kind: str, seed: int):
    import optuna

    if kind == "tpe":
        return optuna.samplers.TPESampler(seed=seed, n_startup_trials=10)
    if kind == "cmaes":
        return optuna.samplers.CmaEsSampler(seed=seed, n_startup_trials=10, warn_independent_sampling=False)
    if kind == "random":
        return optuna.samplers.RandomSampler(seed=seed)
    raise ValueError(f"--sampler must be one of tpe, cmaes, random, found {kind!r}")


#: Heartbeat of a running trial in a shared storage, s; a trial whose heartbeat is older than
#: GRACE_S (its worker died) is failed by the next worker (optuna.storages.fail_stale_trials).
HEARTBEAT_S = 30
GRACE_S = 120


def check_storage_url(url: str) -> None:
    """ValueError unless ``url`` is an SQLAlchemy database URL whose driver is installed."""
    import sqlalchemy
    from sqlalchemy.exc import ArgumentError, NoSuchModuleError

    try:
        parsed = sqlalchemy.engine.make_url(url)
    except ArgumentError:
        raise ValueError(f"--storage must be a database URL such as sqlite:///path/tune.db or "
                         f"postgresql+psycopg://user@host/db, found {url!r}") from None
    try:
        parsed.get_dialect().import_dbapi()
    except NoSuchModuleError:
        raise ValueError(f"--storage {url!r}: no database dialect {parsed.drivername!r}; use sqlite:///path "
                         f"or postgresql+psycopg://user@host/db") from None
    except ImportError as exc:
        raise ValueError(f"--storage {url!r} needs a database driver that is not installed ({exc}); for "
                         f"PostgreSQL: pip install 'puma560-ftc[postgres]'") from None


def _storage(url: str, shared: bool = False):
    import optuna

    kw: dict[str, Any] = {}
    if shared:  # other workers may run trials of the same study: heartbeats tell the dead ones
        kw.update(heartbeat_interval=HEARTBEAT_S, grace_period=GRACE_S)
    if url.startswith("sqlite:"):  # two worker processes share the file: wait for its lock
        kw["engine_kwargs"] = {"connect_args": {"timeout": 120}}
    from sqlalchemy.exc import IntegrityError, ProgrammingError

    for attempt in range(5):
        try:
            with warnings.catch_warnings():  # heartbeats are "experimental" since Optuna 2.9
                warnings.simplefilter("ignore", optuna.exceptions.ExperimentalWarning)
                return optuna.storages.RDBStorage(url, **kw)
        except (IntegrityError, ProgrammingError):  # another worker is creating the schema right now
            if attempt == 4:
                raise
            time.sleep(0.5 * (attempt + 1))


def run_study(name: str, mode: str, *, storage: str, trials: int, suite: list[dict[str, Any]], seed: int = 0,
              sampler: str = "tpe", rungs: tuple[int, ...] = RUNGS, progress: bool = False,
              shared: bool = False) -> dict[str, Any]:
    """Run (or continue) study ``name-mode`` to ``trials`` finished trials; returns its summary.

    ``shared``: other runs may work on the same study (``--storage``; module docstring)."""
    import optuna
    from optuna.trial import TrialState

    optuna.logging.set_verbosity(optuna.logging.WARNING)
    space = SEARCH_SPACE[name]
    if sum(rungs) != len(suite):
        raise ValueError(f"rungs {rungs} must sum to the suite's {len(suite)} scenarios")
    study_name = f"{name}-{mode}"
    store = _storage(storage, shared)
    pruner = optuna.pruners.PercentilePruner(PRUNE_PERCENTILE, n_startup_trials=PRUNE_STARTUP, n_warmup_steps=0)
    study = optuna.create_study(study_name=study_name, storage=store, direction="minimize", load_if_exists=True,
                                pruner=pruner)
    if shared:  # running trials may be another worker's: fail only those whose heartbeat stopped
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", optuna.exceptions.ExperimentalWarning)
            optuna.storages.fail_stale_trials(study)
    else:  # this run owns the storage: a running trial was left by an interrupted run
        for t in study.get_trials(deepcopy=False, states=(TrialState.RUNNING,)):
            store.set_trial_state_values(t._trial_id, TrialState.FAIL)
    study.set_user_attr("suite", [s["name"] for s in suite])
    study.set_user_attr("search_space", {k: list(v) for k, v in space.items()})
    t0 = time.perf_counter()
    wall_before = float(study.user_attrs.get("wall_s", 0.0))
    bounds = np.cumsum((0,) + tuple(rungs))

    def finished():
        return [t for t in study.get_trials(deepcopy=False) if t.state in (TrialState.COMPLETE, TrialState.PRUNED)]

    def obj(trial: optuna.Trial) -> float:
        params = {k: trial.suggest_float(k, lo, hi, log=True) for k, (lo, hi) in space.items()}
        scores: list[dict[str, Any]] = []
        best_fail = _best_failures(study)
        for r in range(len(rungs)):
            try:
                scores += score_scenarios(name, params, suite[bounds[r]: bounds[r + 1]], mode, seed=seed)
            except ValueError as exc:  # the law's own conditions reject the candidate
                trial.set_user_attr("rejected", str(exc))
                return FAILED_OBJECTIVE
            value = objective(scores)
            fails = sum(s["diverged"] or s["limit_cycle"] for s in scores)
            trial.set_user_attr("scores", scores)
            trial.set_user_attr("failures", trial.user_attrs.get("failures", []) + [fails])
            if r + 1 < len(rungs):
                trial.report(value, r)
                if best_fail is not None and fails > best_fail[r]:
                    trial.set_user_attr("pruned_by", "hard rule: more diverged/limit-cycle runs than the best trial")
                    raise optuna.TrialPruned()
                if trial.should_prune():
                    trial.set_user_attr("pruned_by", "percentile pruner")
                    raise optuna.TrialPruned()
        return value

    done = finished()
    if not any(t.number == 0 for t in done) and not study.get_trials(deepcopy=False, states=(TrialState.WAITING,)):
        study.enqueue_trial(paper_values(name), user_attrs={"paper": True})
    while len(done) < trials:
        # seeded by the finished trials (not all trials: a failed one must not shift the seeds)
        study.sampler = _sampler(sampler, trial_seed(seed, name, mode, len(done)))
        study.optimize(obj, n_trials=1, catch=())
        done = finished()
        if progress:
            best = study.best_trial if any(t.state == TrialState.COMPLETE for t in done) else None
            print(f"{study_name}: {len(done)}/{trials} trials, best {best.value if best else float('nan'):.5f}",
                  flush=True)
    study.set_user_attr("wall_s", wall_before + time.perf_counter() - t0)
    return study_summary(study)


def _best_failures(study) -> list[int] | None:
    """The per-rung failure counts of the best complete trial, or None before the first."""
    from optuna.trial import TrialState

    complete = [t for t in study.get_trials(deepcopy=False, states=(TrialState.COMPLETE,)) if "failures" in t.user_attrs]
    if not complete:
        return None
    return list(min(complete, key=lambda t: t.value).user_attrs["failures"])


def study_summary(study) -> dict[str, Any]:
    from optuna.trial import TrialState

    trials = study.get_trials(deepcopy=False)
    rows = [{"number": t.number, "state": t.state.name, "value": t.value, "params": t.params,
             "scores": t.user_attrs.get("scores"), "pruned_by": t.user_attrs.get("pruned_by"),
             "rejected": t.user_attrs.get("rejected")} for t in trials]
    complete = [t for t in trials if t.state == TrialState.COMPLETE]
    best = min(complete, key=lambda t: t.value) if complete else None
    paper = next((t for t in trials if t.number == 0), None)
    return {"study": study.study_name, "best_params": dict(best.params) if best else None,
            "best_value": best.value if best else None, "best_number": best.number if best else None,
            "paper_value": paper.value if paper is not None else None,
            "finished": sum(t.state in (TrialState.COMPLETE, TrialState.PRUNED) for t in trials),
            "complete": len(complete), "pruned": sum(t.state == TrialState.PRUNED for t in trials),
            # the sum of the trials' own wall times (from the storage's timestamps, so an
            # interrupted and resumed study counts every trial it finished once)
            "wall_s": float(sum((t.datetime_complete - t.datetime_start).total_seconds() for t in trials
                                if t.datetime_complete and t.datetime_start)),
            "trials": rows}


def _study_job(job: dict[str, Any]) -> dict[str, Any]:
    return run_study(**job)


def tune(names: list[str], *, out: str | os.PathLike = "results/tune", storage: str | None = None,
         trials: int = DEFAULT_TRIALS, duration: float = DEFAULT_DURATION, seed: int = 0, sampler: str = "tpe",
         workers: int = 2, modes: tuple[str, ...] = ACTUATOR_MODES, progress: bool = True,
         rungs: tuple[int, ...] = RUNGS, suite: list[dict[str, Any]] | None = None) -> dict[str, Any]:
    """Run every study and return the parameter file's content (``{name: params, "tuned_puma":
    {name: params}, "_meta": {...}}``); writes ``trials.json`` and ``pareto.png`` into ``out``."""
    import optuna

    from .io import atomic_write_json, versions

    _check(names, trials, duration, sampler, workers, modes)
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    shared = storage is not None
    if shared:
        check_storage_url(storage)
    storage = storage or f"sqlite:///{(out / 'tune.db').resolve()}"
    suite = training_suite(seed, duration) if suite is None else suite
    jobs = [{"name": n, "mode": m, "storage": storage, "trials": trials, "suite": suite, "seed": seed,
             "sampler": sampler, "rungs": tuple(rungs), "progress": progress, "shared": shared}
            for m in modes for n in names]
    # create the schema once, before the workers race for it
    _storage(storage)
    t0 = time.perf_counter()
    from .executor import Executor

    # the generous studies first (the paper's setting), within a mode the slow laws first
    # (longest job first, so that the processes finish together); one BLAS/OpenMP thread and,
    # with no more workers than cores, one core per worker (benchmarks.executor)
    summaries = Executor(workers if len(jobs) > 1 else 1).map(
        _study_job, jobs, key=lambda j: (j["mode"] != "generous", j["name"] not in ("pid", "nftsmc", "ismc")))
    wall = time.perf_counter() - t0
    atomic_write_json(out / "trials.json", {"suite": suite, "studies": summaries})
    result: dict[str, Any] = {}
    meta: dict[str, Any] = {}
    ver = versions()
    ver["optuna"] = optuna.__version__
    common = {"sampler": sampler, "trials": trials, "seed": seed, "storage": "sqlite: <out>/tune.db" if storage.startswith("sqlite:") else storage,
              "suite": suite, "suite_seed": seed + 1, "episode_duration_s": duration, "rungs": list(rungs),
              "objective": "J = 0.5 mean(r) + 0.5 CVaR_0.25(r) + 0.2 rad * share(not stable) + 0.01 rad * "
                           "max(0, mean(c)/0.01 - 1); r = worst-joint RMSE (capped at 1 rad, 1 rad if diverged), "
                           "c = max_j mean|dtau_j| per step / rated torque_j (benchmarks/tune.py)",
              "pruning": f"PercentilePruner({PRUNE_PERCENTILE}, n_startup_trials={PRUNE_STARTUP}) after each rung; "
                         "hard rule: more diverged/limit-cycle runs than the best complete trial",
              "stability_window": "metrics.stability defaults: from 2 s after the last onset to the end "
                                  f"(onsets in {list(ONSET_S)} s, so >= 2 s)",
              "env": "Puma560-v0 plant (friction (68)) with each scenario's faults and disturbances",
              "versions": ver, "wall_s_all_studies": wall, "workers": workers}
    for s, m in zip(summaries, [j["mode"] for j in jobs]):
        name = s["study"].rsplit("-", 1)[0]
        set_name = SET_NAMES[m]
        if s["best_params"] is None:
            continue
        target = result if set_name == "tuned" else result.setdefault("tuned_puma", {})
        target[name] = s["best_params"]
        meta.setdefault(set_name, {})[name] = {
            "study": s["study"], "actuator_limits": m, "sampler": sampler, "trials": s["finished"],
            "complete": s["complete"], "pruned": s["pruned"], "seed": seed, "best_trial": s["best_number"],
            "best_objective_rad": s["best_value"], "paper_objective_rad": s["paper_value"],
            "search_space": {k: list(v) for k, v in SEARCH_SPACE[name].items()}, "wall_s": s["wall_s"],
            "suite": [x["name"] for x in suite]}
    result["_meta"] = {**common, "sets": meta}
    points = pareto_points(summaries)
    atomic_write_json(out / "pareto.json", points)
    try:
        pareto_figure(points, out / "pareto.png")
    except Exception as exc:  # pragma: no cover - a figure must not lose a finished tune
        import logging

        logging.getLogger(__name__).warning("pareto figure not drawn: %s", exc)
    return result


#: The ``_meta`` fields two tunes must share for their sets to go into one parameter file.
SAME_PROCEDURE = ("sampler", "trials", "seed", "suite", "episode_duration_s", "rungs", "objective", "pruning")


def merge_params(path: str | os.PathLike, result: dict[str, Any]) -> dict[str, Any]:
    """``result`` plus the (set, controller) entries of the parameter file at ``path`` that it
    does not have, when that file was written by the same procedure (:data:`SAME_PROCEDURE`);
    otherwise ``result`` alone.  Lets controllers and modes be tuned by separate commands (each
    study is independent) and still land in one file."""
    path = Path(path)
    try:
        old = json.loads(path.read_text()) if path.exists() else None
        om = old["_meta"] if old else None
    except (ValueError, KeyError, TypeError):
        return result
    if not om or "sets" not in om or any(om.get(k) != result["_meta"].get(k) for k in SAME_PROCEDURE):
        return result
    merged = json.loads(json.dumps(result))
    sets = merged["_meta"]["sets"]
    for set_name, table in om["sets"].items():
        for name, meta in table.items():
            if name in sets.get(set_name, {}):
                continue
            src = old if set_name == "tuned" else old.get("tuned_puma", {})
            dst = merged if set_name == "tuned" else merged.setdefault("tuned_puma", {})
            dst[name] = src[name]
            sets.setdefault(set_name, {})[name] = meta
    walls = list(om.get("wall_s_runs") or [om.get("wall_s_all_studies")])
    merged["_meta"]["wall_s_runs"] = walls + [result["_meta"]["wall_s_all_studies"]]
    return merged


#: The committed tracking/chattering points of the tune behind ``controllers/tuned_params.json``
#: (``puma560 tune --pareto-file``); ``puma560 paper`` draws its Pareto figure from it.
PARETO_PATH = Path(__file__).resolve().parent / "tune_pareto.json"


def pareto_points(summaries: list[dict[str, Any]], old: dict[str, Any] | None = None) -> dict[str, Any]:
    """``{"studies": {study: [[trial, tracking, chattering], ...]}}`` of every complete trial:
    tracking = the mean over the suite of the worst-joint RMSE (rad), chattering = the mean of
    ``c`` (module docstring).  Studies of ``old`` that ``summaries`` lacks are kept (a merge)."""
    studies = dict((old or {}).get("studies", {}))
    for s in summaries:
        studies[s["study"]] = [[t["number"], float(np.mean([c["rmse"] for c in t["scores"]])),
                                float(np.mean([c["chatter"] for c in t["scores"]]))]
                               for t in s["trials"] if t["state"] == "COMPLETE" and t["scores"]]
    return {"about": "complete trials of puma560 tune: [trial, mean worst-joint RMSE (rad), mean chattering "
                     "(max_j mean |dtau_j| per step / rated torque)] (benchmarks/tune.py: pareto_points)",
            "studies": dict(sorted(studies.items()))}


def pareto_figure(points: dict[str, Any], path: str | os.PathLike) -> Path:
    """Tracking (mean worst-joint RMSE, rad) against chattering (mean c) of every complete trial
    (:func:`pareto_points`), one panel per actuator mode, one colour per controller; each
    controller's Pareto front (no other trial is better in both) is a line."""
    from matplotlib.figure import Figure

    from .io import atomic_savefig

    studies = points["studies"]
    modes = [m for m in ACTUATOR_MODES if any(k.endswith(f"-{m}") for k in studies)]
    fig = Figure(figsize=(6 * len(modes), 4.5), layout="constrained")
    axes = fig.subplots(1, len(modes), squeeze=False)[0]
    names = list(SEARCH_SPACE)
    for ax, mode in zip(axes, modes):
        for key, rows in studies.items():
            name, m = key.rsplit("-", 1)
            if m != mode or not rows:
                continue
            pts = np.array(rows, dtype=float)[:, 1:]
            col = f"C{names.index(name) % 10}" if name in names else "k"
            ax.scatter(pts[:, 1], pts[:, 0], s=8, color=col, alpha=0.4)
            front = pts[np.argsort(pts[:, 1], kind="stable")]
            keep = np.array([p for k, p in enumerate(front) if p[0] <= np.min(front[: k + 1, 0])])
            ax.plot(keep[:, 1], keep[:, 0], color=col, lw=1.2, label=name)
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_xlabel("chattering: max_j mean |Δτ_j| per step / rated torque")
        ax.set_ylabel("tracking: mean worst-joint RMSE over the suite (rad)")
        ax.set_title(f"complete trials, actuator limits = {mode}")
        ax.grid(True, lw=0.3, which="both")
        ax.legend(fontsize=7)
    return atomic_savefig(fig, path)


def _check(names, trials, duration, sampler, workers, modes) -> None:
    from puma560 import controllers

    for name in names:
        controllers.controller_class(name)  # ValueError listing the names
        if name not in SEARCH_SPACE:
            raise ValueError(f"no search space for controller {name!r}; tunable: {sorted(SEARCH_SPACE)}")
    if not names:
        raise ValueError("--controllers must name at least one controller")
    if isinstance(trials, bool) or not isinstance(trials, int) or trials < 1:
        raise ValueError(f"--trials must be an integer >= 1, found {trials!r}")
    if not (isinstance(duration, (int, float)) and math.isfinite(duration) and ONSET_S[1] + 2.0 + 2.0 <= duration <= 20.0):
        raise ValueError(f"--duration must be in [{ONSET_S[1] + 4.0:g}, 20] s (the stability window needs 2 s after "
                         f"the last onset + 2 s), found {duration!r}")
    if sampler not in ("tpe", "cmaes", "random"):
        raise ValueError(f"--sampler must be one of tpe, cmaes, random, found {sampler!r}")
    if isinstance(workers, bool) or not isinstance(workers, int) or workers < 1:
        raise ValueError(f"--workers must be an integer >= 1, found {workers!r}")
    bad = [m for m in modes if m not in ACTUATOR_MODES]
    if bad or not modes:
        raise ValueError(f"--actuator-limits must be a non-empty list of {list(ACTUATOR_MODES)}, found {list(modes)!r}")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--controllers", default=",".join(SEARCH_SPACE),
                        help=f"comma-separated names (default: all: {','.join(SEARCH_SPACE)})")
    parser.add_argument("--trials", type=int, default=DEFAULT_TRIALS,
                        help=f"finished trials per study, the same for all (default {DEFAULT_TRIALS})")
    parser.add_argument("--duration", type=float, default=DEFAULT_DURATION,
                        help=f"training episode length, s (default {DEFAULT_DURATION:g}; at most 20)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--sampler", default="tpe", help="tpe (default), cmaes or random")
    parser.add_argument("--actuator-limits", default=",".join(ACTUATOR_MODES),
                        help="comma-separated modes: generous (-> tuned), puma (-> tuned_puma) (default: both)")
    parser.add_argument("--workers", type=int, default=2, help="processes; each runs whole studies (default 2)")
    parser.add_argument("--out", default="results/tune", help="output folder (default results/tune): tune.db, "
                        "trials.json, pareto.png, tuned_params.json")
    parser.add_argument("--storage", default=None, help="Optuna storage URL (default: sqlite:///<out>/tune.db)")
    parser.add_argument("--params-file", default=None,
                        help="also write the parameter file here (e.g. controllers/tuned_params.json)")
    parser.add_argument("--pareto-file", default=None,
                        help="also merge the trials' tracking/chattering points into this file "
                             "(e.g. benchmarks/tune_pareto.json, which puma560 paper draws)")
    from .cli import add_progress_argument

    add_progress_argument(parser, default=True)


def main(args: argparse.Namespace) -> int:
    from .io import atomic_write_json, check_out_dir, check_out_file, output_lock

    out = check_out_dir(args.out)  # first: before any episode runs
    params_file = check_out_file(args.params_file, "--params-file") if args.params_file else None
    pareto_file = check_out_file(args.pareto_file, "--pareto-file") if args.pareto_file else None
    names = [n.strip() for n in args.controllers.split(",") if n.strip()]
    modes = tuple(m.strip() for m in args.actuator_limits.split(",") if m.strip())
    _check(names, args.trials, args.duration, args.sampler, args.workers, modes)
    if args.storage is not None:
        check_storage_url(args.storage)
    with output_lock(out):
        result = tune(names, out=out, storage=args.storage, trials=args.trials, duration=args.duration, seed=args.seed,
                      sampler=args.sampler, workers=args.workers, modes=modes, progress=args.progress)
        atomic_write_json(out / "tuned_params.json", result)
        if params_file is not None:
            atomic_write_json(params_file, merge_params(params_file, result))
        if pareto_file is not None:
            old = json.loads(pareto_file.read_text()) if pareto_file.exists() else None
            atomic_write_json(pareto_file, pareto_points(json.loads((out / "trials.json").read_text())["studies"], old))
    import logging

    log = logging.getLogger(__name__)
    for set_name, table in result["_meta"]["sets"].items():
        for name, m in table.items():
            log.info("%s %-10s paper %.5f -> best %.5f (trial %s of %d, %d pruned)", set_name, name,
                     m["paper_objective_rad"] if m["paper_objective_rad"] is not None else float("nan"),
                     m["best_objective_rad"], m["best_trial"], m["trials"], m["pruned"])
    log.info("wrote %s in %.0f s", out / "tuned_params.json", result["_meta"]["wall_s_all_studies"])
    return 0
