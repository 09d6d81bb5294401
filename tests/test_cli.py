"""The command line as a user runs it: the README's train/report/control-test, and every kind
of bad input gives one clear line, exit code 2, no traceback and nothing written."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import pyarrow.parquet as pq
import pytest

from airsled.cli import main
from clitools import run_cli


def test_train_report_control_test_end_to_end(tmp_path, capsys):
    out = tmp_path / "run"
    code, stdout, _ = run_cli(
        capsys,
        "train",
        "--algo",
        "a2c",
        "--variant",
        "all",
        "--seeds",
        "0-2",
        "--episodes",
        "9",
        "--out",
        str(out),
    )
    assert code == 0
    assert "Max avg. reward" in stdout
    for name in (
        "config.toml",
        "episodes.parquet",
        "metrics.json",
        "figures/learning_curves.png",
        "weights/a2c-er-seed2.npz",
    ):
        assert (out / name).exists(), name
    table = pq.read_table(out / "episodes.parquet")
    assert table.num_rows == 3 * 3 * 9
    assert set(table.column("kind").to_pylist()) == {"test", "train", "explore"}
    doc = json.loads((out / "metrics.json").read_text())
    assert set(doc["variants"]["a2c"]) == {"base", "offpac", "er"}
    assert len(doc["variants"]["a2c"]["er"]["mean"]) == 3  # test episodes 0, 4, 8
    config = (out / "config.toml").read_text()
    assert "airsled_version" in config and "n_episodes = 9" in config

    code, stdout, _ = run_cli(capsys, "report", str(out), "--paper")
    assert code == 0 and "A2C Off-PAC" in stdout and "-6.02" in stdout
    code, stdout, _ = run_cli(capsys, "control-test", str(out))
    assert code == 0 and "combined" in stdout
    assert (out / "figures" / "control_test.png").stat().st_size > 0
    ct = json.loads((out / "control_test.json").read_text())
    assert set(ct) == {"a2c/base", "a2c/offpac", "a2c/er"}


def test_rerun_from_its_config_toml_gives_the_same_episodes(tmp_path, capsys):
    a, b = tmp_path / "a", tmp_path / "b"
    assert (
        run_cli(
            capsys,
            "train",
            "--algo",
            "ppo",
            "--variant",
            "er",
            "--seeds",
            "1",
            "--episodes",
            "5",
            "--model",
            "realistic",
            "--out",
            str(a),
        )[0]
        == 0
    )
    assert run_cli(capsys, "train", "--config", str(a / "config.toml"), "--out", str(b))[0] == 0
    assert (
        pq.read_table(a / "episodes.parquet").to_pydict()
        == pq.read_table(b / "episodes.parquet").to_pydict()
    )


BAD = [
    (["--algo", "sac"], "unknown algorithm 'sac'"),
    (["--variant", "dqn"], "unknown variant 'dqn'"),
    (["--model", "perfect"], "unknown --model 'perfect'"),
    (["--selection", "greedy"], "unknown selection 'greedy'"),
    (["--episodes", "0"], "--episodes must be a positive"),
    (["--episodes", "-3"], "--episodes must be a positive"),
    (["--alpha", "0"], "--alpha must be a finite number > 0"),
    (["--alpha", "-0.1"], "--alpha must be a finite number > 0"),
    (["--alpha", "inf"], "--alpha must be a finite number > 0"),
    (["--alpha", "nan"], "--alpha must be a finite number > 0"),
    (["--rig", "serial:"], "--rig serial: needs a port"),
    (["--seeds", "0-100000"], "--yes"),
    (["--episodes", "1000000000"], "--yes"),
    (["--seeds", "0-99999999999"], "at most 1,000,000"),
    (["--seeds", "\u00b2"], "malformed seed list"),
    (["--seeds", "3-1"], "runs backwards"),
    (["--seeds", "a,b"], "malformed seed list"),
    (["--seeds", "1,1"], "seeds repeat"),
    (["--jobs", "-1"], "--jobs must be >= 0"),
    (["--rig", "usb"], "--rig must be 'sim' or 'serial:PORT'"),
]


@pytest.mark.parametrize("args,message", BAD)
def test_bad_flags_give_one_line_exit_2_and_write_nothing(tmp_path, capsys, args, message):
    out = tmp_path / "run"
    code, _, err = run_cli(capsys, "train", *args, "--out", str(out))
    assert code == 2
    assert message in err
    assert len(err.strip().splitlines()) == 1 and "Traceback" not in err
    assert not out.exists()


@pytest.mark.parametrize(
    "text,message",
    [
        ("algo = 'a2c'\nbogus = 1\n", "unknown key 'bogus'"),
        ("[agent]\nalpha = 'fast'\n", "[agent] alpha must be float"),
        ("[agent]\nlearning_rate = 0.1\n", "unknown key 'learning_rate' in [agent]"),
        ("[scheme]\nn_episodes = 10.5\n", "[scheme] n_episodes must be int"),
        ("[rig]\nmass = -1.0\n", "mass must be in (0, 100] kg"),
        ("[rig]\nmodel = 'exact'\n", "model must be one of"),
        ("episodes = 0\n", "n_episodes must be in [1, 1e9] episodes"),
        ("seeds = [1, 'x']\n", "seeds must be non-negative integers"),
        ("algo = \n", "not valid TOML"),
        ("[agent]\nalpha = 1e400\n", "alpha must be a finite number, got inf"),
        ("alpha = nan\n", "alpha must be a finite number, got nan"),
        ("[rig]\nthrust_a_max = inf\n", "thrust_a_max must be a finite number"),
        ("[scheme]\ntrain_steps = 100000000000000000\n", "train_steps must be in [1, 1000000]"),
    ],
)
def test_bad_config_files_give_one_line_exit_2(tmp_path, capsys, text, message):
    cfg = tmp_path / "c.toml"
    cfg.write_text(text)
    out = tmp_path / "run"
    code, _, err = run_cli(capsys, "train", "--config", str(cfg), "--out", str(out))
    assert code == 2, err
    assert message in err and str(cfg) in err
    assert len(err.strip().splitlines()) == 1
    assert not out.exists()


def test_existing_output_directory_is_never_overwritten_silently(tmp_path, capsys):
    out = tmp_path / "run"
    out.mkdir()
    (out / "precious.txt").write_text("keep")
    code, _, err = run_cli(capsys, "train", "--episodes", "3", "--seeds", "0", "--out", str(out))
    assert code == 2 and "already exists" in err and "--resume" in err
    code, _, err = run_cli(
        capsys, "train", "--episodes", "3", "--seeds", "0", "--out", str(out), "--overwrite"
    )
    assert code == 2 and "was not written by airsled train" in err and "precious.txt" in err
    assert (out / "precious.txt").read_text() == "keep"


@pytest.mark.skipif(os.geteuid() == 0, reason="root can write anywhere")
def test_unwritable_output_directory(tmp_path, capsys):
    locked = tmp_path / "locked"
    locked.mkdir(mode=0o500)
    code, _, err = run_cli(capsys, "train", "--out", str(locked / "run"))
    assert code == 2 and "cannot write" in err


def test_unwritable_output_directory_as_any_user(tmp_path, capsys):
    blocker = tmp_path / "file"
    blocker.write_text("")
    code, _, err = run_cli(capsys, "train", "--seeds", "0", "--out", str(blocker / "run"))
    assert code == 2 and "cannot write" in err


def test_report_on_a_missing_or_unfinished_directory(tmp_path, capsys):
    code, _, err = run_cli(capsys, "report", str(tmp_path / "nope"))
    assert code == 2 and "no such run directory" in err
    (tmp_path / "half" / "checkpoints").mkdir(parents=True)
    code, _, err = run_cli(capsys, "report", str(tmp_path / "half"))
    assert code == 2 and "--resume" in err


def test_console_script_is_installed():
    proc = subprocess.run(
        [sys.executable, "-m", "airsled.cli", "--help"], capture_output=True, text=True
    )
    assert proc.returncode == 0 and "train" in proc.stdout


def test_calibrate_is_mounted_and_bad_input_exits_2_without_writing(tmp_path, capsys):
    bad = tmp_path / "forces.csv"
    bad.write_text("motor,force_n\n10,abc\n")
    profile = tmp_path / "profile.toml"
    code, _, err = run_cli(capsys, "calibrate", "thrust", str(bad), "--out", str(profile))
    assert code == 2 and str(bad) in err
    assert not profile.exists()


def test_rig_profile_is_used_and_copied_into_config_toml(tmp_path, capsys):
    from airsled.config import load_config, save_profile
    from airsled.params import RigProfile

    profile = tmp_path / "my-rig.toml"
    save_profile(RigProfile(mass=0.25, thrust_a_max=1.1), profile)
    out = tmp_path / "run"
    code, _, err = run_cli(
        capsys,
        "train",
        "--rig-profile",
        str(profile),
        "--model",
        "realistic",
        "--seeds",
        "0",
        "--episodes",
        "3",
        "--out",
        str(out),
    )
    assert code == 0, err
    saved = load_config(out / "config.toml").rig
    assert (saved.mass, saved.thrust_a_max, saved.model) == (0.25, 1.1, "realistic")
    profile.write_text("[rig]\nmass = 'heavy'\n")
    code, _, err = run_cli(
        capsys, "train", "--rig-profile", str(profile), "--out", str(tmp_path / "run2")
    )
    assert code == 2 and "mass must be float" in err and str(profile) in err


# ------------------------------------------------------------------ the hostile pass
def _tree(path):
    """Every file under ``path`` with its bytes: equal trees mean nothing changed."""
    return {
        str(p.relative_to(path)): p.read_bytes() for p in sorted(path.rglob("*")) if p.is_file()
    }


SMALL = ["--algo", "a2c", "--seeds", "0-1", "--episodes", "5"]


@pytest.fixture(scope="module")
def small_run(tmp_path_factory):
    """A finished two-seed run directory; tests copy it before they damage it."""
    out = tmp_path_factory.mktemp("small") / "run"
    try:
        main(["train", *SMALL, "--out", str(out)])
    except SystemExit as exc:
        assert not exc.code
    return out


def _copy(run, tmp_path):
    import shutil

    target = tmp_path / "copy"
    shutil.copytree(run, target)
    return target


def test_ctrl_c_on_a_simulated_run_checkpoints_the_completed_episodes(
    tmp_path, capsys, monkeypatch
):
    """SIGINT after episode 3 of seed 0: the four completed episodes are really in a checkpoint,
    the message says so without a motor, and --resume gives the uninterrupted run's episodes."""
    import signal

    from airsled.experiments import runner

    real = runner.check_finite

    def interrupt_after_episode_3(run, rec):
        if run.seed == 0 and rec.episode == 3:
            os.kill(os.getpid(), signal.SIGINT)
        return real(run, rec)

    monkeypatch.setattr(runner, "check_finite", interrupt_after_episode_3)
    out = tmp_path / "run"
    args = ["--seeds", "0-1", "--episodes", "9", "--jobs", "1"]
    code, _, err = run_cli(capsys, "train", *args, "--out", str(out))
    assert code == 3
    assert "4 completed episodes (1 of 2 runs, 0 of them finished)" in err
    assert "Motor" not in err and f"--resume {out}" in err
    from airsled.experiments.checkpoint import load_checkpoint

    state, meta = load_checkpoint(out / "checkpoints" / "a2c-base-seed0.ckpt")
    assert state["episode"] == 4 and len(state["records"]) == 4
    assert not (out / "checkpoints" / "a2c-base-seed1.ckpt").exists()
    monkeypatch.setattr(runner, "check_finite", real)
    assert run_cli(capsys, "train", "--resume", str(out))[0] == 0
    whole = tmp_path / "whole"
    assert run_cli(capsys, "train", *args, "--out", str(whole))[0] == 0
    assert (
        pq.read_table(out / "episodes.parquet").to_pydict()
        == pq.read_table(whole / "episodes.parquet").to_pydict()
    )


