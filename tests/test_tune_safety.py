"""airsled tune loses nothing and mixes nothing (the embedded study file; PostgreSQL in
tests/test_tune_postgres.py):

- two commands on one study draw their own sampler seeds, record them, and never propose the
  same trials, while a seed given with ``--sampler-seed`` repeats a run exactly;
- a full disk ends the command in one line, keeps every complete record of the study file, and
  the study continues once there is space; a record torn by a writer that died is cut off on the
  next start, with one line saying so;
- a trial whose learner diverged is pruned with the reason, never complete nor chosen, and a
  held-out evaluation that diverges ends in one line;
- ``--overwrite`` replaces a finished study only once the new one is complete.
"""

from __future__ import annotations

import contextlib
import errno
import hashlib
import json
import os
import signal
import subprocess
import time
from pathlib import Path

import pytest

optuna = pytest.importorskip("optuna", reason="the tune extra is not installed")

from airsled.experiments import outdir  # noqa: E402
from clitools import cli_argv, run_cli  # noqa: E402
from test_tune import SMALL, load  # noqa: E402

# a report that is quick: no validation, two held-out seeds
QUICK_REPORT = ["--validate", "0", "--heldout-seeds", "100-101"]


def proposals(out: Path) -> list[tuple]:
    """The parameters of every trial but the baseline (the paper's settings), in order."""
    trials = sorted(load(out).trials, key=lambda t: t.number)
    return [tuple(sorted(t.params.items())) for t in trials if not t.user_attrs.get("baseline")]


def commands(out: Path) -> list[dict]:
    from airsled.tune.study import commands_of

    return commands_of(load(out))


def tree_digest(path: Path) -> dict[str, str]:
    return {
        str(p.relative_to(path)): hashlib.sha256(p.read_bytes()).hexdigest()
        for p in sorted(path.rglob("*"))
        if p.is_file()
    }


# ----------------------------------------------------------------------------- sampler seeds
def test_two_commands_on_one_study_draw_their_own_seeds_and_propose_other_trials(tmp_path, capsys):
    out = tmp_path / "tune"
    args = ["tune", *SMALL, "--jobs", "1", "--no-report", "--out", str(out)]
    code, _, stderr = run_cli(capsys, *args, "--trials", "4")
    assert code == 0, stderr
    assert "sampler seed" in stderr and "drawn for this command" in stderr
    first = proposals(out)
    code, _, stderr = run_cli(capsys, *args, "--trials", "3")
    assert code == 0, stderr
    second = proposals(out)[len(first) :]
    assert len(first) == 3 and len(second) == 3
    assert not set(first) & set(second)  # the second machine repeats none of the first's work
    # each command's seed is recorded in the study, and the last one's in tune.toml
    recorded = commands(out)
    assert len(recorded) == 2 and recorded[0]["sampler_seed"] != recorded[1]["sampler_seed"]
    assert all("airsled tune" in c["command"] for c in recorded)
    import tomllib

    marker = tomllib.loads((out / "tune.toml").read_text())
    assert marker["sampler_seed"] == recorded[1]["sampler_seed"]


def test_a_given_sampler_seed_repeats_a_run_exactly(tmp_path, capsys):
    runs = []
    for name in ("a", "b"):
        out = tmp_path / name
        code, _, stderr = run_cli(
            capsys, "tune", *SMALL, "--jobs", "1", "--no-report", "--trials", "4",
            "--sampler-seed", "1234", "--out", str(out),
        )  # fmt: skip
        assert code == 0, stderr
        assert "sampler seed 1234 (given" in stderr
        trials = sorted(load(out).trials, key=lambda t: t.number)
        runs.append((proposals(out), [(t.state.name, t.value) for t in trials]))
        assert [c["sampler_seed"] for c in commands(out)] == [1234]
    assert runs[0] == runs[1]  # the same trials, scored the same
    # the seed given again on the same study repeats the start-up trials: said in one line
    code, _, stderr = run_cli(
        capsys, "tune", *SMALL, "--jobs", "1", "--no-report", "--trials", "1",
        "--sampler-seed", "1234", "--out", str(tmp_path / "a"),
    )  # fmt: skip
    assert code == 0 and "the same as 1 earlier command(s)" in stderr


