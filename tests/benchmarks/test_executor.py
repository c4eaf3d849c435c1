"""The run description and the one executor of the benchmarks (benchmarks/executor.py):
validation and JSON of :class:`RunSpec`; results in input order; the same results for any
worker count, backend and batching; errors; an interruption (SIGINT) that stops the pool
and leaves nothing running.

The pool's functions must be importable in the workers: the tests use builtins (``eval``
of an expression) or a script run as ``__main__``.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np
import pytest

from puma560.benchmarks import executor as X
from puma560.benchmarks.executor import Executor, RunSpec

ROOT = Path(X.__file__).resolve().parent.parent


def _spec(**kw):
    base = dict(env_id="Puma560-v0", policy="pid", duration=0.05, seed=1)
    return RunSpec(**{**base, **kw})


# --------------------------------------------------------------------------- RunSpec


def test_runspec_round_trips_through_json_and_hashes_by_value():
    s = _spec(env_kwargs={"faults": [{"type": "gain", "joint": 2, "value": 0.5, "onset": 0.01}], "disturbances": []},
              params="paper", policy_kwargs={"K_p": [1.0, 2.0, 3.0]}, actuator_mode="puma")
    again = RunSpec.from_json(s.to_json())
    assert again == s and hash(again) == hash(s)
    assert json.loads(s.to_json())["actuator_mode"] == "puma"
    assert s.env_config()["action_limits"] == "puma" and s.env_config()["duration"] == 0.05
    # a copy: changing the caller's dict afterwards does not change the spec
    kw = {"faults": []}
    t = _spec(env_kwargs=kw)
    kw["faults"].append({"type": "gain"})
    assert t.env_kwargs == {"faults": []}
    with pytest.raises(AttributeError):
        t.seed = 3  # frozen


@pytest.mark.parametrize("field, value, words", [
    ("env_id", "", "env_id"),
    ("policy", "no_such_policy", "no_such_policy"),
    ("duration", 0.0, "duration"),
    ("duration", float("nan"), "duration"),
    ("duration", True, "duration"),
    ("seed", -1, "seed"),
    ("seed", 1.5, "seed"),
    ("env_kwargs", [1], "env_kwargs"),
    ("env_kwargs", {"duration": 2.0}, "RunSpec.duration"),
    ("env_kwargs", {"action_limits": "puma"}, "actuator_mode"),
    ("env_kwargs", {"x": object()}, "env_kwargs"),
    ("params", 3, "params"),
    ("policy_kwargs", "K_p=1", "policy_kwargs"),
    ("actuator_mode", "strong", "actuator_mode"),
])
def test_runspec_rejects_bad_fields_at_construction(field, value, words):
    with pytest.raises(ValueError, match=words):
        _spec(**{field: value})


def test_runspec_from_dict_names_unknown_and_missing_fields():
    with pytest.raises(ValueError, match="unknown field.*'sed'"):
        RunSpec.from_dict({"env_id": "Puma560-v0", "policy": "pid", "duration": 1.0, "sed": 1})
    with pytest.raises(ValueError, match="missing field.*duration"):
        RunSpec.from_dict({"env_id": "Puma560-v0", "policy": "pid"})
    with pytest.raises(ValueError, match="not valid JSON"):
        RunSpec.from_json("{")


def test_batch_key_ignores_only_the_scenario():
    a = _spec(env_kwargs={"faults": [{"type": "gain", "joint": 1, "value": 0.5}]})
    b = _spec(env_kwargs={"disturbances": [{"type": "paper_load", "scale": 1.0}]}, seed=7)
    assert a.batch_key() == b.batch_key()
    assert a.batch_key() != _spec(actuator_mode="puma").batch_key()
    assert a.batch_key() != _spec(policy="ctc").batch_key()
    assert a.batch_key() != _spec(env_kwargs={"control_dt": 0.002}).batch_key()


# --------------------------------------------------------------------------- map


def test_executor_rejects_bad_settings():
    for kw, words in (({"workers": 0}, "workers"), ({"backend": "dask"}, "backend"),
                      ({"workers": 2, "inline": True}, "inline"), ({"ray_address": "x"}, "ray_address")):
        with pytest.raises(ValueError, match=words):
            Executor(**kw)
    with pytest.raises(ValueError, match="RunSpec"):
        Executor().run([{"env_id": "Puma560-v0"}])
    with pytest.raises(ValueError, match="errors"):
        Executor().run([_spec()], errors="ignore")


def test_map_keeps_input_order_whatever_the_completion_order():
    # the first items sleep longest, so they finish last
    items = [f"__import__('time').sleep({0.05 * (6 - i)}) or {i} * {i}" for i in range(6)]
    seen = []
    out = Executor(2).map(eval, items, on_result=lambda i, v: seen.append(i))
    assert out == [i * i for i in range(6)]
    assert sorted(seen) == list(range(6)) and seen != list(range(6))
    assert Executor(1).map(eval, items[::-1]) == [i * i for i in range(6)][::-1]
    assert Executor(2).map(eval, []) == []


def test_map_workers_have_one_blas_thread_and_their_own_core():
    expr = "(__import__('os').environ.get('OPENBLAS_NUM_THREADS'), __import__('os').environ.get('OMP_NUM_THREADS'))"
    assert Executor(2).map(eval, [expr] * 2) == [("1", "1")] * 2
    if hasattr(os, "sched_getaffinity") and len(os.sched_getaffinity(0)) >= 2:
        cores = Executor(2).map(eval, ["sorted(__import__('os').sched_getaffinity(0))"] * 2)
        assert all(len(c) == 1 for c in cores)


def test_an_error_in_a_worker_is_raised_here():
    with pytest.raises(ZeroDivisionError):
        Executor(2).map(eval, ["1", "1 / 0", "2"])
    with pytest.raises(ZeroDivisionError):
        Executor(1).map(eval, ["1 / 0"])


# --------------------------------------------------------------------------- runs


def _scenario_specs():
    from puma560.benchmarks.sweep import make_scenarios, make_tasks, task_spec

    scen = make_scenarios(3, seed=4, duration=0.08)
    return [task_spec(t) for t in make_tasks(scen, ["pid", "afismc_do"], seed=4, duration=0.08)]


def _bits(result):
    return [np.asarray(getattr(result, k)).tobytes() for k in ("t", "q", "qd", "tau", "fault_profile", "reward")] + [
        result.steps, result.diverged]


def test_runs_are_bit_identical_for_any_worker_count_and_batching():
    """One run alone (evaluate), batched groups inline, and a pool of two with batches give the
    same episodes bit for bit, in input order."""
    specs = _scenario_specs()
    alone = [X.run_one(s) for s in specs]
    for ex, batch in ((Executor(1), None), (Executor(1), 1), (Executor(1), 3), (Executor(2), 2)):
        got = ex.run(specs, batch_size=batch)
        assert [o.error for o in got] == [None] * len(specs)
        assert [_bits(o.value) for o in got] == [_bits(r) for r in alone], (ex.workers, batch)


def test_evaluate_accepts_a_batch():
    from puma560.benchmarks.evaluate import evaluate

    specs = [s for s in _scenario_specs() if s.policy == "afismc_do"]
    envs = [X.build_env(s) for s in specs]
    try:
        out = evaluate(X.build_policy(specs[0], envs[0]), envs, seed=[s.seed for s in specs])
    finally:
        for e in envs:
            e.close()
    assert [_bits(r) for r in out] == [_bits(X.run_one(s)) for s in specs]
    with pytest.raises(ValueError, match="record=False"):
        evaluate(None, envs, record=True)


def test_errors_are_kept_per_run_or_raised():
    good = [s for s in _scenario_specs() if s.policy == "afismc_do"][:2]
    # the same batch key (only the scenario differs): one group, whose batch fails on the bad
    # fault and is rerun run by run
    bad = RunSpec(**{**good[0].to_dict(), "env_kwargs": {"faults": [{"type": "gain", "joint": 9, "value": 0.5}]}})
    assert bad.batch_key() == good[0].batch_key()
    got = Executor(1).run([good[0], bad, good[1]], errors="keep", batch_size=3)
    assert got[0].error is None and got[2].error is None
    assert got[1].value is None and got[1].error.startswith("ValueError") and "joint" in got[1].error
    assert [_bits(o.value) for o in (got[0], got[2])] == [_bits(X.run_one(s)) for s in good]
    with pytest.raises(ValueError, match="joint"):
        Executor(1).run([good[0], bad], batch_size=2)
    other = _spec(policy="pid", policy_kwargs={"no_such_gain": 1.0})
    (o,) = Executor(1).run([other], errors="keep")
    assert o.error.startswith("ValueError") and "no_such_gain" in o.error


# --------------------------------------------------------------------------- interruption

_SCRIPT = """
import json, os, sys, time
sys.path.insert(0, {root!r})

