"""Run directories are owned and locked (README, "Output folders"): nothing lost, nothing mixed.

Each test is a case a hostile user tried: a command replaces only a folder it wrote, and only
once its new result is complete; a folder being written is locked, and a second writer is told
who holds it; ``--resume`` continues only the run its directory, rig and checkpoints belong to;
a full disk loses nothing that was complete; results are never written through a symlink; and
an output of ``calibrate`` is never one of its inputs.

No test here waits on a clock: a lock is held by the test itself, a kill waits for the file it
must land after, and a full disk is a write that fails on cue.
"""

from __future__ import annotations

import errno
import os
import shutil
import signal
import subprocess
import time
from pathlib import Path

import pyarrow.parquet as pq
import pytest

from airsled.experiments import outdir
from clitools import cli_argv, run_cli

SMALL = ["--seeds", "0-2", "--episodes", "5", "--jobs", "1"]


def _tree(path: Path) -> dict[str, bytes]:
    """Every file under ``path`` with its bytes: equal trees mean nothing changed."""
    return {
        str(p.relative_to(path)): p.read_bytes() for p in sorted(path.rglob("*")) if p.is_file()
    }


@pytest.fixture
def run(tmp_path, capsys) -> Path:
    out = tmp_path / "run"
    code, _, err = run_cli(capsys, "train", *SMALL, "--out", str(out))
    assert code == 0, err
    return out


def _wait_for(predicate, proc: subprocess.Popen, what: str, limit: float = 600.0) -> None:
    """Poll until ``predicate()``; the limit only catches a hang, it never decides a result."""
    t0 = time.monotonic()
    while not predicate():
        if proc.poll() is not None:
            pytest.fail(f"the command ended before {what}: {proc.stderr.read()}")
        if time.monotonic() - t0 > limit:
            proc.kill()
            pytest.fail(f"no {what} after {limit:.0f} s")
        time.sleep(0.05)


# --------------------------------------------------------------------------------------
# Owned: a command replaces only a folder it wrote
# --------------------------------------------------------------------------------------
def test_overwrite_refuses_a_folder_with_an_unrelated_config_toml_and_lists_it(tmp_path, capsys):
    folder = tmp_path / "mine"
    folder.mkdir()
    (folder / "notes.txt").write_text("keep me")
    (folder / "config.toml").write_text("[tool]\nname = 'not airsled'\n")
    before = _tree(folder)
    code, _, err = run_cli(capsys, "train", *SMALL, "--out", str(folder), "--overwrite")
    assert code == 2 and len(err.strip().splitlines()) == 1
    assert "not written by airsled train" in err and "notes.txt" in err
    assert _tree(folder) == before


def test_overwrite_of_a_checkout_never_touches_git(tmp_path, capsys, monkeypatch):
    """``--out "$PWD" --overwrite`` in a git checkout once deleted .git and main.py."""
    checkout = tmp_path / "project"
    (checkout / ".git").mkdir(parents=True)
    (checkout / ".git" / "HEAD").write_text("ref: refs/heads/main\n")
    (checkout / "main.py").write_text("print('hi')\n")
    before = _tree(checkout)
    monkeypatch.chdir(checkout)
    code, _, err = run_cli(capsys, "train", *SMALL, "--out", str(checkout), "--overwrite")
    assert code == 2 and ".git/HEAD" in err and "main.py" in err
    assert _tree(checkout) == before


def test_overwrite_refuses_a_run_directory_holding_a_users_file(run, capsys):
    (run / "notes.txt").write_text("mine")
    before = _tree(run)
    code, _, err = run_cli(capsys, "train", *SMALL, "--out", str(run), "--overwrite")
    assert code == 2 and "did not write (notes.txt)" in err
    assert _tree(run) == before


def test_the_marker_names_the_command_and_the_files_it_wrote(run):
    owner = outdir.read_owner(run)
    assert owner["command"] == "airsled train" and owner["rig"] == "sim"
    assert "config.toml" in owner["files"] and "checkpoints/a2c-base-seed2.ckpt" in owner["files"]
    assert set(owner["files"]) == set(outdir.folder_files(run))


def test_a_folder_of_one_command_is_not_replaced_by_another(run, capsys):
    before = _tree(run)
    code, _, err = run_cli(capsys, "reproduce", "--quick", "--out", str(run), "--overwrite")
    assert code == 2 and "was written by airsled train, not by airsled reproduce" in err
    assert _tree(run) == before


