"""Never lose a run (docs/protocol.md): checkpoints continue a run bit for bit, survive SIGKILL,
and a corrupted one is refused, never overwritten."""

from __future__ import annotations

import os
import random
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest

from airsled.experiments.checkpoint import CheckpointError, load_checkpoint, save_checkpoint
from airsled.params import RigProfile, SchemeParams
from airsled.scheme import Run

SHORT = SchemeParams(n_episodes=15, train_steps=80, explore_steps=40)


@pytest.mark.parametrize("model", ["ideal", "realistic"])
@pytest.mark.parametrize("algo,variant", [("a2c-lambda", "er"), ("ppo", "offpac")])
def test_state_round_trip_continues_bit_for_bit(tmp_path, model, algo, variant):
    profile = RigProfile(model=model)
    whole = Run(algo, variant, "deterministic", 4, scheme=SHORT, profile=profile).run()
    part = Run(algo, variant, "deterministic", 4, scheme=SHORT, profile=profile)
    for _ in range(6):
        part.run_episode()
    save_checkpoint(tmp_path / "c.ckpt", part.get_state(), {"label": "x"})
    state, meta = load_checkpoint(tmp_path / "c.ckpt")
    assert meta == {"label": "x"}
    resumed = Run(algo, variant, "deterministic", 4, scheme=SHORT, profile=profile)
    resumed.set_state(state)
    resumed.run()
    assert [r.row() for r in resumed.records] == [r.row() for r in whole.records]
    np.testing.assert_array_equal(resumed.state.theta, whole.state.theta)
    np.testing.assert_array_equal(resumed.state.transitions, whole.state.transitions)


