"""Every parameter has its unit's physical range, checked in one place before anything runs.

Found by a hostile pass: ``[scheme] start_x = -1`` gave a ``ValueError`` traceback, ``v_max = 0``,
``sensor_offset = 0`` and the realistic model's ``adc_bits = -1`` a ``ZeroDivisionError``, and
``thrust_sample_rate = 2^63`` (or the realistic model's ``dt = 1e308``, ``sensor_period`` or
``adc_period = 1e-300``) a step that never ended; a tune space ``[alpha] high = 1e308`` ran. Each
now stops with one line naming the parameter, its range and unit, and the value, exit code 2,
and nothing written: from a config file, ``--set``, a rig profile, a tune space, and a run
directory being read (``control-test``, ``--resume``).
"""

from __future__ import annotations

import math
import shutil
from dataclasses import fields
from pathlib import Path

import pytest

from airsled.params import (
    AgentParams,
    ParameterError,
    Range,
    RigProfile,
    SchemeParams,
    describe,
)
from clitools import run_cli

REPO = Path(__file__).resolve().parents[1]
CLASSES = (RigProfile, AgentParams, SchemeParams)


def _numeric(cls: type) -> list:
    return [f for f in fields(cls) if type(f.default) in (int, float)]


@pytest.mark.parametrize("cls", CLASSES, ids=lambda c: c.__name__)
def test_every_numeric_field_has_a_range_with_its_reason_around_its_default(cls):
    for f in _numeric(cls):
        bounds = f.metadata.get("range")
        assert isinstance(bounds, Range), f"{cls.__name__}.{f.name} has no range"
        assert bounds.contains(f.default) and bounds.why, f.name
        assert math.isfinite(bounds.low) and math.isfinite(bounds.high), f.name


def test_the_ranges_bound_the_work_of_one_step():
    """No accepted profile makes a step endless: the force samples averaged per step, and the
    sensor updates and ADC samples of the realistic model's step, are bounded."""
    rng = {f.name: f.metadata["range"] for f in _numeric(RigProfile)}
    longest = rng["dt"].high
    assert longest * rng["thrust_sample_rate"].high <= 1e6  # force samples per step
    assert longest / rng["sensor_period"].low <= 1e5  # sensor refreshes per step
    assert longest / rng["adc_period"].low <= 1e5  # ADC samples per step
    agent = {f.name: f.metadata["range"] for f in _numeric(AgentParams)}
    assert agent["ppo_epochs"].high <= 1000 and agent["fourier_order"].high <= 12


@pytest.mark.parametrize(
    "cls, name, value, shown",
    [
        (RigProfile, "v_max", 0.0, "v_max must be in (0, 100] m/s"),
        (RigProfile, "sensor_offset", 0.0, "sensor_offset must be in (0, 10] m"),
        (RigProfile, "adc_bits", -1, "adc_bits must be in [1, 24] bit"),
        (RigProfile, "thrust_sample_rate", 2.0**63, "thrust_sample_rate must be in (0, 100000]"),
        (RigProfile, "dt", 1e308, "dt must be in [0.001, 10] s"),
        (RigProfile, "sensor_period", 1e-300, "sensor_period must be in [0.0001, 10] s"),
        (RigProfile, "adc_period", 1e-300, "adc_period must be in [0.0001, 10] s"),
        (RigProfile, "host_average", 9, "host_average must be in [1, 8] pairs"),
        (AgentParams, "alpha", 1e308, "alpha must be in (0, 1000]"),
        (AgentParams, "ppo_epochs", 2**62, "ppo_epochs must be in [1, 1000] passes"),
        (SchemeParams, "start_x", -1.0, "start_x must be in [0, 100] m"),
        (SchemeParams, "start_x", 2**63, "start_x must be in [0, 100] m"),
        (SchemeParams, "replay_draws", 10**9, "replay_draws must be in [1, 10000] samples"),
    ],
)
def test_a_value_outside_its_range_names_field_unit_range_and_value(cls, name, value, shown):
    with pytest.raises(ParameterError) as err:
        cls(**{name: value})
    message = str(err.value)
    assert message.startswith(shown) and f"got {value!r}" in message and "\n" not in message


def test_nan_and_inf_still_say_finite():
    with pytest.raises(ParameterError, match="alpha must be a finite number, got nan"):
        AgentParams(alpha=math.nan)


