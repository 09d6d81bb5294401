"""`airsled calibrate` (docs/calibration.md): fitting a rig profile to a rig's own measurements
(paper §3.3).

The recovery tests fit synthetic data drawn from known profiles and demand the generating numbers
back within tolerances of about 4-5 standard deviations of each estimate, measured over 40 seeds
of the same data sizes (docs/calibration.md, "How well does it recover?"):

=====================  ==============  =========  ==========================================
number                 spread (1 sd)   tolerance  why that spread
=====================  ==============  =========  ==========================================
thrust_a_max           0.05 %          0.3 %      10 means of 1000 samples, SE 0.9 mm/s^2
thrust_tau             0.16 %          1 %        same points, tau less constrained
thrust_noise_std       1.1 %           5 %        4 motor values <= 100, std of 1000 samples
thrust_noise_mode (c)  0.010           0.05       4 triangular MLE fits of 1000 samples
sensor_k               0.04 %          0.3 %      260 readings, noise ~ 1 ADC step
sensor_v0              0.5 mV          5 mV       one ADC step (4.9 mV)
sensor_offset (fitted) 0.4 mm          2 mm       position form, 3 parameters
sensor_noise_std       5 %             25 %       quantisation correction at noise ~ 1 LSB
=====================  ==============  =========  ==========================================
"""

from __future__ import annotations

import math
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from airsled.calibration import CalibrationError, fit_sensor, fit_thrust, read_forces
from airsled.calibration.cli import app
from airsled.calibration.data import (
    EXAMPLE_FORCES,
    EXAMPLE_SENSOR,
    example_path,
    make_synthetic_forces,
    make_synthetic_readings,
    write_examples,
    write_forces_csv,
    write_readings_csv,
)
from airsled.calibration.sensor import read_sensor_readings
from airsled.calibration.thrust import MIN_SAMPLES_PER_MOTOR, ForceSamples
from airsled.config import load_profile, save_profile
from airsled.params import RigProfile

DEFAULT = RigProfile()
runner = CliRunner()


def calibrate(*args: object):
    return runner.invoke(app, [str(a) for a in args])


# --------------------------------------------------------------------------------------
# The shipped example data (part 4)
# --------------------------------------------------------------------------------------
@pytest.mark.parametrize("name", [EXAMPLE_FORCES, EXAMPLE_SENSOR])
def test_shipped_examples_are_labelled_synthetic_small_and_regenerable(name, tmp_path):
    path = example_path(name)
    text = path.read_text()
    assert text.startswith("# SYNTHETIC DATA"), "the example must say it is not a measurement"
    assert path.stat().st_size < 300_000, "the example must stay small enough to ship"
    write_examples(tmp_path)
    assert (tmp_path / name).read_text() == text, (
        "the shipped file must be what `python -m airsled.calibration.data` draws from the "
        "default profile"
    )


def test_thrust_calibration_recovers_the_default_profile_from_the_shipped_file():
    cal = fit_thrust(read_forces(example_path(EXAMPLE_FORCES)))
    assert cal.a_max == pytest.approx(DEFAULT.thrust_a_max, rel=0.003)
    assert cal.tau == pytest.approx(DEFAULT.thrust_tau, rel=0.01)
    assert cal.noise_std == pytest.approx(DEFAULT.thrust_noise_std, rel=0.05)
    assert cal.noise_mode == pytest.approx(DEFAULT.thrust_noise_mode, abs=0.05)
    assert cal.sample_rate == pytest.approx(1000.0)
    # paper §3.3: the noise is "the average standard deviation ... for motor values up to 100"
    assert cal.noise_motors == (25.0, 50.0, 75.0, 100.0)
    assert cal.n_step == 50  # paper §3.3: "averaging fifty samples" per 0.05 s step