# --------------------------------------------------------------------------------------
# --overwrite replaces only with a complete result
# --------------------------------------------------------------------------------------
def test_a_killed_overwrite_leaves_the_previous_run_as_it_was(run, tmp_path, capsys):
    before = _tree(run)
    staging = outdir.staging_path(run)
    proc = subprocess.Popen(
        cli_argv("train", "--seeds", "0-5", "--episodes", "101", "--jobs", "1",
                 "--checkpoint-every", "1", "--out", str(run), "--overwrite"),
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )  # fmt: skip
    try:
        _wait_for(lambda: any((staging / "checkpoints").glob("*.ckpt")), proc, "a checkpoint")
        os.kill(proc.pid, signal.SIGKILL)
    finally:
        proc.kill()
        proc.wait()
    assert _tree(run) == before
    # the next --overwrite clears the leftover staging folder and replaces the run
    code, _, err = run_cli(capsys, "train", "--seeds", "0", "--episodes", "5", "--out", str(run),
                           "--overwrite")  # fmt: skip
    assert code == 0, err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run"]
    assert set(pq.read_table(run / "episodes.parquet").column("seed").to_pylist()) == {0}


def test_any_next_command_on_the_folder_tidies_what_a_killed_one_left(run, tmp_path, capsys):
    """What a killed --overwrite leaves beside DIR (its staging folder, its lock file) goes with
    the next command on DIR, whatever it is."""
    outdir.staging_path(run).mkdir()
    (outdir.staging_path(run) / "episodes.parquet").write_bytes(b"half")
    outdir.lock_path(run).write_text("999999999 airsled train\n")
    code, _, err = run_cli(capsys, "report", str(run))
    assert code == 0, err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run"]


def test_a_swap_killed_between_its_renames_gets_the_old_folder_back(run, tmp_path):
    before = _tree(run)
    run.rename(tmp_path / ".run.old")  # DIR set aside, the new one not yet in its place
    outdir.staging_path(run).mkdir()
    outdir.recover(run)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run"]
    assert _tree(run) == before


def test_recover_leaves_a_live_writers_staging_folder_alone(run, tmp_path):
    outdir.staging_path(run).mkdir()
    with outdir.lock_file(run, "airsled train"):
        outdir.recover(run)
    assert outdir.staging_path(run).is_dir()


def test_a_stopped_overwrite_keeps_the_previous_run_and_says_so(run, capsys, monkeypatch):
    from airsled.experiments import runner

    real = runner.check_finite

    def interrupt_at_episode_2(r, rec):
        if rec.episode == 2:
            os.kill(os.getpid(), signal.SIGINT)
        return real(r, rec)

    monkeypatch.setattr(runner, "check_finite", interrupt_at_episode_2)
    before = _tree(run)
    code, _, err = run_cli(capsys, "train", *SMALL, "--out", str(run), "--overwrite")
    assert code == 3 and f"previous run in {run} is as it was" in err
    assert _tree(run) == before and not outdir.staging_path(run).exists()


def test_a_failed_tune_overwrite_leaves_the_previous_study(tmp_path, capsys, monkeypatch):
    pytest.importorskip("optuna")
    study = ["tune", "--algo", "a2c", "--seeds", "0-1", "--episodes", "9", "--no-report"]
    out = tmp_path / "tune"
    code, _, err = run_cli(capsys, *study, "--trials", "1", "--out", str(out))
    assert code == 0, err
    before = _tree(out)
    from airsled.tune import study as st

    def broken(*args, **kwargs):
        raise RuntimeError("a bug in the middle of the study")

    monkeypatch.setattr(st, "optimize", broken)
    with pytest.raises(RuntimeError, match="a bug"):
        run_cli(capsys, *study, "--trials", "2", "--out", str(out), "--overwrite")
    assert _tree(out) == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["tune"]


def test_a_killed_tune_overwrite_leaves_the_previous_study(tmp_path, capsys):
    pytest.importorskip("optuna")
    study = ["tune", "--algo", "a2c", "--seeds", "0-1", "--episodes", "9", "--no-report",
             "--jobs", "1"]  # fmt: skip
    out = tmp_path / "tune"
    code, _, err = run_cli(capsys, *study, "--trials", "1", "--out", str(out))
    assert code == 0, err
    before = _tree(out)
    journal = outdir.staging_path(out) / "study.journal"
    proc = subprocess.Popen(
        cli_argv(*study, "--trials", "500", "--out", str(out), "--overwrite"),
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )  # fmt: skip
    try:
        _wait_for(journal.exists, proc, "the new study file")
        os.kill(proc.pid, signal.SIGKILL)
    finally:
        proc.kill()
        proc.wait()
    assert _tree(out) == before


