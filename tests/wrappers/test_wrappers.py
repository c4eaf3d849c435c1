"""The wrappers on a tiny fake env (Gymnasium's GenericTestEnv pattern), with a table of
(spec, time, state, commanded torque) -> (applied torque, external torque).

Formulas: (4) gamma(t) = 1 - exp(-iota (t - T_f)); (6) tau_c = Gamma tau + Delta_tau;
(71) phi_1 = 20 sin(q1 q2) + 14 cos(qd1 q2) + 12 cos(qd1 qd2).
"""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
import pytest
from gymnasium import spaces

from puma560.envs import DisturbanceWrapper, FaultWrapper, RandomScenarioWrapper, ScenarioSampler
from puma560.envs.effects import make_disturbance, make_fault
from puma560.envs.host import EffectHost

E1 = 1.0 - math.exp(-1.0)  # gamma one time constant after onset, (4)


class TinyEnv(EffectHost, gym.Env):
    """A unit-mass double integrator per joint, stepping its effects as Puma560Env does:
    effects at (t_k, q_k, qd_k), then ``m qdd = tau_c + friction + disturbance`` (semi-implicit Euler).
    Payloads add their mass from their onset.  ``reset(options={"t": , "q": , "qd": })`` sets the start."""

    metadata = {"render_modes": []}

    def __init__(self, n=2, *, dt=0.25, duration=10.0, friction=None, disturbances=(), faults=()):
        self.n, self.dt, self.duration = n, dt, duration
        self.action_space = spaces.Box(-1e3, 1e3, (n,), np.float64)
        self.observation_space = spaces.Box(-np.inf, np.inf, (2 * n,), np.float64)
        self._init_effects(n, friction=friction, disturbances=disturbances, faults=faults)

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        options = options or {}
        self.t = float(options.get("t", 0.0))
        self.q = list(options.get("q", [0.0] * self.n))
        self.qd = list(options.get("qd", [0.0] * self.n))
        self._reset_effects(self.np_random, self.dt, int(round(self.duration / self.dt)))
        return np.array(self.q + self.qd), {}

    def mass(self, t):
        return 1.0 + sum(p.mass for p in self._payloads if p.onset <= t)

    def step(self, action):
        t, q, qd = self.t, list(self.q), list(self.qd)
        tau = [float(a) for a in action]
        cmd = list(tau)
        for f in self._faults:
            f.apply(t, q, qd, tau)
        fr = [0.0] * self.n
        if self._friction is not None:
            self._friction.torque(t, q, qd, fr)
        dist = [0.0] * self.n
        for d in self._disturbances:
            d.torque(t, q, qd, dist)
        mass = self.mass(t)
        for i in range(self.n):
            self.qd[i] += self.dt * (tau[i] + fr[i] + dist[i]) / mass
            self.q[i] += self.dt * self.qd[i]
        self.t = t + self.dt
        info = {"t": self.t, "commanded_torque": np.array(cmd), "applied_torque": np.array(tau),
                "friction_torque": np.array(fr), "disturbance_torque": np.array(dist), "mass": mass}
        return np.array(self.q + self.qd), 0.0, False, self.t >= self.duration, info


def step_at(env, t, cmd, q=(0.0, 0.0), qd=(0.0, 0.0)):
    env.reset(seed=0, options={"t": t, "q": list(q), "qd": list(qd)})
    return env.step(np.array(cmd, dtype=float))[4]


