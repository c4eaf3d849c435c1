"""Controller laws: analytic cases, the predict contract, parameters (issue 3)."""

import json
import math

import gymnasium as gym
import numpy as np
import pytest
from oracles import FamilyReference

from puma560 import controllers
from puma560.controllers import nftsmc

NAMES = controllers.available()
DT = 1e-3


def make(name, **kw):
    return controllers.make_controller(name, None, active_joints=3, control_dt=DT, **kw)


def random_obs(rng, batch=None):
    shape = (15,) if batch is None else (batch, 15)
    obs = rng.normal(scale=0.3, size=shape)
    return obs


def test_available():
    assert NAMES == ["pid", "pid_joint", "ctc", "nftsmc", "ismc", "fismc", "fismc_do", "afismc_do"]
    with pytest.raises(ValueError, match="Available"):
        make("lqr")


def test_ctc_perfect_model_error_decays_at_designed_poles():
    # With the nominal model as plant and no disturbance, CTC gives ë + Kd ė + Kp e = 0:
    # poles −5 ± j13.23 (Kp, Kd = 200, 10, Table I).  Check e1(t) against the analytic solution.
    import mujoco

    from _plant import reference
    from puma560.envs.model import load_model

    dt = 1e-4
    m = load_model(3, timestep=dt, joint_limits=False)
    m.opt.integrator = mujoco.mjtIntegrator.mjINT_RK4
    d = mujoco.MjData(m)
    c = controllers.make_controller("ctc", None, active_joints=3, control_dt=dt)
    e0 = np.array([0.02, -0.01, 0.015])
    q0, qd0, _ = reference(0.0)
    d.qpos[:], d.qvel[:] = q0 + e0, qd0
    wd = math.sqrt(200 - 25)
    for k in range(int(0.6 / dt)):
        t = k * dt
        qr, qdr, qddr = reference(t)
        e = d.qpos - qr
        analytic = e0 * math.exp(-5 * t) * (math.cos(wd * t) + 5 / wd * math.sin(wd * t))
        np.testing.assert_allclose(e, analytic, atol=2e-3 * np.abs(e0).max())  # ZOH error O(dt)
        d.ctrl[:] = c.predict(np.concatenate([d.qpos, d.qvel, qr, qdr, qddr]))[0]
        mujoco.mj_step(m, d)


def test_nftsmc_surface_derivative_matches_73():
    P = dict(k1=10.0, k2=5.0, lam=1.4, p=9, q=7)
    t = np.linspace(0, 2, 20001)
    h = t[1] - t[0]
    e = 0.05 * np.sin(3 * t) + 0.01  # crosses zero, ė crosses zero too
    ed = 0.15 * np.cos(3 * t)
    edd = -0.45 * np.sin(3 * t)
    sig = nftsmc.surface(e, ed, **P)
    numeric = np.gradient(sig, h)
    analytic = nftsmc.surface_derivative(e, ed, edd, **P)
    # away from the cusps of |e|^{λ−1} and |ė|^{p/q−1} at e = 0, ė = 0 (finite differences fail there)
    ok = (np.abs(e) > 2e-3) & (np.abs(ed) > 2e-3)
    ok[:5] = ok[-5:] = False
    np.testing.assert_allclose(numeric[ok], analytic[ok], atol=1e-4 * np.abs(analytic).max())


