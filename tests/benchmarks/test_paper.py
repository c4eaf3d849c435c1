"""puma560 paper end to end (2 s), the report's link to metrics.json, and atomic outputs."""

import csv
import json
import re

import numpy as np
import pytest

from puma560.benchmarks import paper
from puma560.benchmarks.paper import report
from puma560.benchmarks.cli import main as cli_main

POLICIES = ["ctc", "pid", "nftsmc", "afismc_do", "ismc", "fismc", "fismc_do"]
ROW_KEYS = {"scenario", "env_id", "policy", "params", "seed", "duration_s", "rmse", "rmse_mean", "max_abs_error",
            "rms_torque", "chattering", "faults", "diverged", "diverged_at_s", "steps", "wall_s", "parameters",
            "actuator_limits", *paper.STABILITY_FIELDS}


@pytest.fixture(scope="module")
def paper_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("paper")
    res = paper.run_paper(out, duration=2.0, policies=POLICIES, seed=0, workers=2, progress=False,
                          measurement=False)  # the measurement section: tests/benchmarks/test_measurement.py
    return out, res


def test_files_and_schema(paper_run):
    out, res = paper_run
    for name in ("metrics.json", "metrics.csv", "report.md", "run.json", "mechanism.json"):
        assert (out / name).is_file(), name
    rows = json.loads((out / "metrics.json").read_text())
    sets = res["meta"]["params_sets_run"]
    assert "paper" in sets
    assert len(rows) == len(POLICIES) * 2 * len(sets) * 2
    assert {(r["actuator_limits"], r["scenario"], r["policy"], r["params"]) for r in rows} == {
        (m, s, p, ps) for m in ("generous", "puma") for s in ("normal", "fault") for p in POLICIES for ps in sets}
    for r in rows:
        assert ROW_KEYS <= set(r)
        assert r["scenario"] in ("normal", "fault") and r["env_id"] == paper.SCENARIOS[r["scenario"]]
        for key in ("rmse", "max_abs_error", "rms_torque", "chattering"):
            assert len(r[key]) == 3 and all(isinstance(x, float) and np.isfinite(x) for x in r[key])
        assert r["steps"] == 2000 and r["duration_s"] == 2.0 and isinstance(r["diverged"], bool)
        assert r["rmse_mean"] == pytest.approx(np.mean(r["rmse"]))
        # 2-s runs: the stability window (>= 2 s) is the whole run
        assert isinstance(r["stable"], bool) and isinstance(r["over_rating"], bool)
        limit = {"generous": 10.0, "puma": 1.0}[r["actuator_limits"]] * 186.4
        assert max(r["peak_torque"]) <= limit * 10 and r["peak_torque"][1] <= limit + 1e-9  # the env clips
        assert set(r["rmse_windows"]) == {"pre_onset", "between_onsets", "post_onset", "last_5s"}
    afismc = next(r for r in rows if r["policy"] == "afismc_do" and r["params"] == "paper")
    assert afismc["parameters"]["mu1"] == [10.0, 10.0, 10.0] and afismc["parameters"]["v1"] == 1.99  # Table I
    assert len(afismc["do_error_rms"]) == 3
    with open(out / "metrics.csv", newline="") as fh:
        csv_rows = list(csv.DictReader(fh))
    assert len(csv_rows) == len(rows)
    assert json.loads(csv_rows[0]["rmse"]) == rows[0]["rmse"]
    assert {c["actuator_limits"] for c in csv_rows} == {"generous", "puma"} and "stable" in csv_rows[0]
    meta = json.loads((out / "run.json").read_text())
    assert meta["seed"] == 0 and meta["duration_s"] == 2.0 and "mujoco" in meta["versions"]
    for f in meta["figures"]["paper"]:
        assert (out / f).is_file() and (out / f).stat().st_size > 1000
    names = {f.rsplit("/", 1)[-1] for f in meta["figures"]["paper"]}
    assert {"fig2_do_estimate.png", "fig3_trajectories.png", "fig4_errors_normal.png", "fig5_errors_fault.png",
            "fig6_nftsmc_gains.png", "fig7_afismc_gains.png", "fig8_torques_fault.png", "fig_ablation.png"} <= names
    assert meta["figures"]["paper_puma"]  # the figures of the rated-torque mode
    text = (out / "report.md").read_text()
    assert "Table II" in text and "Table III" in text and meta["versions"]["numpy"] in text
    assert "actuator limits `puma`" in text and "## Stability" in text
    if "tuned" not in sets:
        assert "params='tuned' skipped" in text


