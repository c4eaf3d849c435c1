"""Issue 12: results integrity under concurrency and damage, and clean errors.

* one process owns an output folder (``benchmarks.io.output_lock``): a second sweep, paper
  or tune into it exits 2 at once, before any simulation;
* ``results.csv`` is read as whole CSV records: a trailing partial record (cut at any byte,
  however many lines it spans) is dropped with a warning, a repeated (scenario, policy) is
  counted once;
* a task that fails (a policy that emits NaN) is recorded in its row and the sweep goes on;
* bad ``--out``, ``--seed``, corrupt JSON files: exit 2 with one line naming them.

The tests that run the CLI in another process make its timing deterministic with the
sweep's test hook ``PUMA560_SWEEP_TEST_PAUSE="K:DIR"`` (benchmarks/sweep/run.py): the child
writes exactly K rows, creates ``DIR/paused`` and waits (holding its lock) until the test
creates ``DIR/resume`` or interrupts it.  The child's SIGINT is reset to the default
(``preexec_fn``), since a background job of a non-interactive shell starts with SIGINT
ignored and its children would inherit that.
"""

from __future__ import annotations

import json
import math
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from puma560.benchmarks import executor, io, sweep
from puma560.benchmarks.sweep import report as sweep_report
from puma560.benchmarks.cli import main as cli_main
from puma560.benchmarks.sweep import DETERMINISTIC_COLUMNS, ResultsRepairWarning, read_results, run_sweep

ROOT = Path(io.__file__).resolve().parent.parent
POLICIES = ["pid", "ctc"]
N = 3
DURATION = 0.02
SEED = 5

#: Few examples, no timing deadline, a fixed sequence and no example database: the suite stays
#: fast and cannot flake.
FEW = settings(max_examples=8, deadline=None, derandomize=True, database=None,
               suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])
MANY = settings(max_examples=60, deadline=None, derandomize=True, database=None,
                suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])


def _key(row):
    return (row["scenario_index"], row["policy"])


def _deterministic(rows):
    return [{c: r[c] for c in DETERMINISTIC_COLUMNS} for r in sorted(rows, key=_key)]


@pytest.fixture(scope="module")
def small_sweep(tmp_path_factory):
    """An undamaged 3-scenario x 2-policy sweep: its folder, rows and the text of its results.csv."""
    out = tmp_path_factory.mktemp("integrity_ref")
    run_sweep(POLICIES, N, out=out, duration=DURATION, seed=SEED, workers=1, progress=False, report=False)
    text = (out / "results.csv").read_bytes().decode("utf-8")  # as written: csv's \r\n line ends
    assert text.endswith("\r\n")
    return out, read_results(out / "results.csv"), text


def _record_starts(text: str) -> list[int]:
    """Offsets where each record starts (the header first; records here are one line each)."""
    starts, pos = [], 0
    for line in text.split("\n")[:-1]:
        starts.append(pos)
        pos += len(line) + 1
    return starts


def _write(path, text):
    path.write_bytes(text.encode("utf-8"))


def _text(path):
    return path.read_bytes().decode("utf-8")


def _read(path, **kw):
    """read_results, with its repair warning allowed (the tests say when they expect one)."""
    import warnings

    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", ResultsRepairWarning)
        rows = read_results(path, **kw)
    return rows, [str(w.message) for w in caught if issubclass(w.category, ResultsRepairWarning)]


# --------------------------------------------------------------------------- the results reader


def test_a_cut_at_every_byte_of_the_last_record_drops_only_that_record(tmp_path, small_sweep):
    _, rows, text = small_sweep
    last = _record_starts(text)[-1]
    path = tmp_path / "results.csv"
    for cut in range(last, len(text) + 1):
        _write(path, text[:cut])
        repair = cut % 23 == 0 or cut > len(text) - 4  # the repair fsyncs: checked at a sample of the cuts
        got, notes = _read(path, repair=repair)
        if cut == len(text):
            assert got == rows and not notes
            continue
        assert got == rows[:-1], cut
        assert bool(notes) == (cut > last), cut  # at the record boundary nothing is damaged
        if repair:
            assert _text(path) == text[:last], cut  # repaired to the last whole record


