"""``puma560 tune`` (benchmarks/tune.py) and ``puma560 validate`` (benchmarks/validate.py): the
search space, the training and held-out suites, the Optuna studies (trial 0, determinism,
resume, pruning), the bootstrap statistics, the CLI's bad input and the committed files."""

import json
import math

import numpy as np
import pytest

from puma560 import controllers
from puma560.benchmarks import tune, validate
from puma560.benchmarks.cli import main as cli_main


# ---------------------------------------------------------------- search space


@pytest.mark.parametrize("name", sorted(tune.SEARCH_SPACE))
def test_search_ranges_contain_the_paper_values(name):
    paper = tune.paper_values(name)  # Table I (paper_data.json) or the documented default
    for key, (lo, hi) in tune.SEARCH_SPACE[name].items():
        assert 0 < lo < paper[key] < hi, (key, lo, paper[key], hi)


def test_k_o_range_contains_the_design_rule_well_above_33():
    # benchmarks/paper/mechanism.py, Section 5: K_o = K_o,design / g_min (Table I K_o = 5): 33.3 at
    # g = 0.15 (71), 50 at the suite's g_min = 0.1; (40) needs lambda_min(K_o) > 1/2.
    from puma560.benchmarks.paper.mechanism import design_rule_k_o

    table_i = {"K_o": 5.0}
    for name in ("fismc_do", "afismc_do"):
        lo, hi = tune.SEARCH_SPACE[name]["K_o"]
        assert lo > 0.5
        assert float(np.max(design_rule_k_o(0.15, table_i))) == pytest.approx(33.33, abs=0.01)
        assert hi >= 4 * float(np.max(design_rule_k_o(0.1, table_i)))  # 50 x 4 = 200 <= 250


# ---------------------------------------------------------------- suites


def _faults(suite, stratum):
    return [f for s in suite if s["stratum"] == stratum for f in s["faults"]]


def test_training_suite_has_the_required_strata_and_not_the_paper_scenarios():
    from puma560 import envs

    suite = tune.training_suite(0)
    assert suite == tune.training_suite(0)  # seeded
    assert suite != tune.training_suite(1)
    assert len(suite) >= 16 and all(s["duration"] <= 20.0 for s in suite)
    for j in (1, 2, 3):  # LoE to <= 20 % remaining on each joint, abrupt and incipient
        for kind, abrupt in (("abrupt", True), ("incipient", False)):
            fs = _faults(suite, f"loe_j{j}_{kind}")
            assert fs and all(f["type"] == "gain" and f["joint"] == j and f["value"] <= 0.2 for f in fs)
            assert all((f["rate"] is None) == abrupt for f in fs)
    biases = [f["value"] for s in ("bias_pos", "bias_neg") for f in _faults(suite, s)]
    assert max(biases) >= 30 and min(biases) <= -30 and max(abs(b) for b in biases) <= 50
    assert {f["type"] for f in _faults(suite, "stuck")} == {"stuck"}
    assert all(f["end"] is not None for f in _faults(suite, "stuck"))  # a stuck window, then recovery
    assert {f["type"] for f in _faults(suite, "intermittent")} == {"intermittent"}
    assert all(len(s["faults"]) == 2 for s in suite if s["stratum"].startswith("combo"))
    assert all(any(d["type"] == "paper_load" for d in s["disturbances"]) for s in suite)  # the load (69)
    assert any(d["type"] == "payload" for s in suite for d in s["disturbances"])
    paper = envs.paper_faults()
    for s in suite:
        assert not tune._is_paper_scenario(s)
        assert s["faults"] != paper
        onsets = [f["onset"] for f in s["faults"]]
        assert all(tune.ONSET_S[0] <= o <= tune.ONSET_S[1] for o in onsets)
    assert tune._is_paper_scenario({"faults": [], "disturbances": [{"type": "paper_load", "scale": 1.0}]})