# --------------------------------------------------------------------------------------
# Locked while written
# --------------------------------------------------------------------------------------
@pytest.mark.parametrize(
    "args",
    [
        ["train", *SMALL, "--out", "{run}", "--overwrite"],
        ["train", "--resume", "{run}"],
        ["report", "{run}"],
        ["control-test", "{run}"],
        ["reproduce", "--quick", "--out", "{new}"],
        ["readings", "--quick", "--only", "agent.ppo_epochs", "--out", "{new}"],
        ["rig-fit", "--quick", "--no-sensitivity", "--out", "{new}"],
    ],
    ids=["train", "resume", "report", "control-test", "reproduce", "readings", "rig-fit"],
)
def test_a_second_writer_is_told_who_holds_the_folder(run, tmp_path, capsys, args):
    new = tmp_path / "new"
    target = new if "{new}" in args else run
    before = _tree(run)
    with outdir.lock_file(target, "airsled train"):
        argv = [a.replace("{run}", str(run)).replace("{new}", str(new)) for a in args]
        code, _, err = run_cli(capsys, *argv)
    assert code == 3 and len(err.strip().splitlines()) == 1, err
    assert f"is being written by PID {os.getpid()} (airsled train)" in err
    assert _tree(run) == before and not new.exists()


def test_two_trains_on_one_new_out_cannot_mix(tmp_path, capsys):
    out = tmp_path / "run"
    with outdir.lock_file(out, "airsled train"):
        code, _, err = run_cli(capsys, "train", *SMALL, "--out", str(out))
    assert code == 3 and f"PID {os.getpid()}" in err and not out.exists()


def test_tune_and_calibrate_take_the_same_lock(tmp_path, capsys):
    pytest.importorskip("optuna")
    out = tmp_path / "tune"
    with outdir.lock_file(out, "airsled tune"):
        code, _, err = run_cli(capsys, "tune", "--algo", "a2c", "--seeds", "0", "--episodes",
                               "5", "--trials", "1", "--no-report", "--out", str(out))  # fmt: skip
    assert code == 3 and f"PID {os.getpid()} (airsled tune)" in err
    from airsled.calibration.data import EXAMPLE_FORCES, example_path

    profile = tmp_path / "p.toml"
    with outdir.lock_file(profile, "airsled calibrate thrust"):
        code, _, err = run_cli(capsys, "calibrate", "thrust", str(example_path(EXAMPLE_FORCES)),
                               "--out", str(profile))  # fmt: skip
    assert code == 3 and f"PID {os.getpid()}" in err and not profile.exists()


def test_a_dead_writers_lock_file_blocks_nobody(run, capsys):
    """The kernel drops a killed writer's lock: its file (with its PID) is no obstacle."""
    outdir.lock_path(run).write_text("999999999 airsled train\n")
    code, _, err = run_cli(capsys, "report", str(run))
    assert code == 0, err


def test_the_lock_leaves_nothing_beside_the_folder(run, tmp_path):
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run"]


# --------------------------------------------------------------------------------------
# --resume continues only its own run
# --------------------------------------------------------------------------------------
def test_resume_refuses_an_edited_config_toml(run, capsys):
    config = run / "config.toml"
    config.write_text(config.read_text().replace("alpha = 0.01\n", "alpha = 0.02\n"))
    before = _tree(run)
    code, _, err = run_cli(capsys, "train", "--resume", str(run))
    assert code == 2 and "config.toml was changed after the run started" in err
    assert _tree(run) == before


@pytest.mark.parametrize("edit", ["n_episodes = 5\n", 'model = "ideal"\n'])
def test_resume_refuses_any_edited_setting(run, capsys, edit):
    config = run / "config.toml"
    other = edit.replace("5", "7").replace("ideal", "realistic")
    config.write_text(config.read_text().replace(edit, other, 1))
    code, _, err = run_cli(capsys, "train", "--resume", str(run))
    assert code == 2 and "was changed after the run started" in err


