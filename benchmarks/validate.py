"""``puma560 validate``: every controller's tuned sets on held-out scenarios, with bootstrap intervals.

Held-out suite (:func:`held_out_suite`)
    The strata of the training suite (:data:`benchmarks.tune.STRATA`), 13 draws each (208
    scenarios), from another seed (default ``--seed 1000``, the training suite uses 1) and with
    harder tails (:func:`harder`): loss of effectiveness down to 8 % remaining (training: 10 %),
    biases up to ±60 N·m (±50), stuck windows up to 1.5 s (1.0), intermittent periods 0.3–3 s
    (0.5–2), payloads up to 4 kg (3), incipient rates 1–6 1/s (1.5–5).  Episodes of ``--duration``
    s (default 5, the training length: onsets in [0.3, 1.0] s, so the stability window of
    :func:`benchmarks.metrics.stability`, from 2 s after the last onset to the end, is >= 2 s).
Runs
    Each controller with its ``tuned`` set in the ``generous`` mode and its ``tuned_puma`` set
    under the PUMA limits (``--params-file``, default ``controllers/tuned_params.json``), every
    scenario the same for every controller, batched (:func:`benchmarks.evaluate.evaluate_batch`).
Statistics (per controller and mode)
    ``success``: the share of ``stable`` runs; ``r``: the worst-joint RMSE (rad; a diverged run
    counts 1 rad, as in the tuning objective, and so does any RMSE above 1 rad); its mean,
    median and CVaR95 (the mean of the worst 5 %, rounded up).  Each with a 95 % percentile
    bootstrap interval (:func:`bootstrap_ci`: ``--resamples`` resamples of the scenarios, seeded).
Paired comparisons (per mode, every pair A, B)
    On the same scenarios, ``d_s = r_A,s - r_B,s``: the bootstrap interval of the mean of ``d``.
    "A beats B" only where that interval lies entirely below 0 (:func:`paired_verdict`); the
    success rates are compared the same way (``stable_A,s - stable_B,s``).
Output
    ``<out>/validation_summary.json`` (default ``results/validate``); ``--summary-file`` writes a
    copy, e.g. ``benchmarks/validation_summary.json``, the committed summary that
    ``puma560 paper`` renders (:func:`render_validation_section`; it never re-runs validation).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import time
from pathlib import Path
from typing import Any

import numpy as np

HELP = "run every controller's tuned sets on >= 200 held-out scenarios (both actuator modes); bootstrap CIs"

__all__ = ["held_out_suite", "harder", "bootstrap_ci", "paired_verdict", "summarise", "validate",
           "render_validation_section", "stats_table", "SUMMARY_PATH", "add_arguments", "main"]

#: The committed summary that ``puma560 paper`` renders.
SUMMARY_PATH = Path(__file__).resolve().parent / "validation_summary.json"
DEFAULT_SEED = 1000
PER_STRATUM = 13
DEFAULT_DURATION = 5.0
DEFAULT_RESAMPLES = 2000
#: CVaR level of the RMSE statistics (the mean of the worst 5 %).
CVAR_LEVEL = 0.95
#: Scenarios per batched loop.
CHUNK = 26


def harder(overrides: dict[str, Any]) -> dict[str, Any]:
    """A training stratum's overrides with the held-out tails (module docstring)."""
    out = dict(overrides)
    if "gain_range" in out:
        lo, hi = out["gain_range"]
        out["gain_range"] = [round(0.8 * lo, 6), hi]
    if "bias_range" in out:
        out["bias_range"] = [1.2 * x for x in out["bias_range"]]
    if "fault_duration_range" in out:
        lo, hi = out["fault_duration_range"]
        out["fault_duration_range"] = [lo, 1.5 * hi]
    if "period_range" in out:
        out["period_range"] = [0.3, 1.5 * out["period_range"][1]]
    if "payload_mass_range" in out:
        out["payload_mass_range"] = [out["payload_mass_range"][0], 4.0]
    if "rate_range" in out:
        out["rate_range"] = [1.0, 6.0]
    return out