@pytest.mark.parametrize("joint, lines", [("", 1), ("\r\n", 2), ("\n\n", 3)])
def test_a_cut_record_that_swallowed_a_later_row_is_dropped_whole(tmp_path, small_sweep, joint, lines):
    """Issue 12, 2: a cut inside the quoted scenario field, then a row appended after it: the
    open quote makes one CSV record of the cut and the rows after it, over several physical
    lines.  Popping the last line left the cut in the file, which swallowed the re-appended
    row on every rerun; now the whole record goes, with a warning, and the file is repaired."""
    _, rows, text = small_sweep
    starts = _record_starts(text)
    last = starts[-1]
    line = text[last:]
    cut = last + line.index('"{') + 10  # inside the quoted JSON of the scenario
    path = tmp_path / "results.csv"
    _write(path, text[:cut] + joint + line)  # a row appended after the cut
    got, notes = _read(path, repair=True)
    assert got == rows[:-1]
    assert len(notes) == 1 and f"on {lines} line(s)" in notes[0] and "partial last record" in notes[0]
    assert _text(path) == text[:last]
    again, notes = _read(path)
    assert again == rows[:-1] and not notes


def test_a_cut_header_is_an_empty_file(tmp_path, small_sweep):
    _, _, text = small_sweep
    header_end = _record_starts(text)[1]
    path = tmp_path / "results.csv"
    for cut in (1, 10, header_end - 2, header_end - 1):
        _write(path, text[:cut])
        got, notes = _read(path, repair=True)
        assert got == [] and notes and not path.exists()


def test_a_malformed_record_before_the_last_is_refused(tmp_path, small_sweep):
    _, _, text = small_sweep
    starts = _record_starts(text)
    bad = text[: starts[2]] + "garbage,1,2\r\n" + text[starts[2]:]
    path = tmp_path / "results.csv"
    _write(path, bad)
    with pytest.raises(ValueError, match=r"record 3 is malformed .*only the last record may be cut"):
        read_results(path)


def test_repeated_rows_are_counted_once(tmp_path, small_sweep):
    """Issue 12, 3: duplicated (scenario, policy) rows were counted: '7 runs: 1 policies x 6 scenarios'."""
    out, rows, text = small_sweep
    starts = _record_starts(text)
    folder = tmp_path / "dup"
    shutil.copytree(out, folder)
    path = folder / "results.csv"
    _write(path, text + text[starts[1]: starts[2]] + text[starts[3]: starts[4]])
    got, notes = _read(path)
    assert got == rows and len(notes) == 1 and notes[0].count("counted once") == 2
    with pytest.warns(ResultsRepairWarning, match="counted once"):
        summary_path = sweep_report.write_report(folder)
    summary = summary_path.read_text()
    assert f"{len(rows)} runs: {len(POLICIES)} policies x {N} scenarios" in summary
    for p in POLICIES:
        line = next(ln for ln in summary.splitlines() if ln.startswith(f"| {p} |"))
        assert line.split("|")[2].strip() == str(N)
    # A rerun repairs the file (one row per key) and runs nothing new
    with pytest.warns(ResultsRepairWarning, match="removed from the file"):
        res = run_sweep(POLICIES, N, out=folder, duration=DURATION, seed=SEED, workers=1, progress=False,
                        report=False)
    assert res["n_new"] == 0 and res["n_done"] == len(rows)
    assert _text(path) == text


