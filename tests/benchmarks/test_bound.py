"""The optimal-control bound (issue 17): its dynamics, its scenario, its replay in the env,
and the bound against the controllers.

References: the Robotics Toolbox's Puma560 cases (tests/data/puma560_toolbox.json) and MuJoCo's
own ``mj_fullM``/``qfrc_bias`` for the symbolic dynamics; the env's effect objects
(envs/effects.py, evaluated as the env's step does) for the scenario torques; the MuJoCo env
itself for the replay.
"""

from __future__ import annotations

import json
from pathlib import Path

import mujoco
import numpy as np
import pytest

ca = pytest.importorskip("casadi")

from puma560.benchmarks import bound as B  # noqa: E402
from puma560.benchmarks.cli import main as cli_main  # noqa: E402
from puma560.benchmarks.evaluate import make_env  # noqa: E402
from puma560.envs.model import load_model  # noqa: E402

BOUNDS = Path(__file__).resolve().parents[2] / "benchmarks" / "bounds"
TABLE_I = ["ctc", "pid", "nftsmc", "afismc_do", "ismc", "fismc", "fismc_do", "pid_joint"]

# A 1.2 s version of the paper's fault scenario (71) under the PUMA limits: the same faults
# moved to 0.3 s and 0.6 s, so that a solve takes seconds.
SHORT_FAULTS = [
    {"type": "paper_phi1", "joint": 1, "onset": 0.3, "rate": None, "end": None, "scale": 1.0},
    {"type": "gain", "joint": 2, "value": 0.15, "onset": 0.6, "rate": None, "end": None},
    {"type": "gain", "joint": 3, "value": 0.7, "onset": 0.6, "rate": None, "end": None},
]
SHORT = {"action_limits": "puma", "faults": SHORT_FAULTS}


def _mujoco(model, data, q, qd, qdd):
    data.qpos[:] = q
    data.qvel[:] = qd
    mujoco.mj_forward(model, data)
    M = np.zeros((model.nv, model.nv))
    mujoco.mj_fullM(model, data, M)
    return M @ qdd + data.qfrc_bias


@pytest.mark.parametrize("joints", [3, 6])
def test_symbolic_dynamics_equal_mujoco_at_random_states(joints):
    """tau = M qdd + C qd + g of rne_function against MuJoCo's M (with the armature) and bias."""
    m = load_model(joints, joint_limits=False)
    d = mujoco.MjData(m)
    rne = B.rne_function(m)
    rng = np.random.default_rng(17)
    for _ in range(20):
        q, qd, qdd = rng.uniform(-3, 3, joints), rng.uniform(-2, 2, joints), rng.uniform(-5, 5, joints)
        ref = _mujoco(m, d, q, qd, qdd)
        got = np.asarray(rne(q, qd, qdd)).ravel()
        np.testing.assert_allclose(got, ref, rtol=1e-9, atol=1e-9 * np.abs(ref).max())


def test_symbolic_dynamics_equal_the_toolbox_cases(toolbox):
    """M(q), g(q), h(q, qd) of the toolbox (roboticstoolbox-python 1.5.0), to 1e-6 of the largest entry
    (the model's documented adjustments stay inside it: tests/envs/test_dynamics.py)."""
    m = load_model(6, joint_limits=False)
    rne = B.rne_function(m)
    z = np.zeros(6)
    for case in toolbox["cases"]:
        q, qd = np.array(case["q"]), np.array(case["qd"])
        g = np.asarray(rne(q, z, z)).ravel()
        h = np.asarray(rne(q, qd, z)).ravel()
        M = np.column_stack([np.asarray(rne(q, z, e)).ravel() - g for e in np.eye(6)])
        for got, key in ((M, "M"), (g, "g"), (h, "h")):
            ref = np.asarray(case[key])
            np.testing.assert_allclose(got, ref, atol=1e-6 * np.abs(ref).max(), err_msg=f"{key} at {case['name']}")