def held_out_suite(seed: int = DEFAULT_SEED, duration: float = DEFAULT_DURATION,
                   per_stratum: int = PER_STRATUM) -> list[dict[str, Any]]:
    """``per_stratum`` draws of every training stratum with :func:`harder` tails, seeded ``seed``."""
    from .tune import RATE_RANGE, STRATA, suite_scenarios

    strata = {}
    for name, (ov, joint) in STRATA.items():
        strata[name] = (harder({"rate_range": list(RATE_RANGE), **ov}), joint)
    return suite_scenarios(strata, seed, duration, per_stratum=per_stratum)


def bootstrap_ci(x: Any, stat=np.mean, *, resamples: int = DEFAULT_RESAMPLES, seed: int = 0,
                 level: float = 0.95) -> tuple[float, float, float]:
    """``(estimate, low, high)``: ``stat`` of ``x`` and its percentile bootstrap interval
    (``resamples`` resamples with replacement, ``numpy.random.default_rng(seed)``)."""
    x = np.asarray(x, dtype=float)
    if x.ndim != 1 or x.size == 0:
        raise ValueError(f"bootstrap_ci needs a non-empty 1-D sample, found shape {x.shape}")
    rng = np.random.default_rng(seed)
    idx = rng.integers(0, x.size, size=(resamples, x.size))
    boots = np.apply_along_axis(stat, 1, x[idx]) if stat not in (np.mean, np.median) else stat(x[idx], axis=1)
    a = (1.0 - level) / 2.0
    return float(stat(x)), float(np.quantile(boots, a)), float(np.quantile(boots, 1.0 - a))


def cvar(x: Any, level: float = CVAR_LEVEL) -> float:
    """Mean of the worst ``1 - level`` share of ``x`` (at least one value)."""
    x = np.sort(np.asarray(x, dtype=float))[::-1]
    return float(np.mean(x[: max(1, math.ceil(round((1.0 - level) * x.size, 9)))]))


def paired_verdict(a: Any, b: Any, *, resamples: int = DEFAULT_RESAMPLES, seed: int = 0) -> dict[str, Any]:
    """Paired comparison of two controllers' per-scenario values (lower is better):
    the mean of ``a - b`` with its bootstrap interval; ``verdict`` is ``"A beats B"`` where
    the interval lies below 0, ``"B beats A"`` above 0, else ``"no difference shown"``."""
    d = np.asarray(a, dtype=float) - np.asarray(b, dtype=float)
    est, lo, hi = bootstrap_ci(d, resamples=resamples, seed=seed)
    verdict = "A beats B" if hi < 0 else "B beats A" if lo > 0 else "no difference shown"
    return {"mean_diff": est, "ci95": [lo, hi], "verdict": verdict}


def summarise(per_scenario: dict[str, dict[str, dict[str, list]]], *, resamples: int = DEFAULT_RESAMPLES,
              seed: int = 0) -> dict[str, Any]:
    """Statistics and paired comparisons of ``{mode: {controller: {"rmse": [...], "stable": [...]}}}``."""
    stats: dict[str, Any] = {}
    paired: dict[str, Any] = {}
    for mode, table in per_scenario.items():
        stats[mode] = {}
        for name, v in table.items():
            r = np.asarray(v["rmse"], dtype=float)
            ok = np.asarray([1.0 if s else 0.0 for s in v["stable"]])
            stats[mode][name] = {
                "n": int(r.size),
                "success_rate": bootstrap_ci(ok, resamples=resamples, seed=seed),
                "rmse_mean": bootstrap_ci(r, resamples=resamples, seed=seed),
                "rmse_median": bootstrap_ci(r, np.median, resamples=resamples, seed=seed),
                "rmse_cvar95": bootstrap_ci(r, cvar, resamples=resamples, seed=seed),
            }
        names = list(table)
        paired[mode] = []
        for i, a in enumerate(names):
            for b in names[i + 1:]:
                rm = paired_verdict(table[a]["rmse"], table[b]["rmse"], resamples=resamples, seed=seed)
                fa = [0.0 if s else 1.0 for s in table[a]["stable"]]  # failure indicator: lower is better
                fb = [0.0 if s else 1.0 for s in table[b]["stable"]]
                fs = paired_verdict(fa, fb, resamples=resamples, seed=seed)
                paired[mode].append({"a": a, "b": b, "rmse": rm, "failure": fs})
    return {"stats": stats, "paired": paired}


