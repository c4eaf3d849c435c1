"""RL baselines: training smoke run, reload, metadata schema, residual = base at zero output,
train/eval feature consistency, safe loading, and one evaluation loop for RL and controllers."""

from __future__ import annotations

import copy
import json
import math
import shutil

import gymnasium as gym
import numpy as np
import pytest
import yaml

from puma560 import controllers
from puma560 import envs  # noqa: F401 - registers the ids
from puma560.benchmarks.rl import policy as rl_policy
from puma560.benchmarks.rl.envs import ControlCore, RLControlWrapper
from puma560.benchmarks.rl.policy import RLPolicy, load_rl_policy, resolve_policy_path, validate_metadata
from puma560.benchmarks.rl.train import _zero_actor_output, load_hyperparams, train

pytest.importorskip("stable_baselines3")

SMALL = {
    "Puma560Fault-v0": {
        "n_timesteps": 500,
        "policy": "MlpPolicy",
        "learning_rate": 1e-3,
        "buffer_size": 2000,
        "batch_size": 32,
        "learning_starts": 100,
        "gamma": 0.98,
        "train_freq": 1,
        "gradient_steps": 1,
        "policy_delay": 2,
        "noise_type": "normal",
        "noise_std": 0.1,
        "policy_kwargs": {"net_arch": [16, 16]},
        "normalize": False,
        "env_kwargs": {"duration": 1.0},
        "env_wrapper": [
            {"puma560.envs.RandomScenarioWrapper": {"distribution": {"onset_range": [0.1, 0.5]}}},
            {"puma560.benchmarks.rl.envs.RLControlWrapper": {"hold_steps": 4, "action_scale": [100.0, 300.0, 100.0],
                                                     "error_scale": 0.05}},
        ],
        "residual_overrides": {
            "env_wrapper": [{"puma560.benchmarks.rl.envs.RLControlWrapper": {"action_scale": [50.0, 300.0, 50.0],
                                                                     "error_scale": 0.01}}],
            "zero_init_actor": True,
        },
    }
}


@pytest.fixture(scope="module")
def trained(tmp_path_factory):
    """A 500-step TD3 residual-on-PID run, end to end (YAML -> train -> package)."""
    tmp = tmp_path_factory.mktemp("rl")
    hp = tmp / "td3.yml"
    hp.write_text(yaml.safe_dump(SMALL))
    meta, model = train("td3", "Puma560Fault-v0", residual="pid", timesteps=500, seed=3, out=tmp / "pol" / "tiny",
                        log_dir=tmp / "log", eval_freq=250, eval_duration=0.2, checkpoint_freq=250,
                        baselines=("pid",), hyperparams_path=hp, return_model=True)
    return {"tmp": tmp, "meta": meta, "model": model, "zip": tmp / "pol" / "tiny.zip"}


def _rollout(policy, env_id="Puma560Fault-v0", duration=0.3, **kwargs):
    env = gym.make(env_id, duration=duration, **kwargs)
    obs, _ = env.reset(seed=0)
    taus, start = [], True
    while True:
        a, _ = policy.predict(obs, episode_start=np.array([start]), deterministic=True)
        start = False
        taus.append(np.asarray(a, dtype=np.float64).copy())
        obs, _, term, trunc, info = env.step(a)
        if term or trunc:
            return np.array(taus)


# ----------------------------------------------------------------------------- training


def test_train_500_steps_end_to_end(trained):
    meta, tmp = trained["meta"], trained["tmp"]
    assert trained["zip"].is_file() and trained["zip"].with_suffix(".json").is_file()
    on_disk = json.loads(trained["zip"].with_suffix(".json").read_text())
    assert on_disk["zip_sha256"] == rl_policy.sha256_file(trained["zip"])
    assert meta["timesteps"] == 500 and meta["env_steps"] == 2000
    assert meta["residual"] is True and meta["base"] == "pid"
    assert math.isclose(meta["control_period"], 0.004)
    # the gradient updates happened (learning_starts 100 < 500): the actor is no longer zero
    last = trained["model"].policy.actor.mu[-2]
    assert float(last.weight.detach().abs().sum()) > 0
    # evaluation callback at 250 and 500 steps, on both paper scenarios
    assert [p["timesteps"] for p in meta["training_curve"]] == [250, 500]
    assert set(meta["evaluation"]["scenarios"]) == {"Puma560-v0", "Puma560Fault-v0"}
    assert meta["evaluation"]["scenarios"]["Puma560Fault-v0"]["steps"] == 200  # 0.2 s at 1 kHz
    assert "pid" in meta["evaluation"]["baselines"]
    assert list((tmp / "log" / "checkpoints").glob("tiny_*_steps.zip"))
    assert list((tmp / "log" / "tb").rglob("events.out.tfevents.*"))
    assert (tmp / "log" / "latest" / "tiny.zip").is_file()
    assert meta["steps_per_s"] > 0 and meta["wall_time_s"] > 0