def test_plant_torque_equals_the_env_effects():
    """plant_torque (symbolic) = the env's faults applied to u plus friction and load, as its step
    evaluates them, before and after each fault onset of (71)."""
    env = make_env("Puma560Fault-v0", {"action_limits": "puma"})
    base = env.unwrapped
    t, q, qd, u = ca.SX.sym("t"), ca.SX.sym("q", 3), ca.SX.sym("qd", 3), ca.SX.sym("u", 3)
    f = ca.Function("f", [t, q, qd, u], [B.plant_torque(env, t, q, qd, u)])
    rng = np.random.default_rng(3)
    for tk in (5.0, 19.999, 20.0, 25.0, 30.0, 39.0):
        qk, qdk, uk = rng.uniform(-1, 1, 3), rng.uniform(-1, 1, 3), rng.uniform(-80, 80, 3)
        tau = uk.tolist()
        for fault in base.faults:
            fault.apply(tk, qk.tolist(), qdk.tolist(), tau)
        ext = [0.0] * 3
        base.friction.torque(tk, qk.tolist(), qdk.tolist(), ext)
        for dist in base.disturbances:
            dist.torque(tk, qk.tolist(), qdk.tolist(), ext)
        np.testing.assert_allclose(np.asarray(f(tk, qk, qdk, uk)).ravel(), np.add(tau, ext), rtol=1e-12, atol=1e-10)
    env.close()


def test_unsupported_effect_is_a_clear_error(capsys):
    kwargs = {"faults": [{"type": "stuck", "joint": 2, "onset": 0.1}]}
    with pytest.raises(ValueError, match="stuck"):
        B.solve_bound("Puma560-v0", kwargs, duration=0.2)
    assert cli_main(["bound", "--env", "Puma560-v0", "--env-kwargs", json.dumps(kwargs), "--duration", "0.2"]) == 2
    assert "not supported" in capsys.readouterr().err
    assert cli_main(["bound", "--env", "Puma560-v0", "--dt", "0.0015", "--duration", "0.3"]) == 2
    for flag in ("--ipopt-options", "--fine-ipopt-options"):
        assert cli_main(["bound", "--env", "Puma560-v0", "--duration", "0.2", flag, "[1]"]) == 2
        assert cli_main(["bound", "--env", "Puma560-v0", "--duration", "0.2", flag, "{nope"]) == 2
    with pytest.raises(ValueError, match="fine_ipopt_options"):
        B.solve_bound("Puma560-v0", None, duration=0.2, fine_ipopt_options=["mu_init"])


@pytest.fixture(scope="module")
def short_bound():
    return B.solve_bound("Puma560Fault-v0", SHORT, duration=1.2, dt=0.01, return_trajectory=True, jit=False)


def test_short_bound_is_positive_and_below_ctc(short_bound):
    """Under the PUMA limits joint 2 keeps 15 % of 186.4 N m after the gain fault: exact tracking is
    infeasible, so the optimum is strictly positive; CTC (the warm start) is not better."""
    b = short_bound
    assert b["solver"]["success"], b["solver"]
    assert b["mse_sum"] > 1e3 * B.NUMERICAL_ZERO and not b["numerically_zero"]
    assert b["solver"]["max_shooting_defect"] < 1e-6
    ctc = np.asarray(b["settings"]["warm_start_run"]["rmse"])
    assert np.sum(ctc**2) >= b["mse_sum"]
    np.testing.assert_allclose(b["mse_mean"] * 3, b["mse_sum"], rtol=1e-12)
    assert b["discretisation"]["objective_rel_change"] < 1e-4