def _sets_digest(table: dict[str, Any], modes=None) -> dict[str, dict[str, str]]:
    """SHA-256 (16 hex digits) of each controller's parameters (canonical JSON), per set name."""
    import hashlib

    out: dict[str, dict[str, str]] = {}
    for set_name, entries in (("tuned", {k: v for k, v in table.items() if k not in ("_meta", "tuned_puma")}),
                              ("tuned_puma", table.get("tuned_puma") or {})):
        out[set_name] = {name: hashlib.sha256(json.dumps(p, sort_keys=True, separators=(",", ":")).encode()).hexdigest()[:16]
                         for name, p in entries.items()}
    return out


def validate(names: list[str], *, params_file: str | os.PathLike | None = None, seed: int = DEFAULT_SEED,
             duration: float = DEFAULT_DURATION, per_stratum: int = PER_STRATUM, workers: int = 2,
             modes: tuple[str, ...] = ("generous", "puma"), resamples: int = DEFAULT_RESAMPLES,
             progress: bool = False) -> dict[str, Any]:
    """Run the held-out validation; returns the summary (module docstring)."""
    from puma560 import controllers

    from .io import versions
    from .tune import SET_NAMES

    params_file = Path(params_file or controllers.TUNED_PARAMS_PATH)
    table = json.loads(params_file.read_text())
    for name in names:
        controllers.controller_class(name)
        for mode in modes:
            ok = name in table if SET_NAMES[mode] == "tuned" else name in table.get("tuned_puma", {})
            if not ok:
                raise ValueError(f"{params_file} has no {SET_NAMES[mode]!r} entry for {name!r}; run puma560 tune")
    suite = held_out_suite(seed, duration, per_stratum)
    from .executor import Executor
    from .tune import scenario_spec, score_result

    runs = []  # (mode, name, spec): each controller's scenarios batched, CHUNK at a time
    for mode in modes:
        for name in names:
            params = table[name] if SET_NAMES[mode] == "tuned" else table["tuned_puma"][name]
            runs += [(mode, name, scenario_spec(name, params, s, mode, seed=0)) for s in suite]
    t0 = time.perf_counter()
    # one BLAS/OpenMP thread per worker (bit-identical results for any worker count) and,
    # with no more workers than cores, one core per worker (benchmarks.executor)
    outcomes = Executor(workers).run([r[2] for r in runs], reduce=score_result, batch="all", batch_size=CHUNK)
    wall = time.perf_counter() - t0
    per: dict[str, dict[str, dict[str, list]]] = {}
    for (mode, name, _), o in zip(runs, outcomes):
        d = per.setdefault(mode, {}).setdefault(name, {"rmse": [], "stable": [], "diverged": []})
        d["rmse"].append(o.value["rmse"])
        d["stable"].append(bool(o.value["stable"]))
        d["diverged"].append(o.value["diverged"])
    summary = summarise(per, resamples=resamples, seed=0)
    import optuna  # noqa: F401  (the tuned sets' sampler; recorded with the versions)

    summary["meta"] = {
        "command": "puma560 validate", "seed": seed, "duration_s": duration, "per_stratum": per_stratum,
        "n_scenarios": len(suite), "strata": sorted({s["stratum"] for s in suite}), "modes": list(modes),
        "sets": {m: SET_NAMES[m] for m in modes}, "params_file": params_file.name,
        "params_sha256": _sets_digest(table), "controllers": {m: list(names) for m in modes},
        "tuned_meta": {k: v for k, v in (table.get("_meta") or {}).items() if k in ("sampler", "trials", "seed")},
        "resamples": resamples, "bootstrap": "percentile, numpy default_rng(0)", "cvar_level": CVAR_LEVEL,
        "rmse": "worst-joint RMSE, rad; diverged or above 1 rad counts 1 rad",
        "wall_s": wall, "workers": workers, "versions": versions()}
    summary["scenarios"] = [{"name": s["name"], "stratum": s["stratum"]} for s in suite]
    summary["per_scenario"] = per
    return summary


