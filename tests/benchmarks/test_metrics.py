"""benchmarks.metrics against hand-computed values (definitions in the module docstring)."""

import math

import numpy as np
import pytest

from puma560.benchmarks.evaluate import EpisodeResult
from puma560.benchmarks.metrics import (
    chattering,
    detect_fault_onsets,
    episode_metrics,
    max_abs_error,
    recovery_band,
    recovery_time,
    rms_torque,
    rmse,
)

E = np.array([[1.0, 2.0], [-1.0, 0.0], [1.0, -2.0], [-1.0, 0.0]])


def test_rmse_max_and_torque_by_hand():
    # joint 1: sqrt((1+1+1+1)/4) = 1; joint 2: sqrt((4+0+4+0)/4) = sqrt(2)
    np.testing.assert_allclose(rmse(E), [1.0, math.sqrt(2.0)], rtol=0, atol=1e-15)
    np.testing.assert_array_equal(max_abs_error(E), [1.0, 2.0])
    np.testing.assert_allclose(rms_torque(3.0 * E), [3.0, 3.0 * math.sqrt(2.0)], rtol=1e-15)
    np.testing.assert_allclose(rmse([3.0, 4.0]), [math.sqrt(12.5)])  # 1-D input is one joint


def test_chattering_total_variation_per_second():
    tau = np.array([[0.0], [1.0], [0.0], [1.0]])
    # TV = 3 N m over (4 - 1) * 0.5 s = 1.5 s -> 2 N m/s
    np.testing.assert_allclose(chattering(tau, 0.5), [2.0])
    # A sin(2 pi f t) over whole periods: TV per second = 4 A f (analytic)
    dt, A, f = 1e-4, 3.0, 0.5
    t = np.arange(0.0, 4.0 + dt / 2, dt)
    np.testing.assert_allclose(chattering(A * np.sin(2 * np.pi * f * t), dt), [4 * A * f], rtol=1e-6)
    assert chattering(np.ones((1, 2)), 1e-3).tolist() == [0.0, 0.0]
    with pytest.raises(ValueError, match="dt"):
        chattering(tau, 0.0)


def test_recovery_time_cases():
    t = np.round(np.arange(1, 101) * 0.1, 10)  # 0.1 ... 10.0
    e = np.zeros((100, 3))
    out = (t >= 5.0) & (t < 6.5)
    e[out, 0] = 1.0                     # joint 1 leaves the band at 5 s, back at 6.5 s
    e[t >= 9.0, 2] = 1.0                # joint 3 leaves at 9 s and never returns
    rec = recovery_time(t, e, 5.0, 0.5)
    assert rec[0] == pytest.approx(1.5)
    assert rec[1] == 0.0                # never outside the band
    assert rec[2] == math.inf
    # with the window ending at 8 s, joint 3 is fine
    assert recovery_time(t, e, 5.0, 0.5, end=8.0)[2] == 0.0
    # per-joint band: joint 1 band 2 rad -> never outside
    assert recovery_time(t, e, 5.0, [2.0, 0.5, 0.5])[0] == 0.0
    assert np.all(np.isinf(recovery_time(t, e, 50.0, 0.5)))  # empty window


def test_recovery_band():
    t = np.arange(1, 101) * 0.1
    e = np.zeros((100, 2))
    e[:, 0] = 0.01                       # RMSE 0.01 before the onset -> band 0.02
    e[:, 1] = 1e-5                       # tiny error -> the 1 mrad floor
    np.testing.assert_allclose(recovery_band(t, e, 8.0), [0.02, 1e-3])
    np.testing.assert_allclose(recovery_band(t, e, 8.0, factor=3.0, floor=0.0), [0.03, 3e-5])
    np.testing.assert_allclose(recovery_band(t, e, 0.05), [1e-3, 1e-3])  # no pre-fault sample


def test_detect_fault_onsets():
    # row k = interval [t[k] - 1, t[k]), active flag evaluated at its start
    t = np.arange(1, 11) * 1.0
    act = np.zeros((10, 3), dtype=bool)
    act[3:, 0] = True                   # joint 1 from the interval [3, 4)
    act[6:, 1:] = True                  # joints 2, 3 from [6, 7)
    assert detect_fault_onsets(t, act) == [{"onset_s": 3.0, "joints": [1]}, {"onset_s": 6.0, "joints": [2, 3]}]
    assert detect_fault_onsets(t, act, dt=0.5)[0]["onset_s"] == 3.5
    assert detect_fault_onsets(t, np.zeros((10, 3), bool)) == []


def _result(t, e, tau, active):
    T, n = e.shape
    z = np.zeros((T, n))
    return EpisodeResult(t=t, q=e.copy(), qd=z, q_d=z, qd_d=z, tau=tau, applied_torque=tau, fault_torque=z,
                         friction_torque=z, disturbance_torque=z, fault_profile=active.astype(float), fault_active=active,
                         signals={}, q_initial=np.zeros(n), qd_initial=np.zeros(n), reward=np.zeros(T), diverged=False,
                         steps=T, control_dt=float(t[1] - t[0]), wall_s=0.5, policy_name="x", env_id="y")


def test_episode_metrics_windows_by_hand():
    t = np.arange(1, 11) * 1.0          # 1 ... 10 s, dt = 1 s
    e = np.zeros((10, 1))
    e[:5, 0] = 0.001                    # t = 1..5
    e[5:, 0] = [0.004, 0.002, 0.0005, 0.0005, 0.0005]  # t = 6..10
    tau = np.arange(10.0)[:, None]      # TV 9 over 9 s -> 1 N m/s
    active = (t >= 7)[:, None]          # intervals [6, 7), ... : onset 6 s
    m = episode_metrics(_result(t, e, tau, active))
    assert m["faults"][0]["onset_s"] == 6.0 and m["faults"][0]["joints"] == [1]
    np.testing.assert_allclose(m["faults"][0]["rmse_before"], [0.001])
    np.testing.assert_allclose(m["faults"][0]["rmse_after"], [math.sqrt((16 + 4 + 3 * 0.25) * 1e-6 / 5)])
    # band = max(2 * 0.001, 1e-3) = 0.002: the last sample outside is t = 6 (0.004; 0.002 is on the band)
    np.testing.assert_allclose(m["faults"][0]["band"], [0.002])
    assert m["faults"][0]["recovery_s"] == [1.0]
    np.testing.assert_allclose(m["chattering"], [1.0])
    np.testing.assert_allclose(m["rms_torque"], [math.sqrt(np.mean(np.arange(10.0) ** 2))])
    assert m["rmse_mean"] == pytest.approx(m["rmse"][0])
    assert m["diverged"] is False and m["steps"] == 10 and m["duration_s"] == 10.0 and m["wall_s"] == 0.5
    # explicit onsets (e.g. the paper's times on the normal scenario)
    m2 = episode_metrics(_result(t, e, tau, np.zeros((10, 1), bool)), fault_onsets=[3.0, 6.0])
    assert [f["onset_s"] for f in m2["faults"]] == [3.0, 6.0]
    np.testing.assert_allclose(m2["faults"][0]["rmse_after"], [0.001])  # t = 3, 4, 5
    assert m2["faults"][1]["window_end_s"] == 10.0


def test_bad_input():
    with pytest.raises(ValueError, match="empty"):
        rmse(np.zeros((0, 3)))
    with pytest.raises(ValueError, match="shape"):
        rmse(np.zeros((2, 2, 2)))
    with pytest.raises(ValueError, match="t must have shape"):
        recovery_time(np.arange(3.0), np.zeros((4, 1)), 1.0, 0.1)
