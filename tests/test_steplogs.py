"""Per-step transition logs (docs/identify.md, "The step logs"): every run can log every step of
every completed episode, exactly once, through kills, Ctrl-C, rig faults and --resume."""

from __future__ import annotations

import multiprocessing
import os
import signal
import subprocess
import sys
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest

from airsled.config import RunConfig, save_config
from airsled.experiments import rundir, steplog
from airsled.experiments.runner import Interrupted, estimate, execute, grid
from airsled.params import RigProfile, SchemeParams
from airsled.scheme import Run
from clitools import VirtualRigProcess, cli_argv

SMALL = SchemeParams(n_episodes=7, train_steps=60, explore_steps=30)


def _config(**changes) -> RunConfig:
    base = RunConfig(
        algos=("a2c",),
        variants=("base", "er"),
        seeds=(0, 1),
        scheme=SMALL,
        rig=RigProfile(model="realistic"),
    )
    import dataclasses

    return dataclasses.replace(base, **changes)


def _train(config: RunConfig, out: Path, **kw) -> dict:
    out.mkdir(parents=True, exist_ok=True)
    save_config(config, out / "config.toml")
    runs = execute(config, out, steps=True, **kw)
    rundir.write_results(out, config, runs, steps=True)
    return runs


def _rows(out: Path) -> dict:
    return pq.read_table(out / steplog.STEPS_FILE).to_pydict()


def test_every_step_of_every_episode_is_logged_once_with_the_true_state(tmp_path):
    config = _config()
    out = tmp_path / "run"
    _train(config, out)
    assert not (out / steplog.STEPS_DIR).exists()  # consolidated, the parts removed
    table = pq.read_table(out / steplog.STEPS_FILE)
    assert table.schema.equals(steplog.STEP_SCHEMA)
    d = table.to_pydict()
    episodes = pq.read_table(out / "episodes.parquet").to_pydict()
    assert len(d["step"]) == sum(episodes["steps"])
    keys = list(zip(d["algo"], d["variant"], d["seed"], d["episode"], d["step"], strict=True))
    assert len(set(keys)) == len(keys)
    # the runs in grid order, each episode's steps 0..n-1 in order
    for spec in grid(config):
        mine = [k for k in keys if k[:3] == (spec.algo, spec.variant, spec.seed)]
        expected = [
            (spec.algo, spec.variant, spec.seed, e, t)
            for e in range(SMALL.n_episodes)
            for t in range(SMALL.explore_steps if e % 2 else SMALL.train_steps)
        ]
        assert mine == expected
    # the true state after a step is the true state before the next one (within a run)
    tx, txn = np.array(d["true_x"]), np.array(d["true_x_next"])
    same_run = np.array(keys[1:])[:, :3] == np.array(keys[:-1])[:, :3]
    cont = same_run.all(axis=1)
    assert np.array_equal(tx[1:][cont], txn[:-1][cont])
    assert np.isfinite(txn).all()
    # measured differs from true on the realistic model (the sensor chain), not on the ideal
    assert np.abs(np.array(d["x_next"]) - txn).max() > 1e-3


def test_the_logged_steps_are_the_scheme_s_trajectories_bit_for_bit(tmp_path):
    config = _config(variants=("offpac",), seeds=(3,))
    out = tmp_path / "run"
    _train(config, out)
    d = _rows(out)
    run = Run("a2c", "offpac", seed=3, scheme=SMALL, profile=config.rig, record_trajectories=True)
    run.run()
    traj = np.concatenate([r.trajectory for r in run.records])
    for j, name in enumerate(
        ("x", "v", "action", "reward", "safety_override", "x_next", "v_next", "true_x_next")
    ):
        assert np.array_equal(np.asarray(d[name], dtype=float), traj[:, j]), name
    kinds = [r.kind for r in run.records for _ in range(r.steps)]
    assert d["kind"] == kinds


