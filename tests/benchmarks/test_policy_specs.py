"""Your own controller in every command (issue 16, items 1-2): policy specs (built-in,
shipped RL name, .zip, ``package.module:factory``), ``register_controller``,
``examples/my_controller.py`` through ``paper``, ``sweep`` and ``video``, and the same
``--params`` / ``--policy-kwargs`` wherever a policy is named."""

from __future__ import annotations

import csv
import json

from puma560 import envs  # noqa: F401 - first: registers the ids and sets MUJOCO_GL=egl
import gymnasium as gym
import mujoco
import numpy as np
import pytest

from puma560 import controllers
from puma560.benchmarks import policies as P
from puma560.benchmarks.cli import main as cli
from puma560.benchmarks.evaluate import evaluate
from puma560.benchmarks.metrics import episode_metrics

SPEC = "examples.my_controller:make"


def test_example_law_against_mujoco_bias_forces():
    """PD+ (Slotine and Li, Sec. 9.2): τ = Kp (q_d − q) + Kd (q̇_d − q̇) + C q̇ + G, with
    C q̇ + G taken here from MuJoCo's own qfrc_bias of the plant (an independent computation
    of the same terms; tests/envs/test_dynamics.py ties the two models at 1e-6)."""
    env = gym.make("Puma560-v0")
    pol = P.load_policy(SPEC, env, policy_kwargs={"Kp": 1500.0, "Kd": 80.0})
    rng = np.random.default_rng(5)
    q, qd, q_d, qd_d, qdd_d = (rng.uniform(-1, 1, 3) for _ in range(5))
    u, _ = pol.predict(np.concatenate([q, qd, q_d, qd_d, qdd_d]))
    m = env.unwrapped.model
    d = mujoco.MjData(m)
    d.qpos[:], d.qvel[:] = q, qd
    mujoco.mj_forward(m, d)
    expected = 1500.0 * (q_d - q) + 80.0 * (qd_d - qd) + d.qfrc_bias
    np.testing.assert_allclose(u, expected, rtol=1e-6, atol=1e-6)


def test_every_spec_form_loads(tmp_path):
    env = gym.make("Puma560Fault-v0", duration=0.05)
    assert P.load_policy("ctc", env).name == "ctc"
    assert P.load_policy("ctc", env, policy_kwargs={"Kp": 50.0}).params["Kp"].tolist() == [50.0] * 3
    shipped = P.rl_policy_names()
    assert "sac_pure" in shipped
    a = P.load_policy("sac_pure", env)
    b = P.load_policy(str(P.POLICY_DIR / "sac_pure.zip"), env)
    obs, _ = env.reset(seed=0)
    np.testing.assert_array_equal(a.predict(obs)[0], b.predict(obs)[0])
    custom = P.load_policy(SPEC, env, policy_kwargs={"Kp": 3000.0})
    assert custom.name == "pd_plus" and custom.params["Kp"].tolist() == [3000.0] * 3
    for spec in ("ctc", "sac_pure", SPEC, str(P.POLICY_DIR / "sac_pure.zip")):
        assert P.check_policy_spec(spec) == spec


@pytest.mark.parametrize("spec, kwargs, match", [
    ("examples.nope:make", {}, "cannot import"),
    ("examples.my_controller:nope", {}, "no attribute"),
    ("examples.my_controller:__doc__", {}, "not callable"),
    ("builtins:repr", {}, "no predict"),
    ("builtins:object", {}, "factory"),
    ("sac_pure", {"policy_kwargs": {"x": 1}}, "RL policy"),
    (SPEC, {"params": "tuned"}, "policy_kwargs"),
    (SPEC, {"policy_kwargs": {"Kp": -1.0}}, "Kp"),
    ("nope", {}, "package.module:factory"),
])
def test_bad_specs(spec, kwargs, match):
    env = gym.make("Puma560-v0", duration=0.05)
    with pytest.raises(ValueError, match=match):
        P.load_policy(spec, env, **kwargs)


def test_register_controller():
    from examples.my_controller import PDPlus

    assert "pd_plus" in controllers.available()
    assert controllers.register_controller(PDPlus) is PDPlus  # idempotent
    with pytest.raises(ValueError, match="taken"):
        controllers.register_controller(controllers.CTC, name="pd_plus")
    with pytest.raises(ValueError, match="subclass"):
        controllers.register_controller(object)
    with pytest.raises(ValueError, match="identifier"):
        controllers.register_controller(PDPlus, name="pd plus")
    env = gym.make("Puma560-v0", duration=0.05)
    assert controllers.make_controller("pd_plus", env, Kd=5.0).params["Kd"].tolist() == [5.0] * 3


