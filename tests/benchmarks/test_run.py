"""puma560 run: one episode as one JSON object, custom fault specs, bad input."""

import json

import numpy as np
import pytest

from puma560.benchmarks.cli import main as cli_main
from puma560.benchmarks.run import run_one

FIELDS = {"policy", "params", "env", "env_kwargs", "seed", "duration", "rmse", "max_abs_error", "rms_torque",
          "chattering", "diverged", "wall_s"}


def test_custom_fault_spec_through_the_cli(tmp_path):
    spec = {"faults": [{"type": "gain", "joint": 2, "value": 0.3, "onset": 0.25}]}
    out = tmp_path / "r.json"
    assert cli_main(["run", "--policy", "ctc", "--env", "Puma560-v0", "--env-kwargs", json.dumps(spec),
                     "--duration", "0.5", "--seed", "1", "--out", str(out)]) == 0
    obj = json.loads(out.read_text())
    assert FIELDS <= set(obj)
    assert obj["policy"] == "ctc" and obj["params"] == "paper" and obj["env"] == "Puma560-v0" and obj["seed"] == 1
    assert obj["env_kwargs"] == spec and obj["duration"] == 0.5 and obj["diverged"] is False
    (fault,) = obj["faults"]
    assert fault["onset_s"] == 0.25 and fault["joints"] == [2]
    # the loss of effectiveness hurts joint 2 after the onset
    assert fault["rmse_after"][1] > 3 * fault["rmse_before"][1]
    # same numbers as the library call without the fault -> different
    clean = run_one("ctc", "Puma560-v0", duration=0.5, seed=1)
    assert clean["faults"] == [] and clean["rmse"][1] < obj["rmse"][1]
    again = run_one("ctc", "Puma560-v0", env_kwargs=spec, duration=0.5, seed=1)
    assert again["rmse"] == obj["rmse"]  # deterministic


def test_stdout_json(capsys):
    assert cli_main(["run", "--policy", "pid", "--env", "Puma560Fault-v0", "--duration", "0.05"]) == 0
    obj = json.loads(capsys.readouterr().out)
    assert FIELDS <= set(obj) and len(obj["rmse"]) == 3 and np.all(np.isfinite(obj["chattering"]))


@pytest.mark.parametrize(
    "argv, message",
    [
        (["--policy", "nope", "--env", "Puma560-v0"], "Available: .*afismc_do"),
        (["--policy", "ctc", "--env", "Nope-v0"], "Unknown env id"),
        (["--policy", "ctc", "--env", "Puma560-v0", "--env-kwargs", '{"duraton": 1}'], "duraton"),
        (["--policy", "ctc", "--env", "Puma560-v0", "--env-kwargs", '{"faults": [{"type": "gain", "joint": 9, "value": 0.5}]}'], "joint"),
        (["--policy", "ctc", "--env", "Puma560-v0", "--env-kwargs", "[1, 2]"], "JSON object"),
        (["--policy", "ctc", "--env", "Puma560-v0", "--env-kwargs", "{bad"], "JSON object"),
        (["--policy", "ctc", "--env", "Puma560-v0", "--params", "best"], "params"),
        # --policy-kwargs: validated by make_controller (unknown field, bad value), JSON object only
        (["--policy", "afismc_do", "--env", "Puma560-v0", "--policy-kwargs", '{"K_q": 3}'], "Unknown parameter.*K_q.*Allowed"),
        (["--policy", "afismc_do", "--env", "Puma560-v0", "--policy-kwargs", '{"K_o": "x"}'], "K_o must be"),
        (["--policy", "afismc_do", "--env", "Puma560-v0", "--policy-kwargs", "[1]"], "JSON object"),
        (["--policy", "afismc_do", "--env", "Puma560-v0", "--policy-kwargs", "{bad"], "JSON object"),
        (["--policy", "td3_residual_pid", "--env", "Puma560-v0", "--policy-kwargs", '{"Kp": 1}'], "controllers only"),
    ],
)
def test_bad_input(argv, message, capsys, tmp_path):
    out = tmp_path / "x.json"
    assert cli_main(["run", *argv, "--duration", "0.01", "--out", str(out)]) == 2
    import re

    assert re.search(message, capsys.readouterr().err)
    assert not out.exists()