def test_ctrl_c_before_any_episode_says_nothing_was_kept(tmp_path, capsys, monkeypatch):
    from airsled.experiments import runner

    class Stopped:
        def __init__(self):
            self.reason = "interrupted by Ctrl-C"

        def __call__(self):
            return True

        def set(self, reason):
            pass

    monkeypatch.setattr(runner, "_Stop", Stopped)
    out = tmp_path / "run"
    code, _, err = run_cli(capsys, "train", "--seeds", "0", "--episodes", "3", "--out", str(out))
    assert code == 3 and "no episode was completed, so nothing was checkpointed" in err
    assert not list((out / "checkpoints").iterdir())


def test_a_diverged_run_stops_with_seed_and_episode_and_the_others_are_kept(
    tmp_path, capsys, monkeypatch
):
    from airsled.experiments import runner

    real = runner.check_finite

    def seed_1_diverges_at_episode_2(run, rec):
        if run.seed == 1 and rec.episode == 2:
            run.state.theta[0, 0] = float("nan")
        return real(run, rec)

    monkeypatch.setattr(runner, "check_finite", seed_1_diverges_at_episode_2)
    out = tmp_path / "run"
    code, _, err = run_cli(
        capsys, "train", *SMALL[:2], "--seeds", "0-2", "--episodes", "5", "--out", str(out)
    )
    assert code == 2 and len(err.strip().splitlines()) == 1
    assert "a2c-base-seed1 at episode 2 (its weights theta are not finite)" in err
    assert "the other 2 runs' results are in" in err
    assert sorted(set(pq.read_table(out / "episodes.parquet").column("seed").to_pylist())) == [0, 2]
    doc = json.loads((out / "metrics.json").read_text())
    assert doc["diverged"] == [
        {
            "run": "a2c-base-seed1",
            "seed": 1,
            "episode": 2,
            "what": "its weights theta are not finite",
        }
    ]
    assert not (out / "weights" / "a2c-base-seed1.npz").exists()


