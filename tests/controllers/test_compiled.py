"""The compiled laws of the ISMC family equal their literal per-equation oracles.

:mod:`controllers.compiled` composes the compiled paper pieces into one step for ISMC,
FISMC, FISMC-DO and AFISMC-DO; ``oracles.FamilyReference`` transcribes each law's equations
one by one (explicit ``Λ = M⁻¹``, MuJoCo's ``M`` and ``C q̇ + G``, the 729-rule loop of (11), (60)
as written).  Both are fed the same observations along a closed loop driven by the compiled
law, or random batches with resets; every signal is compared.  Tolerances (oracles.py):
1e-12 relative unsaturated.  Saturated, 1e-8 relative and 1e-7 absolute (N m, rad/s²): the
oracle's literal integrand ``Λ(sat(u) − u_s) + Π`` of (42) cancels large terms that the compiled
step never forms, so σ differs by up to ~1e-11 over a 2 s saturated run (measured: 6e-12), and
AFISMC-DO's ``μ1 |σ|^{1/2}``, whose slope is infinite at σ = 0, turns that into up to ~3e-8 N m
on ``u_s`` and ``u`` where σ crosses 0 (bounded: it does not grow over the run).
"""

import os
import subprocess
import sys
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
from oracles import BatchReference, FamilyReference

from puma560 import controllers
from puma560 import envs  # noqa: F401  (registers the ids)

ROOT = Path(__file__).resolve().parents[2]
FAMILY = ["ismc", "fismc", "fismc_do", "afismc_do"]
FLS_FAMILY = FAMILY[1:]
TOL = dict(rtol=1e-12, atol=1e-11)
TOL_SAT = dict(rtol=1e-8, atol=1e-7)

# the faults of (71) brought forward, so that a 3 s run sees them all (bias, then gains)
EARLY_FAULTS = [
    {"type": "bias", "joint": 1, "value": 20.0, "onset": 1.0},
    {"type": "gain", "joint": 2, "value": 0.15, "onset": 2.0},
    {"type": "gain", "joint": 3, "value": 0.7, "onset": 2.0},
]


def make(name, **kw):
    if name == "ismc":
        kw.pop("fls_input_scaling", None)
    return controllers.make_controller(name, None, control_dt=1e-3, **kw)


def assert_same_step(c, ref, obs, start=None, tol=TOL):
    """One step of the compiled law ``c`` and of its oracle ``ref`` (a FamilyReference or a
    BatchReference); returns the compiled torque."""
    u, _ = c.predict(obs, episode_start=start)
    if isinstance(ref, BatchReference):
        u_ref = ref.step(obs, start)
    else:
        u_ref = ref.step(obs)
    np.testing.assert_allclose(u, u_ref, **tol)
    sig = c.signals
    assert sorted(sig) == sorted(ref.last) == sorted(type(c).SIGNALS)
    for key, value in ref.last.items():
        np.testing.assert_allclose(sig[key].reshape(np.shape(value)), value, err_msg=key, **tol)
    return u


@pytest.mark.parametrize("name", FAMILY)
def test_closed_loop_under_faults(name):
    env = gym.make("Puma560Fault-v0", duration=3.0, faults=EARLY_FAULTS)
    c = make(name, active_joints=3)
    ref = FamilyReference(make(name, active_joints=3))
    obs, _ = env.reset(seed=0)
    steps = 0
    while True:
        u = assert_same_step(c, ref, obs)
        obs, _, term, trunc, info = env.step(u)
        steps += 1
        if term or trunc:
            break
    assert steps == 3000 and not info["diverged"]
    if name != "ismc":
        np.testing.assert_allclose(c.fls_weights[0], ref.W, rtol=1e-10, atol=1e-14)
        assert np.abs(ref.W).max() > 1e-3


# joint 2 limited to 60 N m and its effectiveness halved: saturated for most of the run
SAT_FAULTS = [{"type": "gain", "joint": 2, "value": 0.5, "onset": 0.5}]
SAT_LIMITS = [97.6, 60.0, 89.4]