def test_held_out_suite_is_another_draw_with_harder_tails():
    held = validate.held_out_suite()
    train = tune.training_suite(0)
    assert len(held) >= 200 and {s["stratum"] for s in held} == {s["stratum"] for s in train}
    keys = {json.dumps([s["faults"], s["disturbances"]], sort_keys=True) for s in train}
    assert not any(json.dumps([s["faults"], s["disturbances"]], sort_keys=True) in keys for s in held)
    gains = [f["value"] for s in held if s["stratum"].startswith("loe_") for f in s["faults"]]
    assert min(gains) < 0.1 and max(gains) <= 0.2  # down to 8 % remaining (training: 10 %)
    biases = [abs(f["value"]) for s in held if s["stratum"].startswith("bias") for f in s["faults"]]
    assert max(biases) > 50 and max(biases) <= 60


# ---------------------------------------------------------------- studies


def _tiny_suite():
    scen = {"name": "tiny#0", "stratum": "tiny", "duration": 0.2,
            "faults": [{"type": "gain", "joint": 2, "value": 0.5, "onset": 0.1, "rate": None, "end": None}],
            "disturbances": [{"type": "paper_load", "scale": 1.0}]}
    return [scen]


def test_trial_0_is_the_paper_set_and_a_study_is_deterministic_and_resumes(tmp_path):
    suite = _tiny_suite()
    a = tune.run_study("ctc", "generous", storage=f"sqlite:///{tmp_path / 'a.db'}", trials=2, suite=suite,
                       rungs=(1,), seed=3)
    b = tune.run_study("ctc", "generous", storage=f"sqlite:///{tmp_path / 'b.db'}", trials=2, suite=suite,
                       rungs=(1,), seed=3)
    assert a["trials"][0]["params"] == tune.paper_values("ctc")  # enqueued Table I
    assert [t["params"] for t in a["trials"]] == [t["params"] for t in b["trials"]]
    assert [t["value"] for t in a["trials"]] == [t["value"] for t in b["trials"]]
    # resume: the same file continues to 3 trials, and its third trial is what an uninterrupted run draws
    c = tune.run_study("ctc", "generous", storage=f"sqlite:///{tmp_path / 'a.db'}", trials=3, suite=suite,
                       rungs=(1,), seed=3)
    d = tune.run_study("ctc", "generous", storage=f"sqlite:///{tmp_path / 'd.db'}", trials=3, suite=suite,
                       rungs=(1,), seed=3)
    assert c["finished"] == 3 and [t["params"] for t in c["trials"][:2]] == [t["params"] for t in a["trials"]]
    assert [t["params"] for t in c["trials"]] == [t["params"] for t in d["trials"]]
    other = tune.run_study("ctc", "generous", storage=f"sqlite:///{tmp_path / 'e.db'}", trials=2, suite=suite,
                           rungs=(1,), seed=4)
    assert other["trials"][1]["params"] != a["trials"][1]["params"]


def test_a_trial_left_running_by_an_interruption_does_not_shift_the_seeds(tmp_path):
    # An interrupted run leaves a RUNNING trial; the next run fails it.  The draws after it must
    # be those of an uninterrupted run: trials are seeded by the number of finished trials
    # (benchmarks/tune.py, "Sampler"), not by the number of trials in the storage.
    import optuna

    suite = _tiny_suite()
    url = f"sqlite:///{tmp_path / 'i.db'}"
    tune.run_study("ctc", "generous", storage=url, trials=2, suite=suite, rungs=(1,), seed=3)
    optuna.load_study(study_name="ctc-generous", storage=url).ask()  # the interrupted trial
    resumed = tune.run_study("ctc", "generous", storage=url, trials=4, suite=suite, rungs=(1,), seed=3)
    plain = tune.run_study("ctc", "generous", storage=f"sqlite:///{tmp_path / 'u.db'}", trials=4, suite=suite,
                           rungs=(1,), seed=3)
    finished = [t for t in resumed["trials"] if t["state"] != "FAIL"]
    assert [t["state"] for t in resumed["trials"]].count("FAIL") == 1
    assert [t["params"] for t in finished] == [t["params"] for t in plain["trials"]]


