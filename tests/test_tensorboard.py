"""``--tensorboard DIR``: event files one run per algorithm × variant × seed, read back with
TensorBoard's own reader; the config as HParams; the rig's step timing; bad input."""

from __future__ import annotations

import math
from pathlib import Path

import pytest

from clitools import run_cli

pytest.importorskip("tensorboardX", reason="the tensorboard extra (tensorboardX) is not installed")
event_accumulator = pytest.importorskip(
    "tensorboard.backend.event_processing.event_accumulator",
    reason="TensorBoard's reader (the test extra's tensorboard) is not installed",
)
from tensorboard.plugins.hparams import plugin_data_pb2  # noqa: E402


def read_run(path: Path):
    acc = event_accumulator.EventAccumulator(str(path), size_guidance={"scalars": 0})
    acc.Reload()
    return acc


def hparams_of_run(acc) -> dict:
    content = acc.PluginTagToContent("hparams")
    start = plugin_data_pb2.HParamsPluginData.FromString(
        content["_hparams_/session_start_info"]
    ).session_start_info
    out = {}
    for key, value in start.hparams.items():
        kind = value.WhichOneof("kind")
        out[key] = getattr(value, kind)
    return out


def test_train_writes_one_run_per_algo_variant_seed_with_returns_and_hparams(tmp_path, capsys):
    board = tmp_path / "tb"
    code, _, err = run_cli(
        capsys,
        "train",
        "--algo",
        "ppo",
        "--algo",
        "a2c",
        "--variant",
        "er",
        "--variant",
        "base",
        "--seeds",
        "0-1",
        "--episodes",
        "9",
        "--alpha",
        "0.01",
        "--out",
        str(tmp_path / "run"),
        "--tensorboard",
        str(board),
    )
    assert code == 0, err
    runs = sorted(p.name for p in board.iterdir())
    assert runs == sorted(
        f"{a}-{v}-seed{s}" for a in ("ppo", "a2c") for v in ("er", "base") for s in (0, 1)
    )
    acc = read_run(board / "ppo-er-seed1")
    tags = set(acc.Tags()["scalars"])
    assert {"return/train", "return/test", "return/explore", "safety/overrides"} <= tags
    assert {"metric/max_test_return", "metric/last_test_return"} <= tags
    # episodes 0..8: test 0, 4, 8; train 2, 6; explore 1, 3, 5, 7 (paper §3.1)
    assert [e.step for e in acc.Scalars("return/test")] == [0, 4, 8]
    assert [e.step for e in acc.Scalars("return/train")] == [2, 6]
    assert [e.step for e in acc.Scalars("return/explore")] == [1, 3, 5, 7]
    assert [e.step for e in acc.Scalars("safety/overrides")] == [1, 3, 5, 7]
    tests = [e.value for e in acc.Scalars("return/test")]
    assert all(math.isfinite(t) and t < 0 for t in tests)
    assert acc.Scalars("metric/max_test_return")[-1].value == pytest.approx(max(tests), rel=1e-6)

    # the returns are the run directory's own
    import pyarrow.parquet as pq

    table = pq.read_table(tmp_path / "run" / "episodes.parquet").to_pylist()
    mine = [
        r["return"]
        for r in table
        if (r["algo"], r["variant"], r["seed"], r["kind"]) == ("ppo", "er", 1, "test")
    ]
    assert tests == pytest.approx(mine, rel=1e-6)

    hp = hparams_of_run(acc)
    assert hp["algo"] == "ppo" and hp["variant"] == "er" and hp["seed"] == 1
    assert hp["agent.alpha"] == pytest.approx(0.01)
    assert hp["scheme.n_episodes"] == 9
    assert hp["selection"] == "stochastic"
    assert "rig.model" in hp