def test_thrust_calibration_recovers_a_skewed_heavier_rig_through_a_csv(tmp_path):
    rig = DEFAULT.replace(
        thrust_a_max=1.3, thrust_tau=30.0, thrust_noise_std=0.008, thrust_noise_mode=0.2, mass=0.25
    )
    path = tmp_path / "forces.csv"
    write_forces_csv(make_synthetic_forces(rig, seconds=1.0, seed=3), path)
    cal = fit_thrust(read_forces(path), DEFAULT, mass=0.25)
    assert cal.a_max == pytest.approx(1.3, rel=0.003)
    assert cal.tau == pytest.approx(30.0, rel=0.01)
    assert cal.noise_std == pytest.approx(0.008, rel=0.05)
    assert cal.noise_mode == pytest.approx(0.2, abs=0.05)
    # A skewed triangle is told apart from a normal distribution by its KS distance (§3.3).
    assert all(f.better_fit == "triangular" for f in cal.motors)
    assert cal.profile.mass == 0.25


def test_thrust_noise_averages_only_motor_values_up_to_motor_max():
    rng = np.random.default_rng(0)
    motors, forces = [], []
    for m, std in ((50.0, 0.004), (100.0, 0.006), (200.0, 0.05)):
        motors.append(np.full(400, m))
        forces.append(DEFAULT.thrust(m) * DEFAULT.mass + std * rng.standard_normal(400))
    cal = fit_thrust(ForceSamples(np.concatenate(motors), np.concatenate(forces)))
    stds = {f.motor: f.std_force for f in cal.motors}
    assert cal.noise_std == pytest.approx((stds[50.0] + stds[100.0]) / 2)
    assert cal.sample_rate is None and cal.profile.thrust_sample_rate == 1000.0


def test_fig2_band_is_the_std_of_one_steps_mean_of_fifty_samples():
    cal = fit_thrust(read_forces(example_path(EXAMPLE_FORCES)))
    for f in cal.motors:
        assert f.step_std_accel == pytest.approx(f.std_force / (DEFAULT.mass * math.sqrt(50)))
        # independent samples: the measured spread of 50-sample block means agrees
        assert 0.5 < f.block_ratio < 1.6


def test_motor_scale_maps_the_file_motor_column_to_profile_units(tmp_path):
    # A rig whose log uses a 0-255 PWM scale for the same 0-100 command.
    samples = make_synthetic_forces(seconds=0.3, motor_values=(20, 40, 60, 80, 100), seed=1)
    path = tmp_path / "pwm.csv"
    write_forces_csv(ForceSamples(samples.motor * 2.55, samples.force_n, samples.time_s), path)
    cal = fit_thrust(read_forces(path, motor_scale=1 / 2.55))
    assert cal.tau == pytest.approx(DEFAULT.thrust_tau, rel=0.03)
    assert [f.motor for f in cal.motors] == pytest.approx([20, 40, 60, 80, 100])


def test_sensor_calibration_recovers_k_and_v0_from_the_shipped_file():
    cal = fit_sensor(read_sensor_readings(example_path(EXAMPLE_SENSOR)))
    assert cal.k == pytest.approx(DEFAULT.sensor_k, rel=0.003)
    assert cal.v0 == pytest.approx(DEFAULT.sensor_v0, abs=0.005)
    assert cal.offset == DEFAULT.sensor_offset and not cal.offset_fitted
    assert cal.noise_std == pytest.approx(DEFAULT.sensor_noise_std, rel=0.25)
    assert cal.max_place_error < 0.02


def test_sensor_calibration_against_track_positions_fits_the_offset(tmp_path):
    rig = DEFAULT.replace(sensor_offset=0.27, sensor_k=0.52, sensor_v0=0.05)
    path = tmp_path / "positions.csv"
    write_readings_csv(make_synthetic_readings(rig, seed=2, as_position=True), path)
    cal = fit_sensor(read_sensor_readings(path))
    assert cal.offset_fitted
    assert cal.offset == pytest.approx(0.27, abs=0.002)
    assert cal.k == pytest.approx(0.52, rel=0.01)
    assert cal.v0 == pytest.approx(0.05, abs=0.005)
    assert cal.profile.sensor_offset == pytest.approx(cal.offset)