def test_a_diverging_candidate_is_pruned_by_the_hard_rule(tmp_path, monkeypatch):
    import optuna

    # scoring stub: a candidate with Kp < 100 diverges on every scenario (the real loop is
    # exercised by the other study tests; here only the pruning logic is under test)
    def fake(name, params, scenarios, mode, seed=0):
        bad = params["Kp"] < 100
        return [{"rmse": 1.0 if bad else 0.01, "unstable": bad, "limit_cycle": False, "diverged": bad,
                 "chatter": 0.001, "stable": not bad, "scenario": s["name"], "rmse_joints": [0.01] * 3}
                for s in scenarios]

    monkeypatch.setattr(tune, "score_scenarios", fake)
    suite = [dict(_tiny_suite()[0], name=f"tiny#{i}") for i in range(3)]
    url = f"sqlite:///{tmp_path / 'p.db'}"
    study = optuna.create_study(study_name="ctc-generous", storage=url, direction="minimize")
    study.enqueue_trial(tune.paper_values("ctc"))
    study.enqueue_trial({"Kp": 30.0, "Kd": 10.0})
    s = tune.run_study("ctc", "generous", storage=url, trials=2, suite=suite, rungs=(1, 1, 1))
    t0, t1 = s["trials"]
    assert t0["state"] == "COMPLETE" and t1["state"] == "PRUNED"
    assert t1["pruned_by"].startswith("hard rule") and len(t1["scores"]) == 1  # stopped after one scenario


def test_objective_is_the_documented_formula():
    # module docstring of benchmarks/tune.py
    scores = [{"rmse": r, "unstable": u, "chatter": c} for r, u, c in
              [(0.01, False, 0.005), (0.02, False, 0.01), (0.03, True, 0.02), (0.5, True, 0.005)]]
    r = np.array([0.01, 0.02, 0.03, 0.5])
    expected = 0.5 * r.mean() + 0.5 * 0.5 + 0.2 * 0.5 + 0.01 * max(0.0, 0.01 / 0.01 - 1.0)
    assert tune.objective(scores) == pytest.approx(expected, rel=1e-12)
    scores[1]["chatter"] = 0.05  # mean c = 0.02: twice the bound
    assert tune.objective(scores) == pytest.approx(expected + 0.01 * 1.0, rel=1e-12)


# ---------------------------------------------------------------- statistics


def test_bootstrap_ci_of_a_bernoulli_sample_matches_the_wilson_interval():
    # Wilson score interval (Wilson 1927): (p + z^2/2n +- z sqrt(p(1-p)/n + z^2/4n^2)) / (1 + z^2/n)
    rng = np.random.default_rng(5)
    x = (rng.uniform(size=400) < 0.3).astype(float)
    n, p, z = x.size, x.mean(), 1.959964
    centre = (p + z * z / (2 * n)) / (1 + z * z / n)
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / (1 + z * z / n)
    est, lo, hi = validate.bootstrap_ci(x, resamples=4000, seed=1)
    assert est == p
    assert lo == pytest.approx(centre - half, abs=0.012) and hi == pytest.approx(centre + half, abs=0.012)
    assert validate.bootstrap_ci(x, resamples=4000, seed=1) == (est, lo, hi)  # seeded


def test_paired_rule_says_beats_only_where_the_interval_excludes_0():
    rng = np.random.default_rng(0)
    b = rng.uniform(0.01, 0.05, size=200)
    better = b - 0.005 + rng.normal(0, 0.001, size=200)
    assert validate.paired_verdict(better, b)["verdict"] == "A beats B"
    assert validate.paired_verdict(b, better)["verdict"] == "B beats A"
    noisy = b + rng.normal(0, 0.02, size=200)  # no systematic difference
    v = validate.paired_verdict(noisy, b)
    assert v["ci95"][0] < 0 < v["ci95"][1] and v["verdict"] == "no difference shown"
    assert validate.cvar(np.arange(100.0)) == pytest.approx(np.mean([95, 96, 97, 98, 99]))


# ---------------------------------------------------------------- CLI and files


@pytest.mark.parametrize("argv, message", [
    (["tune", "--trials", "0"], "--trials"),
    (["tune", "--sampler", "grid"], "--sampler"),
    (["tune", "--duration", "30"], "--duration"),
    (["tune", "--controllers", "nope"], "Available"),
    (["tune", "--actuator-limits", "tiny"], "--actuator-limits"),
    (["validate", "--per-stratum", "0"], "--per-stratum"),
    (["validate", "--params-file", "/nonexistent/x.json"], "--params-file"),
])
def test_bad_cli_input_exits_2_before_any_work(argv, message, tmp_path, capsys):
    out = tmp_path / "out"
    assert cli_main([*argv, "--out", str(out)]) == 2
    assert message in capsys.readouterr().err
    assert not out.exists()