def _killed_child(out: str, config_path: str, kill_after: int, checkpoint_every: int) -> None:
    """Run the grid and SIGKILL this process right after episode ``kill_after`` of the first run
    was logged (the kill a power cut or ``kill -9`` makes: no handler runs)."""
    from airsled.config import load_config

    config = load_config(config_path)

    def on_episode(spec, rec):
        if rec.episode == kill_after:
            os.kill(os.getpid(), signal.SIGKILL)

    execute(config, Path(out), steps=True, checkpoint_every=checkpoint_every, on_episode=on_episode)


@pytest.mark.parametrize("checkpoint_every", [1, 2])
def test_a_killed_run_resumes_without_duplicates_or_gaps(tmp_path, checkpoint_every):
    config = _config(variants=("base",), seeds=(0, 1))
    clean = tmp_path / "clean"
    _train(config, clean)

    out = tmp_path / "killed"
    out.mkdir()
    save_config(config, out / "config.toml")
    ctx = multiprocessing.get_context("spawn")
    child = ctx.Process(
        target=_killed_child, args=(str(out), str(out / "config.toml"), 4, checkpoint_every)
    )
    child.start()
    child.join(timeout=300)
    assert child.exitcode == -signal.SIGKILL
    # the parts hold every episode the killed run completed (0..4), each once
    partial = steplog.read_steps(out).to_pydict()
    assert sorted(set(partial["episode"])) == [0, 1, 2, 3, 4]
    # a write the kill cut short: a torn tail is never read
    part = next((out / steplog.STEPS_DIR).rglob("part-*.arrows"))
    with part.open("ab") as fh:
        fh.write(b"\xff\xff\xff\xff\x10\x00\x00\x00torn")
    assert steplog.read_steps(out).num_rows == len(partial["step"])

    runs = execute(config, out, steps=True, resume=True)
    rundir.write_results(out, config, runs, steps=True)
    assert pq.read_table(out / steplog.STEPS_FILE).equals(pq.read_table(clean / steplog.STEPS_FILE))


def test_ctrl_c_keeps_the_completed_episodes_and_resume_completes_the_log(tmp_path):
    config = _config(variants=("base",), seeds=(0,))
    clean = tmp_path / "clean"
    _train(config, clean)
    out = tmp_path / "run"
    out.mkdir()
    save_config(config, out / "config.toml")

    def on_episode(spec, rec):
        if rec.episode == 2:
            signal.raise_signal(signal.SIGINT)  # the runner's handler sets its stop flag

    with pytest.raises(Interrupted):
        execute(config, out, steps=True, on_episode=on_episode)
    assert sorted(set(steplog.read_steps(out).column("episode").to_pylist())) == [0, 1, 2]
    runs = execute(config, out, steps=True, resume=True)
    rundir.write_results(out, config, runs, steps=True)
    assert pq.read_table(out / steplog.STEPS_FILE).equals(pq.read_table(clean / steplog.STEPS_FILE))


def test_resume_refuses_a_log_that_lacks_checkpointed_episodes(tmp_path):
    config = _config(variants=("base",), seeds=(0,))
    out = tmp_path / "run"
    out.mkdir()
    execute(config, out)  # checkpointed, never logged
    with pytest.raises(steplog.StepLogError, match="without --steps"):
        execute(config, out, steps=True, resume=True)


def test_the_size_estimate_counts_the_step_logs():
    config = _config()
    plain = estimate(config)
    logged = estimate(config, steps=True)
    assert plain.step_log_bytes == 0
    assert logged.step_log_bytes == pytest.approx(steplog.step_bytes(logged.steps))
    assert logged.disk_bytes == pytest.approx(plain.disk_bytes + logged.step_log_bytes)
    assert "step logs" in logged.describe()


def test_the_size_estimate_matches_what_the_logs_take(tmp_path):
    config = _config(scheme=SchemeParams(n_episodes=21), variants=("base",))  # 25,600 steps
    out = tmp_path / "run"
    out.mkdir()
    runs = execute(config, out, steps=True)
    steps = estimate(config, steps=True).steps
    parts = sum(p.stat().st_size for p in (out / steplog.STEPS_DIR).rglob("part-*.arrows"))
    assert 0.8 < parts / (steplog.IPC_BYTES_PER_STEP * steps) < 1.2
    rundir.write_results(out, config, runs, steps=True)
    size = (out / steplog.STEPS_FILE).stat().st_size
    assert 0.8 < size / (steplog.PARQUET_BYTES_PER_STEP * steps) < 1.3