def _table_numbers(text, title):
    """Numbers of the ours columns of a Table II/III block (E1, E2, E3 ours and mean ours)."""
    block = text.split(title, 1)[1].split("\n## ", 1)[0]
    out = {}
    for line in block.splitlines():
        cells = [c.strip() for c in line.strip().strip("|").split("|")]
        if len(cells) == 12 and cells[0] in report.DISPLAY.values():
            out[cells[0]] = [float(cells[i]) for i in (1, 4, 7, 10)]
    return out


def test_report_tables_come_from_metrics_json(paper_run, tmp_path):
    out, _ = paper_run
    rows = json.loads((out / "metrics.json").read_text())
    text = (out / "report.md").read_text()
    for scen, title in (("normal", "Table II — normal operation, params = `paper`"),
                        ("fault", "Table III — fault operation, params = `paper`")):
        table = _table_numbers(text, title)
        assert set(table) >= {"CTC", "PID", "NFTSMC", "AFISMC-DO"}
        for name, numbers in table.items():
            pol = next(k for k, v in report.DISPLAY.items() if v == name)
            r = next(r for r in rows if r["scenario"] == scen and r["policy"] == pol and r["params"] == "paper")
            np.testing.assert_allclose(numbers, r["rmse"] + [r["rmse_mean"]], rtol=5e-4)
    # edit metrics.json in a copy: the regenerated report follows, numbers and verdicts
    for name in ("metrics.json", "run.json", "mechanism.json"):
        (tmp_path / name).write_text((out / name).read_text())
    for r in rows:
        if r["scenario"] == "fault" and r["policy"] == "ctc" and r["params"] == "paper":
            r["rmse"] = [0.7654321, 0.5, 0.5]
            r["rmse_mean"] = float(np.mean(r["rmse"]))
    (tmp_path / "metrics.json").write_text(json.dumps(rows))
    new = report.write_report(tmp_path).read_text()
    assert "| CTC | 0.7654 | 0.3088 | 2.48 |" in new
    claims = {c["id"]: c for c in report.evaluate_claims(rows, json.loads(
        paper.PAPER_DATA_PATH.read_text()), params="paper")}
    assert claims["ctc_degrades"]["holds"] is True  # 0.59 rad vs a few mrad in normal operation


def test_claim_criteria_on_the_papers_own_numbers():
    # Fed the paper's printed Tables II-III, every claim must hold (the criteria encode the paper's claims).
    data = json.loads(paper.PAPER_DATA_PATH.read_text())
    rows = []
    for scen, key in (("normal", "table_ii_normal_rmse"), ("fault", "table_iii_fault_rmse")):
        for pol, rm in data[key].items():
            rows.append({"scenario": scen, "policy": pol, "params": "paper", "rmse": rm, "rmse_mean": float(np.mean(rm)),
                         "diverged": False, "diverged_at_s": None, "faults": []})
    claims = report.evaluate_claims(rows, data, params="paper")
    assert [c["holds"] for c in claims] == [True] * 5
    rows[0]["diverged"] = True  # a diverged CTC still ranks worst
    assert report.evaluate_claims(rows, data, params="paper")[0]["holds"] is True
    afismc_normal = next(r for r in rows if r["policy"] == "afismc_do" and r["scenario"] == "normal")
    afismc_normal["rmse"] = [x / 100 for x in afismc_normal["rmse"]]  # 100x better than printed: not within 2x
    assert {c["id"]: c["holds"] for c in report.evaluate_claims(rows, data, params="paper")}["afismc_within_2x"] is False


def test_interrupted_run_leaves_no_partial_files(tmp_path, monkeypatch):
    from puma560.benchmarks.paper import figures

    def boom(*a, **k):
        raise KeyboardInterrupt

    monkeypatch.setattr(figures, "draw_all", boom)
    with pytest.raises(KeyboardInterrupt):
        paper.run_paper(tmp_path / "p", duration=0.05, policies=["ctc"], workers=1, progress=False)
    left = list((tmp_path / "p").rglob("*")) if (tmp_path / "p").exists() else []
    # no result file (the folder's lock file, benchmarks.io.LOCK_NAME, stays: removing it would race)
    assert [p for p in left if p.is_file() and p.name != ".puma560.lock"] == []
    # an existing report survives a failing re-render untouched, and no temp file is left
    (tmp_path / "q").mkdir()
    (tmp_path / "q" / "metrics.json").write_text("[]")
    (tmp_path / "q" / "report.md").write_text("old")
    monkeypatch.setattr(report, "render_report", boom)
    with pytest.raises(KeyboardInterrupt):
        report.write_report(tmp_path / "q")
    assert (tmp_path / "q" / "report.md").read_text() == "old"
    assert sorted(p.name for p in (tmp_path / "q").iterdir()) == ["metrics.json", "report.md"]


