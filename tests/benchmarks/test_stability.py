"""puma560.benchmarks.metrics.stability: analytic signals with known answers, and the two runs of issue 13.

The definition under test is the docstring of :func:`benchmarks.metrics.stability`.
"""

import math
from types import SimpleNamespace

import numpy as np
import pytest

from puma560.benchmarks.metrics import LIMIT_CYCLE_AMPLITUDE_RAD, episode_metrics, stability

DT = 1e-3
F_REF = 0.1  # reference (70) read as cos(pi t / 5): a 10-s period (envs/reference.py)


def _result(e, *, tau=None, diverged=False, limits=(976.0, 1864.0, 894.0)):
    e = np.asarray(e, dtype=float)
    if e.ndim == 1:
        e = e[:, None]
    T, n = e.shape
    t = np.arange(1, T + 1) * DT
    tau = np.zeros((T, n)) if tau is None else np.asarray(tau, dtype=float)
    return SimpleNamespace(t=t, e=e, tau=tau, diverged=diverged, control_dt=DT, fault_active=np.zeros((T, n), bool),
                           env_kwargs={}, action_limits=np.asarray(limits[:n]))


def _t(duration=10.0):
    return np.arange(1, int(round(duration / DT)) + 1) * DT


def test_decaying_error_is_stable():
    t = _t()
    # a damped 2 Hz oscillation, time constant 1 s: over W = [2, 10] s each half shrinks e^4-fold
    s = stability(_result(0.2 * np.exp(-t) * np.sin(2 * np.pi * 2.0 * t)))
    assert s["stable"] is True and s["limit_cycle"] is False and s["stability_reasons"] == []
    assert s["stability_window_s"] == pytest.approx([2.0, 10.0])


def test_growing_error_is_not_stable():
    t = _t()
    # exponential growth at 0.5 1/s: max |e| grows e^2 = 7.4x between the halves of W (> 2x)
    s = stability(_result(1e-3 * np.exp(0.5 * t) * np.sin(2 * np.pi * 2.0 * t)))
    assert s["stable"] is False and "error growing" in s["stability_reasons"]
    assert s["error_growth"][0] == pytest.approx(math.exp(0.5 * 4.0), rel=0.05)


def test_sustained_2hz_sine_is_a_limit_cycle():
    t = _t()
    A = 0.05  # 5x the threshold
    e = np.column_stack([A * np.sin(2 * np.pi * 2.0 * t), 1e-4 * np.sin(2 * np.pi * F_REF * t)])
    s = stability(_result(e))
    assert s["limit_cycle"] is True and s["stable"] is False and s["limit_cycle_joints"] == [1]
    # sqrt(2) x RMS of A sin = A; the forced-line regression and the finite band-pass take a few %
    assert s["limit_cycle_amplitude"][0] == pytest.approx(A, rel=0.1)
    assert s["limit_cycle_frequency_hz"][0] == pytest.approx(2.0, abs=0.03)


def test_sine_below_threshold_is_not_a_limit_cycle():
    t = _t()
    s = stability(_result(0.5 * LIMIT_CYCLE_AMPLITUDE_RAD * np.sin(2 * np.pi * 2.0 * t)))
    assert s["limit_cycle"] is False and s["stable"] is True


def test_forced_error_at_the_reference_and_load_frequencies_is_not_a_limit_cycle():
    t = _t()
    # a large error at the reference frequency, its 3rd harmonic and the load's lines (69)
    e = (0.3 * np.sin(2 * np.pi * F_REF * t + 0.4) + 0.05 * np.cos(2 * np.pi * 3 * F_REF * t)
         + 0.04 * np.sin(t) + 0.03 * np.cos(2.0 * t))
    s = stability(_result(e))
    assert s["limit_cycle"] is False and s["stable"] is True
    assert s["limit_cycle_amplitude"][0] < 1e-3
    # the same 3rd harmonic is a limit cycle if the reference were not known to force it
    lone = 0.05 * np.cos(2 * np.pi * 3 * F_REF * t)
    assert stability(_result(lone))["limit_cycle"] is False
    # a caller-declared forcing line (e.g. a sine disturbance at 2 Hz) is not a limit cycle either
    sine = 0.05 * np.sin(2 * np.pi * 2.0 * t)
    assert stability(_result(sine), forcing_hz=[2.0])["limit_cycle"] is False


