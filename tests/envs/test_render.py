"""Offscreen rendering smoke test (issue 2, section 3 "Rendering")."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

from puma560 import envs  # noqa: F401  (sets MUJOCO_GL=egl before mujoco is imported, registers the ids)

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


# ----------------------------------------------------------------- Gymnasium conventions (issue 16)


def test_spec_reports_the_horizon_without_a_time_limit():
    """env.spec.max_episode_steps = round(duration / control_dt), for the registered default
    (40 s at 1 ms) and for any other duration, and gym.make adds no TimeLimit of its own."""
    env = gym.make("Puma560Fault-v0")
    assert env.spec.max_episode_steps == 40_000 and env is env.unwrapped
    short = gym.make("Puma560-v0", duration=0.25, control_dt=5e-3)
    assert short.spec.max_episode_steps == 50 == short.unwrapped.max_steps
    short.reset(seed=0)
    steps, done = 0, False
    while not done:
        _, _, term, trunc, _ = short.step(np.zeros(3))
        steps, done = steps + 1, term or trunc
    assert steps == short.spec.max_episode_steps


@pytest.mark.parametrize("fps, control_dt, every, real_fps", [(50.0, 1e-3, 20, 50.0), (30.0, 1e-3, 33, 1000 / 33),
                                                              (50.0, 0.1, 1, 10.0)])
def test_render_every_and_fps(fps, control_dt, every, real_fps):
    env = gym.make("Puma560-v0", render_fps=fps, control_dt=control_dt)
    assert env.unwrapped.render_every == every
    assert env.metadata["render_fps"] == pytest.approx(real_fps, rel=1e-12)


@pytest.mark.parametrize("kwargs", [{"render_fps": 0.0}, {"render_fps": -5}, {"render_mode": "rgb"}])
def test_render_bad_input(kwargs):
    field = next(iter(kwargs))
    with pytest.raises(ValueError, match=field):
        envs.Puma560Env(**kwargs)  # not gym.make: it warns about an unknown render_mode first


def test_rgb_array_list_takes_every_kth_step(gl_backend):
    """Frames at reset and after every k-th step but the last: 0.1 s at 1 ms and 50 fps -> k = 20,
    5 frames (t = 0, 20, ..., 80 ms), 0.1 s of video."""
    env = gym.make("Puma560-v0", render_mode="rgb_array_list", duration=0.1, width=32, height=32)
    env.reset(seed=0)
    got = [len(env.render())]
    done = False
    while not done:
        _, _, term, trunc, _ = env.step(np.zeros(3))
        done = term or trunc
        got.append(len(env.render()))
    env.close()
    assert got[0] == 1 and sum(got) == 100 // 20
    assert [k for k, g in enumerate(got) if g] == [0, 20, 40, 60, 80]


def test_human_mode_syncs_the_viewer_every_kth_step(monkeypatch):
    """The viewer (mujoco.viewer, passive) is opened at reset and synced every k-th step; a fake
    stands in for the window (no display here)."""
    import puma560.envs.puma560_env as pe

    class FakeViewer:
        syncs, closed = 0, False

        def is_running(self):
            return True

        def sync(self):
            FakeViewer.syncs += 1

        def close(self):
            FakeViewer.closed = True

    monkeypatch.setattr(pe, "open_viewer", lambda model, data: FakeViewer())
    env = gym.make("Puma560-v0", render_mode="human", duration=0.1, render_fps=100.0)
    env.reset(seed=0)
    for _ in range(100):
        env.step(np.zeros(3))
    env.close()
    assert FakeViewer.syncs == 100 // 10 and FakeViewer.closed  # t = 0, 10, ..., 90 ms


def test_human_mode_without_a_display_says_so(monkeypatch, caplog):
    """Headless (MUJOCO_GL=egl): a logged warning naming the display, and the episode runs."""
    import logging

    monkeypatch.setenv("MUJOCO_GL", "egl")
    env = gym.make("Puma560-v0", render_mode="human", duration=0.01)
    with caplog.at_level(logging.WARNING, logger="puma560.envs.puma560_env"):
        env.reset(seed=0)
        for _ in range(10):
            env.step(np.zeros(3))
        assert env.render() is None
    env.close()
    assert [r.getMessage() for r in caplog.records if "display" in r.getMessage()]
