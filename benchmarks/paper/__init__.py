"""``puma560 paper``: the paper's comparison (Tables II-III, Figs. 2-8) as one command.

Runs every controller (CTC, PID, NFTSMC, AFISMC-DO; the ablation ISMC, FISMC, FISMC-DO;
the independent-joint PID ``pid_joint`` as an extra row) and the shipped RL policies on the
two scenarios of Section V,

* ``normal``: ``Puma560-v0``, friction (68) + load (69), reference (70);
* ``fault``:  ``Puma560Fault-v0``, the same plus the faults (71),

for each parameter set (``paper``: Table I; ``tuned``: ``controllers/tuned_params.json``,
skipped with a note in the report while that file does not exist; under the ``puma`` limits
the ``tuned`` rows load that file's ``tuned_puma`` set, tuned under those limits, and say so in
``params_entry``), and for each actuator
mode (the env's ``action_limits``: ``generous``, 10x the PUMA's rated torques, the paper's
setting; ``puma``, the rated torques; every row has ``actuator_limits``).  Each run is one
deterministic episode through :func:`benchmarks.evaluate.evaluate`.

Outputs in ``--out`` (default ``results/paper``), every file written atomically:

* ``metrics.json`` (list of rows, see :func:`run_paper`) and ``metrics.csv`` (same rows);
* ``run.json``: versions, seed, duration, parameter values, skipped sets, wall times;
* ``readme_table.md`` (the README's results table) and ``readme_results.json`` (its
  snapshot of the rows; :mod:`benchmarks.readme_results` copies it into the README);
* ``mechanism.json``: the evidence runs for claims that fail (gain-fault sweep; under ``loop``
  the loop-level mechanism of :mod:`benchmarks.paper.mechanism`);
* ``fls_share.json``: the FLS's share of AFISMC-DO's control (:mod:`benchmarks.paper.fls_share`),
  rendered into the report;
* ``measurement.json``: the section "Beyond the paper: measurement" (:mod:`benchmarks.paper.measurement`;
  skipped with ``--no-measurement``);
* ``report.md`` (:mod:`benchmarks.paper.report`) and ``figures/<params>/*.png``
  (:mod:`benchmarks.paper.figures`).

The true lumped disturbance of Fig. 2 is ``Δ = δ + Ξ − Ŵᵀψ(Z)`` of (33) (``ζ + Ξ``), with
``δ + Ξ = M⁻¹(q)(friction_torque + disturbance_torque + fault_torque)`` (8): the
generalised torques the plant received beyond the command (``info`` of the env, means over
the control interval), mapped through the *nominal* ``M(q)`` at the start of the interval
(the state the controller used), and ``Ŵᵀψ`` the controller's ``fls_output`` signal.  It
is compared with the DO's output ``Δ̂`` (``disturbance_estimate``) of the same step.
"""

from __future__ import annotations

import argparse
import json
import os
import time
from pathlib import Path
from typing import Any

import numpy as np

HELP = "Run the paper's comparison (Tables II-III, Figs. 2-8) on both scenarios and write metrics, figures and report.md."

__all__ = ["SCENARIOS", "ACTUATOR_MODES", "STABILITY_FIELDS", "CONTROLLERS", "FIGURE_POLICIES", "run_paper", "run_job", "lumped_disturbance",
           "gain_fault_sweep", "add_arguments", "main"]

from ..metrics import STABILITY_FIELDS  # the stability test's fields of a row
from .jobs import (  # noqa: F401  (re-exported: the paper's public names)
    ACTUATOR_MODES,
    CONTROLLERS,
    FIGURE_POLICIES,
    PAPER_DATA_PATH,
    _jsonable_params,
    lumped_disturbance,
    _paper_data,
    run_job,
    _run_jobs,
    SCENARIOS,
    SWEEP_EFFECTIVENESS,
    TRACE_SIGNALS,
    tuned_entry,
)
ROW_FIELDS = ["scenario", "env_id", "actuator_limits", "policy", "params", "seed", "duration_s", "rmse", "rmse_mean",
              "rmse_max", "max_abs_error", "rms_torque", "chattering", "faults", "diverged", "diverged_at_s", "steps",
              "wall_s", *STABILITY_FIELDS, "do_error_rms", "do_true_rms", "parameters"]


def load_k_o(policy: str, params: str) -> list:
    """The observer gain ``K_o`` of ``policy`` in parameter set ``params`` (as a nested list)."""
    from puma560 import controllers

    c = controllers.make_controller(policy, None, params=params, active_joints=3, control_dt=1e-3)
    return np.asarray(c.params["K_o"]).tolist()


