"""PUMA 560 fault-tolerant-control envs for Gymnasium.

``import envs`` registers:

* ``Puma560-v0``: the paper's normal operation, friction (68) and load disturbance (69);
* ``Puma560Fault-v0``: the same plus the faults (71).

``gym.make_vec(id, num_envs=B, vectorization_mode="vector_entry_point")`` gives the native
vector env of either id, :class:`envs.vector.Puma560VectorEnv` (B envs on one numeric core).

Example:
    >>> import gymnasium as gym; from puma560 import envs
    >>> env = gym.make("Puma560Fault-v0")
    >>> obs, info = env.reset(seed=0)
    >>> obs.shape
    (15,)
"""

import os

# Offscreen rendering by default.  This must run before the first `import mujoco`
# (envs.model below imports it), else mujoco picks GLFW, which fails without a display.
os.environ.setdefault("MUJOCO_GL", "egl")

from gymnasium.envs.registration import register, registry  # noqa: E402

from .effects import make_disturbance, make_fault, paper_disturbances, paper_faults, time_profile
from .model import JOINT_NAMES, MODEL_PATH, load_model
from .puma560_env import (
    GENEROUS_TORQUE_LIMITS,
    PUMA_TORQUE_LIMITS,
    Puma560Env,
    observation_slices,
    split_observation,
)
from .reference import PaperReference
from .scenarios import ScenarioSampler, scenario_id
from .vector import Puma560VectorEnv
from .wrappers import DisturbanceWrapper, FaultWrapper, RandomScenarioWrapper

__all__ = [
    "Puma560Env",
    "Puma560VectorEnv",
    "FaultWrapper",
    "DisturbanceWrapper",
    "RandomScenarioWrapper",
    "ScenarioSampler",
    "PaperReference",
    "split_observation",
    "observation_slices",
    "make_fault",
    "make_disturbance",
    "paper_faults",
    "paper_disturbances",
    "time_profile",
    "scenario_id",
    "load_model",
    "MODEL_PATH",
    "JOINT_NAMES",
    "PUMA_TORQUE_LIMITS",
    "GENEROUS_TORQUE_LIMITS",
    "ENV_IDS",
]

#: id -> the gym.make kwargs that define it
ENV_IDS = {
    "Puma560-v0": {"friction": "paper", "disturbances": "paper", "faults": None},
    "Puma560Fault-v0": {"friction": "paper", "disturbances": "paper", "faults": "paper"},
}

for _id, _kwargs in ENV_IDS.items():
    if _id not in registry:
        # No registered max_episode_steps: gym.make would add a TimeLimit of that fixed length
        # whatever `duration` is; the env truncates itself at `duration` and reports its horizon
        # as env.spec.max_episode_steps (Puma560Env.spec).  No OrderEnforcing
        # and no PassiveEnvChecker: the env raises ResetNeeded itself, and gymnasium's
        # check_env passes on it (tests/envs/test_env.py); the two pass-through wrappers
        # cost about 0.5 us per step, a sixth of a bare mj_step here.  gym.make(...,
        # disable_env_checker=False) still adds the checker.
        # vector_entry_point: gym.make_vec(id, num_envs=B) (vectorization_mode "vector_entry_point",
        # its default when a spec has one) builds the native vector env (envs.vector).
        register(id=_id, entry_point="puma560.envs.puma560_env:Puma560Env", kwargs=dict(_kwargs),
                 vector_entry_point="puma560.envs.vector:Puma560VectorEnv",
                 order_enforce=False, disable_env_checker=True)