def test_the_report_names_every_commands_sampler_seed(tmp_path, capsys):
    out = tmp_path / "tune"
    base = ["tune", *SMALL, "--jobs", "1", "--out", str(out)]
    code, _, stderr = run_cli(capsys, *base, "--trials", "2", "--no-report")
    assert code == 0, stderr
    code, _, stderr = run_cli(capsys, *base, "--trials", "1", "--sampler-seed", "77", *QUICK_REPORT)
    assert code == 0, stderr
    seeds = [c["sampler_seed"] for c in commands(out)]
    assert len(seeds) == 2 and seeds[1] == 77
    text = (out / "TUNING.md").read_text()
    assert f"- Sampler seeds: {seeds[0]}, 77" in text
    assert "## Commands that ran trials" in text and "--sampler-seed 77" in text


# ----------------------------------------------------------------------------- a full disk
def _journal_lines_whole(path: Path) -> int:
    data = path.read_bytes()
    assert data.endswith(b"\n")
    lines = data.splitlines()
    for line in lines:
        json.loads(line)
    return len(lines)


def _complete(out: Path) -> set[int]:
    return {t.number for t in load(out).trials if t.state.name == "COMPLETE"}


@pytest.fixture
def small_disk(tmp_path):
    """A 64 KiB tmpfs: a real file system that fills up after a few dozen trials."""
    mount = tmp_path / "disk"
    mount.mkdir()
    done = subprocess.run(
        ["mount", "-t", "tmpfs", "-o", "size=64k,mode=0777", "airsled-test", str(mount)],
        capture_output=True,
        text=True,
    )
    if done.returncode != 0:
        pytest.skip(f"cannot mount a small tmpfs here (root only): {done.stderr.strip()}")
    try:
        yield mount
    finally:
        subprocess.run(["umount", "-l", str(mount)], capture_output=True)


def test_a_full_disk_ends_tune_in_one_line_and_the_study_continues(small_disk):
    out = small_disk / "tune"
    args = ["tune", *SMALL, "--jobs", "1", "--no-report", "--out", str(out)]
    # many more trials than fit: the disk fills up in the middle of one
    done = subprocess.run(
        cli_argv(*args, "--trials", "100000"), capture_output=True, text=True, timeout=900
    )
    assert done.returncode == 2, done.stderr
    assert "Traceback" not in done.stderr and "Should not reach" not in done.stderr
    last = done.stderr.strip().splitlines()[-1]
    assert last.startswith(f"airsled: cannot write {out / 'study.journal'}: No space left")
    assert "the study keeps its finished trials" in last and "Continue with: airsled tune" in last
    # every record in the file is whole, and the trials that completed are there
    _journal_lines_whole(out / "study.journal")
    complete = _complete(out)
    assert len(complete) >= 3
    # space again: the same command continues the study, and nothing needs repairing
    subprocess.run(["mount", "-o", "remount,size=16m", str(small_disk)], check=True)
    done = subprocess.run(cli_argv(*args, "--trials", "2"), capture_output=True, text=True)
    assert done.returncode == 0, done.stderr
    assert "torn" not in done.stderr
    trials = load(out).trials
    assert complete <= _complete(out) and len(_complete(out)) >= len(complete) + 1
    assert all(t.state.name != "RUNNING" for t in trials)  # the interrupted one failed, retried


def test_a_journal_write_that_fails_is_cut_off_and_the_study_continues(
    tmp_path, capsys, monkeypatch
):
    """The same without root: the journal's fsync fails with ENOSPC after part of a record has
    reached the file, as on a full disk."""
    out = tmp_path / "tune"
    args = ["tune", *SMALL, "--jobs", "1", "--no-report", "--out", str(out)]
    code, _, stderr = run_cli(capsys, *args, "--trials", "2")
    assert code == 0, stderr
    before = _complete(out)
    real_fsync = os.fsync
    writes = {"n": 0}

    def fsync(fd: int) -> None:
        if os.readlink(f"/proc/self/fd/{fd}").endswith("study.journal"):
            writes["n"] += 1
            if writes["n"] > 5:  # a few records in: the disk is full
                os.write(fd, b'{"op_code":6,"worker_id":"half a rec')
                raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
        real_fsync(fd)

    monkeypatch.setattr(os, "fsync", fsync)
    code, _, stderr = run_cli(capsys, *args, "--trials", "20")
    monkeypatch.setattr(os, "fsync", real_fsync)
    assert code == 2, stderr
    assert "Traceback" not in stderr and stderr.strip().splitlines()[-1].startswith(
        f"airsled: cannot write {out / 'study.journal'}: No space left on device"
    )
    _journal_lines_whole(out / "study.journal")
    assert before <= _complete(out)
    code, _, stderr = run_cli(capsys, *args, "--trials", "2")
    assert code == 0, stderr
    assert len(_complete(out)) >= len(before) + 2


