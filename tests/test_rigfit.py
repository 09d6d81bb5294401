"""``airsled rig-fit``: the 5-seed Table 2 statistics, the fit recovering a known parameter from a
synthetic Table 2, the command end to end (the profile it writes is accepted by train and
reproduce), and bad input."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from airsled.config import ConfigError, load_profile
from airsled.studies.rigfit import study as rf
from clitools import run_cli

ROOT = Path(__file__).resolve().parents[1]


# ------------------------------------------------------------------ statistics
def test_seed_subsets_enumerate_or_draw():
    assert rf.seed_subsets(7).shape == (math.comb(7, 5), 5)
    assert rf.seed_subsets(3).shape == (1, 3)
    drawn = rf.seed_subsets(20, limit=50)
    assert drawn.shape == (50, 5)
    assert all(len(set(row)) == 5 for row in drawn.tolist())


def test_table2_stats_on_constructed_returns():
    # 6 seeds, 4 tests; every variant the same: seed s returns s at test 2, -10 elsewhere
    n, t = 6, 4
    one = np.full((n, t), -10.0)
    one[:, 2] = np.arange(n)
    returns = np.stack([one] * 9)
    stats = rf.table2_stats(returns)
    subsets = rf.seed_subsets(n)
    expected = np.mean([np.arange(n)[s].mean() for s in subsets])
    np.testing.assert_allclose(stats.expected, expected)
    np.testing.assert_allclose(stats.full, np.arange(n).mean())
    assert stats.spread[0] > 0
    # the base peaks at test 2; a copy of the base never *surpasses* it: TTBM = never (= t)
    assert stats.ttbm[0] == 2 and stats.ttbm[1] == t
    # a variant that beats the base's max from test 1 on has TTBM 1
    better = returns.copy()
    better[1, :, 1:] = 100.0
    assert rf.table2_stats(better).ttbm[1] == 1


def test_paired_delta_ci_sees_a_shift_and_no_shift():
    rng = np.random.default_rng(0)
    base = rng.normal(-20, 3, (9, 12, 6))
    point, low, high = rf.paired_delta_ci(base, base + 5.0, n_boot=100)
    np.testing.assert_allclose(point, 5.0)
    assert np.all(low <= 5.0 + 1e-9) and np.all(high >= 5.0 - 1e-9)
    point, low, high = rf.paired_delta_ci(base, base, n_boot=100)
    np.testing.assert_allclose(point, 0.0)


# ------------------------------------------------------------------ the fit
def test_fit_recovers_a_known_wire_accel_from_a_synthetic_table2():
    """A fake 'paper' Table 2 made by the model at wire_accel = 0.07 on seeds 0-3; the fit over
    a grid that does not contain 0.07 finds it within less than the grid's step."""
    setting = rf.build_setting(rf.Options(episodes=21))
    evaluator = rf.Evaluator(setting, jobs=2)
    seeds = tuple(range(4))
    truth = 0.07
    target = rf.table2_stats(
        evaluator.returns(setting.profile.replace(wire_accel=truth), seeds)
    ).expected
    result = rf.fit(
        evaluator,
        setting.profile,
        {"wire_accel": (0.0, 0.05, 0.1, 0.15, 0.2)},
        target,
        grid_seeds=seeds,
        seeds=seeds,
        n_boot=50,
    )
    assert abs(result.best.values["wire_accel"] - truth) < 0.03
    assert result.degree == 2
    assert result.profile.wire_accel == result.best.values["wire_accel"]
    lo, hi = result.intervals["wire_accel"]
    assert 0.0 <= lo <= hi <= 0.2


# ------------------------------------------------------------------ options
def test_parse_set_and_fit():
    assert rf.parse_set("rig.track_ends=bounce") == ("rig", "track_ends", "bounce")
    assert rf.parse_set("track_ends=bounce") == ("rig", "track_ends", "bounce")  # deprecated
    assert rf.parse_set("rig.restitution=0.5") == ("rig", "restitution", 0.5)
    assert rf.parse_set("agent.replay_critic=true") == ("agent", "replay_critic", True)
    assert rf.parse_fit("wire_accel=0,0.2,0.4") == ("wire_accel", (0, 0.2, 0.4))
    for bad in ("wire_accel", "=1", "x.y=1"):
        with pytest.raises(ConfigError):
            rf.parse_set(bad)
    for bad in ("wire_accel=", "wire_accel=a,b", "wire_accel=1,1"):
        with pytest.raises(ConfigError):
            rf.parse_fit(bad)


def test_readings_reach_the_setting():
    setting = rf.build_setting(
        rf.Options(
            settings=(
                ("rig.sensor_noise_std", 0.01),
                ("agent.replay_critic", True),
                ("scheme.start_x", 0.3),
            )
        )
    )
    assert setting.profile.sensor_noise_std == 0.01 and setting.profile.model == "realistic"
    assert setting.agent.replay_critic is True
    assert setting.agent.alpha == setting.agent.alpha_rig
    assert setting.scheme.start_x == 0.3
    assert setting.readings["agent.replay_critic"] is True


