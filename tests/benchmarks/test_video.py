"""Tests of ``benchmarks.video`` (``puma560 video``) and of the standard video routes.

Render tests are marked ``render`` and skip, with the reason, only where no offscreen
GL backend exists (CI installs Mesa EGL, so they run there).
"""

from __future__ import annotations

import json

from puma560 import envs  # noqa: F401 - first: registers the ids and sets MUJOCO_GL=egl before mujoco is imported
import gymnasium as gym
import numpy as np
import pytest

from puma560.benchmarks import cli
from puma560.benchmarks import video as V

CONTROL_DT = 1e-3


def _gl_problem() -> str | None:
    """None if an offscreen renderer works in this process, else why not."""
    from puma560.envs.model import load_model
    from puma560.envs.puma560_env import make_renderer

    try:
        r = make_renderer(load_model(3), 16, 16)
        try:
            r.render()
        finally:
            r.close()
    except RuntimeError as exc:
        return str(exc)
    return None


_GL_PROBLEM = _gl_problem()
needs_gl = pytest.mark.skipif(_GL_PROBLEM is not None, reason=f"no offscreen GL backend: {_GL_PROBLEM}")


class ZeroTorque:
    """A policy that applies no torque: the arm falls under gravity."""

    def predict(self, observation, state=None, episode_start=None, deterministic=True):
        return np.zeros(3), state


# --------------------------------------------------------------------------- inputs


@pytest.mark.parametrize("text, expected", [("480x480", (480, 480)), ("320X240", (320, 240)), ((64, 1920), (64, 1920))])
def test_parse_size(text, expected):
    assert V.parse_size(text) == expected


@pytest.mark.parametrize("bad", ["480", "480x", "axb", "481x480", "480x30", "4000x480", "0x0", (480,), (480.0, 480)])
def test_parse_size_rejects(bad):
    with pytest.raises(ValueError, match="size"):
        V.parse_size(bad)


@pytest.mark.parametrize("n, shape", [(1, (1, 1)), (2, (1, 2)), (3, (1, 3)), (4, (2, 2)), (5, (2, 3)), (7, (3, 3)),
                                      (9, (3, 3))])
def test_grid_shape(n, shape):
    rows, cols = V.grid_shape(n)
    assert (rows, cols) == shape
    assert rows * cols >= n > (rows - 1) * cols  # no empty row


@pytest.mark.parametrize("n", [0, 10])
def test_grid_shape_rejects(n):
    with pytest.raises(ValueError, match="number of policies"):
        V.grid_shape(n)


def test_frame_steps_sample_the_frame_times():
    # Frame i is at t_i = i / fps: at 30 fps and 1 kHz control, steps 0, 33, 67, 100, ...
    steps = V.frame_steps(61, 30, CONTROL_DT)
    assert steps[:4].tolist() == [0, 33, 67, 100]
    assert steps[30] == 1000 and steps[60] == 2000  # whole seconds land on exact steps
    # every frame within half a control period of i / fps (no drift, unlike a fixed stride of 33)
    assert np.max(np.abs(steps * CONTROL_DT - np.arange(61) / 30)) <= CONTROL_DT / 2 + 1e-12


def test_unknown_policy_is_a_clear_error(tmp_path):
    with pytest.raises(ValueError, match=r"Unknown policy 'no_such_policy'.*afismc_do"):
        V.render_video(["ctc", "no_such_policy"], duration=0.1, out=tmp_path / "x.mp4", progress=False)
    assert not list(tmp_path.iterdir())  # nothing written