def test_replay_in_the_env_matches_the_solver(short_bound):
    """Issue 17, item 2: the optimal torques run in the MuJoCo env (1 ms semi-implicit Euler) over
    0.1 s segments started on the optimal state end within 2e-3 rad / 5e-3 rad/s of the solver's
    nodes and give the solver's integral of e^2 to 5 % (plus 1e-7 rad^2 s).  Measured: at most
    8e-4 rad, 9e-4 rad/s and 3.4 %.  The difference is the env's semi-implicit Euler at 1 ms
    against RK4 at 10 ms, its effects sampled once per 1 ms step and its error summed at the
    end of each step (a rectangle rule) against the RK4 quadrature."""
    tr = short_bound["trajectory"]
    env = make_env("Puma560Fault-v0", SHORT, duration=1.2)
    F = B._interval_function(env, 1)
    for k0 in (0, 25, 55, 60, 100):  # across the two onsets (0.3 s, 0.6 s)
        K = 10
        seg = B.replay_segment(env, k0 * tr["dt"], tr["q"][k0], tr["qd"][k0], tr["u"][k0 : k0 + K], tr["dt"])
        np.testing.assert_allclose(seg["q"], tr["q"][k0 + 1 : k0 + K + 1], atol=2e-3)
        np.testing.assert_allclose(seg["qd"], tr["qd"][k0 + 1 : k0 + K + 1], atol=5e-3)
        solver_sq = sum(np.asarray(F(np.r_[tr["q"][k], tr["qd"][k]], tr["u"][k], k * tr["dt"], tr["dt"])[1]).ravel()
                        for k in range(k0, k0 + K))
        np.testing.assert_allclose(seg["sq_error"], solver_sq, rtol=5e-2, atol=1e-7)
    env.close()


def test_coarse_continuation_reaches_the_same_optimum(short_bound):
    """The fine solve's options change only the path, not the problem: after the 40 ms solve (its
    torques repeated, its nodes integrated on 10 ms), a 10 ms solve with a small monotone barrier
    converges to a local optimum no worse than the default path's (adaptive barrier from IPOPT's
    mu_init 0.1).  Measured: 0.1 % lower, a different local minimum (the optimum is local)."""
    b = B.solve_bound("Puma560Fault-v0", SHORT, duration=1.2, dt=0.01, jit=False, coarse_dt=0.04,
                      fine_ipopt_options={"mu_strategy": "monotone", "mu_init": 1e-5})
    assert b["solver"]["success"], b["solver"]
    assert [s["dt"] for s in b["solver"]["stages"]] == [0.04, 0.01]
    assert b["settings"]["fine_ipopt_options"] == {"mu_strategy": "monotone", "mu_init": 1e-5}
    assert b["mse_sum"] > 1e3 * B.NUMERICAL_ZERO and b["solver"]["max_shooting_defect"] < 1e-6
    assert b["mse_sum"] <= short_bound["mse_sum"] * (1 + 1e-4), (b["mse_sum"], short_bound["mse_sum"])


def test_fine_proximal_solve_is_no_worse_than_the_coarse_one():
    """--fine-proximal adds rho * mean ((u - u_coarse) / limit)^2 to the fine solve's objective: the coarse
    torques (repeated) are feasible for it at zero proximal cost, so its optimum's tracking error is at most
    the coarse solution's (integrated on the fine grid), and the reported error is the tracking error alone."""
    b = B.solve_bound("Puma560Fault-v0", SHORT, duration=1.2, dt=0.01, jit=False, coarse_dt=0.04,
                      fine_proximal=1e-2, fine_ipopt_options={"mu_strategy": "monotone", "mu_init": 1e-6})
    assert b["solver"]["success"], b["solver"]
    assert b["settings"]["fine_proximal"] == 1e-2 and b["solver"]["max_shooting_defect"] < 1e-6
    coarse = b["solver"]["stages"][0]["objective"]
    # (the coarse torques on the 10 ms RK4 grid differ from the 40 ms grid's integral by the RK4 error only)
    assert b["objective"] <= coarse * (1 + 1e-3), (b["objective"], coarse)
    np.testing.assert_allclose(b["mse_sum"], b["objective"] / 1.2, rtol=1e-12)
    with pytest.raises(ValueError, match="fine_proximal"):
        B.solve_bound("Puma560-v0", None, duration=0.2, fine_proximal=-1.0)


def test_generous_limits_give_a_numerically_zero_bound():
    """With the generous limits (10x PUMA) the faulted plant can still be tracked exactly: ~0."""
    b = B.solve_bound("Puma560Fault-v0", {"faults": SHORT_FAULTS}, duration=1.2, dt=0.01, jit=False)
    assert b["solver"]["success"] and b["numerically_zero"], b["mse_sum"]
    lines = B.render_bound_rows(b, {"ctc": [1e-3, 1e-3, 1e-3]})
    assert "about 0 (exact tracking feasible" in lines[0] and B.bound_ratio([1e-3] * 3, b) is None