def test_sensor_accepts_volts_as_well_as_adc_codes(tmp_path):
    path = tmp_path / "volts.csv"
    d = np.repeat([0.25, 0.5, 0.75, 1.0, 1.25], 3)
    v = DEFAULT.sensor_k / d + DEFAULT.sensor_v0
    path.write_text(
        "distance_m,volts\n" + "".join(f"{a},{b:.5f}\n" for a, b in zip(d, v, strict=True))
    )
    cal = fit_sensor(read_sensor_readings(path))
    assert cal.k == pytest.approx(DEFAULT.sensor_k, rel=1e-4)
    assert cal.noise_std == pytest.approx(0.0, abs=1e-4)


# --------------------------------------------------------------------------------------
# The commands
# --------------------------------------------------------------------------------------
def test_cli_thrust_writes_the_base_profile_with_the_fitted_fields_and_a_figure(tmp_path):
    base = DEFAULT.replace(target=0.5, model="realistic", sensor_k=0.6)
    save_profile(base, tmp_path / "base.toml")
    out, fig = tmp_path / "rig.toml", tmp_path / "fig2.png"
    result = calibrate(
        "thrust",
        example_path(EXAMPLE_FORCES),
        "--out",
        out,
        "--base-profile",
        tmp_path / "base.toml",
        "--figure",
        fig,
    )
    assert result.exit_code == 0, result.output
    assert "KS D" in result.stdout and "thrust_a_max" in result.stdout
    profile = load_profile(out)
    assert profile.thrust_a_max == pytest.approx(DEFAULT.thrust_a_max, rel=0.003)
    assert profile.thrust_noise_std == pytest.approx(0.005, rel=0.05)
    # everything that was not fitted comes from the base profile
    assert (profile.target, profile.model, profile.sensor_k) == (0.5, "realistic", 0.6)
    assert fig.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_cli_thrust_mass_option_turns_the_same_forces_into_other_accelerations(tmp_path):
    out = tmp_path / "rig.toml"
    result = calibrate("thrust", example_path(EXAMPLE_FORCES), "--out", out, "--mass", 0.34)
    assert result.exit_code == 0, result.output
    profile = load_profile(out)
    assert profile.mass == 0.34
    assert profile.thrust_a_max == pytest.approx(DEFAULT.thrust_a_max / 2, rel=0.003)


def _defines(header: str) -> dict[str, float]:
    return {
        line.split()[1]: float(line.split()[2].strip("()").rstrip("f"))
        for line in header.splitlines()
        if line.startswith("#define AIRSLED_") and len(line.split()) > 2
    }


def test_cli_sensor_writes_profile_and_a_firmware_header_of_its_numbers(tmp_path):
    out = tmp_path / "rig.toml"
    result = calibrate("sensor", example_path(EXAMPLE_SENSOR), "--out", out)
    assert result.exit_code == 0, result.output
    profile = load_profile(out)
    c = _defines((tmp_path / "airsled_calibration.h").read_text())
    assert c["AIRSLED_SENSOR_K_VM"] == pytest.approx(profile.sensor_k, rel=1e-6)
    assert c["AIRSLED_SENSOR_V0_V"] == pytest.approx(profile.sensor_v0, rel=1e-6)
    assert c["AIRSLED_SENSOR_OFFSET_M"] == profile.sensor_offset
    assert c["AIRSLED_ADC_LEVELS"] == 1024
    # The counts form is the same conversion: x = K_COUNTS / (code + 0.5 - V0_COUNTS) - OFFSET
    code = 300
    volts = (code + 0.5) * 5.0 / 1024
    assert c["AIRSLED_SENSOR_K_COUNTS"] / (code + 0.5 - c["AIRSLED_SENSOR_V0_COUNTS"]) == (
        pytest.approx(profile.sensor_k / (volts - profile.sensor_v0), rel=1e-6)
    )


