"""``puma560 video``: offscreen MP4 of one or more policies' episodes, tiled side by side.

Each policy runs one episode of the env (the same seed, so the same scenario) through
the step API and its ``predict``.  The episode is simulated first, keeping only the
state at the video's frame times (``t_i = i / fps``, the control step
``round(t_i / control_dt)``); the stored states are then rendered offscreen from a
render-only ``MjData`` (``qpos`` + ``mj_forward``), so the physics never waits for the
renderer and only ``duration * fps`` frames per policy are drawn.

Every tile carries overlays drawn with Pillow: the policy name, the sim time, the
live tracking error ``e = q - q_d`` (per joint and ``|e|``, in mrad), a strip chart of
``|e|`` (log scale) with the fault onsets marked, and the faults of the scenario,
greyed before their onset and highlighted in red from it (``info["fault_profile"]``
per joint and the env's :meth:`~envs.host.EffectHost.effect_specs`).  ``ghost=True``
adds a translucent green arm at the reference ``q_d(t)``.

GL backend.  MuJoCo fixes its OpenGL backend when it is imported, from ``MUJOCO_GL``.
:func:`select_gl_backend` (called by the CLI and by :func:`render_video`) keeps a
``MUJOCO_GL`` that is already set; otherwise, before MuJoCo is imported, it tries EGL
and then OSMesa, each in a throw-away subprocess, and sets the first that renders.
When neither works it raises ``RuntimeError`` naming the Debian packages to install.

Quality and speed.  Software rendering (Mesa llvmpipe) is the bottleneck: its cost is
per pixel and per pass.  ``quality="fast"`` (the default) turns off shadows,
reflections and multisampling (4 x MSAA costs ~2.5 x); ``"high"`` keeps the model's
visuals (shadow map, floor reflection, 4 x MSAA), ~5-10 x slower.  The timings are
measured on every run and written to the sidecar ``OUT.json`` with the parameters,
seed and versions.

Other routes.  ``gym.make(id, render_mode="rgb_array_list")`` with
``gymnasium.wrappers.RecordVideo`` (needs ``moviepy``, the ``test`` extra) gives a
real-time clip: the env renders every ``render_every``-th step (20 at the default
``render_fps=50``) and ``metadata["render_fps"]`` is their real-time rate (see
:class:`envs.Puma560Env`, Rendering).  With ``render_mode="rgb_array"`` RecordVideo and SB3's
``VecVideoRecorder`` capture one frame per *env step* (1 kHz), i.e. 20 x slow motion.

Example
-------
>>> from puma560.benchmarks.video import render_video
>>> render_video(["ctc", "afismc_do"], duration=1.0, out="/tmp/demo.mp4", progress=False)  # doctest: +SKIP
PosixPath('/tmp/demo.mp4')
"""

from __future__ import annotations

import argparse
import copy
import json
import math
import os
import subprocess
import sys
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from puma560.envs.effects import fault_label

HELP = "render policies' episodes offscreen to an MP4, tiled side by side with overlays"

__all__ = [
    "HELP",
    "DEFAULT_POLICIES",
    "QUALITIES",
    "EpisodeTrace",
    "TileRenderer",
    "VIDEO_CAMERA",
    "frame_steps",
    "add_arguments",
    "default_tile_size",
    "grid_shape",
    "main",
    "parse_size",
    "render_video",
    "select_gl_backend",
    "simulate_episode",
]

#: The side-by-side comparison of ``make reproduce`` (the issue's fault scenario).
DEFAULT_POLICIES = ("ctc", "pid", "nftsmc", "afismc_do")

#: Render presets: scene flags and the model's offscreen multisampling.
QUALITIES = {
    "fast": {"shadow": False, "reflection": False, "offsamples": 0},
    "high": {"shadow": True, "reflection": True, "offsamples": 4},
}

_MAX_TILES = 9
_GL_PACKAGES = (
    "no OpenGL backend for offscreen rendering works here (tried MUJOCO_GL={tried}). "
    "Install Mesa's EGL: `apt-get install libegl1 libegl-mesa0 libgl1-mesa-dri` "
    "(or OSMesa: `apt-get install libosmesa6`, then MUJOCO_GL=osmesa). {detail}"
)
_PROBE = (
    "import mujoco\n"
    "m = mujoco.MjModel.from_xml_string('<mujoco><worldbody><geom size=\"0.1\"/></worldbody></mujoco>')\n"
    "r = mujoco.Renderer(m, 16, 16)\n"
    "r.update_scene(mujoco.MjData(m))\n"
    "r.render()\n"
)

# Overlay colours (RGB)
_WHITE = (245, 245, 245)
_GREY = (150, 150, 150)
_RED = (235, 60, 50)
_YELLOW = (250, 210, 60)
_GHOST_RGBA = (0.15, 0.85, 0.35, 0.3)
_GHOST_INFLATE = 1.04  # the ghost's geoms are 4 % larger: no z-fighting where it overlaps the arm

#: The default camera, ``"video"``: a free camera framing the whole workspace of the
#: paper's reference between the overlay panels (the model's ``front`` camera is wider).
VIDEO_CAMERA = {"lookat": (0.0, 0.0, 0.6), "distance": 3.0, "azimuth": 135.0, "elevation": -14.0}