def test_nftsmc_sign_keeps_sigma_decreasing():
    # u = u_eq − u_s with u_s = +M (ρ̂+ν) σ/(|σ|+ϱ): on the nominal plant σ̇ has the sign of −σ.
    c = make("nftsmc", rho_hat0=5.0)
    q = np.array([0.1, -0.2, 0.3])
    qd = np.array([0.4, 0.2, -0.3])
    obs = np.concatenate([q, qd, np.zeros(3), np.zeros(3), np.zeros(3)])
    u, _ = c.predict(obs)
    M, b = c.nominal.dynamics(q[None], qd[None])
    qdd = np.linalg.solve(M[0], u - b[0])
    P = c.params
    sig = nftsmc.surface(q, qd, k1=P["k1"], k2=P["k2"], lam=P["lam"], p=P["p"], q=P["q"])
    sigd = nftsmc.surface_derivative(q, qd, qdd, k1=P["k1"], k2=P["k2"], lam=P["lam"], p=P["p"], q=P["q"])
    # the u_eq part cancels the ė terms exactly, leaving −k2 p/q |ė|^{p/q−1} (ρ̂+ν) σ/(|σ|+ϱ)
    r = P["p"] / P["q"]
    expected = -P["k2"] * r * np.abs(qd) ** (r - 1) * (5.0 + P["nu"]) * sig / (np.abs(sig) + P["varrho"])
    np.testing.assert_allclose(sigd, expected, rtol=1e-9)
    assert np.all(sig * sigd < 0)


def test_afismc_do_equals_plain_reference():
    # Unbatched, the compiled step uses the regressor and the reference MuJoCo's nominal model;
    # the batched path is checked in test_afismc_do_batched_regressor_equals_plain (and every
    # law of the family in test_compiled.py).
    c = make("afismc_do")
    ref = FamilyReference(make("afismc_do"))
    rng = np.random.default_rng(3)
    for k in range(60):
        obs = random_obs(rng)
        u, _ = c.predict(obs)
        u_ref = ref.step(obs)
        np.testing.assert_allclose(u, u_ref, rtol=1e-12, atol=1e-11)
        for key in ("sigma", "disturbance_estimate", "fls_output", "u0", "us", "k_s"):
            np.testing.assert_allclose(c.signals[key][0], ref.last[key], rtol=1e-12, atol=1e-11, err_msg=key)


def test_afismc_do_saturated_and_normalised_equals_plain_reference():
    # low limits: most steps saturate some joint; the literal reference applies sat(u) in (42),
    # (34), (25) and the conditional (60) with explicit Λ = M⁻¹ (the compiled step solves M x = ·)
    kw = {"action_limits": [20.0, 40.0, 15.0], "fls_input_scaling": "normalised", "Gamma": 50.0}
    c = make("afismc_do", **kw)
    ref = FamilyReference(make("afismc_do", **kw))
    rng = np.random.default_rng(4)
    n_sat = 0
    for k in range(60):
        obs = random_obs(rng)
        u, _ = c.predict(obs)
        u_ref = ref.step(obs)
        n_sat += int((np.abs(u) > kw["action_limits"]).any())
        np.testing.assert_allclose(u, u_ref, rtol=1e-9, atol=1e-9)
        for key in ("sigma", "disturbance_estimate", "fls_output", "u0", "us", "k_s"):
            np.testing.assert_allclose(c.signals[key][0], ref.last[key], rtol=1e-9, atol=1e-9, err_msg=key)
    assert n_sat > 10
    assert np.abs(c.signals["fls_output"]).max() > 0


@pytest.mark.parametrize("name", NAMES)
def test_batched_equals_unbatched_and_resets(name):
    rng = np.random.default_rng(7)
    batch = 4
    seq = [random_obs(rng, batch) for _ in range(25)]
    cb = make(name)
    singles = [make(name) for _ in range(batch)]
    for k, obs in enumerate(seq):
        start = np.zeros(batch, dtype=bool)
        if k == 12:
            start[2] = True
            singles[2].reset()
        ub, _ = cb.predict(obs, episode_start=start)
        for i in range(batch):
            ui, _ = singles[i].predict(obs[i])
            np.testing.assert_allclose(ub[i], ui, rtol=1e-12, atol=1e-12)
    sig = cb.signals
    assert all(v.shape == (batch, 3) for v in sig.values())


