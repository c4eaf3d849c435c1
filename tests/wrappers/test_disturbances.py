"""Plant torque effects on the real env against their formulas.

(1)  M qdd + C qd + G = tau_c - F(q, qd) - tau_d: friction (68) and load (69) enter as -F and -tau_d;
(68) F = [0.5 qd1 + sin 3q1 + 0.5 sin qd1, 1.3 qd2 - 1.8 sin 2q1 + 1.1 sin qd2, -1.8 qd3 - 2 sin q3 + 0.15 sin qd3];
(69) tau_d = [2 cos t + 2 sin t, 1.5 cos^2 t + 2 cos t, 3 sin t - 2 sin t cos t].
Toolbox friction, joint side (tests/data/puma560_toolbox.json "about"): G^2 B qd + |G| Tc(sign qd).
"""

from __future__ import annotations

import math

import gymnasium as gym
import mujoco
import numpy as np
import pytest

from puma560.envs import DisturbanceWrapper, load_model
from puma560.envs.effects import RandomTorque

DT = 1e-3
ACTION = np.array([5.0, 35.0, 1.0])


def make(**kwargs):
    kwargs = {"duration": 0.05, "friction": None, "disturbances": None, **kwargs}
    return gym.make("Puma560-v0", **kwargs)


def F68(q, qd, sign3=-1.0):
    return np.array([
        0.5 * qd[0] + math.sin(3 * q[0]) + 0.5 * math.sin(qd[0]),
        1.3 * qd[1] - 1.8 * math.sin(2 * q[0]) + 1.1 * math.sin(qd[1]),
        sign3 * 1.8 * qd[2] - 2 * math.sin(q[2]) + 0.15 * math.sin(qd[2]),
    ])


def tau_d69(t):
    c, s = math.cos(t), math.sin(t)
    return np.array([2 * c + 2 * s, 1.5 * c**2 + 2 * c, 3 * s - 2 * s * c])


@pytest.mark.parametrize("friction, sign3", [("paper", -1.0), ({"type": "paper", "joint3_viscous_sign": 1.0}, 1.0)])
def test_paper_friction_68(run_env, friction, sign3):
    env = make(friction=friction, init_qpos_noise=0.5, init_qvel_noise=1.0)
    for r in run_env(env, [ACTION] * 20, seed=1):
        np.testing.assert_allclose(r["info"]["friction_torque"], -F68(r["q_k"], r["qd_k"], sign3), rtol=1e-12, atol=1e-12)
        np.testing.assert_array_equal(r["info"]["disturbance_torque"], 0.0)


