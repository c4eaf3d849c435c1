"""Gymnasium wrappers that put faults and disturbances on any Puma560 env.

The wrappers install their effects on the env's :class:`envs.host.EffectHost`
(``env.unwrapped``), so that the effects are evaluated at every physics step,
inside the control period, exactly like effects given to ``gym.make``.  They
stack: ``DisturbanceWrapper(FaultWrapper(env, ...), ...)``.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import gymnasium as gym
from gymnasium.utils import seeding

from .effects import PaperLoadDisturbance, make_disturbance, make_fault
from .host import EffectHost
from .scenarios import ScenarioSampler

__all__ = ["FaultWrapper", "DisturbanceWrapper", "RandomScenarioWrapper"]


def _host(env: gym.Env) -> EffectHost:
    host = env.unwrapped
    if not isinstance(host, EffectHost):
        raise ValueError(
            f"the wrapped env must be an EffectHost (e.g. Puma560Env), got {type(host).__name__}"
        )
    return host


def _spec_list(value: Any, name: str) -> list:
    if isinstance(value, (dict, str)) or not isinstance(value, Sequence):
        raise ValueError(f"{name} must be a list of specs or effect objects, got {value!r}")
    return list(value)


class FaultWrapper(gym.Wrapper, gym.utils.RecordConstructorArgs):
    """Adds actuator faults (specs or :class:`envs.effects.ActuatorFault` objects).

    The faults are applied after the env's own, in order, at every physics step;
    their state is in the env's ``info["fault_active"]`` / ``info["fault_profile"]``.

    Example:
        >>> import gymnasium as gym; from puma560 import envs
        >>> env = FaultWrapper(gym.make("Puma560-v0", duration=0.01),
        ...                    faults=[{"type": "stuck", "joint": 2, "onset": 0.0}])
        >>> obs, info = env.reset(seed=0)
        >>> obs, r, term, trunc, info = env.step(env.action_space.sample() * 0)
        >>> bool(info["fault_active"][1])
        True
    """

    def __init__(self, env: gym.Env, faults: Sequence[Any]):
        gym.utils.RecordConstructorArgs.__init__(self, faults=faults)
        gym.Wrapper.__init__(self, env)
        host = _host(env)
        built = [make_fault(f) for f in _spec_list(faults, "faults")]
        self.faults = tuple(host.add_effect(f) for f in built)


class DisturbanceWrapper(gym.Wrapper, gym.utils.RecordConstructorArgs):
    """Adds torque disturbances or payload changes (specs or Disturbance objects).

    Example:
        >>> import gymnasium as gym; from puma560 import envs
        >>> env = DisturbanceWrapper(gym.make("Puma560-v0", duration=0.01, disturbances=None),
        ...                          disturbances=[{"type": "constant", "joint": 1, "value": 5.0}])
        >>> obs, info = env.reset(seed=0)
        >>> obs, r, term, trunc, info = env.step(env.action_space.sample() * 0)
        >>> float(info["disturbance_torque"][0])
        5.0
    """

    def __init__(self, env: gym.Env, disturbances: Sequence[Any]):
        gym.utils.RecordConstructorArgs.__init__(self, disturbances=disturbances)
        gym.Wrapper.__init__(self, env)
        host = _host(env)
        built = [make_disturbance(d) for d in _spec_list(disturbances, "disturbances")]
        self.disturbances = tuple(host.add_effect(d) for d in built)


class RandomScenarioWrapper(gym.Wrapper, gym.utils.RecordConstructorArgs):
    """Draws a fresh fault/disturbance scenario at every ``reset``.

    The draw comes from ``sampler`` (default :class:`envs.scenarios.ScenarioSampler`)
    with this wrapper's generator, seeded by ``reset(seed=...)`` like an env's
    ``np_random``.  The previous draw's effects are removed first; the env's own
    effects (given to ``gym.make``) stay; a drawn ``paper_load`` is dropped when the env
    already applies (69).  ``info["scenario"]`` at reset holds the applied drawn specs, so any episode can be re-run with ``gym.make(..., faults=...)``.

    Example:
        >>> import gymnasium as gym; from puma560 import envs
        >>> env = RandomScenarioWrapper(gym.make("Puma560-v0", duration=1.0))
        >>> obs, info = env.reset(seed=3)
        >>> sorted(info["scenario"])
        ['disturbances', 'faults']
    """

    def __init__(self, env: gym.Env, sampler: ScenarioSampler | None = None):
        gym.utils.RecordConstructorArgs.__init__(self, sampler=sampler)
        gym.Wrapper.__init__(self, env)
        self._host = _host(env)
        self.sampler = sampler if sampler is not None else ScenarioSampler()
        if not isinstance(self.sampler, ScenarioSampler):
            raise ValueError(f"sampler must be a ScenarioSampler, got {sampler!r}")
        self._rng = None
        self._installed: list = []
        self.scenario: dict[str, Any] | None = None

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        if seed is not None or self._rng is None:
            self._rng, _ = seeding.np_random(seed)
        for effect in self._installed:
            self._host.remove_effect(effect)
        host = self._host
        duration = getattr(host, "duration", 10.0)
        scenario = self.sampler.sample(self._rng, duration=duration, active_joints=host._n_effect_joints)
        # The paper's load (69) is one physical effect: if the env already has it, a
        # drawn copy is dropped rather than applied twice.
        own_types = {type(d) for d in host.disturbances}
        scenario["disturbances"] = [
            spec for spec in scenario["disturbances"]
            if not (spec["type"] == "paper_load" and PaperLoadDisturbance in own_types)
        ]
        self._installed = [host.add_effect(spec) for spec in (*scenario["faults"], *scenario["disturbances"])]
        self.scenario = scenario
        obs, info = self.env.reset(seed=seed, options=options)
        info["scenario"] = scenario
        return obs, info
