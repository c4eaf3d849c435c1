"""The native vector env (envs.vector.Puma560VectorEnv, issue 14 item 2).

The reference is the single env: each sub-env must give, bit for bit, the trajectory of
``gym.make(id, **kwargs)`` reset with the same seed and stepped with the same actions,
through faults, random disturbances, initial-state noise, divergences (the speed bound and
MuJoCo's own reset of an unstable simulation) and autoresets.  The API is Gymnasium 1.x's
``VectorEnv`` (https://gymnasium.farama.org/api/vector/: batched spaces, ``reset(seed=s)``
seeding sub-env i with s + i, ``metadata["autoreset_mode"]``, info as a dict of arrays with
``_key`` masks; ``AutoresetMode.NEXT_STEP``: the step after an episode's end resets it).
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.vector import AutoresetMode, VectorEnv

from puma560 import envs
from puma560.envs.effects import BiasFault

#: a faulted scenario with random disturbances: (71), the load (69), a band-limited random
#: torque and a sine, an intermittent fault and the two faults of issue 14
SCENARIO = dict(
    faults=[*envs.paper_faults(),
            {"type": "intermittent", "joint": 1, "kind": "bias", "value": 9.0, "period": 0.07, "duty": 0.4,
             "onset": 0.05},
            {"type": "dead_zone", "joint": 3, "width": 2.0, "onset": 0.1, "rate": 20.0},
            {"type": "partial_saturation", "joint": 2, "fraction": 0.5, "onset": 0.15}],
    disturbances=[{"type": "paper_load"}, {"type": "random", "joint": 2, "std": 5.0, "bandwidth": 4.0},
                  {"type": "sine", "joint": 1, "amplitude": 3.0, "frequency": 2.0}],
    init_qpos_noise=0.01, init_qvel_noise=0.05,
)


def _make_vec(env_id, num_envs, **kwargs):
    return gym.make_vec(env_id, num_envs=num_envs, vectorization_mode="vector_entry_point", **kwargs)


def _same_step(vec_out, single_out, b):
    """Sub-env ``b`` of a vector step against a single env's step, bit for bit."""
    obs, reward, terminated, truncated, info = vec_out
    s_obs, s_reward, s_term, s_trunc, s_info = single_out
    assert obs[b].tobytes() == s_obs.tobytes()
    assert np.float64(reward[b]).tobytes() == np.float64(s_reward).tobytes()
    assert (bool(terminated[b]), bool(truncated[b])) == (s_term, s_trunc)
    assert sorted(k for k in info if not k.startswith("_")) == sorted(s_info)
    for key, v in s_info.items():
        w = info[key][b]
        if isinstance(v, np.ndarray):
            assert w.dtype == v.dtype and w.tobytes() == v.tobytes(), key
        elif v is None or isinstance(v, (str, bool)):
            assert w == v or (v is None and w is None), (key, w, v)
        else:
            assert np.float64(w).tobytes() == np.float64(v).tobytes(), (key, w, v)


def _replay(env_id, kwargs, seeds, actions, **vec_kwargs):
    """Step the vector env and one single env per sub-env with ``actions`` (steps, B, n);
    the single envs reset (without a seed) the step after their episode ended, as the
    vector env's NEXT_STEP autoreset does.  Returns the ends seen, (step, env, cause)."""
    B = actions.shape[1]
    venv = _make_vec(env_id, B, **kwargs, **vec_kwargs)
    singles = [gym.make(env_id, **kwargs) for _ in range(B)]
    obs, info = venv.reset(seed=seeds)
    for b, env in enumerate(singles):
        s_obs, s_info = env.reset(seed=seeds[b] if isinstance(seeds, list) else seeds + b)
        assert obs[b].tobytes() == s_obs.tobytes()
        for key, v in s_info.items():
            assert np.asarray(info[key][b]).tobytes() == np.asarray(v).tobytes(), key
    done = np.zeros(B, dtype=bool)
    ends = []
    for k, a in enumerate(actions):
        out = venv.step(a)
        assert np.isfinite(out[0]).all()  # never a NaN observation
        for b, env in enumerate(singles):
            if done[b]:
                s_obs, s_info = env.reset()
                assert out[0][b].tobytes() == s_obs.tobytes()
                assert out[1][b] == 0.0 and not out[2][b] and not out[3][b]
                assert info_keys_of_reset(out[4], b) == sorted(s_info)
                continue
            single = env.step(a[b])
            _same_step(out, single, b)
            if single[2] or single[3]:
                ends.append((k, b, single[4]["divergence_cause"]))
        done = out[2] | out[3]
    venv.close()
    return ends