def gain_fault_sweep(*, params: str, duration: float, seed: int, workers: int, progress: bool,
                     effectiveness=SWEEP_EFFECTIVENESS, policy: str = "afismc_do") -> dict[str, Any]:
    """Evidence run for the gain-fault mechanism: AFISMC-DO under a loss of effectiveness of
    actuator 2 only, ``g`` = remaining effectiveness, onset at 75 % of the run (30 s of 40).

    With ``τ_c = g u`` the lumped disturbance contains ``(g − 1) Λu`` and ``u`` contains
    ``−Λ⁻¹Δ̂`` (59), so ``dΔ̂/dt = K_o(Δ − Δ̂)`` becomes ``dΔ̂/dt ≈ −g K_o Δ̂ + ...``: the
    observer's effective pole is ``g λ(K_o)`` instead of ``λ(K_o)``.  The sweep reports, per
    ``g``, that pole and the measured joint-2 RMSE after the onset, the max error and
    divergence.  A last run repeats the smallest ``g`` with ``K_o / g`` (the effective pole
    restored).  That the run then stays stable does not by itself make the slow observer the
    mechanism: :mod:`benchmarks.paper.mechanism` shows what ``K_o/g`` restores in the loop.
    """
    onset = round(0.75 * duration, 6)
    base = {"env_id": SCENARIOS["normal"], "policy": policy, "params": params, "seed": seed, "duration": duration,
            "trace": False, "fault_onsets": [onset]}
    jobs, cases = [], []
    for g in effectiveness:
        faults = [] if g >= 1.0 else [{"type": "gain", "joint": 2, "value": float(g), "onset": onset}]
        jobs.append({**base, "scenario": f"gain2_{g:g}", "env_kwargs": {"faults": faults}})
        cases.append((float(g), None))
    # Counter-test of the mechanism: the smallest g with K_o divided by g, i.e. the
    # effective DO pole g K_o restored to its fault-free value.
    g_min = float(min(effectiveness))
    if g_min < 1.0:
        probe = load_k_o(policy, params)
        jobs.append({**base, "scenario": f"gain2_{g_min:g}_Ko_over_g",
                     "env_kwargs": {"faults": [{"type": "gain", "joint": 2, "value": g_min, "onset": onset}]},
                     "overrides": {"K_o": (np.asarray(probe) / g_min).tolist()}})
        cases.append((g_min, "K_o / g"))
    out = _run_jobs(jobs, workers=workers, progress=progress)
    rows = []
    for (g, variant), res in zip(cases, out):
        r = res["row"]
        K_o = np.atleast_2d(np.asarray(r["parameters"]["K_o"], dtype=float))
        k_min = float(np.linalg.eigvalsh(K_o).min())
        after = r["faults"][0]["rmse_after"] if r["faults"] else None
        rows.append({"effectiveness": g, "variant": variant, "K_o_min": k_min, "do_pole_per_s": g * k_min,
                     "do_time_constant_s": 1.0 / (g * k_min),
                     "rmse_after_onset": after, "rmse": r["rmse"], "max_abs_error": r["max_abs_error"],
                     "diverged": r["diverged"], "diverged_at_s": r["diverged_at_s"],
                     **{k: r[k] for k in STABILITY_FIELDS},
                     "do_error_rms": r["do_error_rms"]})
    return {"policy": policy, "params": params, "onset_s": onset, "duration_s": duration, "joint": 2, "rows": rows}


#: Initial NFTSMC gains ρ̂(0) of the sensitivity runs (rad/s²); the paper does not state it.
RHO_HAT0_VALUES = (0.0, 10.0, 50.0)


