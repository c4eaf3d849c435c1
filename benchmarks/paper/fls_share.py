"""What the fuzzy logic system contributes: the ablation under both readings of its inputs.

Issue 13, item 4.  Section V feeds the FLS ``Z = [q, q̇, u_f]`` unscaled into memberships
centred at ±7 (``fls_input_scaling="paper"``); :mod:`controllers.fuzzy` documents a second
reading, ``"normalised"``, that maps each input's operating range onto the universe.  This
module runs, in both paper scenarios (``normal``: Puma560-v0; ``fault``: Puma560Fault-v0,
the faults (71)) and with Table I's parameters otherwise, the ablation

    ISMC → FISMC → FISMC-DO → AFISMC-DO

under both readings (ISMC has no FLS: one run per scenario, listed under both), and records
per run the joint RMSEs and the RMS of each term of the command (N m, the controllers'
``u_nominal``, ``u_fls``, ``u_do``, ``u_switching`` signals, which sum to ``u``; see
:mod:`controllers.afismc_do`), plus the RMS of ``u`` itself.

:func:`render_fls_share` turns the numbers into a markdown section whose sentences are
computed, with these documented criteria:

* the FLS is **inert** in a run when ``RMS(u_fls) < 1 %`` of ``RMS(u)`` on every joint;
* a change of the mean RMSE is **negligible** below 5 % (relative);
* Remark 7 ("the FLS approximation errors would have been eventually compensated by the
  disturbance observer") is **consistent with** the runs of a scenario when the reading
  changes FISMC's mean RMSE by more than 5 % but FISMC-DO's and AFISMC-DO's by less than
  half as much (relatively); **not tested** when the reading does not change FISMC either
  (nothing to compensate); **not supported** otherwise.

Example
-------
>>> from puma560.benchmarks.paper.fls_share import render_fls_share
>>> lines = render_fls_share({"meta": {"duration": 1.0, "seed": 0}, "rows": []})
>>> lines[0]
'## What the FLS contributes (ablation under both FLS input readings)'
"""

from __future__ import annotations

from typing import Any

import numpy as np

__all__ = ["ABLATION", "READINGS", "SCENARIOS", "TERMS", "run_fls_share", "render_fls_share"]

#: The ablation, in the order of Sections III-IV.
ABLATION = ("ismc", "fismc", "fismc_do", "afismc_do")
#: Readings of the FLS inputs (controllers.fuzzy.INPUT_SCALINGS).
READINGS = ("paper", "normalised")
SCENARIOS = {"normal": "Puma560-v0", "fault": "Puma560Fault-v0"}
#: The terms of u, in the order of (59) + (44).
TERMS = ("u_nominal", "u_fls", "u_do", "u_switching")
#: criteria of the computed wording (module docstring)
INERT_SHARE = 0.01
NEGLIGIBLE_CHANGE = 0.05

_LABELS = {"ismc": "ISMC", "fismc": "FISMC", "fismc_do": "FISMC-DO", "afismc_do": "AFISMC-DO"}


def _rms(x: np.ndarray) -> list[float]:
    x = np.asarray(x, dtype=np.float64)
    if x.shape[0] == 0:
        return [float("nan")] * x.shape[1]
    return np.sqrt(np.mean(x**2, axis=0)).tolist()


