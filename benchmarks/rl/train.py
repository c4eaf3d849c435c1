"""``puma560 train``: train an SB3 policy (pure or residual) on fault-randomised episodes and ship it.

::

    puma560 train --algo {sac,td3,ppo} --env ID [--residual BASE] [--timesteps N]
                  [--seed S] [--out DIR/NAME]

* Output: ``DIR/NAME.zip`` and its card ``DIR/NAME.json``, by default
  ``results/policies/ALGO[_residual_BASE]`` relative to the current directory (never
  inside the installed package).  Shipping a policy with the package is explicit:
  ``--out models/policies/NAME`` in a checkout.

* Hyperparameters come from ``benchmarks/hyperparams/ALGO.yml`` in rl-baselines3-zoo's
  layout: the top-level key is the env id; ``n_timesteps``, ``policy``,
  ``env_kwargs``, ``env_wrapper`` (a list of ``{class: kwargs}``; only
  ``envs.RandomScenarioWrapper`` and ``benchmarks.rl.envs.RLControlWrapper`` are
  accepted, nothing is imported from the file), ``normalize`` (must be false: the
  observation scaling is fixed, see :mod:`benchmarks.rl.envs`), ``noise_type`` /
  ``noise_std`` (TD3), and every other key is an algorithm argument
  (``learning_rate``, ``buffer_size``, ``policy_kwargs`` as a mapping, ...).  Our
  extensions: ``residual_overrides`` (a mapping merged over the entry when
  ``--residual`` is given) and ``zero_init_actor`` (zero the actor's last layer,
  so that a residual policy starts as its base controller).
* Training episodes are fault-randomised (:func:`benchmarks.rl.envs.make_training_env`):
  the env id gives the plant (friction, reference, limits), its own faults and
  disturbances are replaced by a fresh :class:`envs.ScenarioSampler` draw at every
  reset.  The paper's fault scenario (71) is never trained on.
* An evaluation callback runs the policy, through :class:`benchmarks.rl.policy.RLPolicy`
  at 1 kHz like a controller, on the paper scenarios ``Puma560-v0`` and
  ``Puma560Fault-v0`` (full 40 s by default) every ``--eval-freq`` steps: the mean
  RMSE is logged to TensorBoard and stdout and stored as the training curve.  After
  each evaluation a complete package (zip + json, ``selection: "checkpoint"``) is
  written to ``LOG_DIR/latest/`` so an interrupted run still has a shippable policy.
* TensorBoard logs and periodic checkpoints go to ``--log-dir`` (default
  ``runs/rl/NAME``); wall time and steps/s are logged and stored in NAME.json.
* Threads: ``torch.set_num_threads(1)`` (the machines are shared; also needed for
  bit-identical reruns with the same seed).
* Optional extras (``pip install .[rl]``): without ``tensorboard`` training runs without
  TensorBoard logs (a warning says so); without ``rich`` the progress bar is a plain tqdm
  bar instead of SB3's rich one.
"""

from __future__ import annotations

import argparse
import copy
import json
import logging
import math
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

from .policy import algo_class  # the SB3 class of an algo name (policy.py loads with it too)

HELP = "train an RL baseline (SAC/TD3/PPO, pure or residual on a controller) into results/policies/ (--out models/policies/NAME ships it)"

HYPERPARAMS_DIR = Path(__file__).resolve().parents[1] / "hyperparams"
EVAL_ENV_IDS = ("Puma560-v0", "Puma560Fault-v0")
_NON_ALGO_KEYS = {"n_timesteps", "policy", "env_kwargs", "env_wrapper", "normalize", "noise_type", "noise_std",
                  "residual_overrides", "zero_init_actor", "eval_freq", "checkpoint_freq"}
_WRAPPERS = {"puma560.envs.RandomScenarioWrapper": "scenario", "puma560.benchmarks.rl.envs.RLControlWrapper": "control"}

