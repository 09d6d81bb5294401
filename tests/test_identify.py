"""``airsled identify`` (docs/identify.md): a rig profile fitted to a run's own step logs.

The runs here are of the realistic model under profiles the fit is never told (it starts from
the default profile); it must recover each value within the interval it states, the thrust and
gravity within 3 % and the latency exactly."""

from __future__ import annotations

import dataclasses
import subprocess
from pathlib import Path

import numpy as np
import pyarrow as pa
import pytest

from airsled.config import RunConfig, load_profile, save_config, save_profile
from airsled.experiments import rundir, steplog
from airsled.experiments.runner import execute
from airsled.identify import IdentifyError, identify_profile
from airsled.identify.predict import prediction_errors
from airsled.params import RigProfile, SchemeParams
from clitools import cli_argv

DEFAULT = RigProfile(model="realistic")
#: stronger thrust, a lighter incline, stronger wires, livelier ends; latency 1
CASE_A = DEFAULT.replace(thrust_a_max=1.0, gravity=0.45, wire_accel=0.25, rig_restitution=0.7)
#: a sharper thrust curve, a steeper incline, narrow weak wires, dead ends; no latency
CASE_B = DEFAULT.replace(
    thrust_tau=30.0,
    gravity=0.6,
    wire_zone=0.15,
    wire_accel=0.1,
    rig_restitution=0.35,
    latency_steps=0,
)


def _logged_run(
    out: Path, profile: RigProfile, episodes: int = 10, seed: int = 0, steps: int = 400
) -> Path:
    """A run directory of one learner, ``episodes`` episodes on ``profile``, with step logs."""
    scheme = SchemeParams(n_episodes=episodes, train_steps=steps)
    config = RunConfig(seeds=(seed,), scheme=scheme, rig=profile)
    out.mkdir(parents=True)
    save_config(config, out / "config.toml")
    runs = execute(config, out, steps=True)
    rundir.write_results(out, config, runs, steps=True)
    return out


@pytest.fixture(scope="module")
def case_a(tmp_path_factory) -> tuple[Path, object]:
    out = _logged_run(tmp_path_factory.mktemp("a") / "run", CASE_A)
    return out, identify_profile(steplog.read_steps(out), DEFAULT)


def _check_recovered(result, truth: RigProfile) -> None:
    for e in result.estimates.values():
        true = getattr(truth, e.field)
        assert e.low <= true <= e.high, (e.field, e.value, (e.low, e.high), true)
        assert not e.held
    for name in ("thrust_a_max", "thrust_tau", "gravity"):
        est = result.estimates[name]
        assert abs(est.value / getattr(truth, name) - 1) < 0.03, name
    assert result.profile.latency_steps == truth.latency_steps
    # the thrust curve over the action set (a(m) - G, what moves the sled) within 3 %
    motors = np.asarray(truth.motor_values[1:])

    def net(p: RigProfile) -> np.ndarray:
        return p.thrust_a_max * (1 - np.exp(-motors / p.thrust_tau))

    assert np.max(np.abs(net(result.profile) / net(truth) - 1)) < 0.03


def test_a_changed_rig_is_recovered_within_the_stated_intervals(case_a):
    _, result = case_a
    _check_recovered(result, CASE_A)
    assert result.estimates["latency_steps"].note.startswith("100.0%")


def test_a_rig_without_latency_and_with_other_wires_is_recovered(tmp_path):
    out = _logged_run(tmp_path / "run", CASE_B)
    result = identify_profile(steplog.read_steps(out), DEFAULT)
    _check_recovered(result, CASE_B)


def test_the_ideal_model_is_fitted_without_latency_wires_or_sensor(tmp_path):
    truth = RigProfile(thrust_a_max=0.9, gravity=0.5, restitution=0.8)
    out = _logged_run(tmp_path / "run", truth)
    result = identify_profile(steplog.read_steps(out), RigProfile())
    assert set(result.estimates) == {"thrust_a_max", "thrust_tau", "gravity", "restitution"}
    for e in result.estimates.values():  # exact measurements: far tighter than 3 %
        assert abs(e.value / getattr(truth, e.field) - 1) < 0.01, e.field
    assert result.profile.restitution == pytest.approx(truth.restitution, rel=0.01)


def test_the_identified_profile_predicts_held_out_episodes_better_than_the_default(
    tmp_path, case_a
):
    out, _ = case_a
    episodes = identify_profile(steplog.read_steps(out), DEFAULT, n_boot=0).episodes
    train, held = episodes[:8], episodes[8:]
    from airsled.identify.predict import _columns

    fitted = identify_profile(_columns(train), DEFAULT, n_boot=0).profile
    ours = prediction_errors(held, fitted)
    default = prediction_errors(held, DEFAULT)
    assert ours.horizons == (1, 2, 5, 10, 20)
    assert (ours.rmse[2:] < default.rmse[2:]).all()  # 5 steps and beyond: the dynamics tell


