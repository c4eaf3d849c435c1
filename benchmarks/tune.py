"""``puma560 tune``: one documented, equal-budget gain search for every controller.

The paper chose its gains "based on trial and error" and names "obtaining the
optimal parameters" as future work (Section VI).  This is that search, run the
same way for every controller so that the ``tuned`` comparison stays fair:

* **Search space.**  Each controller's main gains (:data:`SEARCH_SPACE`), each
  log-uniform over ``[value / 10, value * 10]`` around its Table I value (or its
  documented default where Table I is silent).  Every other parameter stays at
  its ``paper`` value.
* **Budget.**  The same number of candidates for every controller
  (``--trials``, default 18), in two phases: two thirds global (candidate 0 is
  the ``paper`` set itself, the others log-uniform draws), then one third local,
  log-normal perturbations (sigma = ln(10)/4) of the phase-1 best, kept in the
  range.  One seeded generator per controller and phase, from ``--seed`` and the
  controller's name.
* **Objective.**  The geometric mean, over ``--scenarios`` training scenarios,
  of the mean joint RMSE (rad) (:func:`objective_of`); a diverged episode (or a
  candidate the law rejects) scores ``DIVERGED_PENALTY``.  The
  training scenarios are draws of :class:`envs.ScenarioSampler` (its default
  distribution: random gain, bias, stuck and intermittent faults, abrupt or
  incipient, with random disturbances and payloads) on ``Puma560-v0``'s plant
  (friction (68)), ``--duration`` s long, seeded from ``--seed + 1``.  The
  search never sees the two evaluation scenarios (``Puma560-v0`` and
  ``Puma560Fault-v0`` over 40 s).
* **Result.**  The best candidate per controller goes to
  ``controllers/tuned_params.json``, which ``make_controller(name, env,
  params="tuned")`` loads; its ``_meta`` entry records the procedure, the
  seeds, the budget, the versions and every candidate's score.
"""

from __future__ import annotations

import argparse
import math
import time
import zlib
from concurrent.futures import ProcessPoolExecutor
from typing import Any

import numpy as np

HELP = "equal-budget random search of every controller's gains on randomised fault scenarios"

__all__ = ["SEARCH_SPACE", "DIVERGED_PENALTY", "training_scenarios", "candidates", "tune", "add_arguments", "main"]

#: controller -> the parameters searched (log-uniform over [x/10, 10x] around the paper value)
SEARCH_SPACE: dict[str, tuple[str, ...]] = {
    "pid": ("Kp", "Ki", "Kd"),
    "pid_joint": ("Kp", "Ki", "Kd"),
    "ctc": ("Kp", "Kd"),
    "nftsmc": ("k1", "k2", "rho_hat0", "nu"),
    "ismc": ("lam", "K1", "K2", "rho"),
    "fismc": ("lam", "K1", "K2", "vartheta", "Gamma"),
    "fismc_do": ("lam", "K1", "K2", "K_o", "eps_bar"),
    "afismc_do": ("lam", "K1", "K2", "K_o", "mu1", "v0"),
}

#: search range factor: [value / RANGE_FACTOR, value * RANGE_FACTOR]
RANGE_FACTOR = 10.0

#: lower bounds that the laws themselves impose, above the range's: (40) needs lambda_min(K_o) > 1/2
FLOORS = {"K_o": 0.55}

#: share of the candidates drawn globally (phase 1); the rest perturb the phase-1 best (phase 2)
GLOBAL_FRACTION = 2.0 / 3.0

#: objective value of a diverged training episode, rad
DIVERGED_PENALTY = 10.0


def _paper_values(name: str) -> dict[str, float]:
    from puma560 import controllers

    cls = controllers.controller_class(name)
    out = {}
    for key in SEARCH_SPACE[name]:
        default = cls.PARAMETERS[key].default
        out[key] = float(np.asarray(default, dtype=float).reshape(-1)[0])
    return out


def candidates(name: str, trials: int, seed: int) -> list[dict[str, float]]:
    """The ``trials`` candidate parameter sets of ``name``: the paper set, then random ones."""
    if name not in SEARCH_SPACE:
        raise ValueError(f"no search space for controller {name!r}; tunable: {sorted(SEARCH_SPACE)}")
    paper = _paper_values(name)
    rng = np.random.default_rng([seed, zlib.crc32(name.encode())])
    out = [dict(paper)]
    log_f = math.log(RANGE_FACTOR)
    for _ in range(trials - 1):
        cand = {}
        for key, value in paper.items():
            if value == 0.0:
                cand[key] = float(rng.uniform(0.0, 1.0))
            else:
                cand[key] = max(float(value * math.exp(rng.uniform(-log_f, log_f))), FLOORS.get(key, 0.0))
        if name in ("pid", "pid_joint"):
            # keep the characteristic polynomial s^3 + Kd s^2 + Kp s + Ki Hurwitz-feasible
            cand["Ki"] = min(cand["Ki"], 0.9 * cand["Kp"] * cand["Kd"])
        out.append(cand)
    return out