# ----------------------------------------------------------------------------- GL backend


def _probe_backend(backend: str, timeout: float = 60.0) -> tuple[bool, str]:
    """Whether a fresh Python renders a 16 x 16 frame with ``MUJOCO_GL=backend``."""
    env = dict(os.environ, MUJOCO_GL=backend)
    if backend == "osmesa":
        env.setdefault("PYOPENGL_PLATFORM", "osmesa")
    try:
        proc = subprocess.run([sys.executable, "-c", _PROBE], env=env, capture_output=True, text=True,
                              timeout=timeout)
    except subprocess.TimeoutExpired:
        return False, f"{backend}: timed out"
    if proc.returncode == 0:
        return True, ""
    last = (proc.stderr.strip().splitlines() or ["(no message)"])[-1]
    return False, f"{backend}: {last}"


def select_gl_backend() -> str:
    """Choose ``MUJOCO_GL`` for offscreen rendering and return it.

    * ``MUJOCO_GL`` already set: kept (the user's choice, or the ``egl`` default that
      ``envs`` sets on import).
    * MuJoCo already imported: the backend is fixed; returns what it was imported with.
    * Otherwise EGL, then OSMesa, are tried in a subprocess; the first that renders is
      set in ``os.environ``.

    Raises
    ------
    RuntimeError
        Neither EGL nor OSMesa works; the message names the Debian packages to install.
    """
    current = os.environ.get("MUJOCO_GL")
    if current or "mujoco" in sys.modules:
        return current or ""
    details = []
    for backend in ("egl", "osmesa"):
        ok, detail = _probe_backend(backend)
        if ok:
            os.environ["MUJOCO_GL"] = backend
            if backend == "osmesa":
                os.environ.setdefault("PYOPENGL_PLATFORM", "osmesa")
            return backend
        details.append(detail)
    raise RuntimeError(_GL_PACKAGES.format(tried="egl, osmesa", detail="; ".join(details)))


# ----------------------------------------------------------------------------- inputs


def parse_size(text: str | Sequence[int]) -> tuple[int, int]:
    """``"WxH"`` (or ``(W, H)``) -> ``(W, H)``: the size of one tile, in pixels.

    W and H must be even (H.264 with yuv420p needs even sizes) and in [64, 1920].
    """
    if isinstance(text, str):
        parts = text.lower().split("x")
        try:
            if len(parts) != 2:
                raise ValueError
            w, h = int(parts[0]), int(parts[1])
        except ValueError:
            raise ValueError(f"size must be WIDTHxHEIGHT in pixels, e.g. 480x480, found {text!r}") from None
    else:
        try:
            w, h = text
        except (TypeError, ValueError):
            raise ValueError(f"size must be (width, height) in pixels, found {text!r}") from None
        if not all(isinstance(v, (int, np.integer)) and not isinstance(v, bool) for v in (w, h)):
            raise ValueError(f"size must be two integers (width, height) in pixels, found {text!r}")
        w, h = int(w), int(h)
    for name, v in (("width", w), ("height", h)):
        if not 64 <= v <= 1920 or v % 2:
            raise ValueError(f"size {name} must be an even number of pixels in [64, 1920], found {v}")
    return w, h


def default_tile_size(n: int) -> tuple[int, int]:
    """Tile size for ``n`` tiles: 480 x 480 for 1-2, 360 x 360 for more (software-render budget)."""
    return (480, 480) if n <= 2 else (360, 360)


def grid_shape(n: int) -> tuple[int, int]:
    """``(rows, cols)`` of the tiling: one row up to 3 tiles, 2 x 2 for 4, then ~square."""
    if not 1 <= n <= _MAX_TILES:
        raise ValueError(f"the number of policies must be 1 to {_MAX_TILES}, found {n}")
    if n <= 3:
        return 1, n
    cols = math.ceil(math.sqrt(n))
    return math.ceil(n / cols), cols


def _policy_items(policies: Any) -> list[tuple[str, Any]]:
    """``[(label, name_or_policy)]`` from names, ``(label, policy)`` pairs or a comma string."""
    if isinstance(policies, str):
        policies = [p.strip() for p in policies.split(",") if p.strip()]
    if isinstance(policies, dict):
        policies = list(policies.items())
    if not isinstance(policies, Sequence) or len(policies) == 0:
        raise ValueError(f"policies must be a non-empty list of policy names or (label, policy) pairs, found {policies!r}")
    items = []
    for p in policies:
        if isinstance(p, (str, Path)):
            label = Path(p).stem if str(p).endswith(".zip") else str(p)
            items.append((label, str(p)))
        elif isinstance(p, tuple) and len(p) == 2 and isinstance(p[0], str) and hasattr(p[1], "predict"):
            items.append(p)
        else:
            raise ValueError(f"each policy must be a name, a .zip path or a (label, policy with predict) pair, found {p!r}")
    grid_shape(len(items))
    return items