@pytest.mark.parametrize("kwargs, match", [
    ({"env_id": "NoSuchEnv-v0"}, "Unknown env id"),
    ({"fps": 0}, "fps"),
    ({"fps": 29.97}, "fps"),
    ({"duration": -1.0}, "duration"),
    ({"env_kwargs": {"duration": 3.0}}, "duration"),
    ({"quality": "ultra"}, "quality"),
    ({"camera": "nowhere"}, "camera"),
    ({"out": "video.avi"}, r"\.mp4"),
    ({"size": "100x100x3"}, "size"),
    ({"workers": 0}, "workers"),
    ({"crf": 99}, "crf"),
])
def test_bad_inputs_are_clear_errors(tmp_path, kwargs, match):
    kwargs = {"duration": 0.1, **kwargs}
    kwargs.setdefault("out", tmp_path / "x.mp4")
    if kwargs["out"] == "video.avi":
        kwargs["out"] = tmp_path / "video.avi"
    if kwargs.get("camera") == "nowhere" and _GL_PROBLEM is not None:
        pytest.skip(f"the camera is checked by the renderer: {_GL_PROBLEM}")
    with pytest.raises(ValueError, match=match):
        V.render_video(["ctc"], progress=False, **kwargs)


@pytest.mark.parametrize("argv, match", [
    (["--size", "480"], "size must be WIDTHxHEIGHT"),
    (["--policies", "ctc,bogus"], "Unknown policy 'bogus'"),
    (["--env-kwargs", "{not json"], "--env-kwargs must be a JSON object"),
    (["--env-kwargs", "[1, 2]"], "--env-kwargs must be a JSON object"),
])
def test_cli_bad_input_exits_2_with_message(tmp_path, capsys, argv, match):
    code = cli.main(["video", "--duration", "0.1", "--no-progress", "--out", str(tmp_path / "x.mp4"), *argv])
    assert code == 2
    assert match in capsys.readouterr().err


def test_simulate_episode_is_deterministic_and_matches_the_step_api():
    from puma560 import controllers

    def run():
        env = gym.make("Puma560Fault-v0", duration=0.2)
        trace = V.simulate_episode(controllers.make_controller("ctc", env), env, n_frames=7, fps=30, seed=3)
        return env, trace

    env, a = run()
    _, b = run()
    for field in ("t", "qpos", "q_ref", "error", "fault_profile"):
        np.testing.assert_array_equal(getattr(a, field), getattr(b, field))
    # the same episode stepped by hand: frame 6 is step round(6 / 30 / 1e-3) = 200
    from puma560 import controllers

    ctrl = controllers.make_controller("ctc", env)
    obs, _ = env.reset(seed=3)
    for k in range(200):
        obs, *_ = env.step(ctrl.predict(obs, episode_start=np.array([k == 0]))[0])
    np.testing.assert_array_equal(a.qpos[6], obs[:3])
    np.testing.assert_array_equal(a.error[6], obs[:3] - obs[6:9])
    assert a.t[6] == pytest.approx(0.2)
    assert [f["type"] for f in a.faults] == ["paper_phi1", "gain", "gain"]  # (71)


# --------------------------------------------------------------------------- rendering


@pytest.mark.render
@needs_gl
def test_one_second_video(tmp_path):
    fault = {"type": "gain", "joint": 2, "value": 0.15, "onset": 0.5}
    w = h = 256
    out = V.render_video([("ctc", _ctc()), ("zero torque", ZeroTorque())], env_id="Puma560-v0",
                         env_kwargs={"faults": [fault]}, duration=1.0, fps=30, size=(w, h),
                         out=tmp_path / "sub" / "v.mp4", seed=0, progress=False, workers=1)
    assert out == tmp_path / "sub" / "v.mp4"
    assert sorted(p.name for p in out.parent.iterdir()) == ["v.mp4", "v.mp4.json"]  # no temp file left
    frames = _read(out, 2 * w, h)
    assert frames.shape == (30, h, 2 * w, 3)  # duration x fps frames, two tiles side by side
    assert frames.std(axis=(1, 2, 3)).min() > 10.0  # not blank
    left, right = frames[:, :, :w].astype(float), frames[:, :, w:].astype(float)
    scene = slice(int(0.35 * h), int(0.6 * h))  # between the overlay panels
    # t = 0: both arms on the reference q_d(0), the scenes agree up to the codec
    assert np.abs(left[0, scene] - right[0, scene]).mean() < 3.0
    # t = 29/30 s: with no torque the arm has fallen far from CTC's
    assert np.abs(left[-1, scene] - right[-1, scene]).mean() > 3 * np.abs(left[0, scene] - right[0, scene]).mean() + 2

    # The fault is highlighted (red panel) from its onset, 0.5 s, and not before.
    def red(img):
        return int(np.sum((img[..., 0] > 180) & (img[..., 1] < 90) & (img[..., 2] < 90)))

    before, after = frames[14, :, :w], frames[16, :, :w]  # t = 0.467 s, 0.533 s
    assert red(after) > red(before) + 300

    meta = json.loads((out.parent / "v.mp4.json").read_text())
    assert meta["seed"] == 0 and meta["fps"] == 30 and meta["timings"]["frames"] == 30
    assert meta["frame_size"] == [2 * w, h] and meta["policies"] == ["ctc", "zero torque"]
    assert meta["faults"][0]["onset"] == 0.5 and "mujoco" in meta["versions"]
    # with no torque at all, joint 2 falls much further than CTC's under the 85 % loss
    print(meta["frame_errors"])
    assert meta["frame_errors"]["zero torque"]["max_abs_error_rad"][1] > 2 * meta["frame_errors"]["ctc"]["max_abs_error_rad"][1]


