"""airsled tune on a real PostgreSQL server: two workers share one study, as do the worker
processes of one command, and a worker SIGKILLed mid-trial leaves its trial FAILED and retried
(Optuna's heartbeat), and so does a worker whose database connections are cut.

The server comes from ``.ci/postgres.sh`` (``.ci/run`` starts it and exports
``AIRSLED_TEST_PG_URL``; run ``eval "$(bash .ci/postgres.sh start)"`` to do the same by hand).
Without a server these tests skip and say why, except under CI (``CI=true`` or
``AIRSLED_REQUIRE_PG=1``), where they fail.
"""

from __future__ import annotations

import contextlib
import datetime
import os
import signal
import subprocess
import sys
import time
import uuid

import pytest

optuna = pytest.importorskip("optuna", reason="the tune extra is not installed")

URL_ENV = "AIRSLED_TEST_PG_URL"
REQUIRED = (
    os.environ.get("CI", "").lower() in ("1", "true", "yes")
    or os.environ.get("AIRSLED_REQUIRE_PG") == "1"
)
COMMON = ["--algo", "a2c", "--variant", "base", "--seeds", "0-1", "--episodes", "9"]


@pytest.fixture(scope="module")
def pg_url() -> str:
    url = os.environ.get(URL_ENV)
    why = None
    if not url:
        why = f'{URL_ENV} is not set (start a server with: eval "$(bash .ci/postgres.sh start)")'
    else:
        try:
            import psycopg2

            psycopg2.connect(url, connect_timeout=5).close()
        except Exception as exc:
            why = f"no PostgreSQL server at {URL_ENV}: {str(exc).strip().splitlines()[0]}"
    if why is not None:
        if REQUIRED:
            pytest.fail(f"under CI the PostgreSQL tests must run: {why}")
        pytest.skip(why)
    return url


