"""EpisodeResult you can keep (issue 16, item 3): save/load bit for bit, to_dataframe, plot,
and ``puma560 run --save-trajectory``."""

from __future__ import annotations

import copy
import dataclasses
import functools
import json
import sys

import gymnasium as gym
import numpy as np
import pytest

from puma560 import controllers
from puma560 import envs  # noqa: F401 - registers the ids
from puma560.benchmarks.cli import main as cli_main
from puma560.benchmarks.evaluate import EpisodeResult, evaluate


@functools.lru_cache(maxsize=1)
def _cached_result():
    env = gym.make("Puma560Fault-v0", duration=0.3, faults=[{"type": "gain", "joint": 2, "value": 0.3, "onset": 0.1}])
    res = evaluate(controllers.make_controller("afismc_do", env), env, seed=3)
    env.close()
    return res


def _result():
    return copy.deepcopy(_cached_result())


def assert_bit_identical(a: EpisodeResult, b: EpisodeResult) -> None:
    for f in dataclasses.fields(EpisodeResult):
        x, y = getattr(a, f.name), getattr(b, f.name)
        if f.name == "signals":
            assert list(x) == list(y)
            for key in x:
                assert x[key].dtype == y[key].dtype and x[key].shape == y[key].shape
                assert x[key].tobytes() == y[key].tobytes(), key
        elif isinstance(x, np.ndarray):
            assert isinstance(y, np.ndarray) and x.dtype == y.dtype and x.shape == y.shape, f.name
            assert x.tobytes() == y.tobytes(), f.name  # bits: -0.0 and NaN payloads included
        else:
            assert type(x) is type(y) and x == y, f.name


def test_save_load_round_trip_bit_for_bit(tmp_path):
    res = _result()
    assert res.signals and res.applied_torque is not None and res.fault_active.any()
    res.q[0, 0] = -0.0  # bits that == would not see
    res.signals["u"] = res.tau.copy()
    res.signals["u"][1, 1] = np.nan
    path = res.save(tmp_path / "ep.npz")
    back = EpisodeResult.load(path)
    assert_bit_identical(res, back)
    assert np.signbit(back.q[0, 0])
    # the record=False form (None arrays) too
    lean = dataclasses.replace(res, applied_torque=None, fault_torque=None, friction_torque=None,
                               disturbance_torque=None, signals={}, seed=None)
    assert_bit_identical(lean, EpisodeResult.load(lean.save(tmp_path / "lean.npz")))


def test_load_rejects_other_files(tmp_path):
    np.savez(tmp_path / "x.npz", a=np.zeros(3))
    with pytest.raises(ValueError, match="not an EpisodeResult"):
        EpisodeResult.load(tmp_path / "x.npz")


def test_to_dataframe_columns_and_values():
    pytest.importorskip("pandas")
    res = _result()
    df = res.to_dataframe()
    assert df.index.name == "t" and len(df) == res.steps == 300
    np.testing.assert_array_equal(df.index.to_numpy(), res.t)
    for j in range(3):
        np.testing.assert_array_equal(df[f"q_{j + 1}"].to_numpy(), res.q[:, j])
        np.testing.assert_array_equal(df[f"e_{j + 1}"].to_numpy(), res.q[:, j] - res.q_d[:, j])
        np.testing.assert_array_equal(df[f"applied_torque_{j + 1}"].to_numpy(), res.applied_torque[:, j])
        np.testing.assert_array_equal(df[f"disturbance_estimate_{j + 1}"].to_numpy(),
                                      res.signals["disturbance_estimate"][:, j])
    assert df["fault_active_2"].dtype == bool and df["fault_active_2"].iloc[-1] and not df["fault_active_2"].iloc[0]
    np.testing.assert_array_equal(df["reward"].to_numpy(), res.reward)


def test_to_dataframe_without_pandas_says_how_to_get_it(monkeypatch):
    monkeypatch.setitem(sys.modules, "pandas", None)  # import pandas -> ImportError
    with pytest.raises(ImportError, match=r"puma560-ftc\[data\]"):
        _result().to_dataframe()


def test_plot_draws_the_run(tmp_path):
    res = _result()
    fig = res.plot(tmp_path / "ep.png")
    assert (tmp_path / "ep.png").stat().st_size > 10_000
    axes = fig.axes
    assert len(axes) == 3 + len(res.signals)
    assert [ax.get_ylabel() for ax in axes[:3]] == ["position (rad)", "tracking error (rad)", "commanded torque (N m)"]
    q_lines = axes[0].get_lines()
    np.testing.assert_array_equal(q_lines[0].get_ydata(), res.q[:, 0])
    np.testing.assert_array_equal(q_lines[1].get_ydata(), res.q_d[:, 0])
    np.testing.assert_array_equal(axes[1].get_lines()[1].get_ydata(), res.e[:, 1])
    np.testing.assert_array_equal(axes[2].get_lines()[2].get_ydata(), res.tau[:, 2])
    assert axes[-1].get_xlabel() == "t (s)"
    assert len(res.plot(signals=False).axes) == 3


def test_run_save_trajectory(tmp_path):
    out, traj = tmp_path / "r.json", tmp_path / "traj.npz"
    assert cli_main(["run", "--policy", "ctc", "--env", "Puma560Fault-v0", "--duration", "0.2", "--seed", "2",
                     "--out", str(out), "--save-trajectory", str(traj)]) == 0
    obj = json.loads(out.read_text())
    assert obj["trajectory"] == str(traj)
    res = EpisodeResult.load(traj)
    assert res.steps == obj["steps"] == 200 and res.seed == 2 and res.policy_name == "ctc"
    # the trajectory is the run the metrics describe: its RMSE is the reported one
    np.testing.assert_allclose(np.sqrt(np.mean(res.e**2, axis=0)), obj["rmse"], rtol=1e-12)
    env = gym.make("Puma560Fault-v0", duration=0.2)
    again = evaluate(controllers.make_controller("ctc", env), env, seed=2, policy_name="ctc")
    env.close()
    assert again.q.tobytes() == res.q.tobytes() and again.tau.tobytes() == res.tau.tobytes()


def test_round_trip_with_measurement_and_estimated_velocity(tmp_path):
    # the measured readings, the velocity estimate (issue 18) and the action limits (issue 13)
    # are kept by save/load too
    env = gym.make("Puma560Fault-v0", duration=0.05, action_limits="puma", measurement={})
    res = evaluate(controllers.make_controller("ctc", env, velocity="levant"), env, seed=1)
    env.close()
    assert res.q_measured is not None and res.qd_estimate is not None and res.action_limits is not None
    back = EpisodeResult.load(res.save(tmp_path / "m.npz"))
    assert_bit_identical(res, back)
    np.testing.assert_array_equal(back.action_limits, [97.6, 186.4, 89.4])
