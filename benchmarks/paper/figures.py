"""Figures of ``puma560 paper`` (the paper's Figs. 2-8, the ablation and the mechanism runs).

Every figure is drawn with matplotlib's Agg backend from the traces and rows of
:func:`benchmarks.paper.run_paper` and written atomically.  Units are on every axis.

=============================  ==========================================================
file                           content
=============================  ==========================================================
fig2_do_estimate.png           DO output Δ̂ vs the true lumped disturbance Δ of (33), AFISMC-DO
fig3_trajectories.png          q and q_d, normal operation, CTC / PID / NFTSMC / AFISMC-DO
fig4_errors_normal.png         |tracking error| per joint, normal operation (log axis)
fig5_errors_fault.png          |tracking error| per joint, fault operation, fault onsets marked (log axis)
fig6_nftsmc_gains.png          adaptive gains ρ̂ of NFTSMC (78)
fig7_afismc_gains.png          adaptive gains k_s of AFISMC-DO (49)
fig8_torques_fault.png         commanded torques, fault operation, with the env's actuator limits and
                               the PUMA's rated torques as lines
fig_rmse_bars.png              mean RMSE ours vs the paper's Tables II-III
fig_ablation.png               ISMC → FISMC → FISMC-DO → AFISMC-DO: RMSE and chattering
fig_mechanism_gain_fault.png   gain-fault sweep (only when that evidence run exists)
=============================  ==========================================================
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

__all__ = ["draw_all"]

COLORS = {"ctc": "tab:red", "pid": "tab:orange", "nftsmc": "tab:green", "afismc_do": "tab:blue",
          "ismc": "tab:purple", "fismc": "tab:brown", "fismc_do": "tab:pink", "pid_joint": "tab:gray"}
MAIN = ["ctc", "pid", "nftsmc", "afismc_do"]
ABLATION = ["ismc", "fismc", "fismc_do", "afismc_do"]
LABEL = {"ctc": "CTC", "pid": "PID", "nftsmc": "NFTSMC", "afismc_do": "AFISMC-DO", "ismc": "ISMC", "fismc": "FISMC",
         "fismc_do": "FISMC-DO", "pid_joint": "PID (joint)"}


#: colours of the RL rows, distinct from the controllers' (dashed lines in the error figures)
RL_COLORS = ("tab:purple", "tab:brown", "tab:pink", "tab:olive", "tab:cyan")


def _color(policy: str, rl_policies: list[str]) -> str | None:
    if policy in rl_policies:
        return RL_COLORS[rl_policies.index(policy) % len(RL_COLORS)]
    return COLORS.get(policy)


def _save(fig, path: Path) -> None:
    from ..io import atomic_savefig

    atomic_savefig(fig, path, dpi=110)


def _onsets(ax, onsets):
    for o in onsets:
        ax.axvline(o, color="k", lw=0.6, ls=":")


def _row(rows, scen, pol, params):
    for r in rows:
        if r["scenario"] == scen and r["policy"] == pol and r["params"] == params:
            return r
    return None


def draw_all(folder: str | Path, *, rows: list[dict], traces: dict, params: str, paper_data: dict,
             mechanism: dict | None = None, rl_policies: list[str] | None = None,
             actuator_limits: str = "generous") -> list[str]:
    """Draw every figure available for parameter set ``params`` into ``folder``.

    ``traces`` maps ``(scenario, policy, params)`` to a trace dict (``t, q, q_d, e, tau,
    signals, lumped, true_delta, action_limits``) of one actuator mode (``actuator_limits``, named
    in the titles).  Returns the paths relative to ``folder/../..`` (the
    output folder), e.g. ``figures/paper/fig4_errors_normal.png``.
    """
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    folder = Path(folder)
    rel = Path("figures") / folder.name
    written: list[str] = []
    t_end = max((float(x["t"][-1]) for x in traces.values() if x is not None and len(x["t"])), default=np.inf)
    onsets = [o for o in paper_data.get("fault_onsets_s", []) if o < t_end]  # those inside the runs
    rl_policies = list(rl_policies or [])
    limits_label = f"actuator limits {actuator_limits}"
    from puma560.envs.puma560_env import PUMA_TORQUE_LIMITS

    def tr(scen, pol):
        return traces.get((scen, pol, pol if pol in rl_policies else params))

    def out(name, fig):
        _save(fig, folder / name)
        written.append(str(rel / name))

    # Fig. 2: DO estimate
    pairs = [(s, tr(s, "afismc_do")) for s in ("normal", "fault")]
    pairs = [(s, x) for s, x in pairs if x is not None and "true_delta" in x]
    if pairs:
        fig, axes = plt.subplots(3, len(pairs), figsize=(6 * len(pairs), 7), sharex=True, squeeze=False)
        for c, (scen, x) in enumerate(pairs):
            for j in range(3):
                ax = axes[j, c]
                ax.plot(x["t"], x["true_delta"][:, j], color="k", lw=1.2, label="true Δ = δ + Ξ − Ŵᵀψ (33)")
                ax.plot(x["t"], x["signals"]["disturbance_estimate"][:, j], color="tab:blue", lw=0.8, ls="--", label="DO estimate Δ̂ (34)")
                ax.plot(x["t"], x["lumped"][:, j], color="tab:gray", lw=0.6, alpha=0.6, label="δ + Ξ = M⁻¹(friction + load + fault)")
                ax.set_ylabel(f"joint {j + 1} (rad/s²)")
                if scen == "fault":
                    _onsets(ax, onsets)
            axes[0, c].set_title(f"AFISMC-DO, {scen} operation")
            axes[-1, c].set_xlabel("t (s)")
        axes[0, 0].legend(fontsize=7, loc="upper right")
        fig.suptitle(f"Fig. 2 — disturbance observer vs true lumped disturbance (params = {params})")
        fig.tight_layout()
        out("fig2_do_estimate.png", fig)

    # Fig. 3: trajectories (normal)
    avail = [p for p in MAIN + rl_policies if tr("normal", p) is not None]
    if avail:
        fig, axes = plt.subplots(len(avail), 1, figsize=(8, 2.4 * len(avail)), sharex=True, squeeze=False)
        for i, p in enumerate(avail):
            x = tr("normal", p)
            ax = axes[i, 0]
            for j in range(x["q"].shape[1]):
                ax.plot(x["t"], x["q_d"][:, j], color="k", lw=1.0, ls="--", label="q_d" if j == 0 else None)
                ax.plot(x["t"], x["q"][:, j], lw=0.9, label=f"q{j + 1}")
            ax.set_title(f"({chr(97 + i)}) {LABEL.get(p, p)}", fontsize=9)
            ax.set_ylabel("q (rad)")
            ax.legend(fontsize=7, ncol=4, loc="lower left")
        axes[-1, 0].set_xlabel("t (s)")
        fig.suptitle(f"Fig. 3 — trajectories, normal operation (params = {params})")
        fig.tight_layout()
        out("fig3_trajectories.png", fig)

    # Figs. 4-5: errors.  |e| on a log axis (a symlog axis turns each sign change into a
    # square wave); the fault onsets are marked in both (the normal run has no fault there).
    for scen, name, num in (("normal", "fig4_errors_normal.png", 4), ("fault", "fig5_errors_fault.png", 5)):
        avail = [p for p in MAIN + rl_policies if tr(scen, p) is not None]
        if not avail:
            continue
        fig, axes = plt.subplots(3, 1, figsize=(9, 8), sharex=True)
        for p in avail:
            x = tr(scen, p)
            for j in range(3):
                axes[j].semilogy(x["t"], np.maximum(np.abs(x["e"][:, j]), 1e-9), lw=0.7, color=_color(p, rl_policies),
                                 label=LABEL.get(p, p), ls="--" if p in rl_policies else "-")
        for j in range(3):
            axes[j].set_ylabel(f"|e{j + 1}| (rad)")
            axes[j].grid(alpha=0.3, which="both")
            _onsets(axes[j], onsets)
        if scen == "fault":
            for o in onsets:
                axes[0].annotate(f"fault {o:g} s", (o, 1.0), xycoords=("data", "axes fraction"), fontsize=7,
                                 ha="left", va="bottom")
        axes[0].legend(fontsize=8, ncol=len(avail))
        axes[-1].set_xlabel("t (s)")
        fig.suptitle(f"Fig. {num} — tracking error |q − q_d|, {scen} operation (log axis; floor 1e-9 rad; "
                     f"params = {params}, {limits_label})", fontsize=10)
        fig.tight_layout()
        out(name, fig)

    # Figs. 6-7: adaptive gains
    for pol, key, name, num, sym in (("nftsmc", "rho_hat", "fig6_nftsmc_gains.png", 6, "ρ̂ (78)"),
                                     ("afismc_do", "k_s", "fig7_afismc_gains.png", 7, "k_s (49)")):
        xs = [(s, tr(s, pol)) for s in ("normal", "fault")]
        xs = [(s, x) for s, x in xs if x is not None and key in x["signals"]]
        if not xs:
            continue
        fig, axes = plt.subplots(3, 1, figsize=(8, 6.5), sharex=True)
        for scen, x in xs:
            for j in range(3):
                axes[j].plot(x["t"], x["signals"][key][:, j], lw=1.0 if scen == "fault" else 0.8,
                             ls="-" if scen == "fault" else "--", label=f"{scen} operation")
        for j in range(3):
            axes[j].set_ylabel(f"{sym}, joint {j + 1}")
            _onsets(axes[j], onsets)
            axes[j].grid(alpha=0.3)
        axes[0].legend(fontsize=8)
        axes[-1].set_xlabel("t (s)")
        fig.suptitle(f"Fig. {num} — adaptive gain {sym} of {LABEL[pol]} (params = {params})")
        fig.tight_layout()
        out(name, fig)

    # Fig. 8: torques (fault)
    avail = [p for p in MAIN + rl_policies if tr("fault", p) is not None]
    if avail:
        fig, axes = plt.subplots(len(avail), 1, figsize=(8, 2.4 * len(avail)), sharex=True, squeeze=False)
        for i, p in enumerate(avail):
            x = tr("fault", p)
            ax = axes[i, 0]
            for j in range(x["tau"].shape[1]):
                line = ax.plot(x["t"], x["tau"][:, j], lw=0.7, label=f"τ{j + 1}")[0]
                lim = x.get("action_limits")
                if lim is not None:  # the env's limit (clipping) of this joint
                    for sgn in (1, -1):
                        ax.axhline(sgn * float(lim[j]), color=line.get_color(), lw=0.8, ls="-", alpha=0.5)
                for sgn in (1, -1):  # the PUMA's rated torque of this joint
                    ax.axhline(sgn * float(PUMA_TORQUE_LIMITS[j]), color=line.get_color(), lw=0.7, ls=":", alpha=0.8)
            _onsets(ax, onsets)
            ax.set_title(f"({chr(97 + i)}) {LABEL.get(p, p)}", fontsize=9)
            ax.set_ylabel("τ (N·m)")
            ax.legend(fontsize=7, ncol=3, loc="upper left")
        axes[-1, 0].set_xlabel("t (s)")
        fig.suptitle(f"Fig. 8 — commanded torques, fault operation (params = {params}, {limits_label}); "
                     "\nsolid lines: the env's limits; dotted: the PUMA's rated torques", fontsize=9)
        fig.tight_layout()
        out("fig8_torques_fault.png", fig)

    # RMSE bars vs paper
    tables = {"normal": paper_data["table_ii_normal_rmse"], "fault": paper_data["table_iii_fault_rmse"]}
    if any(_row(rows, s, p, params) for s in tables for p in MAIN):
        fig, axes = plt.subplots(1, 2, figsize=(11, 4))
        for ax, (scen, table) in zip(axes, tables.items()):
            pols = [p for p in MAIN if _row(rows, scen, p, params)]
            xpos = np.arange(len(pols))
            ours = [_row(rows, scen, p, params)["rmse_mean"] for p in pols]
            paper = [np.mean(table[p]) for p in pols]
            ax.bar(xpos - 0.2, ours, 0.4, label="ours", color=[COLORS[p] for p in pols])
            ax.bar(xpos + 0.2, paper, 0.4, label="paper", color="lightgray", edgecolor="k")
            for k, p in enumerate(pols):
                if _row(rows, scen, p, params)["diverged"]:
                    ax.annotate("diverged", (xpos[k] - 0.2, ours[k]), fontsize=7, ha="center", va="bottom", color="red")
            ax.set_xticks(xpos, [LABEL[p] for p in pols])
            ax.set_yscale("log")
            ax.set_ylabel("mean RMSE over joints (rad)")
            ax.set_title(f"{scen} operation (Table {'II' if scen == 'normal' else 'III'})")
            ax.legend(fontsize=8)
        fig.suptitle(f"Mean RMSE, ours vs the paper (params = {params})")
        fig.tight_layout()
        out("fig_rmse_bars.png", fig)

    # Ablation
    pols = [p for p in ABLATION if _row(rows, "normal", p, params) and _row(rows, "fault", p, params)]
    if pols:
        fig, axes = plt.subplots(1, 2, figsize=(11, 4))
        xpos = np.arange(len(pols))
        for k, (scen, off) in enumerate((("normal", -0.2), ("fault", 0.2))):
            rs = [_row(rows, scen, p, params) for p in pols]
            axes[0].bar(xpos + off, [r["rmse_mean"] for r in rs], 0.4, label=f"{scen} operation", alpha=0.6 + 0.4 * k)
            axes[1].bar(xpos + off, [np.mean(r["chattering"]) for r in rs], 0.4, label=f"{scen} operation", alpha=0.6 + 0.4 * k)
        for ax, lab in zip(axes, ("mean RMSE over joints (rad)", "mean chattering, TV(τ) per second (N·m/s)")):
            ax.set_xticks(xpos, [LABEL[p] for p in pols])
            ax.set_yscale("log")
            ax.set_ylabel(lab)
            ax.legend(fontsize=8)
        fig.suptitle(f"Ablation ISMC → FISMC → FISMC-DO → AFISMC-DO, Section IV (params = {params})")
        fig.tight_layout()
        out("fig_ablation.png", fig)

    # Mechanism
    if mechanism and mechanism.get("rows"):
        rs = sorted([r for r in mechanism["rows"] if not r.get("variant")], key=lambda r: r["effectiveness"])
        g = [r["effectiveness"] for r in rs]
        e2 = [r["rmse_after_onset"][1] if r["rmse_after_onset"] else np.nan for r in rs]
        fig, ax = plt.subplots(figsize=(7, 4))
        ax.semilogy(g, e2, "o-", color="tab:blue", label="joint-2 RMSE after onset")
        for gi, ei, r in zip(g, e2, rs):
            if r["diverged"]:
                ax.annotate("diverged", (gi, ei), fontsize=7, color="red")
        ax.set_xlabel("remaining effectiveness g of actuator 2")
        ax.set_ylabel("RMSE after onset (rad)")
        ax2 = ax.twinx()
        ax2.plot(g, [r["do_pole_per_s"] for r in rs], "s--", color="tab:red", label="DO pole g·λmin(K_o)")
        ax2.set_ylabel("effective DO pole (1/s)")
        ax.set_title(f"Gain fault on actuator 2 from {mechanism['onset_s']:g} s, {LABEL.get(mechanism['policy'])} (params = {params})", fontsize=9)
        h1, l1 = ax.get_legend_handles_labels()
        h2, l2 = ax2.get_legend_handles_labels()
        for r in mechanism["rows"]:
            if r.get("variant") and r["rmse_after_onset"]:
                h1.append(ax.semilogy([r["effectiveness"]], [r["rmse_after_onset"][1]], "*", ms=12, color="tab:green")[0])
                l1.append(f"g = {r['effectiveness']:g} with {r['variant']} (pole {r['do_pole_per_s']:.3g} 1/s)"
                          + (" — diverged" if r["diverged"] else ""))
        ax.legend(h1 + h2, l1 + l2, fontsize=8, loc="center left")
        fig.tight_layout()
        out("fig_mechanism_gain_fault.png", fig)
    return written