@pytest.mark.parametrize("name", NAMES)
def test_episode_start_resets_state_and_determinism(name):
    rng = np.random.default_rng(11)
    seq = [random_obs(rng, 2) for _ in range(20)]
    c = make(name)
    first = [c.predict(o, episode_start=np.array([k == 0] * 2))[0] for k, o in enumerate(seq)]
    again = [c.predict(o, episode_start=np.array([k == 0] * 2))[0] for k, o in enumerate(seq)]
    np.testing.assert_array_equal(np.array(first), np.array(again))
    other = make(name)
    np.testing.assert_array_equal(np.array(first), np.array([other.predict(o)[0] for o in seq]))
    a, _ = c.predict(seq[0][0])  # batch-size change re-allocates
    assert a.shape == (3,)
    sig = c.signals
    for v in sig.values():
        assert not np.may_share_memory(v, c.signals[next(iter(sig))])


def test_signals_are_copies():
    c = make("afismc_do")
    c.predict(np.zeros(15))
    s1 = c.signals
    c.predict(np.full(15, 0.1))
    assert not np.may_share_memory(s1["sigma"], c.signals["sigma"])


@pytest.mark.parametrize(
    ("name", "kw", "match"),
    [
        ("ctc", {"Kp": -1}, "Kp"),
        ("pid", {"Kd": [1, 2]}, "Kd.*shape"),
        ("nftsmc", {"p": 8}, "p must be a positive odd"),
        ("nftsmc", {"p": 15, "q": 7}, "1 < p/q < 2"),
        ("nftsmc", {"p": 7, "q": 7}, "1 < p/q < 2"),
        ("nftsmc", {"lam": 1.2}, "lam > p/q"),
        ("fismc_do", {"K_o": 0.5}, "1/2"),
        ("afismc_do", {"K_o": np.diag([5, 0.4, 5])}, "1/2"),
        ("afismc_do", {"K_o": [[5, 1, 0], [0, 5, 0], [0, 0, 5]]}, "symmetric"),
        ("afismc_do", {"K1": float("nan")}, "K1.*finite"),
        ("afismc_do", {"K2": [[3, 1, 0], [0, 3, 0], [0, 0, 3]]}, "K2 must be diagonal"),
        ("afismc_do", {"mu1": 0}, "mu1"),
        ("afismc_do", {"u_filter_cutoff_hz": 600}, "Nyquist"),
        ("afismc_do", {"bogus": 1}, "Allowed"),
        ("pid_joint", {"payload_kg": 1.0}, "Allowed"),
        ("ismc", {"payload_kg": -1.0}, "payload_kg"),
        # issue 12, 7: a string or a bool is not a gain (np.array("5", float) would read 5.0)
        ("ctc", {"Kp": "5"}, "Kp must be a real number or a list of them"),
        ("ctc", {"Kp": True}, "Kp must be a real number"),
        ("pid", {"Kd": [1.0, "2", 3.0]}, "Kd must be a real number"),
        ("pid", {"Kd": [1.0, True, 3.0]}, "Kd must be a real number"),
        ("afismc_do", {"K_o": np.array([5.0, 5.0, 5.0], dtype=complex)}, "K_o must be a real number"),
        ("afismc_do", {"mu1": "12"}, "mu1 must be a real number"),
    ],
)
def test_bad_parameters(name, kw, match):
    with pytest.raises(ValueError, match=match):
        make(name, **kw)


def test_parameter_shapes_and_overrides():
    c = make("afismc_do", K1=[1, 2, 3], K_o=np.diag([6, 7, 8]), mu1=12)
    np.testing.assert_array_equal(c.params["K1"], [1, 2, 3])
    np.testing.assert_array_equal(c.params["K_o"], np.diag([6.0, 7.0, 8.0]))
    assert make("ctc", params={"Kp": 100}).params["Kp"].tolist() == [100.0] * 3
    d = make("nftsmc", params={"k1": 3.0}, k1=4.0)
    assert d.params["k1"][0] == 4.0
    with pytest.raises(ValueError, match="params"):
        make("ctc", params="best")