@pytest.mark.parametrize("name", FAMILY)
@pytest.mark.parametrize(("anti_windup", "scaling"), [(True, "paper"), (False, "paper"), (True, "normalised")])
def test_closed_loop_saturated(name, anti_windup, scaling):
    if name == "ismc" and scaling == "normalised":
        pytest.skip("ISMC has no FLS")
    env = gym.make("Puma560Fault-v0", duration=2.0, faults=SAT_FAULTS, action_limits=SAT_LIMITS)
    kw = dict(active_joints=3, action_limits=SAT_LIMITS, anti_windup=anti_windup, fls_input_scaling=scaling)
    c, ref = make(name, **kw), FamilyReference(make(name, **kw))
    obs, _ = env.reset(seed=0)
    saturated = 0
    while True:
        u = assert_same_step(c, ref, obs, tol=TOL_SAT)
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
    kw = dict(active_joints=joints, action_limits=limits, fls_input_scaling="normalised")
    c, ref = make(name, **kw), BatchReference(lambda: make(name, **kw), 5)
    n_sat = 0
    for _ in range(40):
        u = assert_same_step(c, ref, rng.normal(scale=0.5, size=(5, 5 * joints)), tol=TOL_SAT)
        n_sat += int((np.abs(u) > limits).sum())
    assert 0 < n_sat < 40 * 5 * joints


@pytest.mark.parametrize("name", FAMILY)
@pytest.mark.parametrize("joints", [3, 6])
def test_batches_with_resets(name, joints):
    # 6 joints: M and C q̇ + G come from MuJoCo calls, passed in (no regressor)
    rng = np.random.default_rng(5)
    c, ref = make(name, active_joints=joints), BatchReference(lambda: make(name, active_joints=joints), 5)
    for k in range(40):
        obs = rng.normal(scale=0.5, size=(5, 5 * joints))
        start = np.zeros(5, dtype=bool)
        start[[1, 3]] = k in (17, 29)
        assert_same_step(c, ref, obs, start)


def test_model_error_and_full_observer_gain():
    # a payload changes the regressor's fit; a non-diagonal K_o takes the matrix products
    K_o = np.array([[5.0, 1.0, 0.0], [1.0, 4.0, 0.5], [0.0, 0.5, 6.0]])
    cases = (("afismc_do", {"payload_kg": 2.0, "K_o": K_o}), ("fismc_do", {"inertia_scale": 1.2, "K_o": K_o}),
             ("ismc", {"payload_kg": 1.0}))
    for name, kw in cases:
        c = make(name, active_joints=3, **kw)
        assert c.nominal.regressor is not None
        ref = BatchReference(lambda: make(name, active_joints=3, **kw), 3)
        rng = np.random.default_rng(9)
        for _ in range(30):
            assert_same_step(c, ref, rng.normal(scale=0.5, size=(3, 15)))


def test_fls_weights_before_and_after_a_step():
    c = make("fismc", active_joints=3)
    assert c.fls_weights is None
    c.predict(np.full((2, 15), 0.1))
    assert c.fls_weights.shape == (2, 3, 729)
    assert not np.may_share_memory(c.fls_weights, c._kernel.V)
    assert not hasattr(make("ismc", active_joints=3), "fls_weights")


def test_the_cache_key_holds_the_pieces():
    # numba keys the cache on family_step's own file: the pieces' sources are in its closure
    from puma560.controllers import compiled

    cells = [cell.cell_contents for cell in compiled.family_step.py_func.__closure__]
    assert compiled._pieces_digest() in cells


SCRIPT = """
import hashlib, numpy as np
from puma560 import controllers
h = hashlib.sha256()
for name in ("ismc", "afismc_do"):
    c = controllers.make_controller(name, None, active_joints=3, control_dt=1e-3)
    rng = np.random.default_rng(0)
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
