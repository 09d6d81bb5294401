"""airsled tune on a real PostgreSQL server: any number of commands start together on a new
database, two workers share one study (each with its own sampler seed), as do the worker
processes of one command, and a worker SIGKILLed mid-trial leaves its trial FAILED and retried
(Optuna's heartbeat), and so does a worker whose database connections are cut. No password of
the storage URL reaches a file, a line or TensorBoard, on any path. ``.ci/run`` stops the server
it started, whatever happens.

The server comes from ``.ci/postgres.sh`` (``.ci/run`` starts it and exports
``AIRSLED_TEST_PG_URL``; run ``eval "$(bash .ci/postgres.sh start)"`` to do the same by hand).
It may be shared: a test that needs a new database creates its own and drops it after. Without
a server these tests skip and say why, except under CI (``CI=true`` or ``AIRSLED_REQUIRE_PG=1``),
where they fail.
"""

from __future__ import annotations

import contextlib
import datetime
import os
import shutil
import signal
import socket
import subprocess
import sys
import time
import uuid
from pathlib import Path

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


def _admin(url: str, sql: str) -> None:
    import psycopg2

    with contextlib.closing(psycopg2.connect(url, connect_timeout=5)) as conn:
        conn.autocommit = True
        with conn.cursor() as cur:
            cur.execute(sql)


@pytest.fixture
def fresh_db(pg_url):
    """A new, empty database on the server (its URL), dropped after the test: the server may be
    shared, so a test never drops a database it did not create."""
    from sqlalchemy.engine import make_url

    name = f"airsled_t_{uuid.uuid4().hex[:10]}"
    _admin(pg_url, f'CREATE DATABASE "{name}"')
    try:
        yield make_url(pg_url).set(database=name).render_as_string(hide_password=False)
    finally:
        _admin(pg_url, f'DROP DATABASE IF EXISTS "{name}" WITH (FORCE)')


SECRET = "s3cret-Pa55"
MASKED_OPTION = "--storage 'postgresql://airsled:***@"  # as the command shows it (shell-quoted)


def with_password(url: str, password: str = SECRET) -> str:
    """``url`` with a password (the test server trusts every local connection, so any works)."""
    from sqlalchemy.engine import make_url

    return make_url(url).set(password=password).render_as_string(hide_password=False)


def assert_no_secret(*texts: str, paths: tuple[Path, ...] = ()) -> None:
    """Neither the lines nor any file under ``paths`` holds the password."""
    for text in texts:
        assert SECRET not in text, text
    for root in paths:
        for p in [root, *root.rglob("*")] if root.exists() else []:
            if p.is_file():
                assert SECRET.encode() not in p.read_bytes(), p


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


def proposals(study) -> list[tuple]:
    """The parameters of every trial but the baseline (the paper's settings)."""
    return [
        tuple(sorted(t.params.items())) for t in study.trials if not t.user_attrs.get("baseline")
    ]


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
    # each command drew its own sampler seed: no machine repeats another's trials
    found = proposals(s)
    assert len(found) == 5 and len(set(found)) == 5


def test_many_commands_start_together_on_a_fresh_database(fresh_db):
    """The README's many-machine recipe on a new database: every worker creates Optuna's
    tables at once (before the fix, all but one failed with a duplicate pg_type key)."""
    study = "fresh"
    procs = [worker(fresh_db, study, 2, *COMMON) for _ in range(4)]
    errors = []
    for p in procs:
        _, err = p.communicate(timeout=600)
        errors.append((p.returncode, err))
    assert all(code == 0 for code, _ in errors), errors
    assert not any("duplicate key" in err or "Traceback" in err for _, err in errors)
    s = load(fresh_db, study)
    assert sorted(t.number for t in s.trials) == list(range(8))  # unique, none lost
    assert len({t.user_attrs["worker"] for t in s.trials}) == 4
    assert sum(1 for t in s.trials if t.user_attrs.get("baseline")) == 1
    from airsled.tune.study import commands_of

    seeds = [c["sampler_seed"] for c in commands_of(s)]
    assert len(seeds) == 4 and len(set(seeds)) == 4
    assert len(set(proposals(s))) == 7