__all__ = ["HELP", "add_arguments", "main", "train", "load_hyperparams", "algo_class",
           "evaluate_paper_scenarios", "rollout_rmse", "refresh_evaluation"]


log = logging.getLogger(__name__)


def tensorboard_available() -> bool:
    """Whether SB3 can write TensorBoard logs: its ``utils`` and ``logger`` modules import
    ``SummaryWriter`` from ``torch.utils.tensorboard`` and hold None when the ``tensorboard``
    package is missing (``configure_logger`` then raises ImportError)."""
    from stable_baselines3.common import logger as sb3_logger
    from stable_baselines3.common import utils as sb3_utils

    return all(getattr(m, "SummaryWriter", None) is not None for m in (sb3_utils, sb3_logger))


def rich_progress_available() -> bool:
    """Whether SB3's ``ProgressBarCallback`` works: it needs ``tqdm.rich`` (tqdm and ``rich``)
    and holds None in ``stable_baselines3.common.callbacks.tqdm`` otherwise."""
    from stable_baselines3.common import callbacks

    return getattr(callbacks, "tqdm", None) is not None


def _plain_progress_callback():
    """A plain tqdm progress bar over the RL steps, for when ``rich`` is not installed."""
    from stable_baselines3.common.callbacks import BaseCallback
    from tqdm import tqdm

    class PlainProgressBar(BaseCallback):
        def _on_training_start(self) -> None:
            self.bar = tqdm(total=self.locals["total_timesteps"] - self.model.num_timesteps, unit="step",
                            desc="train", mininterval=0.5)

        def _on_step(self) -> bool:
            self.bar.update(self.training_env.num_envs)
            return True

        def _on_training_end(self) -> None:
            self.bar.close()

    return PlainProgressBar()


def load_hyperparams(algo: str, env_id: str, *, residual: str | None = None,
                     path: str | Path | None = None) -> dict[str, Any]:
    """The entry ``env_id`` of ``hyperparams/ALGO.yml`` (with ``residual_overrides`` merged if residual)."""
    import yaml

    algo_class(algo)
    path = Path(path) if path is not None else HYPERPARAMS_DIR / f"{algo}.yml"
    if not path.is_file():
        raise ValueError(f"hyperparameter file {path} does not exist")
    table = yaml.safe_load(path.read_text()) or {}
    if env_id not in table:
        raise ValueError(f"{path.name} has no entry for env {env_id!r}; it has {sorted(table)}")
    entry = copy.deepcopy(table[env_id])
    overrides = entry.pop("residual_overrides", None) or {}
    if residual is not None:
        for key, value in overrides.items():
            if key == "env_wrapper":
                entry[key] = _merge_wrappers(entry.get(key, []), value)
            else:
                entry[key] = value
    return entry


def _wrapper_map(spec: Any) -> dict[str, dict[str, Any]]:
    if isinstance(spec, dict):
        spec = [spec]
    if not isinstance(spec, list):
        raise ValueError(f"env_wrapper must be a list of {{class: kwargs}}, got {spec!r}")
    out: dict[str, dict[str, Any]] = {}
    for item in spec:
        if isinstance(item, str):
            item = {item: {}}
        if not isinstance(item, dict) or len(item) != 1:
            raise ValueError(f"env_wrapper entries must be {{class: kwargs}}, got {item!r}")
        (name, kwargs), = item.items()
        if name not in _WRAPPERS:
            raise ValueError(f"env_wrapper {name!r} is not allowed; allowed: {sorted(_WRAPPERS)}")
        out[name] = dict(kwargs or {})
    return out


def _merge_wrappers(base: Any, over: Any) -> list[dict[str, Any]]:
    merged = _wrapper_map(base)
    for name, kwargs in _wrapper_map(over).items():
        merged.setdefault(name, {}).update(kwargs)
    return [{k: v} for k, v in merged.items()]


