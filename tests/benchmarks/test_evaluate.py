"""puma560.benchmarks.evaluate: the step loop, its records, determinism and the true lumped disturbance."""

import gymnasium as gym
import mujoco
import numpy as np
import pytest

from puma560 import controllers
from puma560 import envs  # noqa: F401
from puma560.benchmarks.evaluate import evaluate, make_env
from puma560.benchmarks.paper import lumped_disturbance
from puma560.benchmarks.policies import available_policies, load_policy

FAULT = [{"type": "gain", "joint": 2, "value": 0.5, "onset": 0.1}, {"type": "bias", "joint": 1, "value": 2.0, "onset": 0.15}]


class ZeroPolicy:
    """A minimal SB3-style policy recording its episode_start flags."""

    def __init__(self, n=3):
        self.n, self.starts = n, []

    def predict(self, obs, state=None, episode_start=None, deterministic=False):
        self.starts.append(bool(np.asarray(episode_start).reshape(-1)[0]))
        return np.zeros(self.n), state


def test_records_match_the_env_info():
    env = gym.make("Puma560-v0", duration=0.2, faults=FAULT)
    ctrl = controllers.make_controller("afismc_do", env)
    res = evaluate(ctrl, env, seed=3)
    assert res.steps == 200 and res.q.shape == (200, 3) and res.t.shape == (200,)
    np.testing.assert_allclose(res.t, np.arange(1, 201) * 1e-3, rtol=0, atol=1e-12)
    # replay by hand and compare every array
    ctrl2 = controllers.make_controller("afismc_do", env)
    obs, _ = env.reset(seed=3)
    for k in range(200):
        a, _ = ctrl2.predict(obs)
        np.testing.assert_array_equal(res.signals["k_s"][k], ctrl2.signals["k_s"][0])
        obs, _, _, _, info = env.step(a)
        np.testing.assert_array_equal(res.e[k], info["tracking_error"])
        np.testing.assert_array_equal(res.tau[k], info["commanded_torque"])
        np.testing.assert_array_equal(res.applied_torque[k], info["applied_torque"])
        np.testing.assert_array_equal(res.fault_active[k], info["fault_active"])
        np.testing.assert_array_equal(res.q[k], obs[:3])
    # row k is the state at t[k] = (k + 1) dt: the gain fault (onset 0.1 s) turns on within one period of 0.1 s
    first = int(np.argmax(res.fault_active[:, 1]))
    assert abs(res.t[first] - 0.1) <= 1e-3 + 1e-12 and not res.fault_active[first - 1].any()
    assert res.fault_active[-1].tolist() == [True, True, False]
    assert set(ctrl.SIGNALS) <= set(res.signals)
    assert res.policy_name == "afismc_do" and res.env_id == "Puma560-v0" and res.seed == 3


def test_same_seed_bit_identical_and_env_id_form():
    kwargs = {"faults": FAULT, "init_qpos_noise": 0.01}
    a = evaluate(load_policy("nftsmc", make_env("Puma560-v0")), "Puma560-v0", env_kwargs=kwargs, duration=0.2, seed=7)
    b = evaluate(load_policy("nftsmc", make_env("Puma560-v0")), "Puma560-v0", env_kwargs=kwargs, duration=0.2, seed=7)
    c = evaluate(load_policy("nftsmc", make_env("Puma560-v0")), "Puma560-v0", env_kwargs=kwargs, duration=0.2, seed=8)
    np.testing.assert_array_equal(a.q, b.q)
    np.testing.assert_array_equal(a.tau, b.tau)
    np.testing.assert_array_equal(a.signals["rho_hat"], b.signals["rho_hat"])
    assert not np.array_equal(a.q, c.q)  # the initial-state noise follows the seed
    assert a.env_kwargs["duration"] == 0.2 and a.env_kwargs["faults"][0]["value"] == 0.5