def test_render_bound_rows_shows_ratios(short_bound):
    e = np.array([0.1, 0.5, 0.2])
    lines = B.render_bound_rows(short_bound, {"pid": e})
    ratio = float(np.sum(e**2) / short_bound["mse_sum"])
    assert any(line.startswith("| **bound** |") for line in lines)
    assert any(line.startswith("| pid |") and f"{ratio:.2f}" in line for line in lines)


def test_report_section_matches_rows_by_env_limits_and_duration(short_bound):
    b = dict(short_bound, env_kwargs={"action_limits": "puma"})
    rows = [{"scenario": "fault", "env_id": "Puma560Fault-v0", "policy": "ctc", "params": "paper", "duration_s": 1.2,
             "rmse": [0.1, 0.2, 0.3], "actuator_limits": "puma", "diverged": False},
            {"scenario": "fault", "env_id": "Puma560Fault-v0", "policy": "pid", "params": "paper", "duration_s": 1.2,
             "rmse": [0.1, 0.2, 0.3], "diverged": False}]  # generous (no actuator_limits): no bound for it
    lines = B.render_bound_section(rows, [b])
    assert any(line.startswith("| ctc |") for line in lines) and not any(line.startswith("| pid |") for line in lines)
    rows[0]["duration_s"] = 5.0
    assert any("No run of this report matches" in line for line in B.render_bound_section(rows, [b]))


@pytest.mark.slow
def test_compiled_and_virtual_machine_solves_agree(short_bound):
    """The C-compiled interval function (jit) is the same function: same optimum to rounding."""
    b = B.solve_bound("Puma560Fault-v0", SHORT, duration=1.2, dt=0.01, jit=True)
    assert b["settings"]["jit"] and not short_bound["settings"]["jit"]
    np.testing.assert_allclose(b["mse_sum"], short_bound["mse_sum"], rtol=1e-6)


def _committed(mode):
    path = BOUNDS / f"Puma560Fault-v0_{mode}.json"
    if not path.exists():  # written by `puma560 bound ... --out` (see the module docstring of benchmarks.bound)
        pytest.skip(f"{path.name} not committed yet: puma560 bound --env Puma560Fault-v0 --env-kwargs "
                    f"'{{\"action_limits\": \"{mode}\"}}' --out benchmarks/bounds/{path.name}")
    return json.loads(path.read_text())


@pytest.mark.slow
def test_committed_bound_is_below_every_table_i_controller():
    """Done-when of issue 17: the committed 40 s bound (Puma560Fault-v0, PUMA limits, its solver settings
    recorded in the file) is strictly positive and at most every Table I controller's sum over joints of
    the mean-square error in the same scenario, each controller run live now (their anti-windup may
    change: nothing of theirs is hard-coded here).  The committed trajectory is admissible: its
    multiple-shooting defect is below 1e-4 (rad, rad/s), whatever IPOPT's final status."""
    from puma560.benchmarks.run import run_one

    b = _committed("puma")
    assert b["env"] == "Puma560Fault-v0" and b["env_kwargs"] == {"action_limits": "puma"} and b["duration"] == 40.0
    assert b["settings"]["dt"] <= 0.01 and b["solver"]["tol"] <= 1e-6 and b["solver"]["max_shooting_defect"] < 1e-4
    assert b["mse_sum"] > 1e3 * B.NUMERICAL_ZERO and not b["numerically_zero"]
    for name in TABLE_I:
        r = run_one(name, "Puma560Fault-v0", env_kwargs={"action_limits": "puma"})
        mse = float(np.sum(np.square(r["rmse"])))
        assert mse >= b["mse_sum"], (name, mse, b["mse_sum"])