def _open_at_barrier(url: str, barrier, results) -> None:
    from airsled.tune.storage import open_storage

    barrier.wait()  # every process creates the tables at the same instant
    try:
        open_storage(url, None)
        results.put("ok")
    except Exception as exc:
        results.put(f"{type(exc).__name__}: {exc}")


def test_the_tables_are_created_once_when_many_workers_open_a_new_database_at_once(fresh_db):
    import multiprocessing

    ctx = multiprocessing.get_context("spawn")
    n = 6
    barrier, results = ctx.Barrier(n), ctx.Queue()
    procs = [
        ctx.Process(target=_open_at_barrier, args=(fresh_db, barrier, results)) for _ in range(n)
    ]
    for p in procs:
        p.start()
    outcomes = [results.get(timeout=300) for _ in procs]
    for p in procs:
        p.join(timeout=60)
    assert outcomes == ["ok"] * n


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
    """Close every connection to the database of ``url`` but this one, as a server restart or a
    network cut would (a database of the test's own, so they are the worker's)."""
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
def test_a_lost_connection_stops_the_worker_in_one_line_and_the_study_goes_on(fresh_db, jobs):
    pg_url = fresh_db  # its own database: cutting its connections touches no other test's
    study = f"lost-{uuid.uuid4().hex[:8]}"
    slow = ["--algo", "ppo", "--variant", "er", "--seeds", "0-5", "--episodes", "61"]
    beat = ["--heartbeat", "1", "--grace", "3", "--pruner", "none"]
    victim = worker(with_password(pg_url), study, 50, *slow, *beat, jobs=jobs)
    try:
        wait_running(pg_url, study, victim)
        assert _terminate_other_backends(pg_url) >= 1
        out, err = victim.communicate(timeout=600)
    finally:
        victim.kill()
        victim.wait()
    assert victim.returncode == 3, err
    assert "Traceback" not in err and "failed with" not in err
    last = err.strip().splitlines()[-1]
    assert last.startswith("airsled: storage error: lost postgresql://airsled:***@")
    assert "Continue with:" in last and MASKED_OPTION in last
    assert_no_secret(out, err)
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


# ----------------------------------------------------------------------------- no secret
def test_no_password_reaches_a_file_a_line_or_tensorboard(pg_url, tmp_path):
    url = with_password(pg_url)
    study = f"secret-{uuid.uuid4().hex[:8]}"
    out, board = tmp_path / "tune", tmp_path / "tb"
    done = subprocess.run(
        [sys.executable, "-c", "from airsled.cli import main; main()", "tune", *COMMON,
         "--storage", url, "--study", study, "--trials", "2", "--jobs", "1", "--validate", "0",
         "--heldout-seeds", "100-101", "--out", str(out), "--tensorboard", str(board)],
        capture_output=True, text=True, timeout=600,
    )  # fmt: skip
    assert done.returncode == 0, done.stderr
    assert (out / "TUNING.md").exists() and any(board.rglob("events.out.tfevents.*"))
    assert "postgresql://airsled:***@" in (out / "TUNING.md").read_text()
    assert MASKED_OPTION in (out / "tune.toml").read_text()
    from airsled.tune.study import commands_of

    recorded = commands_of(load(pg_url, study))
    assert_no_secret(done.stdout, done.stderr, *(c["command"] for c in recorded))
    assert_no_secret(paths=(out, board))
    # a worker with other settings is refused in one line, without the password
    done = subprocess.run(
        [sys.executable, "-c", "from airsled.cli import main; main()", "tune", *COMMON,
         "--objective", "auc", "--storage", url, "--study", study, "--trials", "1",
         "--no-report"],
        capture_output=True, text=True, timeout=600,
    )  # fmt: skip
    assert done.returncode == 2 and "was created with objective" in done.stderr
    assert_no_secret(done.stdout, done.stderr)


