"""Offscreen rendering smoke test (issue 2, section 3 "Rendering")."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import envs  # noqa: F401  (sets MUJOCO_GL=egl before mujoco is imported, registers the ids)

pytestmark = pytest.mark.render


@pytest.fixture(scope="module")
def gl_backend():
    import os

    import mujoco

    try:
        renderer = mujoco.Renderer(envs.load_model(3), height=32, width=32)
    except Exception as exc:  # noqa: BLE001 - any GL failure means "no backend here"
        pytest.skip(f"no OpenGL backend works with MUJOCO_GL={os.environ.get('MUJOCO_GL')}: {exc}")
    renderer.close()


@pytest.mark.parametrize("camera", ["front", "side", None])
def test_rgb_array_frames(gl_backend, camera):
    env = gym.make("Puma560Fault-v0", render_mode="rgb_array", width=96, height=64, camera=camera, duration=0.01)
    try:
        env.reset(seed=0)
        first = env.render()
        assert first.dtype == np.uint8 and first.shape == (64, 96, 3)
        assert first.reshape(-1, 3).std(axis=0).max() > 5.0  # not a blank frame
        for _ in range(5):
            env.step(np.array([0.0, 500.0, 0.0]))
        assert env.render().shape == (64, 96, 3)
    finally:
        env.close()


def test_no_render_mode_renders_nothing():
    env = gym.make("Puma560-v0", duration=0.01)
    env.reset(seed=0)
    assert env.render() is None