def test_paper_load_69(run_env):
    env = make(disturbances="paper", duration=0.5, control_dt=0.05, physics_dt=0.05)  # t_k up to 0.45 s
    recs = run_env(env, [ACTION] * 10)
    assert len(recs) == 10
    for r in recs:
        np.testing.assert_allclose(r["info"]["disturbance_torque"], -tau_d69(r["t_k"]), rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(recs[0]["info"]["disturbance_torque"], [-2.0, -3.5, 0.0])  # tau_d(0) = [2, 3.5, 0]


def test_toolbox_friction(run_env, toolbox):
    links = toolbox["links"][:3]
    env = make(friction="toolbox", init_qvel_noise=1.0)
    signs = set()
    for r in run_env(env, [ACTION] * 10, seed=2):
        expected = []
        for L, v in zip(links, r["qd_k"]):
            coulomb = L["Tc"][0] if v > 0 else (L["Tc"][1] if v < 0 else 0.0)
            expected.append(-(L["G"] ** 2 * L["B"] * v + abs(L["G"]) * coulomb))
            signs.add(np.sign(v))
        np.testing.assert_allclose(r["info"]["friction_torque"], expected, rtol=1e-12, atol=1e-12)
    assert signs >= {-1.0, 1.0}  # both Coulomb branches were exercised


@pytest.mark.parametrize("spec, formula", [
    ({"type": "constant", "joint": 2, "value": -4.0}, lambda t: [0, -4.0, 0]),
    ({"type": "sine", "joint": 3, "amplitude": 2.0, "frequency": 20.0, "phase": 0.3},
     lambda t: [0, 0, 2.0 * math.sin(2 * math.pi * 20.0 * t + 0.3)]),
    ({"type": "step", "joint": 1, "value": 6.0, "onset": 0.0105, "end": 0.0305},
     lambda t: [6.0 if 0.0105 <= t < 0.0305 else 0.0, 0, 0]),
    ({"type": "impulse", "joint": 2, "value": 50.0, "onset": 0.0205, "duration": 0.003},
     lambda t: [0, 50.0 if 0.0205 <= t < 0.0235 else 0.0, 0]),
])
def test_torque_disturbances(run_env, spec, formula):
    recs = run_env(make(disturbances=[spec]), [ACTION] * 40)
    active = 0
    for r in recs:
        expected = np.array(formula(r["t_k"]), dtype=float)
        active += np.any(expected != 0)
        np.testing.assert_allclose(r["info"]["disturbance_torque"], expected, rtol=1e-12, atol=1e-12)
    assert active > 0
    if spec["type"] == "impulse":
        assert active == 3  # t_k = 0.021, 0.022, 0.023


def test_disturbances_add_and_are_averaged_over_physics_substeps(run_env):
    """Effects are evaluated at every physics step; info reports the control period's mean."""
    sine = {"type": "sine", "joint": 1, "amplitude": 3.0, "frequency": 40.0}
    env = make(disturbances=[sine, {"type": "constant", "joint": 1, "value": 1.0}], control_dt=0.004, physics_dt=0.001)
    for r in run_env(env, [ACTION] * 5):
        t0 = r["t_k"]
        mean = np.mean([3.0 * math.sin(2 * math.pi * 40.0 * (t0 + j * 1e-3)) for j in range(4)]) + 1.0
        assert r["info"]["disturbance_torque"][0] == pytest.approx(mean, rel=1e-9, abs=1e-12)


def test_random_torque_statistics():
    """Stationary OU: std = std, lag-k autocorrelation a^k with a = exp(-2 pi bandwidth dt)."""
    std, bw, dt, n = 2.0, 20.0, 1e-3, 100_000
    eff = RandomTorque(joint=1, std=std, bandwidth=bw)
    eff.bind(3)
    eff.reset(np.random.default_rng(123), dt, n)
    x = np.empty(n)
    for k in range(n):
        out = [0.0, 0.0, 0.0]
        eff.torque(k * dt, None, None, out)
        x[k] = out[0]
    a = math.exp(-2 * math.pi * bw * dt)
    # ~ n dt / (2 tau) = 100 / 0.016 = 12 500 effective samples: std within 3 % is > 5 sigma
    assert x.std() == pytest.approx(std, rel=0.03)
    assert abs(x.mean()) < 0.1
    xc = x - x.mean()
    for lag in (1, 8, 16):
        rho = np.dot(xc[:-lag], xc[lag:]) / np.dot(xc, xc)
        assert rho == pytest.approx(a**lag, abs=0.03), lag


# Tolerance of the ensemble tests below: with N independent seeds the sample mean of a
# N(0, s^2) sample has standard error s / sqrt(N) and the sample variance a relative standard
# error sqrt(2 / (N - 1)) (normal theory; e.g. Cramer, Mathematical Methods of Statistics,
# 27.4).  We allow 5 standard errors, so a correct generator fails with probability < 1e-6 per
# check, while the old generator (first innovation used twice: var(x[1]) = (a + sqrt(1-a^2))^2
# std^2, 1.38 x at 3 Hz and 1.83 x at 20 Hz for dt = 1 ms) is off by > 35 standard errors.
ENSEMBLE_SEEDS = 20_000


@pytest.mark.parametrize("bandwidth", [3.0, 20.0])
def test_random_torque_variance_from_the_first_sample(bandwidth):
    """Ensemble over seeds: every sample k (the first ones included) has mean 0, variance
    std^2 and E[x0 xk] = a^k std^2 (stationary OU, exact discretisation)."""
    std, dt, n_show = 2.0, 1e-3, 4
    a = math.exp(-2 * math.pi * bandwidth * dt)
    x = np.empty((ENSEMBLE_SEEDS, n_show))
    eff = RandomTorque(joint=1, std=std, bandwidth=bandwidth)
    eff.bind(3)
    for seed in range(ENSEMBLE_SEEDS):
        eff.reset(np.random.default_rng(seed), dt, n_show)
        x[seed] = eff._seq[:n_show]
    n = ENSEMBLE_SEEDS
    se_mean = std / math.sqrt(n)
    se_var = math.sqrt(2.0 / (n - 1))
    for k in range(n_show):
        assert abs(x[:, k].mean()) < 5 * se_mean, k
        assert x[:, k].var(ddof=1) / std**2 == pytest.approx(1.0, abs=5 * se_var), k
        # E[x0 xk] = a^k std^2; the product of two N(0, s^2) has standard deviation <= s^2 sqrt(2)
        cov = np.mean(x[:, 0] * x[:, k]) / std**2
        assert cov == pytest.approx(a**k, abs=5 * math.sqrt(2.0 / n)), k


def test_random_torque_first_env_steps_have_the_intended_variance():
    """The same through the env (the kernel reads the sequence the disturbance drew): the
    disturbance of the first two control steps over many reset seeds has variance std^2."""
    std, bandwidth, n = 1.5, 20.0, 4000
    env = gym.make("Puma560-v0", friction=None, disturbances=[{"type": "random", "joint": 2, "std": std,
                                                                "bandwidth": bandwidth}], duration=0.002)
    x = np.empty((n, 2))
    for seed in range(n):
        env.reset(seed=seed)
        for k in range(2):
            x[seed, k] = env.step(ACTION)[4]["disturbance_torque"][1]
    env.close()
    se_var = math.sqrt(2.0 / (n - 1))
    for k in range(2):
        assert abs(x[:, k].mean()) < 5 * std / math.sqrt(n)
        assert x[:, k].var(ddof=1) / std**2 == pytest.approx(1.0, abs=5 * se_var), k


def test_random_torque_is_deterministic_per_seed(run_env):
    spec = {"type": "random", "joint": 2, "std": 1.5, "bandwidth": 5.0}
    seq = lambda seed: np.array([r["info"]["disturbance_torque"] for r in run_env(make(disturbances=[spec]), [ACTION] * 30, seed=seed)])  # noqa: E731
    a, b, c = seq(7), seq(7), seq(8)
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a, c)
    assert np.all(a[:, [0, 2]] == 0) and np.all(a[:, 1] != 0)