def test_a_huge_learning_rate_diverges_for_real_and_nothing_is_kept(tmp_path, capsys):
    out = tmp_path / "run"
    code, _, err = run_cli(
        capsys, "train", "--alpha", "1000", "--seeds", "0-1", "--episodes", "3", "--out", str(out)
    )
    assert code == 2 and "diverged" in err and "seed0 at episode 0" in err
    assert "nothing was kept" in err and not out.exists()


@pytest.mark.parametrize("where", ["/proc/airsled-run", "/sys/kernel/airsled-run1"])
def test_out_in_proc_or_sys_is_one_line(capsys, where):
    code, _, err = run_cli(capsys, "train", "--seeds", "0", "--episodes", "3", "--out", where)
    assert code == 2 and "cannot" in err and len(err.strip().splitlines()) == 1


def test_missing_parents_are_created_and_said_so(tmp_path, capsys):
    out = tmp_path / "deep" / "er" / "run"
    code, _, err = run_cli(capsys, "train", "--seeds", "0", "--episodes", "3", "--out", str(out))
    assert code == 0 and "created the missing folder(s)" in err and str(tmp_path / "deep") in err


def test_a_failed_run_removes_the_parents_it_created(tmp_path, capsys):
    out = tmp_path / "deep" / "run"
    code, _, err = run_cli(
        capsys, "train", "--alpha", "1000", "--seeds", "0", "--episodes", "3", "--out", str(out)
    )
    assert code == 2 and not (tmp_path / "deep").exists()