def local_candidates(name: str, centre: dict[str, float], count: int, seed: int) -> list[dict[str, float]]:
    """``count`` log-normal perturbations (sigma = ln(RANGE_FACTOR) / 4) of ``centre``,
    kept inside the search range."""
    paper = _paper_values(name)
    rng = np.random.default_rng([seed, zlib.crc32(name.encode()), 2])
    log_f = math.log(RANGE_FACTOR)
    out = []
    for _ in range(count):
        cand = {}
        for key, value in centre.items():
            lo, hi = max(paper[key] / RANGE_FACTOR, FLOORS.get(key, 0.0)), paper[key] * RANGE_FACTOR
            cand[key] = float(min(max(value * math.exp(rng.normal(0.0, log_f / 4.0)), lo), hi)) if value else value
        if name in ("pid", "pid_joint"):
            cand["Ki"] = min(cand["Ki"], 0.9 * cand["Kp"] * cand["Kd"])
        out.append(cand)
    return out


def training_scenarios(n: int, seed: int, duration: float) -> list[dict[str, Any]]:
    """``n`` scenarios from the default :class:`envs.ScenarioSampler`, seeded from ``seed``."""
    from puma560 import envs

    sampler = envs.ScenarioSampler()
    return [sampler.sample(np.random.default_rng([seed, i]), duration=duration, active_joints=3) for i in range(n)]


def _score(task: tuple[str, dict[str, float], dict[str, Any], float, int]) -> float:
    """Objective of one (controller, candidate, scenario): mean joint RMSE or the penalty."""
    name, params, scenario, duration, seed = task
    import gymnasium as gym

    from puma560 import controllers
    from puma560 import envs  # noqa: F401
    from puma560.benchmarks.evaluate import evaluate
    from puma560.benchmarks.metrics import episode_metrics

    env = gym.make("Puma560-v0", duration=duration, faults=scenario["faults"],
                   disturbances=scenario["disturbances"])
    try:
        try:
            policy = controllers.make_controller(name, env, params=params)
        except ValueError:  # a candidate the law's own conditions reject, e.g. (40): scored as a failure
            return DIVERGED_PENALTY
        result = evaluate(policy, env, seed=seed, record=False)
    finally:
        env.close()
    metrics = episode_metrics(result)
    if metrics["diverged"] or not math.isfinite(metrics["rmse_mean"]):
        return DIVERGED_PENALTY
    return min(float(metrics["rmse_mean"]), DIVERGED_PENALTY)


def tune(names: list[str], *, trials: int = 18, n_scenarios: int = 4, duration: float = 10.0, seed: int = 0,
         workers: int = 2, progress: bool = True) -> dict[str, Any]:
    """Run the search; returns ``{name: best params, "_meta": {...}}``."""
    from puma560 import controllers
    from puma560.benchmarks.io import versions

    for name in names:
        controllers.controller_class(name)  # ValueError listing the names
        if name not in SEARCH_SPACE:
            raise ValueError(f"no search space for controller {name!r}; tunable: {sorted(SEARCH_SPACE)}")
    if trials < 1 or n_scenarios < 1:
        raise ValueError("trials and scenarios must be at least 1")
    if not (duration > 0 and math.isfinite(duration)):
        raise ValueError(f"duration must be a positive number of seconds, got {duration!r}")
    scenarios = training_scenarios(n_scenarios, seed + 1, duration)
    n_global = max(1, math.ceil(trials * GLOBAL_FRACTION))
    t0 = time.perf_counter()
    # phase 1: the paper set and global random candidates
    cands = {name: candidates(name, n_global, seed) for name in names}
    scores = _scores(cands, scenarios, duration, seed, workers, progress, "tune 1/2")
    # phase 2: local perturbations of each controller's phase-1 best (same count for all)
    if trials > n_global:
        local = {name: local_candidates(name, cands[name][int(np.argmin(objective_of(scores[name])))],
                                        trials - n_global, seed) for name in names}
        local_scores = _scores(local, scenarios, duration, seed, workers, progress, "tune 2/2")
        for name in names:
            cands[name] = cands[name] + local[name]
            scores[name] = np.concatenate([scores[name], local_scores[name]])
    wall = time.perf_counter() - t0
    out: dict[str, Any] = {}
    log = {}
    for name in names:
        objective = objective_of(scores[name])
        best = int(np.argmin(objective))
        out[name] = cands[name][best]
        log[name] = {
            "best_candidate": best,
            "best_objective_rad": float(objective[best]),
            "paper_objective_rad": float(objective[0]),
            "candidates": [{"params": cands[name][c], "objective_rad": float(objective[c]),
                            "phase": 1 if c < n_global else 2,
                            "per_scenario_rad": scores[name][c].tolist()} for c in range(len(cands[name]))],
        }
    out["_meta"] = {
        "procedure": "seeded random search, log-uniform over [x/10, 10x] around the paper values of SEARCH_SPACE "
                     "(2/3 of the trials, candidate 0 = paper), then log-normal perturbations of the best (1/3); "
                     "objective = geometric mean over training scenarios of the mean joint RMSE, "
                     f"diverged = {DIVERGED_PENALTY} rad (benchmarks/tune.py)",
        "search_space": {name: list(SEARCH_SPACE[name]) for name in names},
        "range_factor": RANGE_FACTOR,
        "trials_per_controller": trials,
        "training_scenarios": scenarios,
        "scenario_seed": seed + 1,
        "search_seed": seed,
        "episode_duration_s": duration,
        "env": "Puma560-v0 plant (friction (68)) with the sampled faults and disturbances",
        "wall_s": wall,
        "versions": versions(),
        "log": log,
    }
    return out


