"""The sweep's scenarios: the distribution file (:func:`load_distribution`) and the draws
(:func:`make_scenarios`: scenario ``i`` is a function of ``(seed, i)`` alone), and what the
metrics ask of a scenario (its fault onsets, forced lines and recovery)."""

from __future__ import annotations

import difflib
import os
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from .results import N_JOINTS

__all__ = ["DEFAULT_SCENARIOS_PATH", "load_distribution", "make_scenarios", "fault_onsets", "scenario_forcing_hz",
           "scenario_recovery"]

DEFAULT_SCENARIOS_PATH = Path(__file__).resolve().parent.parent / "scenarios_default.yaml"


def check_int(value: Any, name: str, *, lo: int) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < lo:
        raise ValueError(f"{name} must be an integer >= {lo}, got {value!r}")
    return int(value)


class _UniqueKeyLoader:
    """Builds a yaml SafeLoader subclass that rejects duplicate keys (PyYAML keeps the last silently)."""

    _cls = None

    @classmethod
    def get(cls):
        if cls._cls is None:
            import yaml

            class Loader(yaml.SafeLoader):
                pass

            def construct_mapping(loader, node, deep=False):
                seen = set()
                for key_node, _ in node.value:
                    key = loader.construct_object(key_node, deep=deep)
                    if key in seen:
                        raise ValueError(
                            f"duplicate key {key!r} (line {key_node.start_mark.line + 1}); give each key once"
                        )
                    seen.add(key)
                return yaml.SafeLoader.construct_mapping(loader, node, deep=deep)

            Loader.add_constructor(yaml.resolver.BaseResolver.DEFAULT_MAPPING_TAG, construct_mapping)
            cls._cls = Loader
        return cls._cls


def load_distribution(path: str | os.PathLike | None) -> dict[str, Any]:
    """Read a scenario-distribution YAML file and validate it.

    Parameters
    ----------
    path : path or None
        A YAML mapping of overrides of :data:`envs.scenarios.DEFAULT_DISTRIBUTION`
        (any subset of its keys).  None: the documented defaults
        (``benchmarks/scenarios_default.yaml``).

    Returns
    -------
    dict
        The full validated distribution (defaults merged with the file).

    Raises
    ------
    ValueError
        Unreadable or non-YAML file, a top level that is not a mapping, a duplicate,
        non-string, empty or unknown key, or a value the sampler rejects; the message
        names the file and the key.
    """
    import yaml

    from puma560.envs.scenarios import DEFAULT_DISTRIBUTION, ScenarioSampler

    path = DEFAULT_SCENARIOS_PATH if path is None else Path(path)
    try:
        text = Path(path).read_text(encoding="utf-8")
    except OSError as exc:
        raise ValueError(f"--scenarios: cannot read {path}: {exc.strerror or exc}") from None
    try:
        data = yaml.load(text, Loader=_UniqueKeyLoader.get())  # noqa: S506 - a SafeLoader subclass
    except yaml.YAMLError as exc:
        raise ValueError(f"scenario file {path}: not valid YAML: {exc}") from None
    except ValueError as exc:
        raise ValueError(f"scenario file {path}: {exc}") from None
    if data is None:
        data = {}
    if not isinstance(data, Mapping):
        raise ValueError(
            f"scenario file {path}: the top level must be a mapping of distribution keys "
            f"(allowed: {sorted(DEFAULT_DISTRIBUTION)}), got {type(data).__name__}"
        )
    for key, value in data.items():
        if not isinstance(key, str):
            raise ValueError(f"scenario file {path}: key {key!r} must be a string; allowed: {sorted(DEFAULT_DISTRIBUTION)}")
        if key not in DEFAULT_DISTRIBUTION:
            close = difflib.get_close_matches(key, list(DEFAULT_DISTRIBUTION), n=1)
            hint = f" (did you mean {close[0]!r}?)" if close else ""
            raise ValueError(
                f"scenario file {path}: unknown key {key!r}{hint}; allowed: {sorted(DEFAULT_DISTRIBUTION)}"
            )
        if value is None:
            raise ValueError(f"scenario file {path}: {key} has no value (give {DEFAULT_DISTRIBUTION[key]!r} or similar)")
    try:
        sampler = ScenarioSampler(dict(data))
    except ValueError as exc:
        raise ValueError(f"scenario file {path}: {exc}") from None
    return sampler.distribution


def _scenario_seeds(seed: int, index: int) -> tuple[np.random.SeedSequence, int]:
    """(sampler seed sequence, env reset seed) of scenario ``index``: a function of (seed, index) only."""
    root = np.random.SeedSequence(entropy=int(seed), spawn_key=(int(index),))
    draw, episode = root.spawn(2)
    return draw, int(episode.generate_state(1, dtype=np.uint32)[0])


def make_scenarios(n: int, *, seed: int, duration: float, distribution: Mapping[str, Any] | None = None,
                   start: int = 0) -> list[dict[str, Any]]:
    """Scenarios ``start .. start + n - 1`` of a sweep.

    Scenario ``i`` is drawn by ``envs.ScenarioSampler(distribution).sample`` with a
    generator seeded by ``(seed, i)`` alone.

    Returns
    -------
    list of dict
        ``{"index", "id", "spec", "episode_seed"}`` with ``spec = {"faults": [...],
        "disturbances": [...]}`` and ``id = envs.scenario_id(spec)``.
    """
    from puma560.envs.scenarios import ScenarioSampler, scenario_id

    check_int(n, "n", lo=0)
    check_int(seed, "seed", lo=0)
    sampler = ScenarioSampler(distribution)
    out = []
    for i in range(start, start + n):
        draw, episode_seed = _scenario_seeds(seed, i)
        spec = sampler.sample(np.random.default_rng(draw), duration=float(duration), active_joints=N_JOINTS)
        out.append({"index": i, "id": scenario_id(spec), "spec": spec, "episode_seed": episode_seed})
    return out



def fault_onsets(scenario: Mapping[str, Any]) -> list[float]:
    """Distinct onsets of the scenario's faults, s (from the spec, so an intermittent
    fault's later windows are not counted as new faults)."""
    return sorted({float(f.get("onset", 0.0) or 0.0) for f in scenario["faults"]})


def scenario_forcing_hz(scenario: Mapping[str, Any]) -> list[float]:
    """Forced lines of a scenario beyond the reference (70) and the load (69), Hz: each sine
    disturbance's frequency, and ``k / period`` (k = 1..10) of each intermittent fault (a
    periodic on/off window)."""
    from puma560.benchmarks.metrics import FORCED_HARMONICS
    from puma560.envs.effects import forcing_hz

    return forcing_hz(scenario, FORCED_HARMONICS)  # each type's lines (envs.effects)


def scenario_recovery(metrics: Mapping[str, Any]) -> tuple[float | None, bool | None]:
    """(recovery_s, recovered) of a scenario from :func:`benchmarks.metrics.episode_metrics`.

    ``recovery_s`` is the worst, over the fault onsets and the joints, of the metrics'
    recovery time (the time after an onset until ``|e_j|`` is back within its band for
    good; band ``max(2 x pre-fault RMSE, 1 mrad)``, see :mod:`benchmarks.metrics`).
    ``(None, None)`` without a fault; ``(None, False)`` if some joint did not recover
    before the next onset or the end, or the run diverged.
    """
    faults = metrics["faults"]
    if not faults:
        return None, None
    times = [x for f in faults for x in f["recovery_s"]]
    if metrics["diverged"] or any(x is None for x in times):
        return None, False
    return float(max(times)), True