def _build_policy(spec: Any, env: Any) -> Any:
    if isinstance(spec, dict):  # a policy spec with its options (render_video's params / policy_kwargs)
        from puma560.benchmarks.policies import load_policy

        return load_policy(spec["policy"], env, params=spec["params"], policy_kwargs=spec["policy_kwargs"])
    if not isinstance(spec, str):
        return spec
    try:
        from puma560.benchmarks.policies import load_policy
    except ModuleNotFoundError as exc:  # pragma: no cover - older checkouts
        if exc.name != "puma560.benchmarks.policies":
            raise
        from puma560 import controllers

        return controllers.make_controller(spec, env)
    return load_policy(spec, env)


# ----------------------------------------------------------------------------- simulation


@dataclass
class EpisodeTrace:
    """One policy's episode, sampled at the video frames.

    Attributes
    ----------
    label : str
    t : ndarray, shape (n_frames,)
        Sim time of each frame, s.
    qpos : ndarray, shape (n_frames, nq)
        Joint positions, rad (the last finite state from a divergence on).
    q_ref : ndarray, shape (n_frames, n)
        Reference ``q_d(t)``, rad.
    error : ndarray, shape (n_frames, n)
        Tracking error ``q - q_d``, rad.
    fault_profile : ndarray, shape (n_frames, n)
        Largest fault profile gamma(t) of (4) per joint (``info["fault_profile"]``).
    faults : list of dict
        The fault specs (``effect_specs()["faults"]``).
    diverged_at : float or None
        Time of divergence (``info["diverged"]``), s.
    sim_seconds : float
        Wall time of the simulation, s.
    """

    label: str
    t: np.ndarray
    qpos: np.ndarray
    q_ref: np.ndarray
    error: np.ndarray
    fault_profile: np.ndarray
    faults: list[dict] = field(default_factory=list)
    diverged_at: float | None = None
    sim_seconds: float = 0.0


def frame_steps(n_frames: int, fps: float, control_dt: float) -> np.ndarray:
    """Control step of each frame: ``round(i / (fps * control_dt))``, i = 0..n_frames-1."""
    return np.rint(np.arange(n_frames) / (fps * control_dt)).astype(np.int64)


def simulate_episode(policy: Any, env: Any, *, n_frames: int, fps: float, seed: int, label: str = "",
                     bar: Any = None) -> EpisodeTrace:
    """Run one episode of ``policy`` on ``env``, keeping the state at each video frame.

    Parameters
    ----------
    policy : object with ``predict(obs, state=None, episode_start=None, deterministic=True)``
    env : gymnasium.Env
        A :class:`envs.Puma560Env` (possibly wrapped); its episode must last at least
        ``(n_frames - 1) / fps`` s.
    n_frames, fps : int, float
        Frames kept, at ``t_i = i / fps``.
    seed : int
        ``env.reset(seed=seed)``.
    bar : tqdm, optional
        Advanced by the number of control steps.

    Returns
    -------
    EpisodeTrace
    """
    base = env.unwrapped
    n = base.active_joints
    steps = frame_steps(n_frames, fps, base.control_dt)
    if steps[-1] > base.max_steps:
        raise ValueError(f"the episode ({base.duration} s) is shorter than the video ({(n_frames - 1) / fps:.3f} s)")
    nq = base.model.nq
    qpos = np.empty((n_frames, nq))
    q_ref = np.empty((n_frames, n))
    error = np.empty((n_frames, n))
    profile = np.empty((n_frames, n))
    t0 = time.perf_counter()
    obs, info = env.reset(seed=seed)
    faults = list(base.effect_specs()["faults"])
    state = None
    diverged_at = None
    step = 0
    done = False
    last_bar = 0
    for i, target in enumerate(steps):
        while step < target and not done:
            action, state = policy.predict(obs, state=state, episode_start=np.array([step == 0]), deterministic=True)
            obs, _, terminated, truncated, info = env.step(action)
            step += 1
            if info.get("diverged", False):
                diverged_at = float(info["t"])
            done = terminated or truncated
        if bar is not None and step - last_bar >= 500:
            bar.update(step - last_bar)
            last_bar = step
        # from the observation: after a divergence it is the last finite state
        qpos[i, :n] = obs[:n]
        qpos[i, n:] = 0.0
        q_ref[i] = obs[2 * n : 3 * n]
        error[i] = obs[:n] - obs[2 * n : 3 * n]
        profile[i] = info.get("fault_profile", np.zeros(n))
    if bar is not None:
        bar.update(step - last_bar)
    return EpisodeTrace(label=label, t=steps * base.control_dt, qpos=qpos, q_ref=q_ref, error=error,
                        fault_profile=profile, faults=faults, diverged_at=diverged_at,
                        sim_seconds=time.perf_counter() - t0)


def _simulate_named(env_id: str, env_kwargs: dict, duration: float, label: str, spec: Any, n_frames: int,
                    fps: int, seed: int, progress: bool = False) -> EpisodeTrace:
    """Build the env and the policy and simulate one episode (also run in worker processes)."""
    import gymnasium as gym
    from tqdm import tqdm

    from puma560 import envs  # noqa: F401 - registers the ids

    env = gym.make(env_id, duration=float(duration), disable_env_checker=True, **env_kwargs)
    try:
        policy = _build_policy(spec, env)
        total = int(frame_steps(n_frames, fps, env.unwrapped.control_dt)[-1])
        with tqdm(total=total, desc=f"simulate {label}", unit="step", unit_scale=True, leave=False,
                  disable=not progress, mininterval=0.5) as bar:
            return simulate_episode(policy, env, n_frames=n_frames, fps=fps, seed=seed, label=label, bar=bar)
    finally:
        env.close()


