"""The summary report of a robustness sweep: ``DIR/summary.md`` and ``DIR/figures/*.png``.

Everything in the report is computed from ``DIR/results.csv`` (the rows),
``DIR/sweep.json`` (seed, duration, distribution, versions) and ``DIR/runs.json``
(the measured throughput of each invocation); nothing is written by hand.

Definitions
-----------
success         the run did not diverge and its ``rmse_mean`` is below
                :data:`SUCCESS_RMSE` (0.05 rad, the default; ``success_rmse=``).  For scale,
                the paper's Table III under its faults: AFISMC-DO 0.0021, NFTSMC 0.0065,
                PID 0.0332, CTC 0.2345 rad (mean of E1-E3).
RMSE statistics mean, median and CVaR95 of ``rmse_mean`` over the runs that did not diverge
                (their number is given); diverged runs are failures and rank first among
                the worst cases.
errors          runs whose task ended with an error (the ``error`` column, e.g. a policy that
                emitted NaN): failures, outside the RMSE statistics, listed first among the
                worst cases.
CVaR95          the mean of the ``ceil(0.05 m)`` largest values of ``m`` samples (the
                expected RMSE in the worst 5 % of scenarios; at least the worst one).
recovery        ``recovery_s`` of the runs with a fault that recovered: median, 90th
                percentile, max; and the fraction of runs with a fault that recovered.
fault magnitude per fault type, for the RMSE-against-magnitude figure (one point per fault
                of a run): gain and intermittent gain ``1 - Gamma`` (loss of effectiveness),
                bias and intermittent bias ``|b|`` (N m), stuck: the time it is stuck (s,
                until ``end`` or the episode end), paper_phi1: the time it is active (s,
                times its ``scale``); sensor_bias ``|value|`` (rad), sensor_drift ``|slope|``
                (rad/s), sensor_freeze the time frozen (s), sensor_dropout its duty fraction.
fault class     of a run, from its faults: ``none``, ``actuator`` (only actuator faults),
                ``sensor`` (only sensor faults, :class:`envs.effects.SensorFault`) or
                ``actuator+sensor``; the summary gives the per-policy numbers per class.
"""

from __future__ import annotations

import json
import math
import os
import shlex
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from puma560.envs.effects import fault_magnitude  # each fault type's magnitude (re-exported)

__all__ = ["SUCCESS_RMSE", "cvar", "policy_stats", "fault_magnitude", "fault_class", "rerun_command", "write_report"]

#: Default success threshold on ``rmse_mean`` (rad).
SUCCESS_RMSE = 0.05
N_WORST = 3


def cvar(values: Sequence[float], alpha: float = 0.95) -> float:
    """Conditional value at risk: the mean of the ``ceil((1 - alpha) m)`` largest of ``m`` values.

    NaN for an empty sample.
    """
    x = np.sort(np.asarray(values, dtype=np.float64))[::-1]
    if x.size == 0:
        return math.nan
    if not 0.0 < alpha < 1.0:
        raise ValueError(f"alpha must be in (0, 1), got {alpha!r}")
    k = max(1, math.ceil(round((1.0 - alpha) * x.size, 9)))
    return float(np.mean(x[:k]))


def _finished(row: Mapping[str, Any]) -> bool:
    """The run ended without an error or a divergence and has an RMSE."""
    return row.get("error") is None and not row["diverged"] and row["rmse_mean"] is not None


def _is_success(row: Mapping[str, Any], threshold: float) -> bool:
    return _finished(row) and row["rmse_mean"] < threshold


def policy_stats(rows: Sequence[Mapping[str, Any]], *, success_rmse: float = SUCCESS_RMSE) -> dict[str, Any]:
    """Summary numbers of one policy's rows (see the module docstring)."""
    ok = [r for r in rows if _finished(r)]
    rm = [r["rmse_mean"] for r in ok]
    faulty = [r for r in rows if r["recovered"] is not None]
    rec = [r["recovery_s"] for r in faulty if r["recovered"]]
    return {
        "runs": len(rows),
        "success_rate": sum(_is_success(r, success_rmse) for r in rows) / len(rows) if rows else math.nan,
        "diverged": sum(1 for r in rows if r["diverged"]),
        "errors": sum(1 for r in rows if r.get("error") is not None),
        "rmse_n": len(rm),
        "rmse_mean": float(np.mean(rm)) if rm else math.nan,
        "rmse_median": float(np.median(rm)) if rm else math.nan,
        "rmse_cvar95": cvar(rm),
        "with_fault": len(faulty),
        "recovered_rate": len(rec) / len(faulty) if faulty else math.nan,
        "recovery_median_s": float(np.median(rec)) if rec else math.nan,
        "recovery_p90_s": float(np.percentile(rec, 90)) if rec else math.nan,
        "recovery_max_s": float(np.max(rec)) if rec else math.nan,
        # the stability test of benchmarks.metrics.stability (None: not evaluated)
        "stable": sum(1 for r in rows if r.get("stable") is True),
        "stability_evaluated": sum(1 for r in rows if r.get("stable") is not None),
        "limit_cycles": sum(1 for r in rows if r.get("limit_cycle") is True),
    }