def test_resume_refuses_a_checkpoint_of_another_configuration(run, tmp_path, capsys):
    other = tmp_path / "other"
    code, _, _ = run_cli(capsys, "train", *SMALL, "--alpha", "0.005", "--out", str(other))
    assert code == 0
    (run / "episodes.parquet").unlink()  # as if killed before the results were written
    shutil.copy(other / "checkpoints" / "a2c-base-seed1.ckpt", run / "checkpoints")
    code, _, err = run_cli(capsys, "train", "--resume", str(run))
    assert code == 2 and "a2c-base-seed1.ckpt: belongs to another run" in err
    assert not (run / "episodes.parquet").exists()


def test_resume_of_a_rig_run_without_the_rig_is_refused(run, capsys):
    marker = run / outdir.OWNER
    marker.write_text(marker.read_text().replace('rig = "sim"', 'rig = "serial"'))
    code, _, err = run_cli(capsys, "train", "--resume", str(run))
    assert code == 2 and "started on a physical rig" in err and "--rig serial:PORT" in err


def test_resume_of_an_earlier_airsleds_rig_run_without_the_rig_is_refused(run, capsys):
    (run / outdir.OWNER).unlink()  # an earlier airsled wrote no marker
    (run / "rig-20261201-120000.json").write_text("{}")
    code, _, err = run_cli(capsys, "train", "--resume", str(run))
    assert code == 2 and "started on a physical rig" in err


def test_resume_of_a_simulated_run_on_a_rig_is_refused(run, capsys):
    code, _, err = run_cli(capsys, "train", "--resume", str(run), "--rig", "serial:/dev/null")
    assert code == 2 and "trained in simulation" in err


def test_resume_of_an_earlier_airsleds_run_warns_and_continues(run, capsys):
    (run / outdir.OWNER).unlink()
    (run / "episodes.parquet").unlink()
    code, _, err = run_cli(capsys, "train", "--resume", str(run))
    assert code == 0 and "cannot be checked" in err


# --------------------------------------------------------------------------------------
# A full disk loses nothing that was complete
# --------------------------------------------------------------------------------------
def _disk_full_at(monkeypatch, module, name: str, fails) -> None:
    """``module.name`` (an atomic write) raises ENOSPC when ``fails(path)`` is true."""
    real = getattr(module, name)

    def write(path, payload):
        if fails(Path(path)):
            raise OSError(errno.ENOSPC, "No space left on device", str(path))
        return real(path, payload)

    monkeypatch.setattr(module, name, write)


def test_a_full_disk_mid_train_keeps_the_finished_runs_checkpoints(tmp_path, capsys, monkeypatch):
    from airsled.experiments import checkpoint

    _disk_full_at(monkeypatch, checkpoint, "atomic_write_bytes", lambda p: "seed2" in p.name)
    out = tmp_path / "run"
    code, _, err = run_cli(capsys, "train", *SMALL, "--out", str(out))
    assert code == 2 and len(err.strip().splitlines()) == 1
    assert "No space left on device" in err and "nothing was kept" not in err
    assert "10 completed episodes (2 of 3 runs, 2 of them finished)" in err
    assert f"airsled train --resume {out}" in err
    assert sorted(p.name for p in (out / "checkpoints").iterdir()) == [
        "a2c-base-seed0.ckpt",
        "a2c-base-seed1.ckpt",
    ]
    monkeypatch.undo()  # space freed: the resume finishes the run as if never stopped
    assert run_cli(capsys, "train", "--resume", str(out))[0] == 0
    whole = tmp_path / "whole"
    assert run_cli(capsys, "train", *SMALL, "--out", str(whole))[0] == 0
    assert (
        pq.read_table(out / "episodes.parquet").to_pydict()
        == pq.read_table(whole / "episodes.parquet").to_pydict()
    )


def test_a_full_disk_writing_the_results_keeps_every_checkpoint(tmp_path, capsys, monkeypatch):
    from airsled.experiments import rundir

    _disk_full_at(monkeypatch, rundir, "atomic_write_bytes", lambda p: p.suffix == ".parquet")
    out = tmp_path / "run"
    code, _, err = run_cli(capsys, "train", *SMALL, "--out", str(out))
    assert code == 2 and "(3 of 3 runs, 3 of them finished) are checkpointed" in err
    assert len(list((out / "checkpoints").glob("*.ckpt"))) == 3
    monkeypatch.undo()
    assert run_cli(capsys, "train", "--resume", str(out))[0] == 0
    assert (out / "episodes.parquet").exists()