def test_sensitivity_plan_follows_the_profile():
    from dataclasses import fields

    from airsled.params import RigProfile

    profile = RigProfile(model="realistic")
    plan, skipped = rf.sensitivity_plan(profile)
    assert ("latency_steps", 0) in plan and ("wire_accel", 0.0) in plan
    assert all(value != getattr(profile, name) for name, value in plan)
    names = {f.name for f in fields(RigProfile)}
    if "velocity_estimate" in names:  # every other choice of a named option
        assert ("velocity_estimate", "true") in plan
    else:
        assert "velocity_estimate" in skipped
    if "track_ends" in names:  # the rig's restitution only matters under the bounce
        assert "rig_restitution" not in {n for n, _ in plan} or profile.track_ends == "bounce"
        bounce, _ = rf.sensitivity_plan(profile.replace(track_ends="bounce"))
        assert ("rig_restitution", 1.0) in bounce
    # a profile whose own value is an alternative is not run twice
    plan, _ = rf.sensitivity_plan(profile.replace(wire_accel=0.45))
    assert ("wire_accel", 0.45) not in plan


# ------------------------------------------------------------------ the command
def test_rig_fit_quick_end_to_end(tmp_path, capsys):
    out = tmp_path / "fit"
    code, stdout, _ = run_cli(capsys, "rig-fit", "--out", str(out), "--quick", "--jobs", "2")
    assert code == 0, stdout
    assert "NOT MEASURED" in stdout
    for name in (
        "RIGFIT.md",
        "rigfit.toml",
        "fit.json",
        "paper-rig-fitted.toml",
        "tables/sensitivity.csv",
        "tables/fit_grid.csv",
        "tables/table2.csv",
        "figures/sensitivity.png",
        "figures/fit.png",
    ):
        assert (out / name).exists(), name
    report = (out / "RIGFIT.md").read_text()
    assert "FITTED TO THE PAPER'S PUBLISHED RESULTS, NOT MEASURED" in report
    assert "Reduced run" in report
    doc = json.loads((out / "fit.json").read_text())
    profile = load_profile(out / "paper-rig-fitted.toml")
    assert profile.wire_accel == doc["fit"]["values"]["wire_accel"]
    assert "airsled rig-fit --out" in (out / "paper-rig-fitted.toml").read_text()
    assert len(doc["sensitivity"]) >= 9  # five parameters, nine alternative values
    # the profile is accepted by train and by reproduce
    run = tmp_path / "run"
    code, _, err = run_cli(
        capsys,
        "train",
        "--rig-profile",
        str(out / "paper-rig-fitted.toml"),
        "--model",
        "realistic",
        "--episodes",
        "5",
        "--seeds",
        "0",
        "--out",
        str(run),
    )
    assert code == 0, err
    assert f"wire_accel = {profile.wire_accel}" in (run / "config.toml").read_text()
    from airsled.studies.reproduce import study as rp

    studies = rp.plan_studies(rp.Options(quick=True, rig_profile=out / "paper-rig-fitted.toml"))
    rig = next(s for s in studies if s.name == "rig")
    assert rig.config.rig.wire_accel == profile.wire_accel
    # an existing DIR is kept without --overwrite, replaced with it
    code, _, err = run_cli(capsys, "rig-fit", "--out", str(out), "--quick")
    assert code == 2 and "--overwrite" in err and len(err.strip().splitlines()) == 1


def test_checked_in_profile_is_accepted():
    path = ROOT / "configs" / "paper-rig-fitted.toml"
    profile = load_profile(path)
    assert "NOT MEASURED" in path.read_text() and "airsled rig-fit" in path.read_text()
    from airsled.studies.reproduce import study as rp

    rig = rp.plan_studies(rp.Options(quick=True, rig_profile=path))[-1]
    assert rig.config.rig.model == "realistic"
    assert rig.config.rig.wire_accel == profile.wire_accel


@pytest.mark.parametrize(
    "args, needle",
    [
        (["--set", "rig.nosuch=1"], "nosuch"),
        (["--set", "nosuch=1"], "nosuch"),
        (["--set", "rig.wire_zone=0.9"], "wire_zone"),
        (["--set", "rig.sensor_noise_std=loud"], "sensor_noise_std"),
        (["--set", "rig.model=ideal"], "realistic"),
        (["--fit", "wire_accel=a,b"], "--fit"),
        (["--fit", "thrust_noise=1,2"], "thrust_noise"),
        (["--fit", "latency_steps=0,2"], "latency_steps"),
        (["--fit", "latency_steps=0,0.5"], "integers"),
        (["--n-seeds", "1"], "--n-seeds"),
        (["--episodes", "2"], "--episodes"),
        (["--rig-profile", "/nonexistent/profile.toml"], "no such file"),
    ],
)
def test_bad_input_exits_2_with_one_line(tmp_path, capsys, args, needle):
    out = tmp_path / "fit"
    code, _, err = run_cli(capsys, "rig-fit", "--out", str(out), "--quick", *args)
    assert code == 2
    assert needle in err
    assert len(err.strip().splitlines()) == 1 and "Traceback" not in err
    assert not out.exists() and not list(tmp_path.iterdir())