FIRMWARE = Path(__file__).resolve().parents[1] / "firmware" / "airsled"


@pytest.mark.skipif(
    shutil.which("gcc") is None or not (FIRMWARE / "calibration.c").exists(),
    reason="needs gcc and firmware/airsled/calibration.c",
)
def test_generated_header_drives_the_firmwares_own_conversion_like_the_simulator(tmp_path):
    """The header replaces config.h's sensor constants: compiled with it beside the firmware's
    config.h, the firmware's airsled_code_to_position agrees with the simulator on the
    calibrated profile (not the default one)."""
    from airsled.rig import kernels

    rig = DEFAULT.replace(sensor_offset=0.27, sensor_k=0.52, sensor_v0=0.05)
    readings = tmp_path / "positions.csv"
    write_readings_csv(make_synthetic_readings(rig, seed=2, as_position=True), readings)
    result = calibrate("sensor", readings, "--out", tmp_path / "rig.toml")
    assert result.exit_code == 0, result.output
    # the firmware's own config.h, which takes the generated header's values when it is there
    for name in ("calibration.c", "calibration.h", "config.h"):
        shutil.copyfile(FIRMWARE / name, tmp_path / name)
    (tmp_path / "main.c").write_text(
        '#include <stdio.h>\n#include "calibration.h"\n#include "config.h"\n'
        "int main(void) { for (int c = 0; c < AIRSLED_ADC_LEVELS; c++) "
        'printf("%d %.9g %d\\n", c, (double)airsled_code_to_position((uint16_t)c), '
        "airsled_position_in_range(airsled_code_to_position((uint16_t)c))); return 0; }\n"
    )
    exe = tmp_path / "conv"
    subprocess.run(
        [
            "gcc",
            "-std=c99",
            "-Wall",
            "-Werror",
            "-O2",
            "-o",
            str(exe),
            str(tmp_path / "main.c"),
            str(tmp_path / "calibration.c"),
            "-lm",
        ],
        check=True,
    )
    p = load_profile(tmp_path / "rig.toml").kernel_params()
    lines = subprocess.run([str(exe)], check=True, capture_output=True, text=True).stdout
    in_range = 0
    for line in lines.splitlines():
        code, x, ok = line.split()
        # the Nano computes in 32-bit float: within a micrometre of the 64-bit model
        assert float(x) == pytest.approx(kernels.code_to_position(p, int(code)), abs=1e-6)
        in_range += int(ok)
    assert in_range > 0


def test_cli_sensor_header_option_and_thrust_then_sensor_into_one_profile(tmp_path):
    out, header = tmp_path / "rig.toml", tmp_path / "fw" / "cal.h"
    header.parent.mkdir()
    assert calibrate("thrust", example_path(EXAMPLE_FORCES), "--out", out).exit_code == 0
    result = calibrate(
        "sensor",
        example_path(EXAMPLE_SENSOR),
        "--base-profile",
        out,
        "--out",
        out,
        "--header",
        header,
    )
    assert result.exit_code == 0, result.output
    assert header.exists() and not (tmp_path / "airsled_calibration.h").exists()
    profile = load_profile(out)
    assert profile.thrust_a_max == pytest.approx(0.85, rel=0.003)  # kept from the first step
    assert profile.sensor_k == pytest.approx(DEFAULT.sensor_k, rel=0.003)


def test_cli_example_copies_the_synthetic_files(tmp_path):
    result = calibrate("example", tmp_path / "try")
    assert result.exit_code == 0, result.output
    assert (tmp_path / "try" / EXAMPLE_FORCES).read_text().startswith("# SYNTHETIC")


# --------------------------------------------------------------------------------------
# Bad input (part 5): one line naming file, line and problem; exit 2; nothing written
# --------------------------------------------------------------------------------------
def _valid_forces(n: int = MIN_SAMPLES_PER_MOTOR) -> list[str]:
    s = make_synthetic_forces(motor_values=(25, 50, 100), seconds=n / 1000, seed=0)
    return [f"{m:g},{f:.6f}" for m, f in zip(s.motor, s.force_n, strict=True)]