def test_policy_kwargs_override_and_are_recorded(tmp_path):
    out = tmp_path / "r.json"
    assert cli_main(["run", "--policy", "afismc_do", "--params", "tuned", "--env", "Puma560-v0", "--duration", "0.05",
                     "--policy-kwargs", '{"K_o": 50}', "--out", str(out)]) == 0
    obj = json.loads(out.read_text())
    assert obj["policy_kwargs"] == {"K_o": 50} and obj["params"] == "tuned"
    # K_o replaced on top of the tuned set, the tuned lam kept
    np.testing.assert_allclose(np.diag(obj["parameters"]["K_o"]), [50.0] * 3)
    from puma560 import controllers

    tuned = controllers.make_controller("afismc_do", None, params="tuned", active_joints=3, control_dt=1e-3)
    np.testing.assert_allclose(obj["parameters"]["lam"], np.asarray(tuned.params["lam"]).tolist())
    for key in ("stable", "limit_cycle", "peak_torque", "saturation_fraction", "over_rating", "rmse_windows"):
        assert key in obj


def test_measurement_and_velocity_estimator_through_the_cli(capsys):
    # the acceptance command of issue 18 (short): encoder-only measurement, Levant's differentiator
    assert cli_main(["run", "--env", "Puma560Fault-v0", "--env-kwargs", '{"measurement": {}}', "--policy", "afismc_do",
                     "--policy-kwargs", '{"velocity": "levant"}', "--duration", "0.3"]) == 0
    obj = json.loads(capsys.readouterr().out)
    assert obj["policy_kwargs"] == {"velocity": "levant"} and obj["env_kwargs"] == {"measurement": {}}
    v = np.array(obj["velocity_rmse"])
    # the estimate starts at 0 while joint 2 moves at -0.63 rad/s, then converges:
    # an RMSE above 0 and well below the reference speed
    assert v.shape == (3,) and np.all(v > 0) and np.all(v < 0.2)
    assert len(obj["rmse"]) == 3 and obj["diverged"] is False
    # full state: nothing estimated, null
    assert run_one("ctc", "Puma560-v0", duration=0.05)["velocity_rmse"] is None


@pytest.mark.parametrize("args, match", [
    (["--policy-kwargs", "[1]"], "--policy-kwargs must be a JSON object"),
    (["--policy-kwargs", '{"velocity": "magic"}'], "velocity must be one of"),
    (["--env-kwargs", '{"measurement": {}}'], "measures no velocity"),
])
def test_bad_measurement_cli_input_exits_2(args, match, capsys):
    assert cli_main(["run", "--env", "Puma560Fault-v0", "--policy", "ctc", "--duration", "0.01", *args]) == 2
    assert match in capsys.readouterr().err


def test_per_policy_kwargs_and_save_trajectory_checked_first(tmp_path, capsys):
    # --policy-kwargs in its per-policy form ({"policy": {...}}), as in every command
    out = tmp_path / "r.json"
    assert cli_main(["run", "--policy", "afismc_do", "--env", "Puma560-v0", "--duration", "0.02",
                     "--policy-kwargs", '{"afismc_do": {"K_o": 40}}', "--out", str(out)]) == 0
    np.testing.assert_allclose(np.diag(json.loads(out.read_text())["parameters"]["K_o"]), [40.0] * 3)
    # a --save-trajectory that cannot be written is refused before the episode runs (exit 2)
    assert cli_main(["run", "--policy", "ctc", "--env", "Puma560-v0", "--duration", "0.02",
                     "--save-trajectory", str(tmp_path)]) == 2
    assert "--save-trajectory" in capsys.readouterr().err