def test_ctrl_c_names_the_command_to_continue_without_its_password(pg_url, tmp_path):
    study = f"sigint-{uuid.uuid4().hex[:8]}"
    slow = ["--algo", "ppo", "--variant", "er", "--seeds", "0-5", "--episodes", "61"]
    out = tmp_path / "tune"
    proc = subprocess.Popen(
        [sys.executable, "-c", "from airsled.cli import main; main()", "tune", *slow,
         "--pruner", "none", "--storage", with_password(pg_url), "--study", study, "--trials",
         "50", "--jobs", "1", "--out", str(out)],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )  # fmt: skip
    try:
        wait_running(pg_url, study, proc)
        os.kill(proc.pid, signal.SIGINT)
        stdout, stderr = proc.communicate(timeout=300)
    finally:
        proc.kill()
        proc.wait()
    assert proc.returncode == 130, stderr
    last = stderr.strip().splitlines()[-1]
    assert last.startswith("airsled: stopped by Ctrl-C") and "Continue with: airsled tune" in last
    assert MASKED_OPTION in last
    assert_no_secret(stdout, stderr, paths=(out,))


# ----------------------------------------------------------------------------- .ci/run
REPO = Path(__file__).resolve().parents[1]


def _pg_bin() -> Path | None:
    found = sorted(Path("/usr/lib/postgresql").glob("*/bin/pg_ctl"))
    if found:
        return found[-1].parent
    which = shutil.which("pg_ctl")
    return Path(which).parent if which else None


@pytest.fixture
def ci_env(tmp_path):
    """What ``.ci/run`` needs to run here in seconds: a PostgreSQL of its own (a free port, a
    new data folder), ``apt-get`` that does nothing, and a ``make`` that records whether the
    server answered, then fails as a failing test run would."""
    if _pg_bin() is None:
        if REQUIRED:
            pytest.fail("under CI the .ci/run test must run: no PostgreSQL server binaries")
        pytest.skip("no PostgreSQL server binaries (Debian's postgresql)")
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    data = Path(f"/tmp/airsled-pg-test-{uuid.uuid4().hex[:8]}")  # the postgres user must reach it
    shims = tmp_path / "shims"
    shims.mkdir()
    seen = tmp_path / "make-saw"
    (shims / "apt-get").write_text("#!/bin/sh\nexit 0\n")
    (shims / "make").write_text(
        "#!/bin/sh\n"
        f'"{sys.executable}" -c "import os, psycopg2; '
        "psycopg2.connect(os.environ['AIRSLED_TEST_PG_URL'], connect_timeout=5).close()\" "
        f'&& echo up > "{seen}"\nexit 1\n'
    )
    for shim in shims.iterdir():
        shim.chmod(0o755)
    env = {k: v for k, v in os.environ.items() if not k.startswith("AIRSLED_TEST_PG")}
    env.update(
        PATH=f"{shims}:{_pg_bin()}:{env['PATH']}",
        AIRSLED_PG_PORT=str(port),
        AIRSLED_PG_DIR=str(data),
    )
    try:
        yield env, seen, port
    finally:
        subprocess.run(
            ["bash", str(REPO / ".ci/postgres.sh"), "stop"], env=env, capture_output=True
        )
        shutil.rmtree(data, ignore_errors=True)
        Path(f"{data}.initdb.log").unlink(missing_ok=True)


def _answers(port: int) -> bool:
    import psycopg2

    try:
        psycopg2.connect(
            f"postgresql://airsled@127.0.0.1:{port}/postgres", connect_timeout=5
        ).close()
    except psycopg2.OperationalError:
        return False
    return True


def test_ci_run_stops_the_server_it_started_when_the_tests_fail(ci_env):
    env, seen, port = ci_env
    done = subprocess.run(["bash", ".ci/run"], cwd=REPO, env=env, capture_output=True, text=True)
    assert done.returncode != 0, done.stderr
    assert seen.read_text().strip() == "up"  # the tests had their server
    assert not _answers(port)  # and it is gone after the failed run


def test_ci_run_leaves_a_server_it_did_not_start(ci_env):
    env, seen, port = ci_env
    start = subprocess.run(
        ["bash", ".ci/postgres.sh", "start"], cwd=REPO, env=env, capture_output=True, text=True
    )
    assert start.returncode == 0 and "AIRSLED_TEST_PG_STARTED=1" in start.stdout, start.stderr
    done = subprocess.run(["bash", ".ci/run"], cwd=REPO, env=env, capture_output=True, text=True)
    assert done.returncode != 0 and seen.read_text().strip() == "up"
    assert _answers(port)  # someone else's server: still running (the fixture stops it)