def test_resume_refuses_overwrite(small_run, tmp_path, capsys):
    run = _copy(small_run, tmp_path)
    before = _tree(run)
    code, _, err = run_cli(capsys, "train", "--resume", str(run), "--overwrite")
    assert code == 2 and "--overwrite" in err and _tree(run) == before


def test_runaway_sizes_are_refused_with_the_estimate_and_the_flag(tmp_path, capsys):
    out = tmp_path / "run"
    code, _, err = run_cli(capsys, "train", "--seeds", "0-100000", "--out", str(out))
    assert code == 2 and "100,001 runs" in err and "GiB on disk" in err and "--yes" in err
    assert not out.exists()


def test_report_rebuilds_a_missing_or_bogus_metrics_json(small_run, tmp_path, capsys):
    run = _copy(small_run, tmp_path)
    good = (run / "metrics.json").read_text()
    for bogus in ('{"foo": 1}', "{not json", None):
        if bogus is None:
            (run / "metrics.json").unlink()
        else:
            (run / "metrics.json").write_text(bogus)
        code, _, err = run_cli(capsys, "report", str(run))
        assert code == 0 and "rebuilt it from episodes.parquet" in err
        assert json.loads((run / "metrics.json").read_text()) == json.loads(good)
    code, _, err = run_cli(capsys, "report", str(run))
    assert code == 0 and "rebuilt" not in err