def merge_into(path: str | os.PathLike, summary: dict[str, Any], *, resamples: int | None = None) -> dict[str, Any]:
    """``summary`` plus the (mode, controller) results of the summary at ``path`` that it does not
    have, where that one validated the same suite (seed, duration, scenarios per stratum) and the
    same parameter values of that controller's set (``params_sha256``); the statistics and the
    paired comparisons are then recomputed from the merged per-scenario values.  Lets modes and
    controllers be validated by separate commands; anything else gives ``summary`` alone."""
    path = Path(path)
    if not path.exists():
        return summary
    try:
        old = json.loads(path.read_text())
        om, nm = old["meta"], summary["meta"]
        old_per = old["per_scenario"]
    except (ValueError, KeyError, TypeError):
        return summary
    if not all(om.get(k) == nm.get(k) for k in ("seed", "duration_s", "per_stratum")):
        return summary
    merged = json.loads(json.dumps(summary))
    per = merged["per_scenario"]
    added = False
    for mode, table in old_per.items():
        set_name = om["sets"][mode]
        for name, values in table.items():
            if name in per.get(mode, {}):
                continue  # validated again now
            if (om.get("params_sha256") or {}).get(set_name, {}).get(name) != nm["params_sha256"].get(set_name, {}).get(name):
                continue  # validated with other parameter values
            per.setdefault(mode, {})[name] = values
            merged["meta"]["sets"][mode] = set_name
            added = True
    if not added:
        return summary
    order = [m for m in ("generous", "puma") if m in per]
    per = {m: {n: per[m][n] for n in sorted(per[m], key=_controller_order)} for m in order}
    stats = summarise(per, resamples=resamples or int(nm.get("resamples", DEFAULT_RESAMPLES)), seed=0)
    merged.update(stats)
    merged["per_scenario"] = per
    merged["meta"]["modes"] = order
    merged["meta"]["controllers"] = {m: list(per[m]) for m in order}
    runs = list(om.get("runs") or [{"modes": om.get("modes"), "wall_s": om.get("wall_s")}])
    merged["meta"]["runs"] = runs + [{"modes": nm["modes"], "controllers": nm.get("controllers"), "wall_s": nm["wall_s"]}]
    merged["meta"]["wall_s"] = float(sum(r["wall_s"] or 0.0 for r in merged["meta"]["runs"]))
    return merged


def _controller_order(name: str) -> int:
    from .tune import SEARCH_SPACE

    names = list(SEARCH_SPACE)
    return names.index(name) if name in names else len(names)


def _ci(x: list[float], digits: int = 4, pct: bool = False) -> str:
    if pct:
        return f"{100 * x[0]:.1f} % [{100 * x[1]:.1f}, {100 * x[2]:.1f}]"
    return f"{x[0]:.{digits}f} [{x[1]:.{digits}f}, {x[2]:.{digits}f}]"


def stats_table(table: dict[str, dict[str, Any]], success: str = "success") -> list[str]:
    """The markdown table of one mode's statistics (success rate, mean, median and CVaR95 of r,
    each with its interval); ``success`` is the header of the success column."""
    L = [f"| controller | {success} | mean r (rad) | median r (rad) | CVaR95 r (rad) |", "|---|---|---|---|---|"]
    for name, s in table.items():
        L.append(f"| {name} | {_ci(s['success_rate'], pct=True)} | {_ci(s['rmse_mean'])} | "
                 f"{_ci(s['rmse_median'])} | {_ci(s['rmse_cvar95'])} |")
    return L


