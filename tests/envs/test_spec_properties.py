"""Property-based tests of the spec validators (issue 12): any fault, disturbance or scenario
distribution the validators accept builds an env whose step is finite.

"Finite": every step returns a finite observation and reward and finite ``info`` arrays
(a divergence ends the episode with ``info["diverged"]`` and the last finite observation,
as the env's docstring promises), and nothing but ``ValueError`` is ever raised, at
construction only.  The example counts are small and the generation is derandomised, so
the suite stays fast and cannot flake.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import HealthCheck, example, given, settings
from hypothesis import strategies as st

from puma560 import envs
from puma560.envs.effects import DISTURBANCE_TYPES, FAULT_TYPES
from puma560.envs.scenarios import DEFAULT_DISTRIBUTION, ScenarioSampler

SETTINGS = settings(max_examples=40, deadline=None, derandomize=True, database=None,
                    suppress_health_check=[HealthCheck.too_slow])

STEPS = 12
DT = 1e-3

#: Any value a hostile user might put in a field: extremes, NaN/inf, wrong types.
anything = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True),
    st.sampled_from([0, 0.0, -0.0, 1e-300, 1e300, -1e300, 1.7976931348623157e308, 5e-324, 10**400]),
    st.integers(-10, 10),
    st.none(),
    st.booleans(),
    st.text(max_size=3),
    st.lists(st.floats(-2.0, 2.0), min_size=0, max_size=4),
)


#: Any finite float, the extremes included.
real = st.one_of(st.floats(allow_nan=False, allow_infinity=False),
                 st.sampled_from([0.0, 1e-300, 1e300, -1e300, 1.7976931348623157e308]))
positive = st.one_of(st.floats(min_value=0.0, exclude_min=True, allow_infinity=False),
                     st.sampled_from([5e-324, 1e-300, 1e300, 1.7976931348623157e308]))
#: Times that fall inside the short test episode (so the effect acts), or any.
times = st.one_of(st.floats(0.0, STEPS * DT), st.floats(0.0, 1e300))
joints = st.integers(1, 3)

_FIELDS = {
    "gain": {"joint": joints, "value": st.floats(-0.5, 1.5), "onset": times, "rate": st.one_of(positive, st.none()),
             "end": st.one_of(times, st.none())},
    "bias": {"joint": joints, "value": real, "onset": times, "rate": st.one_of(positive, st.none()), "end": st.one_of(times, st.none())},
    "paper_phi1": {"joint": st.just(1), "onset": times, "rate": st.one_of(positive, st.none()), "end": times,
                   "scale": real},
    "stuck": {"joint": joints, "onset": times, "end": st.one_of(times, st.none())},
    "intermittent": {"joint": joints, "kind": st.sampled_from(["gain", "bias"]), "value": real,
                     "period": st.one_of(st.floats(0, 0.01), positive), "duty": st.floats(0, 1), "onset": times,
                     "end": st.one_of(times, st.none())},
    "partial_saturation": {"joint": joints, "fraction": st.floats(-0.5, 1.5), "onset": times,
                           "rate": st.one_of(positive, st.none()), "end": st.one_of(times, st.none()),
                           "limit": st.one_of(positive, st.none())},
    "dead_zone": {"joint": joints, "width": real, "onset": times, "rate": st.one_of(positive, st.none()),
                  "end": st.one_of(times, st.none())},
    "paper_load": {"scale": real},
    "constant": {"joint": joints, "value": real},
    "sine": {"joint": joints, "amplitude": real, "frequency": real, "phase": real},
    "step": {"joint": joints, "value": real, "onset": times, "end": st.one_of(times, st.none())},
    "impulse": {"joint": joints, "value": real, "onset": times, "duration": st.one_of(st.floats(0, 0.01), positive)},
    "random": {"joint": joints, "std": st.one_of(st.floats(0, 10), positive), "bandwidth": positive},
    "payload": {"mass": st.one_of(st.floats(0, 120), positive),
                "com": st.one_of(st.lists(st.floats(-1.2, 1.2), min_size=3, max_size=3),
                                 st.lists(real, min_size=3, max_size=3)), "onset": times},
}


_OPTIONAL = ("rate", "end", "scale", "phase", "com", "limit")


def _spec(kind: str):
    """A well-typed spec of any magnitudes (the optional fields sometimes left out), and half of
    the time one field replaced by anything at all."""
    fields = _FIELDS[kind]
    base = st.fixed_dictionaries({"type": st.just(kind), **{k: v for k, v in fields.items() if k not in _OPTIONAL}},
                                 optional={k: v for k, v in fields.items() if k in _OPTIONAL})

    def corrupt(spec):
        keys = sorted(k for k in spec if k != "type") + ["bogus"]
        return st.one_of(st.just(spec), st.tuples(st.sampled_from(keys), anything).map(lambda kv: {**spec, kv[0]: kv[1]}))

    return base.flatmap(corrupt)


fault_specs = st.sampled_from(sorted(FAULT_TYPES)).flatmap(_spec)
disturbance_specs = st.sampled_from(sorted(k for k in DISTURBANCE_TYPES if k in _FIELDS)).flatmap(_spec)


def _assert_finite_steps(env, actions):
    obs, info = env.reset(seed=0)
    assert np.isfinite(obs).all()
    for a in actions:
        obs, reward, term, trunc, info = env.step(a)
        assert np.isfinite(obs).all() and math.isfinite(reward)
        for key, value in info.items():
            if isinstance(value, np.ndarray):
                assert np.isfinite(value).all(), key
        assert (info["divergence_cause"] is None) == (not info["diverged"])
        if term or trunc:
            break


def _build(**kwargs):
    """The env, or None if a validator refused the input (with a ValueError, nothing else)."""
    try:
        return envs.Puma560Env(duration=STEPS * DT, **kwargs)
    except ValueError:
        return None


ACTIONS = [np.array([50.0, -300.0, 20.0])] * 6 + [np.array([1e4, -1e4, 1e4])] * 6


@SETTINGS
@given(fault=fault_specs)
def test_any_accepted_fault_spec_builds_an_env_whose_step_is_finite(fault):
    env = _build(faults=[fault], disturbances=None)
    if env is not None:
        _assert_finite_steps(env, ACTIONS)


@SETTINGS
@given(disturbance=disturbance_specs)
@example(disturbance={"type": "payload", "mass": 1.0, "com": [1e300, 0.0, 0.0], "onset": 0.0})  # was LinAlgError in step
@example(disturbance={"type": "payload", "mass": 1e300, "com": [0.0, 0.0, 0.1], "onset": 0.0})
@example(disturbance={"type": "random", "joint": 1, "std": 1.7594174364837888e308, "bandwidth": 12.0})  # overflowed
def test_any_accepted_disturbance_spec_builds_an_env_whose_step_is_finite(disturbance):
    env = _build(faults=None, disturbances=[disturbance])
    if env is not None:
        _assert_finite_steps(env, ACTIONS)


_ranges = st.one_of(
    st.lists(real, min_size=2, max_size=2).map(sorted),
    st.lists(st.floats(0, 1), min_size=2, max_size=2).map(sorted),
    st.lists(st.floats(0, 1e3), min_size=2, max_size=2).map(sorted),
)
_probs = st.floats(0, 1)
_overrides = st.fixed_dictionaries({}, optional={
    **{k: _ranges for k in DEFAULT_DISTRIBUTION if k.endswith("_range")},
    **{k: _probs for k in DEFAULT_DISTRIBUTION if k.endswith("_prob")},
    "n_faults_probs": st.sampled_from([[0, 0, 1], [0, 1, 0], [0.5, 0.5], [1.5, -0.5], "x"]),
})


@SETTINGS
@given(overrides=_overrides, seed=st.integers(0, 2**32 - 1))
def test_any_accepted_distribution_samples_envs_whose_step_is_finite(overrides, seed):
    """The sweep's sampler: any distribution it accepts draws scenarios that build and step finitely
    (issue 12, 4: its rounding could draw ``rate: 0``, now refused by the fault)."""
    try:
        sampler = ScenarioSampler(overrides)
    except ValueError:
        return
    spec = sampler.sample(np.random.default_rng(seed), duration=STEPS * DT, active_joints=3)
    env = envs.Puma560Env(duration=STEPS * DT, faults=spec["faults"], disturbances=spec["disturbances"])
    _assert_finite_steps(env, ACTIONS)


def test_the_sampler_never_draws_a_zero_rate():
    """Issue 12, 4: rate_range may not reach below 1e-3 (rates are rounded to 1e-3; (4) needs iota > 0)."""
    with pytest.raises(ValueError, match="rate_range must lie within"):
        ScenarioSampler({"rate_range": [0.0, 1e-4]})
    sampler = ScenarioSampler({"rate_range": [0.001, 0.0014], "abrupt_prob": 0.0, "n_faults_probs": [0, 0, 1],
                               "fault_type_probs": {"gain": 0.5, "bias": 0.5}})
    rng = np.random.default_rng(0)
    rates = [f["rate"] for _ in range(50) for f in sampler.sample(rng, duration=1.0)["faults"]]
    assert rates and min(rates) == 0.001