def test_report_on_a_byte_flipped_parquet_is_one_line(small_run, tmp_path, capsys):
    run = _copy(small_run, tmp_path)
    path = run / "episodes.parquet"
    blob = bytearray(path.read_bytes())
    for i in (len(blob) - 12, len(blob) // 2, 40):
        blob[i] ^= 0xFF
    path.write_bytes(bytes(blob))
    code, _, err = run_cli(capsys, "report", str(run))
    assert code == 2 and len(err.strip().splitlines()) == 1 and "episodes.parquet" in err


@pytest.mark.parametrize("damage", ["garbage", "truncate", "nan", "shape"])
def test_control_test_on_damaged_weights_is_one_line(small_run, tmp_path, capsys, damage):
    import numpy as np

    run = _copy(small_run, tmp_path)
    path = run / "weights" / "a2c-base-seed1.npz"
    if damage == "garbage":
        path.write_bytes(b"PK\x03\x04 not a zip")
    elif damage == "truncate":
        path.write_bytes(path.read_bytes()[:200])
    elif damage == "nan":
        np.savez(path, theta=np.full((11, 16), np.nan), w=np.zeros(16))
    else:
        np.savez(path, theta=np.zeros((3, 3)), w=np.zeros(16))
    code, _, err = run_cli(capsys, "control-test", str(run))
    assert code == 2 and len(err.strip().splitlines()) == 1 and str(path) in err


def test_thrust_below_gravity_warns(tmp_path, capsys):
    profile = tmp_path / "weak.toml"
    profile.write_text("[rig]\nthrust_a_max = 0.3\n")
    out = tmp_path / "run"
    code, _, err = run_cli(
        capsys,
        "train",
        "--rig-profile",
        str(profile),
        "--seeds",
        "0",
        "--episodes",
        "1",
        "--out",
        str(out),
    )
    assert code == 0 and "warning" in err and "no motor value can hold the sled" in err


def test_params_and_help_show_the_table_names(capsys):
    code, stdout, _ = run_cli(capsys, "params")
    assert code == 0
    for name in ("[rig]", "[agent]", "[scheme]"):
        assert name in stdout
    code, stdout, _ = run_cli(capsys, "train", "--help")
    assert code == 0 and "[agent]" in stdout and "[rig]" in stdout


def test_write_errors_name_the_users_file_not_the_temporary(tmp_path):
    from airsled.config import atomic_write_text

    locked = tmp_path / "no-such-folder" / "metrics.json"
    with pytest.raises(OSError) as info:
        atomic_write_text(locked, "{}")
    assert info.value.filename == str(locked)


def test_a_failed_overwrite_leaves_the_previous_run_byte_for_byte(small_run, tmp_path, capsys):
    run = _copy(small_run, tmp_path)
    before = _tree(run)
    code, _, err = run_cli(
        capsys,
        "train",
        "--alpha",
        "1000",
        "--seeds",
        "0",
        "--episodes",
        "3",
        "--out",
        str(run),
        "--overwrite",
    )
    assert code == 2 and "diverged" in err
    assert _tree(run) == before and sorted(p.name for p in tmp_path.iterdir()) == ["copy"]
    code, _, err = run_cli(
        capsys, "train", "--seeds", "0", "--episodes", "3", "--out", str(run), "--overwrite"
    )
    assert code == 0 and _tree(run) != before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["copy"]


def test_reproduce_asks_yes_before_a_runaway_size(tmp_path, capsys):
    out = tmp_path / "rep"
    code, _, err = run_cli(capsys, "reproduce", "--seeds", "100000", "--out", str(out))
    assert code == 2 and "--yes" in err and "100000" in err and not out.exists()


def test_yes_starts_a_run_over_the_limits_and_prints_the_estimate(tmp_path, capsys, monkeypatch):
    from airsled.experiments import runner

    monkeypatch.setattr(runner, "LIMIT_DISK_BYTES", 1)
    out = tmp_path / "run"
    args = ["train", "--seeds", "0", "--episodes", "1", "--out", str(out)]
    code, _, err = run_cli(capsys, *args)
    assert code == 2 and "disk over 1 B" in err and not out.exists()
    code, _, err = run_cli(capsys, *args, "--yes")
    assert code == 0 and "airsled: estimate: 1 runs, 400 steps" in err


def test_config_toml_records_this_invocations_command(tmp_path, capsys):
    import tomllib

    out = tmp_path / "run"
    assert run_cli(capsys, "train", "--seeds", "0", "--episodes", "1", "--out", str(out))[0] == 0
    command = tomllib.loads((out / "config.toml").read_text())["command"]
    assert command == f"airsled train --seeds 0 --episodes 1 --out {out}"


@pytest.mark.parametrize(
    "args",
    [
        ["report", "\x00"],
        ["control-test", "run\x00"],
        ["train", "--out", "a\x00b", "--episodes", "5"],
        ["train", "--config", "c\x00.toml", "--out", "x"],
    ],
    ids=["report", "control-test", "train --out", "train --config"],
)
def test_a_nul_byte_in_a_path_is_one_line(tmp_path, capsys, monkeypatch, args):
    """Found by tests/test_fuzz_cli.py: a path holding a NUL byte raised ValueError."""
    monkeypatch.chdir(tmp_path)
    code, _, err = run_cli(capsys, *args)
    assert code == 2 and err.count("\n") == 1 and "NUL byte" in err
    assert list(tmp_path.iterdir()) == []


# -- a reader that closes stdout early; arguments that are not UTF-8 --------------------------
def _with_stdout_closed(*args: str) -> subprocess.CompletedProcess:
    """Run ``airsled ARGS`` with a stdout whose reader has already gone (``| head -0``)."""
    from clitools import cli_argv

    read, write = os.pipe()
    os.close(read)  # before the command writes anything: every write meets a closed pipe
    try:
        return subprocess.run(
            cli_argv(*args), stdout=write, stderr=subprocess.PIPE, text=True, timeout=300
        )
    finally:
        os.close(write)


def test_a_closed_stdout_is_not_an_error():
    """``airsled params | head -1`` exited 1 with no message; a closed pipe is not a failure."""
    proc = _with_stdout_closed("params")
    assert proc.returncode == 0 and proc.stderr == ""
    proc = _with_stdout_closed("params", "--markdown")
    assert proc.returncode == 0 and proc.stderr == ""


def test_a_closed_stdout_lets_the_command_finish_with_its_own_exit_code(tmp_path):
    out = tmp_path / "run"
    proc = _with_stdout_closed("train", "--seeds", "0", "--episodes", "3", "--out", str(out))
    assert proc.returncode == 0 and "Error" not in proc.stderr, proc.stderr
    assert (out / "metrics.json").exists()  # the run was written to the end
    proc = _with_stdout_closed("train", "--seeds", "0", "--episodes", "0", "--out", str(out))
    assert proc.returncode == 2 and "--episodes must be a positive number" in proc.stderr


def test_a_closed_stderr_ends_the_command_as_a_unix_tool_cut_off(tmp_path):
    """Its reader gone, an error cannot be told: exit 141 (128 + SIGPIPE), as the shell shows a
    tool that SIGPIPE ended, and no traceback tried on the way."""
    from clitools import cli_argv

    read, write = os.pipe()
    os.close(read)
    try:
        proc = subprocess.run(
            cli_argv("train", "--episodes", "0", "--out", str(tmp_path / "run")),
            stderr=write,
            timeout=300,
        )
    finally:
        os.close(write)
    assert proc.returncode == 141


@pytest.mark.parametrize(
    "args",
    [
        ["train", "--seeds", "0", "--episodes", "3", "--out", "DIR/bad\udcff"],
        ["train", "--seeds", "0", "--episodes", "3", "--out", "DIR/bad\udcff/deep/run"],
        ["tune", "--trials", "1", "--out", "DIR/bad\udcff"],
        ["calibrate", "example", "DIR/bad\udcff"],
        ["report", "DIR/bad\udcff"],
        ["train", "--config", "DIR/c\udce9.toml", "--out", "DIR/run"],
    ],
    ids=["train", "train-deep", "tune", "calibrate", "report", "config"],
)
def test_a_path_that_is_not_utf8_is_one_line_exit_2_and_nothing_left(tmp_path, capsys, args):
    """``train --out $'/tmp/bad\\xff'`` raised UnicodeEncodeError and left the folder behind."""
    argv = [a.replace("DIR", str(tmp_path)) for a in args]
    code, stdout, err = run_cli(capsys, *argv)
    assert code == 2 and len(err.strip().splitlines()) == 1, err
    assert "is not UTF-8 text" in err and ("\\xff" in err or "\\xe9" in err)
    assert list(tmp_path.iterdir()) == []  # nothing created


def test_a_path_that_is_not_utf8_as_the_shell_passes_it(tmp_path):
    from clitools import cli_argv

    bad = os.fsencode(tmp_path) + b"/bad\xff"
    argv = [os.fsencode(a) for a in cli_argv("train", "--seeds", "0", "--out")] + [bad]
    proc = subprocess.run(argv, capture_output=True, timeout=300)
    assert proc.returncode == 2 and b"Traceback" not in proc.stderr
    assert len(proc.stderr.strip().splitlines()) == 1 and b"bad\\xff" in proc.stderr
    assert not os.path.exists(bad)


# ------------------------------------------------------------------ one grammar (README)
def test_h_is_help_and_version_prints_the_version(capsys):
    from airsled import __version__

    code, stdout, _ = run_cli(capsys, "--version")
    assert code == 0 and stdout.strip() == f"airsled {__version__}"
    for argv in (["-h"], ["train", "-h"], ["calibrate", "thrust", "-h"], ["reproduce", "-h"]):
        code, stdout, _ = run_cli(capsys, *argv)
        assert code == 0 and "Usage: airsled" in stdout, argv


@pytest.mark.parametrize("command", ["reproduce", "readings", "rig-fit"])
def test_every_study_takes_the_same_seeds_set_quick_and_out_flags(command, capsys):
    code, stdout, _ = run_cli(capsys, command, "--help")
    assert code == 0
    for flag in ("--quick", "--seeds", "--n-seeds", "--episodes", "--jobs", "--rig-profile",
                 "--set", "--out", "--overwrite"):  # fmt: skip
        assert flag in stdout, (command, flag)
    import importlib
    import inspect

    from airsled.cli import _SUBCOMMANDS

    module, name = _SUBCOMMANDS[command]
    params = inspect.signature(getattr(importlib.import_module(module), name)).parameters
    # one definition of each shared flag (airsled.cli_options), so one meaning and one help
    assert params["quick"].annotation == "QuickOption"
    assert params["n_seeds"].annotation == "NSeedsOption" or command == "reproduce"
    assert params["overwrite"].annotation == "OverwriteOption"


def test_a_seed_list_means_the_same_on_every_command():
    from airsled.config import parse_seeds
    from airsled.studies.options import parse_seed_list

    for text in ("0-9", "0,3,7", "2-4,8"):
        assert parse_seed_list(text) == (parse_seeds(text), None)


def test_old_spellings_work_for_one_release_with_one_line_each(tmp_path, capsys):
    from airsled.calibration.data import EXAMPLE_FORCES, example_path
    from airsled.studies import options as so

    profile = tmp_path / "p.toml"
    code, _, err = run_cli(capsys, "calibrate", "thrust", str(example_path(EXAMPLE_FORCES)), "-o",
                           str(profile))  # fmt: skip
    assert code == 0 and profile.exists()
    assert err.count("\n") == 1 and "-o is deprecated" in err and "--out" in err
    assert so.parse_seed_list("5") == (None, 5)  # a bare number was a count
    assert "--n-seeds 5" in capsys.readouterr().err
    assert so.parse_settings(["track_ends=bounce"]) == (("rig.track_ends", "bounce"),)
    assert "--set rig.track_ends" in capsys.readouterr().err
    code, _, err = run_cli(capsys, "reproduce", "--powered-seeds", "1", "--quick", "--out",
                           str(tmp_path / "r"))  # fmt: skip
    assert code == 2 and "--powered-seeds is deprecated" in err and "--n-powered-seeds" in err
    assert not (tmp_path / "r").exists()


def test_a_bare_set_key_that_is_no_rig_parameter_is_one_line(tmp_path, capsys):
    code, _, err = run_cli(capsys, "reproduce", "--quick", "--set", "nope=1", "--out",
                           str(tmp_path / "r"))  # fmt: skip
    assert code == 2 and "with its section" in err and err.count("\n") == 1