def info_keys_of_reset(info, b):
    return sorted(k for k in info if not k.startswith("_") and info["_" + k][b] and k in
                  ("t", "tracking_error", "fault_profile", "fault_active", "diverged"))


def _actions(steps, B, n=3, scale=20.0, seed=0):
    rng = np.random.default_rng(seed)
    return np.array([0.0, 35.0, 5.0, 0.0, 0.0, 0.0][:n]) + scale * rng.standard_normal((steps, B, n))


def test_make_vec_gives_a_gymnasium_vector_env():
    for env_id in envs.ENV_IDS:
        venv = _make_vec(env_id, 3, duration=0.01)
        assert isinstance(venv, VectorEnv) and isinstance(venv.unwrapped, envs.Puma560VectorEnv)
        assert venv.metadata["autoreset_mode"] == AutoresetMode.NEXT_STEP
        assert venv.num_envs == 3
        assert venv.observation_space.shape == (3, 15) and venv.action_space.shape == (3, 3)
        assert venv.single_observation_space == gym.make(env_id).observation_space
        assert venv.single_action_space == gym.make(env_id).action_space
        assert venv.spec.id == env_id
        obs, info = venv.reset(seed=0)
        assert obs.shape == (3, 15) and info["t"].shape == (3,) and info["_t"].all()
        obs, reward, terminated, truncated, info = venv.step(np.zeros((3, 3)))
        assert reward.shape == terminated.shape == truncated.shape == (3,)
        assert info["applied_torque"].shape == (3, 3) and info["divergence_cause"].dtype == object
        venv.close()
    # the faults of Puma560Fault-v0 are there
    assert _make_vec("Puma560Fault-v0", 1).unwrapped.effect_specs()["faults"] == envs.paper_faults()


def test_sub_envs_are_the_single_envs_bit_for_bit():
    """Different seeds, a faulted scenario with random disturbances and noisy starts, a
    sub-env driven to divergence (the speed bound), and autoresets after each end."""
    B, steps = 4, 330
    actions = _actions(steps, B)
    actions[40:, 2] = [3000.0, -3000.0, 800.0]  # sub-env 2 diverges, again after every reset
    ends = _replay("Puma560Fault-v0", {**SCENARIO, "duration": 0.3}, 7, actions)
    causes = [c for _, b, c in ends if b == 2]
    assert len(causes) >= 2 and all("divergence_velocity" in c for c in causes)
    assert {b for k, b, c in ends if c is None} == {0, 1, 3}  # truncated at 0.3 s, then reset


def test_mujoco_reset_of_an_unstable_simulation_is_a_divergence():
    """An absurd torque makes MuJoCo reset the simulation (its bad-QACC warning), at the
    first step and later: the sub-env ends diverged with MuJoCo's message, as the single env."""
    B = 3
    actions = _actions(60, B, scale=5.0)
    actions[0, 0] = [1e300, 0.0, 0.0]  # step 1 (the single env reads the warning counters)
    actions[30, 1] = [0.0, -1e300, 0.0]  # later (the single env reads the clock)
    ends = _replay("Puma560-v0", {"action_limits": [1e301] * 3, "duration": 1.0}, [3, 4, 5], actions)
    assert [(k, b) for k, b, _ in ends] == [(0, 0), (30, 1)]
    assert all("MuJoCo: Nan, Inf or huge value in QACC" in c for _, _, c in ends)


def test_six_joints_multirate_and_literal_reference():
    kwargs = {"active_joints": 6, "control_dt": 2e-3, "physics_dt": 5e-4, "reference": "literal",
              "faults": SCENARIO["faults"], "disturbances": SCENARIO["disturbances"], "duration": 0.1,
              "friction": "toolbox"}
    _replay("Puma560-v0", kwargs, 11, _actions(60, 2, n=6))


def test_thread_count_does_not_change_a_bit():
    actions = _actions(120, 4)
    outs = []
    for nthread in (1, 2):
        venv = _make_vec("Puma560Fault-v0", 4, nthread=nthread, **SCENARIO, duration=0.05)
        h = [venv.reset(seed=0)[0].tobytes()]
        for a in actions:
            obs, reward, *_ = venv.step(a)
            h.append(obs.tobytes() + reward.tobytes())
        outs.append(h)
    assert outs[0] == outs[1]