def rho_hat0_sweep(*, params: str, duration: float, seed: int, workers: int, progress: bool,
                   base_rows: list[dict], values=RHO_HAT0_VALUES) -> dict[str, Any]:
    """NFTSMC on both scenarios for each ρ̂(0) in ``values`` (other parameters: set ``params``).

    Rows of the main run whose ``rho_hat0`` equals a value are reused.
    """
    onsets = [o for o in _paper_data()["fault_onsets_s"] if o < duration]
    have = {}
    for r in base_rows:
        if r["policy"] == "nftsmc" and r["params"] == params:
            have[(r["scenario"], float(np.max(r["parameters"]["rho_hat0"])))] = r
    jobs, keys = [], []
    for v in values:
        for scen, env_id in SCENARIOS.items():
            if (scen, float(v)) in have:
                continue
            jobs.append({"scenario": scen, "env_id": env_id, "env_kwargs": {}, "policy": "nftsmc", "params": params,
                         "overrides": {"rho_hat0": float(v)}, "seed": seed, "duration": duration, "trace": False,
                         "fault_onsets": onsets})
            keys.append((scen, float(v)))
    for key, res in zip(keys, _run_jobs(jobs, workers=workers, progress=progress)):
        have[key] = res["row"]
    rows = []
    for v in values:
        pick = {s: have[(s, float(v))] for s in SCENARIOS}
        rows.append({"rho_hat0": float(v), **{s: {k: r[k] for k in ("rmse", "rmse_mean", "diverged", "diverged_at_s")}
                                              for s, r in pick.items()}})
    return {"params": params, "rows": rows}


def _parse_list(value: str | None, allowed: list[str] | None, field: str) -> list[str] | None:
    if value is None:
        return None
    items = [v.strip() for v in value.split(",") if v.strip()]
    if not items:
        raise ValueError(f"{field} must be a comma-separated list, found {value!r}")
    if allowed is not None:
        bad = [v for v in items if v not in allowed]
        if bad:
            raise ValueError(f"{field}: unknown value(s) {bad}. Available: {allowed}")
    return items


def run_paper(out_dir: str | os.PathLike = "results/paper", **kwargs: Any) -> dict[str, Any]:
    """Run the comparison into ``out_dir`` (:func:`_run_paper`, with the same arguments).

    ``out_dir`` is checked first (:func:`benchmarks.io.check_out_dir`: a ValueError naming
    ``--out`` if it is a file, lies under one or is not writable) and then held by this
    process for the whole run (:func:`benchmarks.io.output_lock`): a second
    ``puma560 paper`` into the same folder is refused at once (exit 2).
    """
    from .. import io

    out = io.check_out_dir(out_dir)
    with io.output_lock(out):
        return _run_paper(out, **kwargs)