def test_a_file_as_tensorboard_dir_exits_2_and_writes_nothing(tmp_path, capsys):
    target = tmp_path / "events"
    target.write_text("not a folder")
    code, out, err = run_cli(
        capsys, "train", "--episodes", "3", "--out", str(tmp_path / "run"), "--tensorboard",
        str(target),
    )  # fmt: skip
    assert code == 2
    assert err.count("\n") == 1 and "--tensorboard" in err and "not a folder" in err
    assert not (tmp_path / "run").exists()
    assert target.read_text() == "not a folder"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["events"]


@pytest.mark.parametrize("where", ["/proc/airsled-tensorboard", "/proc/airsled/deeper"])
def test_an_unwritable_tensorboard_dir_exits_2_and_writes_nothing(tmp_path, capsys, where):
    code, _, err = run_cli(
        capsys, "train", "--episodes", "3", "--out", str(tmp_path / "run"), "--tensorboard", where
    )
    assert code == 2
    assert err.count("\n") == 1 and "cannot write" in err
    assert not (tmp_path / "run").exists()


def test_missing_tensorboardx_says_how_to_install(tmp_path, capsys, monkeypatch):
    import importlib.util

    import airsled.tensorboard as tb

    real = importlib.util.find_spec

    def find_spec(name: str, *args: object):
        return None if name == "tensorboardX" else real(name, *args)

    monkeypatch.setattr(tb.importlib.util, "find_spec", find_spec)
    code, _, err = run_cli(
        capsys, "train", "--episodes", "3", "--out", str(tmp_path / "run"), "--tensorboard",
        str(tmp_path / "tb"),
    )  # fmt: skip
    assert code == 2
    assert err.count("\n") == 1 and "pip install 'airsled[tensorboard]'" in err
    assert not (tmp_path / "run").exists() and not (tmp_path / "tb").exists()


def test_rig_step_timing_goes_in_per_episode(tmp_path):
    from airsled.hardware.timing import StepTiming
    from airsled.tensorboard import RunLogger

    def step(i: int, period: float, overrun: bool = False, missing: bool = False) -> StepTiming:
        return StepTiming(
            step=i, t=i * 0.05, period=period, jitter=period - 0.05, overrun=overrun,
            compute=1e-4, send=1e-5, wait=0.049, motor=40, readings=2, valid=0 if missing else 2,
            missing=missing, seq=i, device_time_us=i * 50000, failsafe_trips=0,
        )  # fmt: skip

    log = RunLogger(tmp_path, "rig-run", {"algo": "a2c", "variant": "base", "seed": 0})
    log.episode(
        {"episode": 0, "kind": "test", "return": -40.0, "steps": 4, "safety_overrides": 0,
         "ppo_clips": 0, "end_x": 0.5}
    )  # fmt: skip
    log.timing([step(0, 0.3), step(1, 0.051), step(2, 0.049, missing=True), step(3, 0.062, True)])
    log.close()
    acc = read_run(tmp_path / "rig-run")
    value = {tag: acc.Scalars(tag)[-1].value for tag in acc.Tags()["scalars"]}
    assert value["timing/overruns"] == 1
    assert value["timing/missing_readings"] == 1
    # the first step (from the opening) is left out of the period and jitter
    assert value["timing/period_ms_mean"] == pytest.approx(1e3 * (0.051 + 0.049 + 0.062) / 3)
    assert value["timing/abs_jitter_ms_max"] == pytest.approx(12.0, rel=1e-4)
    assert value["metric/max_test_return"] == -40.0
    assert hparams_of_run(acc)["variant"] == "base"


def test_grid_logger_prefixes_reproduce_studies(tmp_path):
    from airsled.config import RunConfig
    from airsled.experiments.runner import RunSpec
    from airsled.tensorboard import GridLogger

    board = GridLogger(tmp_path, RunConfig(), prefix="rig/")
    row = {"episode": 0, "kind": "test", "return": -1.0, "steps": 1, "safety_overrides": 0,
           "ppo_clips": 0, "end_x": 0.6}  # fmt: skip
    board.episode(RunSpec("ppo", "er", 2), row)
    board.close()
    assert (tmp_path / "rig" / "ppo-er-seed2").is_dir()
    assert hparams_of_run(read_run(tmp_path / "rig" / "ppo-er-seed2"))["seed"] == 2