def test_error_above_bound_and_short_window():
    t = _t()
    s = stability(_result(1.5 + 0.0 * t))
    assert s["stable"] is False and s["stability_reasons"] == ["error above bound"]
    short = stability(_result(np.zeros(1000)))  # 1 s < 2 s: not evaluated
    assert short["stable"] is None and short["limit_cycle"] is None


def test_torque_facts_do_not_decide_stability():
    t = _t()
    tau = np.column_stack([np.full(t.size, 100.0), np.where(t > 5, 186.4, 0.0), np.zeros(t.size)])
    s = stability(_result(np.zeros((t.size, 3)), tau=tau, limits=(976.0, 186.4, 894.0)))
    assert s["stable"] is True  # beyond the rated 97.6 N m on joint 1, still stable
    assert s["over_rating"] is True and s["peak_torque"] == pytest.approx([100.0, 186.4, 0.0])
    assert s["saturation_fraction"] == pytest.approx([0.0, 0.5, 0.0], abs=1e-3)


def test_rmse_windows_by_hand():
    t = _t()
    e = np.where(t < 2.0, 1e-3, np.where(t < 6.0, 2e-3, 4e-3))
    w = stability(_result(e), fault_onsets=[2.0, 6.0])["rmse_windows"]
    assert w["pre_onset"] == pytest.approx([1e-3]) and w["between_onsets"] == pytest.approx([2e-3])
    assert w["post_onset"] == pytest.approx([4e-3]) and w["last_5s"][0] == pytest.approx(math.sqrt((1 * 4 + 4 * 16) / 5) * 1e-3, rel=1e-3)
    w0 = stability(_result(e))["rmse_windows"]
    assert w0["between_onsets"] is None and w0["post_onset"] is None


def test_divergence_before_any_sample_gives_nan_rmse_not_zero():
    from puma560.benchmarks.evaluate import EpisodeResult

    n = 3
    z = np.zeros((1, n))
    # the env repeats the last finite observation on the diverged step (error 0 at t = 0)
    res = EpisodeResult(t=np.array([DT]), q=z, qd=z, q_d=z, qd_d=z, tau=z, applied_torque=z, fault_torque=z,
                        friction_torque=z, disturbance_torque=z, fault_profile=z, fault_active=z > 0, signals={},
                        q_initial=np.zeros(n), qd_initial=np.zeros(n), reward=np.zeros(1), diverged=True, steps=1,
                        control_dt=DT, wall_s=0.0, policy_name="x", env_id="y")
    m = episode_metrics(res)
    assert math.isnan(m["rmse_mean"]) and all(math.isnan(x) for x in m["rmse"])
    assert m["stable"] is False and m["stability_reasons"] == ["diverged"]
    from puma560.benchmarks.io import to_jsonable

    assert to_jsonable(m)["rmse_mean"] is None  # null in JSON, never 0


@pytest.mark.slow
def test_tuned_afismc_do_under_71_is_a_limit_cycle():
    # issue 13: today's tuned gains under (71) oscillate at about 2 Hz, 0.18-0.25 rad on joint 2
    from puma560.benchmarks.run import run_one

    kw = {"lam": 34.507, "K1": 27.867, "K2": 8.1031, "K_o": 16.316, "mu1": 16.166, "v0": 1.0150}
    obj = run_one("afismc_do", "Puma560Fault-v0", policy_kwargs=kw, seed=0)
    assert obj["diverged"] is False
    assert obj["stable"] is False and obj["limit_cycle"] is True and 2 in obj["limit_cycle_joints"]
    assert 0.15 <= obj["limit_cycle_amplitude"][1] <= 0.25
    assert 1.7 <= obj["limit_cycle_frequency_hz"][1] <= 2.3
    assert obj["over_rating"] is True and obj["peak_torque"][1] > 1000.0


@pytest.mark.slow
def test_ctc_table_i_normal_operation_is_stable():
    from puma560.benchmarks.run import run_one

    obj = run_one("ctc", "Puma560-v0", seed=0, duration=12.0)
    assert obj["stable"] is True and obj["limit_cycle"] is False and obj["over_rating"] is False
