"""One name space for every policy the benchmark can run: a *policy spec*.

A policy spec is a string, accepted wherever a command names a policy (``run --policy``,
``paper --policies``, ``sweep --policies``, ``video --policies``):

* a controller name: the paper's (:func:`controllers.available`) or one added with
  :func:`controllers.register_controller`, built by :func:`controllers.make_controller`
  with ``params="paper"`` or ``"tuned"`` and any overrides;
* a shipped RL policy name, ``models/policies/NAME.zip`` with its ``NAME.json`` card,
  loaded by ``benchmarks.rl.policy.load_rl_policy(path, env)``;
* a path to a ``.zip`` (an SB3 model saved by ``puma560 train``, with its ``.json``);
* ``package.module:factory``: a callable ``factory(env, **kwargs) -> policy`` (the module is
  imported from ``sys.path``, then from the current directory), for example
  ``examples.my_controller:make``.

A *policy* is anything with stable-baselines3's ``predict(observation, state=None,
episode_start=None, deterministic=True) -> (action, state)``; see
``examples/my_controller.py`` for a complete custom law.

Options (the same in every command, :func:`add_policy_options` / :func:`policy_options`):
``--params paper|tuned`` picks a controller's parameter set and ``--policy-kwargs JSON``
overrides parameters on top of it (for a factory: its keyword arguments).  The JSON is
either ``{"param": value}`` for every policy named, or ``{"policy spec": {"param": value}}``
per policy.  RL policies take neither (their parameters are their weights).

Example
-------
>>> import gymnasium as gym; from puma560 import envs
>>> from puma560.benchmarks.policies import load_policy
>>> env = gym.make("Puma560-v0")
>>> load_policy("afismc_do", env).name
'afismc_do'
>>> load_policy("ctc", env, policy_kwargs={"Kp": 100.0}).params["Kp"].tolist()
[100.0, 100.0, 100.0]
"""

from __future__ import annotations

import argparse
import importlib
import json
import os
import re
import sys
from pathlib import Path
from typing import Any

__all__ = ["POLICY_DIR", "available_policies", "rl_policy_names", "load_policy", "is_controller", "is_factory_spec",
           "resolve_factory", "check_policy_spec", "add_policy_options", "policy_options", "policy_run_args", "kwargs_for"]

#: ``package.module:attr`` (dotted attribute allowed)
_FACTORY = re.compile(r"^[A-Za-z_][\w]*(\.[A-Za-z_][\w]*)*:[A-Za-z_][\w]*(\.[A-Za-z_][\w]*)*$")

#: Where the shipped RL policies live (``NAME.zip`` + ``NAME.json``).
POLICY_DIR = Path(__file__).resolve().parent.parent / "models" / "policies"


def _rl_module():
    """``benchmarks.rl.policy`` or None if it does not exist (no RL support yet)."""
    try:
        return importlib.import_module("puma560.benchmarks.rl.policy")
    except ModuleNotFoundError as exc:
        if exc.name in ("puma560.benchmarks.rl", "puma560.benchmarks.rl.policy"):
            return None
        raise


def rl_policy_names(policy_dir: str | Path | None = None) -> list[str]:
    """Names of the shipped RL policies (``NAME.zip`` with a ``NAME.json`` beside it), sorted.

    Empty when ``benchmarks.rl.policy`` does not exist.
    """
    if _rl_module() is None:
        return []
    folder = Path(policy_dir) if policy_dir is not None else POLICY_DIR
    if not folder.is_dir():
        return []
    return sorted(p.stem for p in folder.glob("*.zip") if p.with_suffix(".json").exists())


def available_policies(policy_dir: str | Path | None = None) -> list[str]:
    """Controller names (paper order) followed by the shipped RL policy names."""
    from puma560 import controllers

    return list(controllers.available()) + [n for n in rl_policy_names(policy_dir) if n not in controllers.available()]


def is_controller(name: str) -> bool:
    """Whether ``name`` is one of the paper's controllers."""
    from puma560 import controllers

    return isinstance(name, str) and name in controllers.available()


def is_factory_spec(spec: Any) -> bool:
    """Whether ``spec`` has the form ``package.module:factory``."""
    return isinstance(spec, str) and bool(_FACTORY.match(spec))