def test_fix_holds_a_value_at_the_base_profile(case_a):
    out, _ = case_a
    result = identify_profile(steplog.read_steps(out), DEFAULT, fix=("restitution",), n_boot=0)
    assert result.estimates["restitution"].held
    assert result.profile.rig_restitution == DEFAULT.rig_restitution


def test_logs_too_short_name_the_value_and_the_episodes_needed(tmp_path):
    out = _logged_run(tmp_path / "run", CASE_A, episodes=1, steps=60)  # 3 s of the rig
    with pytest.raises(IdentifyError, match=r"too short to identify .* episodes are needed"):
        identify_profile(steplog.read_steps(out), DEFAULT)
    held = identify_profile(steplog.read_steps(out), DEFAULT, short_data="hold", n_boot=0)
    assert any(e.held and "not identified" in e.note for e in held.estimates.values())


def test_a_log_of_no_motion_does_not_pass_for_a_fit():
    n = 400
    rng = np.random.default_rng(0)
    table = {
        "episode": np.zeros(n, dtype=int),
        "step": np.arange(n),
        "action": rng.integers(0, 11, n),
        "x": np.full(n, 0.6),
        "x_next": np.full(n, 0.6),  # a sled that never moves whatever the motor does
    }
    with pytest.raises(IdentifyError):
        identify_profile(table, DEFAULT, n_boot=0)


def test_a_damaged_log_is_refused():
    table = pa.table(
        {"episode": [0, 0, 0], "step": [0, 2, 3], "action": [1, 2, 3], "x": [0.1] * 3,
         "x_next": [0.1] * 3}
    )  # fmt: skip
    with pytest.raises(IdentifyError, match="a step is missing"):
        identify_profile(table, DEFAULT)


# ----------------------------------------------------------------------------- the command
def _cli(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run(cli_argv(*args), capture_output=True, text=True, timeout=600)


def _one_line_error(proc: subprocess.CompletedProcess, *words: str) -> None:
    assert proc.returncode == 2, proc.stderr
    assert proc.stderr.count("\n") == 1 and "Traceback" not in proc.stderr, proc.stderr
    for w in words:
        assert w in proc.stderr, proc.stderr


def test_identify_writes_a_profile_train_takes_and_its_figures(tmp_path, case_a):
    run, _ = case_a
    profile = tmp_path / "rig.toml"
    proc = _cli("identify", str(run), "--out", str(profile), "--folds", "2", "--bootstrap", "500")
    assert proc.returncode == 0, proc.stderr
    assert "thrust_a_max" in proc.stdout and "held-out prediction" in proc.stdout
    fitted = load_profile(profile)
    assert fitted.thrust_a_max == pytest.approx(CASE_A.thrust_a_max, rel=0.03)
    report = tmp_path / "rig-identify"
    for name in ("residuals.png", "prediction.png", "identify.json"):
        assert (report / name).stat().st_size > 0
    # --rig-profile takes it
    trained = _cli(
        "train", "--rig-profile", str(profile), "--episodes", "2", "--seeds", "0", "--out",
        str(tmp_path / "again"),
    )  # fmt: skip
    assert trained.returncode == 0, trained.stderr
    # never overwritten without --overwrite: the profile and its report stay as they are
    before = profile.read_bytes()
    again = _cli("identify", str(run), "--out", str(profile), "--folds", "0")
    _one_line_error(again, "exists", "--overwrite")
    assert profile.read_bytes() == before


def test_identify_refuses_a_run_without_step_logs_and_says_which_command_writes_them(tmp_path):
    out = tmp_path / "run"
    config = RunConfig(seeds=(0,), scheme=SchemeParams(n_episodes=2))
    out.mkdir()
    save_config(config, out / "config.toml")
    rundir.write_results(out, config, execute(config, out))
    proc = _cli("identify", str(out), "--out", str(tmp_path / "rig.toml"))
    _one_line_error(proc, "no step logs", "airsled train --steps")
    assert not (tmp_path / "rig.toml").exists() and not (tmp_path / "rig-identify").exists()


def test_identify_refuses_logs_too_short_with_the_episodes_needed(tmp_path):
    run = _logged_run(tmp_path / "run", CASE_A, episodes=1, steps=60)
    proc = _cli("identify", str(run), "--out", str(tmp_path / "rig.toml"))
    _one_line_error(proc, "too short to identify", "episodes are needed")
    assert not (tmp_path / "rig.toml").exists() and not (tmp_path / "rig-identify").exists()


def test_identify_checks_its_arguments_before_anything_runs(tmp_path):
    base = tmp_path / "base.toml"
    save_profile(dataclasses.replace(DEFAULT), base)
    for args, words in (
        (("identify", str(tmp_path / "nope"), "--out", str(tmp_path / "r.toml")), ["no such"]),
        (("identify", str(tmp_path), "--out", str(tmp_path / "r.txt")), [".toml"]),
        (("identify", str(tmp_path), "--out", str(base)), ["exists", "--overwrite"]),
        (("identify", str(tmp_path), "--out", str(tmp_path / "r.toml"), "--latency", "2"),
         ["--latency"]),
    ):  # fmt: skip
        _one_line_error(_cli(*args), *words)