FORCE_ROWS = _valid_forces()
# header on line 1, data rows from line 2: row i is on line i + 2
BAD_FORCES = {
    "malformed": (
        "motor,force_n\n" + "\n".join(FORCE_ROWS[:5] + ["25,0.06,7"] + FORCE_ROWS[5:]),
        7,
        "3 fields",
    ),
    "bad-quote": (
        "motor,force_n\n" + "\n".join(FORCE_ROWS[:3] + ['25,"0.06'] + FORCE_ROWS[3:]),
        5,
        "malformed CSV",
    ),
    "missing-column": ("motor,force\n" + "\n".join(FORCE_ROWS), 1, "missing column 'force_n'"),
    "no-header": ("\n".join(FORCE_ROWS), 1, "no header row"),
    "semicolons": (
        "motor;force_n\n" + "\n".join(r.replace(",", ";") for r in FORCE_ROWS),
        1,
        "';'",
    ),
    "non-numeric": (
        "motor,force_n\n" + "\n".join(FORCE_ROWS[:9] + ["25,abc"] + FORCE_ROWS[9:]),
        11,
        "'abc' is not a number",
    ),
    "not-finite": (
        "motor,force_n\n" + "\n".join(FORCE_ROWS[:2] + ["50,nan"] + FORCE_ROWS[2:]),
        4,
        "not a finite number",
    ),
    "empty-cell": (
        "motor,force_n\n" + "\n".join(FORCE_ROWS[:2] + ["50,"] + FORCE_ROWS[2:]),
        4,
        "force_n is empty",
    ),
    "negative-force": (
        "motor,force_n\n" + "\n".join(FORCE_ROWS[:4] + ["50,-0.01"] + FORCE_ROWS[4:]),
        6,
        "negative force",
    ),
    "negative-motor": (
        "motor,force_n\n" + "\n".join(FORCE_ROWS[:4] + ["-5,0.01"] + FORCE_ROWS[4:]),
        6,
        "negative motor",
    ),
    "motor-zero": (
        "motor,force_n\n" + "\n".join(FORCE_ROWS[:4] + ["0,0.0"] + FORCE_ROWS[4:]),
        6,
        "motor value 0",
    ),
    "too-few-samples": (
        "# a comment line\nmotor,force_n\n" + "\n".join(FORCE_ROWS[:-1]),
        3 + 2 * MIN_SAMPLES_PER_MOTOR,
        f"at least {MIN_SAMPLES_PER_MOTOR}",
    ),
    "too-few-motor-values": (
        "motor,force_n\n" + "\n".join(FORCE_ROWS[: 2 * MIN_SAMPLES_PER_MOTOR]),
        None,
        "at least 3",
    ),
    "time-backwards": (
        "motor,force_n,time_s\n"
        + "\n".join(
            f"{r},{0.001 * (i % MIN_SAMPLES_PER_MOTOR) if i != 50 else 0.0}"
            for i, r in enumerate(FORCE_ROWS)
        ),
        52,
        "time_s goes backwards",
    ),
    "empty": ("", None, "empty file"),
    "header-only": ("motor,force_n\n", 1, "no data rows"),
}


def _assert_refused(result, path, line, problem, out, sentinel="untouched = true\n"):
    assert result.exit_code == 2, result.output
    err = result.stderr.strip()
    assert len(err.splitlines()) == 1, f"one line, got: {err!r}"
    where = f"{path}:{line}:" if line else f"{path}:"
    assert where in err, err
    assert problem in err, err
    assert out.read_text() == sentinel, "an existing --out file must be left untouched"


@pytest.mark.parametrize("case", sorted(BAD_FORCES))
def test_bad_force_files_are_refused_with_file_line_and_problem(case, tmp_path):
    text, line, problem = BAD_FORCES[case]
    path = tmp_path / f"{case}.csv"
    path.write_text(text)
    out, fig = tmp_path / "rig.toml", tmp_path / "fig.png"
    out.write_text("untouched = true\n")
    result = calibrate("thrust", path, "--out", out, "--figure", fig)
    _assert_refused(result, path, line, problem, out)
    assert not fig.exists()