CMD = [10.0, 4.0]
FAULT_TABLE = [
    # (spec, t, q, qd, applied)
    ({"type": "gain", "joint": 1, "value": 0.3, "onset": 1.0}, 0.5, (0, 0), (0, 0), [10.0, 4.0]),
    ({"type": "gain", "joint": 1, "value": 0.3, "onset": 1.0}, 1.0, (0, 0), (0, 0), [3.0, 4.0]),
    ({"type": "gain", "joint": 2, "value": 0.5, "onset": 1.0, "rate": 2.0}, 1.5, (0, 0), (0, 0), [10.0, 4.0 * (1 - 0.5 * E1)]),
    ({"type": "gain", "joint": 2, "value": 0.5, "onset": 1.0, "rate": 2.0, "end": 2.0}, 2.0, (0, 0), (0, 0), [10.0, 4.0]),
    ({"type": "gain", "joint": 2, "value": 0.0, "onset": 0.0}, 0.0, (0, 0), (0, 0), [10.0, 0.0]),
    ({"type": "bias", "joint": 2, "value": -3.0, "onset": 0.0}, 0.0, (0, 0), (0, 0), [10.0, 1.0]),
    ({"type": "bias", "joint": 2, "value": -3.0, "onset": 1.0, "rate": 1.0}, 2.0, (0, 0), (0, 0), [10.0, 4.0 - 3.0 * E1]),
    ({"type": "bias", "joint": 1, "value": 8.0, "onset": 1.0, "rate": None, "end": 1.5}, 1.5, (0, 0), (0, 0), [10.0, 4.0]),
    ({"type": "paper_phi1", "onset": 0.0}, 0.25, (0.5, 1.0), (0.2, -0.4),
     [10.0 + 20 * math.sin(0.5) + 14 * math.cos(0.2) + 12 * math.cos(-0.08), 4.0]),
    ({"type": "paper_phi1", "onset": 1.0}, 0.75, (0.5, 1.0), (0.2, -0.4), [10.0, 4.0]),
    ({"type": "stuck", "joint": 1, "onset": 0.0}, 0.0, (0, 0), (0, 0), [10.0, 4.0]),
    ({"type": "intermittent", "joint": 1, "kind": "gain", "value": 0.5, "period": 1.0, "duty": 0.5, "onset": 0.0},
     0.25, (0, 0), (0, 0), [5.0, 4.0]),
    ({"type": "intermittent", "joint": 1, "kind": "gain", "value": 0.5, "period": 1.0, "duty": 0.5, "onset": 0.0},
     0.75, (0, 0), (0, 0), [10.0, 4.0]),
    ({"type": "intermittent", "joint": 1, "kind": "gain", "value": 0.5, "period": 1.0, "duty": 0.5, "onset": 0.0},
     1.25, (0, 0), (0, 0), [5.0, 4.0]),
    ({"type": "intermittent", "joint": 2, "kind": "bias", "value": 2.0, "period": 1.0, "duty": 0.5, "onset": 0.0,
      "end": 1.0}, 1.25, (0, 0), (0, 0), [10.0, 4.0]),
    ({"type": "intermittent", "joint": 2, "kind": "bias", "value": 2.0, "period": 1.0, "duty": 0.5, "onset": 0.0},
     0.0, (0, 0), (0, 0), [10.0, 6.0]),
]


@pytest.mark.parametrize("spec, t, q, qd, applied", FAULT_TABLE)
def test_fault_wrapper_table(spec, t, q, qd, applied):
    env = FaultWrapper(TinyEnv(), faults=[spec])
    info = step_at(env, t, CMD, q, qd)
    np.testing.assert_allclose(info["applied_torque"], applied, rtol=1e-12, atol=1e-12)
    np.testing.assert_array_equal(info["commanded_torque"], CMD)


DIST_TABLE = [
    # (spec, t, external torque)
    ({"type": "constant", "joint": 2, "value": 1.5}, 0.0, [0.0, 1.5]),
    ({"type": "sine", "joint": 1, "amplitude": 2.0, "frequency": 0.5}, 0.5, [2.0, 0.0]),  # 2 sin(pi/2)
    ({"type": "sine", "joint": 1, "amplitude": 2.0, "frequency": 0.5, "phase": math.pi / 2}, 1.0, [-2.0, 0.0]),
    ({"type": "step", "joint": 2, "value": 3.0, "onset": 1.0, "end": 2.0}, 0.75, [0.0, 0.0]),
    ({"type": "step", "joint": 2, "value": 3.0, "onset": 1.0, "end": 2.0}, 1.0, [0.0, 3.0]),
    ({"type": "step", "joint": 2, "value": 3.0, "onset": 1.0, "end": 2.0}, 2.0, [0.0, 0.0]),
    ({"type": "impulse", "joint": 1, "value": 5.0, "onset": 1.0, "duration": 0.5}, 1.25, [5.0, 0.0]),
    ({"type": "impulse", "joint": 1, "value": 5.0, "onset": 1.0, "duration": 0.5}, 1.5, [0.0, 0.0]),
]


