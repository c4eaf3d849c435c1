"""The report section "Beyond the paper: measurement" (benchmarks.paper.measurement) and its hook."""

from __future__ import annotations

import json

import pytest

from puma560.benchmarks import paper
from puma560.benchmarks.paper import measurement


@pytest.fixture(scope="module")
def section(tmp_path_factory):
    out = tmp_path_factory.mktemp("meas")
    res = paper.run_paper(out, duration=0.3, policies=["ctc"], seed=0, workers=1, progress=False,
                          params_sets=("paper",))
    return out, res


def test_section_is_generated_from_measured_runs(section):
    out, res = section
    data = json.loads((out / "measurement.json").read_text())
    configs = [r["config"] for r in data["rows"]]
    assert configs == list(measurement.VELOCITY_CONFIGS)
    full = data["rows"][0]
    paper_row = next(r for r in res["rows"] if (r["scenario"], r["policy"], r["params"]) == ("fault", "ctc", "paper"))
    assert full["rmse"] == paper_row["rmse"]  # the full-state run is the paper run's (71) row
    for r in data["rows"][1:]:
        assert r["env_kwargs"]["measurement"] == measurement.VELOCITY_CONFIGS[r["config"]][0]
        assert len(r["velocity_rmse"]) == 3 and r["steps"] == 300
        # computed verdicts: the criterion applied to the numbers
        expected = (not r["diverged"]) and r["rmse_max"] <= 3.0 * full["rmse_max"]
        assert data["survival"]["paper"]["ctc"][r["config"]] is expected
    # one sensor-fault row per fault and a reference without, on the normal scenario
    assert sorted(r["config"] for r in data["sensor_rows"]) == sorted(["no sensor fault", *measurement.SENSOR_FAULTS])
    text = (out / "report.md").read_text()
    assert "## Beyond the paper: measurement" in text and "Which laws survive without measured velocity" in text
    line = next(ln for ln in text.splitlines() if ln.startswith("| paper | ctc |"))
    assert f"{data['rows'][2]['rmse_max']:.4g}" in line


def test_survival_criterion():
    full = {"diverged": False, "rmse_max": 0.01}
    assert measurement.survives({"diverged": False, "rmse_max": 0.03}, full) is True
    assert measurement.survives({"diverged": False, "rmse_max": 0.0301}, full) is False
    assert measurement.survives({"diverged": True, "rmse_max": 0.001}, full) is False
    assert measurement.survives({"diverged": False, "rmse_max": 0.001}, {"diverged": True, "rmse_max": 1.0}) is None


def test_paper_cli_can_skip_the_section(tmp_path):
    from puma560.benchmarks.cli import main as cli_main

    assert cli_main(["paper", "--out", str(tmp_path), "--policies", "ctc", "--params", "paper", "--duration", "0.05",
                     "--no-figures", "--no-progress", "--no-measurement"]) == 0
    assert not (tmp_path / "measurement.json").exists()
    assert "Beyond the paper: measurement" not in (tmp_path / "report.md").read_text()
