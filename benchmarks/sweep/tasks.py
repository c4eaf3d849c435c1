"""The sweep's tasks: one per (scenario, policy) (:func:`make_tasks`), its run description
(:func:`task_spec`, a :class:`benchmarks.executor.RunSpec`), the metrics a worker computes
from its episode (:func:`task_metrics`) and its row of ``results.csv`` (:func:`task_row`)."""

from __future__ import annotations

import json
import time
from collections.abc import Mapping, Sequence
from typing import Any

from .results import _JSON_COLUMNS, ENV_ID, N_JOINTS
from .scenarios import fault_onsets, scenario_forcing_hz, scenario_recovery

__all__ = ["make_tasks", "task_spec", "task_metrics", "task_row", "run_task", "check_policies"]


def make_tasks(scenarios: Sequence[Mapping[str, Any]], policies: Sequence[str], *, seed: int,
               duration: float) -> list[dict[str, Any]]:
    """One task per (scenario, policy), scenario-major (every policy of scenario 0 first)."""
    return [
        {"scenario_index": s["index"], "scenario_id": s["id"], "scenario": s["spec"], "episode_seed": s["episode_seed"],
         "policy": p, "seed": int(seed), "duration": float(duration)}
        for s in scenarios for p in policies
    ]


def task_spec(task: Mapping[str, Any]):
    """The run of a task: ``Puma560-v0`` with the scenario's faults and disturbances, the
    task's duration and episode seed, and the policy with its options (``policy_options``:
    ``{"params", "policy_kwargs"}``)."""
    from puma560.benchmarks.executor import RunSpec

    scenario = task["scenario"]
    options = task.get("policy_options") or {}
    return RunSpec(env_id=ENV_ID, policy=task["policy"], duration=float(task["duration"]),
                   seed=int(task["episode_seed"]),
                   env_kwargs={"faults": list(scenario["faults"]), "disturbances": list(scenario["disturbances"])},
                   params=options.get("params", "paper"), policy_kwargs=options.get("policy_kwargs") or {})


def task_metrics(spec, result) -> dict[str, Any]:
    """The metric columns of a run (the executor's ``reduce``: runs in the worker)."""
    from puma560.benchmarks.metrics import episode_metrics

    scenario = {"faults": spec.env_kwargs["faults"], "disturbances": spec.env_kwargs["disturbances"]}
    m = episode_metrics(result, fault_onsets=fault_onsets(scenario), forcing_hz=scenario_forcing_hz(scenario))
    recovery_s, recovered = scenario_recovery(m)
    return {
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
    }


def task_row(task: Mapping[str, Any], outcome) -> dict[str, Any]:
    """The ``results.csv`` row of a task from its :class:`benchmarks.executor.RunOutcome`
    (see :data:`benchmarks.sweep.RESULT_COLUMNS`)."""
    scenario = task["scenario"]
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
        "error": outcome.error,
    }
    if outcome.error is None:
        row.update(outcome.value)
    row["wall_s"] = outcome.wall_s
    row["cpu_s"] = outcome.cpu_s
    return row


def run_task(task: Mapping[str, Any]) -> dict[str, Any]:
    """Run one task in this process and return its row (the executor inline, errors kept)."""
    from puma560.benchmarks.executor import Executor

    t0 = time.perf_counter()
    (outcome,) = Executor(1).run([task_spec(task)], reduce=task_metrics, errors="keep")
    outcome.wall_s = time.perf_counter() - t0
    return task_row(task, outcome)


def check_policies(policies: Sequence[str] | str, duration: float,
                   options: Mapping[str, Mapping[str, Any]] | None = None) -> list[str]:
    """The policy list, each built once on the plain env (so that a bad name fails here, with
    the list of names, and not inside a worker)."""
    from puma560.benchmarks.executor import build_env, build_policy

    if isinstance(policies, str):
        policies = [p.strip() for p in policies.split(",")]
    policies = [p for p in policies if p]
    if not policies:
        raise ValueError("policies must name at least one policy (e.g. --policies pid,afismc_do)")
    if len(set(policies)) != len(policies):
        raise ValueError(f"policies must not repeat a name, got {policies}")
    specs = [task_spec({"scenario": {"faults": [], "disturbances": []}, "policy": p, "duration": duration,
                        "episode_seed": 0, "policy_options": (options or {}).get(p)}) for p in policies]
    env = build_env(specs[0])
    try:
        for s in specs:
            build_policy(s, env)
    finally:
        env.close()
    return list(policies)