def test_episode_start_and_duration_on_an_instance():
    env = gym.make("Puma560-v0", duration=1.0)
    pol = ZeroPolicy()
    res = evaluate(pol, env, duration=0.05, record=False)
    assert res.steps == 50 and pol.starts[0] is True and not any(pol.starts[1:])
    assert res.signals == {} and res.applied_torque is None
    assert res.policy_name == "ZeroPolicy"


def test_lumped_disturbance_against_the_euler_step():
    # MuJoCo's Euler step: qd[k] = qd_start[k] + dt * M^-1(q_start)(tau_total - bias(q_start, qd_start)),
    # so M^-1 (friction + load + fault) = (qd[k] - qd_start[k]) / dt - M^-1 (tau - bias): an independent reference.
    env = gym.make("Puma560-v0", duration=0.1, faults=FAULT)
    res = evaluate(controllers.make_controller("ctc", env), env, seed=0)
    lumped = lumped_disturbance(res)
    from puma560.controllers.nominal import NominalModel

    nom = NominalModel(3)
    ref = np.empty_like(lumped)
    for k in range(res.steps):
        M, b = nom.dynamics(res.q_start[k : k + 1], res.qd_start[k : k + 1])
        ref[k] = (res.qd[k] - res.qd_start[k]) / res.control_dt - np.linalg.solve(M[0], res.tau[k] - b[0])
    np.testing.assert_allclose(lumped, ref, rtol=1e-6, atol=1e-6)
    assert np.abs(lumped[-1]).max() > 0.1  # the fault and friction are really there


def test_bad_input():
    with pytest.raises(ValueError, match="Unknown policy 'nope'.*afismc_do"):
        load_policy("nope", make_env("Puma560-v0"))
    with pytest.raises(ValueError, match="does not exist"):
        load_policy("/tmp/does/not/exist.zip", make_env("Puma560-v0"))
    with pytest.raises(ValueError, match="Unknown env id"):
        evaluate(ZeroPolicy(), "NoSuchEnv-v9")
    with pytest.raises(ValueError, match="durration"):
        evaluate(ZeroPolicy(), "Puma560-v0", env_kwargs={"durration": 1.0})
    with pytest.raises(ValueError, match="value"):
        evaluate(ZeroPolicy(), "Puma560-v0", env_kwargs={"faults": [{"type": "gain", "joint": 2}]})
    with pytest.raises(ValueError, match="env_kwargs is only allowed"):
        evaluate(ZeroPolicy(), gym.make("Puma560-v0"), env_kwargs={"duration": 1.0})
    with pytest.raises(ValueError, match="predict"):
        evaluate(object(), "Puma560-v0", duration=0.01)
    with pytest.raises(ValueError, match="duration"):
        evaluate(ZeroPolicy(), gym.make("Puma560-v0"), duration=-1.0)
    assert available_policies()[: len(controllers.available())] == controllers.available()


def test_evaluate_batch_is_the_loop_of_evaluate_on_each_env():
    # one batched predict per step: the compiled family bit for bit; the numpy laws to rounding
    # (BLAS sums a (B, n) batch in another order than a (1, n) one)
    import gymnasium as gym

    from puma560 import controllers
    from puma560.benchmarks.evaluate import evaluate, evaluate_batch

    specs = [([{"type": "gain", "joint": 2, "value": 0.2, "onset": 0.05}], 0.15), ([], 0.1)]
    for name, exact in (("afismc_do", True), ("ctc", False)):
        envs_ = [gym.make("Puma560-v0", duration=d, faults=f) for f, d in specs]
        batch = evaluate_batch(controllers.make_controller(name, envs_[0]), envs_, seeds=[0, 1])
        for env, seed, res in zip(envs_, (0, 1), batch):
            one = evaluate(controllers.make_controller(name, env), env, seed=seed, record=False)
            assert res.steps == one.steps and res.diverged == one.diverged
            for key in ("q", "qd", "tau", "fault_profile", "t"):
                if exact:
                    np.testing.assert_array_equal(getattr(res, key), getattr(one, key))
                else:
                    np.testing.assert_allclose(getattr(res, key), getattr(one, key), rtol=0, atol=1e-9)
