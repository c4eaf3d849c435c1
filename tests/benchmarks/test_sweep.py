"""Robustness sweeps (issue 7): scenarios, resume, backends, the results file and the report."""

from __future__ import annotations

import csv
import json
import math
import shlex
from pathlib import Path

import numpy as np
import pytest
import yaml

from puma560.benchmarks import sweep
from puma560.benchmarks.sweep import report as sweep_report
from puma560.benchmarks.sweep import DETERMINISTIC_COLUMNS, RESULT_COLUMNS, read_results, run_sweep

POLICIES = ["pid", "ctc"]  # the two cheapest controllers keep the sweeps short
N = 4
DURATION = 1.0
SEED = 7


def _key(row):
    return (row["scenario_index"], row["policy"])


def _deterministic(rows):
    return [{c: r[c] for c in DETERMINISTIC_COLUMNS} for r in sorted(rows, key=_key)]


@pytest.fixture(scope="module")
def reference_sweep(tmp_path_factory):
    """The 4-scenario sweep run sequentially (workers=1, one worker process): the reference rows."""
    out = tmp_path_factory.mktemp("sweep_ref")
    summary = run_sweep(POLICIES, N, out=out, duration=DURATION, seed=SEED, workers=1, progress=False)
    return out, read_results(out / "results.csv"), summary


# --------------------------------------------------------------------------- scenarios


def test_default_yaml_mirrors_the_sampler_defaults():
    from puma560.envs.scenarios import DEFAULT_DISTRIBUTION, ScenarioSampler

    data = yaml.safe_load(sweep.DEFAULT_SCENARIOS_PATH.read_text())
    assert data == DEFAULT_DISTRIBUTION
    assert sweep.load_distribution(None) == ScenarioSampler().distribution


def test_scenarios_reproducible_from_the_seed():
    a = sweep.make_scenarios(6, seed=3, duration=10.0)
    b = sweep.make_scenarios(6, seed=3, duration=10.0)
    assert a == b
    # Scenario i depends on (seed, i) only: a sweep of 6 extends a sweep of 4, and a
    # slice starting at 4 draws the same two.
    assert sweep.make_scenarios(4, seed=3, duration=10.0) == a[:4]
    assert sweep.make_scenarios(2, seed=3, duration=10.0, start=4) == a[4:]
    c = sweep.make_scenarios(6, seed=4, duration=10.0)
    assert [s["id"] for s in c] != [s["id"] for s in a]
    from puma560.envs import scenario_id

    for s in a:
        assert s["id"] == scenario_id(s["spec"])
    assert len({s["episode_seed"] for s in a}) == len(a)


def test_scenario_file_overrides_the_distribution(tmp_path):
    path = tmp_path / "one_gain.yaml"
    path.write_text("n_faults_probs: [0, 1]\nfault_type_probs: {gain: 1.0}\ngain_range: [0.5, 0.5]\nsine_prob: 0\n"
                    "random_prob: 0\npayload_prob: 0\n")
    scen = sweep.make_scenarios(5, seed=0, duration=4.0, distribution=sweep.load_distribution(path))
    for s in scen:
        (fault,) = s["spec"]["faults"]
        assert fault["type"] == "gain" and fault["value"] == 0.5
        assert 0.1 * 4.0 <= fault["onset"] <= 0.8 * 4.0  # onset_range default, as a fraction of the episode
        assert s["spec"]["disturbances"] == [{"type": "paper_load", "scale": 1.0}]


@pytest.mark.parametrize(
    ("text", "field"),
    [
        ("gain_rnage: [0.1, 0.5]\n", "gain_rnage"),  # unknown key (with a suggestion)
        ("abrupt_prob: 1.5\n", "abrupt_prob"),
        ("gain_range: [0.9, 0.1]\n", "gain_range"),
        ("n_faults_probs: [0.5, 0.2]\n", "n_faults_probs"),  # does not sum to 1
        ("fault_type_probs: {gain: 0.5, crash: 0.5}\n", "fault_type_probs"),
        ("sine_prob:\n", "sine_prob"),  # empty value
        ("bias_range: [-1, 1]\nbias_range: [-2, 2]\n", "bias_range"),  # duplicate key
        ("- gain_range\n", "top level"),
        ("gain_range: [0.1, 0.5\n", "not valid YAML"),
    ],
)
def test_invalid_scenario_file_is_rejected_naming_the_field(tmp_path, text, field):
    path = tmp_path / "bad.yaml"
    path.write_text(text)
    with pytest.raises(ValueError, match=field) as info:
        sweep.load_distribution(path)
    assert str(path) in str(info.value)


