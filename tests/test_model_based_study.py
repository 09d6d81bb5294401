"""``airsled model-based`` (docs/model_based.md): the study of *plan*, *Dyna*, PID and LQR beside
the paper's model-free variants, and the track's ripple, a force no rig profile can represent.

The quick study runs end to end through the command line; bad input is refused in one line
with exit code 2 and nothing written; the ripple, off, leaves the simulator bit for bit as it
is, and, on, changes the dynamics in a way the identified model cannot follow."""

from __future__ import annotations

import contextlib
import csv
import io
import json
import math
from pathlib import Path

import numpy as np
import pytest

from airsled.params import AgentParams, RigProfile, SchemeParams
from airsled.rig.simulated import SimulatedRig
from airsled.scheme import Run
from airsled.studies.model_based.ripple import OFF, STUDY_RIPPLE, RippleRig, control_test_on
from clitools import exit_code

QUICK = ("--quick", "--n-seeds", "2", "--cases", "ideal", "--episodes", "5",
         "--plan-episodes", "3", "--jobs", "1")  # fmt: skip


def run_quietly(*args: str) -> tuple[int, str, str]:
    stdout, stderr = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(stdout), contextlib.redirect_stderr(stderr):
        code = exit_code(*args)
    return code, stdout.getvalue(), stderr.getvalue()


@pytest.fixture(scope="module")
def quick(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, str, str]:
    """The quick study on the ideal model: 2 seeds, plan and Dyna 3 episodes, the nine 5."""
    out = tmp_path_factory.mktemp("model-based") / "quick"
    code, stdout, stderr = run_quietly("model-based", "--out", str(out), *QUICK)
    assert code == 0, stderr
    return out, stdout, stderr


# ----------------------------------------------------------------------------- the quick study
def test_the_quick_study_writes_its_report_runs_and_learning_curves(quick) -> None:
    out, stdout, stderr = quick
    for name in ("STUDY.md", "study.json", "runs.csv", "runs.jsonl",
                 "figures/learning_curves.png"):  # fmt: skip
        assert (out / name).is_file(), name
    text = (out / "STUDY.md").read_text()
    assert "A --quick run" in text
    assert "*plan* (A2C)" in text and "PID tuned on *plan*'s last model" in text
    assert "airsled model-based: 22 runs, estimated" in stderr  # the estimate comes first
    assert "ideal: plan" in stdout and "wrote" in stdout


def test_every_run_is_a_row_and_every_variant_has_a_median_ci_and_a_curve(quick) -> None:
    out = quick[0]
    rows = list(csv.DictReader((out / "runs.csv").open()))
    assert len(rows) == 2 * (2 + 9)  # two seeds of plan, Dyna and the paper's nine
    plan = [r for r in rows if r["variant"] == "plan"]
    assert all(r["pid"] and r["lqr"] for r in plan)  # tuned on each plan run's last model
    doc = json.loads((out / "study.json").read_text())
    ideal = doc["summary"]["ideal"]
    for key in ("a2c-plan", "a2c-dyna", "a2c-base", "ppo-er", "pid-on-plan", "lqr-on-plan"):
        row = ideal[key]
        assert row["low"] <= row["median"] <= row["high"], key
    # the control test before the first episode, after exploration episode 1, at the end
    assert ideal["a2c-plan"]["curve"]["episodes"] == [0, 2, 3]
    assert ideal["a2c-base"]["curve"]["episodes"] == [0, 2, 4, 5]
    # the plan on its first model, from one training episode, is near the ceiling -5.165
    assert ideal["a2c-plan"]["median"] > 1.2 * -5.165


# ----------------------------------------------------------------------------- bad input
@pytest.mark.parametrize(
    "args, says",
    [
        (("--cases", "ideal,moon"), "--cases"),
        (("--plan-episodes", "1"), "--plan-episodes must be >= 2"),
        (("--seeds", "0"), "--seeds must give at least 2"),
        (("--ripple-amplitude", "-1"), "ripple amplitude"),
        (("--ripple-amplitude", "0"), "ripple"),
        (("--episodes", "2"), "--episodes must be >= 5"),
    ],
)
def test_bad_input_is_one_line_exit_2_and_nothing_written(
    tmp_path: Path, args: tuple[str, ...], says: str
) -> None:
    out = tmp_path / "mb"
    code, _, stderr = run_quietly("model-based", "--out", str(out), *args)
    assert code == 2
    assert len(stderr.strip().splitlines()) == 1 and says in stderr, stderr
    assert "Traceback" not in stderr
    assert not out.exists() and list(tmp_path.iterdir()) == []


def test_an_existing_out_is_refused_without_overwrite(tmp_path: Path) -> None:
    out = tmp_path / "mb"
    out.mkdir()
    (out / "notes.txt").write_text("mine")
    code, _, stderr = run_quietly("model-based", "--out", str(out), *QUICK)
    assert code == 2 and len(stderr.strip().splitlines()) == 1, stderr
    assert [p.name for p in out.iterdir()] == ["notes.txt"]
    assert (out / "notes.txt").read_text() == "mine"