def slow(i):
    time.sleep(0.4)
    return [i, os.getpid()]

if __name__ == "__main__":
    from puma560.benchmarks.executor import Executor
    out = sys.argv[1]
    def done(i, v):
        with open(out, "a") as fh:
            fh.write(json.dumps(v) + "\\n")
            fh.flush()
            os.fsync(fh.fileno())
    try:
        Executor(2).map(slow, range(40), on_result=done)
    except KeyboardInterrupt:
        sys.exit(130)
    sys.exit(0)
"""


def _default_sigint():  # in the child, before exec: a background job starts with SIGINT ignored
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def test_sigint_stops_the_pool_keeps_the_finished_items_and_leaves_no_worker(tmp_path):
    script = tmp_path / "job.py"
    script.write_text(textwrap.dedent(_SCRIPT.format(root=str(ROOT))))
    out = tmp_path / "done.jsonl"
    proc = subprocess.Popen([sys.executable, str(script), str(out)], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            start_new_session=True, preexec_fn=_default_sigint, env={**os.environ, "PYTHONPATH": str(ROOT)})
    try:
        deadline = time.monotonic() + 240
        while not (out.exists() and len(out.read_text().splitlines()) >= 3):
            assert proc.poll() is None, proc.communicate()[1].decode()
            assert time.monotonic() < deadline, "the items did not finish"
            time.sleep(0.02)
        proc.send_signal(signal.SIGINT)
        _, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 130, err.decode()
    rows = [json.loads(line) for line in out.read_text().splitlines()]
    assert 3 <= len(rows) < 40
    assert len({r[0] for r in rows}) == len(rows)  # each finished item once
    time.sleep(0.5)
    for pid in {r[1] for r in rows}:  # the workers are gone
        try:
            os.kill(pid, 0)
        except ProcessLookupError:
            continue
        with open(f"/proc/{pid}/stat") as fh:  # a zombie not yet reaped by init is gone too
            assert fh.read().split()[2] == "Z", f"worker {pid} still runs"


@pytest.mark.slow
def test_ray_gives_the_same_results_in_input_order():
    pytest.importorskip("ray")
    specs = _scenario_specs()
    local = Executor(1).run(specs)
    ray_ = Executor(2, backend="ray").run(specs)
    assert [_bits(o.value) for o in ray_] == [_bits(o.value) for o in local]
    assert Executor(2, backend="ray").map(eval, ["3", "1 + 1"]) == [3, 2]


def test_the_exactly_batched_controllers_give_each_row_its_unbatched_bits():
    """EXACT_BATCH_POLICIES: a batch of B rows (B up to 33) gives each row the action of an
    unbatched call, on the first step and on the ones after (the state is per row)."""
    import gymnasium as gym

    from puma560 import controllers

    env = gym.make("Puma560-v0", duration=0.1)
    rng = np.random.default_rng(0)
    for name in sorted(X.EXACT_BATCH_POLICIES):
        for B in (2, 3, 5, 17, 33):
            obs = [rng.normal(size=(B, 15)) * 0.3 for _ in range(3)]
            batched = controllers.make_controller(name, env)
            singles = [controllers.make_controller(name, env) for _ in range(B)]
            for k, o in enumerate(obs):
                start = np.full(B, k == 0)
                a, _ = batched.predict(o, episode_start=start)
                one = np.stack([np.reshape(c.predict(o[i], episode_start=start[:1])[0], -1)
                                for i, c in enumerate(singles)])
                assert np.array_equal(np.reshape(a, (B, -1)), one), (name, B, k)
