"""``puma560 perf``: speed, measured as ratios to a bare ``mujoco.mj_step`` in the same run.

This machine (and most CI machines) is noisy, so absolute rates mean little;
every figure here is divided by the bare ``mj_step`` rate of the envs' own
model (3 joints, joint limits off), measured in the same process.  The env-step and
closed-loop figures time a bare block right before each of their own blocks and
divide best by best (their ``bare_steps_per_s``); the ``predict`` costs use the bare
rate measured at the start.  Each rate is the best of ``repeats`` timed blocks (the
least disturbed one), by the process's CPU time unless ``--clock wall``.

Figures:

* ``mj_step``: bare physics steps/s of the 3-joint model (the reference, ratio 1);
* ``env.step`` of ``Puma560-v0`` and ``Puma560Fault-v0`` with all their effects,
  through ``gym.make`` (the user's view), replaying the
  torques of a CTC run from t = 30 s on, where all the faults (71) are active (target:
  the full ``Puma560Fault-v0`` ``env.step`` at >= 20 % of the bare rate);
* ``predict`` per call of every controller, single-env and batched over 64 envs
  (target: batched <= 4x single);
* the closed loop of AFISMC-DO (Table I) on ``Puma560Fault-v0`` from t = 0, before
  the faults (with Table I it diverges at 39.3 s under them; target >= 5 %);
* the native vector env (:class:`envs.Puma560VectorEnv`, B = 64, one thread): its
  ``step`` replaying the CTC torques from t = 0 in every sub-env, and the closed loop of
  AFISMC-DO with one batched ``predict`` per step, both per env-step (B env-steps per
  call; target for the closed loop: >= 0.35 of bare); and the physics of the B envs on
  ``mujoco.batch``'s thread pool (1 and 2 threads, not pinned: the machine's cores),
  when asked (``--threads``);
* the sweep's multi-process throughput against one process, when asked (``--sweep``).
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import time
from typing import Any

import numpy as np

HELP = "measure speed as ratios to bare mujoco.mj_step in the same run"

__all__ = ["measure", "format_table", "main", "add_arguments"]


#: The clocks of ``--clock``: ``cpu``, the process's CPU time (the default: on a shared
#: machine the time other processes take the core is not counted, while the cache and
#: memory contention they cause still is), or ``wall``, elapsed time.  The single-process
#: figures run on one thread (``mujoco.batch`` with ``nthread=1``), so both measure the
#: same work; the thread-pool figure (``--threads``) is always elapsed time.
CLOCKS = {"cpu": time.process_time, "wall": time.perf_counter}
_clock = time.process_time


def _best_rate(fn, n: int, repeats: int) -> float:
    """Best calls/s of ``fn(n)`` (which performs n operations) over ``repeats`` blocks."""
    best = float("inf")
    for _ in range(repeats):
        t0 = _clock()
        fn(n)
        best = min(best, _clock() - t0)
    return n / best


def _bare_stepper():
    """``run(k)``: k bare ``mj_step`` calls on the paper envs' own model.

    The model is the envs' (3 joints, joint limits off, as ``Puma560-v0`` and
    ``Puma560Fault-v0`` build it), so no constraint is ever active and a step costs what
    the env's physics step costs.  (With the limits on, the arm falls from ``q = 0`` onto
    a stop and every step runs the constraint solver, about 1.5-2x slower: the reference
    ``puma560 perf`` used until 2026-12-14, which flattered every ratio below.)
    """
    import mujoco

    from puma560 import envs

    model = envs.load_model(3, joint_limits=False)
    data = mujoco.MjData(model)
    step = mujoco.mj_step

    def run(k):
        mujoco.mj_resetData(model, data)
        for _ in range(k):
            step(model, data)

    return run


def _bare_rate(n: int, repeats: int) -> float:
    return _best_rate(_bare_stepper(), n, repeats)


def _paired_rates(fn, n: int, repeats: int, bare_n: int | None = None, setup=None) -> tuple[float, float]:
    """Best rates of ``fn(n)`` and of bare ``mj_step``, in alternating blocks.

    Each repeat times a bare block right before the target's block, so both best rates
    come from the same minutes of a machine whose speed drifts (their ratio is the figure).
    ``setup()``, if given, runs untimed before each block.
    """
    bare_run = _bare_stepper()
    bare_n = bare_n or n
    best_t = best_b = float("inf")
    for _ in range(repeats):
        if setup is not None:
            setup()
        t0 = _clock()
        bare_run(bare_n)
        t1 = _clock()
        fn(n)
        t2 = _clock()
        best_b, best_t = min(best_b, t1 - t0), min(best_t, t2 - t1)
    return n / best_t, bare_n / best_b


def _recorded_actions(env_id: str, n: int) -> np.ndarray:
    """Torques of a CTC run, replayed open loop so the timing excludes any policy."""
    import gymnasium as gym

    from puma560 import controllers

    env = gym.make(env_id, duration=n * 1e-3 + 1.0)
    ctrl = controllers.make_controller("ctc", env)
    obs, _ = env.reset(seed=0)
    actions = np.empty((n, env.unwrapped.active_joints))
    start = np.array([True])
    for k in range(n):
        a, _ = ctrl.predict(obs, episode_start=start)
        start = np.array([False])
        actions[k] = a
        obs, _, terminated, truncated, _ = env.step(a)
        if terminated or truncated:  # the replayed window must be one uninterrupted episode
            raise RuntimeError(f"the CTC run on {env_id} ended at step {k + 1} of {n}; cannot time {n} steps")
    env.close()
    return actions


#: The env-step figures are timed from this simulated time on, reached by an untimed
#: replay: at 30 s every fault of (71) is active (phi_1 from 20 s, the gain faults from 30 s).
ENV_WINDOW_START_S = 30.0


def _env_rate(env_id: str, actions: np.ndarray, repeats: int, warm: int) -> tuple[float, float]:
    """(env.step rate over ``actions[warm:]``, paired bare rate)."""
    import gymnasium as gym

    env = gym.make(env_id, duration=len(actions) * 1e-3 + 1.0)
    target = env  # gym.make returns the env itself (the ids are registered without wrappers)
    timed = actions[warm:]

    def setup():
        target.reset(seed=0)
        step = target.step
        for a in actions[:warm]:
            step(a)

    def run(k):
        step = target.step
        for a in timed[:k]:
            step(a)

    rates = _paired_rates(run, len(timed), repeats, setup=setup)
    env.close()
    return rates


def _predict_costs(names, n_calls: int, repeats: int, batch: int = 64) -> dict[str, dict[str, float]]:
    import gymnasium as gym

    from puma560 import controllers

    env = gym.make("Puma560Fault-v0", duration=1.0)
    obs, _ = env.reset(seed=0)
    out = {}
    for name in names:
        ctrl = controllers.make_controller(name, env)
        single = obs.copy()
        batched = np.repeat(obs[None, :], batch, axis=0)
        ctrl.predict(single, episode_start=np.array([True]))

        def one(k, c=ctrl, o=single):
            for _ in range(k):
                c.predict(o)

        rate1 = _best_rate(one, n_calls, repeats)
        ctrl_b = controllers.make_controller(name, env)
        ctrl_b.predict(batched, episode_start=np.ones(batch, dtype=bool))

        def many(k, c=ctrl_b, o=batched):
            for _ in range(k):
                c.predict(o)

        rate_b = _best_rate(many, max(n_calls // 8, 10), repeats)
        out[name] = {"single_us": 1e6 / rate1, "batched64_us": 1e6 / rate_b, "batched_over_single": rate1 / rate_b}
    env.close()
    return out


def _closed_loop_rate(name: str, env_id: str, n: int, repeats: int) -> tuple[float, float]:
    """(closed-loop steps/s, paired bare rate)."""
    import gymnasium as gym

    from puma560 import controllers

    env = gym.make(env_id, duration=n * 1e-3 + 1.0)
    ctrl = controllers.make_controller(name, env)

    def run(k):
        obs, _ = env.reset(seed=0)
        a, _ = ctrl.predict(obs, episode_start=np.array([True]))
        predict, step = ctrl.predict, env.step
        for _ in range(k):
            obs, _, term, trunc, _ = step(a)
            a, _ = predict(obs)

    rates = _paired_rates(run, n, repeats)
    env.close()
    return rates


#: Sub-envs of the vector-env figures.
VECTOR_B = 64


def _vector_rates(env_id: str, actions: np.ndarray, steps: int, repeats: int, batch: int = VECTOR_B,
                  nthread: int = 1) -> dict[str, dict[str, float]]:
    """Per env-step rates of the vector env (``steps`` env-steps per block: ``steps // batch``
    calls of B), each with its paired bare rate: ``step`` replaying ``actions`` (the CTC
    torques from t = 0) in every sub-env, and the closed loop of AFISMC-DO with batched
    ``predict``."""
    import gymnasium as gym

    from puma560 import controllers

    calls = max(steps // batch, 20)
    venv = gym.make_vec(env_id, num_envs=batch, vectorization_mode="vector_entry_point",
                        duration=max(calls, len(actions)) * 1e-3 + 1.0, nthread=nthread)
    tiled = np.repeat(actions[:calls, None, :], batch, axis=1)

    def replay(k):
        step = venv.step
        for a in tiled[:k]:
            step(a)

    ctrl = controllers.make_controller("afismc_do", venv)
    first = {}

    def start():  # untimed: the reset and the first predict
        obs, _ = venv.reset(seed=0)
        first["a"], _ = ctrl.predict(obs, episode_start=np.ones(batch, dtype=bool))

    def loop(k):
        a = first["a"]
        predict, step = ctrl.predict, venv.step
        for _ in range(k):
            obs, _, term, trunc, _ = step(a)
            a, _ = predict(obs)

    out = {}
    for key, fn, setup in (("step", replay, lambda: venv.reset(seed=0)), ("afismc_do closed loop", loop, start)):
        rate, bare = _paired_rates(fn, calls, repeats, bare_n=calls * batch, setup=setup)
        rate *= batch
        out[key] = {"env_steps_per_s": rate, "bare_steps_per_s": bare, "ratio_to_bare": rate / bare,
                    "num_envs": batch, "nthread": nthread}
    venv.close()
    return out


def _thread_rates(steps: int, repeats: int, batch: int = VECTOR_B) -> dict[str, float]:
    """Physics only: ``mujoco.batch.Batch.step`` of B envs on 1 and 2 threads, per env-step,
    against bare ``mj_step`` (both unpinned)."""
    import mujoco
    import mujoco.batch

    from puma560 import envs

    global _clock
    model = envs.load_model(3, joint_limits=False)
    calls = max(steps // batch, 20)
    out = {}
    for nthread in (1, 2):
        b = mujoco.batch.Batch(model, nsim=batch, nthread=nthread)

        def run(k, b=b):
            b.reset()
            step = b.step
            for _ in range(k):
                step()

        saved, _clock = _clock, time.perf_counter  # threads: elapsed time
        try:
            rate, bare = _paired_rates(run, calls, repeats, bare_n=calls * batch)
        finally:
            _clock = saved
        out[f"batch.step {nthread} thread(s)"] = rate * batch / bare
    return out


@contextlib.contextmanager
def _one_core():
    """Run the single-process figures pinned to one core (where the OS allows), then restore.

    Unpinned, the scheduler moves the process between the cores, and the ratios of one
    run spread by about +-10 % here; pinned, by about +-2 %.  The sweep figure runs after
    the mask is restored, since its workers inherit it.  Yields the core, or None.
    """
    if not hasattr(os, "sched_setaffinity"):
        yield None
        return
    saved = os.sched_getaffinity(0)
    core = max(saved)
    try:
        os.sched_setaffinity(0, {core})
    except OSError:
        yield None
        return
    try:
        yield core
    finally:
        os.sched_setaffinity(0, saved)


def measure(*, steps: int = 20000, repeats: int = 3, controllers_to_time=None, sweep: bool = False,
            threads: bool = False, clock: str = "cpu") -> dict[str, Any]:
    """All figures of ``puma560 perf`` as a dict (rates in steps/s, ratios to bare mj_step)."""
    global _clock
    if clock not in CLOCKS:
        raise ValueError(f"clock must be one of {sorted(CLOCKS)}, got {clock!r}")
    saved, _clock = _clock, CLOCKS[clock]
    try:
        with _one_core() as core:
            result = _measure_single_process(steps, repeats, controllers_to_time)
    finally:
        _clock = saved
    result["pinned_core"] = core
    result["clock"] = clock
    if threads:
        result["batch_threads"] = _thread_rates(steps, repeats)
    if sweep:
        from puma560.benchmarks.sweep import sweep_throughput

        result["sweep"] = sweep_throughput()
    loop = result["closed_loop"]["afismc_do on Puma560Fault-v0"]["ratio_to_bare"]
    vec = result["vector_env"][f"afismc_do closed loop B={VECTOR_B}"]["ratio_to_bare"]
    result["targets"] = {
        "env_step_fault >= 20% of bare": result["env_step"]["Puma560Fault-v0"]["ratio_to_bare"] >= 0.20,
        "afismc_do closed loop >= 5% of bare": loop >= 0.05,
        f"afismc_do closed loop over the vector env (B={VECTOR_B}) >= 35% of bare per env-step": vec >= 0.35,
        "batched64 predict <= 4x single (every controller)": all(
            c["batched_over_single"] <= 4.0 for c in result["predict"].values()),
    }
    if sweep:
        result["targets"]["sweep 2 workers >= 1.8x one process"] = result["sweep"]["speedup"] >= 1.8
    return result


def _measure_single_process(steps: int, repeats: int, controllers_to_time) -> dict[str, Any]:
    from puma560 import controllers

    bare = _bare_rate(steps * 5, repeats)
    result: dict[str, Any] = {"bare_mj_step_per_s": bare, "steps": steps, "repeats": repeats}
    envs_out = {}
    warm = int(round(ENV_WINDOW_START_S / 1e-3))
    for env_id in ("Puma560-v0", "Puma560Fault-v0"):
        actions = _recorded_actions(env_id, warm + steps)
        rate, bare_here = _env_rate(env_id, actions, repeats, warm)
        envs_out[env_id] = {"steps_per_s": rate, "bare_steps_per_s": bare_here, "ratio_to_bare": rate / bare_here}
    result["env_step"] = envs_out
    vec = _vector_rates("Puma560Fault-v0", actions, steps, repeats)
    result["vector_env"] = {f"{key} B={VECTOR_B}": v for key, v in vec.items()}
    names = controllers_to_time or [n for n in controllers.available()]
    result["predict"] = {
        name: {**c, "single_ratio_to_bare_step": c["single_us"] * 1e-6 * bare}
        for name, c in _predict_costs(names, max(steps // 10, 200), repeats).items()
    }
    loop, bare_loop = _closed_loop_rate("afismc_do", "Puma560Fault-v0", steps, repeats)
    result["closed_loop"] = {"afismc_do on Puma560Fault-v0": {"steps_per_s": loop, "bare_steps_per_s": bare_loop,
                                                              "ratio_to_bare": loop / bare_loop}}
    return result


def format_table(result: dict[str, Any]) -> str:
    bare = result["bare_mj_step_per_s"]
    core = result.get("pinned_core")
    where = f", pinned to core {core}" if core is not None else ""
    clock = result.get("clock", "wall")
    lines = [f"bare mujoco.mj_step (the envs' 3-joint model{where}; {clock} clock): {bare:,.0f} steps/s  (ratio 1.000)",
             ""]
    lines.append(f"{'env.step':<38} {'steps/s':>12} {'bare':>10} {'ratio':>8}")
    for key, v in result["env_step"].items():
        lines.append(f"{key:<38} {v['steps_per_s']:>12,.0f} {v['bare_steps_per_s']:>10,.0f} {v['ratio_to_bare']:>8.3f}")
    lines.append("")
    lines.append(f"{'predict (per call)':<20} {'single us':>10} {'x bare step':>12} {'batch64 us':>11} {'batch/single':>13}")
    for name, v in result["predict"].items():
        lines.append(f"{name:<20} {v['single_us']:>10.1f} {v['single_ratio_to_bare_step']:>12.1f} "
                     f"{v['batched64_us']:>11.1f} {v['batched_over_single']:>13.2f}")
    lines.append("")
    for key, v in result["closed_loop"].items():
        lines.append(f"closed loop {key}: {v['steps_per_s']:,.0f} steps/s against bare "
                     f"{v['bare_steps_per_s']:,.0f}, ratio {v['ratio_to_bare']:.3f}")
    lines.append("")
    lines.append(f"{'vector env (Puma560Fault-v0, 1 thread)':<38} {'env-steps/s':>12} {'bare':>10} {'ratio':>8}")
    for key, v in result["vector_env"].items():
        lines.append(f"{key:<38} {v['env_steps_per_s']:>12,.0f} {v['bare_steps_per_s']:>10,.0f} "
                     f"{v['ratio_to_bare']:>8.3f}")
    for key, ratio in result.get("batch_threads", {}).items():
        lines.append(f"physics of {VECTOR_B} envs, {key} (unpinned): {ratio:.3f} of bare per env-step")
    if "sweep" in result:
        lines.append(f"sweep: {json.dumps(result['sweep'])}")
    lines.append("")
    for key, ok in result["targets"].items():
        lines.append(f"target {key}: {'met' if ok else 'NOT met'}")
    return "\n".join(lines)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--steps", type=int, default=20000, help="steps per timed block (default 20000)")
    parser.add_argument("--repeats", type=int, default=3, help="timed blocks per figure; the best is kept (default 3)")
    parser.add_argument("--sweep", action="store_true", help="also measure the sweep's multi-process throughput")
    parser.add_argument("--clock", choices=sorted(CLOCKS), default="cpu",
                        help="cpu: the process's CPU time (default; robust to other processes on a shared "
                             "machine); wall: elapsed time")
    parser.add_argument("--threads", action="store_true",
                        help=f"also measure the physics of {VECTOR_B} envs on mujoco.batch's 1 and 2 threads")
    parser.add_argument("--out", help="also write the figures as JSON to this file")


def main(args: argparse.Namespace) -> int:
    if args.out:
        from puma560.benchmarks.io import check_out_file

        check_out_file(args.out)  # first: before the measurement, not after it
    if args.steps < 100:
        raise ValueError(f"--steps must be at least 100, got {args.steps}")
    if args.repeats < 1:
        raise ValueError(f"--repeats must be at least 1, got {args.repeats}")
    result = measure(steps=args.steps, repeats=args.repeats, sweep=args.sweep, threads=args.threads,
                     clock=getattr(args, "clock", "cpu"))
    print(format_table(result))
    if args.out:
        from puma560.benchmarks.io import atomic_write_json, versions

        atomic_write_json(args.out, {**result, "versions": versions()})
    return 0
