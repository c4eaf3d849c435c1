"""puma560.benchmarks.paper.fls_share: the runner on a short episode, the renderer's computed wording on synthetic numbers."""

import json

import numpy as np
import pytest

from puma560.benchmarks.paper.fls_share import ABLATION, READINGS, TERMS, render_fls_share, run_fls_share


def row(scenario, policy, reading, rmse_mean, *, fls_share=0.0, diverged=False):
    """A synthetic row: u_rms = 10 N m on each joint, u_fls = fls_share x 10."""
    terms = {"u_nominal": [9.0] * 3, "u_switching": [1.0] * 3}
    if policy != "ismc":
        terms["u_fls"] = [10.0 * fls_share] * 3
    if policy in ("fismc_do", "afismc_do"):
        terms["u_do"] = [2.0] * 3
    return {"scenario": scenario, "env_id": "x", "policy": policy, "fls_input_scaling": None if policy == "ismc" else reading,
            "rmse": [rmse_mean] * 3, "rmse_mean": rmse_mean, "diverged": diverged, "diverged_at_s": 3.5 if diverged else None,
            "steps": 10, "terms_rms": terms, "u_rms": [10.0] * 3, "fls_output_rms": None if policy == "ismc" else [0.1] * 3,
            "e2_rms": [0.01] * 3, "fls_leakage_bound_rms": None if policy == "ismc" else [0.005] * 3,
            "switch_gain": [10.1] * 3 if policy == "ismc" else ([8.1] * 3 if policy == "fismc" else None)}


def synthetic(changes, shares=(0.0, 0.0), scenario="fault"):
    """RMSE 1.0 under 'paper' and 1 + change under 'normalised' for FISMC, FISMC-DO, AFISMC-DO."""
    rows = [row(scenario, "ismc", None, 1.0)]
    for p, c in zip(ABLATION[1:], changes):
        rows.append(row(scenario, p, "paper", 1.0, fls_share=shares[0]))
        rows.append(row(scenario, p, "normalised", 1.0 + c, fls_share=shares[1]))
    return {"meta": {"duration": 40.0, "seed": 0}, "rows": rows}


def text(data):
    return "\n".join(render_fls_share(data))


def test_render_remark_7_verdicts_follow_the_numbers():
    consistent = text(synthetic((0.20, 0.02, -0.03), shares=(0.0, 0.3)))
    assert "is consistent with these runs" in consistent
    assert "FISMC +20.0 %, FISMC-DO +2.0 %, AFISMC-DO -3.0 %" in consistent
    assert "under the `normalised` reading the FLS term reaches 30 % of the RMS command" in consistent
    assert "under the `paper` reading the FLS is inert in every controller" in consistent
    not_supported = text(synthetic((0.20, 0.15, 0.30), shares=(0.0, 0.3)))
    assert "is not supported by these runs" in not_supported
    untested = text(synthetic((0.01, 0.0, 0.0)))
    assert "is not tested by these runs" in untested
    assert "inert in every controller" in untested


def test_render_tables_and_switching_gain_note():
    data = synthetic((0.0, 0.0, 0.0))
    data["rows"][1]["rmse_mean"] = 0.8  # FISMC better than ISMC with an inert FLS
    data["rows"][-1]["diverged"] = True
    data["rows"][-1]["diverged_at_s"] = 34.5
    lines = render_fls_share(data)
    t = "\n".join(lines)
    assert lines[0].startswith("## What the FLS contributes")
    assert sum(1 for ln in lines if ln.startswith("| fault | ISMC |")) == 1  # no FLS: one row
    assert "| fault | AFISMC-DO | normalised |" in t and "yes, at 34.5 s" in t
    assert "ISMC → FISMC changes the mean RMSE by -20.0 % under `paper` (better), which the inert FLS cannot explain" in t
    assert "ISMC ρ + ν = 10.1, FISMC ϑ + ν = 8.1" in t
    # AFISMC-DO's terms table: one line per reading
    assert sum(1 for ln in lines if ln.startswith("| fault | paper | 9 / 9 / 9 | 0 / 0 / 0 | 2 / 2 / 2 | 1 / 1 / 1 |")) == 1
    assert "cannot be judged here" in t  # the diverged normalised AFISMC-DO run


def test_render_empty():
    assert "No runs." in render_fls_share({"meta": {}, "rows": []})


def test_run_fls_share_short():
    data = run_fls_share(duration=0.05, seed=0)
    json.dumps(data)  # JSON-able
    rows = data["rows"]
    assert len(rows) == 2 * (1 + 2 * (len(ABLATION) - 1))
    for r in rows:
        assert r["steps"] == 50 and not r["diverged"]
        assert np.all(np.isfinite(r["rmse"]))
        if r["policy"] == "afismc_do":
            assert set(r["terms_rms"]) == set(TERMS)
            assert r["fls_input_scaling"] in READINGS
        if r["policy"] == "ismc":
            assert set(r["terms_rms"]) == {"u_nominal", "u_switching"} and r["fls_input_scaling"] is None
        # RMS of the sum of the terms, which is u: below the sum of the terms' RMS (triangle inequality)
        total = np.sum([r["terms_rms"][k] for k in r["terms_rms"]], axis=0)
        assert np.all(np.asarray(r["u_rms"]) <= total + 1e-9)
    assert render_fls_share(data)[0].startswith("## What the FLS contributes")


def test_run_fls_share_bad_input():
    with pytest.raises(ValueError, match="duration"):
        run_fls_share(duration=0)
    with pytest.raises(ValueError, match="workers"):
        run_fls_share(duration=1.0, workers=0)