def test_repeated_rows_with_other_results_are_refused(tmp_path, small_sweep):
    _, _, text = small_sweep
    starts = _record_starts(text)
    row = text[starts[1]: starts[2]]
    fields = row.split(",")
    fields[8] = repr(float(fields[8]) * 2)  # another rmse_mean for the same (scenario, policy)
    path = tmp_path / "results.csv"
    _write(path, text + ",".join(fields))
    with pytest.raises(ValueError, match=r"records 2 and 8 both hold scenario 0.*different results"):
        read_results(path)


# Damage to the end of the file: a cut at any byte, then perhaps the start of a row (an
# interrupted write) or a whole row (appended after the cut by an older resume).
_damage = st.tuples(st.floats(0.0, 1.0), st.sampled_from(["none", "prefix", "whole"]), st.integers(0, 5),
                    st.floats(0.0, 1.0))


def _damaged(text: str, damage) -> str:
    frac, tail, which, frac2 = damage
    starts = _record_starts(text)
    cut = int(round(frac * len(text)))
    if cut < starts[1]:
        return text[:cut]  # a cut header (the first write is the header and a row, in one write)
    line = text[starts[1 + which % (len(starts) - 1)]:][: len(text)]
    line = line[: line.index("\n") + 1]
    if tail == "prefix":
        return text[:cut] + line[: int(frac2 * (len(line) - 1))]
    if tail == "whole":
        return text[:cut] + line
    return text[:cut]


@MANY
@given(damage=_damage)
def test_damage_to_the_end_leaves_a_prefix_of_the_rows(tmp_path, small_sweep, damage):
    """Property: whatever the damage at the end, the reader keeps rows of the undamaged file
    (each once), never more than it had, and the repaired file parses without a warning."""
    _, rows, text = small_sweep
    path = tmp_path / "results.csv"
    _write(path, _damaged(text, damage))
    got, _ = _read(path, repair=True)
    ref = {_key(r): r for r in rows}
    assert all(ref[_key(r)] == r for r in got)
    assert len({_key(r) for r in got}) == len(got) <= len(rows)
    again, notes = _read(path, repair=True)
    assert again == got and not notes


@pytest.mark.slow
@FEW
@given(damage=_damage)
def test_any_damage_to_the_end_resumes_to_the_undamaged_rows(tmp_path_factory, small_sweep, damage):
    """Property (issue 12): any damage to the end of results.csv resumes to the same final rows
    as the undamaged run."""
    out, rows, text = small_sweep
    folder = tmp_path_factory.mktemp("damaged")
    shutil.copy(out / "sweep.json", folder / "sweep.json")
    _write(folder / "results.csv", _damaged(text, damage))
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ResultsRepairWarning)
        run_sweep(POLICIES, N, out=folder, duration=DURATION, seed=SEED, workers=1, progress=False, report=False)
    final, notes = _read(folder / "results.csv")
    assert not notes
    assert _deterministic(final) == _deterministic(rows)


# --------------------------------------------------------------------------- a task that fails


class _NaNAfter:
    """A policy that emits NaN from its 6th step on."""

    def __init__(self):
        self.k = 0

    def predict(self, obs, state=None, episode_start=None, deterministic=True):
        self.k += 1
        return np.full(3, math.nan if self.k > 5 else 0.0), state