def _job(args: tuple[str, str, str | None, float, int]) -> dict[str, Any]:
    """One episode of the ablation -> one row (JSON-able)."""
    policy, scenario, reading, duration, seed = args
    from ..evaluate import evaluate
    from ..executor import RunSpec, build_env, build_policy
    from ..metrics import episode_metrics

    spec = RunSpec(env_id=SCENARIOS[scenario], policy=policy, params="paper", duration=duration, seed=seed,
                   policy_kwargs={} if reading is None else {"fls_input_scaling": reading})
    env = build_env(spec)
    try:
        c = build_policy(spec, env)
        result = evaluate(c, env, seed=seed, record=True, policy_name=policy)
    finally:
        env.close()
    m = episode_metrics(result)
    sig = result.signals
    u = sum(sig[k] for k in TERMS if k in sig)
    # e2 = q̇ − α1 = ė + K1 e (52), (54), the error that drives (60) (end of each interval)
    e2 = (result.qd - result.qd_d) + np.asarray(c.params["K1"]) * result.e
    gamma = c.params.get("gamma")
    return {
        "scenario": scenario,
        "env_id": SCENARIOS[scenario],
        "policy": policy,
        "fls_input_scaling": reading,
        "rmse": m["rmse"],
        "rmse_mean": m["rmse_mean"],
        "diverged": m["diverged"],
        "diverged_at_s": m["diverged_at_s"],
        "steps": m["steps"],
        "terms_rms": {k: _rms(sig[k]) for k in TERMS if k in sig},
        "u_rms": _rms(u),
        "fls_output_rms": _rms(sig["fls_output"]) if "fls_output" in sig else None,
        "e2_rms": _rms(e2),
        # steady state of (60), Ŵ = e2 ψ / (2γ), and |ψ|² <= 1 (ψ sums to 1): |Ŵᵀψ| <~ |e2| / (2γ)
        "fls_leakage_bound_rms": (np.asarray(_rms(e2)) / (2.0 * gamma)).tolist() if gamma else None,
        "switch_gain": np.asarray(c._switch_gain()).tolist() if hasattr(c, "_switch_gain") and policy != "afismc_do"
        else None,
    }


def run_fls_share(*, duration: float = 40.0, seed: int = 0, workers: int = 1, progress: bool = False) -> dict[str, Any]:
    """Run the ablation (module docstring) in both scenarios and both readings.

    Returns
    -------
    dict
        ``{"meta": {"duration", "seed", "params", "controllers", "readings", "scenarios"},
        "rows": [...]}``; each row: ``scenario``, ``env_id``, ``policy``,
        ``fls_input_scaling`` (None for ISMC), ``rmse`` (rad, per joint), ``rmse_mean``,
        ``diverged``, ``diverged_at_s``, ``steps``, ``terms_rms`` (``{term: per-joint RMS,
        N m}`` for the terms the law has), ``u_rms`` (N m), ``fls_output_rms`` (rad/s², or None),
        ``e2_rms`` (rad/s, ``ė + K1 e``, what drives (60)), ``fls_leakage_bound_rms``
        (``RMS(e2)/(2γ)``, rad/s²: the size (60)'s leakage allows ``Ŵᵀψ``, or None) and
        ``switch_gain`` (the sign law's gain per joint, rad/s²: ρ + ν, ϑ + ν, ε̄ + ν; None for AFISMC-DO).
    """
    if not (isinstance(duration, (int, float)) and np.isfinite(duration) and duration > 0):
        raise ValueError(f"duration must be a positive number of seconds, found {duration!r}")
    if isinstance(workers, bool) or not isinstance(workers, int) or workers < 1:
        raise ValueError(f"workers must be a positive integer, found {workers!r}")
    tasks = []
    for scenario in SCENARIOS:
        for policy in ABLATION:
            for reading in (None,) if policy == "ismc" else READINGS:
                tasks.append((policy, scenario, reading, float(duration), int(seed)))
    from ..executor import Executor

    rows = Executor(workers, progress="fls share" if progress else False).map(_job, tasks)
    return {
        "meta": {"duration": float(duration), "seed": int(seed), "params": "paper", "controllers": list(ABLATION),
                 "readings": list(READINGS), "scenarios": dict(SCENARIOS)},
        "rows": rows,
    }


# -- rendering --------------------------------------------------------------------------------


def _find(rows: list[dict[str, Any]], scenario: str, policy: str, reading: str) -> dict[str, Any] | None:
    for r in rows:
        if r["scenario"] == scenario and r["policy"] == policy and r["fls_input_scaling"] in (reading, None):
            return r
    return None


