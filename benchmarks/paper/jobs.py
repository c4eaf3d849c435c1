"""The jobs of ``puma560 paper``: its scenarios, controllers and actuator modes, one episode
(:func:`run_job`) and their run on the benchmarks' executor (:func:`_run_jobs`).

One module below :mod:`benchmarks.paper` (which builds the job lists and writes the outputs)
and the report sections that run jobs of their own (:mod:`benchmarks.paper.mechanism`,
:mod:`benchmarks.paper.measurement`), so that none of them imports another.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np

from ..metrics import STABILITY_FIELDS

__all__ = ["SCENARIOS", "CONTROLLERS", "FIGURE_POLICIES", "TRACE_SIGNALS", "SWEEP_EFFECTIVENESS", "ACTUATOR_MODES", "PAPER_DATA_PATH",
           "lumped_disturbance", "tuned_entry", "job_spec", "run_job"]

#: scenario -> env id
SCENARIOS = {"normal": "Puma560-v0", "fault": "Puma560Fault-v0"}
#: The controllers of the comparison, in the order of the report.
CONTROLLERS = ["ctc", "pid", "nftsmc", "afismc_do", "ismc", "fismc", "fismc_do", "pid_joint"]
#: Policies whose trajectories the figures draw (Figs. 3-8 show these four).
FIGURE_POLICIES = ["ctc", "pid", "nftsmc", "afismc_do"]
#: Controller signals kept for the figures.
TRACE_SIGNALS = ("disturbance_estimate", "fls_output", "k_s", "rho_hat")
#: Remaining effectiveness of actuator 2 in the gain-fault sweep (0.15 is (71)).
SWEEP_EFFECTIVENESS = (1.0, 0.5, 0.3, 0.15)
#: The actuator modes of the comparison (the env's ``action_limits``): the paper's setting
#: (10x the PUMA's rated torques; the paper has no input limits) and the rated torques.
ACTUATOR_MODES = ("generous", "puma")
#: The paper's printed numbers (Tables I-III, the fault onsets): ``benchmarks/paper_data.json``.
PAPER_DATA_PATH = Path(__file__).resolve().parent.parent / "paper_data.json"


def _paper_data() -> dict[str, Any]:
    return json.loads(PAPER_DATA_PATH.read_text())


def _jsonable_params(policy: Any) -> dict[str, Any]:
    params = getattr(policy, "params", None)
    if not isinstance(params, dict):
        return {}
    out = {}
    for k, v in params.items():
        out[k] = np.asarray(v).tolist() if isinstance(v, np.ndarray) else v
    return out


def lumped_disturbance(result: Any) -> np.ndarray:
    """True lumped disturbance ``δ + Ξ`` of (8), rad/s², ``(T, n)``.

    ``M⁻¹(q_start[k]) (friction_torque[k] + disturbance_torque[k] + fault_torque[k])``, with
    the nominal ``M`` of :class:`controllers.nominal.NominalModel` (equal to the plant's:
    the benchmark has no model error unless asked for).
    """
    from puma560.controllers.nominal import NominalModel

    n = result.n
    nom = NominalModel(n)
    q = result.q_start
    torque = result.friction_torque + result.disturbance_torque + result.fault_torque
    out = np.empty_like(torque)
    for k in range(result.steps):
        M = nom.mass_matrix(q[k : k + 1])[0]
        out[k] = np.linalg.solve(M, torque[k])
    return out


def tuned_entry(params: Any, mode: str, policy: str) -> Any:
    """The entry of ``controllers/tuned_params.json`` a row of set ``params`` loads: under the
    PUMA limits (``mode == "puma"``) the ``tuned`` rows load ``tuned_puma`` (tuned under those
    limits by ``puma560 tune``) where the file has it for ``policy``; otherwise ``params`` itself."""
    if params != "tuned" or mode != "puma":
        return params
    from puma560 import controllers

    try:
        table = json.loads(controllers.TUNED_PARAMS_PATH.read_text())
    except (OSError, ValueError):
        return params
    return "tuned_puma" if policy in (table.get("tuned_puma") or {}) else params


def job_spec(job: dict[str, Any]):
    """The run of a job (:class:`benchmarks.executor.RunSpec`): its env (``env_kwargs``'
    ``action_limits`` is the actuator mode), its policy with the parameter-set entry it loads
    (:func:`tuned_entry`; RL policies: their weights) and its ``overrides`` on top."""
    from ..executor import RunSpec
    from ..policies import is_controller

    kwargs = dict(job.get("env_kwargs") or {})
    mode = kwargs.pop("action_limits", None)
    entry = tuned_entry(job["params"], mode or "generous", job["policy"])
    return RunSpec(env_id=job["env_id"], env_kwargs=kwargs, actuator_mode=mode, policy=job["policy"],
                   params=entry if is_controller(job["policy"]) else "paper",
                   policy_kwargs=job.get("overrides") or {}, seed=job["seed"], duration=job["duration"])


def run_job(job: dict[str, Any]) -> dict[str, Any]:
    """One episode: ``{"scenario", "env_id", "env_kwargs", "policy", "params", "seed", "duration",
    "trace", "progress", "position", "fault_onsets"}`` (optional ``"overrides"``: parameter values
    replaced in the set, ``"trace_signals"``: the controller signals kept in the trace, default
    :data:`TRACE_SIGNALS`) -> ``{"row", "trace"}``.  The env and the policy are those of
    :func:`job_spec`."""
    from ..evaluate import evaluate
    from ..executor import build_env, build_policy
    from ..metrics import episode_metrics

    spec = job_spec(job)
    params = job["params"]
    entry = tuned_entry(params, (job.get("env_kwargs") or {}).get("action_limits", "generous"), job["policy"])
    env = build_env(spec)
    try:
        policy = build_policy(spec, env)
        progress = job.get("progress", False)
        if isinstance(progress, dict):
            progress = {**progress, "desc": f"{job['policy']}|{params}|{job['scenario']}"}
        result = evaluate(policy, env, seed=spec.seed, record=True, progress=progress, policy_name=job["policy"])
    finally:
        env.close()
    m = episode_metrics(result, fault_onsets=job.get("fault_onsets"))
    row: dict[str, Any] = {
        "scenario": job["scenario"],
        "env_id": job["env_id"],
        "actuator_limits": (job.get("env_kwargs") or {}).get("action_limits", "generous"),
        "policy": job["policy"],
        "params": params,
        "seed": job["seed"],
        "duration_s": m["duration_s"],
        **{k: m[k] for k in ("rmse", "rmse_mean", "rmse_max", "max_abs_error", "rms_torque", "chattering", "faults",
                             "diverged", "diverged_at_s", "steps", "wall_s", *STABILITY_FIELDS)},
        "do_error_rms": None,
        "do_true_rms": None,
        "parameters": _jsonable_params(policy),
        "params_entry": entry,
    }
    trace = None
    if "disturbance_estimate" in result.signals and "fls_output" in result.signals:
        lumped = lumped_disturbance(result)
        true_delta = lumped - result.signals["fls_output"]  # Δ = ζ + Ξ of (33)
        err = result.signals["disturbance_estimate"] - true_delta
        row["do_error_rms"] = np.sqrt(np.mean(err**2, axis=0)).tolist()
        row["do_true_rms"] = np.sqrt(np.mean(true_delta**2, axis=0)).tolist()
    if job.get("trace"):
        f32 = np.float32
        trace = {"action_limits": result.action_limits, "t": result.t.astype(f32), "q": result.q.astype(f32), "q_d": result.q_d.astype(f32),
                 "e": result.e.astype(f32), "tau": result.tau.astype(f32),
                 "applied_torque": result.applied_torque.astype(f32),
                 "signals": {k: v.astype(f32) for k, v in result.signals.items()
                             if k in (job.get("trace_signals") or TRACE_SIGNALS)}}
        if row["do_error_rms"] is not None:
            trace["lumped"] = lumped.astype(f32)
            trace["true_delta"] = true_delta.astype(f32)
    return {"row": row, "trace": trace}


def _run_jobs(jobs: list[dict[str, Any]], *, workers: int, progress: bool) -> list[dict[str, Any]]:
    """Run jobs on the benchmarks' executor (:class:`benchmarks.executor.Executor`, in
    ``workers`` processes when > 1), results in job order."""
    from ..executor import Executor

    if workers <= 1 or len(jobs) <= 1:
        return Executor(1).map(run_job, [{**job, "progress": progress} for job in jobs])
    from tqdm import tqdm

    bar = tqdm(total=len(jobs), desc="paper runs", unit="run", disable=not progress)

    def done(i: int, result: dict[str, Any]) -> None:
        job = jobs[i]
        bar.set_postfix_str(f"{job['policy']}|{job['params']}|{job['scenario']} {result['row']['wall_s']:.1f}s")
        bar.update(1)

    try:
        return Executor(workers).map(
            run_job, [{**job, "progress": {"position": 1 + i % workers} if progress else False}
                      for i, job in enumerate(jobs)], on_result=done)
    finally:
        bar.close()