@pytest.mark.parametrize("spec, t, external", DIST_TABLE)
def test_disturbance_wrapper_table(spec, t, external):
    env = DisturbanceWrapper(TinyEnv(), disturbances=[spec])
    info = step_at(env, t, CMD)
    np.testing.assert_allclose(info["disturbance_torque"], external, rtol=1e-12, atol=1e-12)
    np.testing.assert_array_equal(info["applied_torque"], CMD)


def test_toolbox_friction_on_tiny_env(toolbox):
    """Joint side G^2 B qd + |G| Tc(sign qd), applied as -F (tests/data/puma560_toolbox.json)."""
    L1, L2 = toolbox["links"][:2]
    info = step_at(TinyEnv(friction="toolbox"), 0.0, CMD, qd=(1.0, -2.0))
    expected = [-(L1["G"] ** 2 * L1["B"] + abs(L1["G"]) * L1["Tc"][0]),
                -(L2["G"] ** 2 * L2["B"] * -2.0 + abs(L2["G"]) * L2["Tc"][1])]
    np.testing.assert_allclose(info["friction_torque"], expected, rtol=1e-12)


def test_wrappers_stack_in_order():
    """(6) with a gain then a bias on joint 1: tau_c = Gamma tau + Delta_tau; disturbances add."""
    env = TinyEnv()
    env = FaultWrapper(env, faults=[{"type": "gain", "joint": 1, "value": 0.5, "onset": 0.0}])
    env = FaultWrapper(env, faults=[{"type": "bias", "joint": 1, "value": 2.0, "onset": 0.0}])
    env = DisturbanceWrapper(env, disturbances=[{"type": "constant", "joint": 1, "value": 1.0}])
    env = DisturbanceWrapper(env, disturbances=[{"type": "constant", "joint": 1, "value": 0.25}])
    info = step_at(env, 0.0, CMD)
    np.testing.assert_allclose(info["applied_torque"], [0.5 * 10.0 + 2.0, 4.0])
    np.testing.assert_allclose(info["disturbance_torque"], [1.25, 0.0])
    assert len(env.unwrapped.faults) == 2 and len(env.unwrapped.disturbances) == 2
    # the other order gives Gamma (tau + Delta_tau)
    env2 = FaultWrapper(FaultWrapper(TinyEnv(), faults=[{"type": "bias", "joint": 1, "value": 2.0, "onset": 0.0}]),
                        faults=[{"type": "gain", "joint": 1, "value": 0.5, "onset": 0.0}])
    np.testing.assert_allclose(step_at(env2, 0.0, CMD)["applied_torque"], [0.5 * 12.0, 4.0])


def test_reset_restores_the_nominal_plant():
    """A stuck fault's held value and a payload are per-episode: reset() clears them."""
    env = DisturbanceWrapper(
        FaultWrapper(TinyEnv(), faults=[{"type": "stuck", "joint": 1, "onset": 0.5}]),
        disturbances=[{"type": "payload", "mass": 3.0, "onset": 0.5}])
    for scale in (1.0, 10.0):
        env.reset(seed=0)
        applied, masses = [], []
        for k in range(4):
            info = env.step(np.array([scale * (k + 1), 0.0]))[4]
            applied.append(info["applied_torque"][0])
            masses.append(info["mass"])
        assert applied == [scale * 1, scale * 2, scale * 3, scale * 3]  # held from t = 0.5
        assert masses == [1.0, 1.0, 4.0, 4.0]


def test_wrappers_validate_their_arguments():
    with pytest.raises(ValueError, match="faults must be a list"):
        FaultWrapper(TinyEnv(), faults={"type": "gain", "joint": 1, "value": 0.5})
    with pytest.raises(ValueError, match="disturbances must be a list"):
        DisturbanceWrapper(TinyEnv(), disturbances="paper")
    with pytest.raises(ValueError, match="EffectHost"):
        FaultWrapper(gym.make("CartPole-v1"), faults=[])
    with pytest.raises(ValueError, match="sampler must be a ScenarioSampler"):
        RandomScenarioWrapper(TinyEnv(), sampler={"gain_range": [0, 1]})
    with pytest.raises(ValueError, match="joint"):  # joint 3 on a 2-joint env
        FaultWrapper(TinyEnv(), faults=[{"type": "gain", "joint": 3, "value": 0.5}])