def resolve_factory(spec: str):
    """The callable named by ``package.module:factory``.

    The module is imported from ``sys.path``; if it is not found there, from the current
    directory too (as ``python -m`` would), so ``puma560 ... --policies
    examples.my_controller:make`` works from the repository root.  ValueError when the
    module or the attribute does not exist or is not callable.
    """
    if not is_factory_spec(spec):
        raise ValueError(f"policy factory must be 'package.module:callable', found {spec!r}")
    module_name, attr = spec.split(":")
    try:
        module = importlib.import_module(module_name)
    except ModuleNotFoundError as exc:
        top = module_name.split(".")[0]
        cwd = os.getcwd()
        if exc.name is None or not (exc.name == top or module_name.startswith(exc.name)) or cwd in sys.path:
            raise ValueError(f"policy {spec!r}: cannot import {module_name!r}: {exc}") from None
        sys.path.append(cwd)
        try:
            module = importlib.import_module(module_name)
        except ModuleNotFoundError as exc2:
            sys.path.remove(cwd)
            raise ValueError(f"policy {spec!r}: cannot import {module_name!r} (from sys.path or {cwd}): {exc2}") from None
    obj: Any = module
    for part in attr.split("."):
        if not hasattr(obj, part):
            raise ValueError(f"policy {spec!r}: module {module_name!r} has no attribute {attr!r}")
        obj = getattr(obj, part)
    if not callable(obj):
        raise ValueError(f"policy {spec!r}: {attr!r} is not callable (it must be factory(env, **kwargs) -> policy)")
    return obj


def check_policy_spec(spec: Any, policy_dir: str | Path | None = None) -> str:
    """``spec`` if it is a policy spec that can be resolved without an env, else ValueError
    (the message lists the names and the forms); nothing is built or loaded."""
    from puma560 import controllers

    if isinstance(spec, Path):
        spec = str(spec)
    if not isinstance(spec, str) or not spec:
        raise ValueError(f"policy must be a name, a .zip path or 'package.module:factory', found {spec!r}")
    if spec in controllers.available() or spec in rl_policy_names(policy_dir):
        return spec
    if is_factory_spec(spec):
        resolve_factory(spec)
        return spec
    if spec.endswith(".zip") or "/" in spec or "\\" in spec:
        if not Path(spec).exists():
            raise ValueError(f"policy file {spec} does not exist. Available names: {available_policies(policy_dir)}")
        return spec
    raise ValueError(f"Unknown policy {spec!r}. Available: {available_policies(policy_dir)} "
                     "(or a path to a .zip SB3 model, or 'package.module:factory')")


def load_policy(name_or_path: str | Path, env: Any, *, params: str | dict | None = "paper",
                policy_dir: str | Path | None = None, policy_kwargs: dict[str, Any] | None = None) -> Any:
    """Build or load a policy for ``env`` from a policy spec (see the module docstring).

    Parameters
    ----------
    name_or_path : str or Path
        A controller name, a shipped RL policy name, a path to a ``.zip`` SB3 model, or
        ``package.module:factory``.
    env : gymnasium.Env
        The env the policy will run on (source of ``active_joints``, ``control_dt`` and the
        spaces).
    params : {"paper", "tuned"} or dict
        Controllers: Table I (``"paper"``), ``controllers/tuned_params.json``
        (``"tuned"``) or overrides.  Factories: ``"paper"`` (their defaults) or a dict of
        keyword arguments.  Ignored for RL policies (their parameters are their weights).
    policy_dir : path, optional
        Folder of the shipped RL policies (default :data:`POLICY_DIR`).
    policy_kwargs : dict, optional
        Parameter overrides on top of ``params`` (controllers: ``make_controller`` keyword
        arguments; factories: their keyword arguments).

    Returns
    -------
    object with ``predict(obs, state=None, episode_start=None, deterministic=True)``

    Raises
    ------
    ValueError
        Unknown name (the message lists :func:`available_policies`), a ``.zip`` path that
        does not exist, RL support (``benchmarks.rl``) missing for a ``.zip``,
        ``params="tuned"`` before ``controllers/tuned_params.json`` exists, options an RL
        policy cannot take, or a factory that does not return a policy.
    """
    from puma560 import controllers

    if isinstance(name_or_path, Path):
        name_or_path = str(name_or_path)
    if not isinstance(name_or_path, str) or not name_or_path:
        raise ValueError(f"policy must be a name, a .zip path or 'package.module:factory', found {name_or_path!r}. "
                         f"Available: {available_policies(policy_dir)}")
    if policy_kwargs is not None and not isinstance(policy_kwargs, dict):
        raise ValueError(f"policy_kwargs must be a dict of parameter overrides, found {policy_kwargs!r}")
    kwargs = dict(policy_kwargs or {})
    if name_or_path in controllers.available():
        try:
            return controllers.make_controller(name_or_path, env, params=params, **kwargs)
        except FileNotFoundError as exc:  # params="tuned" before `puma560 tune` has run
            raise ValueError(str(exc)) from None
    if is_factory_spec(name_or_path):
        factory = resolve_factory(name_or_path)
        if isinstance(params, dict):
            kwargs = {**params, **kwargs}
        elif params not in (None, "paper"):
            raise ValueError(f"params={params!r} is for the built-in controllers; {name_or_path} takes its "
                             "parameters as policy_kwargs (--policy-kwargs)")
        try:
            policy = factory(env, **kwargs)
        except TypeError as exc:  # wrong signature or an unknown keyword
            raise ValueError(f"{name_or_path}: factory(env, **{kwargs}) failed: {exc} "
                             "(a factory is called as factory(env, **kwargs) -> policy)") from None
        if not callable(getattr(policy, "predict", None)):
            raise ValueError(f"{name_or_path} returned {type(policy).__name__}, which has no "
                             "predict(observation, state, episode_start, deterministic)")
        return policy
    if kwargs or isinstance(params, dict):  # a "paper"/"tuned" string is ignored, as before
        raise ValueError(f"policy {name_or_path!r} is an RL policy: it takes no parameter overrides "
                         "(its parameters are its weights)")
    folder = Path(policy_dir) if policy_dir is not None else POLICY_DIR
    if name_or_path.endswith(".zip") or "/" in name_or_path or "\\" in name_or_path:
        path = Path(name_or_path)
        if not path.exists():
            raise ValueError(f"policy file {path} does not exist. Available names: {available_policies(policy_dir)}")
    elif name_or_path in rl_policy_names(folder):
        path = folder / f"{name_or_path}.zip"
    else:
        raise ValueError(f"Unknown policy {name_or_path!r}. Available: {available_policies(policy_dir)} "
                         "(or a path to a .zip SB3 model, or 'package.module:factory')")
    rl = _rl_module()
    if rl is None:
        raise ValueError(f"Cannot load {path}: RL support (benchmarks.rl.policy) is not installed in this checkout")
    return rl.load_rl_policy(path, env)


