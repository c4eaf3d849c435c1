"""``puma560 run``: one episode of any policy on any env configuration, as one JSON object.

Example::

    puma560 run --policy afismc_do --env Puma560-v0 \\
        --env-kwargs '{"faults": [{"type": "gain", "joint": 2, "value": 0.5, "onset": 10.0}]}' \\
        --duration 20 --out afismc.json

    puma560 run --policy afismc_do --params tuned --env Puma560Fault-v0 --policy-kwargs '{"K_o": 50}'

The object has the fields ``policy``, ``params``, ``policy_kwargs`` (the overrides given,
``{}`` without), ``parameters`` (a controller's values after the overrides), ``env``,
``env_kwargs``, ``seed``, ``duration``, ``rmse``, ``max_abs_error``, ``rms_torque``,
``chattering`` (per joint; rad, rad, N m, N m/s), ``diverged`` and ``wall_s``, plus
``rmse_mean``, ``faults`` (RMSE before/after each onset and recovery, see
:func:`benchmarks.metrics.episode_metrics`), ``diverged_at_s``, ``steps``, the stability
test and its facts (``stable``, ``stability_reasons``, ``limit_cycle``,
``limit_cycle_amplitude``, ``limit_cycle_frequency_hz``, ``peak_torque``,
``saturation_fraction``, ``over_rating``, ``rmse_windows``, ...; defined in
:func:`benchmarks.metrics.stability`) and ``versions``.

``velocity_rmse`` (per joint, rad/s): the velocity the law used against the true one
(:func:`benchmarks.metrics.velocity_rmse`; null when the law used the exact velocity).

A measurement model and a velocity estimator::

    puma560 run --env Puma560Fault-v0 --env-kwargs '{"measurement": {}}' \
        --policy afismc_do --policy-kwargs '{"velocity": "levant"}'
"""

from __future__ import annotations

import argparse
import json
from typing import Any

HELP = "Run one episode of a policy (controller name, shipped RL policy or .zip) on an env and write its metrics as JSON."

__all__ = ["run_one", "add_arguments", "main"]


from .metrics import STABILITY_FIELDS  # noqa: E402 - the stability test's fields


def run_one(policy: str, env_id: str, *, params: str = "paper", env_kwargs: dict[str, Any] | None = None,
            seed: int = 0, duration: float | None = None, progress: bool = False,
            save_trajectory: str | None = None, policy_kwargs: dict[str, Any] | None = None) -> dict[str, Any]:
    """Run one episode and return the metrics object written by ``puma560 run``.

    Parameters
    ----------
    policy : str
        Controller name, shipped RL policy name or ``.zip`` path (:func:`benchmarks.policies.load_policy`).
    env_id : str
        Registered env id, e.g. ``"Puma560Fault-v0"``.
    params : {"paper", "tuned"}
        Parameter set of a controller.
    env_kwargs : dict, optional
        Keyword arguments of :class:`envs.Puma560Env` (e.g. ``faults=[...]`` specs).
    seed : int
    duration : float, optional
        Episode length, s (default: the env's).
    save_trajectory : path, optional
        Also write the episode's trajectories there (:meth:`benchmarks.evaluate.EpisodeResult.save`,
        ``.npz``; read back with ``EpisodeResult.load``); the object then has ``trajectory``.
    policy_kwargs : dict, optional
        Parameter overrides on top of ``params`` (controllers: ``make_controller(policy, env,
        params=params, **policy_kwargs)``; factories: their keyword arguments), validated
        before the episode runs.
    """
    from . import io
    from .evaluate import evaluate, make_env
    from .metrics import episode_metrics, velocity_rmse
    from .policies import is_controller, is_factory_spec, load_policy

    if params not in ("paper", "tuned", "tuned_puma"):
        raise ValueError(f"params must be 'paper', 'tuned' or 'tuned_puma', found {params!r}")
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise ValueError(f"seed must be an integer >= 0 (numpy's seeds are non-negative), found {seed!r}")
    if duration is not None and not (isinstance(duration, (int, float)) and duration > 0):
        raise ValueError(f"duration must be a positive number of seconds, found {duration!r}")
    if policy_kwargs is None:
        policy_kwargs = {}
    if not isinstance(policy_kwargs, dict):
        raise ValueError(f"policy_kwargs must be a dict of controller parameters, found {type(policy_kwargs).__name__}")
    if policy_kwargs and not is_controller(policy) and not is_factory_spec(policy):
        raise ValueError(f"policy_kwargs apply to the paper's controllers only; {policy!r} is an RL policy "
                         "(its parameters are its weights)")
    env = make_env(env_id, env_kwargs or {}, duration=duration)
    requested = float(env.unwrapped.duration)  # the episode length asked for (the env's default if None)
    try:
        try:
            pol = load_policy(policy, env, params=params, policy_kwargs=policy_kwargs or None)
        except FileNotFoundError as exc:  # params="tuned" before `puma560 tune` has run
            raise ValueError(str(exc)) from None
        result = evaluate(pol, env, seed=seed, progress=progress, policy_name=policy,
                          record=save_trajectory is not None)
    finally:
        env.close()
    m = episode_metrics(result)
    parameters = getattr(pol, "params", None)
    extra = {}
    if save_trajectory is not None:
        extra["trajectory"] = str(result.save(save_trajectory))
    return {
        "policy": policy,
        "params": params if is_controller(policy) else policy,
        "policy_kwargs": io.to_jsonable(policy_kwargs),
        "parameters": io.to_jsonable(parameters) if isinstance(parameters, dict) else None,
        "env": env_id,
        "env_kwargs": io.to_jsonable(env_kwargs or {}),
        "seed": seed,
        "duration": requested,
        "simulated_s": m["duration_s"],  # shorter than duration when the run diverged
        "rmse": m["rmse"],
        "max_abs_error": m["max_abs_error"],
        "rms_torque": m["rms_torque"],
        "chattering": m["chattering"],
        "diverged": m["diverged"],
        "wall_s": m["wall_s"],
        "rmse_mean": m["rmse_mean"],
        "faults": m["faults"],
        "diverged_at_s": m["diverged_at_s"],
        "steps": m["steps"],
        **{k: m[k] for k in STABILITY_FIELDS},
        "velocity_rmse": velocity_rmse(result),
        "versions": io.versions(),
        **extra,
    }