def _run_paper(
    out_dir: str | os.PathLike = "results/paper",
    *,
    duration: float = 40.0,
    policies: list[str] | None = None,
    seed: int = 0,
    params_sets: tuple[str, ...] | list[str] = ("paper", "tuned"),
    workers: int | None = None,
    progress: bool = True,
    figures: bool = True,
    mechanism: bool = True,
    actuator_modes: tuple[str, ...] | list[str] = ACTUATOR_MODES,
    measurement: bool = True,
) -> dict[str, Any]:
    """Run the comparison and write every output (see the module docstring).

    Parameters
    ----------
    out_dir : path
    duration : float
        Episode length, s (40 in the paper: faults at 20 s and 30 s).
    policies : list of str, optional
        Default: :data:`CONTROLLERS` plus the shipped RL policies.
    seed : int
    params_sets : sequence of {"paper", "tuned"}
        ``"tuned"`` is skipped (with a note) while ``controllers/tuned_params.json`` is missing.
    workers : int, optional
        Processes (default ``min(2, os.cpu_count())``).
    progress, figures, mechanism : bool
        Progress bars; draw the figures; run the evidence runs for failing claims (in the
        ``generous`` mode, the paper's setting).
    actuator_modes : sequence of {"generous", "puma"}
        The env's ``action_limits`` of each copy of the comparison (:data:`ACTUATOR_MODES`).

    Returns
    -------
    dict
        ``{"rows": [...], "meta": {...}, "mechanism": {...}}``.  Each row: ``scenario``,
        ``env_id``, ``actuator_limits`` ("generous"/"puma"), ``policy``, ``params``
        ("paper"/"tuned" or the RL policy's name),
        ``seed``, ``duration_s``, ``rmse``/``max_abs_error`` (rad), ``rms_torque`` (N m),
        ``chattering`` (N m/s) per joint, ``rmse_mean``, ``rmse_max``, ``faults`` (per onset
        20 s and 30 s: RMSE before/after, recovery band and time, see
        :func:`benchmarks.metrics.episode_metrics`), ``diverged``, ``diverged_at_s``,
        ``steps``, ``wall_s``, the stability test's fields (:data:`STABILITY_FIELDS`,
        :func:`benchmarks.metrics.stability`), ``do_error_rms`` (DO controllers: RMS of ``Δ̂ − Δ``, rad/s²),
        ``parameters`` (the values used).
    """
    from puma560 import controllers
    from puma560 import envs

    from .. import io
    from ..policies import available_policies, check_policy_spec, is_factory_spec, rl_policy_names

    t_start = time.perf_counter()
    if isinstance(duration, bool) or not isinstance(duration, (int, float)) or not np.isfinite(duration) or duration <= 0:
        raise ValueError(f"duration must be a positive number of seconds, found {duration!r}")
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)):
        raise ValueError(f"seed must be an integer, found {seed!r}")
    bad = [p for p in params_sets if p not in ("paper", "tuned")]
    if bad or not params_sets:
        raise ValueError(f"params must be a non-empty list of 'paper' and/or 'tuned', found {list(params_sets)!r}")
    bad = [m for m in actuator_modes if m not in ACTUATOR_MODES]
    if bad or not actuator_modes:
        raise ValueError(f"actuator_modes must be a non-empty list of {list(ACTUATOR_MODES)}, found {list(actuator_modes)!r}")
    actuator_modes = list(dict.fromkeys(actuator_modes))
    rl_names = rl_policy_names()
    if policies is None:
        policies = CONTROLLERS + [p for p in rl_names if p not in CONTROLLERS]
    else:
        allowed = available_policies()
        unknown = [p for p in policies if p not in allowed]
        for p in unknown:  # a .zip or package.module:factory is an extra row; anything else is an error
            try:
                check_policy_spec(p)
            except ValueError as exc:
                raise ValueError(f"policies: unknown policy name(s) {unknown}. Available: {allowed} "
                                 f"(or a .zip path, or 'package.module:factory'): {exc}") from None
    if workers is None:
        workers = max(1, min(2, os.cpu_count() or 1))
    out = Path(out_dir)
    notes: list[str] = []
    active_sets = []
    for ps in params_sets:
        if ps == "tuned" and not controllers.TUNED_PARAMS_PATH.exists():
            notes.append(f"params='tuned' skipped: {controllers.TUNED_PARAMS_PATH.name} does not exist yet "
                         "(it is written by `puma560 tune`).")
            continue
        active_sets.append(ps)
    paper_data = _paper_data()
    onsets = list(paper_data["fault_onsets_s"])
    onsets = [o for o in onsets if o < duration]

    jobs = []
    controller_policies = [p for p in policies if p in controllers.available()]
    rl_policies = [p for p in policies if p not in controllers.available()]
    tuned_names = set(json.loads(controllers.TUNED_PARAMS_PATH.read_text())) if "tuned" in active_sets else set()
    missing = [p for p in controller_policies if p not in tuned_names]
    if "tuned" in active_sets and missing:
        notes.append(f"params='tuned': {controllers.TUNED_PARAMS_PATH.name} has no entry for {missing}; "
                     "those rows are paper-only.")
    for mode in actuator_modes:
        kw = {"action_limits": mode}
        for ps in active_sets:
            for pol in controller_policies:
                if ps == "tuned" and pol not in tuned_names:
                    continue
                for scen, env_id in SCENARIOS.items():
                    jobs.append({"scenario": scen, "env_id": env_id, "env_kwargs": kw, "policy": pol, "params": ps,
                                 "seed": seed, "duration": duration, "trace": pol in FIGURE_POLICIES,
                                 "fault_onsets": onsets})
        for pol in rl_policies:  # an RL policy's parameters are its weights: one set, named after it
            for scen, env_id in SCENARIOS.items():
                jobs.append({"scenario": scen, "env_id": env_id, "env_kwargs": kw, "policy": pol, "params": pol,
                             "seed": seed, "duration": duration, "trace": True, "fault_onsets": onsets})
    if not jobs:
        raise ValueError("nothing to run: no parameter set available and no RL policy selected")
    results = _run_jobs(jobs, workers=workers, progress=progress)
    rows = [r["row"] for r in results]
    traces = {(r["row"]["actuator_limits"], r["row"]["scenario"], r["row"]["policy"], r["row"]["params"]): r["trace"]
              for r in results if r["trace"]}
    # The evidence runs and the paper's claims are in the paper's setting (generous limits).
    paper_rows = [r for r in rows if r["actuator_limits"] == "generous"]

    from .report import evaluate_claims, write_report

    mech: dict[str, Any] = {}
    if mechanism and "afismc_do" in controller_policies:
        for ps in active_sets:
            claims = evaluate_claims(paper_rows, paper_data, params=ps)
            needs = any(not c["holds"] and c["id"] in ("afismc_within_2x", "afismc_no_big_difference") for c in claims
                        if c["holds"] is not None)
            if needs:
                mech[ps] = gain_fault_sweep(params=ps, duration=duration, seed=seed, workers=workers, progress=progress)
        if "paper" in mech:  # the loop-level mechanism of Table I's divergence (benchmarks.paper.mechanism)
            from .mechanism import min_duration_s, run_loop_mechanism

            if duration >= min_duration_s():
                mech["loop"] = run_loop_mechanism(duration=duration, seed=seed, workers=workers, progress=progress)
            else:
                notes.append(f"loop mechanism skipped: it needs a run of at least {min_duration_s():g} s (one reference "
                             "period after the onset at 75 %)")

    if mechanism and "nftsmc" in controller_policies and paper_rows:
        mech["nftsmc_rho_hat0"] = {ps: rho_hat0_sweep(params=ps, duration=duration, seed=seed, workers=workers,
                                                      progress=progress, base_rows=paper_rows)
                                   for ps in active_sets
                                   if any(r["policy"] == "nftsmc" and r["params"] == ps for r in paper_rows)}

    # The FLS's share of AFISMC-DO's control (benchmarks/fls_share.py, issue 13 item 4): its
    # dict goes to fls_share.json, rendered by report.py.  (The loop mechanism of
    # benchmarks/mechanism.py goes into mechanism.json["loop"].)
    extra_sections: dict[str, Any] = {}
    if mechanism:
        from .fls_share import run_fls_share

        extra_sections["fls_share.json"] = run_fls_share(duration=duration, seed=seed, workers=workers,
                                                         progress=progress)

    meta = {
        "command": "puma560 paper",
        "versions": io.versions(),
        "seed": seed,
        "duration_s": float(duration),
        "control_dt_s": None,
        "scenarios": SCENARIOS,
        "params_sets": list(params_sets),
        "params_sets_run": active_sets,
        "actuator_modes": actuator_modes,
        "policies": list(policies),
        "notes": notes,
        "fault_onsets_s": onsets,
        "workers": workers,
        "wall_s_runs": float(sum(r["wall_s"] for r in rows)),
        "wall_s_total": None,
        "env_kwargs": {k: envs.ENV_IDS[v] for k, v in SCENARIOS.items()},
    }
    import gymnasium as gym

    probe = gym.make(SCENARIOS["normal"], duration=duration)
    meta["control_dt_s"] = float(probe.unwrapped.control_dt)
    meta["physics_dt_s"] = float(probe.unwrapped.physics_dt)
    probe.close()

    figure_files: dict[str, list[str]] = {}
    if figures:
        from .figures import draw_all

        for mode in actuator_modes:
            mode_rows = [r for r in rows if r["actuator_limits"] == mode]
            mode_traces = {k[1:]: v for k, v in traces.items() if k[0] == mode}
            for ps in active_sets:
                # figures/<params> in the paper's setting, figures/<params>_puma under the rated torques
                name = ps if mode == "generous" else f"{ps}_{mode}"
                figure_files[name] = draw_all(out / "figures" / name, rows=mode_rows, traces=mode_traces, params=ps,
                                              paper_data=paper_data, mechanism=mech.get(ps) if mode == "generous" else None,
                                              rl_policies=rl_policies, actuator_limits=mode)
    # -- Beyond the paper: measurement (benchmarks.paper.measurement) --
    if measurement and controller_policies and active_sets:
        from .measurement import draw_measurement_figure, run_measurement

        meas = run_measurement(duration=duration, seed=seed, workers=workers, policies=controller_policies,
                               params_sets=active_sets, base_rows=paper_rows)  # the paper's setting (generous limits)
        io.atomic_write_json(out / "measurement.json", meas)
        if figures and draw_measurement_figure(meas, out / "figures" / "measurement_velocity.png") is not None:
            figure_files["measurement"] = ["figures/measurement_velocity.png"]
    else:
        (out / "measurement.json").unlink(missing_ok=True)  # no stale section from an earlier run
    # -- end of the measurement section --
    trained = [p for p in rl_policies if not is_factory_spec(p)]  # factories have no training record
    meta["rl_training"] = _rl_training(trained)
    if figures and trained:
        from ..rl.curves import plot_training_curves
        from ..rl.policy import resolve_policy_path

        jsons = [resolve_policy_path(p).with_suffix(".json") for p in trained]
        curve = plot_training_curves(jsons, out / "figures" / "rl_training_curves.png")
        figure_files.setdefault("rl", []).append(str(Path(curve).relative_to(out)))
    # -- issue 15: tracking against chattering of the committed tune's trials (benchmarks/tune_pareto.json)
    from ..tune import PARETO_PATH, pareto_figure

    if figures and PARETO_PATH.exists():
        pareto_figure(json.loads(PARETO_PATH.read_text()), out / "figures" / "tune_pareto.png")
        figure_files["tune"] = ["figures/tune_pareto.png"]
    meta["figures"] = figure_files
    meta["wall_s_total"] = float(time.perf_counter() - t_start)

    io.atomic_write_json(out / "metrics.json", rows)
    extra_fields = [k for r in rows for k in r if k not in ROW_FIELDS]
    io.atomic_write_csv(out / "metrics.csv", rows, fieldnames=ROW_FIELDS + list(dict.fromkeys(extra_fields)))
    io.atomic_write_json(out / "mechanism.json", mech)
    from ..readme_results import render_table, snapshot

    io.atomic_write_json(out / "readme_results.json", snapshot(rows))  # the README's table: see readme_results
    io.atomic_write_text(out / "readme_table.md", render_table(snapshot(rows), paper_data) + "\n")
    if "fls_share.json" not in extra_sections:
        (out / "fls_share.json").unlink(missing_ok=True)  # no stale section from an earlier run
    for fname, data in extra_sections.items():
        io.atomic_write_json(out / fname, data)
    io.atomic_write_json(out / "run.json", meta)
    write_report(out)
    return {"rows": rows, "meta": meta, "mechanism": mech}


