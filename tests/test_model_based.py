"""The model-based exploration-episode updates, *plan* and *Dyna* (docs/model_based.md): each
exploration episode identifies the rig model from the run's own transitions; *plan*'s next
training episode follows the latency-aware DP planned on it, *Dyna*'s learner trains on
simulated steps of it. On every rig through the one scheme, checkpointed bit for bit."""

from __future__ import annotations

import json
import os
import random
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest

from airsled.experiments.checkpoint import load_checkpoint, save_checkpoint
from airsled.learners.registry import variant_names
from airsled.params import RigProfile, SchemeParams
from airsled.scheme import EpisodeAborted, Run
from clitools import VirtualRigProcess, cli_argv

# short episodes that still identify a model (the first training episode has 160 steps)
SHORT = SchemeParams(n_episodes=5, train_steps=160, explore_steps=80)
IDEAL = RigProfile()
REALISTIC = RigProfile(model="realistic")


def run_of(variant: str, scheme: SchemeParams = SHORT, profile: RigProfile = IDEAL, seed=0):
    return Run("a2c", variant, "stochastic", seed, scheme=scheme, profile=profile)


def test_plan_and_dyna_are_variants_of_the_registry():
    assert {"plan", "dyna"} <= set(variant_names())
    for variant in ("plan", "dyna"):
        run = run_of(variant)
        assert run.model is not None and run.loop == "python"
    assert run_of("er").model is None  # the built-in variants keep their compiled loop
    assert run_of("er").loop == "compiled"


def test_plan_identifies_during_each_exploration_episode_and_the_next_training_follows_it():
    run = run_of("plan", profile=REALISTIC).run()
    log = run.model.log
    assert [e["episode"] for e in log] == [1, 3]
    assert all(e["identified"] for e in log)
    assert log[0]["transitions"] == 160  # the episodes before exploration episode 1
    assert log[1]["transitions"] == 160 + 80 + 160
    fitted = log[-1]["model"]
    assert fitted["latency_steps"] == 1
    assert fitted["gravity"] == pytest.approx(REALISTIC.gravity, rel=0.05)
    # episode 0 follows the learner, 2 and 4 the plan: near the target within the episode
    returns = [r.ret for r in run.records]
    assert returns[2] > 0.25 * returns[0] and returns[4] > 0.25 * returns[0]
    assert run.model.controller.profile.latency_steps == 1


def test_the_learner_learns_off_policy_from_the_planned_steps():
    run = run_of("plan")
    for _ in range(2):
        run.run_episode()
    theta = run.learner.weights()["theta"].copy()
    run.run_episode()  # follows the plan; the actor is updated from its steps
    assert not np.array_equal(theta, run.learner.weights()["theta"])


def test_too_little_data_follows_the_learner_and_says_why():
    tiny = SchemeParams(n_episodes=4, train_steps=8, explore_steps=4)
    base = run_of("base", tiny).run()
    run = run_of("plan", tiny).run()
    assert [e["identified"] for e in run.model.log] == [False, False]
    assert "shorter than" in run.model.log[0]["reason"]
    assert run.model.log[0]["kept"] == "no model yet"
    assert run.model.controller is None
    (note,) = run.model.notes()
    assert note.startswith("no model could be identified in exploration episode(s) 1, 3 (")
    # it followed its learner: a base run's training episodes, step for step
    assert [r.ret for r in run.records][::2] == [r.ret for r in base.records][::2]


def test_dyna_trains_on_the_identified_model_after_each_exploration_episode():
    base, dyna = run_of("base"), run_of("dyna")
    for _ in range(2):
        base.run_episode()
        dyna.run_episode()
    assert dyna.model.log[0]["identified"] and dyna.model.log[0]["dyna_steps"] == 2000
    assert not np.array_equal(base.learner.weights()["theta"], dyna.learner.weights()["theta"])


@pytest.mark.parametrize("variant", ["plan", "dyna"])
def test_a_checkpoint_continues_bit_for_bit(tmp_path, variant):
    straight = run_of(variant, profile=REALISTIC).run()
    first = run_of(variant, profile=REALISTIC)
    for _ in range(3):  # past exploration episode 1's model and the training episode after it
        first.run_episode()
    save_checkpoint(tmp_path / "c.ckpt", first.get_state(), {"label": "x"})
    state, _ = load_checkpoint(tmp_path / "c.ckpt")
    resumed = run_of(variant, profile=REALISTIC)
    resumed.set_state(state)
    resumed.run()
    assert [r.row() for r in resumed.records] == [r.row() for r in straight.records]
    for name, w in straight.learner.weights().items():
        np.testing.assert_array_equal(resumed.learner.weights()[name], w)
    assert _untimed(resumed.model.log) == _untimed(straight.model.log)
    assert resumed.model.changes == straight.model.changes


TIMES = ("seconds", "waited_after_episode_s", "plan_seconds", "dyna_seconds")


def _untimed(log: list[dict]) -> list[dict]:
    """A model log without its times (which differ from run to run; the models may not)."""
    return [{k: v for k, v in entry.items() if k not in TIMES} for entry in log]


def test_an_exploration_episode_stopped_part_way_leaves_no_identification_running():
    run = run_of("plan")
    run.run_episode()
    polls = iter(range(10**6))
    run.should_stop = lambda: next(polls) >= 5  # Ctrl-C at step 5 of exploration episode 1
    with pytest.raises(EpisodeAborted):
        run.run_episode()
    assert run.model._job is None and run.episode == 1 and run.model.log == []
    assert not [t for t in threading.enumerate() if t.name.startswith("plan-")]