# --------------------------------------------------------------------------- random scenarios

TINY_SAMPLER = {"paper_load_prob": 0.0, "n_faults_probs": [0.0, 0.5, 0.5], "payload_prob": 0.5}


def draws(seed, n=4):
    env = RandomScenarioWrapper(TinyEnv(), ScenarioSampler(TINY_SAMPLER))
    out = [env.reset(seed=seed)[1]["scenario"]]
    for _ in range(n - 1):
        out.append(env.reset()[1]["scenario"])
        host = env.unwrapped
        assert len(host.faults) == len(out[-1]["faults"])  # the previous draw was removed
        assert len(host.disturbances) == len(out[-1]["disturbances"])
    return out


def test_random_scenarios_reproducible_and_seed_dependent():
    a, b, c = draws(3), draws(3), draws(4)
    assert a == b
    assert a != c
    assert len({repr(s) for s in a}) == len(a)  # fresh draws at each reset
    for scen in a:  # every draw is valid, buildable spec
        for spec in scen["faults"]:
            make_fault(spec)
        for spec in scen["disturbances"]:
            make_disturbance(spec)


def test_random_scenario_episode_can_be_replayed_with_make():
    """info["scenario"] re-runs the episode bit-identically through gym.make(..., faults=, disturbances=)."""
    kwargs = {"duration": 0.03, "friction": "paper"}
    for seed in (0, 1, 2):
        wrapped = RandomScenarioWrapper(gym.make("Puma560-v0", disturbances=None, **kwargs),
                                        ScenarioSampler({"n_faults_probs": [0, 0, 1], "random_prob": 1.0}))
        obs_a, info = wrapped.reset(seed=seed)
        scen = info["scenario"]
        replay = gym.make("Puma560-v0", faults=scen["faults"], disturbances=scen["disturbances"], **kwargs)
        obs_b, _ = replay.reset(seed=seed)
        np.testing.assert_array_equal(obs_a, obs_b)
        for _ in range(30):
            a = wrapped.step(np.array([5.0, 40.0, 2.0]))
            b = replay.step(np.array([5.0, 40.0, 2.0]))
            np.testing.assert_array_equal(a[0], b[0])
            np.testing.assert_array_equal(a[4]["applied_torque"], b[4]["applied_torque"])


@pytest.mark.parametrize("distribution, key", [
    ({"gain_range": [0.9, 0.1]}, "gain_range"),
    ({"gain_range": [0.0, 2.0]}, "gain_range"),
    ({"rate_range": [float("nan"), 1.0]}, "rate_range"),
    ({"abrupt_prob": 1.5}, "abrupt_prob"),
    ({"sine_prob": True}, "sine_prob"),
    ({"n_faults_probs": [0.5, 0.6, 0.1]}, "n_faults_probs"),
    ({"fault_type_probs": {"explode": 1.0}}, "fault_type_probs"),
    ({"fault_type_probs": {"gain": 0.5, "bias": 0.2}}, "fault_type_probs"),
    ({"payload_mass_range": [-1.0, 1.0]}, "payload_mass_range"),
    ({"no_such_key": 1}, "no_such_key"),
])
def test_scenario_sampler_rejects_bad_distributions(distribution, key):
    with pytest.raises(ValueError, match=key):
        ScenarioSampler(distribution)


def test_scenario_sampler_follows_its_distribution():
    s = ScenarioSampler({"n_faults_probs": [0, 0, 1], "fault_type_probs": {"gain": 1.0}, "gain_range": [0.2, 0.3],
                         "abrupt_prob": 1.0, "end_prob": 0.0, "onset_range": [0.5, 0.5]})
    rng = np.random.default_rng(0)
    for _ in range(20):
        scen = s.sample(rng, duration=8.0, active_joints=3)
        assert len(scen["faults"]) == 2
        for f in scen["faults"]:
            assert f["type"] == "gain" and 0.2 <= f["value"] <= 0.3 and f["rate"] is None and f["end"] is None
            assert f["onset"] == 4.0 and 1 <= f["joint"] <= 3