def _sensor_rows() -> list[str]:
    r = make_synthetic_readings(positions=(0.0, 0.2, 0.4, 0.6, 0.8, 1.0), repeats=2, seed=0)
    return [f"{d:g},{int(c)}" for d, c in zip(r.distance, r.adc, strict=True)]


SENSOR_ROWS = _sensor_rows()
BAD_SENSOR = {
    # Too close to a Sharp sensor the output folds back: 0.05 m reads lower than 0.2 m.
    "non-monotonic": (
        "distance_m,adc\n0.05,300\n0.05,301\n" + "\n".join(SENSOR_ROWS),
        4,
        "not monotonic",
    ),
    "missing-reading-column": (
        "distance_m,code\n" + "\n".join(SENSOR_ROWS),
        1,
        "missing column 'adc' or 'volts'",
    ),
    "both-reading-columns": (
        "distance_m,adc,volts\n" + "\n".join(r + ",1.0" for r in SENSOR_ROWS),
        1,
        "only one of",
    ),
    "adc-not-integer": (
        "distance_m,adc\n" + "\n".join(SENSOR_ROWS[:3] + ["0.5,200.5"] + SENSOR_ROWS[3:]),
        5,
        "not an integer",
    ),
    "adc-too-large": (
        "distance_m,adc\n" + "\n".join(SENSOR_ROWS[:3] + ["0.5,2000"] + SENSOR_ROWS[3:]),
        5,
        "10-bit maximum",
    ),
    "adc-clipped": (
        "distance_m,adc\n" + "\n".join(SENSOR_ROWS[:3] + ["0.5,1023"] + SENSOR_ROWS[3:]),
        5,
        "clipped",
    ),
    "negative-distance": (
        "distance_m,adc\n" + "\n".join(SENSOR_ROWS[:1] + ["-0.1,300"] + SENSOR_ROWS[1:]),
        3,
        "must be > 0",
    ),
    "non-numeric": (
        "distance_m,adc\n" + "\n".join(SENSOR_ROWS[:1] + ["far,300"] + SENSOR_ROWS[1:]),
        3,
        "'far' is not a number",
    ),
    "volts-over-reference": (
        "distance_m,volts\n0.2,2.5\n0.4,1.3\n0.6,7.0\n0.8,0.7\n",
        4,
        "exceeds the ADC reference",
    ),
    "too-few-distances": ("distance_m,adc\n" + "\n".join(SENSOR_ROWS[:6]), None, "at least 4"),
}


@pytest.mark.parametrize("case", sorted(BAD_SENSOR))
def test_bad_sensor_files_are_refused_with_file_line_and_problem(case, tmp_path):
    text, line, problem = BAD_SENSOR[case]
    path = tmp_path / f"{case}.csv"
    path.write_text(text)
    out = tmp_path / "rig.toml"
    out.write_text("untouched = true\n")
    result = calibrate("sensor", path, "--out", out)
    _assert_refused(result, path, line, problem, out)
    assert not (tmp_path / "airsled_calibration.h").exists()


def test_missing_input_and_bad_base_profile_exit_2(tmp_path):
    out = tmp_path / "rig.toml"
    out.write_text("untouched = true\n")
    result = calibrate("thrust", tmp_path / "nope.csv", "--out", out)
    _assert_refused(result, tmp_path / "nope.csv", None, "no such file", out)
    base = tmp_path / "base.toml"
    base.write_text("[rig]\nmass = -1.0\n")
    result = calibrate("sensor", example_path(EXAMPLE_SENSOR), "--out", out, "--base-profile", base)
    _assert_refused(result, base, None, "mass must be in (0, 100] kg", out)
    result = calibrate("thrust", example_path(EXAMPLE_FORCES), "--out", tmp_path / "no" / "x.toml")
    assert result.exit_code == 2 and "does not exist" in result.stderr
    result = calibrate(
        "thrust", example_path(EXAMPLE_FORCES), "--out", out, "--figure", tmp_path / "f.xyz"
    )
    _assert_refused(result, tmp_path / "f.xyz", None, "cannot draw a figure", out)