def objective_of(per_scenario: np.ndarray) -> np.ndarray:
    """The search objective of each candidate (row): the geometric mean over the training
    scenarios of the mean joint RMSE.  A geometric mean weighs a 2x improvement the same in
    every scenario, so one scenario no controller can handle (a stuck gravity-loaded joint)
    does not drown the others."""
    return np.exp(np.mean(np.log(np.maximum(per_scenario, 1e-12)), axis=1))


def _scores(cands: dict[str, list[dict[str, float]]], scenarios, duration, seed, workers, progress, desc):
    """Objective of every (controller, candidate, scenario): ``{name: (n_candidates, n_scenarios)}``."""
    tasks, index = [], []
    for name, cand_list in cands.items():
        for c, params in enumerate(cand_list):
            for s_, scen in enumerate(scenarios):
                tasks.append((name, params, scen, duration, seed))
                index.append((name, c, s_))
    if workers > 1:
        import multiprocessing as mp

        with ProcessPoolExecutor(max_workers=workers, mp_context=mp.get_context("spawn")) as pool:
            values = list(_progress(pool.map(_score, tasks, chunksize=1), len(tasks), progress, desc))
    else:
        values = list(_progress(map(_score, tasks), len(tasks), progress, desc))
    table = {name: np.zeros((len(c), len(scenarios))) for name, c in cands.items()}
    for (name, c, s_), value in zip(index, values):
        table[name][c, s_] = value
    return table


def _progress(iterable, total: int, enabled: bool, desc: str = "tune"):
    if not enabled:
        yield from iterable
        return
    from tqdm import tqdm

    yield from tqdm(iterable, total=total, desc=desc, unit="episode")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--controllers", default=",".join(SEARCH_SPACE),
                        help=f"comma-separated names (default: all: {','.join(SEARCH_SPACE)})")
    parser.add_argument("--trials", type=int, default=18, help="candidates per controller, the same for all (default 18)")
    parser.add_argument("--scenarios", type=int, default=4, help="training scenarios per candidate (default 4)")
    parser.add_argument("--duration", type=float, default=10.0, help="training episode length, s (default 10)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--workers", type=int, default=2, help="processes (default 2)")
    parser.add_argument("--out", default=None, help="parameter file (default controllers/tuned_params.json)")


def main(args: argparse.Namespace) -> int:
    from puma560 import controllers
    from puma560.benchmarks.io import atomic_write_json, check_out_file, output_lock

    out = check_out_file(args.out or controllers.TUNED_PARAMS_PATH)  # first: before any episode runs
    names = [n.strip() for n in args.controllers.split(",") if n.strip()]
    # One tuning at a time writes the file: a second `puma560 tune` to it is refused (exit 2).
    with output_lock(out, folder=False):
        result = tune(names, trials=args.trials, n_scenarios=args.scenarios, duration=args.duration, seed=args.seed,
                      workers=args.workers)
        atomic_write_json(out, result)
    for name in names:
        log = result["_meta"]["log"][name]
        print(f"{name:<10} paper {log['paper_objective_rad']:.5f} rad -> tuned {log['best_objective_rad']:.5f} rad "
              f"(candidate {log['best_candidate']}): {result[name]}")
    import logging

    logging.getLogger(__name__).info("wrote %s in %.0f s", out, result["_meta"]["wall_s"])
    return 0