def test_a_policy_that_emits_nan_is_recorded_in_its_row(tmp_path, small_sweep, monkeypatch):
    """Issue 12, 10: the error ends that task only; its row says what happened, and the
    report counts it as an error (not a divergence, not in the RMSE statistics)."""
    out, rows, text = small_sweep
    scen = sweep.make_scenarios(1, seed=SEED, duration=DURATION)
    task = sweep.make_tasks(scen, ["pid"], seed=SEED, duration=DURATION)[0]
    monkeypatch.setattr(executor, "build_policy", lambda spec, env: _NaNAfter())
    row = sweep.run_task(task)
    assert row["error"].startswith("ValueError: action must be finite")
    assert row["n_steps"] is None and row["diverged"] is None and row["rmse_mean"] is None
    assert row["scenario_index"] == 0 and row["policy"] == "pid" and row["wall_s"] > 0
    # The row in the results file: read back, and reported
    folder = tmp_path / "with_error"
    shutil.copytree(out, folder)
    starts = _record_starts(text)
    kept = text[: starts[1]] + "".join(text[a:b] for a, b in zip(starts[1:], starts[2:] + [len(text)])
                                       if not text[a:b].startswith("0,"))
    _write(folder / "results.csv", kept)
    io.append_csv_row(folder / "results.csv", row, sweep.RESULT_COLUMNS)
    got = read_results(folder / "results.csv")
    mine = next(r for r in got if _key(r) == (0, "pid"))
    assert mine["error"] == row["error"] and mine["rmse_mean"] is None and mine["n_steps"] is None
    summary = sweep_report.write_report(folder).read_text()
    line = next(ln for ln in summary.splitlines() if ln.startswith("| pid |"))
    cells = [c.strip() for c in line.strip("|").split("|")]
    assert cells[3] == "0" and cells[4] == "1"  # diverged 0, errors 1
    assert "**error**: ValueError: action must be finite" in summary
    # A rerun counts the failed task as done (it would fail the same way) and runs nothing
    monkeypatch.undo()
    res = run_sweep(["pid"], 1, out=folder, duration=DURATION, seed=SEED, workers=1, progress=False, report=False)
    assert res["n_new"] == 0


# --------------------------------------------------------------------------- one owner per folder


def _sweep_cmd(out, *, n, seed=0, duration=0.05):
    return [sys.executable, "-m", "puma560.benchmarks.cli", "sweep", "--policies", "pid", "--n", str(n), "--duration",
            str(duration), "--workers", "1", "--seed", str(seed), "--out", str(out), "--no-progress"]


def _default_sigint():  # in the child, before exec: a background job starts with SIGINT ignored
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def _start(cmd, hook_dir=None, k=None):
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    env.pop(sweep._PAUSE_ENV, None)
    if hook_dir is not None:
        env[sweep._PAUSE_ENV] = f"{k}:{hook_dir}"
    return subprocess.Popen(cmd, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, start_new_session=True,
                            preexec_fn=_default_sigint)


def _wait_paused(proc, hook_dir, timeout=240.0):
    """Until the child has written its K rows and paused (a timeout only guards a broken child)."""
    deadline = time.monotonic() + timeout
    while not (hook_dir / "paused").exists():
        if proc.poll() is not None:
            out, err = proc.communicate()
            pytest.fail(f"the sweep ended (rc {proc.returncode}) before pausing: {err.decode()}")
        if time.monotonic() > deadline:
            proc.kill()
            pytest.fail("the sweep did not pause")
        time.sleep(0.02)


@pytest.mark.slow
def test_two_sweeps_into_one_folder_one_completes_one_is_refused(tmp_path):
    """Issue 12, 1: two identical sweeps (and a sweep of another seed) into one folder: one
    complete, duplicate-free results.csv and a clear refusal with exit 2, before any task."""
    out, hook = tmp_path / "sweep", tmp_path / "hook"
    hook.mkdir()
    n = 4
    first = _start(_sweep_cmd(out, n=n), hook, 2)
    try:
        _wait_paused(first, hook)
        assert len(read_results(out / "results.csv")) == 2
        for seed in (0, 1):  # the same command, and one with another seed
            second = _start(_sweep_cmd(out, n=n, seed=seed))
            _, err = second.communicate(timeout=240)
            assert second.returncode == 2, err.decode()
            lines = err.decode().strip().splitlines()
            assert len(lines) == 1 and "--out" in lines[0] and "in use by another puma560 process" in lines[0]
        assert len(read_results(out / "results.csv")) == 2  # the refused sweeps wrote nothing
        assert json.loads((out / "sweep.json").read_text())["seed"] == 0
    finally:
        (hook / "resume").write_text("")
        _, err = first.communicate(timeout=240)
    assert first.returncode == 0, err.decode()
    rows = read_results(out / "results.csv")
    assert sorted(_key(r) for r in rows) == [(i, "pid") for i in range(n)]
    assert all(r["seed"] == 0 for r in rows)
    assert _text(out / "results.csv").count("\n") == 1 + n