def _rl_training(rl_policies: list[str]) -> dict[str, dict[str, Any]]:
    """Training cost of each RL policy, from its NAME.json (algo, timesteps, wall time, steps/s)."""
    if not rl_policies:
        return {}
    from ..rl.policy import resolve_policy_path

    out = {}
    for name in rl_policies:
        meta = json.loads(resolve_policy_path(name).with_suffix(".json").read_text())
        out[name] = {key: meta.get(key) for key in ("algo", "residual", "base", "timesteps", "env_steps", "seed",
                                                     "wall_time_s", "steps_per_s", "control_period")}
    return out


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--out", default="results/paper", help="output folder (default: results/paper)")
    parser.add_argument("--duration", type=float, default=40.0, help="episode length, s (default: 40)")
    parser.add_argument("--policies", default=None,
                        help="comma-separated policy specs (default: all controllers and shipped RL policies); "
                             "a .zip or package.module:factory runs as an extra row")
    parser.add_argument("--seed", type=int, default=0, help="env reset seed (default: 0)")
    parser.add_argument("--params", default="paper,tuned",
                        help="comma-separated parameter sets: paper, tuned (default: both; tuned is skipped "
                             "with a note while controllers/tuned_params.json is missing)")
    parser.add_argument("--actuator-limits", default=",".join(ACTUATOR_MODES),
                        help="comma-separated actuator modes (the env's action_limits): generous (10x the rated "
                             "torques, the paper's setting), puma (the rated torques) (default: both)")
    parser.add_argument("--workers", type=int, default=None, help="parallel processes (default: min(2, CPUs))")
    parser.add_argument("--no-figures", action="store_true", help="skip the figures")
    from ..cli import add_progress_argument

    add_progress_argument(parser, default=True)
    parser.add_argument("--no-measurement", action="store_true",
                        help="skip the section 'Beyond the paper: measurement' (benchmarks.paper.measurement)")


def main(args: argparse.Namespace) -> int:
    from .. import io

    io.check_out_dir(args.out)  # first: a bad --out is reported before anything else
    policies = _parse_list(args.policies, None, "--policies")  # checked by run_paper (specs too)
    params_sets = _parse_list(args.params, ["paper", "tuned"], "--params")
    modes = _parse_list(args.actuator_limits, list(ACTUATOR_MODES), "--actuator-limits")
    if args.workers is not None and args.workers < 1:
        raise ValueError(f"--workers must be >= 1, found {args.workers}")
    res = run_paper(args.out, duration=args.duration, policies=policies, seed=args.seed, params_sets=params_sets,
                    workers=args.workers, progress=args.progress, figures=not args.no_figures,
                    actuator_modes=modes, measurement=not args.no_measurement)
    meta = res["meta"]
    import logging

    log = logging.getLogger(__name__)
    log.info("wrote %s (%d runs, %.1f s wall)", Path(args.out) / "report.md", len(res["rows"]), meta["wall_s_total"])
    for note in meta["notes"]:
        log.info("note: %s", note)
    return 0