def rollout_rmse(policy: Any, env_id: str, *, duration: float = 40.0, seed: int = 0) -> dict[str, Any]:
    """One episode of ``policy`` on ``gym.make(env_id, duration=duration)`` through
    :func:`benchmarks.evaluate.evaluate`, the loop of the controllers' benchmark.

    Returns ``{"rmse": per-joint RMSE (rad), "mean_rmse", "diverged", "steps"}``; a
    diverged run's RMSE covers the steps before the divergence.
    """
    from puma560.benchmarks.evaluate import evaluate
    from puma560.benchmarks.metrics import episode_metrics

    m = episode_metrics(evaluate(policy, env_id, env_kwargs={}, duration=duration, seed=seed, record=False))
    return {"rmse": m["rmse"], "mean_rmse": float(m["rmse_mean"]), "diverged": m["diverged"], "steps": m["steps"]}


def evaluate_paper_scenarios(policy: Any, *, duration: float = 40.0,
                             env_ids: tuple[str, ...] = EVAL_ENV_IDS) -> dict[str, dict[str, Any]]:
    """:func:`rollout_rmse` on each paper scenario."""
    return {env_id: rollout_rmse(policy, env_id, duration=duration) for env_id in env_ids}


def _make_callback_class():
    from stable_baselines3.common.callbacks import BaseCallback

    class EvalCurveCallback(BaseCallback):
        """Evaluate on the paper scenarios every ``eval_freq`` steps; record the curve; package ``latest``."""

        def __init__(self, *, eval_freq: int, eval_duration: float, make_policy, package, t0: float,
                     max_wall_s: float | None = None):
            super().__init__(verbose=0)
            self.max_wall_s = max_wall_s
            self.stopped_by_wall = False
            self.eval_freq = eval_freq
            self.eval_duration = eval_duration
            self.make_policy = make_policy
            self.package = package
            self.t0 = t0
            self.curve: list[dict[str, Any]] = []
            self.eval_time = 0.0

        def _on_step(self) -> bool:
            if self.eval_freq > 0 and self.n_calls % self.eval_freq == 0:
                self.evaluate()
            if self.max_wall_s is not None and time.perf_counter() - self.t0 > self.max_wall_s:
                self.stopped_by_wall = True
                log.info("[train] wall-time budget %.0fs reached at %d steps; stopping", self.max_wall_s,
                         self.num_timesteps)
                return False
            return True

        def evaluate(self) -> dict[str, Any]:
            t = time.perf_counter()
            results = evaluate_paper_scenarios(self.make_policy(), duration=self.eval_duration)
            self.eval_time += time.perf_counter() - t
            wall = time.perf_counter() - self.t0
            point = {"timesteps": int(self.num_timesteps), "wall_time_s": wall,
                     "mean_rmse": {k: v["mean_rmse"] for k, v in results.items()},
                     "diverged": {k: v["diverged"] for k, v in results.items()}}
            self.curve.append(point)
            for k, v in results.items():
                self.logger.record(f"eval/{k}/mean_rmse", v["mean_rmse"])
            train_wall = max(wall - self.eval_time, 1e-9)
            log.info(f"[eval] steps={self.num_timesteps} wall={wall:.0f}s train_steps/s={self.num_timesteps / train_wall:.1f} "
                  + " ".join(f"{k}={v['mean_rmse']:.5f}{'(diverged)' if v['diverged'] else ''}"
                             for k, v in results.items()))
            self.package(results, self.curve, selection="checkpoint", wall=wall, eval_time=self.eval_time)
            return results

    return EvalCurveCallback