def test_reload_predicts_identically(trained):
    live = RLPolicy(trained["model"], trained["meta"]["core"], active_joints=3, control_dt=1e-3)
    loaded = load_rl_policy(trained["zip"], gym.make("Puma560Fault-v0"))
    a = _rollout(live, duration=0.3)
    b = _rollout(loaded, duration=0.3)
    np.testing.assert_array_equal(a, b)
    # and the SB3 network itself on random features
    feats = np.random.default_rng(0).uniform(-5, 5, (64, loaded.core.n_features)).astype(np.float32)
    np.testing.assert_array_equal(trained["model"].predict(feats, deterministic=True)[0],
                                  loaded.model.predict(feats, deterministic=True)[0])


def test_same_seed_same_training(trained, tmp_path):
    hp = tmp_path / "td3.yml"
    small = copy.deepcopy(SMALL)
    small["Puma560Fault-v0"]["n_timesteps"] = 150
    hp.write_text(yaml.safe_dump(small))
    runs = []
    for k in range(2):
        _, model = train("td3", "Puma560Fault-v0", residual="pid", timesteps=150, seed=1, out=tmp_path / f"p{k}",
                         log_dir=tmp_path / f"log{k}", eval_freq=0, eval_duration=0.05, checkpoint_freq=0,
                         baselines=(), hyperparams_path=hp, tensorboard=False, return_model=True)
        runs.append(model)
    for p0, p1 in zip(runs[0].policy.parameters(), runs[1].policy.parameters()):
        np.testing.assert_array_equal(p0.detach().numpy(), p1.detach().numpy())


# ----------------------------------------------------------------------------- metadata


def test_metadata_follows_schema(trained):
    validate_metadata(trained["meta"])
    for name in rl_policy.available_policies():  # the shipped ones
        meta = json.loads((rl_policy.POLICY_DIR / f"{name}.json").read_text())
        validate_metadata(meta)
        assert meta["zip_sha256"] == rl_policy.sha256_file(rl_policy.POLICY_DIR / f"{name}.zip")


@pytest.mark.parametrize("mutate, field", [
    (lambda m: m.pop("seed"), "seed"),
    (lambda m: m.update(algo="dqn"), "algo"),
    (lambda m: m["core"].update(hold_steps=0), "core/hold_steps"),
    (lambda m: m.update(zip_sha256="xyz"), "zip_sha256"),
])
def test_metadata_schema_rejects(trained, mutate, field):
    meta = copy.deepcopy(trained["meta"])
    mutate(meta)
    with pytest.raises(ValueError, match=field if "/" in field else "metadata invalid"):
        validate_metadata(meta)


# ----------------------------------------------------------------------------- residual


@pytest.mark.parametrize("algo", ["td3", "sac"])
def test_residual_equals_base_when_network_outputs_zero(algo):
    from puma560.benchmarks.rl.train import algo_class

    env = RLControlWrapper(gym.make("Puma560Fault-v0", duration=0.5), residual_base="pid",
                           action_scale=[50.0, 300.0, 50.0])
    model = algo_class(algo)("MlpPolicy", env, seed=0, device="cpu", policy_kwargs={"net_arch": [8, 8]},
                             learning_starts=10)
    _zero_actor_output(model)
    pol = RLPolicy(model, env.core.config(), active_joints=3, control_dt=1e-3)
    base = controllers.make_controller("pid", None, active_joints=3, control_dt=1e-3)
    # the fault (71) is off before 20 s; start the reference where phi_1 is on (onset 0)
    faults = [{"type": "paper_phi1", "joint": 1, "onset": 0.0, "rate": None, "end": None, "scale": 1.0},
              {"type": "gain", "joint": 2, "value": 0.15, "onset": 0.1, "rate": None, "end": None}]
    np.testing.assert_array_equal(_rollout(pol, "Puma560-v0", 0.5, faults=faults),
                                  _rollout(base, "Puma560-v0", 0.5, faults=faults))