def test_reset_mask_and_seed_list():
    kwargs = {**SCENARIO, "duration": 0.05}
    venv = _make_vec("Puma560Fault-v0", 3, **kwargs)
    first, _ = venv.reset(seed=[5, None, 9])
    assert first[0].tobytes() == gym.make("Puma560Fault-v0", **kwargs).reset(seed=5)[0].tobytes()
    venv.step(np.zeros((3, 3)))
    obs, info = venv.reset(seed=[1, 2, 3], options={"reset_mask": np.array([False, True, False])})
    assert info["_t"].tolist() == [False, True, False]
    assert obs[1].tobytes() == gym.make("Puma560Fault-v0", **kwargs).reset(seed=2)[0].tobytes()
    assert obs[0].tobytes() != first[0].tobytes()  # stepped, not reset


def test_a_batched_controller_closes_the_loop_as_single_ones():
    """AFISMC-DO's batched predict over the vector env: each row is the single closed loop."""
    from puma560 import controllers

    B, steps = 3, 200
    venv = _make_vec("Puma560Fault-v0", B, duration=1.0)
    ctrl = controllers.make_controller("afismc_do", venv)  # the limits of one env (single_action_space)
    assert ctrl.action_limits.tolist() == venv.single_action_space.high.tolist()
    obs, _ = venv.reset(seed=0)
    start = np.ones(B, dtype=bool)
    vec_obs = []
    for _ in range(steps):
        a, _ = ctrl.predict(obs, episode_start=start)
        start = np.zeros(B, dtype=bool)
        obs, *_ = venv.step(a)
        vec_obs.append(obs)
    for b in range(B):
        env = gym.make("Puma560Fault-v0", duration=1.0)
        c = controllers.make_controller("afismc_do", env)
        o, _ = env.reset(seed=b)
        a, _ = c.predict(o, episode_start=np.array([True]))
        for k in range(steps):
            o, *_ = env.step(a)
            assert o.tobytes() == vec_obs[k][b].tobytes(), (b, k)
            a, _ = c.predict(o)


@pytest.mark.parametrize("kwargs, field", [
    ({"measurement": {}}, "measurement"),
    ({"faults": [{"type": "sensor_bias", "joint": 1, "value": 0.01, "onset": 0.0}]}, "faults"),
    ({"disturbances": [{"type": "payload", "mass": 1.0}]}, "disturbances"),
    ({"reference": lambda t: ([0.0] * 3, [0.0] * 3, [0.0] * 3)}, "reference"),
    ({"render_mode": "rgb_array"}, "render_mode"),
    ({"faults": [BiasFault(1, value=lambda t, q, qd, tau: 1.0)]}, "faults"),
    ({"num_envs": 0}, "num_envs"),
    ({"nthread": -1}, "nthread"),
    ({"duration": -1.0}, "duration"),  # the single env's own validation
])
def test_unsupported_arguments_raise_naming_the_field(kwargs, field):
    kwargs = dict(kwargs)
    num_envs = kwargs.pop("num_envs", 2)
    with pytest.raises(ValueError, match=field):
        envs.Puma560VectorEnv(num_envs, **kwargs)


def test_bad_actions_and_step_before_reset():
    venv = _make_vec("Puma560-v0", 2, duration=0.01)
    with pytest.raises(gym.error.ResetNeeded):
        venv.step(np.zeros((2, 3)))
    venv.reset(seed=0)
    with pytest.raises(ValueError, match="Expected \\(2, 3\\)"):
        venv.step(np.zeros(3))
    with pytest.raises(ValueError, match="sub-envs \\[1\\]"):
        venv.step(np.array([[0.0, 0.0, 0.0], [np.nan, 0.0, 0.0]]))
    with pytest.raises(ValueError, match="real numbers"):
        venv.step([["a", "b", "c"]] * 2)
    with pytest.raises(ValueError, match="seed"):
        venv.reset(seed=[1])


def test_docstring_example():
    import doctest

    from puma560.envs import vector

    result = doctest.testmod(vector, optionflags=doctest.ELLIPSIS | doctest.NORMALIZE_WHITESPACE)
    assert result.attempted > 0 and result.failed == 0