def _read(path, width, height):
    """Every frame of a video, ``(n_frames, height, width, 3)`` uint8, decoded by imageio's ffmpeg.

    One ``subprocess.run``: imageio's readers can leave ffmpeg's pipes open (a
    ResourceWarning, an error under ``filterwarnings = error``).
    """
    import subprocess

    import imageio_ffmpeg

    raw = subprocess.run([imageio_ffmpeg.get_ffmpeg_exe(), "-v", "error", "-i", str(path), "-f", "rawvideo",
                          "-pix_fmt", "rgb24", "-"], capture_output=True, check=True).stdout
    assert len(raw) % (width * height * 3) == 0, "frame size differs from the expected one"
    return np.frombuffer(raw, dtype=np.uint8).reshape(-1, height, width, 3)


def _ctc():
    from puma560 import controllers

    return controllers.make_controller("ctc", None, active_joints=3, control_dt=CONTROL_DT)


@pytest.mark.render
@needs_gl
def test_ghost_draws_the_reference(tmp_path):
    # The zero-torque arm falls; the ghost stays on q_d(t): green appears where the ghost is.
    m = _model()
    plain = V.TileRenderer(m, 160, 160, ghost=False)
    ghost = V.TileRenderer(m, 160, 160, ghost=True)
    q = np.array([0.0, 1.2, -0.5])
    q_ref = np.array([1.0, -0.6, 0.8])
    a, b = plain.render(q).copy(), ghost.render(q, q_ref).copy()
    plain.close()
    ghost.close()

    def greenish(img):
        img = img.astype(int)
        return int(np.sum((img[..., 1] > img[..., 0] + 30) & (img[..., 1] > img[..., 2] + 30)))

    assert greenish(a) == 0
    assert greenish(b) > 200


def _model():
    from puma560.envs.model import load_model

    return load_model(3)


@pytest.mark.render
@needs_gl
def test_gymnasium_record_video(tmp_path):
    pytest.importorskip("moviepy", reason="gymnasium's RecordVideo writes with moviepy, which is not installed")
    from gymnasium.wrappers import RecordVideo

    env = gym.make("Puma560Fault-v0", render_mode="rgb_array", duration=0.03, width=64, height=64)
    env = RecordVideo(env, str(tmp_path / "videos"), episode_trigger=lambda episode: True, disable_logger=True)
    ctrl = _ctc()
    obs, _ = env.reset(seed=0)
    steps = 0
    done = False
    while not done:
        obs, _, terminated, truncated, _ = env.step(ctrl.predict(obs)[0])
        steps += 1
        done = terminated or truncated
    env.close()
    files = sorted((tmp_path / "videos").glob("*.mp4"))
    assert len(files) == 1
    frames = _read(files[0], 64, 64)
    # the reset frame and one per step; moviepy 1.0.3 sums the frame durations in floating
    # point and, at some frame rates (50 fps here), writes the last frame once more
    assert len(frames) - (steps + 1) in (0, 1) and steps == 30
    assert frames[0].shape == (64, 64, 3) and np.std(frames[0]) > 10.0