def render_validation_section(rows: list[dict] | None = None, summary: dict | None = None) -> list[str]:
    """The report's section "Held-out validation of the tuned sets" from the committed summary
    (:data:`SUMMARY_PATH`), and the ordering on the paper's two scenarios from ``rows`` (the
    ``tuned`` rows of ``puma560 paper``).  Empty while no summary is committed."""
    if summary is None:
        if not SUMMARY_PATH.exists():
            return []
        summary = json.loads(SUMMARY_PATH.read_text())
    m = summary["meta"]
    L = ["## Held-out validation of the tuned sets", ""]
    L.append(f"`puma560 validate` (committed `benchmarks/validation_summary.json`, not re-run by `puma560 paper`): "
             f"{m['n_scenarios']} held-out scenarios ({m['per_stratum']} per stratum of the training suite, seed "
             f"{m['seed']}, harder tails), {m['duration_s']:g} s each; `tuned` under `generous` limits, `tuned_puma` "
             f"under `puma` limits. Success = `stable`; r = worst-joint RMSE (rad; a diverged run counts 1 rad). "
             f"Brackets: 95 % percentile bootstrap intervals ({m['resamples']} resamples). Wall time "
             f"{m['wall_s']:.0f} s of validation runs (worker processes: {m['workers']}).")
    L.append("")
    for mode, table in summary["stats"].items():
        L.append(f"### actuator limits = `{mode}` (set `{m['sets'][mode]}`)")
        L.append("")
        L += stats_table(table)
        L.append("")
        wins = [p for p in summary["paired"][mode] if p["rmse"]["verdict"] != "no difference shown"]
        ties = [p for p in summary["paired"][mode] if p["rmse"]["verdict"] == "no difference shown"]
        L.append("Paired comparisons of r on the same scenarios (\"A beats B\" only where the 95 % interval of "
                 "the mean difference excludes 0):")
        L.append("")
        for p in wins:
            w, lo_ = (p["a"], p["b"]) if p["rmse"]["verdict"] == "A beats B" else (p["b"], p["a"])
            d = p["rmse"]
            L.append(f"* {w} beats {lo_}: mean r({p['a']}) − r({p['b']}) = {d['mean_diff']:.4f} rad "
                     f"[{d['ci95'][0]:.4f}, {d['ci95'][1]:.4f}]")
        if ties:
            L.append("* no difference shown: " + ", ".join(f"{p['a']}–{p['b']}" for p in ties))
        L.append("")
    if rows:
        L += _paper_ordering(rows, summary)
    return L


def _g(x: Any) -> str:
    return "—" if x is None or not math.isfinite(float(x)) else format(float(x), ".4g")


def _paper_ordering(rows: list[dict], summary: dict) -> list[str]:
    """The ordering of the tuned controllers on the paper's two scenarios (one deterministic run
    each, no interval), next to what the held-out data supports."""
    L = ["### Ordering on the paper's two scenarios (tuned sets)", ""]
    puma_rows = [r for r in rows if r.get("params") == "tuned" and r.get("actuator_limits") == "puma"]
    if puma_rows:
        own = sorted({r["policy"] for r in puma_rows if r.get("params_entry") == "tuned_puma"})
        other = sorted({r["policy"] for r in puma_rows if r.get("params_entry") != "tuned_puma"})
        L.append(f"* Under the PUMA limits the `tuned` rows use `tuned_puma` (tuned under those limits) for "
                 f"{', '.join(own) or 'no controller'}" + (f"; for {', '.join(other)} the file has no `tuned_puma` "
                                                           "entry and the generous `tuned` set is used" if other else "")
                 + ".")
    stats = summary["paired"]
    for mode in summary["stats"]:
        for scen in ("normal", "fault"):
            sel = [r for r in rows if r.get("params") == "tuned" and r.get("scenario") == scen
                   and (r.get("actuator_limits") or "generous") == mode and r.get("policy") in summary["stats"][mode]]
            if not sel:
                continue
            key = lambda r: (r["diverged"], r["rmse_max"] if r["rmse_max"] is not None else math.inf)  # noqa: E731
            order = sorted(sel, key=key)
            L.append(f"* `{mode}`, `{scen}`: " + " < ".join(
                f"{r['policy']} ({'diverged' if r['diverged'] else _g(r['rmse_max']) + ' rad'}"
                f"{', stable' if r.get('stable') else ', not stable' if r.get('stable') is False else ''})"
                for r in order) + " (worst-joint RMSE of one deterministic 40-s run: no interval)")
        beats, loses, ties = [], [], []
        for p in stats[mode]:
            if "afismc_do" not in (p["a"], p["b"]):
                continue
            other = p["b"] if p["a"] == "afismc_do" else p["a"]
            v = p["rmse"]["verdict"]
            if v == "no difference shown":
                ties.append(other)
            elif (v == "A beats B") == (p["a"] == "afismc_do"):
                beats.append(other)
            else:
                loses.append(other)
        if beats or loses or ties:
            L.append(f"* held out, `{mode}` (paired 95 % intervals of the mean r): AFISMC-DO beats "
                     f"{', '.join(beats) or 'no controller'}; "
                     f"{'is beaten by ' + ', '.join(loses) if loses else 'is beaten by no controller'}; "
                     f"no difference shown against {', '.join(ties) or 'none'}.  The paper's claim that "
                     f"AFISMC-DO is the most accurate {'holds' if not loses and not ties else 'does not hold'} "
                     f"on the held-out scenarios.")
    L.append("")
    return L