def test_tuned_puma_set_is_loaded(tmp_path, monkeypatch):
    path = tmp_path / "tuned.json"
    path.write_text(json.dumps({"ctc": {"Kp": 123.0}, "tuned_puma": {"ctc": {"Kp": 45.0}}}))
    monkeypatch.setattr(controllers, "TUNED_PARAMS_PATH", path)
    make = lambda p: controllers.make_controller("ctc", None, params=p, active_joints=3, control_dt=1e-3)  # noqa: E731
    assert make("tuned").params["Kp"][0] == 123.0 and make("tuned_puma").params["Kp"][0] == 45.0
    from puma560.benchmarks.paper import tuned_entry

    assert tuned_entry("tuned", "puma", "ctc") == "tuned_puma" and tuned_entry("tuned", "generous", "ctc") == "tuned"
    assert tuned_entry("tuned", "puma", "pid") == "tuned"  # no tuned_puma entry: the tuned one
    path.write_text(json.dumps({"ctc": {"Kp": 123.0}}))
    with pytest.raises(ValueError, match="tuned_puma"):
        make("tuned_puma")


def test_committed_tuned_params_record_the_procedure():
    table = json.loads(controllers.TUNED_PARAMS_PATH.read_text())
    meta = table["_meta"]
    assert meta["sampler"] in ("tpe", "cmaes", "random") and isinstance(meta["seed"], int)
    suite = meta["suite"]
    assert len(suite) >= 16
    for j in (1, 2, 3):
        assert any(f["type"] == "gain" and f["joint"] == j and f["value"] <= 0.2 for s in suite for f in s["faults"])
    # every controller has a tuned (generous) and a tuned_puma set, each from a study of >= 150
    # trials (issue 15: both modes, one procedure)
    assert set(tune.SEARCH_SPACE) <= set(table) and set(tune.SEARCH_SPACE) <= set(table["tuned_puma"])
    for set_name, entries in (("tuned", table), ("tuned_puma", table["tuned_puma"])):
        for name in (n for n in tune.SEARCH_SPACE if n in entries):
            m = meta["sets"][set_name][name]
            assert m["sampler"] == meta["sampler"] and m["trials"] >= 150 and m["seed"] == meta["seed"]
            assert m["suite"] == [s["name"] for s in suite]
            lo_hi = tune.SEARCH_SPACE[name]
            assert all(lo_hi[k][0] <= v <= lo_hi[k][1] for k, v in entries[name].items())


def test_committed_pareto_points_are_those_of_the_committed_tune():
    # benchmarks/tune_pareto.json (puma560 tune --pareto-file): one list per study of
    # controllers/tuned_params.json, with one point per complete trial
    table = json.loads(controllers.TUNED_PARAMS_PATH.read_text())
    points = json.loads(tune.PARETO_PATH.read_text())["studies"]
    studies = {m["study"]: m for t in table["_meta"]["sets"].values() for m in t.values()}
    assert set(points) == set(studies)
    for name, rows in points.items():
        assert len(rows) == studies[name]["complete"]
        assert studies[name]["best_trial"] in [r[0] for r in rows]
        assert all(r[1] > 0 and r[2] >= 0 for r in rows)


def test_validation_section_renders_the_summary_and_the_paper_ordering():
    rng = np.random.default_rng(1)
    per = {"generous": {"afismc_do": {"rmse": list(rng.uniform(0.001, 0.002, 30)), "stable": [True] * 30},
                        "ctc": {"rmse": list(rng.uniform(0.01, 0.02, 30)), "stable": [True] * 29 + [False]}}}
    summary = validate.summarise(per, resamples=200)
    summary["meta"] = {"n_scenarios": 30, "per_stratum": 2, "seed": 1000, "duration_s": 5.0, "resamples": 200,
                       "wall_s": 1.0, "workers": 1, "sets": {"generous": "tuned"}}
    assert summary["stats"]["generous"]["ctc"]["success_rate"][0] == pytest.approx(29 / 30)
    rows = [{"params": "tuned", "scenario": "fault", "actuator_limits": "generous", "policy": p, "diverged": False,
             "rmse_max": x, "stable": True} for p, x in (("ctc", 0.02), ("afismc_do", 0.004))]
    text = "\n".join(validate.render_validation_section(rows, summary))
    assert "afismc_do beats ctc" in text and "| ctc | 96.7 %" in text
    assert "afismc_do (0.004 rad, stable) < ctc (0.02 rad, stable)" in text


