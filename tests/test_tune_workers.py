"""airsled tune's worker processes (``--parallel processes``, the default with ``--storage``) on
the embedded journal: they share one study and its trial numbers, Ctrl-C stops every one of them,
and a worker that dies stops the run in one line. (On PostgreSQL: tests/test_tune_postgres.py.)
"""

from __future__ import annotations

import contextlib
import os
import signal
import subprocess
import time
from pathlib import Path

import pytest

optuna = pytest.importorskip("optuna", reason="the tune extra is not installed")

from airsled.tune.workers import n_workers, resolve  # noqa: E402
from clitools import cli_argv, run_cli  # noqa: E402
from test_tune import SMALL, load  # noqa: E402

# trials of about a second each, so that some are surely running when a test acts
SLOW = ["--algo", "ppo", "--variant", "er", "--seeds", "0-5", "--episodes", "61"]


def test_how_many_workers_and_where():
    assert n_workers(10, 2) == 2
    assert n_workers(1, 4) == 1  # never a worker with nothing to do
    assert n_workers(None, 3) == 3  # a timeout stops them
    assert resolve("auto", "postgresql://h/db", 2) == "processes"
    assert resolve("auto", None, 2) == "threads"
    assert resolve("processes", None, 1) == "threads"  # one job runs in this process
    with pytest.raises(ValueError, match="--parallel"):
        resolve("fibres", None, 2)


def test_worker_processes_share_one_study(tmp_path, capsys):
    out = tmp_path / "tune"
    # trials of about a second, so that the worker that starts second still finds some left
    args = ["tune", *SLOW, "--pruner", "none", "--no-report", "--jobs", "2"]
    args += ["--parallel", "processes"]
    code, stdout, stderr = run_cli(capsys, *args, "--trials", "4", "--out", str(out))
    assert code == 0, stderr
    trials = load(out).trials
    assert sorted(t.number for t in trials) == [0, 1, 2, 3]  # unique, none lost
    assert all(t.state.name == "COMPLETE" for t in trials)
    workers = {t.user_attrs["worker"] for t in trials}
    assert len(workers) == 2 and f":{os.getpid()}" not in " ".join(workers)
    assert sum(1 for t in trials if t.user_attrs.get("baseline")) == 1  # queued once
    # each worker process samples with its own seed (derived from the command's)
    proposed = [tuple(sorted(t.params.items())) for t in trials if not t.user_attrs.get("baseline")]
    assert len(set(proposed)) == len(proposed) == 3
    # progress counts the trials of both workers
    assert "4/4 done" in stderr and "4 trials (" in stdout
    # continuing the study adds to it
    code, _, stderr = run_cli(capsys, *args, "--trials", "3", "--out", str(out))
    assert code == 0, stderr
    assert sorted(t.number for t in load(out).trials) == list(range(7))


def test_bad_parallel_is_one_line_and_writes_nothing(tmp_path, capsys):
    out = tmp_path / "tune"
    code, _, stderr = run_cli(
        capsys, "tune", *SMALL, "--trials", "1", "--parallel", "fibres", "--out", str(out)
    )
    assert code == 2 and "--parallel" in stderr and stderr.count("\n") == 1
    assert not out.exists()


def _start(out: Path, trials: int) -> subprocess.Popen:
    """The command in a session of its own, as a terminal's foreground job is: Ctrl-C there
    sends SIGINT to every process of the group."""
    args = ["tune", *SLOW, "--pruner", "none", "--no-report", "--jobs", "2"]
    args += ["--parallel", "processes", "--trials", str(trials), "--out", str(out)]
    return subprocess.Popen(
        cli_argv(*args),
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        start_new_session=True,
    )


def _running_workers(out: Path, proc: subprocess.Popen, n: int, timeout: float = 240.0):
    """The pids of the worker processes of ``n`` RUNNING trials, once there are that many."""
    t0 = time.monotonic()
    while time.monotonic() - t0 < timeout:
        if proc.poll() is not None:
            pytest.fail(f"tune exited early: {proc.stderr.read()}")
        try:
            running = [t for t in load(out).trials if t.state.name == "RUNNING"]
        except Exception:  # the study does not exist yet
            running = []
        owners = [t.user_attrs.get("worker") for t in running]  # set just after it starts
        pids = {int(w.rpartition(":")[2]) for w in owners if w}
        if len(pids) >= n:
            return pids
        time.sleep(0.05)
    pytest.fail(f"no {n} trials running at once")


def _gone(pid: int, timeout: float = 30.0) -> bool:
    t0 = time.monotonic()
    while time.monotonic() - t0 < timeout:
        try:
            os.kill(pid, 0)
        except ProcessLookupError:
            return True
        time.sleep(0.05)
    return False


def test_ctrl_c_stops_every_worker_process(tmp_path):
    out = tmp_path / "tune"
    proc = _start(out, trials=40)
    try:
        pids = _running_workers(out, proc, 2)
        os.killpg(proc.pid, signal.SIGINT)  # what Ctrl-C in a terminal does
        _, stderr = proc.communicate(timeout=120)
    finally:
        proc.kill()
        proc.wait()
    assert proc.returncode == 130, stderr
    assert "Traceback" not in stderr and "KeyboardInterrupt" not in stderr
    assert stderr.strip().splitlines()[-1].startswith("airsled: stopped by Ctrl-C")
    assert all(_gone(pid) for pid in pids)
    trials = load(out).trials
    assert len(trials) < 40
    # every trial ended: the ones cut short as failed, none left running
    assert all(t.state.name in ("COMPLETE", "FAIL") for t in trials)


def test_a_dead_worker_process_stops_the_run_in_one_line(tmp_path):
    for attempt in range(3):  # a kill that lands between two trials leaves nothing running
        out = tmp_path / f"tune-{attempt}"
        proc = _start(out, trials=40)
        try:
            pids = _running_workers(out, proc, 2)
            victim, other = sorted(pids)
            os.kill(victim, signal.SIGKILL)
            _, stderr = proc.communicate(timeout=120)
        finally:
            proc.kill()
            proc.wait()
        assert proc.returncode == 1, stderr
        assert "Traceback" not in stderr
        last = stderr.strip().splitlines()[-1]
        assert "died (killed by signal 9)" in last and "Continue with: airsled tune" in last
        assert _gone(other)  # the other worker was stopped too
        # the victim's trial was left running; the next worker on this host fails and retries it
        left = {t.number for t in load(out).trials if t.state.name == "RUNNING"}
        if left:
            break
    assert left, "the killed worker had no running trial, three times"
    code = subprocess.run(
        cli_argv("tune", *SLOW, "--pruner", "none", "--no-report", "--jobs", "1",
                 "--trials", str(len(left)), "--out", str(out)),
        capture_output=True, text=True, timeout=600,
    ).returncode  # fmt: skip
    assert code == 0
    trials = load(out).trials
    assert all(t.state.name != "RUNNING" for t in trials)
    retried = [t for t in trials if t.system_attrs.get("failed_trial") in left]
    assert len(retried) == len(left) and all(t.state.name == "COMPLETE" for t in retried)


def test_workers_stop_when_their_parent_is_killed(tmp_path):
    out = tmp_path / "tune"
    proc = _start(out, trials=40)
    try:
        pids = _running_workers(out, proc, 2)
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait()
        assert all(_gone(pid) for pid in pids)  # no orphan runs on alone, none hangs
    finally:
        proc.kill()
        proc.wait()
        for pid in pids:
            with contextlib.suppress(ProcessLookupError):
                os.kill(pid, signal.SIGKILL)
    assert len(load(out).trials) < 40
