"""Shipped RL policies: metadata schema, safe loading, and a 1 kHz ``predict`` like the controllers'.

A policy is ``NAME.zip`` (the stable-baselines3 model) with ``NAME.json`` beside it
(the metadata, :data:`METADATA_SCHEMA`).  :func:`load_rl_policy` returns an
:class:`RLPolicy` whose ``predict(obs, state=None, episode_start=None,
deterministic=True)`` takes the env's raw observation ``[q, qd, q_d, qd_d, qdd_d]``
at every 1 ms step, exactly as a controller of :mod:`controllers` does, and does
the hold, the residual and the feature scaling internally (with the same
:class:`benchmarks.rl.envs.ControlCore` as training).  Any evaluation loop that
runs a controller therefore runs an RL policy on the same plant, scenarios and
time grid.

Safety
------
Loading an SB3 zip unpickles Python objects, which can run arbitrary code.
:func:`load_rl_policy` therefore loads only

* a bare ``NAME`` (letters, digits, ``_ - .``), resolved to ``models/policies/NAME.zip``, or
* a path to a ``.zip`` that the user gave explicitly (e.g. on the command line),

never a file found by searching.  Before unpickling, the ``NAME.json`` beside the
zip must exist, follow :data:`METADATA_SCHEMA`, and record the zip's SHA-256,
which must match: a zip swapped after training is refused.  Only load policies
from sources you trust.
"""

from __future__ import annotations

import hashlib
import json
import re
from pathlib import Path
from typing import Any

import numpy as np

from .envs import ControlCore

__all__ = ["POLICY_DIR", "METADATA_SCHEMA", "RLPolicy", "load_rl_policy", "resolve_policy_path",
           "validate_metadata", "available_policies", "sha256_file", "ALGOS"]

#: Where shipped policies live.
POLICY_DIR = Path(__file__).resolve().parents[2] / "models" / "policies"

ALGOS = ("sac", "td3", "ppo")

_RMSE = {"type": "object", "required": ["rmse", "mean_rmse", "diverged"],
         "properties": {"rmse": {"type": "array", "items": {"type": ["number", "null"]}},
                        "mean_rmse": {"type": ["number", "null"]}, "diverged": {"type": "boolean"},
                        "steps": {"type": "integer"}}}

#: JSON schema of NAME.json (draft 2020-12).
METADATA_SCHEMA: dict[str, Any] = {
    "$schema": "https://json-schema.org/draft/2020-12/schema",
    "title": "puma560 RL policy metadata",
    "type": "object",
    "required": ["schema_version", "name", "algo", "env_id", "env_kwargs", "control_dt", "control_period",
                 "residual", "base", "core", "reward", "timesteps", "seed", "wall_time_s", "steps_per_s",
                 "hyperparameters", "scenario_distribution", "versions", "evaluation", "training_curve",
                 "zip_sha256", "selection"],
    "properties": {
        "schema_version": {"const": 1},
        "name": {"type": "string", "pattern": r"^[A-Za-z0-9_.-]+$"},
        "algo": {"enum": list(ALGOS)},
        "env_id": {"type": "string"},
        "env_kwargs": {"type": "object"},
        "control_dt": {"type": "number", "exclusiveMinimum": 0},
        "control_period": {"type": "number", "exclusiveMinimum": 0},
        "residual": {"type": "boolean"},
        "base": {"type": ["string", "null"]},
        "core": {"type": "object",
                 "required": ["hold_steps", "residual_base", "base_params", "action_scale", "base_scale",
                              "integral_time", "clip"],
                 "properties": {"hold_steps": {"type": "integer", "minimum": 1},
                                "action_scale": {"type": "array", "items": {"type": "number", "exclusiveMinimum": 0}},
                                "base_scale": {"type": "array", "items": {"type": "number", "exclusiveMinimum": 0}}}},
        "reward": {"type": "object", "required": ["error_scale", "error_clip", "action_penalty", "gamma"]},
        "timesteps": {"type": "integer", "minimum": 1},
        "env_steps": {"type": "integer", "minimum": 1},
        "seed": {"type": "integer"},
        "wall_time_s": {"type": "number", "minimum": 0},
        "steps_per_s": {"type": "number", "minimum": 0},
        "hyperparameters": {"type": "object"},
        "scenario_distribution": {"type": "object"},
        "versions": {"type": "object", "required": ["python", "stable-baselines3", "torch", "numpy"],
                     "additionalProperties": {"type": "string"}},
        "evaluation": {"type": "object", "required": ["duration_s", "scenarios"],
                       "properties": {"duration_s": {"type": "number"},
                                      "scenarios": {"type": "object", "additionalProperties": _RMSE},
                                      "baselines": {"type": "object",
                                                    "additionalProperties": {"type": "object",
                                                                             "additionalProperties": _RMSE}}}},
        "training_curve": {"type": "array", "items": {
            "type": "object", "required": ["timesteps", "wall_time_s", "mean_rmse"],
            "properties": {"timesteps": {"type": "integer"}, "wall_time_s": {"type": "number"},
                           "mean_rmse": {"type": "object", "additionalProperties": {"type": ["number", "null"]}}}}},
        "zip_sha256": {"type": "string", "pattern": "^[0-9a-f]{64}$"},
        "selection": {"enum": ["final", "checkpoint"]},
    },
}