def test_training_wrapper_and_policy_see_the_same_features():
    """The 1 kHz RLPolicy reproduces the torques of the training wrapper step for step."""
    from stable_baselines3 import TD3

    wrapped = RLControlWrapper(gym.make("Puma560Fault-v0", duration=0.3), residual_base="pid",
                               action_scale=[50.0, 300.0, 50.0], hold_steps=7)
    model = TD3("MlpPolicy", wrapped, seed=0, device="cpu", policy_kwargs={"net_arch": [8, 8]})
    # training side: the torques the wrapper sends, recorded from the env's info
    feats, _ = wrapped.reset(seed=0)
    torques = []
    done = False
    while not done:
        a, _ = model.predict(feats, deterministic=True)
        core = wrapped.core
        feats, _, term, trunc, info = wrapped.step(a)
        done = term or trunc
        torques.append(info["commanded_torque"])
    # evaluation side
    pol = RLPolicy(model, wrapped.core.config(), active_joints=3, control_dt=1e-3)
    taus = _rollout(pol, "Puma560Fault-v0", 0.3)
    # the wrapper's info is the last of each hold; compare those steps
    idx = [min((k + 1) * 7, len(taus)) - 1 for k in range(len(torques))]
    np.testing.assert_array_equal(taus[idx], np.array(torques))
    assert core.hold_steps == 7


# ----------------------------------------------------------------------------- core


def test_leaky_integral_matches_closed_form():
    # constant error e0 for N steps: z_N = e0 dt sum_{k<N} (1 - dt/T)^k = e0 T (1 - (1 - dt/T)^N)
    core = ControlCore(active_joints=3, control_dt=1e-3, integral_time=0.5)
    obs = np.zeros((1, 15))
    e0 = np.array([0.01, -0.02, 0.003])
    obs[0, :3] = e0  # q = e0, q_d = 0
    N = 400
    for k in range(N):
        core.observe(obs, np.array([k == 0]))
    expected = e0 * 0.5 * (1 - (1 - 1e-3 / 0.5) ** N)
    np.testing.assert_allclose(core.z[0], expected, rtol=1e-12)
    f = core.features(obs, np.zeros((1, 3)))[0]
    np.testing.assert_allclose(f[:3], e0 / 0.01, rtol=1e-6)  # e_fine block
    np.testing.assert_allclose(f[9:12], expected / 0.01, rtol=1e-6)  # z block


def test_features_are_clipped_and_pure_torque_scaled():
    core = ControlCore(active_joints=3, control_dt=1e-3, action_scale=[100.0, 300.0, 100.0])
    obs = np.zeros((2, 15))
    obs[:, :3] = 10.0  # huge errors
    core.observe(obs)
    assert core.features(obs, np.zeros((2, 3))).max() == pytest.approx(core.clip)
    core.action[:] = [[1.0, -0.5, 0.0], [0.1, 0.2, 0.3]]
    np.testing.assert_array_equal(core.torque(np.zeros((2, 3))), [[100.0, -150.0, 0.0], [10.0, 60.0, 30.0]])


@pytest.mark.parametrize("kwargs, field", [
    ({"hold_steps": 0}, "hold_steps"),
    ({"action_scale": [1.0, -1.0, 1.0]}, "action_scale"),
    ({"residual_base": "nope"}, "residual_base"),
    ({"integral_time": 0.0}, "integral_time"),
])
def test_core_bad_input(kwargs, field):
    with pytest.raises(ValueError, match=field):
        ControlCore(active_joints=3, control_dt=1e-3, **kwargs)


# ----------------------------------------------------------------------------- safety


def test_resolve_policy_path_safety(tmp_path, trained, monkeypatch):
    for bad in ["../etc/passwd", "x.pkl", "models/policies/nothing", "no_such_policy"]:
        with pytest.raises(ValueError):
            resolve_policy_path(bad)
    # a bare name resolves only inside POLICY_DIR
    monkeypatch.setattr(rl_policy, "POLICY_DIR", tmp_path)
    shutil.copy(trained["zip"], tmp_path / "mine.zip")
    shutil.copy(trained["zip"].with_suffix(".json"), tmp_path / "mine.json")
    assert resolve_policy_path("mine") == tmp_path / "mine.zip"
    assert rl_policy.available_policies() == ["mine"]


def test_load_refuses_tampered_or_unannotated_zip(tmp_path, trained):
    z = tmp_path / "t.zip"
    shutil.copy(trained["zip"], z)
    with pytest.raises(ValueError, match="no metadata"):
        load_rl_policy(z)
    shutil.copy(trained["zip"].with_suffix(".json"), tmp_path / "t.json")
    with open(z, "ab") as fh:
        fh.write(b"\0")
    with pytest.raises(ValueError, match="SHA-256"):
        load_rl_policy(z)