def test_a_held_folder_is_refused_by_every_command(tmp_path, capsys):
    out = tmp_path / "held"
    with io.output_lock(out):
        rc = cli_main(["sweep", "--policies", "pid", "--n", "1", "--duration", "0.01", "--out", str(out),
                       "--no-progress"])
        assert rc == 2 and "in use by another puma560 process" in capsys.readouterr().err
        rc = cli_main(["paper", "--out", str(out), "--policies", "ctc", "--duration", "0.01", "--no-progress"])
        assert rc == 2 and "in use by another puma560 process" in capsys.readouterr().err
    assert sorted(p.name for p in out.iterdir()) == [io.LOCK_NAME]  # nothing was written
    target = tmp_path / "tune"
    with io.output_lock(target):
        rc = cli_main(["tune", "--controllers", "ctc", "--trials", "1", "--workers", "1", "--out", str(target)])
        assert rc == 2 and "in use by another puma560 process" in capsys.readouterr().err
    assert sorted(p.name for p in target.iterdir()) == [io.LOCK_NAME]  # no study was started


@pytest.mark.slow
def test_a_real_interruption_loses_only_the_runs_in_flight(tmp_path):
    """Ctrl-C (SIGINT to the process group) in the middle of a CLI sweep, then a rerun.

    Independent of timing: the child pauses after exactly 3 rows and is interrupted there;
    its SIGINT is the default even when this test runs with SIGINT ignored (issue 12, 9)."""
    out, hook = tmp_path / "sweep", tmp_path / "hook"
    hook.mkdir()
    n = 6
    proc = _start(_sweep_cmd(out, n=n, seed=3), hook, 3)
    try:
        _wait_paused(proc, hook)
        os.killpg(proc.pid, signal.SIGINT)
        _, err = proc.communicate(timeout=120)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 130, err.decode()
    assert b"rerun the same command to resume" in err
    done = read_results(out / "results.csv")
    assert len(done) == 3
    summary = run_sweep(["pid"], n, out=out, duration=0.05, seed=3, workers=1, progress=False, report=False)
    assert summary["n_skipped"] == 3 and summary["n_new"] == n - 3
    keys = [r["scenario_index"] for r in read_results(out / "results.csv")]
    assert sorted(keys) == list(range(n))


# --------------------------------------------------------------------------- clean errors


def _cli(argv, capsys):
    rc = cli_main(argv)
    err = capsys.readouterr().err.strip()
    return rc, err


def test_sweep_out_onto_a_file_or_under_one(tmp_path, capsys):
    """Issue 12, 5: `puma560 sweep --out` onto a file was a traceback."""
    f = tmp_path / "a_file"
    f.write_text("x")
    for out, what in ((f, "is a file"), (f / "sub", "lies under the file")):
        rc, err = _cli(["sweep", "--policies", "pid", "--n", "1", "--duration", "0.01", "--out", str(out),
                        "--no-progress"], capsys)
        assert rc == 2 and len(err.splitlines()) == 1 and err.startswith("puma560 sweep: error: --out")
        assert what in err
    # --out is checked first: a bad --out is what is reported, even with another bad argument
    rc, err = _cli(["sweep", "--policies", "nope", "--n", "1", "--out", str(f), "--no-progress"], capsys)
    assert rc == 2 and "--out" in err and "nope" not in err


