"""``report.md`` of ``puma560 paper``, generated from ``metrics.json`` alone.

Nothing in the report is written by hand: every number is read from the files of the
output folder (``metrics.json``, ``run.json``, ``mechanism.json``, ``paper_data.json``),
and every sentence about a claim is chosen by a test on those numbers
(:func:`evaluate_claims`).  Re-running :func:`write_report` on an edited ``metrics.json``
regenerates the tables and the verdicts.

The paper's claims and the criteria used here
---------------------------------------------
``ordering_<scenario>``
    Mean RMSE over the three joints strictly decreasing CTC > PID > NFTSMC > AFISMC-DO
    (Tables II-III).  A diverged run ranks worst.
``afismc_within_2x``
    AFISMC-DO's RMSE on every joint in both scenarios within a factor 2 of the paper's,
    ``0.5 <= ours / paper <= 2``, and no divergence.
``afismc_no_big_difference``
    "No big difference between normal and fault operation" for AFISMC-DO: on every joint
    ``abs(RMSE_fault - RMSE_normal) <= max(0.5 RMSE_normal, 0.5 mrad)`` and no divergence (the
    paper's own numbers differ by at most 0.0001 rad, 5 %).
``ctc_degrades``
    "CTC degrading strongly under faults": CTC's mean RMSE under the faults at least 2x its
    normal one, or divergence (the paper's ratio is 3.7).

The claims are tested in the paper's setting (``actuator_limits = "generous"``).  "Stable"
appears in the report only as the verdict of :func:`benchmarks.metrics.stability` (the
one definition: not diverged, error bounded and not growing over the last window, no
limit cycle outside the forced lines of (69)-(70)), in the stability tables of both
actuator modes.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np

from ..formatting import fmt

__all__ = ["evaluate_claims", "render_report", "write_report", "fmt", "DISPLAY"]

#: policy -> display name in the tables
DISPLAY = {"ctc": "CTC", "pid": "PID", "nftsmc": "NFTSMC", "afismc_do": "AFISMC-DO", "ismc": "ISMC",
           "fismc": "FISMC", "fismc_do": "FISMC-DO", "pid_joint": "PID (independent joint)"}
ORDER = ["ctc", "pid", "nftsmc", "afismc_do"]
ABLATION = ["ismc", "fismc", "fismc_do", "afismc_do"]
WITHIN_FACTOR = 2.0
NO_BIG_DIFF_REL = 0.5
NO_BIG_DIFF_ABS_RAD = 5e-4
CTC_DEGRADE_FACTOR = 2.0


def _mode(r: dict) -> str:
    """A row's actuator mode (rows written before the modes existed are the paper's setting)."""
    return r.get("actuator_limits", "generous")


def _row(rows: list[dict], scenario: str, policy: str, params: str, mode: str | None = None) -> dict | None:
    for r in rows:
        if r["scenario"] == scenario and r["policy"] == policy and r["params"] == params and (mode is None or _mode(r) == mode):
            return r
    return None


def stability_text(r: dict | None) -> str:
    """The verdict of :func:`benchmarks.metrics.stability` for a row, in words."""
    if r is None:
        return "—"
    st = r.get("stable")
    if st is None:
        return "not evaluated" if "stable" in r else "—"
    if st:
        return "stable"
    parts = []
    for reason in r.get("stability_reasons") or []:
        if reason == "limit cycle":
            js = r.get("limit_cycle_joints") or []
            amp, fr = r.get("limit_cycle_amplitude") or [], r.get("limit_cycle_frequency_hz") or []
            parts.append("limit cycle " + ", ".join(f"joint {j}: {fmt(amp[j - 1], 3)} rad at {fmt(fr[j - 1], 3)} Hz"
                                                    for j in js))
        elif reason == "diverged":
            parts.append(f"diverged at {fmt(r.get('diverged_at_s'))} s")
        else:
            parts.append(reason)
    return "**not stable** (" + "; ".join(parts) + ")"


def _stability_table(rows: list[dict], params: str, mode: str, policies: list[str]) -> list[str]:
    lines = ["| controller | normal | fault | peak torque fault (N·m) | over rated | saturated share fault |",
             "|---|---|---|---|---|---|"]
    for p in policies:
        rn, rf = _row(rows, "normal", p, params, mode), _row(rows, "fault", p, params, mode)
        if rn is None and rf is None:
            continue
        peak = ", ".join(fmt(x, 4) for x in (rf or {}).get("peak_torque") or []) or "—"
        sat = ", ".join(fmt(x, 3) for x in (rf or {}).get("saturation_fraction") or []) or "—"
        over = fmt((rf or {}).get("over_rating")) if rf and "over_rating" in rf else "—"
        lines.append(f"| {_name(p)} | {stability_text(rn)} | {stability_text(rf)} | {peak} | {over} | {sat} |")
    return lines


def _score(r: dict | None) -> float:
    if r is None:
        return float("nan")
    return float("inf") if r["diverged"] else float(r["rmse_mean"])


def _name(p: str) -> str:
    return DISPLAY.get(p, p)


def evaluate_claims(rows: list[dict], paper_data: dict, *, params: str) -> list[dict[str, Any]]:
    """The paper's claims, tested on the rows of one parameter set.

    Returns
    -------
    list of dict
        ``{"id", "claim", "criterion", "holds" (True/False/None when rows are missing),
        "evidence" (a sentence built from the numbers), "figure" (relative path or None),
        "mechanism" (list of sentences built from the numbers, where the claim fails)}``.
    """
    out = []
    table = {"normal": paper_data["table_ii_normal_rmse"], "fault": paper_data["table_iii_fault_rmse"]}
    # -- ordering
    for scen in ("normal", "fault"):
        rs = {p: _row(rows, scen, p, params) for p in ORDER}
        claim = {"id": f"ordering_{scen}", "figure": f"figures/{params}/fig_rmse_bars.png",
                 "claim": f"mean-RMSE ordering CTC > PID > NFTSMC > AFISMC-DO ({scen} operation, Table {'II' if scen == 'normal' else 'III'})",
                 "criterion": "mean RMSE over joints strictly decreasing in that order; a diverged run ranks worst",
                 "mechanism": []}
        if any(v is None for v in rs.values()):
            claim.update(holds=None, evidence="not run (a controller of the ordering is missing)")
            out.append(claim)
            continue
        scores = [_score(rs[p]) for p in ORDER]
        pairs = [(ORDER[i], ORDER[i + 1]) for i in range(3)]
        broken = [(a, b) for (a, b), (sa, sb) in zip(pairs, zip(scores, scores[1:])) if not sa > sb]
        ranking = sorted(ORDER, key=lambda p: -_score(rs[p]))
        claim["holds"] = not broken
        claim["evidence"] = "measured mean RMSE: " + ", ".join(
            f"{_name(p)} {_mean_text(rs[p])}" for p in ORDER
        ) + f"; measured order (worst first): {' > '.join(_name(p) for p in ranking)}"
        for a, b in broken:
            ra, rb = rs[a], rs[b]
            pa, pb = np.mean(table[scen][a]), np.mean(table[scen][b])
            worst_j = int(np.argmax(np.asarray(rb["rmse"]) / np.maximum(np.asarray(ra["rmse"]), 1e-300)))
            claim["mechanism"].append(
                f"{_name(a)} ({_mean_text(ra)}) is not worse than {_name(b)} ({_mean_text(rb)}); "
                f"the paper has {fmt(pa)} vs {fmt(pb)}. Ours/paper: {_name(a)} ×{fmt(ra['rmse_mean'] / pa, 3)}, "
                f"{_name(b)} ×{fmt(rb['rmse_mean'] / pb, 3)}; the largest gap is on joint {worst_j + 1} "
                f"({fmt(ra['rmse'][worst_j])} vs {fmt(rb['rmse'][worst_j])} rad)."
            )
            fa = _fault_windows(rb)
            if scen == "fault" and fa:
                claim["mechanism"].append(f"{_name(b)} RMSE per window: {fa}.")
        out.append(claim)
    # -- AFISMC-DO within 2x
    claim = {"id": "afismc_within_2x", "figure": f"figures/{params}/fig2_do_estimate.png",
             "claim": "AFISMC-DO's RMSE on every joint within 2× of the paper's (Tables II-III)",
             "criterion": f"1/{WITHIN_FACTOR:g} <= ours/paper <= {WITHIN_FACTOR:g} on every joint in both scenarios, no divergence",
             "mechanism": []}
    rn, rf = _row(rows, "normal", "afismc_do", params), _row(rows, "fault", "afismc_do", params)
    if rn is None or rf is None:
        claim.update(holds=None, evidence="not run")
    else:
        parts, ok = [], True
        for scen, r in (("normal", rn), ("fault", rf)):
            ratio = np.asarray(r["rmse"]) / np.asarray(table[scen]["afismc_do"])
            good = bool(np.all((ratio >= 1 / WITHIN_FACTOR) & (ratio <= WITHIN_FACTOR))) and not r["diverged"]
            ok &= good
            parts.append(f"{scen}: ours/paper = " + ", ".join(f"×{fmt(x, 3)}" for x in ratio)
                         + (" (diverged)" if r["diverged"] else ""))
            if not good:
                if r["diverged"]:
                    claim["mechanism"].append(f"{scen}: the run diverged at t = {fmt(r['diverged_at_s'])} s.")
                elif np.all(ratio < 1 / WITHIN_FACTOR):
                    de, dt = r.get("do_error_rms"), r.get("do_true_rms")
                    msg = (f"{scen}: AFISMC-DO tracks {fmt(1 / np.max(ratio), 3)}–{fmt(1 / np.min(ratio), 3)}× better than "
                           f"the paper reports.")
                    if de is not None and dt is not None:
                        msg += (" The DO's estimation error Δ̂ − Δ has RMS " + ", ".join(fmt(x, 3) for x in de)
                                + " rad/s² against a true lumped disturbance of RMS " + ", ".join(fmt(x, 3) for x in dt)
                                + " rad/s² (Fig. 2): with the exact nominal model and a 1 kHz loop the DO cancels the smooth "
                                  "friction (68) and load (69), leaving only its lag.")
                    claim["mechanism"].append(msg)
                else:
                    fw = _fault_windows(r)
                    claim["mechanism"].append(f"{scen}: ours/paper per joint " + ", ".join(f"×{fmt(x, 3)}" for x in ratio)
                                              + (f"; RMSE per window: {fw}" if fw else "") + ".")
        claim["holds"] = ok
        claim["evidence"] = "; ".join(parts)
    out.append(claim)
    # -- no big difference
    claim = {"id": "afismc_no_big_difference", "figure": f"figures/{params}/fig5_errors_fault.png",
             "claim": "no big difference between normal and fault operation for AFISMC-DO",
             "criterion": (f"abs(RMSE_fault − RMSE_normal) <= max({NO_BIG_DIFF_REL:g} RMSE_normal, {NO_BIG_DIFF_ABS_RAD * 1e3:g} mrad) "
                           "on every joint, no divergence"),
             "mechanism": []}
    if rn is None or rf is None:
        claim.update(holds=None, evidence="not run")
    else:
        a, b = np.asarray(rn["rmse"]), np.asarray(rf["rmse"])
        tol = np.maximum(NO_BIG_DIFF_REL * a, NO_BIG_DIFF_ABS_RAD)
        ok = bool(np.all(np.abs(b - a) <= tol)) and not rf["diverged"] and not rn["diverged"]
        claim["holds"] = ok
        claim["evidence"] = ("RMSE normal " + ", ".join(fmt(x) for x in a) + " rad; fault " + ", ".join(fmt(x) for x in b)
                             + " rad" + (f" (diverged at {fmt(rf['diverged_at_s'])} s)" if rf["diverged"] else ""))
        if not ok:
            fw = _fault_windows(rf)
            if fw:
                claim["mechanism"].append(f"Fault run, RMSE per window: {fw}.")
    out.append(claim)
    # -- CTC degrades
    claim = {"id": "ctc_degrades", "figure": f"figures/{params}/fig5_errors_fault.png",
             "claim": "CTC degrades strongly under the faults",
             "criterion": f"CTC mean RMSE fault >= {CTC_DEGRADE_FACTOR:g}× normal, or divergence (paper: ×{fmt(np.mean(table['fault']['ctc']) / np.mean(table['normal']['ctc']), 3)})",
             "mechanism": []}
    cn, cf = _row(rows, "normal", "ctc", params), _row(rows, "fault", "ctc", params)
    if cn is None or cf is None:
        claim.update(holds=None, evidence="not run")
    else:
        ratio = _score(cf) / max(_score(cn), 1e-300)
        claim["holds"] = bool(cf["diverged"] or ratio >= CTC_DEGRADE_FACTOR)
        claim["evidence"] = f"CTC mean RMSE normal {fmt(cn['rmse_mean'])} rad, fault {'diverged' if cf['diverged'] else fmt(cf['rmse_mean'])} rad (×{fmt(ratio, 3)})"
        if not claim["holds"]:
            fw = _fault_windows(cf)
            claim["mechanism"].append(f"CTC RMSE per window: {fw}." if fw else "no fault windows recorded")
    out.append(claim)
    return out


def _mean_text(r: dict) -> str:
    """'0.0123 rad' or 'diverged at 39.3 s, 0.307 rad before'."""
    if r["diverged"]:
        return f"diverged at {fmt(r['diverged_at_s'])} s; {fmt(r['rmse_mean'])} rad before"
    return f"{fmt(r['rmse_mean'])} rad"


def _fault_windows(r: dict) -> str:
    """'0–20 s: a, b, c; 20–30 s: ...' from a row's fault windows."""
    parts = []
    for i, f in enumerate(r.get("faults") or []):
        if i == 0 and f.get("rmse_before") is not None:
            parts.append(f"before {fmt(f['onset_s'])} s: " + ", ".join(fmt(x, 3) for x in f["rmse_before"]))
        if f.get("rmse_after") is not None:
            parts.append(f"{fmt(f['onset_s'])}–{fmt(f['window_end_s'])} s: " + ", ".join(fmt(x, 3) for x in f["rmse_after"]))
    return "; ".join(parts) + (" rad" if parts else "")