def test_cli_rejects_a_bad_scenario_file(tmp_path, capsys):
    from puma560.benchmarks.cli import main

    path = tmp_path / "bad.yaml"
    path.write_text("payload_prob: -0.1\n")
    rc = main(["sweep", "--policies", "pid", "--n", "1", "--scenarios", str(path), "--out", str(tmp_path / "o"),
               "--no-progress"])
    assert rc == 2
    assert "payload_prob" in capsys.readouterr().err
    assert not (tmp_path / "o" / "results.csv").exists()


def test_bad_arguments_are_rejected(tmp_path):
    with pytest.raises(ValueError, match="Unknown policy 'nope'"):
        run_sweep(["pid", "nope"], 1, out=tmp_path, duration=DURATION, progress=False)
    with pytest.raises(ValueError, match="backend"):
        run_sweep(["pid"], 1, out=tmp_path, duration=DURATION, backend="dask", progress=False)
    with pytest.raises(ValueError, match="n must be"):
        run_sweep(["pid"], 0, out=tmp_path, duration=DURATION, progress=False)


# --------------------------------------------------------------------------- results


def _plain_episode_rmse(task):
    """Independent reference: a bare env.step / predict loop and sqrt(mean(e^2)) per joint."""
    import gymnasium as gym

    from puma560 import controllers

    spec = task["scenario"]
    env = gym.make("Puma560-v0", duration=task["duration"], faults=spec["faults"], disturbances=spec["disturbances"])
    ctrl = controllers.make_controller(task["policy"], env)
    obs, _ = env.reset(seed=task["episode_seed"])
    errors = []
    start = np.array([True])
    while True:
        action, _ = ctrl.predict(obs, episode_start=start)
        start = np.array([False])
        obs, _, term, trunc, info = env.step(action)
        errors.append(obs[:3] - obs[6:9])  # q - q_d from the observation layout [q, qd, q_d, ...]
        if term or trunc:
            break
    env.close()
    e = np.array(errors)
    return np.sqrt(np.mean(e**2, axis=0)), len(e)


def test_rows_match_a_plain_episode_loop(reference_sweep):
    _, rows, _ = reference_sweep
    scen = sweep.make_scenarios(N, seed=SEED, duration=DURATION)
    tasks = {(t["scenario_index"], t["policy"]): t for t in sweep.make_tasks(scen, POLICIES, seed=SEED,
                                                                                duration=DURATION)}
    for row in rows[:3]:
        task = tasks[_key(row)]
        rmse, steps = _plain_episode_rmse(task)
        got = np.array([row[f"rmse_{j + 1}"] for j in range(3)])
        np.testing.assert_allclose(got, rmse, rtol=1e-12, atol=0)
        assert row["rmse_mean"] == pytest.approx(rmse.mean(), rel=1e-12)
        assert row["n_steps"] == steps == round(DURATION / 1e-3)
        assert row["scenario"] == task["scenario"] and row["scenario_id"] == task["scenario_id"]


def test_results_file_schema(reference_sweep):
    out, rows, summary = reference_sweep
    with open(out / "results.csv", newline="") as fh:
        header = next(csv.reader(fh))
    assert tuple(header) == RESULT_COLUMNS
    assert len(rows) == N * len(POLICIES) == summary["n_done"] == summary["n_new"]
    assert sorted(map(_key, rows)) == sorted((i, p) for i in range(N) for p in POLICIES)
    for row in rows:
        assert row["seed"] == SEED and row["duration_s"] == DURATION
        assert row["n_faults"] == len(row["scenario"]["faults"])
        assert (row["recovered"] is None) == (row["n_faults"] == 0)
        assert math.isfinite(row["rmse_mean"]) and row["wall_s"] > 0 and row["cpu_s"] > 0
    config = json.loads((out / "sweep.json").read_text())
    assert config["seed"] == SEED and "versions" in config