def test_airsled_params_and_the_docs_show_every_range(capsys):
    code, stdout, _ = run_cli(capsys, "params", "--markdown")
    assert code == 0
    assert "| name | default | unit | range | source | meaning |" in stdout
    assert "| `dt` | 0.05 | s | [0.001, 10]: a control period between 1 ms and 10 s |" in stdout
    for cls in CLASSES:
        for row in describe(cls):
            assert row["range"], row["name"]  # a range, the choices, or true / false
    # docs/parameters.md is this output under its three-line heading
    docs = (REPO / "docs" / "parameters.md").read_text().splitlines()[3:]
    assert docs == stdout.splitlines(), "regenerate docs/parameters.md: airsled params --markdown"


# -- the command line: config files, --set, profiles, tune spaces, run directories --------------
CASES = [
    ("[scheme]\nstart_x = -1\n", "start_x must be in [0, 100] m"),
    ("[scheme]\nstart_x = 1e308\n", "start_x must be in [0, 100] m"),
    ("[scheme]\nstart_x = 9223372036854775808\n", "start_x must be in [0, 100] m"),
    ("[scheme]\nstart_x = 5.0\n", "start_x must lie on the track [0, track_length = 1.2] m"),
    ("[scheme]\nexplore_half_size = 12\n", "explore_half_size must be at most n_actions = 11"),
    ("[rig]\nv_max = 0\n", "v_max must be in (0, 100] m/s"),
    ("[rig]\nsensor_offset = 0\n", "sensor_offset must be in (0, 10] m"),
    ("model = 'realistic'\n[rig]\nadc_bits = -1\n", "adc_bits must be in [1, 24] bit"),
    ("[rig]\nthrust_sample_rate = 9223372036854775808\n", "thrust_sample_rate must be in"),
    ("model = 'realistic'\n[rig]\ndt = 1e308\n", "dt must be in [0.001, 10] s"),
    ("model = 'realistic'\n[rig]\nsensor_period = 1e-300\n", "sensor_period must be in"),
    ("model = 'realistic'\n[rig]\nadc_period = 1e-300\n", "adc_period must be in"),
]


@pytest.mark.parametrize("text, message", CASES)
def test_a_config_out_of_range_is_one_line_exit_2_and_nothing_written(
    tmp_path, capsys, text, message
):
    cfg = tmp_path / "c.toml"
    cfg.write_text(text)
    out = tmp_path / "run"
    code, _, err = run_cli(capsys, "train", "--config", str(cfg), "--seeds", "0", "--out", str(out))
    assert code == 2 and message in err and len(err.strip().splitlines()) == 1, err
    assert f"{cfg}: [" in err  # the file and its section
    assert not out.exists()


@pytest.mark.parametrize(
    "command, setting, message",
    [
        ("readings", "scheme.start_x=-1", "start_x must be in [0, 100] m"),
        ("readings", "rig.thrust_sample_rate=9223372036854775808", "thrust_sample_rate must be"),
        ("reproduce", "scheme.start_x=5", "start_x must lie on the track"),
        ("readings", "rig.adc_period=1e-300", "adc_period must be in [0.0001, 10] s"),
    ],
)
def test_a_set_out_of_range_is_one_line_exit_2(tmp_path, capsys, command, setting, message):
    out = tmp_path / "out"
    code, _, err = run_cli(capsys, command, "--set", setting, "--quick", "--out", str(out))
    assert code == 2 and message in err and len(err.strip().splitlines()) == 1, err
    assert not out.exists()


def test_a_rig_profile_out_of_range_is_one_line_exit_2(tmp_path, capsys):
    profile = tmp_path / "rig.toml"
    profile.write_text("[rig]\nsensor_offset = 0.0\n")
    out = tmp_path / "run"
    code, _, err = run_cli(capsys, "train", "--rig-profile", str(profile), "--out", str(out))
    assert code == 2 and f"{profile}: [rig] sensor_offset must be in (0, 10] m" in err
    assert not out.exists()