def test_hyperparams_bad_input(tmp_path):
    with pytest.raises(ValueError, match="no entry for env"):
        load_hyperparams("sac", "CartPole-v1")
    with pytest.raises(ValueError, match="algo"):
        load_hyperparams("dqn", "Puma560Fault-v0")
    bad = copy.deepcopy(SMALL)
    bad["Puma560Fault-v0"]["env_wrapper"] = [{"os.system": {}}]
    (tmp_path / "td3.yml").write_text(yaml.safe_dump(bad))
    with pytest.raises(ValueError, match="not allowed"):
        train("td3", "Puma560Fault-v0", timesteps=10, out=tmp_path / "x", hyperparams_path=tmp_path / "td3.yml")


def test_shipped_hyperparams_load():
    for algo in ("sac", "td3", "ppo"):
        for env_id in ("Puma560-v0", "Puma560Fault-v0"):
            hp = load_hyperparams(algo, env_id, residual="pid")
            assert hp["policy"] == "MlpPolicy" and hp["normalize"] is False
            assert "residual_overrides" not in hp


# ----------------------------------------------------------------------------- evaluate


def test_rl_policy_and_controller_through_same_evaluate(trained):
    evaluate = pytest.importorskip("puma560.benchmarks.evaluate").evaluate
    env_pol = gym.make("Puma560Fault-v0", duration=0.2)
    pol = load_rl_policy(trained["zip"], env_pol)
    r_pol = evaluate(pol, env_pol, seed=0)
    env_c = gym.make("Puma560Fault-v0", duration=0.2)
    r_c = evaluate(controllers.make_controller("pid", env_c), env_c, seed=0)
    assert r_pol.steps == r_c.steps == 200
    np.testing.assert_array_equal(r_pol.t, r_c.t)  # same time grid
    # the evaluation loop and the training callback's loop agree on the policy's torques
    np.testing.assert_array_equal(r_pol.tau, _rollout(load_rl_policy(trained["zip"]), duration=0.2))


def test_training_curve_figure(trained, tmp_path):
    from puma560.benchmarks.rl.curves import curve_table, plot_training_curves

    table = curve_table(trained["meta"])
    assert table["Puma560Fault-v0"][0] == [250, 500]
    assert table["Puma560Fault-v0"][1] == [p["mean_rmse"]["Puma560Fault-v0"] for p in trained["meta"]["training_curve"]]
    out = plot_training_curves([trained["zip"].with_suffix(".json")], tmp_path / "curve.png")
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    with pytest.raises(ValueError, match="at least one"):
        plot_training_curves([], tmp_path / "x.png")


def test_callback_rmse_equals_benchmark_metric():
    """The training callback's RMSE is benchmarks.metrics.rmse of benchmarks.evaluate's error."""
    evaluate = pytest.importorskip("puma560.benchmarks.evaluate").evaluate
    from puma560.benchmarks.metrics import rmse
    from puma560.benchmarks.rl.train import rollout_rmse

    env = gym.make("Puma560Fault-v0", duration=0.3)
    ref = rmse(evaluate(controllers.make_controller("pid", env), env, seed=0).e)
    ours = rollout_rmse(controllers.make_controller("pid", None, active_joints=3, control_dt=1e-3),
                        "Puma560Fault-v0", duration=0.3)
    np.testing.assert_allclose(ours["rmse"], ref, rtol=1e-12)
    assert ours["steps"] == 300 and not ours["diverged"]


def test_docs_do_not_drift():
    """The wrapper's doctest runs, and CORE_DEFAULTS are ControlCore's signature defaults."""
    import doctest
    import inspect

    import puma560.benchmarks.rl.envs as rl_envs

    assert doctest.testmod(rl_envs, optionflags=doctest.ELLIPSIS).failed == 0
    sig = inspect.signature(ControlCore.__init__).parameters
    for key, value in rl_envs.CORE_DEFAULTS.items():
        default = sig[key].default
        assert (list(default) if isinstance(default, tuple) else default) == value, key