def train(algo: str, env_id: str, *, residual: str | None = None, timesteps: int | None = None, seed: int = 0,
          out: str | Path, log_dir: str | Path | None = None, eval_freq: int | None = None,
          eval_duration: float = 40.0, checkpoint_freq: int | None = None, progress_bar: bool = False,
          baselines: tuple[str, ...] = ("pid", "ctc"), hyperparams_path: str | Path | None = None,
          tensorboard: bool = True, max_wall_s: float | None = None, return_model: bool = False):
    """Train, evaluate and write ``OUT.zip`` + ``OUT.json``; return the metadata (and the model if ``return_model``).

    Parameters
    ----------
    algo : {"sac", "td3", "ppo"}
    env_id : str
        ``Puma560-v0`` or ``Puma560Fault-v0`` (the YAML key and the plant).
    residual : str, optional
        Base controller name: action = base torque + residual.
    timesteps : int, optional
        RL steps (default: the YAML's ``n_timesteps``).  Env steps = timesteps * hold_steps.
    seed : int
    out : path
        ``DIR/NAME`` (``.zip`` and ``.json`` are added).
    log_dir : path, optional
        TensorBoard logs, checkpoints and ``latest/`` (default ``runs/rl/NAME``).
    eval_freq, checkpoint_freq : int, optional
        In RL steps (default from the YAML, else timesteps // 10; 0 disables).
    eval_duration : float
        s per evaluation episode (40: the paper's runs).
    max_wall_s : float, optional
        Stop training once this many seconds have passed (the metadata records the
        timesteps actually trained and ``stopped_by_wall_time``).
    baselines : tuple of str
        Controllers evaluated by the same loop at the end, for the metadata.
    """
    import gymnasium as gym  # noqa: F401
    import torch
    from stable_baselines3.common.callbacks import CallbackList, CheckpointCallback
    from stable_baselines3.common.monitor import Monitor
    from stable_baselines3.common.noise import NormalActionNoise
    from stable_baselines3.common.vec_env import DummyVecEnv

    from puma560 import controllers
    from puma560 import envs
    from puma560.benchmarks.io import atomic_path, atomic_write_json, versions

    from .envs import CORE_DEFAULTS, make_training_env
    from .policy import RLPolicy, sha256_file, validate_metadata

    cls = algo_class(algo)
    if env_id not in envs.ENV_IDS:
        raise ValueError(f"env must be one of {sorted(envs.ENV_IDS)}, got {env_id!r}")
    if residual is not None and residual not in controllers.available():
        raise ValueError(f"residual must be one of {controllers.available()}, got {residual!r}")
    if isinstance(seed, bool) or not isinstance(seed, int):
        raise ValueError(f"seed must be an integer, got {seed!r}")
    hp = load_hyperparams(algo, env_id, residual=residual, path=hyperparams_path)
    if timesteps is None:
        timesteps = int(float(hp.get("n_timesteps", 0)))
    if isinstance(timesteps, bool) or not isinstance(timesteps, int) or timesteps < 1:
        raise ValueError(f"timesteps must be a positive integer, got {timesteps!r}")
    if hp.get("normalize", False):
        raise ValueError("normalize: true is not supported: the observation scaling is fixed (benchmarks.rl.envs)")
    out = Path(out)
    name = out.name
    if out.suffix == ".zip":
        name = out.stem
        out = out.with_suffix("")
    log_dir = Path(log_dir) if log_dir is not None else Path("runs") / "rl" / name
    eval_freq = int(hp.get("eval_freq", max(timesteps // 10, 1))) if eval_freq is None else int(eval_freq)
    checkpoint_freq = (int(hp.get("checkpoint_freq", max(timesteps // 10, 1))) if checkpoint_freq is None
                       else int(checkpoint_freq))

    wrappers = _wrapper_map(hp.get("env_wrapper", []))
    distribution = wrappers.get("puma560.envs.RandomScenarioWrapper", {}).get("distribution", {})
    control = dict(wrappers.get("puma560.benchmarks.rl.envs.RLControlWrapper", {}))
    control["residual_base"] = residual
    if residual is None:
        control.pop("base_params", None)
    algo_kwargs = {k: v for k, v in hp.items() if k not in _NON_ALGO_KEYS}
    gamma = float(algo_kwargs.get("gamma", 0.99))
    control.setdefault("gamma", gamma)
    env_kwargs = dict(hp.get("env_kwargs", {}) or {})
    reward = {k: control.pop(k) for k in ("error_scale", "error_clip", "action_penalty", "action_rate_penalty", "gamma")
              if k in control}

    torch.set_num_threads(1)

    def make_env():
        return Monitor(make_training_env(env_id, env_kwargs=env_kwargs, scenario_distribution=distribution,
                                         wrapper_kwargs={**control, **reward}))

    vec_env = DummyVecEnv([make_env])
    probe = vec_env.envs[0].env
    core_cfg = probe.core.config()
    n = probe.core.n
    control_dt = float(probe.unwrapped.control_dt)
    if "noise_type" in hp:
        if hp["noise_type"] != "normal":
            raise ValueError(f"noise_type must be 'normal', got {hp['noise_type']!r}")
        algo_kwargs["action_noise"] = NormalActionNoise(np.zeros(n), float(hp.get("noise_std", 0.1)) * np.ones(n))
    policy_name = hp.get("policy", "MlpPolicy")
    log_dir.mkdir(parents=True, exist_ok=True)
    if tensorboard and not tensorboard_available():
        log.warning("tensorboard is not installed: training without TensorBoard logs "
                    "(pip install tensorboard, or the project's [rl] extra, to get them)")
        tensorboard = False
    model = cls(policy_name, vec_env, seed=seed, device="cpu", verbose=0,
                tensorboard_log=str(log_dir / "tb") if tensorboard else None, **algo_kwargs)
    if hp.get("zero_init_actor", False):
        _zero_actor_output(model)

    def make_policy():
        return RLPolicy(model, core_cfg, active_joints=n, control_dt=control_dt, meta={"name": name})

    hyper_record = {k: (repr(v) if k == "action_noise" else v) for k, v in algo_kwargs.items()}
    hyper_record.update({k: hp[k] for k in ("policy", "normalize", "noise_type", "noise_std", "zero_init_actor")
                         if k in hp})

    def package(results, curve, *, selection, wall, eval_time, target=None, extra=None):
        target = Path(target) if target is not None else log_dir / "latest" / name
        zip_path = target.with_suffix(".zip")
        with atomic_path(zip_path) as tmp:
            model.save(str(tmp))
        steps = int(model.num_timesteps)
        train_wall = max(wall - eval_time, 1e-9)
        meta = {
            "schema_version": 1, "name": name, "algo": algo, "env_id": env_id,
            "env_kwargs": {**env_kwargs, "active_joints": n},
            "control_dt": control_dt, "control_period": core_cfg["hold_steps"] * control_dt,
            "residual": residual is not None, "base": residual, "core": core_cfg,
            "reward": {"error_scale": float(reward.get("error_scale", 0.01)),
                       "error_clip": float(reward.get("error_clip", 10.0)),
                       "action_penalty": float(reward.get("action_penalty", 0.0)),
                       "action_rate_penalty": float(reward.get("action_rate_penalty", 0.0)),
                       "gamma": float(reward.get("gamma", gamma))},
            "timesteps": max(steps, 1), "timesteps_requested": timesteps,
            "env_steps": max(steps, 1) * core_cfg["hold_steps"], "seed": seed,
            "wall_time_s": wall, "cpu_time_s": time.process_time() - cpu0, "train_wall_time_s": train_wall, "eval_wall_time_s": eval_time,
            "steps_per_s": steps / train_wall,
            "hyperparameters": hyper_record, "hyperparams_file": str(hyperparams_path or f"benchmarks/hyperparams/{algo}.yml"),
            "scenario_distribution": envs.ScenarioSampler(distribution).distribution,
            "training_episode_s": float(env_kwargs.get("duration", 40.0)),
            "versions": versions(),
            "evaluation": {"duration_s": eval_duration, "loop": "benchmarks.evaluate.evaluate (seed 0)",
                           "scenarios": results, **(extra or {})},
            "stopped_by_wall_time": bool(eval_cb.stopped_by_wall),
            "training_curve": curve, "zip_sha256": sha256_file(zip_path), "selection": selection,
        }
        validate_metadata(meta)
        atomic_write_json(target.with_suffix(".json"), meta)
        return meta

    t0 = time.perf_counter()
    cpu0 = time.process_time()  # this process's CPU time: the cost on a shared machine
    Eval = _make_callback_class()
    eval_cb = Eval(eval_freq=eval_freq, eval_duration=eval_duration, make_policy=make_policy, package=package, t0=t0,
                   max_wall_s=max_wall_s)
    callbacks = [eval_cb]
    if checkpoint_freq > 0:
        callbacks.append(CheckpointCallback(save_freq=checkpoint_freq, save_path=str(log_dir / "checkpoints"),
                                            name_prefix=name))
    log.info(f"[train] {algo} on {env_id} residual={residual} timesteps={timesteps} seed={seed} "
          f"control_period={core_cfg['hold_steps'] * control_dt}s log_dir={log_dir}")
    if progress_bar and not rich_progress_available():  # SB3's bar needs rich: a plain tqdm bar instead
        callbacks.append(_plain_progress_callback())
        progress_bar = False
    model.learn(total_timesteps=timesteps, callback=CallbackList(callbacks), progress_bar=progress_bar,
                tb_log_name=name)
    # SB3 runs the callback before the gradient step of the same env step, so the last
    # callback evaluation saw the model one update before the final one: evaluate again.
    if eval_cb.curve and eval_cb.curve[-1]["timesteps"] == model.num_timesteps:
        eval_cb.curve.pop()
    results = eval_cb.evaluate()
    wall = time.perf_counter() - t0
    base_results = {}
    for b in baselines:
        base_results[b] = evaluate_paper_scenarios(controllers.make_controller(b, None, active_joints=n,
                                                                               control_dt=control_dt),
                                                   duration=eval_duration)
    meta = package(results, eval_cb.curve, selection="final", wall=wall, eval_time=eval_cb.eval_time,
                   target=out, extra={"baselines": base_results})
    log.info(f"[train] done: wall={wall:.0f}s steps/s={meta['steps_per_s']:.1f} -> {out}.zip "
          + " ".join(f"{k}={v['mean_rmse']:.5f}" for k, v in results.items()))
    vec_env.close()
    return (meta, model) if return_model else meta


def refresh_evaluation(zip_path: str | Path, *, duration: float = 40.0) -> dict[str, Any]:
    """Re-evaluate a packaged policy from its zip and rewrite ``evaluation.scenarios`` and the
    last training-curve point of its NAME.json (the zip and its SHA-256 are untouched).

    For packages written before the final evaluation was taken after the last gradient step.
    """
    from puma560.benchmarks.io import atomic_write_json

    from .policy import load_rl_policy, read_metadata, resolve_policy_path, validate_metadata

    path = resolve_policy_path(zip_path)
    meta = read_metadata(path)
    results = evaluate_paper_scenarios(load_rl_policy(path), duration=duration)
    meta["evaluation"]["scenarios"] = results
    meta["evaluation"]["duration_s"] = duration
    meta["evaluation"]["loop"] = "benchmarks.evaluate.evaluate (seed 0)"
    meta["evaluation"]["refreshed_from_zip"] = True
    if meta["training_curve"] and meta["training_curve"][-1]["timesteps"] == meta["timesteps"]:
        meta["training_curve"][-1]["mean_rmse"] = {k: v["mean_rmse"] for k, v in results.items()}
        meta["training_curve"][-1]["diverged"] = {k: v["diverged"] for k, v in results.items()}
    validate_metadata(meta)
    atomic_write_json(path.with_suffix(".json"), meta)
    return meta


def _zero_actor_output(model) -> None:
    """Zero the actor's output layer (and its target's), so the initial deterministic action is 0."""
    import torch

    policy = model.policy
    layers = []
    actor = getattr(policy, "actor", None)
    if actor is not None and hasattr(actor, "mu"):
        mu = actor.mu
        layers.append(mu if isinstance(mu, torch.nn.Linear) else [m for m in mu if isinstance(m, torch.nn.Linear)][-1])
        target = getattr(policy, "actor_target", None)
        if target is not None:
            tmu = target.mu
            layers.append(tmu if isinstance(tmu, torch.nn.Linear)
                          else [m for m in tmu if isinstance(m, torch.nn.Linear)][-1])
    elif hasattr(policy, "action_net"):
        layers.append(policy.action_net)
    if not layers:
        raise ValueError(f"zero_init_actor: do not know the actor output layer of {type(policy).__name__}")
    with torch.no_grad():
        for layer in layers:
            layer.weight.zero_()
            layer.bias.zero_()


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--algo", required=True, choices=["sac", "td3", "ppo"], help="SB3 algorithm")
    parser.add_argument("--env", required=True, help="env id: Puma560-v0 or Puma560Fault-v0 (plant and YAML key)")
    parser.add_argument("--residual", default=None, metavar="BASE",
                        help="base controller for a residual policy (pid, ctc, ...); default: pure policy")
    parser.add_argument("--timesteps", type=int, default=None, help="RL steps (default: the YAML's n_timesteps)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", default=None, help="output DIR/NAME (default results/policies/ALGO[_residual_BASE], relative to the current "
                             "directory: never inside the installed package; --out models/policies/NAME in a checkout "
                             "ships it)")
    parser.add_argument("--log-dir", default=None, help="TensorBoard, checkpoints, latest/ (default runs/rl/NAME)")
    parser.add_argument("--eval-freq", type=int, default=None, help="evaluate every N RL steps (0: only at the end)")
    parser.add_argument("--eval-duration", type=float, default=40.0, help="s per evaluation episode")
    parser.add_argument("--checkpoint-freq", type=int, default=None, help="checkpoint every N RL steps (0: off)")
    parser.add_argument("--hyperparams", default=None, help="YAML file (default benchmarks/hyperparams/ALGO.yml)")
    parser.add_argument("--max-wall", type=float, default=None, metavar="S",
                        help="stop training after S seconds of wall time (ships what was trained, recorded in the json)")
    from puma560.benchmarks.cli import add_progress_argument

    add_progress_argument(parser, default=True)
    parser.add_argument("--no-progress-bar", dest="progress", action="store_false", help=argparse.SUPPRESS)  # deprecated


def main(args: argparse.Namespace) -> int:
    name = f"{args.algo}_residual_{args.residual}" if args.residual else f"{args.algo}_pure"
    out = Path(args.out) if args.out else Path("results") / "policies" / name
    if not (isinstance(args.eval_duration, float) and math.isfinite(args.eval_duration) and args.eval_duration > 0):
        raise ValueError(f"--eval-duration must be a positive number of seconds, got {args.eval_duration!r}")
    meta = train(args.algo, args.env, residual=args.residual, timesteps=args.timesteps, seed=args.seed, out=out,
                 log_dir=args.log_dir, eval_freq=args.eval_freq, eval_duration=args.eval_duration,
                 checkpoint_freq=args.checkpoint_freq, progress_bar=args.progress,
                 hyperparams_path=args.hyperparams, max_wall_s=args.max_wall)
    json.dump({"out": str(out), "wall_time_s": meta["wall_time_s"], "steps_per_s": meta["steps_per_s"],
               "evaluation": {k: v["mean_rmse"] for k, v in meta["evaluation"]["scenarios"].items()}},
              sys.stdout, indent=2)
    print()
    return 0