def _fmt(x: Any, digits: int = 3) -> str:
    if x is None or (isinstance(x, float) and not np.isfinite(x)):
        return "n/a"
    return f"{x:.{digits}g}"


def _joints(values: list[float] | None, digits: int = 3) -> str:
    return "n/a" if values is None else " / ".join(_fmt(v, digits) for v in values)


def _change(new: dict[str, Any] | None, old: dict[str, Any] | None) -> float | None:
    """Relative change of the mean RMSE, ``new/old − 1`` (None if either is missing or diverged)."""
    if new is None or old is None or new["diverged"] or old["diverged"]:
        return None
    a, b = new["rmse_mean"], old["rmse_mean"]
    if a is None or b is None or not (np.isfinite(a) and np.isfinite(b)) or b <= 0:
        return None
    return a / b - 1.0


def _pct(x: float | None) -> str:
    return "n/a" if x is None else f"{100 * x:+.1f} %"


def _share(row: dict[str, Any] | None) -> float | None:
    """max over joints of RMS(u_fls) / RMS(u)."""
    if row is None or "u_fls" not in row["terms_rms"]:
        return None
    fls, u = np.asarray(row["terms_rms"]["u_fls"]), np.asarray(row["u_rms"])
    ok = np.isfinite(fls) & np.isfinite(u) & (u > 0)
    return float(np.max(fls[ok] / u[ok])) if ok.any() else None


def render_fls_share(data: dict[str, Any]) -> list[str]:
    """Markdown lines: the ablation table, the AFISMC-DO terms and the computed verdicts."""
    rows = data.get("rows", [])
    meta = data.get("meta", {})
    lines = ["## What the FLS contributes (ablation under both FLS input readings)", ""]
    lines.append(
        f"Table I parameters, {_fmt(meta.get('duration'))} s, seed {meta.get('seed')}; `paper`: Z = [q, q̇, u_f] "
        "unscaled (Section V), `normalised`: each input's operating range mapped onto the memberships' "
        "[−7, 7] (`controllers.fuzzy`).  ISMC has no FLS (one run, shown under both readings).  "
        f"Criteria: the FLS is *inert* when RMS(u_fls) < {100 * INERT_SHARE:.0f} % of RMS(u) on every joint; "
        f"an RMSE change below {100 * NEGLIGIBLE_CHANGE:.0f} % is *negligible* (`benchmarks/fls_share.py`)."
    )
    lines.append("")
    if not rows:
        lines += ["No runs.", ""]
        return lines
    scenarios = [s for s in SCENARIOS if any(r["scenario"] == s for r in rows)]
    lines += ["| scenario | controller | reading | RMSE per joint (rad) | mean (rad) | diverged | max RMS(u_fls)/RMS(u) |",
              "|---|---|---|---|---|---|---|"]
    for s in scenarios:
        for p in ABLATION:
            for reading in (READINGS[:1] if p == "ismc" else READINGS):
                r = _find(rows, s, p, reading)
                if r is None:
                    continue
                div = f"yes, at {_fmt(r['diverged_at_s'])} s" if r["diverged"] else "no"
                share = _share(r)
                lines.append(f"| {s} | {_LABELS[p]} | {reading if r['fls_input_scaling'] else '—'} | "
                             f"{_joints(r['rmse'])} | {_fmt(r['rmse_mean'])} | {div} | "
                             f"{'—' if share is None else f'{100 * share:.2g} %'} |")
    lines.append("")
    lines += ["RMS of each term of AFISMC-DO's command, N m per joint (u = u_nominal + u_fls + u_do + u_switching):", "",
              "| scenario | reading | u_nominal | u_fls | u_do | u_switching | u |", "|---|---|---|---|---|---|---|"]
    for s in scenarios:
        for reading in READINGS:
            r = _find(rows, s, "afismc_do", reading)
            if r is None:
                continue
            t = r["terms_rms"]
            lines.append(f"| {s} | {reading} | " + " | ".join(_joints(t.get(k)) for k in TERMS)
                         + f" | {_joints(r['u_rms'])} |")
    lines.append("")
    lines += _verdicts(rows, scenarios)
    return lines