def _table_rmse(rows, scenario, params, paper_table, extra_policies) -> list[str]:
    head = "| Controller | " + " | ".join(f"E{j} ours | E{j} paper | ratio" for j in (1, 2, 3)) + " | mean ours | mean paper |"
    lines = [head, "|" + "---|" * (2 + 9 + 1)]
    for p in ORDER + [x for x in extra_policies if x not in ORDER]:
        r = _row(rows, scenario, p, params)
        if r is None:
            continue
        paper = paper_table.get(p)
        cells = []
        for j in range(3):
            ours = r["rmse"][j] if j < len(r["rmse"]) else None
            pj = paper[j] if paper else None
            cells += [fmt(ours), fmt(pj) if pj is not None else "—", fmt(ours / pj, 3) if (pj and ours is not None) else "—"]
        name = _name(p) + (" ⚠ diverged at " + fmt(r["diverged_at_s"]) + " s" if r["diverged"] else "")
        lines.append(f"| {name} | " + " | ".join(cells) + f" | {fmt(r['rmse_mean'])} | {fmt(np.mean(paper)) if paper else '—'} |")
    return lines


def _table_details(rows, scenario, params, policies) -> list[str]:
    lines = ["| Controller | max abs error (rad) | RMS torque (N·m) | chattering (N·m/s) | RMSE 20–30 s (rad) | RMSE 30 s–end (rad) | recovery after 20 s / 30 s (s) | diverged | wall (s) |",
             "|---|---|---|---|---|---|---|---|---|"]
    for p in policies:
        r = _row(rows, scenario, p, params)
        if r is None:
            continue
        f = r.get("faults") or []
        w1 = ", ".join(fmt(x, 3) for x in f[0]["rmse_after"]) if len(f) > 0 and f[0]["rmse_after"] else "—"
        w2 = ", ".join(fmt(x, 3) for x in f[1]["rmse_after"]) if len(f) > 1 and f[1]["rmse_after"] else "—"
        rec = " / ".join("(" + ", ".join(fmt(x, 3) if x is not None else "not" for x in ev["recovery_s"]) + ")" for ev in f) or "—"
        lines.append(f"| {_name(p)} | " + ", ".join(fmt(x, 3) for x in r["max_abs_error"]) + " | "
                     + ", ".join(fmt(x, 3) for x in r["rms_torque"]) + " | " + ", ".join(fmt(x, 3) for x in r["chattering"])
                     + f" | {w1} | {w2} | {rec} | {fmt(r['diverged'])}" + (f" at {fmt(r['diverged_at_s'])} s" if r["diverged"] else "")
                     + f" | {fmt(r['wall_s'], 3)} |")
    return lines


