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


def run_cli(capsys, *args: str) -> tuple[int, str, str]:
    try:
        main(list(args))
        code = 0
    except SystemExit as exc:
        code = int(exc.code or 0)
    cap = capsys.readouterr()
    return code, cap.out, cap.err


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
    (["--alpha", "0"], "--alpha must be > 0"),
    (["--alpha", "-0.1"], "--alpha must be > 0"),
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
        ("[rig]\nmass = -1.0\n", "mass must be > 0"),
        ("[rig]\nmodel = 'exact'\n", "model must be one of"),
        ("episodes = 0\n", "n_episodes must be >= 1"),
        ("seeds = [1, 'x']\n", "seeds must be non-negative integers"),
        ("algo = \n", "not valid TOML"),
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
    assert code == 2 and "not an airsled run directory" in err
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