def test_errors_are_calibration_errors_with_path_and_line(tmp_path):
    path = tmp_path / "f.csv"
    path.write_text("motor,force_n\n25,x\n")
    with pytest.raises(CalibrationError) as info:
        read_forces(path)
    assert (info.value.path, info.value.line) == (str(path), 2)


# --------------------------------------------------------------------------------------
# The loop closes: the simulator on a calibrated profile behaves like the measurements
# --------------------------------------------------------------------------------------
def test_simulator_on_the_calibrated_profile_reproduces_the_measured_step_thrust():
    from airsled.rig import kernels

    cal = fit_thrust(read_forces(example_path(EXAMPLE_FORCES)))
    p = cal.profile.kernel_params()
    rng = np.random.default_rng(0)
    for f in cal.motors[:4]:  # the action range, motor values <= 100
        steps = np.array([kernels.thrust(p, f.motor, p.dt, rng) for _ in range(2000)])
        measured_se = f.std_force / cal.mass / math.sqrt(f.n)  # the measured mean's own error
        simulated_se = f.step_std_accel / math.sqrt(steps.size)
        tolerance = 4 * math.hypot(measured_se, simulated_se)
        assert steps.mean() == pytest.approx(f.mean_accel, abs=tolerance)
        assert steps.std() == pytest.approx(f.step_std_accel, rel=0.1)


def test_the_app_mounts_under_the_airsled_cli_as_calibrate(tmp_path):
    import typer

    root = typer.Typer()

    @root.command()
    def train() -> None:  # stands in for the core commands
        pass

    root.add_typer(app, name="calibrate")
    out = tmp_path / "rig.toml"
    result = runner.invoke(
        root, ["calibrate", "sensor", str(example_path(EXAMPLE_SENSOR)), "--out", str(out)]
    )
    assert result.exit_code == 0, result.output
    assert load_profile(out).sensor_k == pytest.approx(DEFAULT.sensor_k, rel=0.003)


# --------------------------------------------------------------------------------------
# Issue #11: never overwrite without --overwrite; --base-profile merges
# --------------------------------------------------------------------------------------
def test_thrust_onto_an_existing_profile_is_refused_and_base_profile_merges(tmp_path):
    out = tmp_path / "rig.toml"
    assert calibrate("sensor", example_path(EXAMPLE_SENSOR), "--out", out).exit_code == 0
    save_profile(load_profile(out).replace(sensor_k=0.5), out)  # a sensor fit worth keeping
    before = out.read_bytes()
    result = calibrate("thrust", example_path(EXAMPLE_FORCES), "--out", out)
    assert result.exit_code == 2 and f"--base-profile {out}" in result.stderr
    assert "--overwrite" in result.stderr and out.read_bytes() == before
    result = calibrate("thrust", example_path(EXAMPLE_FORCES), "--base-profile", out, "--out", out)
    assert result.exit_code == 0, result.output
    merged = load_profile(out)
    assert merged.sensor_k == 0.5 and merged.thrust_a_max == pytest.approx(0.85, rel=0.003)
    result = calibrate("thrust", example_path(EXAMPLE_FORCES), "--out", out, "--overwrite")
    assert result.exit_code == 0 and load_profile(out).sensor_k == DEFAULT.sensor_k


def test_sensor_refuses_an_existing_header_without_overwrite(tmp_path):
    out, header = tmp_path / "rig.toml", tmp_path / "airsled_calibration.h"
    header.write_text("/* mine */\n")
    result = calibrate("sensor", example_path(EXAMPLE_SENSOR), "--out", out)
    assert result.exit_code == 2 and str(header) in result.stderr and "--overwrite" in result.stderr
    assert header.read_text() == "/* mine */\n" and not out.exists()
    result = calibrate("sensor", example_path(EXAMPLE_SENSOR), "--out", out, "--overwrite")
    assert result.exit_code == 0 and "AIRSLED" in header.read_text().upper()