def _verdicts(rows: list[dict[str, Any]], scenarios: list[str]) -> list[str]:
    out = ["What the numbers say:", ""]
    for s in scenarios:
        parts = []
        for reading in READINGS:
            inert = [p for p in ABLATION[1:] if (sh := _share(_find(rows, s, p, reading))) is not None and sh < INERT_SHARE]
            shares = {p: _share(_find(rows, s, p, reading)) for p in ABLATION[1:]}
            big = max((v for v in shares.values() if v is not None), default=None)
            if len(inert) == len(ABLATION) - 1:
                parts.append(f"under the `{reading}` reading the FLS is inert in every controller "
                             f"(at most {100 * big:.2g} % of the RMS command)")
            elif big is not None:
                parts.append(f"under the `{reading}` reading the FLS term reaches {100 * big:.2g} % of the RMS command"
                             + (f" (inert in {', '.join(_LABELS[p] for p in inert)})" if inert else ""))
        add = []
        for reading in READINGS:
            fis, ism = _find(rows, s, "fismc", reading), _find(rows, s, "ismc", reading)
            c = _change(fis, ism)
            if c is not None:
                word = "negligible" if abs(c) < NEGLIGIBLE_CHANGE else ("better" if c < 0 else "worse")
                text = f"ISMC → FISMC changes the mean RMSE by {_pct(c)} under `{reading}` ({word})"
                sh = _share(fis)
                if abs(c) >= NEGLIGIBLE_CHANGE and sh is not None and sh < INERT_SHARE:
                    g1, g2 = ism.get("switch_gain"), fis.get("switch_gain")
                    text += (", which the inert FLS cannot explain: the two laws also differ in the switching gain"
                             + (f" (ISMC ρ + ν = {_fmt(max(g1))}, FISMC ϑ + ν = {_fmt(max(g2))} rad/s²)" if g1 and g2 else ""))
                add.append(text)
        bounds = []
        for reading in READINGS:
            r = _find(rows, s, "afismc_do", reading)
            if r is not None and r.get("fls_leakage_bound_rms") and r.get("fls_output_rms"):
                bounds.append(f"`{reading}`: RMS(Ŵᵀψ) {_joints(r['fls_output_rms'], 2)} against RMS(e2)/(2γ) "
                              f"{_joints(r['fls_leakage_bound_rms'], 2)} rad/s²")
        if bounds:
            add.append("for AFISMC-DO the leakage of (60) keeps the FLS output below about |e2|/(2γ) whatever the reading (steady state Ŵ = e2ψ/(2γ); "
                       + "; ".join(bounds) + ")")
        reading_change = {p: _change(_find(rows, s, p, "normalised"), _find(rows, s, p, "paper")) for p in ABLATION[1:]}
        rc = ", ".join(f"{_LABELS[p]} {_pct(v)}" for p, v in reading_change.items())
        fis, do1, do2 = (reading_change[p] for p in ("fismc", "fismc_do", "afismc_do"))
        if fis is None or do1 is None or do2 is None:
            remark = "cannot be judged here (a run diverged or is missing)"
        elif abs(fis) < NEGLIGIBLE_CHANGE:
            remark = ("is not tested by these runs: the reading hardly changes FISMC either, so there is no FLS "
                      "error for the DO to compensate")
        elif max(abs(do1), abs(do2)) < 0.5 * abs(fis):
            remark = "is consistent with these runs: with the DO the reading matters less than without it"
        else:
            remark = "is not supported by these runs: with the DO the reading matters as much as without it"
        out.append(f"- **{s}**: " + "; ".join(parts) + ".  " + ("; ".join(add) + ".  " if add else "")
                   + f"Normalised vs paper reading, mean RMSE: {rc}.  Remark 7's claim that the DO compensates "
                   f"the FLS's errors {remark}.")
    out.append("")
    return out