@pytest.mark.render
@needs_gl
@pytest.mark.filterwarnings("ignore:.*Trying to capture render frame")  # steps without a new frame
def test_gymnasium_record_video_is_real_time(tmp_path):
    """rgb_array_list: a 2 s episode at 1 ms gives a 2 s clip; at render_fps=10 a frame every 100 steps
    (t = 0, 0.1, ..., 1.9 s: 20 frames; moviepy 1.0.3 may repeat the last one, see above).  The
    default 50 fps (k = 20) is checked in tests/envs/test_render.py."""
    pytest.importorskip("moviepy", reason="gymnasium's RecordVideo writes with moviepy, which is not installed")
    import imageio_ffmpeg
    from gymnasium.wrappers import RecordVideo

    env = gym.make("Puma560Fault-v0", render_mode="rgb_array_list", duration=2.0, width=64, height=64, render_fps=10)
    assert env.metadata["render_fps"] == 10.0 and env.unwrapped.render_every == 100
    env = RecordVideo(env, str(tmp_path / "videos"), episode_trigger=lambda episode: True, disable_logger=True)
    ctrl = _ctc()
    obs, _ = env.reset(seed=0)
    steps, done = 0, False
    while not done:
        obs, _, terminated, truncated, _ = env.step(ctrl.predict(obs)[0])
        steps, done = steps + 1, terminated or truncated
    env.close()
    assert steps == 2000
    assert len(env.render_history) == steps // 100 == 20  # what the env handed to RecordVideo
    (clip,) = sorted((tmp_path / "videos").glob("*.mp4"))
    frames = _read(clip, 64, 64)
    assert len(frames) - 20 in (0, 1)
    n_frames, seconds = imageio_ffmpeg.count_frames_and_secs(str(clip))
    assert n_frames == len(frames) and abs(seconds - 2.0) <= 1 / 10 + 1e-6


@pytest.mark.render
@needs_gl
def test_sb3_vec_video_recorder(tmp_path):
    pytest.importorskip("moviepy", reason="SB3's VecVideoRecorder writes with moviepy, which is not installed")
    from stable_baselines3.common.vec_env import DummyVecEnv, VecVideoRecorder

    venv = DummyVecEnv([lambda: gym.make("Puma560Fault-v0", render_mode="rgb_array", duration=0.1, width=64, height=64)])
    # 20 recorded steps plus the frame of the reset that starts the recording
    venv = VecVideoRecorder(venv, str(tmp_path / "videos"), record_video_trigger=lambda step: step == 0, video_length=20,
                            name_prefix="puma")
    ctrl = _ctc()
    obs = venv.reset()
    for _ in range(25):
        obs, *_ = venv.step(ctrl.predict(obs)[0])
    venv.close()
    files = sorted((tmp_path / "videos").glob("puma*.mp4"))
    assert len(files) == 1
    frames = _read(files[0], 64, 64)
    assert len(frames) - 21 in (0, 1)  # moviepy 1.0.3 may repeat the last frame (see above)
    assert frames[0].shape == (64, 64, 3) and np.std(frames[0]) > 10.0


@pytest.mark.slow
def test_workers_do_not_change_the_trajectories():
    items = [("ctc", "ctc"), ("pid", "pid")]
    kw = dict(env_id="Puma560Fault-v0", env_kwargs={}, duration=0.2, n_frames=7, fps=30, seed=1, progress=False)
    one = V._simulate_all(items, workers=1, **kw)
    two = V._simulate_all(items, workers=2, **kw)
    for a, b in zip(one, two):
        assert a.label == b.label
        np.testing.assert_array_equal(a.qpos, b.qpos)
        np.testing.assert_array_equal(a.error, b.error)
