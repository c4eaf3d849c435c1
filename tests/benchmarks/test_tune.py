"""The equal-budget gain search of ``puma560 tune`` (benchmarks/tune.py)."""

import json
import math

import numpy as np
import pytest

from puma560 import controllers
from puma560.benchmarks import tune


@pytest.mark.parametrize("name", sorted(tune.SEARCH_SPACE))
def test_candidates_start_from_paper_and_stay_in_range(name):
    cands = tune.candidates(name, 12, seed=0)
    assert len(cands) == 12
    paper = tune._paper_values(name)
    assert cands[0] == paper  # candidate 0 is Table I (or the documented default)
    for cand in cands[1:]:
        assert set(cand) == set(tune.SEARCH_SPACE[name])
        for key, value in cand.items():
            lo = max(paper[key] / tune.RANGE_FACTOR, tune.FLOORS.get(key, 0.0))
            hi = paper[key] * tune.RANGE_FACTOR
            assert lo * (1 - 1e-12) <= value <= hi * (1 + 1e-12), (key, value)
    # the same seed gives the same search; another seed another one
    assert tune.candidates(name, 12, seed=0) == cands
    assert tune.candidates(name, 12, seed=1) != cands


def test_pid_candidates_keep_the_closed_loop_hurwitz():
    # s^3 + Kd s^2 + Kp s + Ki is Hurwitz iff Kd Kp > Ki (Routh), for PID in computed-torque form
    for cand in tune.candidates("pid", 40, seed=3)[1:]:
        assert cand["Ki"] < cand["Kp"] * cand["Kd"]


def test_training_scenarios_are_seeded_and_not_the_evaluation_scenario():
    a = tune.training_scenarios(4, seed=1, duration=15.0)
    assert a == tune.training_scenarios(4, seed=1, duration=15.0)
    assert a != tune.training_scenarios(4, seed=2, duration=15.0)
    from puma560 import envs

    paper = envs.paper_faults()
    assert all(s["faults"] != paper for s in a)


def test_unknown_controller_is_rejected():
    with pytest.raises(ValueError, match="Available"):
        tune.tune(["nope"], trials=1, n_scenarios=1, duration=0.1, workers=1, progress=False)


def test_small_tune_writes_a_file_make_controller_loads(tmp_path, monkeypatch):
    result = tune.tune(["ctc"], trials=3, n_scenarios=1, duration=0.5, seed=0, workers=1, progress=False)
    log = result["_meta"]["log"]["ctc"]
    objectives = [c["objective_rad"] for c in log["candidates"]]
    for c in log["candidates"]:  # the objective is the geometric mean over the scenarios
        assert c["objective_rad"] == pytest.approx(math.exp(np.mean(np.log(c["per_scenario_rad"]))), rel=1e-12)
    assert log["best_objective_rad"] == min(objectives)
    assert result["ctc"] == log["candidates"][int(np.argmin(objectives))]["params"]
    assert all(math.isfinite(x) for x in objectives)
    path = tmp_path / "tuned_params.json"
    from puma560.benchmarks.io import atomic_write_json

    atomic_write_json(path, result)
    monkeypatch.setattr(controllers, "TUNED_PARAMS_PATH", path)
    ctrl = controllers.make_controller("ctc", None, params="tuned", active_joints=3, control_dt=1e-3)
    assert np.allclose(ctrl.params["Kp"], result["ctc"]["Kp"])
    assert json.loads(path.read_text())["_meta"]["trials_per_controller"] == 3


def test_local_candidates_stay_in_range_and_are_seeded():
    centre = tune.candidates("afismc_do", 5, seed=0)[3]
    local = tune.local_candidates("afismc_do", centre, 20, seed=0)
    paper = tune._paper_values("afismc_do")
    assert local == tune.local_candidates("afismc_do", centre, 20, seed=0)
    for cand in local:
        for key, value in cand.items():
            assert max(paper[key] / tune.RANGE_FACTOR, tune.FLOORS.get(key, 0.0)) <= value <= paper[key] * tune.RANGE_FACTOR
    assert local != [centre] * 20


def test_every_candidate_is_a_valid_controller():
    # the search never proposes what the law itself rejects, e.g. (40): lambda_min(K_o) > 1/2
    for name in tune.SEARCH_SPACE:
        cands = tune.candidates(name, 30, seed=0)
        cands += tune.local_candidates(name, min(cands, key=lambda c: sum(c.values())), 30, seed=0)
        for cand in cands:
            controllers.make_controller(name, None, params=cand, active_joints=3, control_dt=1e-3)


def test_an_invalid_candidate_scores_as_a_failure():
    scen = tune.training_scenarios(1, seed=1, duration=0.05)[0]
    assert tune._score(("afismc_do", {"K_o": 0.4}, scen, 0.05, 0)) == tune.DIVERGED_PENALTY