# ----------------------------------------------------------------------------- the command line
def _cli(*args: str, timeout: float = 300) -> subprocess.CompletedProcess:
    return subprocess.run(cli_argv(*args), capture_output=True, text=True, timeout=timeout)


SMALL_TOML = "[scheme]\nn_episodes = 5\ntrain_steps = 60\nexplore_steps = 30\n"


def test_train_logs_steps_with_steps_and_with_the_old_trajectories_flag(tmp_path):
    cfg = tmp_path / "small.toml"
    cfg.write_text(SMALL_TOML)
    for flag in ("--steps", "--trajectories"):
        out = tmp_path / flag.strip("-")
        proc = _cli("train", "--config", str(cfg), "--seeds", "0", flag, "--out", str(out))
        assert proc.returncode == 0, proc.stderr
        assert len(_rows(out)["step"]) == 3 * 60 + 2 * 30
    off = tmp_path / "off"
    proc = _cli("train", "--config", str(cfg), "--seeds", "0", "--out", str(off))
    assert proc.returncode == 0, proc.stderr
    assert not steplog.has_step_logs(off)  # off by default in simulation


def test_resume_keeps_the_run_s_own_step_logging(tmp_path):
    cfg = tmp_path / "small.toml"
    cfg.write_text(SMALL_TOML)
    out = tmp_path / "run"
    out.mkdir()
    config = _config(variants=("base",), seeds=(0,), scheme=SchemeParams(5, 60, 30))
    save_config(config, out / "config.toml")

    def on_episode(spec, rec):
        if rec.episode == 1:
            signal.raise_signal(signal.SIGINT)

    with pytest.raises(Interrupted):
        execute(config, out, steps=True, checkpoint_every=1, on_episode=on_episode)
    refused = _cli("train", "--resume", str(out), "--no-steps")
    assert refused.returncode == 2
    # one error line (a run made by execute() alone has no owner marker: a warning says so)
    errors = [line for line in refused.stderr.splitlines() if line.startswith("airsled: error")]
    assert len(errors) == 1 and "drop --no-steps" in errors[0]
    proc = _cli("train", "--resume", str(out))
    assert proc.returncode == 0, proc.stderr
    assert sorted(set(_rows(out)["episode"])) == [0, 1, 2, 3, 4]


@pytest.mark.skipif(sys.platform != "linux", reason="the virtual rig needs a Linux pty")
def test_a_rig_run_logs_its_steps_by_default_through_a_fault_and_a_resume(tmp_path):
    cfg = tmp_path / "small.toml"
    cfg.write_text("[scheme]\nn_episodes = 7\ntrain_steps = 100\nexplore_steps = 50\n")
    out = tmp_path / "run"
    args = ("train", "--config", str(cfg), "--seeds", "0", "--out", str(out))
    rig = VirtualRigProcess("--disconnect-after", "25")  # a rig fault mid-run
    try:
        first = subprocess.run(
            cli_argv(*args, "--rig", f"serial:{rig.path}"),
            capture_output=True,
            text=True,
            timeout=180,
        )
    finally:
        rig.stop()
    assert first.returncode == 3, first.stderr
    kept = set(steplog.read_steps(out).column("episode").to_pylist())
    assert kept and max(kept) < 6
    rig = VirtualRigProcess()
    try:
        second = subprocess.run(
            cli_argv("train", "--resume", str(out), "--rig", f"serial:{rig.path}"),
            capture_output=True,
            text=True,
            timeout=180,
        )
    finally:
        rig.stop()
    assert second.returncode == 0, second.stderr
    d = _rows(out)
    pairs = list(zip(d["episode"], d["step"], strict=True))
    assert len(pairs) == len(set(pairs)) == 4 * 100 + 3 * 50
    assert np.isnan(np.asarray(d["true_x_next"], dtype=float)).all()  # a rig cannot know it