@pytest.mark.parametrize(
    "space, message",
    [
        ("[alpha]\nlow = 0.5\nhigh = 1e308\n", "[alpha]: high = 1e+308 is outside its domain"),
        ("[start_x]\nlow = -1.0\nhigh = 0.5\n", "[start_x]: low = -1.0 is outside its domain"),
        ("[start_x]\nlow = 0.0\nhigh = 5.0\n", "start_x must lie on the track"),
        ("[ppo_epochs]\nlow = 1\nhigh = 9223372036854775807\n", "ppo_epochs must be in [1, 1000]"),
    ],
)
def test_a_tune_space_outside_a_range_is_refused_before_any_trial(tmp_path, capsys, space, message):
    pytest.importorskip("optuna", reason="the tune extra is not installed")
    path = tmp_path / "space.toml"
    path.write_text(space)
    out = tmp_path / "tune"
    code, _, err = run_cli(
        capsys, "tune", "--space", str(path), "--trials", "1", "--seeds", "0", "--out", str(out)
    )
    assert code == 2 and message in err and len(err.strip().splitlines()) == 1, err
    assert err.startswith(f"airsled: error: {path}: [")
    assert not out.exists()


@pytest.fixture(scope="module")
def finished_run(tmp_path_factory):
    from airsled.cli import main

    out = tmp_path_factory.mktemp("ranges") / "run"
    try:
        main(["train", "--seeds", "0", "--episodes", "3", "--out", str(out)])
    except SystemExit as exc:
        assert not exc.code
    return out


@pytest.mark.parametrize("command", ["control-test", "resume"])
def test_a_run_directory_holding_a_value_out_of_range_is_refused(
    finished_run, tmp_path, capsys, command
):
    """A run directory a user was sent cannot stall control-test or --resume."""
    run = tmp_path / "run"
    shutil.copytree(finished_run, run)
    config = run / "config.toml"
    text = config.read_text().replace(
        "thrust_sample_rate = 1000.0", "thrust_sample_rate = 9223372036854775808"
    )
    assert text != config.read_text()
    config.write_text(text)
    before = {p: p.read_bytes() for p in run.rglob("*") if p.is_file()}
    args = ["train", "--resume"] if command == "resume" else ["control-test"]
    code, _, err = run_cli(capsys, *args, str(run))
    assert code == 2 and "thrust_sample_rate must be in (0, 100000] Hz" in err, err
    assert {p: p.read_bytes() for p in run.rglob("*") if p.is_file()} == before


# -- every key at every extreme of every type ------------------------------------------------
#: Values at the extremes of each type (the command-line fuzzer draws the same, as TOML text).
EXTREME_VALUES: list = [
    0.0, -1.0, 1e308, -1e308, 1e-300, 5e-324, math.nan, math.inf, -math.inf, 0.5,
    0, -1, 2, 2**31, 2**63 - 1, -(2**63), 2**63, 10**30,
    "", "x" * 5000, True, False,
]  # fmt: skip
RUNS = (("ppo", "er", "stochastic"), ("a2c-lambda", "offpac", "deterministic"))


def test_every_key_at_every_extreme_is_refused_in_one_line_or_runs(tmp_path):
    """Each parameter of a config file at each extreme value, with the ideal and the realistic
    model: the config reader (the one ``train --config``, ``--set``, profiles and run
    directories use) refuses it in one line naming the key, or two episodes of every learner
    run on it without an exception. A step that never ends stops the test after 600 s with the
    stacks in ``hang.txt`` (a compiled kernel cannot be interrupted)."""
    import faulthandler

    from airsled.config import ConfigError, config_from_dict
    from airsled.experiments.runner import RunSpec, make_run

    sections = (("rig", RigProfile), ("agent", AgentParams), ("scheme", SchemeParams))
    refused = accepted = 0
    with (tmp_path / "hang.txt").open("w") as hang:
        for section, cls in sections:
            for f in fields(cls):
                for value in EXTREME_VALUES:
                    for model in ("ideal", "realistic"):
                        data = {"model": model, section: {f.name: value}, "seeds": [0]}
                        try:
                            config = config_from_dict(data, "c.toml")
                        except ConfigError as exc:
                            message = str(exc)
                            assert f.name in message and "\n" not in message, message
                            refused += 1
                            continue
                        accepted += 1
                        hang.write(f"[{section}] {f.name} = {value!r}, {model}\n")
                        hang.flush()
                        faulthandler.dump_traceback_later(600, exit=True, file=hang)
                        try:
                            for algo, variant, selection in RUNS:
                                cfg = config.__class__(
                                    agent=config.agent,
                                    scheme=config.scheme,
                                    rig=config.rig,
                                    selection=selection,
                                )
                                run = make_run(cfg, RunSpec(algo, variant, 0))
                                run.run_episode()  # a test episode
                                run.run_episode()  # an exploration episode
                        finally:
                            faulthandler.cancel_dump_traceback_later()
    assert refused and accepted  # both kinds were met