def fault_class(fault_types: str) -> str:
    """``none``, ``actuator``, ``sensor`` or ``actuator+sensor`` from a row's ``fault_types``
    (the ``+``-joined fault types of its scenario)."""
    types = [t for t in (fault_types or "").split("+") if t]
    sensor = any(t.startswith("sensor_") for t in types)
    actuator = any(not t.startswith("sensor_") for t in types)
    return {(False, False): "none", (True, False): "actuator", (False, True): "sensor"}.get((actuator, sensor), "actuator+sensor")


def rerun_command(row: Mapping[str, Any], env_id: str, policy_options: Mapping[str, Any] | None = None) -> str:
    """A ``puma560 run`` command that re-runs this (scenario, policy) exactly: with the
    sweep's ``--params`` and ``--policy-kwargs`` of that policy (``sweep.json``'s
    ``policy_options``) where it had any."""
    scen = row["scenario"]
    kwargs = {"faults": scen["faults"], "disturbances": scen["disturbances"]}
    cmd = (f"puma560 run --policy {shlex.quote(row['policy'])} --env {env_id} --seed {row['episode_seed']} "
           f"--duration {row['duration_s']:g} --env-kwargs {shlex.quote(json.dumps(kwargs, separators=(',', ':')))}")
    opts = (policy_options or {}).get(row["policy"]) or {}
    if opts.get("params", "paper") != "paper":
        cmd += f" --params {opts['params']}"
    if opts.get("policy_kwargs"):
        cmd += f" --policy-kwargs {shlex.quote(json.dumps(opts['policy_kwargs'], separators=(',', ':')))}"
    return cmd


def _fmt(x: Any, spec: str = ".4f") -> str:
    if x is None or (isinstance(x, float) and not math.isfinite(x)):
        return "-"
    return format(x, spec)


def _figures(rows: Sequence[Mapping[str, Any]], policies: Sequence[str], duration: float, fig_dir: Path) -> list[Path]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from puma560.benchmarks.io import atomic_savefig

    paths = []
    by_policy = {p: [r["rmse_mean"] for r in rows if r["policy"] == p and _finished(r)] for p in policies}
    fig, ax = plt.subplots(figsize=(1.6 + 1.2 * len(policies), 4.0))
    data = [by_policy[p] if by_policy[p] else [math.nan] for p in policies]
    ax.boxplot(data, tick_labels=list(policies), whis=(5, 95), showfliers=True)
    ax.set_yscale("log")
    ax.set_ylabel("mean joint RMSE (rad)")
    ax.set_title("RMSE over the sweep's scenarios (runs that did not diverge)\nwhiskers 5-95 %")
    for i, p in enumerate(policies):
        nd = sum(1 for r in rows if r["policy"] == p and r["diverged"])
        if nd:
            ax.annotate(f"{nd} diverged", (i + 1, 1.0), xycoords=("data", "axes fraction"), ha="center", va="bottom",
                        fontsize=8, color="tab:red")
    fig.tight_layout()
    paths.append(atomic_savefig(fig, fig_dir / "rmse_box.png"))

    points: dict[str, dict[str, list[tuple[float, float]]]] = {}
    for r in rows:
        if not _finished(r):
            continue
        for f in r["scenario"]["faults"]:
            label, mag = fault_magnitude(f, duration)
            points.setdefault(label, {}).setdefault(r["policy"], []).append((mag, r["rmse_mean"]))
    if points:
        labels = sorted(points)
        ncol = min(3, len(labels))
        nrow = math.ceil(len(labels) / ncol)
        fig, axes = plt.subplots(nrow, ncol, figsize=(4.2 * ncol, 3.4 * nrow), squeeze=False)
        colors = {p: f"C{i}" for i, p in enumerate(policies)}
        for ax, label in zip(axes.flat, labels):
            for p in policies:
                pts = points[label].get(p)
                if pts:
                    x, y = zip(*pts)
                    ax.scatter(x, y, s=14, alpha=0.7, color=colors[p], label=p)
            ax.set_yscale("log")
            ax.set_xlabel(label)
            ax.set_ylabel("mean joint RMSE (rad)")
            ax.grid(alpha=0.3)
        for ax in list(axes.flat)[len(labels):]:
            ax.axis("off")
        axes.flat[0].legend(fontsize=8)
        fig.suptitle("RMSE against fault magnitude, per fault type (one point per fault of a run)")
        fig.tight_layout()
        paths.append(atomic_savefig(fig, fig_dir / "rmse_vs_magnitude.png"))
    return paths