def test_tuned_params(tmp_path, monkeypatch):
    monkeypatch.setattr(controllers, "TUNED_PARAMS_PATH", tmp_path / "missing.json")
    with pytest.raises(FileNotFoundError, match="tuned"):
        make("ctc", params="tuned")
    path = tmp_path / "tuned.json"
    path.write_text(json.dumps({"ctc": {"Kp": 123.0}}))
    monkeypatch.setattr(controllers, "TUNED_PARAMS_PATH", path)
    assert make("ctc", params="tuned").params["Kp"][0] == 123.0
    with pytest.raises(ValueError, match="no entry"):
        make("pid", params="tuned")
    path.write_text('{"ctc": {"Kp": 12')  # issue 12, 7: a corrupt file is named in the error
    with pytest.raises(ValueError, match=r"tuned parameters .*tuned\.json: not valid JSON"):
        make("ctc", params="tuned")


def test_observation_shape_errors():
    c = make("ctc")
    with pytest.raises(ValueError, match="Expected"):
        c.predict(np.zeros(14))
    c.predict(np.zeros((2, 15)))
    with pytest.raises(ValueError, match="episode_start"):
        c.predict(np.zeros((2, 15)), episode_start=np.array([True, False, True]))


def test_make_controller_needs_env_info():
    with pytest.raises(ValueError, match="active_joints"):
        controllers.make_controller("ctc")


# -- closed loop on the registered envs ------------------------------------------------------

envs = pytest.importorskip("puma560.envs")
ENV_IDS = ["Puma560-v0", "Puma560Fault-v0"]


def test_make_controller_reads_env_and_vecenv():
    from stable_baselines3.common.vec_env import DummyVecEnv

    env = gym.make("Puma560-v0", duration=0.01, control_dt=2e-3)
    c = controllers.make_controller("afismc_do", env)
    assert (c.n, c.dt) == (3, 2e-3)
    venv = DummyVecEnv([lambda: gym.make("Puma560-v0", duration=0.01, control_dt=2e-3)] * 2)
    c = controllers.make_controller("ctc", venv)
    assert (c.n, c.dt) == (3, 2e-3)
    env6 = gym.make("Puma560-v0", duration=0.01, active_joints=6)
    assert controllers.make_controller("pid", env6).n == 6


@pytest.mark.parametrize("env_id", ENV_IDS)
@pytest.mark.parametrize("name", NAMES)
def test_evaluate_policy_runs(name, env_id):
    from stable_baselines3.common.evaluation import evaluate_policy

    env = gym.make(env_id, duration=0.5)
    c = controllers.make_controller(name, env)
    rewards, lengths = evaluate_policy(c, env, n_eval_episodes=2, return_episode_rewards=True, warn=False)
    assert lengths == [500, 500]
    assert np.all(np.isfinite(rewards))
    assert rewards[0] == pytest.approx(rewards[1], rel=1e-12)  # reset between episodes, deterministic


@pytest.mark.slow
@pytest.mark.parametrize("name", ["ctc", "pid", "nftsmc", "afismc_do"])
def test_closed_loop_tracks_in_normal_operation(name):
    env = gym.make("Puma560-v0", duration=2.0)
    c = controllers.make_controller(name, env)
    obs, _ = env.reset(seed=0)
    errs = []
    done = False
    while not done:
        obs, _, term, trunc, info = env.step(c.predict(obs)[0])
        errs.append(info["tracking_error"])
        done = term or trunc
    assert not term
    assert np.sqrt(np.mean(np.square(errs), axis=0)).max() < 0.05


def test_afismc_do_batched_regressor_equals_plain():
    # A batch above NominalModel.MUJOCO_BATCH_MAX takes the trigonometric-regressor path;
    # each env of the batch must follow the plain one-env reference (MuJoCo calls).
    from puma560.controllers.nominal import NominalModel

    batch = NominalModel.MUJOCO_BATCH_MAX + 2
    c = make("afismc_do")
    refs = [FamilyReference(make("afismc_do")) for _ in range(batch)]
    rng = np.random.default_rng(4)
    for k in range(40):
        obs = np.stack([random_obs(rng) for _ in range(batch)])
        u, _ = c.predict(obs)
        for i, ref in enumerate(refs):
            np.testing.assert_allclose(u[i], ref.step(obs[i]), rtol=1e-10, atol=1e-9)