def test_a_torn_last_record_is_cut_off_on_the_next_start_in_one_line(tmp_path, capsys):
    out = tmp_path / "tune"
    args = ["tune", *SMALL, "--jobs", "1", "--no-report", "--out", str(out)]
    code, _, stderr = run_cli(capsys, *args, "--trials", "2")
    assert code == 0, stderr
    journal = out / "study.journal"
    whole = journal.read_bytes()
    last = whole.splitlines(keepends=True)[-1]
    with journal.open("ab") as fh:  # a writer killed halfway through its record
        fh.write(last[: len(last) // 2])
    code, _, stderr = run_cli(capsys, *args, "--trials", "1")
    assert code == 0, stderr
    notes = [line for line in stderr.splitlines() if "torn record" in line]
    assert len(notes) == 1 and notes[0].startswith(f"airsled: {journal}: cut off 1 torn")
    assert (out / "study.journal.torn").read_bytes() == last[: len(last) // 2] + b"\n"
    assert journal.read_bytes().startswith(whole)
    assert len(_complete(out)) == 3


def test_a_journal_torn_by_the_old_full_disk_is_repaired(tmp_path, capsys):
    """Before airsled cut off a failed write, the next record was appended to the torn one's line,
    and Optuna could no longer read the file (JSONDecodeError)."""
    from optuna.storages import JournalStorage
    from optuna.storages.journal import JournalFileBackend

    out = tmp_path / "tune"
    args = ["tune", *SMALL, "--jobs", "1", "--no-report", "--out", str(out)]
    code, _, stderr = run_cli(capsys, *args, "--trials", "2")
    assert code == 0, stderr
    journal = out / "study.journal"
    with journal.open("ab") as fh:
        fh.write(b'{"op_code":6,"worker_id":"abc","trial_id":1,"user_att')
    plain = optuna.load_study(
        study_name="airsled", storage=JournalStorage(JournalFileBackend(str(journal)))
    )
    plain.set_user_attr("after", 1)  # Optuna's own backend appends to the torn line...
    with pytest.raises(json.JSONDecodeError):  # ... and then cannot read its file
        plain.set_user_attr("later", 2)
    code, _, stderr = run_cli(capsys, *args, "--trials", "1")
    assert code == 0, stderr
    assert "cut off 1 torn record(s)" in stderr and "Traceback" not in stderr
    study = load(out)
    assert study.user_attrs["after"] == 1 and study.user_attrs["later"] == 2
    assert len(_complete(out)) == 3


def test_a_journal_line_beyond_repair_is_one_line(tmp_path, capsys):
    out = tmp_path / "tune"
    args = ["tune", *SMALL, "--jobs", "1", "--no-report", "--out", str(out)]
    code, _, stderr = run_cli(capsys, *args, "--trials", "1")
    assert code == 0, stderr
    journal = out / "study.journal"
    lines = journal.read_bytes().splitlines(keepends=True)
    journal.write_bytes(b"".join([lines[0], b"not a record\n", *lines[1:]]))
    code, _, stderr = run_cli(capsys, *args, "--trials", "1")
    assert code == 2 and stderr.count("\n") == 1, stderr
    assert "line 2 is not a study record" in stderr


# ----------------------------------------------------------------------------- divergence
def test_diverged_trials_are_pruned_never_complete_and_nothing_is_reported(tmp_path, capsys):
    space = tmp_path / "space.toml"
    space.write_text("[alpha]\nlow = 500\nhigh = 1000\n")  # the largest alphas: weights overflow
    out = tmp_path / "tune"
    code, stdout, stderr = run_cli(
        capsys, "tune", *SMALL, "--space", str(space), "--trials", "4", "--jobs", "1",
        "--sampler-seed", "1", *QUICK_REPORT, "--out", str(out),
    )  # fmt: skip
    assert code == 2 and "Traceback" not in stderr
    assert stderr.count("pruned (diverged at episode") == 4
    last = stderr.strip().splitlines()[-1]
    assert "no complete trial" in last and "4 of its 4 trials diverged" in last
    trials = load(out).trials
    assert all(
        t.state.name == "PRUNED" and "not finite" in t.user_attrs["diverged"] for t in trials
    )
    assert not (out / "best.toml").exists() and not (out / "TUNING.md").exists()


def test_a_diverged_trial_is_never_chosen(tmp_path, capsys):
    space = tmp_path / "space.toml"
    space.write_text("[alpha]\nlow = 0.01\nhigh = 1000\nlog = true\n")  # the paper's 0.01 first
    out = tmp_path / "tune"
    code, stdout, stderr = run_cli(
        capsys, "tune", *SMALL, "--space", str(space), "--trials", "4", "--jobs", "1",
        "--sampler-seed", "3", *QUICK_REPORT, "--out", str(out),
    )  # fmt: skip
    assert code == 0, stderr
    trials = load(out).trials
    diverged = [t for t in trials if t.user_attrs.get("diverged")]
    assert diverged and all(t.state.name == "PRUNED" for t in diverged)
    assert all(t.params["alpha"] < 1e3 for t in trials if t.state.name == "COMPLETE")
    from airsled.config import load_config

    assert load_config(out / "best.toml").agent.alpha < 1e3


def test_a_held_out_evaluation_that_diverges_is_one_line(tmp_path, capsys):
    # α = 5 learns on search seeds 0-1 but blows up on held-out seed 101 (episode 4)
    space = tmp_path / "space.toml"
    space.write_text("[alpha]\nlow = 4\nhigh = 6\n")
    out = tmp_path / "tune"
    code, stdout, stderr = run_cli(
        capsys, "tune", *SMALL, "--alpha", "5", "--space", str(space), "--trials", "1",
        *QUICK_REPORT, "--out", str(out),
    )  # fmt: skip
    assert code == 2, stderr
    assert "Traceback" not in stderr
    last = stderr.strip().splitlines()[-1]
    assert "diverged in the held-out evaluation" in last and "seed101" in last
    assert "TUNING.md is not written" in last
    assert load(out).trials[0].state.name == "COMPLETE"  # it learned on the search seeds
    assert not (out / "TUNING.md").exists() and not (out / "best.toml").exists()


# ----------------------------------------------------------------------------- --overwrite
def _finished_study(tmp_path: Path, capsys) -> tuple[Path, dict[str, str]]:
    out = tmp_path / "tune"
    code, _, stderr = run_cli(
        capsys, "tune", *SMALL, "--trials", "2", "--jobs", "1", *QUICK_REPORT, "--out", str(out)
    )
    assert code == 0, stderr
    assert (out / "TUNING.md").exists() and (out / "heldout" / "tuned").is_dir()
    return out, tree_digest(out)


def test_overwrite_that_fails_keeps_the_old_study(tmp_path, capsys):
    out, before = _finished_study(tmp_path, capsys)
    space = tmp_path / "space.toml"
    space.write_text("[alpha]\nlow = 0.5\nhigh = 1e308\n")  # the new study: nothing completes
    code, _, stderr = run_cli(
        capsys, "tune", *SMALL, "--space", str(space), "--trials", "2", "--jobs", "1",
        *QUICK_REPORT, "--overwrite", "--out", str(out),
    )  # fmt: skip
    assert code == 2 and "Traceback" not in stderr
    assert tree_digest(out) == before  # TUNING.md, held-out runs and study file as they were
    assert [p.name for p in tmp_path.iterdir() if p.name.startswith(".")] == []  # no staging


def _complete_or_none(out: Path) -> set[int]:
    try:
        return _complete(out)
    except KeyError:  # the study does not exist yet
        return set()


def test_overwrite_that_is_killed_keeps_the_old_study(tmp_path, capsys):
    out, before = _finished_study(tmp_path, capsys)
    slow = ["--algo", "ppo", "--variant", "er", "--seeds", "0-5", "--episodes", "61"]
    proc = subprocess.Popen(
        cli_argv("tune", *slow, "--trials", "50", "--jobs", "1", "--pruner", "none",
                 "--overwrite", "--out", str(out)),
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )  # fmt: skip
    try:
        staged = None
        t0 = time.monotonic()
        while staged is None or not (staged / "study.journal").exists():
            assert proc.poll() is None, proc.stderr.read()
            assert time.monotonic() - t0 < 300, "the new study never started"
            staged = outdir.staging_path(out) if outdir.staging_path(out).is_dir() else None
            time.sleep(0.05)
        while not _complete_or_none(staged):
            assert proc.poll() is None, proc.stderr.read()
            time.sleep(0.05)
        os.kill(proc.pid, signal.SIGKILL)  # the new study has trials, and is not complete
    finally:
        proc.kill()
        proc.wait()
    assert tree_digest(out) == before
    # the next command on it tidies the staging folder of the killed one
    code, _, stderr = run_cli(
        capsys, "tune", *SMALL, "--trials", "0", *QUICK_REPORT, "--out", str(out)
    )
    assert code == 0, stderr
    assert [p.name for p in tmp_path.iterdir() if p.name.startswith(".")] == []


def test_overwrite_replaces_the_study_once_the_new_one_is_complete(tmp_path, capsys):
    out, before = _finished_study(tmp_path, capsys)
    old_trials = len(load(out).trials)
    code, stdout, stderr = run_cli(
        capsys, "tune", *SMALL, "--trials", "1", "--jobs", "1", *QUICK_REPORT, "--overwrite",
        "--out", str(out),
    )  # fmt: skip
    assert code == 0, stderr
    assert f"wrote {out / 'TUNING.md'}" in stdout
    assert old_trials == 2 and len(load(out).trials) == 1  # a new study, the old one gone
    text = (out / "TUNING.md").read_text()
    assert "embedded study file " + str(out / "study.journal") in text  # never the staging's
    assert outdir.staging_path(out).name not in text + (out / "tune.toml").read_text()
    assert [p.name for p in tmp_path.iterdir() if p.name.startswith(".")] == []
    with contextlib.suppress(KeyError):
        assert tree_digest(out)["TUNING.md"] != before["TUNING.md"]


# ----------------------------------------------------------------------------- secrets
@pytest.mark.parametrize(
    ("url", "secret"),
    [
        ("postgresql://tuner:s3cret@db.example:5432/airsled", "s3cret"),
        ("postgresql://tuner:p%40ss%3Aw0rd@db/airsled", "p@ss:w0rd"),  # written percent-encoded
        ("postgresql://tuner@db/airsled?password=qu3ry-pw&sslmode=require", "qu3ry-pw"),
        ("postgresql://tuner:it's-m3@db/airsled", "it's-m3"),  # a quote the shell must quote
    ],
)
def test_a_storage_password_is_masked_in_any_text(url, secret):
    from urllib.parse import quote

    from airsled.tune.storage import masked_url, redact

    shown = masked_url(url)
    assert secret not in shown and "***" in shown and "tuner" in shown
    text = f"lost {url} (as typed), {quote(secret)} and {secret}"
    assert secret not in redact(text, url) and quote(secret) not in redact(text, url)
    assert redact("nothing secret here", url) == "nothing secret here"
    assert redact("postgresql://tuner@db/airsled", None) == "postgresql://tuner@db/airsled"


def test_a_short_password_is_masked_where_a_url_holds_it_and_leaves_the_rest():
    from airsled.tune.storage import redact

    url = "postgresql://tuner:1@db/airsled?password=1"
    text = f"trial 1 of 10: {url}, or postgresql://tuner@db/airsled?password=1&sslmode=require"
    assert redact(text, url) == (
        "trial 1 of 10: postgresql://tuner:***@db/airsled?password=***, or "
        "postgresql://tuner@db/airsled?password=***&sslmode=require"
    )


def test_a_password_with_a_quote_never_reaches_the_line(tmp_path, capsys):
    out = tmp_path / "tune"
    url = "postgresql://tuner:it's-m3@127.0.0.1:1/airsled"
    code, _, stderr = run_cli(
        capsys, "tune", *SMALL, "--trials", "1", "--storage", url, "--out", str(out)
    )
    assert code == 2 and stderr.count("\n") == 1, stderr
    assert "m3" not in stderr and "postgresql://tuner:***@127.0.0.1:1/airsled" in stderr