def _throughput_lines(runs: Sequence[Mapping[str, Any]]) -> list[str]:
    lines = ["## Throughput (measured)", "",
             "Closed-loop env steps per second of wall time, per invocation of the sweep (pool start-up included).",
             "", "| started | backend | workers | runs | env steps | wall (s) | steps/s | single-process steps/s | "
             "parallel phase steps/s | speed-up | steps per CPU-s (single / parallel) | CPU share (single / parallel) |",
             "|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for run in runs:
        tp = run["throughput"]
        sp = tp.get("single_process") or {}
        pp = tp.get("parallel_phase") or {}
        lines.append(
            f"| {run['started']} | {tp['backend']} | {tp['workers']} | {tp['tasks']} | {tp['env_steps']} | "
            f"{_fmt(tp['wall_s'], '.1f')} | {_fmt(tp['steps_per_s'], ',.0f')} | {_fmt(sp.get('steps_per_s'), ',.0f')} | "
            f"{_fmt(pp.get('steps_per_s'), ',.0f')} | {_fmt(tp.get('speedup_parallel_over_single'), '.2f')} | "
            f"{_fmt(sp.get('steps_per_cpu_s'), ',.0f')} / {_fmt(pp.get('steps_per_cpu_s'), ',.0f')} | "
            f"{_fmt(sp.get('cpu_share'), '.2f')} / {_fmt(pp.get('cpu_share'), '.2f')} |"
        )
    lines += ["", "The single-process rate is measured in the same invocation on its first tasks, run on one "
              "worker process before the parallel phase, from the tasks' own wall times (start-up excluded); "
              "the speed-up is parallel-phase steps/s (start-up included) over it "
              "(the two phases run different scenarios, so it is an estimate; `benchmarks.sweep.sweep_throughput` "
              "times the same tasks both ways). CPU share = the tasks' CPU time / (wall time x processes): "
              "well below 1, the cores were shared with other work and the speed-up understates the sweep.", ""]
    return lines


def write_report(out: str | os.PathLike, *, success_rmse: float = SUCCESS_RMSE, n_worst: int = N_WORST) -> Path:
    """Write ``out/summary.md`` and ``out/figures/{rmse_box,rmse_vs_magnitude}.png`` (atomically).

    Returns
    -------
    Path
        The summary's path.
    """
    from puma560.benchmarks.io import atomic_write_text, read_json
    from .results import ENV_ID, read_results

    if isinstance(success_rmse, bool) or not isinstance(success_rmse, (int, float)) or not success_rmse > 0:
        raise ValueError(f"success_rmse must be a positive RMSE in rad, got {success_rmse!r}")
    out = Path(out)
    rows = read_results(out / "results.csv")
    config = read_json(out / "sweep.json", "sweep configuration") if (out / "sweep.json").exists() else {}
    runs = read_json(out / "runs.json", "sweep run log") if (out / "runs.json").exists() else []
    policies: list[str] = []
    for r in rows:
        if r["policy"] not in policies:
            policies.append(r["policy"])
    duration = float(config.get("duration_s", rows[0]["duration_s"] if rows else 0.0))
    env_id = config.get("env", ENV_ID)
    n_scen = len({r["scenario_index"] for r in rows})

    lines = ["# Robustness sweep", "",
             f"{len(rows)} runs: {len(policies)} policies x {n_scen} scenarios on `{env_id}`, "
             f"{duration:g} s episodes, seed {config.get('seed', '-')}. Scenario distribution: "
             f"`{config.get('scenarios_source', '-')}` (full distribution in `sweep.json`).", "",
             f"Success: not diverged and mean joint RMSE < {success_rmse:g} rad. RMSE statistics are over the runs "
             "that did not diverge; CVaR95 is the mean of the worst 5 % (at least the worst run). "
             "Recovery: the worst, over fault onsets and joints, time until |e_j| is back within "
             "max(2 x pre-fault RMSE, 1 mrad) for good (`benchmarks.metrics`). Stable: the test of "
             "`benchmarks.metrics.stability` (runs stable / runs it could evaluate; limit cycles counted apart).", "",
             "## Per policy", "",
             "| policy | runs | success | diverged | errors | RMSE mean | median | CVaR95 (rad) | runs with a fault | "
             "recovered | recovery median | p90 | max (s) | stable | limit cycles |",
             "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    stats = {p: policy_stats([r for r in rows if r["policy"] == p], success_rmse=success_rmse) for p in policies}
    for p in policies:
        s = stats[p]
        lines.append(
            f"| {p} | {s['runs']} | {_fmt(100 * s['success_rate'], '.1f')} % | {s['diverged']} | {s['errors']} | "
            f"{_fmt(s['rmse_mean'])} | {_fmt(s['rmse_median'])} | {_fmt(s['rmse_cvar95'])} | {s['with_fault']} | "
            f"{_fmt(100 * s['recovered_rate'], '.1f')} % | {_fmt(s['recovery_median_s'], '.3f')} | "
            f"{_fmt(s['recovery_p90_s'], '.3f')} | {_fmt(s['recovery_max_s'], '.3f')} | "
            f"{s['stable']} / {s['stability_evaluated']} | {s['limit_cycles']} |"
        )
    classes = [c for c in ("none", "actuator", "sensor", "actuator+sensor")
               if any(fault_class(r["fault_types"]) == c for r in rows)]
    lines += ["", "## By fault class", "",
              "Runs grouped by the faults of their scenario: none, actuator faults only, sensor faults only "
              "(on the measurement, `envs.effects.SensorFault`), or both.", "",
              "| policy | fault class | runs | success | diverged | RMSE mean | median | CVaR95 (rad) |",
              "|---|---|---|---|---|---|---|---|"]
    for p in policies:
        for c in classes:
            sub = [r for r in rows if r["policy"] == p and fault_class(r["fault_types"]) == c]
            if not sub:
                continue
            s = policy_stats(sub, success_rmse=success_rmse)
            lines.append(f"| {p} | {c} | {s['runs']} | {_fmt(100 * s['success_rate'], '.1f')} % | {s['diverged']} | "
                         f"{_fmt(s['rmse_mean'])} | {_fmt(s['rmse_median'])} | {_fmt(s['rmse_cvar95'])} |")
    lines += ["", "## Figures", ""]
    fig_paths = _figures(rows, policies, duration, out / "figures") if rows else []
    for path in fig_paths:
        lines.append(f"![{path.stem}](figures/{path.name})")
    lines += ["", "## Worst cases", "",
              f"Per policy, the {n_worst} worst runs (errors and divergences first, then by mean joint RMSE), with the command "
              "that re-runs each one.", ""]
    for p in policies:
        worst = sorted((r for r in rows if r["policy"] == p),
                       key=lambda r: (r.get("error") is None, not r["diverged"],
                                      -(r["rmse_mean"] if r["rmse_mean"] is not None else math.inf),
                                      r["scenario_index"]))[:n_worst]
        lines += [f"### {p}", ""]
        for r in worst:
            if r.get("error") is not None:
                outcome = f"**error**: {r['error']}"
            else:
                outcome = (f"{'**diverged**, ' if r['diverged'] else ''}RMSE mean {_fmt(r['rmse_mean'], '.4g')} rad "
                           f"(per joint {', '.join(_fmt(r['rmse_' + str(j + 1)], '.4g') for j in range(3))}), "
                           f"recovery {_fmt(r['recovery_s'], '.3f')} s")
            lines += [
                f"- scenario {r['scenario_index']} (`{r['scenario_id']}`): {outcome}, "
                f"faults: {r['fault_types'] or 'none'}",
                "",
                f"  ```json\n  {json.dumps(r['scenario'], separators=(',', ':'))}\n  ```",
                "",
                f"  ```sh\n  {rerun_command(r, env_id, config.get('policy_options'))}\n  ```",
                "",
            ]
    lines += _throughput_lines(runs)
    vers = config.get("versions", {})
    if vers:
        lines += ["## Versions", "", ", ".join(f"{k} {v}" for k, v in vers.items()), ""]
    path = out / "summary.md"
    atomic_write_text(path, "\n".join(lines))
    return path