# ----------------------------------------------------------------------------- CLI options


def add_policy_options(parser: argparse.ArgumentParser, *, params: bool = True) -> None:
    """``--params`` and ``--policy-kwargs``, the same in every command that names a policy."""
    if params:
        parser.add_argument("--params", default="paper",
                            help="controller parameter set: paper (Table I, default) or tuned (controllers/tuned_params.json)")
    parser.add_argument("--policy-kwargs", default=None, metavar="JSON",
                        help='parameter overrides on top of --params, e.g. \'{"Kp": 100}\' for every policy or '
                             '\'{"ctc": {"Kp": 100}}\' per policy (a factory\'s keyword arguments)')


def parse_json_object(text: str | None, option: str, example: str, what: str) -> dict[str, Any]:
    """The JSON object given to a CLI ``option`` as a dict (``{}`` for None); a ValueError
    naming the option, the expected ``what`` and an ``example`` otherwise."""
    if text is None:
        return {}
    try:
        value = json.loads(text)
    except json.JSONDecodeError as exc:
        raise ValueError(f"{option} must be a JSON object ({what}), e.g. '{example}': {exc}") from None
    if not isinstance(value, dict):
        raise ValueError(f"{option} must be a JSON object ({what}), found {type(value).__name__}")
    return value


def parse_policy_kwargs(text: str | None, policies: list[str] | None = None) -> dict[str, Any]:
    """The JSON of ``--policy-kwargs`` as a dict (ValueError naming the option otherwise)."""
    return parse_json_object(text, "--policy-kwargs", '{"Kp": 100}', "parameter overrides")


def kwargs_for(policy: str, policy_kwargs: dict[str, Any] | None, policies: list[str]) -> dict[str, Any]:
    """The overrides of ``policy``: per-policy when every key of ``policy_kwargs`` is one of
    ``policies`` (``{"ctc": {...}}``), else the same dict for every policy."""
    if not policy_kwargs:
        return {}
    if all(k in policies for k in policy_kwargs):
        sub = policy_kwargs.get(policy, {})
        if not isinstance(sub, dict):
            raise ValueError(f"--policy-kwargs[{policy!r}] must be a JSON object, found {sub!r}")
        return dict(sub)
    return dict(policy_kwargs)


def policy_options(args: argparse.Namespace) -> tuple[str, dict[str, Any]]:
    """``(params, policy_kwargs)`` from the options of :func:`add_policy_options`."""
    params = getattr(args, "params", "paper")
    if params not in ("paper", "tuned", "tuned_puma"):
        raise ValueError(f"--params must be 'paper', 'tuned' or 'tuned_puma', found {params!r}")
    return params, parse_policy_kwargs(getattr(args, "policy_kwargs", None))


def policy_run_args(args: argparse.Namespace) -> dict[str, Any]:
    """``{"params": ..., "policy_kwargs": ...}`` of :func:`policy_options`, as keywords of a job."""
    params, kwargs = policy_options(args)
    return {"params": params, "policy_kwargs": kwargs}