def test_cli_train_smoke(tmp_path, capsys):
    from puma560.benchmarks.cli import main

    hp = tmp_path / "sac.yml"
    small = copy.deepcopy(SMALL)
    for key in ("policy_delay", "noise_type", "noise_std"):  # TD3-only
        small["Puma560Fault-v0"].pop(key)
    hp.write_text(yaml.safe_dump(small))
    rc = main(["train", "--algo", "sac", "--env", "Puma560Fault-v0", "--timesteps", "120", "--seed", "0",
               "--out", str(tmp_path / "cli_pure"), "--log-dir", str(tmp_path / "log"), "--eval-freq", "0",
               "--eval-duration", "0.05", "--checkpoint-freq", "0", "--hyperparams", str(hp), "--no-progress-bar"])
    assert rc == 0
    meta = json.loads((tmp_path / "cli_pure.json").read_text())
    validate_metadata(meta)
    assert meta["algo"] == "sac" and meta["residual"] is False and meta["timesteps"] == 120
    assert set(meta["evaluation"]["baselines"]) == {"pid", "ctc"}
    capsys.readouterr()
    # bad input: a clear error and exit code 2, no traceback
    assert main(["train", "--algo", "sac", "--env", "Nope-v0", "--out", str(tmp_path / "x")]) == 2
    assert "env must be one of" in capsys.readouterr().err


def test_reward_formula():
    """r = -mean_j min(|e_j|/s, clip) - w_a mean(a^2) - w_r mean((a - a_prev)^2), one env step per RL step."""
    env = RLControlWrapper(gym.make("Puma560-v0", duration=0.05), hold_steps=1, error_scale=0.001,
                           error_clip=3.0, action_penalty=0.2, action_rate_penalty=0.7)
    env.reset(seed=0)
    prev = np.zeros(3)
    for a in ([0.5, -0.2, 0.1], [0.1, 0.0, -0.3]):
        a = np.array(a)
        _, r, _, _, info = env.step(a)
        e = info["tracking_error"]
        expected = -np.mean(np.minimum(np.abs(e) / 0.001, 3.0)) - 0.2 * np.mean(a**2) - 0.7 * np.mean((a - prev) ** 2)
        assert r == pytest.approx(expected, rel=1e-12)
        prev = a


def test_metadata_evaluation_is_that_of_the_saved_zip(trained):
    """NAME.json's numbers are reproduced exactly by evaluating the shipped zip afresh."""
    from puma560.benchmarks.rl.train import rollout_rmse

    meta = trained["meta"]
    pol = load_rl_policy(trained["zip"])
    for env_id, rec in meta["evaluation"]["scenarios"].items():
        assert rollout_rmse(pol, env_id, duration=meta["evaluation"]["duration_s"]) == rec
    assert meta["training_curve"][-1]["mean_rmse"] == {k: v["mean_rmse"] for k, v in meta["evaluation"]["scenarios"].items()}


def test_training_runs_without_tensorboard_and_rich(tmp_path, monkeypatch, caplog, capsys):
    """Without the optional extras SB3 holds None where it imports them (its logger's
    ``SummaryWriter`` from torch.utils.tensorboard, its callbacks' ``tqdm.rich``); we simulate
    their absence that way.  SB3 itself then refuses (checked first, so the simulation is
    real); ``train`` falls back: a warning and no TensorBoard logs, a plain tqdm bar."""
    import logging

    from stable_baselines3.common import callbacks as sb3_callbacks
    from stable_baselines3.common import logger as sb3_logger
    from stable_baselines3.common import utils as sb3_utils

    for module in (sb3_logger, sb3_utils):
        monkeypatch.setattr(module, "SummaryWriter", None)
    monkeypatch.setattr(sb3_callbacks, "tqdm", None)
    with pytest.raises(ImportError):
        sb3_callbacks.ProgressBarCallback()
    with pytest.raises(ImportError, match="tensorboard is not installed"):
        sb3_utils.configure_logger(tensorboard_log=str(tmp_path / "x"))
    hp = tmp_path / "td3.yml"
    hp.write_text(yaml.safe_dump(SMALL))
    with caplog.at_level(logging.WARNING, logger="puma560.benchmarks.rl.train"):
        meta = train("td3", "Puma560Fault-v0", residual="pid", timesteps=120, seed=0, out=tmp_path / "pol",
                     log_dir=tmp_path / "log", eval_freq=0, eval_duration=0.05, checkpoint_freq=0, baselines=(),
                     hyperparams_path=hp, progress_bar=True, tensorboard=True)
    assert meta["timesteps"] == 120 and (tmp_path / "pol.zip").exists()
    assert any("tensorboard is not installed" in r.getMessage() for r in caplog.records)
    assert not (tmp_path / "log" / "tb").exists()
    assert "120/120" in capsys.readouterr().err  # the plain tqdm bar ran to the end
