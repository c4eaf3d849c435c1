"""The compiled step of the fuzzy ISMC family equals the numpy composition of its pieces.

:mod:`controllers.compiled` writes out the step of :meth:`controllers.ismc.ISMC._compute`
with the FLS (24), (60), the Butterworth filter (25), the DO (34) and the super-twisting
law (48)–(49).  The numpy composition (``compiled = False``) is the readable reference,
each piece of which is checked against its own analytic case in test_components.py.
Only the rounding order differs, so the two agree to ~1e-14 relative; 1e-12 is asserted.
"""

import os
import subprocess
import sys
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest

from puma560 import controllers
from puma560 import envs  # noqa: F401  (registers the ids)

ROOT = Path(__file__).resolve().parents[2]
FAMILY = ["fismc", "fismc_do", "afismc_do"]
TOL = dict(rtol=1e-12, atol=1e-11)
# Saturated, the anti-windup's M⁻¹(u − sat u) is a Cholesky solve in the kernel and LAPACK's LU
# in numpy: ~1e-16 apart, amplified by AFISMC-DO's μ1 |σ|^{1/2} near σ = 0 (an infinite slope)
# to ~1e-10 relative, and bounded there (it does not grow over the run).
TOL_SAT = dict(rtol=1e-8, atol=1e-8)

# the faults of (71) brought forward, so that a 3 s run sees them all (bias, then gains)
EARLY_FAULTS = [
    {"type": "bias", "joint": 1, "value": 20.0, "onset": 1.0},
    {"type": "gain", "joint": 2, "value": 0.15, "onset": 2.0},
    {"type": "gain", "joint": 3, "value": 0.7, "onset": 2.0},
]


def pair(name, **kw):
    """The same controller twice: compiled and as the numpy composition."""
    a = controllers.make_controller(name, None, control_dt=1e-3, **kw)
    b = controllers.make_controller(name, None, control_dt=1e-3, **kw)
    b.compiled = False
    return a, b


def assert_same_step(a, b, obs, start=None, tol=TOL):
    ua, _ = a.predict(obs, episode_start=start)
    ub, _ = b.predict(obs, episode_start=start)
    np.testing.assert_allclose(ua, ub, **tol)
    sa, sb = a.signals, b.signals
    assert sorted(sa) == sorted(sb) == sorted(type(a).SIGNALS)
    for key in sb:
        np.testing.assert_allclose(sa[key], sb[key], err_msg=key, **tol)
    return ub


@pytest.mark.parametrize("name", FAMILY)
def test_closed_loop_under_faults(name):
    env = gym.make("Puma560Fault-v0", duration=3.0, faults=EARLY_FAULTS)
    a, b = pair(name, active_joints=3)
    obs, _ = env.reset(seed=0)
    steps = 0
    while True:
        u = assert_same_step(a, b, obs)
        obs, _, term, trunc, info = env.step(u)
        steps += 1
        if term or trunc:
            break
    assert steps == 3000 and not info["diverged"]


# joint 2 limited to 60 N m and its effectiveness halved: saturated for most of the run
SAT_FAULTS = [{"type": "gain", "joint": 2, "value": 0.5, "onset": 0.5}]
SAT_LIMITS = [97.6, 60.0, 89.4]


@pytest.mark.parametrize("name", FAMILY)
@pytest.mark.parametrize(("anti_windup", "scaling"), [(True, "paper"), (False, "paper"), (True, "normalised")])
def test_closed_loop_saturated(name, anti_windup, scaling):
    env = gym.make("Puma560Fault-v0", duration=2.0, faults=SAT_FAULTS, action_limits=SAT_LIMITS)
    a, b = pair(name, active_joints=3, action_limits=SAT_LIMITS, anti_windup=anti_windup, fls_input_scaling=scaling)
    obs, _ = env.reset(seed=0)
    saturated = 0
    while True:
        u = assert_same_step(a, b, obs, tol=TOL_SAT)
        saturated += abs(u[1]) > SAT_LIMITS[1]
        obs, _, term, trunc, info = env.step(u)
        if term or trunc:
            break
    assert saturated > 500


@pytest.mark.parametrize("name", FAMILY)
@pytest.mark.parametrize("joints", [3, 6])
def test_batches_saturated(name, joints):
    # random states with low limits: some envs and joints saturate, others not, in one batch
    rng = np.random.default_rng(8)
    limits = np.array([30.0, 60.0, 20.0, 5.0, 5.0, 5.0])[:joints]
    a, b = pair(name, active_joints=joints, action_limits=limits, fls_input_scaling="normalised")
    n_sat = 0
    for _ in range(40):
        u = assert_same_step(a, b, rng.normal(scale=0.5, size=(5, 5 * joints)), tol=TOL_SAT)
        n_sat += int((np.abs(u) > limits).sum())
    assert 0 < n_sat < 40 * 5 * joints


@pytest.mark.parametrize("name", FAMILY)
@pytest.mark.parametrize("joints", [3, 6])
def test_batches_with_resets(name, joints):
    # 6 joints: M and C q̇ + G come from MuJoCo calls, passed in (no regressor)
    rng = np.random.default_rng(5)
    a, b = pair(name, active_joints=joints)
    for k in range(40):
        obs = rng.normal(scale=0.5, size=(5, 5 * joints))
        start = np.zeros(5, dtype=bool)
        start[[1, 3]] = k in (17, 29)
        assert_same_step(a, b, obs, start)


def test_model_error_and_full_observer_gain():
    # a payload changes the regressor's fit; a non-diagonal K_o takes the matrix products
    K_o = np.array([[5.0, 1.0, 0.0], [1.0, 4.0, 0.5], [0.0, 0.5, 6.0]])
    for name, kw in (("afismc_do", {"payload_kg": 2.0, "K_o": K_o}), ("fismc_do", {"inertia_scale": 1.2, "K_o": K_o})):
        a, b = pair(name, active_joints=3, **kw)
        assert a.nominal.regressor is not None
        rng = np.random.default_rng(9)
        for _ in range(30):
            assert_same_step(a, b, rng.normal(scale=0.5, size=(3, 15)))


def test_compiled_switch_is_read_at_allocation():
    c = controllers.make_controller("fismc", None, active_joints=3, control_dt=1e-3)
    c.predict(np.zeros(15))
    assert c._kernel is not None
    c.compiled = False
    c.predict(np.zeros(15))
    assert c._kernel is not None  # same batch size: the state (and the path) is kept
    c.reset()
    c.predict(np.zeros(15))
    assert c._kernel is None and c.fls is not None


SCRIPT = """
import hashlib, numpy as np, controllers
c = controllers.make_controller("afismc_do", None, active_joints=3, control_dt=1e-3)
rng = np.random.default_rng(0)
h = hashlib.sha256()
for _ in range(300):
    h.update(c.predict(rng.normal(scale=0.5, size=(4, 15)))[0].tobytes())
print(h.hexdigest())
"""


def test_same_bits_in_another_process():
    ns = {}
    exec(SCRIPT.replace("print(h.hexdigest())", "digest = h.hexdigest()"), ns)
    out = subprocess.run([sys.executable, "-c", SCRIPT], capture_output=True, text=True, check=True, cwd=ROOT,
                         env={**os.environ, "PYTHONPATH": str(ROOT)})
    assert out.stdout.strip() == ns["digest"]