def test_local_pool_resumes_after_an_interruption(tmp_path, reference_sweep):
    _, ref_rows, _ = reference_sweep
    out = tmp_path / "sweep"
    first = run_sweep(POLICIES, N, out=out, duration=DURATION, seed=SEED, workers=2, max_tasks=3, progress=False,
                      report=False)
    assert first["n_new"] == 3
    # An interruption mid-write: half of a copied row, no newline.
    path = out / "results.csv"
    lines = path.read_text().splitlines(keepends=True)
    with open(path, "a") as fh:
        fh.write(lines[1][: len(lines[1]) // 2])
    with pytest.warns(sweep.ResultsRepairWarning, match="partial last record"):
        assert len(read_results(path)) == 3  # the cut line is ignored
    with pytest.warns(sweep.ResultsRepairWarning, match="removed from the file"):
        second = run_sweep(POLICIES, N, out=out, duration=DURATION, seed=SEED, workers=2, progress=False)
    assert second["n_skipped"] == 3 and second["n_new"] == N * len(POLICIES) - 3
    rows = read_results(path)
    keys = list(map(_key, rows))
    assert len(keys) == len(set(keys)) == N * len(POLICIES)
    assert path.read_text().endswith("\n") and len(path.read_text().splitlines()) == 1 + len(rows)
    # Two processes, interrupted and resumed, give bit-identical metrics to one process.
    assert _deterministic(rows) == _deterministic(ref_rows)
    third = run_sweep(POLICIES, N, out=out, duration=DURATION, seed=SEED, workers=2, progress=False, report=False)
    assert third["n_new"] == 0 and len(read_results(path)) == len(rows)


def test_resume_refuses_other_settings(tmp_path):
    out = tmp_path / "sweep"
    run_sweep(["pid"], 1, out=out, duration=DURATION, seed=1, workers=1, progress=False, report=False)
    with pytest.raises(ValueError, match="different seed"):
        run_sweep(["pid"], 1, out=out, duration=DURATION, seed=2, workers=1, progress=False, report=False)
    with pytest.raises(ValueError, match="different duration_s"):
        run_sweep(["pid"], 1, out=out, duration=2 * DURATION, seed=1, workers=1, progress=False, report=False)


def test_ray_backend_gives_identical_results(tmp_path, reference_sweep):
    pytest.importorskip("ray", reason="the Ray backend is the optional extra .[ray]; ray is not installed")
    _, ref_rows, _ = reference_sweep
    out = tmp_path / "ray"
    summary = run_sweep(POLICIES, N, out=out, duration=DURATION, seed=SEED, backend="ray", workers=2,
                        progress=False, report=False)
    assert summary["n_new"] == N * len(POLICIES)
    assert _deterministic(read_results(out / "results.csv")) == _deterministic(ref_rows)


# --------------------------------------------------------------------------- report


def test_cvar_hand_computed():
    assert sweep_report.cvar(range(1, 21)) == 20.0  # ceil(0.05 * 20) = 1 value
    assert sweep_report.cvar(range(1, 101)) == 98.0  # mean of 96..100
    assert sweep_report.cvar(range(1, 31)) == 29.5  # ceil(1.5) = 2: (30 + 29) / 2
    assert sweep_report.cvar([0.2, 0.1], alpha=0.5) == 0.2
    assert math.isnan(sweep_report.cvar([]))


def test_fault_magnitudes():
    mag = sweep_report.fault_magnitude
    assert mag({"type": "gain", "joint": 2, "value": 0.15, "onset": 30.0}, 40.0)[1] == pytest.approx(0.85)
    assert mag({"type": "bias", "joint": 1, "value": -12.5, "onset": 1.0}, 40.0)[1] == 12.5
    assert mag({"type": "stuck", "joint": 1, "onset": 10.0, "end": None}, 40.0)[1] == 30.0
    assert mag({"type": "stuck", "joint": 1, "onset": 10.0, "end": 60.0}, 40.0)[1] == 30.0
    assert mag({"type": "intermittent", "joint": 3, "kind": "bias", "value": 4.0, "period": 1.0, "duty": 0.5,
                "onset": 0.0, "end": None}, 40.0) == ("intermittent bias: |b| (N m)", 4.0)


def test_report_is_computed_from_the_results(reference_sweep):
    out, rows, _ = reference_sweep
    text = (out / "summary.md").read_text()
    for p in POLICIES:
        mine = [r for r in rows if r["policy"] == p]
        ok = [r["rmse_mean"] for r in mine if not r["diverged"]]
        success = sum(1 for r in mine if not r["diverged"] and r["rmse_mean"] < sweep_report.SUCCESS_RMSE)
        line = next(ln for ln in text.splitlines() if ln.startswith(f"| {p} |"))
        cells = [c.strip() for c in line.strip("|").split("|")]
        assert cells[2] == f"{100 * success / len(mine):.1f} %"
        assert cells[4] == "0"  # errors
        assert float(cells[5]) == pytest.approx(np.mean(ok), abs=5e-5)
        assert float(cells[6]) == pytest.approx(np.median(ok), abs=5e-5)
        assert float(cells[7]) == pytest.approx(max(ok), abs=5e-5)  # 4 runs: CVaR95 is the worst one
    for name in ("rmse_box.png", "rmse_vs_magnitude.png"):
        assert (out / "figures" / name).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert "steps/s" in text


def test_rerun_command_reproduces_the_scenario(reference_sweep):
    _, rows, _ = reference_sweep
    row = max(rows, key=lambda r: r["rmse_mean"])
    argv = shlex.split(sweep_report.rerun_command(row, "Puma560-v0"))
    assert argv[:2] == ["puma560", "run"]
    opts = dict(zip(argv[2::2], argv[3::2]))
    assert opts["--policy"] == row["policy"] and opts["--env"] == "Puma560-v0"
    assert int(opts["--seed"]) == row["episode_seed"] and float(opts["--duration"]) == row["duration_s"]
    kwargs = json.loads(opts["--env-kwargs"])
    assert kwargs == {"faults": row["scenario"]["faults"], "disturbances": row["scenario"]["disturbances"]}
    # The same env kwargs and seed through benchmarks.evaluate give the row's RMSE.
    import gymnasium as gym

    from puma560.benchmarks.evaluate import evaluate
    from puma560.benchmarks.metrics import rmse
    from puma560.benchmarks.policies import load_policy

    env = gym.make(opts["--env"], duration=float(opts["--duration"]), **kwargs)
    res = evaluate(load_policy(opts["--policy"], env), env, seed=int(opts["--seed"]), record=False)
    # (to the last bits only where this process's BLAS thread count is the workers' one)
    np.testing.assert_allclose(rmse(res.e), [row[f"rmse_{j + 1}"] for j in range(3)], rtol=1e-12, atol=0)


# The real (CLI, SIGINT) interruption test is in test_results_integrity.py (issue 12: independent of
# timing, and of a SIGINT ignored by the parent).


def test_sweep_draws_sensor_faults_and_breaks_down_by_fault_class(tmp_path):
    # the shipped sensor distribution parses and mixes actuator and sensor faults
    from puma560.envs.effects import SENSOR_FAULT_TYPES
    from puma560.envs.scenarios import ScenarioSampler

    shipped = yaml.safe_load((sweep.DEFAULT_SCENARIOS_PATH.with_name("scenarios_sensor.yaml")).read_text())
    sampler = ScenarioSampler(shipped)
    drawn = [f["type"] for k in range(60) for f in sampler.sample(np.random.default_rng(k), duration=10.0)["faults"]]
    assert set(drawn) & set(SENSOR_FAULT_TYPES) and set(drawn) - set(SENSOR_FAULT_TYPES)
    assert not any(t.startswith("sensor_") for k in range(60)
                   for t in (f["type"] for f in ScenarioSampler().sample(np.random.default_rng(k), duration=10.0)["faults"]))
    # a sensor-only sweep: every faulted row is of class "sensor", and the summary has the table
    path = tmp_path / "sensor.yaml"
    path.write_text("n_faults_probs: [0.25, 0.75]\nfault_type_probs: {sensor_bias: 0.5, sensor_dropout: 0.5}\n")
    out = tmp_path / "s"
    run_sweep(["pid"], 4, out=out, scenarios=path, duration=0.5, seed=3, workers=1, progress=False)
    rows = read_results(out / "results.csv")
    classes = [sweep_report.fault_class(r["fault_types"]) for r in rows]
    assert set(classes) <= {"none", "sensor"} and "sensor" in classes
    text = (out / "summary.md").read_text()
    assert "## By fault class" in text
    line = next(ln for ln in text.splitlines() if ln.startswith("| pid | sensor |"))
    assert line.split("|")[3].strip() == str(classes.count("sensor"))


def test_fault_class():
    assert sweep_report.fault_class("") == "none"
    assert sweep_report.fault_class("gain+bias") == "actuator"
    assert sweep_report.fault_class("sensor_drift") == "sensor"
    assert sweep_report.fault_class("paper_phi1+sensor_freeze") == "actuator+sensor"


def test_rerun_command_carries_the_policy_options():
    from puma560.benchmarks.sweep.report import rerun_command

    row = {"policy": "afismc_do", "episode_seed": 7, "duration_s": 2.0,
           "scenario": {"faults": [], "disturbances": []}}
    plain = rerun_command(row, "Puma560Fault-v0")
    assert "--params" not in plain and "--policy-kwargs" not in plain
    cmd = rerun_command(row, "Puma560Fault-v0", {"afismc_do": {"params": "tuned", "policy_kwargs": {"K_o": 40}}})
    assert cmd.startswith(plain) and cmd.endswith(" --params tuned --policy-kwargs '{\"K_o\":40}'")