def _M_and_g(model, q):
    d = mujoco.MjData(model)
    d.qpos[:] = q
    mujoco.mj_forward(model, d)
    M = np.zeros((model.nv, model.nv))
    mujoco.mj_fullM(model, d, M)
    return M, d.qfrc_bias.copy()


@pytest.mark.parametrize("com", [[0.0, 0.0, 0.1], [0.05, -0.03, 0.08]])
def test_payload_is_a_point_mass_at_the_flange(run_env, com):
    """Delta M = m Jp^T Jp and Delta g = m Jp^T (0, 0, 9.81), Jp the translational Jacobian of the
    payload point on the nominal model (a point mass has no rotational inertia)."""
    mass = 2.5
    env = make(active_joints=6, disturbances=[{"type": "payload", "mass": mass, "com": com, "onset": 0.0105}])
    base = env.unwrapped
    nominal = load_model(6, joint_limits=False)
    nominal_mass = float(nominal.body("link6").mass[0])
    recs = run_env(env, [np.zeros(6)] * 12)
    assert base.model.body("link6").mass[0] == pytest.approx(nominal_mass + mass)  # on since t_k = 0.011
    rng = np.random.default_rng(0)
    for q in rng.uniform(-1.5, 1.5, (5, 6)):
        d0 = mujoco.MjData(nominal)
        d0.qpos[:] = q
        mujoco.mj_forward(nominal, d0)
        b = nominal.body("link6").id
        point = d0.xpos[b] + d0.xmat[b].reshape(3, 3) @ np.asarray(com)
        jacp = np.zeros((3, 6))
        mujoco.mj_jac(nominal, d0, jacp, None, point, b)
        M0, g0 = _M_and_g(nominal, q)
        M1, g1 = _M_and_g(base.model, q)
        np.testing.assert_allclose(M1 - M0, mass * jacp.T @ jacp, atol=1e-10)
        np.testing.assert_allclose(g1 - g0, mass * jacp.T @ [0.0, 0.0, 9.81], atol=1e-10)
    base.reset(seed=0)  # reset() restores the nominal plant (onset > 0, so nothing is re-applied)
    assert base.model.body("link6").mass[0] == nominal_mass
    for q in rng.uniform(-1.5, 1.5, (2, 6)):
        for x, y in zip(_M_and_g(base.model, q), _M_and_g(nominal, q)):
            np.testing.assert_allclose(x, y, atol=1e-13)
    del recs


def test_disturbance_wrapper_equals_make_kwarg(run_env):
    spec = {"type": "sine", "joint": 2, "amplitude": 4.0, "frequency": 10.0, "phase": 0.0}
    a = run_env(make(disturbances=[spec]), [ACTION] * 20)
    b = run_env(DisturbanceWrapper(make(), disturbances=[spec]), [ACTION] * 20)
    for ra, rb in zip(a, b):
        np.testing.assert_array_equal(ra["obs"], rb["obs"])


def test_effect_specs_rebuild_the_same_effects():
    # effect_specs() must be accepted back by gym.make (the "re-run it" promise of the sweeps)
    from puma560 import envs  # noqa: F401

    env = gym.make("Puma560Fault-v0", duration=0.01, friction="toolbox",
                   disturbances=[{"type": "paper_friction"}, {"type": "sine", "joint": 1, "amplitude": 1.0, "frequency": 1.0}])
    specs = env.unwrapped.effect_specs()
    again = gym.make("Puma560-v0", duration=0.01, friction=specs["friction"], disturbances=specs["disturbances"],
                     faults=specs["faults"])
    assert again.unwrapped.effect_specs() == specs