def test_corrupted_checkpoint_is_refused_and_left_untouched(tmp_path):
    run = Run("a2c", "base", scheme=SHORT)
    run.run_episode()
    path = tmp_path / "c.ckpt"
    save_checkpoint(path, run.get_state(), {"label": "x"})
    blob = bytearray(path.read_bytes())
    blob[len(blob) // 2] ^= 0x40
    path.write_bytes(bytes(blob))
    with pytest.raises(CheckpointError, match="corrupted"):
        load_checkpoint(path)
    assert path.read_bytes() == bytes(blob)
    path.write_bytes(b"garbage")
    with pytest.raises(CheckpointError, match="not an airsled checkpoint"):
        load_checkpoint(path)


def _airsled(*args: str) -> list[str]:
    return [sys.executable, "-c", "from airsled.cli import main; main()", *args]


TRAIN = (
    "train",
    "--algo",
    "a2c",
    "--variant",
    "er",
    "--variant",
    "offpac",
    "--seeds",
    "0-1",
    "--selection",
    "deterministic",
    "--episodes",
    "41",
    "--loop",
    "python",
    "--jobs",
    "1",
    "--checkpoint-every",
    "1",
)


def _read(out: Path):
    table = pq.read_table(out / "episodes.parquet").to_pydict()
    weights = {p.name: dict(np.load(p)) for p in sorted((out / "weights").glob("*.npz"))}
    return table, weights


def test_sigkill_at_a_random_step_then_resume_is_bit_identical(tmp_path):
    """Kill the trainer with SIGKILL at a random moment, resume it, and compare with a run that
    was never interrupted: every episode row and every weight must be identical."""
    ref = tmp_path / "ref"
    subprocess.run(_airsled(*TRAIN, "--out", str(ref)), check=True, capture_output=True)
    rnd = random.Random(os.getpid())
    for attempt in range(5):
        out = tmp_path / f"killed{attempt}"
        proc = subprocess.Popen(
            _airsled(*TRAIN, "--out", str(out)),
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
        )
        deadline = time.monotonic() + 120
        while not any((out / "checkpoints").glob("*.ckpt")) and time.monotonic() < deadline:
            time.sleep(0.005)
        time.sleep(rnd.uniform(0.0, 0.6))
        proc.send_signal(signal.SIGKILL)
        proc.wait()
        if proc.returncode == -signal.SIGKILL and not (out / "metrics.json").exists():
            break
    else:
        pytest.fail("the trainer finished before it could be killed five times over")
    resumed = subprocess.run(
        _airsled("train", "--resume", str(out)), capture_output=True, text=True
    )
    assert resumed.returncode == 0, resumed.stderr
    t_ref, w_ref = _read(ref)
    t_res, w_res = _read(out)
    assert t_res == t_ref
    assert w_res.keys() == w_ref.keys()
    for name in w_ref:
        for k in w_ref[name]:
            np.testing.assert_array_equal(w_res[name][k], w_ref[name][k])


def test_resume_refuses_a_corrupted_checkpoint_and_keeps_it(tmp_path):
    out = tmp_path / "run"
    args = ("train", "--algo", "a2c", "--seeds", "0", "--episodes", "5", "--out", str(out))
    subprocess.run(_airsled(*args), check=True, capture_output=True)
    ckpt = next((out / "checkpoints").glob("*.ckpt"))
    ckpt.write_bytes(ckpt.read_bytes()[:-10])
    before = ckpt.read_bytes()
    proc = subprocess.run(_airsled("train", "--resume", str(out)), capture_output=True, text=True)
    assert proc.returncode == 2
    assert str(ckpt) in proc.stderr and "corrupted" in proc.stderr
    assert len(proc.stderr.strip().splitlines()) == 1
    assert ckpt.read_bytes() == before


# ------------------------------------------------------------------ the hostile pass
def test_a_checkpoint_of_other_settings_is_refused_before_any_run(tmp_path):
    """A checkpoint whose arrays do not fit (another fourier_order) is a CheckpointError, not a
    ValueError traceback from deep inside set_state, and it is left as is."""
    from airsled.config import RunConfig
    from airsled.experiments.runner import RunSpec, checkpoint_path, execute
    from airsled.params import AgentParams

    config = RunConfig(
        seeds=(0,), scheme=SchemeParams(n_episodes=3, train_steps=20, explore_steps=10)
    )
    execute(config, tmp_path)
    path = checkpoint_path(tmp_path, RunSpec("a2c", "base", 0))
    blob = path.read_bytes()
    other = RunConfig(seeds=(0,), scheme=config.scheme, agent=AgentParams(fourier_order=2))
    with pytest.raises(CheckpointError, match="does not fit this run's settings"):
        execute(other, tmp_path, resume=True)
    assert path.read_bytes() == blob


def test_size_estimate_counts_steps_and_flags_runaway_grids():
    from airsled.config import RunConfig
    from airsled.experiments.runner import estimate

    default = estimate(RunConfig(), jobs=2)
    assert default.steps == 10 * (51 * 400 + 50 * 200) and not default.over_limits()
    seeds = estimate(RunConfig(seeds=tuple(range(100_001))), jobs=2)
    assert seeds.runs == 100_001 and "disk over 2 GiB" in seeds.over_limits()
    # the issue measured 6,787 checkpoints = 691 MB: about 102 kB each; the estimate is close
    assert 90_000 < seeds.disk_bytes / seeds.runs < 160_000
    long = estimate(RunConfig(scheme=SchemeParams(n_episodes=10**9)), jobs=2)
    assert any(o.startswith("time over") for o in long.over_limits())
    rig = estimate(RunConfig(seeds=(0,)), physical=True)
    assert rig.seconds == pytest.approx(30_400 * 0.05)


@pytest.mark.parametrize("value", [float("inf"), float("-inf"), float("nan")])
def test_every_float_parameter_must_be_finite(value):
    from dataclasses import fields

    from airsled.params import AgentParams, ParameterError

    for cls in (RigProfile, AgentParams, SchemeParams):
        for f in fields(cls):
            if type(f.default) is float:
                with pytest.raises(ParameterError, match=f"{f.name} must be a finite number"):
                    cls(**{f.name: value})


def test_divergence_check_is_per_episode_and_names_what():
    from airsled.experiments.runner import check_finite

    run = Run("a2c", "base", scheme=SHORT)
    rec = run.run_episode()
    assert check_finite(run, rec) == ""
    run.state.w[3] = np.inf
    assert "weights w" in check_finite(run, rec)
    rec.ret = float("nan")
    assert "return is nan" in check_finite(run, rec)