_NAME = re.compile(r"^[A-Za-z0-9_.-]+$")



def algo_class(name: str):
    """The SB3 class of ``name`` (sac, td3, ppo)."""
    import stable_baselines3 as sb3

    table = {"sac": sb3.SAC, "td3": sb3.TD3, "ppo": sb3.PPO}
    if name not in table:
        raise ValueError(f"algo must be one of {sorted(table)}, got {name!r}")
    return table[name]

def validate_metadata(meta: Any) -> None:
    """Raise ValueError if ``meta`` does not follow :data:`METADATA_SCHEMA`."""
    import jsonschema

    try:
        jsonschema.validate(meta, METADATA_SCHEMA)
    except jsonschema.ValidationError as exc:
        where = "/".join(map(str, exc.absolute_path)) or "(top level)"
        raise ValueError(f"policy metadata invalid at {where}: {exc.message}") from None


def sha256_file(path: str | Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for chunk in iter(lambda: fh.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def available_policies() -> list[str]:
    """Names of the policies shipped in :data:`POLICY_DIR` (a zip with its json)."""
    if not POLICY_DIR.is_dir():
        return []
    return sorted(p.stem for p in POLICY_DIR.glob("*.zip") if p.with_suffix(".json").exists())


def resolve_policy_path(name_or_path: str | Path) -> Path:
    """``NAME`` -> ``models/policies/NAME.zip``; an explicit path to a ``.zip`` -> itself.

    Raises ValueError for anything else (see the module docstring, *Safety*).
    """
    text = str(name_or_path)
    if isinstance(name_or_path, str) and _NAME.match(text) and not text.endswith(".zip"):
        if text in (".", ".."):
            raise ValueError(f"policy name must be letters, digits, '_', '-' or '.', got {text!r}")
        path = POLICY_DIR / f"{text}.zip"
        if not path.is_file():
            raise ValueError(f"no policy named {text!r} in {POLICY_DIR}; available: {available_policies()}")
        return path
    path = Path(name_or_path)
    if path.suffix != ".zip":
        raise ValueError(f"policy must be a name in {POLICY_DIR} or an explicit path to a .zip, got {text!r}")
    if not path.is_file():
        raise ValueError(f"policy file {text!r} does not exist")
    return path


def read_metadata(zip_path: Path) -> dict[str, Any]:
    json_path = zip_path.with_suffix(".json")
    if not json_path.is_file():
        raise ValueError(f"policy {zip_path} has no metadata {json_path.name} beside it; refusing to load it")
    from puma560.benchmarks.io import read_json

    meta = read_json(json_path, "policy metadata")
    try:
        validate_metadata(meta)
    except ValueError as exc:
        raise ValueError(f"{json_path}: {exc}") from None
    return meta


class RLPolicy:
    """An SB3 model wrapped to act at 1 kHz on raw env observations (see the module docstring).

    Parameters
    ----------
    model : stable_baselines3 BaseAlgorithm
        Trained on :class:`benchmarks.rl.envs.RLControlWrapper` features.
    core : dict
        :class:`benchmarks.rl.envs.ControlCore` arguments (``meta["core"]``).
    active_joints, control_dt : int, float
        The env's (checked against the model's observation size).
    meta : dict, optional
        The metadata, kept as :attr:`meta`.
    """

    def __init__(self, model: Any, core: dict[str, Any], *, active_joints: int, control_dt: float,
                 meta: dict[str, Any] | None = None):
        self.model = model
        self.core = ControlCore(active_joints=active_joints, control_dt=control_dt, **core)
        shape = tuple(model.observation_space.shape)
        if shape != (self.core.n_features,):
            raise ValueError(f"Observation layout mismatch. The model expects {shape}, the core builds "
                             f"({self.core.n_features},) for {active_joints} joints")
        self.meta = meta or {}
        self.n = self.core.n

    @property
    def name(self) -> str:
        return str(self.meta.get("name", "rl"))

    def reset(self) -> None:
        """Forget all internal state (every env restarts at its next ``predict``)."""
        self.core.batch = 0

    def predict(self, observation, state=None, episode_start=None, deterministic: bool = True):
        """Torque for one 1 ms env step (SB3 ``PolicyPredictor`` protocol).

        Parameters
        ----------
        observation : ndarray, shape (5 n,) or (n_envs, 5 n)
            The env's raw observation.
        state : ignored, passed back.
        episode_start : ndarray of bool, shape (n_envs,), optional
            Where True, that env's hold, integral and base controller restart.
        deterministic : bool
            Passed to the network's ``predict`` (True: the mean action).

        Returns
        -------
        action : ndarray, shape (n,) or (n_envs, n)
            Joint torques, N m.
        state : the ``state`` argument
        """
        obs = np.asarray(observation, dtype=np.float64)
        single = obs.ndim == 1
        if single:
            obs = obs[None, :]
        n = self.n
        if obs.ndim != 2 or obs.shape[1] != 5 * n:
            raise ValueError(f"Observation shape mismatch. Expected {(5 * n,)} or (n_envs, {5 * n}), "
                             f"found {np.shape(observation)}")
        mask = None
        if episode_start is not None:
            mask = np.asarray(episode_start, dtype=bool).reshape(-1)
            if mask.shape != (obs.shape[0],):
                raise ValueError(f"episode_start shape mismatch. Expected {(obs.shape[0],)}, found {mask.shape}")
        core = self.core
        base = core.observe(obs, mask)
        act = core.counter % core.hold_steps == 0
        if act.any():
            feats = core.features(obs, base)[act]
            a = self._network(feats, deterministic)
            core.action[act] = np.clip(np.asarray(a, dtype=np.float64).reshape(-1, n), -1.0, 1.0)
        core.counter += 1
        tau = core.torque(base)
        return (tau[0].copy() if single else tau), state

    def _network(self, feats: np.ndarray, deterministic: bool) -> np.ndarray:
        """The SB3 model's action, computed with one torch thread.

        A matmul's reduction order depends on the thread count, and the closed loop
        amplifies last-bit differences; one thread (as in training) makes every
        evaluation bit-identical to the numbers in NAME.json on any machine setting.
        """
        import torch

        threads = torch.get_num_threads()
        if threads == 1:
            return self.model.predict(feats, deterministic=deterministic)[0]
        torch.set_num_threads(1)
        try:
            return self.model.predict(feats, deterministic=deterministic)[0]
        finally:
            torch.set_num_threads(threads)

    def __repr__(self) -> str:
        return f"RLPolicy({self.name!r}, control_period={self.core.control_period})"


def load_rl_policy(path: str | Path, env: Any = None, *, active_joints: int | None = None,
                   control_dt: float | None = None) -> RLPolicy:
    """Load a shipped or user-given policy as a 1 kHz :class:`RLPolicy`.

    Parameters
    ----------
    path : str or Path
        A name in ``models/policies/`` or an explicit path to ``NAME.zip`` (see *Safety*).
    env : gymnasium.Env, optional
        The evaluation env (source of ``active_joints`` and ``control_dt``, which
        must equal the training env's ``control_dt``).
    active_joints, control_dt : optional
        Without ``env``: taken from the metadata unless given.
    """
    zip_path = resolve_policy_path(path)
    meta = read_metadata(zip_path)
    digest = sha256_file(zip_path)
    if digest != meta["zip_sha256"]:
        raise ValueError(f"{zip_path.name}: SHA-256 {digest} does not match the metadata's {meta['zip_sha256']}; "
                         "refusing to unpickle a file that is not the one trained")
    if env is not None:
        base = getattr(env, "unwrapped", env)
        active_joints = int(getattr(base, "active_joints"))
        control_dt = float(getattr(base, "control_dt"))
    active_joints = int(meta["env_kwargs"].get("active_joints", 3)) if active_joints is None else active_joints
    control_dt = float(meta["control_dt"]) if control_dt is None else control_dt
    if abs(control_dt - meta["control_dt"]) > 1e-12:
        raise ValueError(f"control_dt mismatch: the policy was trained at {meta['control_dt']} s per env step, "
                         f"the env has {control_dt}")
    model = algo_class(meta["algo"]).load(str(zip_path), device="cpu")
    return RLPolicy(model, meta["core"], active_joints=active_joints, control_dt=control_dt, meta=meta)