def test_a_full_disk_before_any_episode_keeps_nothing_and_says_so(tmp_path, capsys, monkeypatch):
    from airsled.experiments import checkpoint

    _disk_full_at(monkeypatch, checkpoint, "atomic_write_bytes", lambda p: True)
    out = tmp_path / "run"
    code, _, err = run_cli(capsys, "train", *SMALL, "--out", str(out))
    assert code == 2 and "nothing was kept" in err and not out.exists()


def test_a_full_disk_during_an_overwrite_keeps_the_previous_run(run, capsys, monkeypatch):
    from airsled.experiments import checkpoint

    before = _tree(run)
    _disk_full_at(monkeypatch, checkpoint, "atomic_write_bytes", lambda p: "seed1" in p.name)
    code, _, err = run_cli(capsys, "train", *SMALL, "--out", str(run), "--overwrite")
    assert code == 2 and f"the previous run in {run} is as it was" in err
    assert _tree(run) == before


# --------------------------------------------------------------------------------------
# Never written through a symlink
# --------------------------------------------------------------------------------------
@pytest.mark.parametrize(
    ("command", "figure"),
    [("report", "learning_curves.png"), ("control-test", "control_test.png")],
)
def test_a_figure_symlink_is_replaced_never_written_through(run, tmp_path, capsys, command, figure):
    elsewhere = tmp_path / "elsewhere.png"
    elsewhere.write_bytes(b"not yours to write")
    link = run / "figures" / figure
    link.unlink(missing_ok=True)
    link.symlink_to(elsewhere)
    code, _, err = run_cli(capsys, command, str(run))
    assert code == 0, err
    assert elsewhere.read_bytes() == b"not yours to write"
    assert not link.is_symlink() and link.read_bytes().startswith(b"\x89PNG")


def test_a_symlinked_figures_folder_is_refused_in_one_line(run, tmp_path, capsys):
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    shutil.rmtree(run / "figures")
    (run / "figures").symlink_to(elsewhere)
    code, _, err = run_cli(capsys, "report", str(run))
    assert code == 2 and "is a symbolic link" in err and len(err.strip().splitlines()) == 1
    assert list(elsewhere.iterdir()) == []


# --------------------------------------------------------------------------------------
# calibrate: an output is never one of its inputs
# --------------------------------------------------------------------------------------
@pytest.fixture
def measurements(tmp_path) -> tuple[Path, Path]:
    from airsled.calibration.data import EXAMPLE_FORCES, EXAMPLE_SENSOR, example_path

    forces, sensor = tmp_path / "f.csv", tmp_path / "s.csv"
    shutil.copy(example_path(EXAMPLE_FORCES), forces)
    shutil.copy(example_path(EXAMPLE_SENSOR), sensor)
    return forces, sensor


@pytest.mark.parametrize(
    "args",
    [
        ["thrust", "{f}", "--out", "{f}", "--overwrite"],
        ["thrust", "{f}", "--out", "{d}/p.toml", "--figure", "{f}", "--overwrite"],
        ["sensor", "{s}", "--out", "{d}/p.toml", "--header", "{s}", "--overwrite"],
        ["sensor", "{s}", "--out", "{s}", "--overwrite"],
        ["sensor", "{s}", "--out", "{d}/p.toml", "--header", "{d}/p.toml"],
    ],
    ids=["thrust out=input", "figure=input", "header=input", "sensor out=input", "out=header"],
)
def test_calibrate_never_writes_over_its_input(measurements, tmp_path, capsys, args):
    forces, sensor = measurements
    before = _tree(tmp_path)
    subs = {"{f}": str(forces), "{s}": str(sensor), "{d}": str(tmp_path)}
    argv = []
    for a in args:
        for k, v in subs.items():
            a = a.replace(k, v)
        argv.append(a)
    code, stdout, err = run_cli(capsys, "calibrate", *argv)
    assert code == 2 and len(err.strip().splitlines()) == 1, err
    assert "wrote" not in stdout
    assert _tree(tmp_path) == before


def test_calibrate_still_updates_a_profile_in_place_with_base_profile(measurements, capsys):
    forces, sensor = measurements
    profile = forces.parent / "p.toml"
    assert run_cli(capsys, "calibrate", "thrust", str(forces), "--out", str(profile))[0] == 0
    code, _, err = run_cli(capsys, "calibrate", "sensor", str(sensor), "--out", str(profile),
                           "--base-profile", str(profile))  # fmt: skip
    assert code == 0, err
