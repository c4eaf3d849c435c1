"""The README's results table is generated (issue 16, item 7): it must equal the rendering of
the committed snapshot ``benchmarks/readme_results.json`` (the committed form of
``results/paper/metrics.json``), and ``puma560 paper`` writes both from its own rows."""

from __future__ import annotations

import json
import shutil

import pytest

from puma560.benchmarks import readme_results as R


def test_readme_table_equals_the_committed_snapshot():
    snap = json.loads(R.SNAPSHOT_PATH.read_text())
    region = R.readme_region(R.README_PATH.read_text())
    assert region == R.render_table(snap), (
        "README.md's results table differs from benchmarks/readme_results.json: regenerate both with "
        "`python -m puma560.benchmarks.readme_results results/paper/metrics.json`, do not edit the table by hand")


def _rows():
    return [
        {"scenario": "normal", "policy": "ctc", "params": "paper", "rmse": [0.00321, 0.002671, 0.01623],
         "diverged": False, "diverged_at_s": None, "wall_s": 1.0},
        {"scenario": "fault", "policy": "ctc", "params": "paper", "rmse": [0.1, 0.2, 0.3], "diverged": True,
         "diverged_at_s": 39.31},
        {"scenario": "normal", "policy": "ismc", "params": "paper", "rmse": [1e-5, 2e-5, 3e-5], "diverged": False},
        {"scenario": "fault", "policy": "ismc", "params": "paper", "rmse": [1e-4, 2e-4, 3e-4], "diverged": False},
        {"scenario": "normal", "policy": "ctc", "params": "tuned", "rmse": [1, 2, 3], "diverged": False},
        {"scenario": "fault", "policy": "ctc", "params": "tuned", "rmse": [4, 5, 6], "diverged": False},
    ]


def test_render_rows():
    lines = R.render_table(R.snapshot(_rows())).splitlines()
    assert lines[0].startswith("| policy | params |") and len(lines) == 2 + 3
    # Table II / III of the paper for CTC (paper_data.json), 3 significant digits
    assert lines[2] == ("| ctc | paper | 0.00321 / 0.00267 / 0.0162 | 0.1 / 0.2 / 0.3 (diverged at 39.3 s) | "
                        "0.0395 / 0.0237 / 0.126 | 0.309 / 0.2 / 0.194 |")
    assert lines[3] == "| ctc | tuned | 1 / 2 / 3 | 4 / 5 / 6 |  |  |"
    assert lines[4] == "| ismc | paper | 1e-05 / 2e-05 / 3e-05 | 0.0001 / 0.0002 / 0.0003 | — | — |"


def test_one_table_per_actuator_mode():
    rows = [{**r, "actuator_limits": mode} for mode in ("generous", "puma") for r in _rows()]
    rows[-1]["rmse"] = [7, 8, 9]
    text = R.render_table(R.snapshot(rows))
    assert text.count("| policy | params |") == 2
    generous, puma = text.split("Actuator limits `puma`:")
    assert generous.startswith("Actuator limits `generous`:") and "4 / 5 / 6" in generous and "7 / 8 / 9" in puma


def test_update_rewrites_readme_and_snapshot(tmp_path):
    readme = tmp_path / "README.md"
    readme.write_text(f"# x\n\nbefore\n{R.BEGIN}\nold table\n{R.END}\nafter\n")
    metrics = tmp_path / "metrics.json"
    metrics.write_text(json.dumps(_rows()))
    snap = tmp_path / "snap.json"
    table = R.update(metrics, snapshot_path=snap, readme_path=readme)
    text = readme.read_text()
    assert R.readme_region(text) == table == R.render_table(json.loads(snap.read_text()))
    assert text.startswith("# x\n\nbefore\n") and text.endswith(f"{R.END}\nafter\n") and "old table" not in text
    with pytest.raises(ValueError, match="markers"):
        R.replace_region("no markers", table)


def test_paper_writes_the_table_of_its_rows(tmp_path):
    from puma560.benchmarks import paper

    out = tmp_path / "p"
    res = paper.run_paper(out, duration=0.05, policies=["ctc", "ismc"], params_sets=["paper"], workers=1,
                          progress=False, figures=False, mechanism=False)
    snap = json.loads((out / "readme_results.json").read_text())
    assert snap == json.loads(json.dumps(R.snapshot(json.loads((out / "metrics.json").read_text()))))
    table = (out / "readme_table.md").read_text()
    assert table == R.render_table(snap) + "\n"
    # one table per actuator mode, each with its header, separator and the 2 policies' rows
    assert table.count("Actuator limits `") == 2 and table.count("| ctc | paper |") == 2
    assert len(res["rows"]) == 2 * 2 * 2  # 2 policies x 2 scenarios x 2 actuator modes
    # and the module's command copies it into a README
    readme = tmp_path / "README.md"
    shutil.copy(R.README_PATH, readme)
    R.update(out / "metrics.json", snapshot_path=tmp_path / "s.json", readme_path=readme)
    assert R.readme_region(readme.read_text()) == table.rstrip("\n")


def test_readme_tuning_tables_equal_the_committed_files():
    # the README's tune and validation tables are rendered from controllers/tuned_params.json and
    # benchmarks/validation_summary.json (python -m puma560.benchmarks.readme_results --tuning)
    import json

    from puma560.benchmarks import readme_results as rr
    from puma560.benchmarks.validate import SUMMARY_PATH
    from puma560.controllers import TUNED_PARAMS_PATH

    text = rr.README_PATH.read_text()
    expected = rr.render_tuning(json.loads(TUNED_PARAMS_PATH.read_text()), json.loads(SUMMARY_PATH.read_text()))
    assert rr.readme_region(text, rr.TUNING_BEGIN, rr.TUNING_END) == expected


def test_tuned_values_mark_the_edges_of_the_search_range():
    from puma560.benchmarks.readme_results import _tuned_values

    # range [1, 100]: 2.5 % of the log-range is a factor 100**0.025 = 1.122 from an edge
    assert _tuned_values({"a": 1.1, "b": 10.0, "c": 90.0, "d": 80.0}, {"a": [1, 100], "b": [1, 100], "c": [1, 100],
                                                                      "d": [1, 100]}) == "a 1.1*, b 10, c 90*, d 80"