def test_committed_generous_bound_is_numerically_zero():
    """Under the generous limits (10x PUMA) exact tracking of (70) is feasible through the faults (71)."""
    b = _committed("generous")
    assert b["duration"] == 40.0 and b["settings"]["dt"] <= 0.01 and b["solver"]["success"]
    assert b["numerically_zero"] and b["mse_sum"] < B.NUMERICAL_ZERO


def test_normal_scenario_is_exactly_trackable_under_the_puma_limits():
    """README's claim for Puma560-v0 under the PUMA limits: the torque that makes q follow (70) exactly,
    M(q_d) qdd_d + C qd_d + g minus friction (68) and load (69) (no faults), stays within the rated
    torques at every 1 ms sample of the 40 s, so the bound there is about 0.  Measured: at most
    4.9, 49.0, 14.6 N m against 97.6, 186.4, 89.4 N m.  Under (71) the same torque leaves the limits
    (joint 2 needs ~299 N m commanded after its 85 % loss), which is why that bound is positive."""
    peaks = {}
    for env_id in ("Puma560-v0", "Puma560Fault-v0"):
        env = make_env(env_id, {"action_limits": "puma"})
        base = env.unwrapped
        t, u = ca.SX.sym("t"), ca.SX.sym("u", 3)
        qd_ = B._reference_sx(env, t)
        vd_ = ca.jacobian(qd_, t)
        ad_ = ca.jacobian(vd_, t)
        plant = B.plant_torque(env, t, qd_, vd_, u)
        A, b = ca.jacobian(plant, u), ca.substitute(plant, u, ca.SX.zeros(3))
        u_id = ca.solve(A, B.rne_function(base.model)(qd_, vd_, ad_) - b)
        f = ca.Function("u_id", [t], [u_id]).map(40001)
        peaks[env_id] = np.abs(np.asarray(f(np.linspace(0.0, 40.0, 40001)[None, :]))).max(axis=1)
        lim = np.asarray(base.action_limits)
        env.close()
    assert np.all(peaks["Puma560-v0"] < lim), peaks
    np.testing.assert_allclose(peaks["Puma560-v0"], [4.85, 48.99, 14.60], atol=0.01)
    assert peaks["Puma560Fault-v0"][1] > lim[1]


def test_report_section_says_about_zero_once_per_scenario_and_mode():
    """A numerically zero bound (the committed generous one) gives one 'about 0' line for its scenario and
    mode, not a ratio (a division by ~0) nor one copy per parameter set."""
    b = json.loads((BOUNDS / "Puma560Fault-v0_generous.json").read_text())
    rows = [{"scenario": "fault", "env_id": "Puma560Fault-v0", "policy": p, "params": ps, "duration_s": 40.0,
             "rmse": [0.01, 0.02, 0.03], "diverged": False} for p in ("ctc", "pid") for ps in ("paper", "tuned")]
    lines = B.render_bound_section(rows, [b])
    assert sum("about 0 (exact tracking feasible" in line for line in lines) == 1
    assert not any(line.startswith("| ctc |") or "ratio to bound" in line for line in lines)


def test_the_plain_command_has_the_settings_of_the_committed_puma_bound():
    """`puma560 bound --env Puma560Fault-v0 --env-kwargs '{"action_limits": "puma"}'` (issue 17's
    command, no further options) must solve the problem the committed file records: its
    command-line defaults are that file's solver settings (rerun here, it gave the same
    mse_sum to the last digit in 3.2 min; README, bound section)."""
    import argparse

    committed = json.loads((BOUNDS / "Puma560Fault-v0_puma.json").read_text())["settings"]
    parser = argparse.ArgumentParser()
    B.add_arguments(parser)
    args = parser.parse_args(["--env", "Puma560Fault-v0"])
    assert args.dt == committed["dt"] and args.coarse_dt == committed["coarse_dt"]
    assert args.coarse_max_iter == committed["coarse_max_iter"]
    assert args.fine_proximal == committed["fine_proximal"]
    assert json.loads(args.fine_ipopt_options) == committed["fine_ipopt_options"]
    assert args.mu_strategy == committed["mu_strategy"] and args.warm_start == committed["warm_start"]
    assert args.regularisation == committed["regularisation"]
