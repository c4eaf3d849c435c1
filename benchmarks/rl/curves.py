"""The training-curve figure: evaluation RMSE on the paper scenarios against training timesteps.

The points are the ``training_curve`` of each policy's NAME.json (written by the
evaluation callback of :mod:`benchmarks.rl.train`); the base controllers' RMSE,
measured by the same loop at the end of training (``evaluation.baselines``), are
drawn as horizontal reference lines.
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from pathlib import Path
from typing import Any

__all__ = ["curve_table", "plot_training_curves"]


def curve_table(meta: dict[str, Any]) -> dict[str, tuple[list[int], list[float | None]]]:
    """``{env_id: (timesteps, mean RMSE)}`` from one policy's metadata."""
    out: dict[str, tuple[list[int], list[float | None]]] = {}
    for point in meta["training_curve"]:
        for env_id, value in point["mean_rmse"].items():
            steps, values = out.setdefault(env_id, ([], []))
            steps.append(int(point["timesteps"]))
            values.append(value)
    return out


def plot_training_curves(policy_jsons: Sequence[str | Path], out: str | Path) -> Path:
    """One panel per paper scenario, one line per policy; log-scale RMSE.  Returns ``out``."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from puma560.benchmarks.io import atomic_savefig

    metas = [json.loads(Path(p).read_text()) for p in policy_jsons]
    if not metas:
        raise ValueError("policy_jsons must name at least one NAME.json")
    env_ids = sorted({e for m in metas for e in curve_table(m)})
    fig, axes = plt.subplots(1, len(env_ids), figsize=(5.5 * len(env_ids), 3.8), squeeze=False)
    for ax, env_id in zip(axes[0], env_ids):
        drawn = set()
        for m in metas:
            steps, values = curve_table(m).get(env_id, ([], []))
            ax.plot(steps, [float("nan") if v is None else v for v in values], marker="o",
                    label=f"{m['name']} ({m['algo']}{', residual on ' + m['base'] if m['residual'] else ''})")
            for base, res in m["evaluation"].get("baselines", {}).items():
                if base in drawn or env_id not in res:
                    continue
                drawn.add(base)
                ax.axhline(res[env_id]["mean_rmse"], ls="--", lw=1, color="k" if base == "pid" else "0.5",
                           label=f"{base} (same loop)")
        ax.set_yscale("log")
        ax.set_xlabel("training timesteps (RL steps)")
        ax.set_ylabel("mean RMSE over joints, rad")
        ax.set_title(f"{env_id}, 40 s paper scenario")
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=7)
    fig.tight_layout()
    return atomic_savefig(fig, out)