def _simulate_all(items: list[tuple[str, Any]], *, env_id: str, env_kwargs: dict, duration: float, n_frames: int,
                  fps: int, seed: int, progress: bool, workers: int) -> list[EpisodeTrace]:
    """Every policy's episode, in ``workers`` processes when the policies are names."""
    jobs = [(env_id, env_kwargs, duration, label, spec, n_frames, fps, seed) for label, spec in items]
    if workers <= 1 or len(items) == 1 or not all(isinstance(spec, (str, dict)) for _, spec in items):
        return [_simulate_named(*job, progress=progress) for job in jobs]
    from .executor import Executor

    return Executor(min(workers, len(items)), progress="simulate" if progress else False).map(_simulate_job, jobs)


def _simulate_job(job: tuple) -> EpisodeTrace:
    return _simulate_named(*job)


# ----------------------------------------------------------------------------- rendering


class TileRenderer:
    """Renders the arm at stored joint positions, offscreen, at one tile size.

    Parameters
    ----------
    model : mujoco.MjModel
        The env's model; a copy is rendered (its offscreen buffer is resized to the tile
        and its multisampling set by ``quality``).
    width, height : int
        Tile size, pixels.
    camera : str
        ``"video"`` (:data:`VIDEO_CAMERA`) or a camera of the model (``front``, ``side``).
    quality : {"fast", "high"}
        See :data:`QUALITIES`.
    ghost : bool
        Also draw a translucent arm at the reference.
    """

    def __init__(self, model: Any, width: int, height: int, *, camera: str = "video",
                 quality: str = "fast", ghost: bool = False):
        import mujoco

        from puma560.envs.puma560_env import make_renderer

        if quality not in QUALITIES:
            raise ValueError(f"quality must be one of {sorted(QUALITIES)}, found {quality!r}")
        preset = QUALITIES[quality]
        self._mj = mujoco
        m = copy.deepcopy(model)
        m.vis.global_.offwidth = max(int(m.vis.global_.offwidth), width) if quality == "high" else width
        m.vis.global_.offheight = max(int(m.vis.global_.offheight), height) if quality == "high" else height
        m.vis.quality.offsamples = preset["offsamples"]
        if camera == "video":
            cam = mujoco.MjvCamera()
            cam.type = mujoco.mjtCamera.mjCAMERA_FREE
            cam.lookat[:] = VIDEO_CAMERA["lookat"]
            cam.distance = VIDEO_CAMERA["distance"]
            cam.azimuth = VIDEO_CAMERA["azimuth"]
            cam.elevation = VIDEO_CAMERA["elevation"]
            self.camera: Any = cam
        elif isinstance(camera, str) and mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_CAMERA, camera) >= 0:
            self.camera = camera
        else:
            names = ["video"] + [m.camera(i).name for i in range(m.ncam)]
            raise ValueError(f"camera must be one of {names}, found {camera!r}")
        self.model = m
        self.data = mujoco.MjData(m)
        self.ghost_data = mujoco.MjData(m) if ghost else None
        self.renderer = make_renderer(m, height, width)
        flags = self.renderer.scene.flags
        flags[mujoco.mjtRndFlag.mjRND_SHADOW] = int(preset["shadow"])
        flags[mujoco.mjtRndFlag.mjRND_REFLECTION] = int(preset["reflection"])
        self._option = mujoco.MjvOption()
        self._perturb = mujoco.MjvPerturb()
        self._out = np.empty((height, width, 3), dtype=np.uint8)

    def render(self, qpos: np.ndarray, q_ref: np.ndarray | None = None) -> np.ndarray:
        """RGB frame ``(height, width, 3)`` uint8 of the arm at ``qpos`` (and the ghost at ``q_ref``).

        The returned array is reused by the next call.
        """
        mj, m, d = self._mj, self.model, self.data
        d.qpos[:] = qpos
        mj.mj_kinematics(m, d)
        mj.mj_camlight(m, d)
        self.renderer.update_scene(d, camera=self.camera, scene_option=self._option)
        if self.ghost_data is not None and q_ref is not None:
            g = self.ghost_data
            g.qpos[:] = 0.0
            g.qpos[: len(q_ref)] = q_ref
            mj.mj_kinematics(m, g)
            scn = self.renderer.scene
            first = scn.ngeom
            mj.mjv_addGeoms(m, g, self._option, self._perturb, mj.mjtCatBit.mjCAT_DYNAMIC, scn)
            for k in range(first, scn.ngeom):
                geom = scn.geoms[k]
                geom.rgba[:] = _GHOST_RGBA
                geom.size[:] = geom.size * _GHOST_INFLATE
                geom.matid = -1
                geom.segid = -1
        return self.renderer.render(out=self._out)

    def close(self) -> None:
        self.renderer.close()


