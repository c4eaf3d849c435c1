"""Beyond the paper: encoder measurement, sensor faults and velocity-free control.

The paper's laws use the exact ``q`` and ``qd`` (Remark 5 calls this a limitation and
points to Levant's differentiator [63]).  This section re-runs the fault scenario (71)
with the PUMA 560's encoders as the only sensor (:mod:`envs.measurement`, spec ``{}``:
quantised positions, no velocity reading) and each law fed by

* ``tachometer``: a velocity reading, true qd + Gaussian noise (0.01 rad/s std), the law
  using it as if exact (``velocity="measured"``, measurement ``{"velocity": "tachometer"}``);
* ``levant``: Levant's 2nd-order robust exact differentiator of the encoder reading;
* ``difference``: backward difference + 50 Hz first-order low-pass;

(:mod:`controllers.differentiators`, default options), against the full-state run, for
both parameter sets.  Then a few sensor faults (on the encoder of joint 2, from 10 s) on
the normal scenario with the encoder model and Levant's differentiator.

Criteria (computed, not judged)
-------------------------------
``survives``  the run did not diverge and its worst-joint RMSE is at most
              :data:`SURVIVAL_FACTOR` (3) times that of the same law with full state;
              undefined (None) where the full-state run itself diverged.
headline      AFISMC-DO's worst-joint RMSE under (71) with encoder-only measurement
              (Levant and difference) against full state; the aim is ``survives``.

``run_measurement(...) -> dict`` (JSON-able, ``measurement.json`` of ``puma560 paper``),
``render_measurement(data) -> list[str]`` (the report section) and
``draw_measurement_figure(data, path)`` (the velocity estimate against the truth).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["VELOCITY_CONFIGS", "SENSOR_FAULTS", "SURVIVAL_FACTOR", "run_measurement", "render_measurement",
           "draw_measurement_figure", "run_measurement_job"]

#: config name -> (measurement spec or None, controller velocity source)
VELOCITY_CONFIGS: dict[str, tuple[dict[str, Any] | None, str]] = {
    "full_state": (None, "measured"),
    "tachometer": ({"velocity": "tachometer"}, "measured"),
    "levant": ({}, "levant"),
    "difference": ({}, "difference"),
}
#: The sensor-fault runs: name -> fault spec (joint 2's encoder, from 10 s).
SENSOR_FAULTS: dict[str, dict[str, Any]] = {
    "bias 0.01 rad": {"type": "sensor_bias", "joint": 2, "value": 0.01, "onset": 10.0, "rate": None, "end": None},
    "drift 2 mrad/s": {"type": "sensor_drift", "joint": 2, "slope": 0.002, "onset": 10.0, "rate": 1.0, "end": None},
    "freeze 10-12 s": {"type": "sensor_freeze", "joint": 2, "onset": 10.0, "end": 12.0},
    "dropout 20 % of 1 s, 10-20 s": {"type": "sensor_dropout", "joint": 2, "period": 1.0, "duty": 0.2,
                                      "onset": 10.0, "end": 20.0},
}
SENSOR_FAULT_POLICIES = ("ctc", "pid", "nftsmc", "afismc_do")
SURVIVAL_FACTOR = 3.0
#: The figure's window (s) around the gain faults of (71) at 30 s, and its policy.
TRACE_WINDOW_S = (29.8, 30.6)
TRACE_POLICY = "afismc_do"


def run_measurement_job(job: dict[str, Any]) -> dict[str, Any]:
    """One episode: ``{"env_id", "env_kwargs", "policy", "params", "velocity", "seed", "duration",
    "trace", ...}`` -> the row (metrics + the job's labels) and, with ``trace``, the window of
    true and estimated velocity."""
    from ..executor import RunSpec, run_one
    from ..metrics import episode_metrics, velocity_rmse

    result = run_one(RunSpec(env_id=job["env_id"], env_kwargs=job["env_kwargs"], policy=job["policy"],
                             params=job["params"], policy_kwargs={"velocity": job["velocity"]}, seed=job["seed"],
                             duration=job["duration"]))
    m = episode_metrics(result)
    v = velocity_rmse(result)
    row = {key: job[key] for key in ("config", "scenario", "env_id", "env_kwargs", "policy", "params", "velocity",
                                     "seed")}
    row.update({"rmse": m["rmse"], "rmse_max": m["rmse_max"], "rmse_mean": m["rmse_mean"],
                "diverged": m["diverged"], "diverged_at_s": m["diverged_at_s"], "steps": m["steps"],
                "velocity_rmse": None if v is None else v.tolist(), "wall_s": m["wall_s"]})
    trace = None
    if job.get("trace") and result.qd_estimate is not None:
        t0, t1 = TRACE_WINDOW_S
        t_start = result.t - result.control_dt  # qd_estimate[k] is at the start of interval k
        sel = (t_start >= t0) & (t_start < t1)
        trace = {"t": t_start[sel].tolist(), "qd_true": result.qd_start[sel].tolist(),
                 "qd_estimate": result.qd_estimate[sel].tolist()}
    return {"row": row, "trace": trace}


def _run(jobs: list[dict[str, Any]], workers: int) -> list[dict[str, Any]]:
    from ..executor import Executor

    return Executor(workers if len(jobs) > 1 else 1).map(run_measurement_job, jobs)


def _worst(row: dict[str, Any] | None) -> float | None:
    return None if row is None else row["rmse_max"]


def survives(row: dict[str, Any], full: dict[str, Any] | None) -> bool | None:
    """See the module docstring: not diverged and worst-joint RMSE <= 3x full state's."""
    if full is None or full["diverged"]:
        return None
    return (not row["diverged"]) and row["rmse_max"] <= SURVIVAL_FACTOR * full["rmse_max"]


def run_measurement(*, duration: float = 40.0, seed: int = 0, workers: int = 1, progress: bool = False,
                    policies: list[str] | None = None, params_sets: tuple[str, ...] | list[str] = ("paper", "tuned"),
                    base_rows: list[dict[str, Any]] | None = None) -> dict[str, Any]:
    """Run the section's episodes (see the module docstring) and return a JSON-able dict.

    Parameters
    ----------
    duration, seed : the episodes' length (s) and reset seed.
    workers : parallel processes.
    progress : unused (kept for the shared section interface).
    policies : controllers (default: those of ``puma560 paper``).
    params_sets : parameter sets (``"tuned"`` is skipped while ``controllers/tuned_params.json`` is missing).
    base_rows : optional rows of ``puma560 paper`` (``metrics.json``); the full-state (71) runs are
        taken from them where present instead of being run again.

    Returns
    -------
    dict
        ``{"rows": [...], "sensor_rows": [...], "traces": {config: {...}}, "survival": {...},
        "headline": {...}, "settings": {...}}``.
    """
    from puma560 import controllers

    from .jobs import CONTROLLERS, SCENARIOS

    policies = list(policies or CONTROLLERS)
    sets = [ps for ps in params_sets if ps != "tuned" or controllers.TUNED_PARAMS_PATH.exists()]
    import json

    tuned_names = set(json.loads(controllers.TUNED_PARAMS_PATH.read_text())) if "tuned" in sets else set()

    def has_set(pol: str, ps: str) -> bool:  # a tuned entry may be missing for some controllers
        return ps != "tuned" or pol in tuned_names
    base = {(r["policy"], r["params"]): r for r in (base_rows or []) if r.get("scenario") == "fault"}
    jobs, reused = [], []
    for ps in sets:
        for pol in (p for p in policies if has_set(p, ps)):
            for config, (meas, velocity) in VELOCITY_CONFIGS.items():
                kwargs = {} if meas is None else {"measurement": meas}
                job = {"config": config, "scenario": "fault", "env_id": SCENARIOS["fault"], "env_kwargs": kwargs,
                       "policy": pol, "params": ps, "velocity": velocity, "seed": seed, "duration": duration,
                       "trace": pol == TRACE_POLICY and ps == sets[-1] and config != "full_state"}
                b = base.get((pol, ps))
                if config == "full_state" and b is not None and b.get("duration_s") == duration:
                    reused.append({**{k: job[k] for k in ("config", "scenario", "env_id", "env_kwargs", "policy",
                                                          "params", "velocity", "seed")},
                                   **{k: b[k] for k in ("rmse", "rmse_max", "rmse_mean", "diverged", "diverged_at_s",
                                                        "steps", "wall_s")}, "velocity_rmse": None})
                else:
                    jobs.append(job)
    sensor_policies = [p for p in SENSOR_FAULT_POLICIES if p in policies]
    for name, fault in SENSOR_FAULTS.items():
        for pol in sensor_policies:
            jobs.append({"config": name, "scenario": "normal", "env_id": SCENARIOS["normal"],
                         "env_kwargs": {"measurement": {}, "faults": [fault]}, "policy": pol, "params": sets[0],
                         "velocity": "levant", "seed": seed, "duration": duration, "trace": False})
    for pol in sensor_policies:  # the same without a sensor fault: the reference of the sensor rows
        jobs.append({"config": "no sensor fault", "scenario": "normal", "env_id": SCENARIOS["normal"],
                     "env_kwargs": {"measurement": {}}, "policy": pol, "params": sets[0], "velocity": "levant",
                     "seed": seed, "duration": duration, "trace": False})
    results = _run(jobs, workers)
    rows = reused + [r["row"] for r in results if r["row"]["scenario"] == "fault"]
    order = {(ps, p, c): i for i, (ps, p, c) in enumerate((ps, p, c) for ps in sets for p in policies
                                                         for c in VELOCITY_CONFIGS)}
    rows.sort(key=lambda r: order[(r["params"], r["policy"], r["config"])])
    sensor_rows = [r["row"] for r in results if r["row"]["scenario"] == "normal"]
    traces = {r["row"]["config"]: r["trace"] for r in results if r["trace"]}

    def find(ps, pol, config):
        return next((r for r in rows if (r["params"], r["policy"], r["config"]) == (ps, pol, config)), None)

    survival: dict[str, dict[str, dict[str, Any]]] = {}
    for ps in sets:
        survival[ps] = {}
        for pol in (p for p in policies if has_set(p, ps)):
            full = find(ps, pol, "full_state")
            survival[ps][pol] = {c: survives(find(ps, pol, c), full) for c in VELOCITY_CONFIGS if c != "full_state"}
    headline = {}
    if "afismc_do" in policies:
        for ps in (ps for ps in sets if has_set("afismc_do", ps)):
            full = find(ps, "afismc_do", "full_state")
            entry = {"full_state_rmse_max": _worst(full), "full_state_diverged": full["diverged"]}
            for c in ("levant", "difference", "tachometer"):
                r = find(ps, "afismc_do", c)
                entry[c] = {"rmse_max": r["rmse_max"], "diverged": r["diverged"], "diverged_at_s": r["diverged_at_s"],
                            "ratio": (r["rmse_max"] / full["rmse_max"]) if full["rmse_max"] else None,
                            "survives": survives(r, full)}
            headline[ps] = entry
    from puma560.envs.measurement import PUMA_ENCODER_RESOLUTION

    from puma560.controllers.differentiators import DEFAULT_VELOCITY_OPTIONS
    settings = {"duration_s": float(duration), "seed": seed, "params_sets": sets, "policies": policies,
                "configs": {k: {"measurement": m, "velocity": v} for k, (m, v) in VELOCITY_CONFIGS.items()},
                "velocity_options": DEFAULT_VELOCITY_OPTIONS, "encoder_resolution_rad": PUMA_ENCODER_RESOLUTION[:3].tolist(),
                "sensor_faults": SENSOR_FAULTS, "survival_factor": SURVIVAL_FACTOR, "trace_window_s": list(TRACE_WINDOW_S),
                "trace_params": sets[-1]}
    return {"rows": rows, "sensor_rows": sensor_rows, "traces": traces, "survival": survival, "headline": headline,
            "settings": settings}


def draw_measurement_figure(data: dict[str, Any], path: str | Path) -> Path | None:
    """Velocity estimates against the true velocity (AFISMC-DO, (71), around the 30 s faults)."""
    traces = {k: v for k, v in (data.get("traces") or {}).items() if v and v["t"]}
    if not traces:
        return None
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from ..io import atomic_savefig

    first = next(iter(traces.values()))
    n = len(first["qd_true"][0])
    fig, axes = plt.subplots(n, 1, figsize=(8, 2.3 * n), sharex=True)
    styles = {"tachometer": ("tab:gray", 0.6), "difference": ("tab:orange", 0.9), "levant": ("tab:blue", 1.0)}
    for j, ax in enumerate(np.atleast_1d(axes)):
        for name in ("tachometer", "difference", "levant"):
            tr = traces.get(name)
            if tr:
                color, lw = styles[name]
                ax.plot(tr["t"], np.array(tr["qd_estimate"])[:, j], color=color, lw=lw, label=f"estimate: {name}")
        tr = traces.get("levant") or first
        ax.plot(tr["t"], np.array(tr["qd_true"])[:, j], color="k", lw=1.2, ls="--", label="true qd (each run's)")
        ax.set_ylabel(f"qd{j + 1} (rad/s)")
        ax.grid(alpha=0.3)
    np.atleast_1d(axes)[0].legend(fontsize=7, ncol=2, loc="best")
    np.atleast_1d(axes)[-1].set_xlabel("t (s)")
    ps = (data.get("settings") or {}).get("trace_params", "")
    fig.suptitle(f"AFISMC-DO ({ps}) under (71), PUMA encoders: velocity used by the law vs truth", fontsize=9)
    fig.tight_layout()
    return atomic_savefig(fig, path)


def _f(x: Any, spec: str = ".4g") -> str:
    if x is None:
        return "-"
    if isinstance(x, float) and not np.isfinite(x):
        return "-"
    return format(x, spec)


def render_measurement(data: dict[str, Any], *, figure: str | None = None) -> list[str]:
    """Markdown lines of the section "Beyond the paper: measurement" (``figure``: the
    figure's path relative to the report, if drawn)."""
    if not data or not data.get("rows"):
        return []
    st = data["settings"]
    L = ["## Beyond the paper: measurement", ""]
    res = ", ".join(f"{x:.3g}" for x in st["encoder_resolution_rad"])
    L.append(f"The paper assumes the exact q and q̇ (Remark 5). Here the fault scenario (71) runs with the PUMA 560's "
             f"encoders as the only position sensor (`envs.measurement`, spec `{{}}`: quanta {res} rad, no velocity "
             "reading), each law fed by a noisy tachometer (0.01 rad/s), Levant's 2nd-order differentiator "
             f"`{st['velocity_options']['levant']}` or a backward difference + low-pass `{st['velocity_options']['difference']}` "
             f"of the encoder reading ({st['duration_s']:g} s, seed {st['seed']}, `measurement.json`). "
             f"A law **survives** a velocity source when the run does not diverge and its worst-joint RMSE stays within "
             f"{st['survival_factor']:g}x of its full-state worst-joint RMSE (undefined where the full-state run diverges).")
    L.append("")
    head = data.get("headline") or {}
    for ps, h in head.items():
        full = h["full_state_rmse_max"]
        parts = []
        for c in ("levant", "difference", "tachometer"):
            e = h[c]
            verdict = {True: "survives", False: "does not survive", None: "undefined"}[e["survives"]]
            div = f", diverged at {_f(e['diverged_at_s'], '.2f')} s" if e["diverged"] else ""
            parts.append(f"{c} {_f(e['rmse_max'])} rad (x{_f(e['ratio'], '.2f')}{div}: {verdict})")
        fs = f"{_f(full)} rad" + (" (the full-state run itself diverged)" if h["full_state_diverged"] else "")
        L.append(f"**Headline ({ps} parameters).** AFISMC-DO's worst-joint RMSE under (71): full state {fs}; "
                 f"encoder-only with " + "; ".join(parts) + ".")
        L.append("")
    L += ["| params | controller | full state | tachometer | levant | difference | q̇ estimate RMSE, levant / difference (rad/s, worst joint) |",
          "|---|---|---|---|---|---|---|"]
    rows = data["rows"]
    for ps in st["params_sets"]:
        for pol in data["survival"][ps]:
            cells = []
            vel = []
            for c in VELOCITY_CONFIGS:
                r = next((x for x in rows if (x["params"], x["policy"], x["config"]) == (ps, pol, c)), None)
                if r is None:
                    cells.append("-")
                    continue
                mark = f" (div. {_f(r['diverged_at_s'], '.1f')} s)" if r["diverged"] else ""
                sv = data["survival"][ps][pol].get(c) if c != "full_state" else None
                tag = {True: " ✓", False: " ✗", None: ""}[sv]
                cells.append(f"{_f(r['rmse_max'])}{mark}{tag}")
                if c in ("levant", "difference"):
                    vel.append(_f(max(r["velocity_rmse"]) if r["velocity_rmse"] else None, ".3g"))
            L.append(f"| {ps} | {pol} | " + " | ".join(cells) + f" | {' / '.join(vel)} |")
    L += ["", "Worst-joint RMSE in rad; ✓ survives, ✗ does not (criterion above).", ""]
    quantum = max(st["encoder_resolution_rad"])
    fine = sorted({f"{r['policy']} ({r['params']})" for r in rows if r["config"] == "full_state" and not r["diverged"]
                   and r["rmse_max"] < quantum})
    if fine:
        L += [f"Why some fail: with full state, {', '.join(fine)} track(s) to a worst-joint RMSE below the coarsest "
              f"encoder quantum ({quantum:.3g} rad). No law fed by the encoder can resolve the position better than "
              "about half a quantum, so the 3x criterion cannot be met there however good the velocity estimate is; "
              "compare the tachometer column, whose only change from full state is the quantised, noisy reading.", ""]
    for ps in st["params_sets"]:
        sv = data["survival"][ps]
        ok = {c: [p for p in sv if sv[p].get(c)] for c in ("levant", "difference")}
        undefined = [p for p in sv if sv[p].get("levant") is None]
        both = [p for p in sv if sv[p].get("levant") and sv[p].get("difference")]
        none = [p for p in sv if sv[p].get("levant") is False and sv[p].get("difference") is False]
        L.append(f"**Which laws survive without measured velocity ({ps}).** With Levant's differentiator: "
                 f"{', '.join(ok['levant']) or 'none'}; with the difference: {', '.join(ok['difference']) or 'none'}; "
                 f"with both: {', '.join(both) or 'none'}; with neither: {', '.join(none) or 'none'}"
                 + (f"; undefined (full state diverged): {', '.join(undefined)}" if undefined else "") + ".")
        L.append("")
    if figure:
        L += [f"![velocity estimate vs truth]({figure})", ""]
    srows = data.get("sensor_rows") or []
    if srows:
        L += [f"**Sensor faults** (normal scenario (68)-(69), encoder model, Levant's differentiator, "
              f"{st['params_sets'][0]} parameters; each fault on joint 2's encoder, specs in `measurement.json`). "
              "Worst-joint RMSE of the *true* error, rad:", ""]
        names = ["no sensor fault"] + list(SENSOR_FAULTS)
        pols = list(dict.fromkeys(r["policy"] for r in srows))
        L += ["| sensor fault | " + " | ".join(pols) + " |", "|---|" + "---|" * len(pols)]
        for name in names:
            cells = []
            for p in pols:
                r = next((x for x in srows if x["config"] == name and x["policy"] == p), None)
                cells.append("-" if r is None else _f(r["rmse_max"]) + (f" (div. {_f(r['diverged_at_s'], '.1f')} s)"
                                                                       if r["diverged"] else ""))
            L.append(f"| {name} | " + " | ".join(cells) + " |")
        L += ["", "A bias or drift of the reading is tracked as if it were the joint's position: the true error "
              "follows the sensor error (no law here can tell them apart without a second sensor).", ""]
    return L
