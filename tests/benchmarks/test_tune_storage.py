"""``puma560 tune --storage URL``: several workers on one study in a shared PostgreSQL database.

The issue asks that workers on several machines can tune one study through a shared database.
This starts a throwaway PostgreSQL server (the ``postgres`` binaries of the machine) and runs
two workers on the same study at once, as two machines would.  Before the heartbeat fix, the
second worker failed the first one's running trial at its start, and the first crashed with
``UpdateFinishedTrialError`` when it finished that trial.
"""

import multiprocessing as mp
import os
import shutil
import socket
import subprocess
import tempfile

import pytest

from puma560.benchmarks import tune

PG_BIN = "/usr/lib/postgresql/15/bin"


def _pg_binary(name):
    path = shutil.which(name) or os.path.join(PG_BIN, name)
    return path if os.path.exists(path) else None


def _free_port():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture(scope="module")
def postgres_url():
    pytest.importorskip("psycopg")
    initdb, pg_ctl = _pg_binary("initdb"), _pg_binary("pg_ctl")
    if initdb is None or pg_ctl is None:
        pytest.skip("no PostgreSQL server binaries (initdb, pg_ctl) on this machine")
    root = tempfile.mkdtemp(prefix="puma560-pg-")
    as_user = []
    if os.geteuid() == 0:  # the server refuses to run as root
        import pwd

        try:
            user = pwd.getpwnam("postgres")
        except KeyError:
            pytest.skip("running as root and there is no postgres user to run the server")
        os.chown(root, user.pw_uid, user.pw_gid)
        as_user = ["runuser", "-u", "postgres", "--"]
    data, port = os.path.join(root, "data"), _free_port()
    subprocess.run(as_user + [initdb, "-D", data, "-A", "trust", "-U", "postgres"], check=True,
                   capture_output=True)
    subprocess.run(as_user + [pg_ctl, "-D", data, "-w", "-l", os.path.join(root, "log"), "-o",
                              f"-p {port} -k {root} -c listen_addresses=127.0.0.1", "start"],
                   check=True, capture_output=True)
    try:
        import psycopg

        with psycopg.connect(f"host=127.0.0.1 port={port} user=postgres dbname=postgres", autocommit=True) as c:
            c.execute("CREATE DATABASE tune")
        yield f"postgresql+psycopg://postgres@127.0.0.1:{port}/tune"
    finally:
        subprocess.run(as_user + [pg_ctl, "-D", data, "-m", "immediate", "stop"], capture_output=True)
        shutil.rmtree(root, ignore_errors=True)


def _suite():
    scen = {"name": "tiny#0", "stratum": "tiny", "duration": 0.3,
            "faults": [{"type": "gain", "joint": 2, "value": 0.5, "onset": 0.1, "rate": None, "end": None}],
            "disturbances": [{"type": "paper_load", "scale": 1.0}]}
    return [scen, dict(scen, name="tiny#1")]


def _worker(url, trials):
    return tune.run_study("ctc", "generous", storage=url, trials=trials, suite=_suite(), rungs=(1, 1), seed=5,
                          shared=True)


def test_two_workers_tune_one_study_in_a_shared_postgres_database(postgres_url):
    import optuna
    from optuna.trial import TrialState

    ctx = mp.get_context("spawn")
    with ctx.Pool(2) as pool:
        pool.apply(os.getpid), pool.apply(os.getpid)  # both workers started (spawned, imported)
        # the two create the schema at the same time (a fresh database), as two machines could
        a = pool.apply_async(_worker, (postgres_url, 6))
        b = pool.apply_async(_worker, (postgres_url, 6))
        results = [a.get(timeout=300), b.get(timeout=300)]
    store = optuna.storages.RDBStorage(postgres_url)
    try:
        trials = optuna.load_study(study_name="ctc-generous", storage=store).get_trials(deepcopy=False)
    finally:
        store.engine.dispose()  # close the pooled connections (psycopg warns at their collection)
    states = [t.state for t in trials]
    assert TrialState.FAIL not in states and TrialState.RUNNING not in states
    assert 6 <= len(trials) <= 7  # each worker stops once the study has 6 finished trials
    assert sorted(t.number for t in trials) == list(range(len(trials)))
    # the paper set (trial 0) is enqueued by whichever worker created the study; one that starts
    # at the same instant may enqueue it too, so it is at most twice among the first trials
    assert trials[0].params == tune.paper_values("ctc")
    assert sum(t.params == tune.paper_values("ctc") for t in trials) <= 2
    # both workers drew trials, and their trials overlapped in time (a shared study, not a queue)
    assert all(r["finished"] >= 1 for r in results)
    spans = sorted((t.datetime_start, t.datetime_complete) for t in trials)
    assert any(s2 < e1 for (_, e1), (s2, _) in zip(spans, spans[1:]))


def test_a_bad_storage_url_is_refused_before_any_work():
    with pytest.raises(ValueError, match="--storage must be a database URL"):
        tune.check_storage_url("not a url")
    with pytest.raises(ValueError, match="no database dialect"):
        tune.check_storage_url("nosuchdb://host/db")