def test_run_errors_before_the_episode(tmp_path, capsys, monkeypatch):
    """Issue 12, 5 and 7: `puma560 run --seed -5`, --out onto a folder, under a file or in an
    unwritable place, and --duration against env-kwargs duration: exit 2, one line, no run."""
    import puma560.benchmarks.evaluate
    from puma560 import benchmarks

    def no_run(*a, **k):
        raise AssertionError("the episode ran")

    monkeypatch.setattr(benchmarks.evaluate, "evaluate", no_run)
    f = tmp_path / "a_file"
    f.write_text("x")
    base = ["run", "--policy", "pid", "--env", "Puma560-v0", "--duration", "0.01"]
    cases = [
        (["--seed", "-5"], "--seed must be an integer >= 0"),
        (["--out", str(tmp_path)], "is a folder"),
        (["--out", str(f / "x.json")], "lies under the file"),
        (["--out", "/proc/puma560-test/x.json"], "is not writable"),
        (["--env-kwargs", '{"duration": 2.0}'], "duration is given twice"),
    ]
    for extra, match in cases:
        rc, err = _cli(base + extra, capsys)
        assert rc == 2, (extra, err)
        assert len(err.splitlines()) == 1 and match in err, (extra, err)


def test_corrupt_json_files_are_named_before_any_task(tmp_path, capsys):
    """Issue 12, 7: a corrupt sweep.json or runs.json gave an error that did not name the file,
    and a corrupt runs.json was noticed only after every task had run."""
    out = tmp_path / "s"
    run_sweep(["pid"], 2, out=out, duration=0.01, seed=0, workers=1, progress=False, report=False, max_tasks=1)
    argv = ["sweep", "--policies", "pid", "--n", "2", "--duration", "0.01", "--out", str(out), "--no-progress"]
    good = (out / "runs.json").read_text()
    (out / "runs.json").write_text(good[: len(good) // 2])
    rc, err = _cli(argv, capsys)
    assert rc == 2 and "runs.json" in err and "not valid JSON" in err
    assert len(read_results(out / "results.csv")) == 1  # nothing ran
    (out / "runs.json").write_text(good)
    (out / "sweep.json").write_text("{")
    rc, err = _cli(argv, capsys)
    assert rc == 2 and "sweep.json" in err and "not valid JSON" in err
    assert len(read_results(out / "results.csv")) == 1


def test_corrupt_policy_metadata_is_named(tmp_path):
    pytest.importorskip("stable_baselines3")
    from puma560.benchmarks.rl.policy import read_metadata

    zip_path = tmp_path / "p.zip"
    zip_path.write_bytes(b"")
    zip_path.with_suffix(".json").write_text('{"algo": ')
    with pytest.raises(ValueError, match=r"policy metadata .*p\.json: not valid JSON"):
        read_metadata(zip_path)
    zip_path.with_suffix(".json").write_text('{"algo": 1}')
    with pytest.raises(ValueError, match=r"p\.json: policy metadata invalid"):
        read_metadata(zip_path)


def test_other_commands_check_out_first(tmp_path, capsys, monkeypatch):
    """--out of sensitivity, perf and video is checked before the work (it was written, or failed,
    only after the whole run)."""
    import puma560.benchmarks.perf
    from puma560 import benchmarks
    import puma560.benchmarks.sensitivity
    from puma560 import benchmarks

    def no_run(*a, **k):
        raise AssertionError("the work ran")

    monkeypatch.setattr(benchmarks.sensitivity, "run_sensitivity", no_run)
    monkeypatch.setattr(benchmarks.perf, "measure", no_run)
    f = tmp_path / "a_file"
    f.write_text("x")
    (tmp_path / "d.mp4").mkdir()
    for argv, match in ((["sensitivity", "--out", str(f)], "is a file"),
                        (["perf", "--out", str(tmp_path)], "is a folder"),
                        (["video", "--policies", "pid", "--duration", "1", "--out", str(tmp_path / "d.mp4")],
                         "is a folder")):
        rc, err = _cli(argv, capsys)
        assert rc == 2 and len(err.splitlines()) == 1 and match in err, (argv, err)