def add_arguments(parser: argparse.ArgumentParser) -> None:
    from .tune import SEARCH_SPACE

    parser.add_argument("--controllers", default=",".join(SEARCH_SPACE), help="comma-separated names (default: all)")
    parser.add_argument("--params-file", default=None, help="tuned parameter file (default controllers/tuned_params.json)")
    parser.add_argument("--seed", type=int, default=DEFAULT_SEED, help=f"held-out suite seed (default {DEFAULT_SEED})")
    parser.add_argument("--per-stratum", type=int, default=PER_STRATUM,
                        help=f"scenarios per stratum (default {PER_STRATUM}: {PER_STRATUM * 16} scenarios)")
    parser.add_argument("--duration", type=float, default=DEFAULT_DURATION, help="episode length, s (default 5)")
    parser.add_argument("--actuator-limits", default="generous,puma", help="modes (default: both)")
    parser.add_argument("--resamples", type=int, default=DEFAULT_RESAMPLES, help="bootstrap resamples (default 2000)")
    parser.add_argument("--workers", type=int, default=2, help="processes (default 2)")
    parser.add_argument("--out", default="results/validate", help="output folder (default results/validate)")
    parser.add_argument("--summary-file", default=None,
                        help="also write the summary here (e.g. benchmarks/validation_summary.json)")


def main(args: argparse.Namespace) -> int:
    from .io import atomic_write_json, check_out_dir, check_out_file, output_lock
    from .tune import ACTUATOR_MODES, ONSET_S

    out = check_out_dir(args.out)
    summary_file = check_out_file(args.summary_file, "--summary-file") if args.summary_file else None
    names = [n.strip() for n in args.controllers.split(",") if n.strip()]
    modes = tuple(m.strip() for m in args.actuator_limits.split(",") if m.strip())
    if not names:
        raise ValueError("--controllers must name at least one controller")
    if not modes or any(m not in ACTUATOR_MODES for m in modes):
        raise ValueError(f"--actuator-limits must be a non-empty list of {list(ACTUATOR_MODES)}, found {args.actuator_limits!r}")
    if args.per_stratum < 1 or args.resamples < 100 or args.workers < 1:
        raise ValueError("--per-stratum and --workers must be >= 1 and --resamples >= 100")
    if not (ONSET_S[1] + 4.0 <= args.duration <= 20.0):
        raise ValueError(f"--duration must be in [{ONSET_S[1] + 4.0:g}, 20] s, found {args.duration!r}")
    if args.params_file:
        p = Path(args.params_file)
        if not p.is_file():
            raise ValueError(f"--params-file {p} does not exist")
    with output_lock(out):
        summary = validate(names, params_file=args.params_file, seed=args.seed, duration=args.duration,
                           per_stratum=args.per_stratum, workers=args.workers, modes=modes, resamples=args.resamples)
        atomic_write_json(out / "validation_summary.json", summary)
        if summary_file is not None:
            atomic_write_json(summary_file, merge_into(summary_file, summary))
    import logging

    log = logging.getLogger(__name__)
    for mode, table in summary["stats"].items():
        for name, s in table.items():
            log.info("%-8s %-10s success %s, mean r %s", mode, name, _ci(s["success_rate"], pct=True), _ci(s["rmse_mean"]))
    log.info("wrote %s in %.0f s", out / "validation_summary.json", summary["meta"]["wall_s"])
    return 0
