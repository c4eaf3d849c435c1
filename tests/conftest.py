"""Shared fixtures of the test suite: the toolbox reference data and small env factories."""

from __future__ import annotations

import json
import os
from pathlib import Path

import pytest

# mujoco picks its GL backend when it is first imported; some test modules import mujoco before
# envs (which sets this default itself), so set the env's documented default here first.
os.environ.setdefault("MUJOCO_GL", "egl")

DATA = Path(__file__).resolve().parent / "data"


@pytest.fixture(scope="session")
def toolbox() -> dict:
    """roboticstoolbox-python 1.5.0 Puma560 reference (DH table, inertial parameters, M/g/h cases)."""
    return json.loads((DATA / "puma560_toolbox.json").read_text())


def rollout(env, actions, *, seed=0):
    """Step ``env`` (a Puma560Env, possibly wrapped) through ``actions`` after ``reset(seed)``.

    Returns one record per step with the physics state the step's effects were evaluated
    at: ``t_k`` (``data.time`` before the step; with ``physics_dt == control_dt`` this is
    ``info["t"] - control_dt``), ``q_k``, ``qd_k`` (state before the step), ``obs`` and ``info``.
    """
    import numpy as np

    base = env.unwrapped
    env.reset(seed=seed)
    records = []
    for action in actions:
        d = base.data
        t_k, q_k, qd_k = float(d.time), d.qpos.copy(), d.qvel.copy()
        obs, reward, terminated, truncated, info = env.step(np.asarray(action, dtype=np.float64))
        records.append({"t_k": t_k, "q_k": q_k, "qd_k": qd_k, "obs": obs, "reward": reward,
                        "terminated": terminated, "truncated": truncated, "info": info})
        if terminated or truncated:
            break
    return records


@pytest.fixture
def run_env():
    """The :func:`rollout` helper, as a fixture (tests are not a package)."""
    return rollout