def test_reproduce_checks_tensorboard_before_writing(tmp_path, capsys):
    target = tmp_path / "events"
    target.write_text("")
    code, _, err = run_cli(
        capsys, "reproduce", "--quick", "--out", str(tmp_path / "repro"), "--tensorboard",
        str(target),
    )  # fmt: skip
    assert code == 2
    assert err.count("\n") == 1 and "--tensorboard" in err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["events"]


def test_tune_writes_one_run_per_trial_algo_variant_seed_with_the_trials_config(tmp_path, capsys):
    optuna = pytest.importorskip("optuna", reason="the tune extra (Optuna) is not installed")
    from optuna.storages import JournalStorage
    from optuna.storages.journal import JournalFileBackend

    board, out = tmp_path / "tb", tmp_path / "tune"
    code, _, err = run_cli(
        capsys, "tune", "--algo", "a2c", "--variant", "base", "--seeds", "0-1", "--episodes",
        "5", "--trials", "2", "--jobs", "1", "--no-report", "--study", "s", "--out", str(out),
        "--tensorboard", str(board),
    )  # fmt: skip
    assert code == 0, err
    assert sorted(p.name for p in (board / "s").iterdir()) == ["trial-0000", "trial-0001"]
    storage = JournalStorage(JournalFileBackend(str(out / "study.journal")))
    study = optuna.load_study(study_name="s", storage=storage)
    for trial in study.trials:
        runs = board / "s" / f"trial-{trial.number:04d}"
        assert sorted(p.name for p in runs.iterdir()) == ["a2c-base-seed0", "a2c-base-seed1"]
        acc = read_run(runs / "a2c-base-seed1")
        # episodes 0..4: test 0 and 4, train 2, explore 1 and 3
        assert [e.step for e in acc.Scalars("return/test")] == [0, 4]
        assert [e.step for e in acc.Scalars("return/explore")] == [1, 3]
        hp = hparams_of_run(acc)
        assert hp["seed"] == 1
        assert hp["agent.alpha"] == pytest.approx(trial.params["alpha"])


def test_tune_checks_tensorboard_before_writing(tmp_path, capsys):
    pytest.importorskip("optuna", reason="the tune extra (Optuna) is not installed")
    target = tmp_path / "events"
    target.write_text("")
    code, _, err = run_cli(
        capsys, "tune", "--trials", "1", "--out", str(tmp_path / "tune"), "--tensorboard",
        str(target),
    )  # fmt: skip
    assert code == 2
    assert err.count("\n") == 1 and "--tensorboard" in err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["events"]


def test_grid_logger_closes_a_run_after_its_last_episode(tmp_path):
    import dataclasses

    from airsled.config import RunConfig
    from airsled.experiments.runner import RunSpec
    from airsled.params import SchemeParams
    from airsled.tensorboard import GridLogger

    config = dataclasses.replace(RunConfig(), scheme=SchemeParams(n_episodes=3))
    board = GridLogger(tmp_path, config)
    for e in range(3):
        kind = "test" if e == 0 else ("explore" if e % 2 else "train")
        row = {"episode": e, "kind": kind, "return": -1.0, "steps": 1, "safety_overrides": 0,
               "ppo_clips": 0, "end_x": 0.6}  # fmt: skip
        board.episode(RunSpec("a2c", "base", 0), row)
        assert board.runs["a2c-base-seed0"]._closed is (e == 2)
    board.close()  # closing again changes nothing
    acc = read_run(tmp_path / "a2c-base-seed0")
    assert [e.step for e in acc.Scalars("return/test")] == [0]
    assert hparams_of_run(acc)["seed"] == 0