def _parse_env_kwargs(text: str | None) -> dict[str, Any]:
    from .policies import parse_json_object

    return parse_json_object(text, "--env-kwargs", '{"faults": [...]}', "Puma560Env arguments")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--policy", required=True, help="controller name, shipped RL policy name or path to a .zip")
    parser.add_argument("--env", required=True, help="env id, e.g. Puma560-v0 or Puma560Fault-v0")
    parser.add_argument("--env-kwargs", default=None, help="JSON object of env arguments, e.g. '{\"faults\": [...]}'")
    from .policies import add_policy_options

    add_policy_options(parser)  # --params, --policy-kwargs: the same in every command that names a policy
    parser.add_argument("--seed", type=int, default=0, help="env reset seed (default 0)")
    parser.add_argument("--duration", type=float, default=None, help="episode length, s (default: the env's)")
    parser.add_argument("--out", default=None, help="write the JSON here (default: stdout)")
    parser.add_argument("--save-trajectory", default=None, metavar="FILE.npz",
                        help="also write the trajectories (EpisodeResult.save: t, q, q_d, torques, signals, ...)")
    from .cli import add_progress_argument

    add_progress_argument(parser, default=False)


def main(args: argparse.Namespace) -> int:
    from . import io
    from .policies import kwargs_for, parse_policy_kwargs

    if args.out:
        io.check_out_file(args.out)  # first: a bad --out is reported before the run, not after it
    if args.save_trajectory:
        io.check_out_file(args.save_trajectory, "--save-trajectory")
    if args.seed < 0:
        raise ValueError(f"--seed must be an integer >= 0, found {args.seed}")
    obj = run_one(args.policy, args.env, params=args.params, env_kwargs=_parse_env_kwargs(args.env_kwargs),
                  seed=args.seed, duration=args.duration, progress=args.progress,
                  save_trajectory=args.save_trajectory, policy_kwargs=kwargs_for(args.policy, parse_policy_kwargs(args.policy_kwargs), [args.policy]))
    if args.out:
        io.atomic_write_json(args.out, obj)
        import logging

        logging.getLogger(__name__).info("wrote %s: rmse %s rad, diverged %s, stable %s", args.out, obj["rmse"],
                                         obj["diverged"], obj["stable"])
    else:
        print(json.dumps(io.to_jsonable(obj), indent=2, allow_nan=False))
    return 0