# ----------------------------------------------------------------------------- the ripple
def ripple_run(
    model: str, ripple, variant: str = "base", episodes: int = 4, record: bool = False
) -> Run:
    profile = RigProfile(model=model)
    scheme = SchemeParams(n_episodes=episodes)
    rng = np.random.Generator(np.random.PCG64(np.random.SeedSequence(3).spawn(2)[1]))
    rig = RippleRig(profile, ripple, rng, scheme.start_x)
    return Run(
        "a2c", variant, "stochastic", 3, AgentParams(), scheme, profile, rig=rig,
        record_trajectories=record,
    ).run()  # fmt: skip


@pytest.mark.parametrize("model", ["ideal", "realistic"])
def test_the_ripple_off_leaves_a_run_bit_for_bit_as_the_simulators(model: str) -> None:
    """Off (amplitude 0), the rig is the simulator: the same returns, weights and rig state as
    ``airsled train`` gives (every existing result stays as it is)."""
    plain = Run("a2c", "base", "stochastic", 3, AgentParams(), SchemeParams(n_episodes=4),
                RigProfile(model=model)).run()  # fmt: skip
    off = ripple_run(model, OFF)
    assert [r.ret for r in off.records] == [r.ret for r in plain.records]
    for name, w in plain.weights().items():
        assert np.array_equal(off.weights()[name], w), name
    assert np.array_equal(off.rig.get_state()["state"], plain.rig.state)


@pytest.mark.parametrize("model", ["ideal", "realistic"])
def test_the_control_test_on_the_ripple_rig_off_is_the_papers_control_test(model: str) -> None:
    from airsled.control import plan_controller
    from airsled.experiments.control import control_test_policy
    from airsled.model_based.plan import DeployedPlan

    profile = RigProfile(model=model)
    learner = ripple_run(model, OFF).learner
    assert (
        control_test_on(learner, profile, OFF) == control_test_policy(learner, profile)["combined"]
    )
    controller = plan_controller(profile, "lqr")
    expected = control_test_policy(DeployedPlan(controller), profile)["combined"]
    assert control_test_on(controller, profile, OFF) == expected


def test_the_ripple_on_adds_its_acceleration_to_eq_10() -> None:
    """On the ideal model without thrust noise, one step from (x, v) with the ripple differs
    from the simulator's by a_ripple(x)·dt in velocity and a_ripple(x)·dt²/2 in position."""
    profile = RigProfile(thrust_noise="none")
    for x in (0.3, 0.55, 0.6, 0.9):
        sim = SimulatedRig(profile, np.random.default_rng(0), start_x=x)
        rippled = RippleRig(profile, STUDY_RIPPLE, np.random.default_rng(0), start_x=x)
        x1, v1 = sim.step(5)
        x2, v2 = rippled.step(5)
        a = STUDY_RIPPLE.accel(x)
        assert abs(a) > 0.01
        assert v2 - v1 == pytest.approx(a * profile.dt, abs=1e-12)
        assert x2 - x1 == pytest.approx(0.5 * a * profile.dt**2, abs=1e-12)


def _acceleration_residual_slope(ripple) -> float:
    """Fit the ideal model to a run's steps on a rig with ``ripple`` (as a plan run does), and
    regress what the fitted model leaves unexplained, (v' − v)/dt − (a(m) − G), on
    sin(2π x / λ): the ripple's amplitude if the fit cannot represent it, 0 if it could."""
    from airsled.identify import identify_profile

    profile = RigProfile()
    run = ripple_run("ideal", ripple, variant="base", episodes=6, record=True)
    rows = []
    for e, rec in enumerate(run.records):
        t = rec.trajectory
        rows.append((np.full(len(t), e), np.arange(len(t)), t))
    columns = {
        "episode": np.concatenate([r[0] for r in rows]),
        "step": np.concatenate([r[1] for r in rows]),
        "action": np.concatenate([r[2][:, 2] for r in rows]),
        "x": np.concatenate([r[2][:, 0] for r in rows]),
        "v": np.concatenate([r[2][:, 1] for r in rows]),
        "x_next": np.concatenate([r[2][:, 5] for r in rows]),
        "v_next": np.concatenate([r[2][:, 6] for r in rows]),
    }
    fitted = identify_profile(columns, profile, n_boot=0, short_data="hold").profile
    x, v, v2 = columns["x"], columns["v"], columns["v_next"]
    motors = np.asarray(fitted.motor_values)[columns["action"].astype(int)]
    predicted = np.array([fitted.thrust(m) for m in motors]) - fitted.gravity
    residual = (v2 - v) / profile.dt - predicted
    inside = (x > 0.05) & (x < profile.track_length - 0.05) & (np.abs(v2) < 0.95)  # no ends
    basis = np.sin(2 * math.pi * x[inside] / STUDY_RIPPLE.wavelength)
    design = np.column_stack([basis, np.ones_like(basis)])
    slope, _ = np.linalg.lstsq(design, residual[inside], rcond=None)[0]
    return float(slope)


def test_the_identified_model_cannot_represent_the_ripple() -> None:
    """What the fit leaves unexplained follows the ripple (its slope on sin(2π x/λ) is most of
    the amplitude) with the ripple on, and does not without it: no rig profile has the force."""
    on = _acceleration_residual_slope(STUDY_RIPPLE)
    off = _acceleration_residual_slope(OFF)
    assert on > 0.6 * STUDY_RIPPLE.amplitude, on
    assert abs(off) < 0.2 * STUDY_RIPPLE.amplitude, off