def test_example_twice_is_refused_without_overwrite(tmp_path):
    folder = tmp_path / "try"
    assert calibrate("example", folder).exit_code == 0
    (folder / EXAMPLE_FORCES).write_text("my edits\n")
    result = calibrate("example", folder)
    assert result.exit_code == 2 and "--overwrite" in result.stderr
    assert (folder / EXAMPLE_FORCES).read_text() == "my edits\n"
    assert calibrate("example", folder, "--overwrite").exit_code == 0
    assert (folder / EXAMPLE_FORCES).read_text().startswith("# SYNTHETIC")


@pytest.mark.parametrize("name", ["fig.jpg", "fig.tiff", "fig.eps", "fig"])
def test_figure_types_other_than_png_pdf_svg_are_refused(tmp_path, name):
    out = tmp_path / "rig.toml"
    result = calibrate(
        "thrust", example_path(EXAMPLE_FORCES), "--out", out, "--figure", tmp_path / name
    )
    assert result.exit_code == 2 and ".png, .pdf, .svg" in result.stderr
    assert not out.exists() and not (tmp_path / name).exists()


def test_a_fit_that_cannot_hold_the_sled_warns(tmp_path):
    result = calibrate(
        "thrust", example_path(EXAMPLE_FORCES), "--out", tmp_path / "r.toml", "--mass", "0.5"
    )
    assert result.exit_code == 0 and "cannot hold the sled" in " ".join(result.output.split())


@pytest.mark.parametrize("value", ["inf", "nan", "0", "-1"])
def test_non_finite_mass_and_motor_scale_are_refused(tmp_path, value):
    for flag in ("--mass", "--motor-scale"):
        out = tmp_path / "r.toml"
        result = calibrate("thrust", example_path(EXAMPLE_FORCES), "--out", out, flag, value)
        assert result.exit_code == 2 and flag in result.stderr and not out.exists()


def test_write_error_names_the_users_file_and_leaves_nothing(tmp_path, monkeypatch):
    import errno
    import os

    from airsled import config

    def full_disk(src, dst):
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC), str(src), str(dst))

    out, figure = tmp_path / "rig.toml", tmp_path / "fig.png"
    with monkeypatch.context() as m:
        m.setattr(config.os, "replace", full_disk)
        result = calibrate("thrust", example_path(EXAMPLE_FORCES), "--out", out)
    assert result.exit_code == 2
    assert f"{out}: cannot write (No space left on device)" in result.stderr
    assert ".rig.toml." not in result.stderr  # never the temporary file's name
    assert list(tmp_path.iterdir()) == []  # no temporary file left either

    def no_space(profile, path, source=""):
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC), str(path))

    monkeypatch.setattr(config, "save_profile", no_space)  # the commands import it on use
    result = calibrate("thrust", example_path(EXAMPLE_FORCES), "--out", out, "--figure", figure)
    assert result.exit_code == 2 and str(out) in result.stderr
    assert list(tmp_path.iterdir()) == []  # the figure written first went again


def test_a_failed_write_puts_a_replaced_header_back(tmp_path):
    """Found by tests/test_fuzz_cli.py: with --overwrite the header was replaced, then the
    profile could not be written, and the old header was lost."""
    header = tmp_path / "cal.h"
    header.write_text("/* mine */\n")
    result = calibrate(
        "sensor", example_path(EXAMPLE_SENSOR), "--header", header, "--overwrite",
        "--out", "/proc/airsled-test.toml",
    )  # fmt: skip
    assert result.exit_code == 2 and "/proc/airsled-test.toml" in result.stderr
    assert header.read_text() == "/* mine */\n"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["cal.h"]