def test_cli_bad_input(tmp_path, capsys):
    assert cli_main(["paper", "--out", str(tmp_path), "--policies", "ctc,nope", "--duration", "0.01"]) == 2
    assert "nope" in capsys.readouterr().err and not (tmp_path / "metrics.json").exists()
    assert cli_main(["paper", "--out", str(tmp_path), "--params", "best", "--duration", "0.01"]) == 2
    assert "--params" in capsys.readouterr().err
    assert cli_main(["paper", "--out", str(tmp_path), "--actuator-limits", "puma,weak", "--duration", "0.01"]) == 2
    assert "--actuator-limits" in capsys.readouterr().err and not (tmp_path / "metrics.json").exists()
    assert cli_main(["paper", "--out", str(tmp_path), "--duration", "-1"]) == 2
    assert "duration" in capsys.readouterr().err
    assert re.search("Available", str(pytest.raises(ValueError, paper.run_paper, tmp_path, policies=["zzz"]).value))


def test_tuned_set_runs_beside_paper(tmp_path, monkeypatch):
    from puma560 import controllers

    tuned = tmp_path / "tuned_params.json"
    tuned.write_text(json.dumps({"ctc": {"Kp": 400.0, "Kd": 40.0}}))
    monkeypatch.setattr(controllers, "TUNED_PARAMS_PATH", tuned)
    res = paper.run_paper(tmp_path / "out", duration=0.05, policies=["ctc", "pid"], workers=1, progress=False,
                          figures=False)
    keys = {(r["policy"], r["params"]) for r in res["rows"]}
    assert keys == {("ctc", "paper"), ("pid", "paper"), ("ctc", "tuned")}
    row = next(r for r in res["rows"] if r["params"] == "tuned")
    assert row["parameters"]["Kp"] == [400.0] * 3
    assert any("no entry for ['pid']" in n for n in res["meta"]["notes"])
    text = (tmp_path / "out" / "report.md").read_text()
    assert "params = `tuned`" in text and "no entry for ['pid']" in text


def test_fls_share_section_is_run_and_rendered(tmp_path, monkeypatch):
    # benchmarks.paper.fls_share (issue 13, item 4) is run by `puma560 paper` and
    # rendered from fls_share.json; a stand-in module checks the wiring without its runs.
    import sys
    import types

    calls = []
    fake = types.ModuleType("puma560.benchmarks.paper.fls_share")
    fake.run_fls_share = lambda **kw: calls.append(kw) or {"meta": kw, "rows": [{"x": 1.5}]}
    fake.render_fls_share = lambda data: ["## FLS share (stand-in)", "", f"rows {len(data['rows'])}"]
    monkeypatch.setitem(sys.modules, "puma560.benchmarks.paper.fls_share", fake)
    paper.run_paper(tmp_path, duration=0.05, policies=["ctc"], params_sets=["paper"], workers=1, progress=False,
                    figures=False, actuator_modes=["puma"])
    assert calls == [{"duration": 0.05, "seed": 0, "workers": 1, "progress": False}]
    assert json.loads((tmp_path / "fls_share.json").read_text())["rows"] == [{"x": 1.5}]
    text = (tmp_path / "report.md").read_text()
    assert "## FLS share (stand-in)" in text and "rows 1" in text
    rows = json.loads((tmp_path / "metrics.json").read_text())
    assert {r["actuator_limits"] for r in rows} == {"puma"}
    with pytest.raises(ValueError, match="actuator_modes"):
        paper.run_paper(tmp_path, duration=0.05, policies=["ctc"], actuator_modes=["weak"])


def test_report_renders_the_loop_mechanism_section(paper_run, tmp_path):
    # a 2 s run skips the loop mechanism (benchmarks.paper.mechanism.min_duration_s) with a note;
    # given a "loop" entry in mechanism.json the report renders its section.
    import importlib.util
    from pathlib import Path

    spec = importlib.util.spec_from_file_location("_test_mechanism", Path(__file__).with_name("test_mechanism.py"))
    helper = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(helper)
    _fake_mech = helper._fake_mech

    out, res = paper_run
    assert "loop" not in res["mechanism"]
    assert any(n.startswith("loop mechanism skipped") for n in res["meta"]["notes"]) == ("paper" in res["mechanism"])
    for name in ("metrics.json", "run.json", "mechanism.json"):
        (tmp_path / name).write_text((out / name).read_text())
    mech = json.loads((out / "mechanism.json").read_text())
    mech["loop"] = _fake_mech(True, 0.004)
    (tmp_path / "mechanism.json").write_text(json.dumps(mech))
    text = report.write_report(tmp_path).read_text()
    assert "The gain-fault mechanism at the level of the loop" in text and "**Design rule.**" in text
    assert "explains the loss of stability" not in text