def worker(url: str, study: str, trials: int, *extra: str, jobs: int = 1) -> subprocess.Popen:
    """``airsled tune`` on ``study``: ``jobs`` > 1 runs them in worker processes (the default
    with --storage)."""
    args = [
        sys.executable,
        "-c",
        "from airsled.cli import main; main()",
        "tune",
        *extra,
        "--trials",
        str(trials),
        "--jobs",
        str(jobs),
        "--storage",
        url,
        "--study",
        study,
        "--no-report",
    ]
    return subprocess.Popen(args, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def load(url: str, study: str):
    from airsled.tune.study import _rdb_url

    return optuna.load_study(study_name=study, storage=_rdb_url(url))


def wait_running(url: str, study: str, proc: subprocess.Popen, timeout: float = 300.0) -> None:
    """Until the study has a RUNNING trial (the worker ``proc`` must not exit first)."""
    t0 = time.monotonic()
    while True:
        if proc.poll() is not None:
            pytest.fail(f"worker exited early: {proc.stderr.read()}")
        if time.monotonic() - t0 > timeout:
            pytest.fail("no trial started")
        with contextlib.suppress(KeyError):  # KeyError: the study does not exist yet
            if any(t.state.name == "RUNNING" for t in load(url, study).trials):
                return
        time.sleep(0.1)


def test_two_workers_share_one_study(pg_url):
    study = f"two-{uuid.uuid4().hex[:8]}"
    procs = [worker(pg_url, study, 3, *COMMON) for _ in range(2)]
    for p in procs:
        _, err = p.communicate(timeout=600)
        assert p.returncode == 0, err
    s = load(pg_url, study)
    numbers = [t.number for t in s.trials]
    assert len(numbers) == 6 and sorted(numbers) == list(range(6))  # unique, none lost
    assert all(t.state.name in ("COMPLETE", "PRUNED") for t in s.trials)
    workers = {t.user_attrs["worker"] for t in s.trials}
    assert len(workers) == 2  # both did work
    assert sum(1 for t in s.trials if t.user_attrs.get("baseline")) == 1  # queued once


def test_one_command_runs_its_jobs_in_worker_processes(pg_url):
    study = f"procs-{uuid.uuid4().hex[:8]}"
    # trials of about a second, so that the worker that starts second still finds some left
    slow = ["--algo", "ppo", "--variant", "er", "--seeds", "0-5", "--episodes", "61"]
    proc = worker(pg_url, study, 5, *slow, "--pruner", "none", jobs=2)
    _, err = proc.communicate(timeout=600)
    assert proc.returncode == 0, err
    s = load(pg_url, study)
    assert sorted(t.number for t in s.trials) == list(range(5))  # unique, none lost
    assert all(t.state.name == "COMPLETE" for t in s.trials)
    workers = {t.user_attrs["worker"] for t in s.trials}
    assert len(workers) == 2 and f":{proc.pid}" not in " ".join(workers)
    assert "5/5 done" in err


def _kill_mid_trial(url: str, study: str, *extra: str, age: float = 1.5) -> set[int]:
    """Start a worker, SIGKILL it once a trial has run ``age`` s (so its heartbeat is recorded),
    and return the numbers of the trials it left RUNNING (empty if the kill lost the race with
    the trial's end)."""
    victim = worker(url, study, 5, *extra)
    try:
        wait_running(url, study, victim)
        while True:
            if victim.poll() is not None:
                pytest.fail(f"worker exited early: {victim.stderr.read()}")
            now = datetime.datetime.now()
            running = [t for t in load(url, study).trials if t.state.name == "RUNNING"]
            if any((now - t.datetime_start).total_seconds() >= age for t in running):
                os.kill(victim.pid, signal.SIGKILL)
                break
            time.sleep(0.05)
    finally:
        victim.kill()
        victim.wait()
    return {t.number for t in load(url, study).trials if t.state.name == "RUNNING"}


def test_sigkilled_worker_trial_fails_and_is_retried(pg_url):
    # trials of a few seconds (the first is the paper's settings, about 3 s on an idle 2-core
    # machine), so that one is surely running when the worker is killed
    slow = ["--algo", "ppo", "--variant", "er", "--seeds", "0-9", "--episodes", "201"]
    beat = ["--heartbeat", "1", "--grace", "3", "--pruner", "none"]
    for _ in range(3):  # a kill that lands just as a trial ends leaves nothing running: again
        study = f"kill-{uuid.uuid4().hex[:8]}"
        killed = _kill_mid_trial(pg_url, study, *slow, *beat)
        if killed:
            break
    assert killed, "the killed worker had no running trial, three times"
    before = len(load(pg_url, study).trials)
    time.sleep(3.5)  # past the grace period: the next worker fails the stale trial
    survivor = worker(pg_url, study, 1 + len(killed), *slow, *beat)
    _, err = survivor.communicate(timeout=600)
    assert survivor.returncode == 0, err
    s = load(pg_url, study)
    by_number = {t.number: t for t in s.trials}
    for n in killed:
        assert by_number[n].state.name == "FAIL"
    retried = [t for t in s.trials if t.system_attrs.get("failed_trial") in killed]
    assert len(retried) == len(killed) and all(t.state.name == "COMPLETE" for t in retried)
    # nothing lost or counted twice: the killed trials failed once, the survivor ran the rest
    assert len(s.trials) == before + 1 + len(killed)
    assert all(t.state.name in ("COMPLETE", "FAIL") for t in s.trials)


def _terminate_other_backends(url: str) -> int:
    """Close every connection to the test database but this one, as a server restart or a
    network cut would (the tests run one at a time, so they are the worker's)."""
    import psycopg2

    with contextlib.closing(psycopg2.connect(url, connect_timeout=5)) as conn:
        conn.autocommit = True
        with conn.cursor() as cur:
            cur.execute(
                "SELECT count(pg_terminate_backend(pid)) FROM pg_stat_activity "
                "WHERE datname = current_database() AND pid <> pg_backend_pid()"
            )
            return int(cur.fetchone()[0])


@pytest.mark.parametrize("jobs", [1, 2], ids=["in-process", "worker-processes"])
def test_a_lost_connection_stops_the_worker_in_one_line_and_the_study_goes_on(pg_url, jobs):
    study = f"lost-{uuid.uuid4().hex[:8]}"
    slow = ["--algo", "ppo", "--variant", "er", "--seeds", "0-5", "--episodes", "61"]
    beat = ["--heartbeat", "1", "--grace", "3", "--pruner", "none"]
    victim = worker(pg_url, study, 50, *slow, *beat, jobs=jobs)
    try:
        wait_running(pg_url, study, victim)
        assert _terminate_other_backends(pg_url) >= 1
        _, err = victim.communicate(timeout=600)
    finally:
        victim.kill()
        victim.wait()
    assert victim.returncode == 3, err
    assert "Traceback" not in err and "failed with" not in err
    last = err.strip().splitlines()[-1]
    assert last.startswith("airsled: storage error: lost postgresql://")
    assert "Continue with:" in last
    # the study goes on: a new worker fails the lost trials once they are stale and retries them
    lost = {t.number for t in load(pg_url, study).trials if t.state.name == "RUNNING"}
    time.sleep(3.5)
    survivor = worker(pg_url, study, 1 + len(lost), *slow, *beat)
    _, err = survivor.communicate(timeout=600)
    assert survivor.returncode == 0, err
    s = load(pg_url, study)
    states = {t.number: t.state.name for t in s.trials}
    assert all(states[n] == "FAIL" for n in lost)
    retried = [t for t in s.trials if t.system_attrs.get("failed_trial") in lost]
    assert len(retried) == len(lost) and all(t.state.name == "COMPLETE" for t in retried)