def test_policy_kwargs_per_policy_or_for_all():
    names = ["ctc", "pid"]
    assert P.kwargs_for("ctc", {"ctc": {"Kp": 1.0}}, names) == {"Kp": 1.0}
    assert P.kwargs_for("pid", {"ctc": {"Kp": 1.0}}, names) == {}
    assert P.kwargs_for("pid", {"Kp": 1.0}, names) == {"Kp": 1.0}
    with pytest.raises(ValueError, match="--policy-kwargs"):
        P.parse_policy_kwargs("[1]")
    with pytest.raises(ValueError, match="--policy-kwargs"):
        P.parse_policy_kwargs("{")


def _direct(env_id, duration, seed=0, **kwargs):
    env = gym.make(env_id, duration=duration, **kwargs)
    from examples.my_controller import make

    res = evaluate(make(env), env, seed=seed)
    env.close()
    return episode_metrics(res)


def test_example_through_paper(tmp_path):
    out = tmp_path / "paper"
    assert cli(["paper", "--policies", f"ctc,{SPEC}", "--params", "paper", "--duration", "0.3", "--workers", "1",
                "--out", str(out), "--no-progress"]) == 0
    rows = json.loads((out / "metrics.json").read_text())
    mine = {r["scenario"]: r for r in rows if r["policy"] == SPEC}
    assert set(mine) == {"normal", "fault"} and all(r["params"] == SPEC for r in mine.values())
    assert mine["normal"]["rmse"] == _direct("Puma560-v0", 0.3)["rmse"]
    assert SPEC in (out / "report.md").read_text()
    assert cli(["paper", "--policies", "ctc,examples.nope:make", "--duration", "0.1", "--out", str(tmp_path / "x")]) == 2


def test_example_through_sweep_with_policy_kwargs(tmp_path):
    out = tmp_path / "sweep"
    assert cli(["sweep", "--policies", f"pid,{SPEC}", "--n", "2", "--duration", "0.2", "--workers", "1",
                "--out", str(out), "--no-progress", "--policy-kwargs", json.dumps({SPEC: {"Kp": 3000.0}})]) == 0
    with open(out / "results.csv") as fh:
        rows = [r for r in csv.DictReader(fh) if r["policy"] == SPEC]
    assert len(rows) == 2
    # each row is the run of make(env, Kp=3000) on that row's scenario and episode seed
    from puma560.benchmarks.executor import build_env
    from puma560.benchmarks.sweep import task_spec
    from examples.my_controller import make

    for r in rows:
        scen = json.loads(r["scenario"])
        env = build_env(task_spec({"scenario": scen, "policy": "pid", "duration": 0.2, "episode_seed": 0}))
        m = episode_metrics(evaluate(make(env, Kp=3000.0), env, seed=int(r["episode_seed"])))
        env.close()
        assert float(r["rmse_1"]) == pytest.approx(m["rmse"][0], rel=1e-12)
    # another Kp in the same folder is refused (the options are part of its configuration)
    assert cli(["sweep", "--policies", f"pid,{SPEC}", "--n", "2", "--duration", "0.2", "--workers", "1",
                "--out", str(out), "--no-progress", "--policy-kwargs", json.dumps({SPEC: {"Kp": 10.0}})]) == 2
    assert cli(["sweep", "--policies", SPEC, "--n", "1", "--out", str(tmp_path / "y"), "--params", "tuned",
                "--no-progress"]) == 2


@pytest.mark.render
def test_example_through_video(tmp_path):
    from puma560.benchmarks.video import select_gl_backend

    try:
        select_gl_backend()
    except RuntimeError as exc:
        pytest.skip(f"no offscreen GL backend: {exc}")
    out = tmp_path / "v.mp4"
    assert cli(["video", "--policies", f"ctc,{SPEC}", "--duration", "0.1", "--size", "64x64", "--workers", "1",
                "--out", str(out), "--no-progress", "--policy-kwargs", json.dumps({SPEC: {"Kp": 3000.0}})]) == 0
    meta = json.loads(out.with_name(out.name + ".json").read_text())
    assert meta["policies"] == ["ctc", SPEC] and out.stat().st_size > 1000


def test_example_through_run(tmp_path):
    out = tmp_path / "r.json"
    assert cli(["run", "--policy", SPEC, "--env", "Puma560-v0", "--duration", "0.3", "--out", str(out)]) == 0
    obj = json.loads(out.read_text())
    assert obj["policy"] == SPEC and obj["params"] == SPEC
    assert obj["rmse"] == _direct("Puma560-v0", 0.3)["rmse"]


def test_module_docstring_examples_run():
    import doctest

    result = doctest.testmod(P, optionflags=doctest.ELLIPSIS)
    assert result.attempted >= 4 and result.failed == 0