def render_report(rows: list[dict], meta: dict, mechanism: dict, paper_data: dict, *,
                  measurement: dict | None = None) -> str:
    """The Markdown report (see the module docstring)."""
    all_rows = rows
    modes = meta.get("actuator_modes") or sorted({_mode(r) for r in all_rows})
    rows = [r for r in all_rows if _mode(r) == "generous"]  # the paper's setting
    L: list[str] = []
    L.append("# PUMA 560 AFISMC-DO benchmark: reproduction of Tables II–III and Figs. 2–8")
    L.append("")
    L.append(f"Generated by `{meta.get('command', 'puma560 paper')}` from `metrics.json` (one row per scenario × policy × "
             "parameter set). Every number and verdict below is computed from those rows; nothing is written by hand.")
    L.append("")
    L.append(f"* seed {meta.get('seed')}, episode {fmt(meta.get('duration_s'))} s, control period {fmt(meta.get('control_dt_s'))} s, "
             f"physics step {fmt(meta.get('physics_dt_s'))} s, fault onsets {meta.get('fault_onsets_s')} s")
    L.append(f"* scenarios: " + "; ".join(f"`{k}` = `{v}` ({paper_data['scenarios'][k]['equations']})" for k, v in meta.get("scenarios", {}).items()))
    L.append(f"* wall time: {fmt(meta.get('wall_s_total'), 3)} s total, {fmt(meta.get('wall_s_runs'), 3)} s of episodes summed over "
             f"{meta.get('workers')} worker process(es)")
    L.append(f"* actuator modes (the env's `action_limits`): " + ", ".join(f"`{m}`" for m in modes)
             + " — `generous` is 10× the PUMA 560's rated torques (the paper has no input limits; the claims below are "
               "tested there), `puma` the rated torques (±97.6, ±186.4, ±89.4 N·m)")
    for note in meta.get("notes", []):
        L.append(f"* **note:** {note}")
    L.append("")
    params_sets = meta.get("params_sets_run") or sorted({r["params"] for r in rows if r["policy"] in DISPLAY})
    rl = sorted({r["policy"] for r in rows if r["policy"] not in DISPLAY})
    extra = [p for p in ("ismc", "fismc", "fismc_do", "pid_joint") if any(r["policy"] == p for r in rows)]
    claims_by_set = {ps: evaluate_claims(rows, paper_data, params=ps) for ps in params_sets}

    L.append("## Verdicts on the paper's claims")
    L.append("")
    L.append("| claim | criterion | " + " | ".join(f"params = `{ps}`" for ps in params_sets) + " |")
    L.append("|---|---|" + "---|" * len(params_sets))
    if params_sets:
        for i, c in enumerate(claims_by_set[params_sets[0]]):
            cells = []
            for ps in params_sets:
                h = claims_by_set[ps][i]["holds"]
                cells.append("holds" if h else ("**fails**" if h is False else "not run"))
            L.append(f"| {c['claim']} | {c['criterion']} | " + " | ".join(cells) + " |")
    L.append("")
    for ps in params_sets:
        L.append(f"### Summary, params = `{ps}`")
        L.append("")
        held = [c for c in claims_by_set[ps] if c["holds"]]
        failed = [c for c in claims_by_set[ps] if c["holds"] is False]
        para = (f"With the `{ps}` parameters, {len(held)} of {len(claims_by_set[ps])} claims hold"
                + (": " + "; ".join(c["claim"] for c in held) if held else "") + ". ")
        if failed:
            para += f"{len(failed)} fail" + ": " + "; ".join(c["claim"] for c in failed) + "."
        L.append(para)
        L.append("")
        for c in claims_by_set[ps]:
            L.append(f"* **{c['claim']}** — {'holds' if c['holds'] else ('fails' if c['holds'] is False else 'not run')}. "
                     f"{c['evidence']}.")
            for m in c.get("mechanism", []):
                L.append(f"  * mechanism: {m}")
            if c["holds"] is False and c.get("figure"):
                L.append(f"  * figure: [{c['figure']}]({c['figure']})")
        mech = mechanism.get(ps)
        if mech and mech.get("rows"):
            L.append("")
            L.append(f"**Gain-fault mechanism (evidence run, `mechanism.json`).** {_name(mech['policy'])} with only a loss of "
                     f"effectiveness on actuator {mech['joint']} from {fmt(mech['onset_s'])} s (no other fault), remaining "
                     "effectiveness g. With τ_c = g u the lumped disturbance contains (g − 1)Λu, and u contains −Λ⁻¹Δ̂ (59), "
                     "so the DO (34) obeys dΔ̂/dt ≈ −g K_o Δ̂ + …: its effective pole is g·λ(K_o). "
                     f"Figure: [figures/{ps}/fig_mechanism_gain_fault.png](figures/{ps}/fig_mechanism_gain_fault.png).")
            L.append("")
            L.append("| g | λmin(K_o) (1/s) | DO pole g·λmin(K_o) (1/s) | DO time constant (s) | joint-2 RMSE after onset (rad) | max abs error (rad) | diverged |")
            L.append("|---|---|---|---|---|---|---|")
            for r in mech["rows"]:
                after = r["rmse_after_onset"][1] if r["rmse_after_onset"] else None
                L.append(f"| {fmt(r['effectiveness'])} | {fmt(r['K_o_min'], 3)}{' (K_o / g)' if r.get('variant') else ''} | "
                         f"{fmt(r['do_pole_per_s'], 3)} | {fmt(r['do_time_constant_s'], 3)} | "
                         f"{fmt(after)} | {', '.join(fmt(x, 3) for x in r['max_abs_error'])} | {fmt(r['diverged'])}"
                         + (f" at {fmt(r['diverged_at_s'])} s" if r["diverged"] else "") + " |")
            plain = [r for r in mech["rows"] if not r.get("variant")]
            worst_ok = [r for r in plain if not r["diverged"]]
            if plain:
                rs = sorted(plain, key=lambda r: -r["effectiveness"])
                e_first = rs[0]["rmse_after_onset"][1] if rs[0]["rmse_after_onset"] else None
                e_last = rs[-1]["rmse_after_onset"][1] if rs[-1]["rmse_after_onset"] else None
                if e_first and e_last:
                    L.append("")
                    L.append(f"From g = {fmt(rs[0]['effectiveness'])} to g = {fmt(rs[-1]['effectiveness'])} the DO pole falls "
                             f"×{fmt(rs[0]['do_pole_per_s'] / rs[-1]['do_pole_per_s'], 3)} and the joint-2 RMSE after the onset rises "
                             f"×{fmt(e_last / e_first, 3)}; {len(plain) - len(worst_ok)} of {len(plain)} runs diverged.")
            for r in mech["rows"]:
                if r.get("variant"):
                    after = r["rmse_after_onset"][1] if r["rmse_after_onset"] else None
                    same_g = next((x for x in plain if x["effectiveness"] == r["effectiveness"]), None)
                    verdict = ("does not diverge" if not r["diverged"] else f"still diverges (at {fmt(r['diverged_at_s'])} s)")
                    if "stable" in r:
                        verdict += f"; stability test: {stability_text(r)}"
                    L.append(f"Counter-test: at g = {fmt(r['effectiveness'])} with K_o / g (effective pole "
                             f"{fmt(r['do_pole_per_s'], 3)} 1/s) the loop {verdict}, joint-2 RMSE after the onset {fmt(after)} rad"
                             + (f" against {fmt(same_g['rmse_after_onset'][1])} rad with K_o" if same_g and same_g["rmse_after_onset"] else "")
                             + (": in this run, restoring the effective observer pole removes the divergence (it "
                                  "does not by itself show that the slow pole is the whole mechanism)."
                                if not r["diverged"] and same_g and same_g["diverged"]
                                else ": restoring the observer pole alone does not prevent the divergence." if r["diverged"] else "."))
        loop = mechanism.get("loop")
        if loop and loop.get("params") == ps:
            from .mechanism import render_loop_mechanism

            L.append("")
            L.extend(render_loop_mechanism(loop))
        sweep = (mechanism.get("nftsmc_rho_hat0") or {}).get(ps)
        if sweep:
            L.append("")
            L.append(f"**NFTSMC and its unstated initial gain ρ̂(0) (evidence run, `mechanism.json`).** Mean RMSE over "
                     f"joints (rad) with every other parameter as in the `{ps}` set:")
            L.append("")
            L.append("| ρ̂(0) (rad/s²) | normal | fault | paper normal / fault |")
            L.append("|---|---|---|---|")
            tn, tf = paper_data["table_ii_normal_rmse"]["nftsmc"], paper_data["table_iii_fault_rmse"]["nftsmc"]
            for r in sweep["rows"]:
                L.append(f"| {fmt(r['rho_hat0'])} | {_mean_text(r['normal'])} | {_mean_text(r['fault'])} | "
                         f"{fmt(np.mean(tn))} / {fmt(np.mean(tf))} |")
            # a diverged run's RMSE covers only the steps before the divergence: not comparable
            vals = [r["fault"]["rmse_mean"] for r in sweep["rows"] if not r["fault"].get("diverged")]
            n_div = len(sweep["rows"]) - len(vals)
            L.append("")
            if len(vals) >= 2 and min(vals) > 0:
                L.append(f"Under the faults the mean RMSE spans ×{fmt(max(vals) / min(vals), 3)} over the ρ̂(0) values "
                         f"that did not diverge" + (f" ({n_div} diverged)." if n_div else "."))
            else:
                L.append(f"Under the faults {n_div} of {len(sweep['rows'])} ρ̂(0) values diverged.")
        L.append("")

    # Tables II-III: the paper's setting first (its claims are tested there), then each other mode
    for mode in ["generous"] + [m for m in modes if m != "generous"]:
        mode_rows = rows if mode == "generous" else [r for r in all_rows if _mode(r) == mode]
        limits = "" if mode == "generous" else f", actuator limits `{mode}`"
        for ps in params_sets:
            for scen, key, title in (("normal", "table_ii_normal_rmse", "Table II — normal operation"),
                                     ("fault", "table_iii_fault_rmse", "Table III — fault operation")):
                L.append(f"## {title}, params = `{ps}`{limits} (RMSE, rad; ratio = ours / paper)")
                L.append("")
                L += _table_rmse(mode_rows, scen, ps, paper_data[key], extra)
                L.append("")
    L.append("## Stability (the test of `benchmarks.metrics.stability`)")
    L.append("")
    L.append("A run is **stable** when it did not diverge, its error over the last 8 s (from 2 s after the last onset) "
             "stays below 1 rad and does not grow (max |e| of the second half ≤ 2× the first half's, or < 1 mrad), and "
             "no joint has a limit cycle: a sustained oscillation of amplitude ≥ 0.01 rad in both halves of that window, "
             "at a frequency away from the lines the reference (70) (0.1 Hz and its first 10 harmonics) and the load (69) "
             "force, carrying at least half of the error's power. The full definition and its blind spots are the docstring "
             "of `benchmarks.metrics.stability`. Torque above the rated torques is reported, not counted as instability.")
    L.append("")
    for mode in modes:
        for ps in params_sets:
            L.append(f"### params = `{ps}`, actuator limits `{mode}`")
            L.append("")
            L += _stability_table(all_rows, ps, mode, ORDER + extra)
            L.append("")
        if rl:
            L.append(f"### RL policies, actuator limits `{mode}`")
            L.append("")
            L.append("| policy | normal | fault | peak torque fault (N·m) | over rated | saturated share fault |")
            L.append("|---|---|---|---|---|---|")
            for p in rl:
                L += _stability_table(all_rows, p, mode, [p])[2:]
            L.append("")
    if rl:
        for scen, key, title in (("normal", "table_ii_normal_rmse", "normal"), ("fault", "table_iii_fault_rmse", "fault")):
            L.append(f"## RL policies, {title} operation (RMSE, rad)")
            L.append("")
            L.append("| policy | E1 | E2 | E3 | mean | diverged |")
            L.append("|---|---|---|---|---|---|")
            for p in rl:
                r = _row(rows, scen, p, p)
                if r is not None:
                    L.append(f"| {p} | " + " | ".join(fmt(x) for x in r["rmse"]) + f" | {fmt(r['rmse_mean'])} | {fmt(r['diverged'])} |")
            L.append("")
        training = meta.get("rl_training") or {}
        if training:
            L.append("### RL training cost (from each policy's `NAME.json`)")
            L.append("")
            L.append("| policy | algo | residual on | RL steps | env steps | control period (s) | wall (s) | RL steps/s | seed |")
            L.append("|---|---|---|---|---|---|---|---|---|")
            for p, t in training.items():
                L.append(f"| {p} | {t['algo']} | {t['base'] if t['residual'] else '—'} | {t['timesteps']} | {t['env_steps']} | "
                         f"{fmt(t['control_period'])} | {fmt(t['wall_time_s'], 4)} | {fmt(t['steps_per_s'], 3)} | {t['seed']} |")
            L.append("")
            L.append("Training curve (evaluation RMSE against timesteps): "
                     "[figures/rl_training_curves.png](figures/rl_training_curves.png).")
            L.append("")

    for ps in params_sets:
        for scen in ("normal", "fault"):
            L.append(f"## Details, {scen} operation, params = `{ps}` (per joint 1, 2, 3)")
            L.append("")
            L.append("Chattering = total variation of the commanded torque per second; recovery = time after the onset until "
                     "|e| stays within max(2 × the RMSE of the 5 s before the onset, 1 mrad) until the next onset or the end "
                     "(`not` = not recovered). In the normal scenario the windows are the same times, without faults.")
            L.append("")
            L += _table_details(rows, scen, ps, ORDER + extra + rl)
            L.append("")
        L.append(f"## Ablation ISMC → FISMC → FISMC-DO → AFISMC-DO, params = `{ps}` (Section IV)")
        L.append("")
        L.append("| controller | RMSE mean normal (rad) | RMSE mean fault (rad) | chattering mean normal (N·m/s) | chattering mean fault (N·m/s) | DO error RMS normal (rad/s²) |")
        L.append("|---|---|---|---|---|---|")
        for p in ABLATION:
            rn, rf = _row(rows, "normal", p, ps), _row(rows, "fault", p, ps)
            if rn is None or rf is None:
                continue
            de = ", ".join(fmt(x, 3) for x in rn["do_error_rms"]) if rn.get("do_error_rms") else "—"
            L.append(f"| {_name(p)} | {fmt(rn['rmse_mean'])}{' (diverged)' if rn['diverged'] else ''} | "
                     f"{fmt(rf['rmse_mean'])}{' (diverged)' if rf['diverged'] else ''} | "
                     f"{fmt(np.mean(rn['chattering']))} | {fmt(np.mean(rf['chattering']))} | {de} |")
        present = [p for p in ABLATION if _row(rows, "normal", p, ps)]
        if len(present) == len(ABLATION) and any(_row(rows, "normal", p, ps)["diverged"] for p in ABLATION):
            L.append("")
            L.append("Section IV's chattering claim is not evaluated: a normal-operation run diverged, so its "
                     "chattering covers only part of the run.")
        elif len(present) == len(ABLATION):
            ch = [np.mean(_row(rows, "normal", p, ps)["chattering"]) for p in ABLATION]
            mono = all(a >= b for a, b in zip(ch, ch[1:]))
            L.append("")
            L.append(f"Section IV's claim that each step reduces chattering (normal operation): "
                     f"{'holds' if mono else 'does not hold'} (" + " → ".join(fmt(x, 3) for x in ch) + " N·m/s). "
                     f"Figure: [figures/{ps}/fig_ablation.png](figures/{ps}/fig_ablation.png).")
        L.append("")

    fls = (meta.get("_sections") or {}).get("fls_share")
    if fls is not None:
        from .fls_share import render_fls_share

        L += list(render_fls_share(fls))
        L.append("")
    # -- issue 17: the optimal-control bound (benchmarks/bound.py), rows matched by env, limits, duration
    from ..bound import render_bound_section

    L += render_bound_section(all_rows)
    # -- issue 15: held-out validation of the tuned sets (the committed benchmarks/validation_summary.json)
    from ..validate import render_validation_section

    L += render_validation_section(all_rows)

    # -- Beyond the paper: measurement (benchmarks.paper.measurement; measurement.json) --
    if measurement:
        from .measurement import render_measurement

        fig = (meta.get("figures") or {}).get("measurement")
        L += render_measurement(measurement, figure=fig[0] if fig else None)
    # -- end of the measurement section --

    L.append("## Figures")
    L.append("")
    for ps, files in (meta.get("figures") or {}).items():
        L.append(f"* params = `{ps}`: " + ", ".join(f"[{Path(f).name}]({f})" for f in files))
    L.append("")
    L.append("Fig. 2 compares the DO output Δ̂ (`disturbance_estimate`) with the true lumped disturbance of (33), "
             "Δ = δ + Ξ − Ŵᵀψ(Z), where δ + Ξ = M⁻¹(q)(friction + load + fault torques received by the plant) (8), "
             "M the nominal mass matrix at the state the controller used and Ŵᵀψ the FLS output of the same step.")
    L.append("")
    L.append("## Parameter values used")
    L.append("")
    for ps in params_sets:
        L.append(f"### params = `{ps}`")
        L.append("")
        L.append("| controller | parameters |")
        L.append("|---|---|")
        seen = set()
        for r in rows:
            if r["params"] == ps and r["policy"] not in seen:
                seen.add(r["policy"])
                L.append(f"| {_name(r['policy'])} | `{json.dumps(r['parameters'], separators=(',', ':'))}` |")
        L.append("")
    L.append("Table I as printed (`benchmarks/paper_data.json`): `" + json.dumps(paper_data["table_i_parameters"], separators=(",", ":")) + "`")
    L.append("")
    for n in paper_data.get("table_notes", []) + paper_data.get("table_i_notes", []):
        L.append(f"* {n}")
    L.append("")
    L.append("## Versions")
    L.append("")
    for k, v in (meta.get("versions") or {}).items():
        L.append(f"* {k}: {v}")
    L.append("")
    return "\n".join(L)


def write_report(out_dir: str | Path) -> Path:
    """Read ``metrics.json``, ``run.json`` and ``mechanism.json`` of ``out_dir`` and write ``report.md``."""
    from ..io import atomic_write_text

    out = Path(out_dir)
    rows = json.loads((out / "metrics.json").read_text())
    meta = json.loads((out / "run.json").read_text()) if (out / "run.json").exists() else {}
    mech = json.loads((out / "mechanism.json").read_text()) if (out / "mechanism.json").exists() else {}
    meta = {**meta, "_sections": {name: json.loads((out / f"{name}.json").read_text())
                                  for name in ("fls_share",) if (out / f"{name}.json").exists()}}
    from .jobs import PAPER_DATA_PATH

    paper_data = json.loads(PAPER_DATA_PATH.read_text())
    meas_path = out / "measurement.json"  # the measurement section (benchmarks.paper.measurement), if run
    meas = json.loads(meas_path.read_text()) if meas_path.exists() else None
    path = out / "report.md"
    atomic_write_text(path, render_report(rows, meta, mech, paper_data, measurement=meas))
    return path