def _fault_text(spec: dict) -> str:
    kind, joint = spec.get("type", "?"), spec.get("joint", "?")
    what = fault_label(spec)  # each type's label (envs.effects)
    window = f"from {spec.get('onset', 0.0):g} s" + (f" to {spec['end']:g} s" if spec.get("end") is not None else "")
    return f"J{joint} {what} {window}"


class _Overlay:
    """Draws the text, the fault list and the |e| strip chart of each tile (Pillow)."""

    LOG_LO, LOG_HI = -6.0, 0.0  # strip chart range: 1e-6 .. 1 rad

    def __init__(self, width: int, height: int, duration: float):
        from PIL import ImageFont

        self.w, self.h, self.duration = width, height, duration
        self.big = ImageFont.load_default(size=max(10, height // 22))
        self.small = ImageFont.load_default(size=max(9, height // 34))
        self.line = max(10, height // 34) + 3
        self.chart_h = max(24, height // 7)
        self.chart_top = height - self.chart_h - 6
        self._masks: dict[tuple, Any] = {}

    def static_text(self, img: Any, xy: tuple[float, float], text: str, font: Any, fill: tuple) -> tuple:
        """Paste ``text`` (rasterised once, then cached) at ``xy``; returns its bbox.

        Pillow rasterises every ``draw.text`` call anew (~0.5 ms); the labels that
        do not change from frame to frame are pasted from a cached mask instead.
        """
        mask, (left, top, right, bottom) = self._mask(text, font)
        x, y = int(round(xy[0])), int(round(xy[1]))
        img.paste(fill, (x, y), mask)
        return (x + left, y + top, x + right, y + bottom)

    def _mask(self, text: str, font: Any) -> tuple:
        from PIL import Image, ImageDraw

        key = (text, id(font))
        if key not in self._masks:
            left, top, right, bottom = font.getbbox(text)
            mask = Image.new("L", (max(1, right), max(1, bottom)), 0)
            ImageDraw.Draw(mask).text((0, 0), text, font=font, fill=255)
            self._masks[key] = (mask, (left, top, right, bottom))
        return self._masks[key]

    def shade(self, tile: np.ndarray, n_faults: int) -> None:
        """Darken the panels behind the text (in place, numpy) for legibility."""
        top = 2 * (max(10, self.h // 22) + 4) + 2 * self.line
        lo = self.chart_top - 4
        np.right_shift(tile[:top], 1, out=tile[:top])  # halve: in place, no float copy
        np.right_shift(tile[lo:], 1, out=tile[lo:])

    def _y_of(self, err_norm: np.ndarray) -> np.ndarray:
        x = np.log10(np.maximum(err_norm, 10.0 ** self.LOG_LO))
        frac = (np.clip(x, self.LOG_LO, self.LOG_HI) - self.LOG_LO) / (self.LOG_HI - self.LOG_LO)
        return self.chart_top + self.chart_h - frac * self.chart_h

    def draw(self, img: Any, draw: Any, x0: int, y0: int, trace: EpisodeTrace, i: int, chart_y: np.ndarray,
             chart_x: np.ndarray) -> None:
        t = trace.t[i]
        pad = 6
        bh = max(10, self.h // 22) + 4
        label = self.static_text
        label(img, (x0 + pad, y0 + 4), trace.label, self.big, _WHITE)
        draw.text((x0 + pad, y0 + 4 + bh), f"t = {t:6.2f} s", font=self.big, fill=_WHITE)
        e = trace.error[i] * 1e3
        per_joint = "  ".join(f"e{j + 1} {v:+8.3f}" for j, v in enumerate(e))
        draw.text((x0 + pad, y0 + 4 + 2 * bh), f"{per_joint}  mrad", font=self.small, fill=_WHITE)
        draw.text((x0 + pad, y0 + 4 + 2 * bh + self.line), f"|e| = {float(np.linalg.norm(e)):.3f} mrad",
                  font=self.small, fill=_YELLOW)
        # faults: grey before onset, red from it
        y = y0 + self.chart_top - len(trace.faults) * self.line - 4
        for spec in trace.faults:
            j = int(spec.get("joint", 1)) - 1
            onset, end = float(spec.get("onset", 0.0)), spec.get("end")
            active = t >= onset and (end is None or t < end) and 0 <= j < trace.fault_profile.shape[1] \
                and trace.fault_profile[i, j] > 0.0
            text = _fault_text(spec)
            if active:
                left, top, right, bottom = self._mask("! " + text, self.small)[1]
                draw.rectangle((x0 + pad + left - 2, y + top - 1, x0 + pad + right + 2, y + bottom + 1), fill=_RED)
                label(img, (x0 + pad, y), "! " + text, self.small, _WHITE)
            else:
                left, top, right, bottom = self._mask("  " + text, self.small)[1]
                draw.rectangle((x0 + pad + left - 2, y + top - 1, x0 + pad + right + 2, y + bottom + 1), fill=(30, 30, 30))
                label(img, (x0 + pad, y), "  " + text, self.small, _GREY)
            y += self.line
        # strip chart of |e| (log scale), decades 1e-6..1 rad, fault onsets, cursor
        top, bottom = y0 + self.chart_top, y0 + self.chart_top + self.chart_h
        for dec in range(int(self.LOG_LO), int(self.LOG_HI) + 1, 2):
            yy = y0 + float(self._y_of(np.array([10.0 ** dec]))[0])
            draw.line((x0 + pad, yy, x0 + self.w - pad, yy), fill=(80, 80, 80))
            label(img, (x0 + self.w - pad - 34, yy - self.line + 2), f"1e{dec}", self.small, _GREY)
        for spec in trace.faults:
            xx = x0 + pad + (self.w - 2 * pad) * min(1.0, float(spec.get("onset", 0.0)) / self.duration)
            draw.line((xx, top, xx, bottom), fill=_RED)
        label(img, (x0 + pad, top - 1), "|e| rad", self.small, _GREY)
        if i >= 1:
            pts = np.stack([x0 + chart_x[: i + 1], y0 + chart_y[: i + 1]], axis=1).ravel().tolist()
            draw.line(pts, fill=_YELLOW, width=2)
        cx = x0 + chart_x[i]
        draw.line((cx, top, cx, bottom), fill=_WHITE)
        if trace.diverged_at is not None and t >= trace.diverged_at:
            draw.text((x0 + pad, y0 + self.h // 2), f"DIVERGED at t = {trace.diverged_at:.3f} s",
                      font=self.big, fill=_RED)


# ----------------------------------------------------------------------------- main entry


def render_video(
    policies: Any,
    *,
    env_id: str = "Puma560Fault-v0",
    env_kwargs: dict[str, Any] | None = None,
    duration: float = 40.0,
    fps: int = 30,
    size: Any = None,
    out: str | os.PathLike = "results/fault.mp4",
    seed: int = 0,
    progress: bool = True,
    ghost: bool = False,
    quality: str = "fast",
    camera: str = "video",
    crf: int = 20,
    workers: int | None = None,
    params: str = "paper",
    policy_kwargs: dict[str, Any] | None = None,
) -> Path:
    """Render one episode per policy to an MP4, tiled side by side, with overlays.

    Parameters
    ----------
    policies : str or sequence
        Policy specs (:mod:`benchmarks.policies`: controller names, shipped RL names,
        ``.zip`` paths, ``package.module:factory``), a comma-separated string of them, or
        ``(label, policy)`` pairs with a ``predict``.  1 to 9; tiled in one row up to 3, 2 x 2 for 4.
    params, policy_kwargs :
        The controllers' parameter set and overrides (:func:`benchmarks.policies.load_policy`;
        ``policy_kwargs`` for every policy or ``{spec: {...}}`` per policy).
    env_id : str
        A registered env id (``import envs`` registers ``Puma560-v0`` / ``Puma560Fault-v0``).
    env_kwargs : dict, optional
        ``gym.make`` keyword arguments (not ``duration``: use ``duration``).
    duration : float
        Video length, s of sim time; the video has ``round(duration * fps)`` frames.
    fps : int
        Frames per second of sim time (the video plays in real time).
    size : "WxH", (W, H) or None
        One tile, pixels (even, 64-1920).  The frame is ``cols * W`` x ``rows * H``.
        None: :func:`default_tile_size` (480 x 480 up to 2 tiles, 360 x 360 from 3,
        so that the 4-tile 40 s fault video stays within ~2 min on 2 CPU cores).
    out : path
        The MP4, written atomically; a sidecar ``OUT.json`` records the parameters,
        the seed, the versions and the measured timings.
    seed : int
        ``env.reset(seed=seed)`` for every policy (same scenario).
    progress : bool
        tqdm bars (simulation, rendering) on stderr.
    ghost : bool
        Draw a translucent green arm at the reference ``q_d(t)``.
    quality : {"fast", "high"}
        See :data:`QUALITIES`.
    camera : str
        ``"video"`` (:data:`VIDEO_CAMERA`, framing the arm) or a camera of the model
        (``"front"``, ``"side"``).
    crf : int
        x264 constant rate factor, 0-51 (lower is better; 20 is visually lossless-ish).
    workers : int, optional
        Processes simulating the episodes (default ``min(2, cpu count)``; 1: in this
        process).  The trajectories do not depend on it.

    Returns
    -------
    pathlib.Path
        ``out``.

    Raises
    ------
    ValueError
        Unknown policy or env id, bad size/fps/duration/crf/quality/camera, JSON-invalid kwargs.
    RuntimeError
        No offscreen GL backend (the message names the packages to install).
    """
    items = _policy_items(policies)
    if params != "paper" or policy_kwargs:
        from puma560.benchmarks.policies import kwargs_for

        names = [spec for _, spec in items if isinstance(spec, str)]
        items = [(label, {"policy": spec, "params": params,
                          "policy_kwargs": kwargs_for(spec, dict(policy_kwargs or {}), names)})
                 if isinstance(spec, str) else (label, spec) for label, spec in items]
    width, height = default_tile_size(len(items)) if size is None else parse_size(size)
    if isinstance(fps, bool) or not isinstance(fps, (int, np.integer)) or not 1 <= fps <= 240:
        raise ValueError(f"fps must be an integer in [1, 240], found {fps!r}")
    if isinstance(duration, bool) or not isinstance(duration, (int, float)) or not math.isfinite(duration) or duration <= 0:
        raise ValueError(f"duration must be a positive number of seconds, found {duration!r}")
    n_frames = int(round(duration * fps))
    if n_frames < 1:
        raise ValueError(f"duration * fps must give at least one frame, found {duration} s x {fps} fps")
    if quality not in QUALITIES:
        raise ValueError(f"quality must be one of {sorted(QUALITIES)}, found {quality!r}")
    if isinstance(crf, bool) or not isinstance(crf, (int, np.integer)) or not 0 <= crf <= 51:
        raise ValueError(f"crf must be an integer in [0, 51], found {crf!r}")
    env_kwargs = dict(env_kwargs or {})
    if "duration" in env_kwargs:
        raise ValueError("env_kwargs must not contain 'duration': pass duration= (the video length) instead")
    if "render_mode" in env_kwargs:
        raise ValueError("env_kwargs must not contain 'render_mode': the video renders from stored states")
    out = Path(out)
    if out.suffix.lower() != ".mp4":
        raise ValueError(f"out must be an .mp4 file, found {str(out)!r}")
    from .io import check_out_file

    check_out_file(out)  # a folder, under a file or not writable: refused before any frame is rendered

    select_gl_backend()
    import gymnasium as gym
    import imageio.v2 as imageio
    from PIL import Image, ImageDraw
    from tqdm import tqdm

    from puma560 import envs  # noqa: F401 - registers the ids

    from .io import atomic_path, atomic_write_json, versions

    if env_id not in gym.registry:
        raise ValueError(f"Unknown env id {env_id!r}. Registered Puma560 ids: {sorted(envs.ENV_IDS)}")

    if workers is None:
        workers = min(2, os.cpu_count() or 1)
    if isinstance(workers, bool) or not isinstance(workers, (int, np.integer)) or workers < 1:
        raise ValueError(f"workers must be a positive integer, found {workers!r}")

    # -- check the env and every policy here (clear errors before any worker starts)
    env = gym.make(env_id, duration=float(duration), disable_env_checker=True, **env_kwargs)
    try:
        for _, spec in items:
            _build_policy(spec, env)
        model = copy.deepcopy(env.unwrapped.model)
    finally:
        env.close()

    # -- simulate every episode, keeping the frames' states
    t_sim = time.perf_counter()
    traces = _simulate_all(items, env_id=env_id, env_kwargs=env_kwargs, duration=float(duration), n_frames=n_frames,
                           fps=int(fps), seed=int(seed), progress=progress, workers=int(workers))
    t_sim = time.perf_counter() - t_sim

    # -- render, compose, encode
    rows, cols = grid_shape(len(traces))
    frame = np.zeros((rows * height, cols * width, 3), dtype=np.uint8)
    overlay = _Overlay(width, height, float(duration))
    pad = 6
    chart_x = [pad + (width - 2 * pad) * np.clip(tr.t / duration, 0.0, 1.0) for tr in traces]
    chart_y = [overlay._y_of(np.linalg.norm(tr.error, axis=1)) for tr in traces]
    tiles = TileRenderer(model, width, height, camera=camera, quality=quality, ghost=ghost)
    t_render = t_compose = t_encode = 0.0
    t0 = time.perf_counter()
    try:
        with atomic_path(out, suffix=".mp4") as tmp:
            writer = imageio.get_writer(tmp, format="FFMPEG", mode="I", fps=fps, codec="libx264", quality=None,
                                        macro_block_size=2, pixelformat="yuv420p", ffmpeg_log_level="error",
                                        output_params=["-crf", str(int(crf)), "-preset", "veryfast"])
            try:
                for i in tqdm(range(n_frames), desc=f"render {out.name}", unit="frame", leave=False,
                              disable=not progress, mininterval=0.5):
                    a = time.perf_counter()
                    for k, tr in enumerate(traces):
                        r, c = divmod(k, cols)
                        tile = frame[r * height : (r + 1) * height, c * width : (c + 1) * width]
                        tile[:] = tiles.render(tr.qpos[i], tr.q_ref[i] if ghost else None)
                        overlay.shade(tile, len(tr.faults))
                    b = time.perf_counter()
                    img = Image.fromarray(frame)
                    draw = ImageDraw.Draw(img)
                    for k, tr in enumerate(traces):
                        r, c = divmod(k, cols)
                        overlay.draw(img, draw, c * width, r * height, tr, i, chart_y[k], chart_x[k])
                    composed = np.asarray(img)
                    c_ = time.perf_counter()
                    writer.append_data(composed)
                    d_ = time.perf_counter()
                    t_render += b - a
                    t_compose += c_ - b
                    t_encode += d_ - c_
            finally:
                writer.close()
    finally:
        tiles.close()
    wall = time.perf_counter() - t0
    n_tiles = n_frames * len(traces)
    timings = {
        "simulate_s": {tr.label: round(tr.sim_seconds, 3) for tr in traces},
        "simulate_wall_s": round(t_sim, 3),
        "workers": int(workers),
        "render_s": round(t_render, 3),
        "overlay_s": round(t_compose, 3),
        "encode_s": round(t_encode, 3),
        "video_wall_s": round(wall, 3),
        "total_s": round(wall + t_sim, 3),
        "frames": n_frames,
        "tiles": n_tiles,
        "tiles_per_s_render": round(n_tiles / t_render, 2) if t_render > 0 else None,
        "frames_per_s_wall": round(n_frames / wall, 2) if wall > 0 else None,
    }
    summary = {
        tr.label: {
            "rms_error_rad": np.sqrt(np.mean(tr.error**2, axis=0)).tolist(),
            "max_abs_error_rad": np.max(np.abs(tr.error), axis=0).tolist(),
            "diverged_at_s": tr.diverged_at,
        }
        for tr in traces
    }
    atomic_write_json(out.with_name(out.name + ".json"), {
        "video": out.name,
        "policies": [label for label, _ in items],
        "env_id": env_id,
        "env_kwargs": env_kwargs,
        "duration_s": float(duration),
        "fps": int(fps),
        "tile_size": [width, height],
        "frame_size": [cols * width, rows * height],
        "grid": [rows, cols],
        "quality": quality,
        "camera": camera,
        "ghost": bool(ghost),
        "crf": int(crf),
        "seed": int(seed),
        "mujoco_gl": os.environ.get("MUJOCO_GL", ""),
        "faults": traces[0].faults,
        "frame_errors": summary,
        "timings": timings,
        "versions": versions(),
    })
    return out


# ----------------------------------------------------------------------------- CLI


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--policies", default=",".join(DEFAULT_POLICIES),
                        help="comma-separated policy specs (names, .zip paths, package.module:factory), 1-9 "
                             "(default: %(default)s)")
    from .policies import add_policy_options

    add_policy_options(parser)
    parser.add_argument("--env", default="Puma560Fault-v0", help="env id (default: %(default)s)")
    parser.add_argument("--env-kwargs", default="{}", help="gym.make kwargs as JSON, e.g. '{\"faults\": null}'")
    parser.add_argument("--duration", type=float, default=40.0, help="video length, s of sim time (default: %(default)s)")
    parser.add_argument("--fps", type=int, default=30, help="frames per sim second (default: %(default)s)")
    parser.add_argument("--size", default=None,
                        help="one tile, WIDTHxHEIGHT pixels, even (default: 480x480 up to 2 tiles, 360x360 from 3)")
    parser.add_argument("--out", default="results/fault.mp4", help="output .mp4 (default: %(default)s)")
    parser.add_argument("--seed", type=int, default=0, help="env.reset seed (default: %(default)s)")
    parser.add_argument("--quality", choices=sorted(QUALITIES), default="fast",
                        help="fast: no shadows/reflections/MSAA; high: the model's visuals (default: %(default)s)")
    parser.add_argument("--camera", default="video",
                        help="video (a free camera framing the arm) or a camera of the model: front, side (default: %(default)s)")
    parser.add_argument("--ghost", action="store_true", help="draw a translucent arm at the reference q_d(t)")
    parser.add_argument("--crf", type=int, default=20, help="x264 quality, 0-51, lower is better (default: %(default)s)")
    parser.add_argument("--workers", type=int, default=None,
                        help="processes simulating the episodes (default: min(2, cpu count))")
    from .cli import add_progress_argument

    add_progress_argument(parser, default=True)


def main(args: argparse.Namespace) -> int:
    from .policies import policy_run_args

    try:
        env_kwargs = json.loads(args.env_kwargs)
    except json.JSONDecodeError as exc:
        raise ValueError(f"--env-kwargs must be a JSON object, found {args.env_kwargs!r} ({exc})") from None
    if not isinstance(env_kwargs, dict):
        raise ValueError(f"--env-kwargs must be a JSON object, found {args.env_kwargs!r}")
    try:
        select_gl_backend()
    except RuntimeError as exc:
        print(f"puma560 video: error: {exc}", file=sys.stderr)
        return 3
    path = render_video(args.policies, env_id=args.env, env_kwargs=env_kwargs, duration=args.duration, fps=args.fps,
                        size=None if args.size is None else parse_size(args.size), out=args.out, seed=args.seed, progress=args.progress,
                        ghost=args.ghost, quality=args.quality, camera=args.camera, crf=args.crf,
                        workers=args.workers, **policy_run_args(args))
    meta = json.loads(path.with_name(path.name + ".json").read_text())
    tm = meta["timings"]
    import logging

    logging.getLogger(__name__).info(f"wrote {path} ({meta['frame_size'][0]}x{meta['frame_size'][1]}, {tm['frames']} frames): "
          f"simulate {tm['simulate_wall_s']:.1f} s ({tm['workers']} workers), render {tm['render_s']:.1f} s "
          f"({tm['tiles_per_s_render']} tiles/s), overlay {tm['overlay_s']:.1f} s, encode {tm['encode_s']:.1f} s, "
          f"total {tm['total_s']:.1f} s")
    return 0