def test_summaries_of_separate_runs_merge_only_for_the_same_sets(tmp_path):
    table = {"ctc": {"Kp": 1.0}, "pid": {"Kp": 3.0}, "tuned_puma": {"ctc": {"Kp": 2.0}}}
    values = {"rmse": [0.1, 0.2, 0.3], "stable": [True, False, True]}

    def summary(mode, names, tab):
        per = {mode: {n: values for n in names}}
        s = validate.summarise(per, resamples=100)
        s["per_scenario"] = per
        s["meta"] = {"seed": 1, "duration_s": 5.0, "per_stratum": 1, "modes": [mode], "wall_s": 1.0,
                     "resamples": 100, "sets": {mode: {"generous": "tuned", "puma": "tuned_puma"}[mode]},
                     "params_sha256": validate._sets_digest(tab)}
        return s

    path = tmp_path / "s.json"
    path.write_text(json.dumps(summary("generous", ["ctc"], table)))
    merged = validate.merge_into(path, summary("generous", ["pid"], table))
    assert list(merged["per_scenario"]["generous"]) == ["pid", "ctc"]  # SEARCH_SPACE order
    assert [(p["a"], p["b"]) for p in merged["paired"]["generous"]] == [("pid", "ctc")]  # recomputed
    path.write_text(json.dumps(merged))
    both = validate.merge_into(path, summary("puma", ["ctc"], table))
    assert both["meta"]["modes"] == ["generous", "puma"] and both["meta"]["wall_s"] == 3.0
    other = dict(table, ctc={"Kp": 9.0})  # the generous ctc set changed since: not merged
    kept = validate.merge_into(path, summary("puma", ["ctc"], other))
    assert list(kept["per_scenario"]["generous"]) == ["pid"]


def test_parameter_files_of_separate_tunes_merge_only_for_the_same_procedure(tmp_path):
    common = {k: 1 for k in tune.SAME_PROCEDURE}
    a = {"ctc": {"Kp": 1.0}, "_meta": {**common, "wall_s_all_studies": 5.0,
                                       "sets": {"tuned": {"ctc": {"trials": 150}}}}}
    b = {"tuned_puma": {"pid": {"Kp": 2.0}}, "_meta": {**common, "wall_s_all_studies": 7.0,
                                                       "sets": {"tuned_puma": {"pid": {"trials": 150}}}}}
    path = tmp_path / "p.json"
    path.write_text(json.dumps(a))
    m = tune.merge_params(path, b)
    assert m["ctc"] == {"Kp": 1.0} and m["tuned_puma"] == {"pid": {"Kp": 2.0}}
    assert set(m["_meta"]["sets"]) == {"tuned", "tuned_puma"} and m["_meta"]["wall_s_runs"] == [5.0, 7.0]
    b["_meta"]["seed"] = 2  # another procedure: not merged
    assert "ctc" not in tune.merge_params(path, b)


def test_pareto_points_merge_and_figure(tmp_path):
    def study(name, rows):
        return {"study": name, "trials": [{"number": k, "state": st, "scores": sc} for k, st, sc in rows]}

    sc = [{"rmse": 0.1, "chatter": 0.01}, {"rmse": 0.3, "chatter": 0.03}]
    a = study("pid-generous", [(0, "COMPLETE", sc), (1, "PRUNED", sc[:1]), (2, "COMPLETE", sc[:1])])
    pts = tune.pareto_points([a])
    # the mean over the scored scenarios of r and c, complete trials only
    assert pts["studies"] == {"pid-generous": [[0, pytest.approx(0.2), pytest.approx(0.02)], [2, 0.1, 0.01]]}
    b = study("pid-puma", [(0, "COMPLETE", sc)])
    merged = tune.pareto_points([b], old=pts)
    assert list(merged["studies"]) == ["pid-generous", "pid-puma"]
    assert tune.pareto_points([study("pid-generous", [])], old=merged)["studies"]["pid-generous"] == []
    assert tune.pareto_figure(merged, tmp_path / "p.png").stat().st_size > 0