def test_a_checkpoint_without_its_model_is_refused():
    state = run_of("base").get_state()
    with pytest.raises(KeyError, match="no plan model"):
        run_of("plan").set_state(state)


# --------------------------------------------------------------------------------------
# from the command line, on every rig
# --------------------------------------------------------------------------------------
SMALL = "[scheme]\nn_episodes = 5\ntrain_steps = 160\nexplore_steps = 80\n"


@pytest.fixture
def config(tmp_path: Path) -> Path:
    path = tmp_path / "small.toml"
    path.write_text(SMALL)
    return path


def _check_plan_run(out: Path, label: str) -> None:
    doc = json.loads((out / "plans" / f"{label}.json").read_text())
    assert doc["variant"] == "plan" and doc["model_episode"] == 3
    assert [e["identified"] for e in doc["log"]] == [True, True]
    control = subprocess.run(cli_argv("control-test", str(out)), capture_output=True, text=True)
    assert control.returncode == 0, control.stderr
    assert "A2C plan" in control.stdout
    result = json.loads((out / "control_test.json").read_text())
    combined = result["a2c/plan"]["seeds"]["0"]["combined"]
    assert combined > -9.0  # the planned controller, not the 5-episode learner (about -50)


def test_plan_trains_on_the_simulator_and_the_control_test_deploys_the_plan(tmp_path, config):
    out = tmp_path / "run"
    args = ("train", "--config", str(config), "--algo", "a2c", "--variant", "plan")
    proc = subprocess.run(
        cli_argv(*args, "--seeds", "0", "--model", "realistic", "--out", str(out)),
        capture_output=True,
        text=True,
    )
    assert proc.returncode == 0, proc.stderr
    _check_plan_run(out, "a2c-plan-seed0")


@pytest.mark.skipif(sys.platform != "linux", reason="the virtual rig needs a Linux pty")
def test_plan_trains_over_the_stepped_virtual_rig(tmp_path, config):
    rig = VirtualRigProcess()
    out = tmp_path / "run"
    try:
        proc = subprocess.run(
            cli_argv("train", "--config", str(config), "--algo", "a2c", "--variant", "plan",
                     "--seeds", "0", "--model", "realistic", "--rig", f"serial:{rig.path}",
                     "--out", str(out)),
            capture_output=True, text=True, timeout=300,
        )  # fmt: skip
    finally:
        rig.stop()
    assert proc.returncode == 0, proc.stderr
    steps = pq.read_table(out / "steps.parquet").to_pydict()  # on by default on a rig
    assert len(steps["step"]) == 3 * 160 + 2 * 80
    _check_plan_run(out, "a2c-plan-seed0")


TRAIN = ("train", "--algo", "a2c", "--variant", "plan,dyna", "--seeds", "0", "--jobs", "1")
TRAIN += ("--episodes", "7", "--checkpoint-every", "1")


def _read(out: Path):
    table = pq.read_table(out / "episodes.parquet").to_pydict()
    weights = {p.name: dict(np.load(p)) for p in sorted((out / "weights").glob("*.npz"))}
    plans = {p.name: json.loads(p.read_text()) for p in sorted((out / "plans").glob("*.json"))}
    for doc in plans.values():
        doc["log"] = _untimed(doc["log"])
    return table, weights, plans


def test_killed_then_resumed_is_bit_identical(tmp_path, config):
    ref = tmp_path / "ref"
    args = (*TRAIN, "--config", str(config))
    subprocess.run(cli_argv(*args, "--out", str(ref)), check=True, capture_output=True)
    rnd = random.Random(os.getpid())
    for attempt in range(5):
        out = tmp_path / f"killed{attempt}"
        proc = subprocess.Popen(
            cli_argv(*args, "--out", str(out)), stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL
        )
        deadline = time.monotonic() + 300
        while time.monotonic() < deadline:  # past the first checkpoint that holds a model
            ckpts = list((out / "checkpoints").glob("*.ckpt"))
            if any(load_checkpoint(p)[0]["episode"] >= 2 for p in _readable(ckpts)):
                break
            time.sleep(0.05)
        time.sleep(rnd.uniform(0.0, 2.0))
        proc.send_signal(signal.SIGKILL)
        proc.wait()
        if proc.returncode == -signal.SIGKILL and not (out / "metrics.json").exists():
            break
    else:
        pytest.fail("the trainer finished before it could be killed five times over")
    resumed = subprocess.run(cli_argv("train", "--resume", str(out)), capture_output=True)
    assert resumed.returncode == 0, resumed.stderr
    (t_ref, w_ref, p_ref), (t_res, w_res, p_res) = _read(ref), _read(out)
    assert t_res == t_ref
    assert p_res == p_ref and len(p_ref) == 2
    assert w_res.keys() == w_ref.keys() and len(w_ref) == 2
    for name in w_ref:
        for key in w_ref[name]:
            np.testing.assert_array_equal(w_res[name][key], w_ref[name][key])


def _readable(paths):
    out = []
    for p in paths:
        try:
            load_checkpoint(p)
        except Exception:  # noqa: BLE001 (one being written: try again)
            continue
        out.append(p)
    return out
