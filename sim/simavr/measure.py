"""The numbers docs/firmware.md quotes, measured again on this machine.

    python sim/simavr/measure.py [--elf firmware/build/nano/airsled.elf] [--quick]

1. Simulator throughput: simulated seconds per wall-clock second of the firmware in the
   harness's stepped mode: the MCU alone, asking for the ADC input at every conversion, and
   with the rig model answering as FirmwareRig does.
2. The failsafe in simulated time: the delay from the end of the last valid MOTOR frame to
   the motor pin going low, over commands sent at 40 different sub-millisecond phases.
3. A host over the pseudo-terminal at --speed K: SerialRig steps against
   ``python -m airsled.hardware.firmware_rig`` in its own process, and for comparison against
   ``python -m airsled.hardware.virtual_rig``; missing steps, over-runs and the period jitter.
"""

from __future__ import annotations

import argparse
import os
import select
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

from airsled.hardware import SerialRig
from airsled.hardware.firmware_rig import _Plant
from airsled.hardware.protocol import Motor
from airsled.hardware.simavr import F_CPU, HARNESS_ENV, Harness, adc_millivolts, build_harness
from airsled.params import RigProfile

ROOT = Path(__file__).resolve().parents[2]
BYTE_S = 10 / (F_CPU / (8 * (16 + 1)))


def throughput(elf: Path, binary: Path, seconds: float) -> dict[str, float]:
    """Simulated s per wall s of the stepped mode: the MCU alone (an ADC input that never
    changes, asked for once), the MCU asking at every conversion, and the rig model answering
    as FirmwareRig does (asked once per sensor refresh)."""
    out = {}
    for case in ("mcu alone", "every conversion", "rig model"):
        plant = _Plant(RigProfile(model="realistic"), np.random.default_rng(0), 0.3, 0.05)

        def answer(event, plant=plant, case=case) -> int | tuple[int, float]:
            if case == "mcu alone":
                return 2000, 1e6
            if case == "every conversion":
                return 2000
            plant.advance(event.time)
            return adc_millivolts(plant.adc_code()), plant.sensor_held_until()

        with Harness(elf, speed=0, binary=binary) as h:
            h.run_until(0.1, answer)
            start = time.perf_counter()
            h.run_until(0.1 + seconds, answer)
            out[case] = seconds / (time.perf_counter() - start)
    return out


def failsafe_delays(elf: Path, binary: Path, runs: int) -> list[float]:
    """Seconds from the last valid command's last byte to the motor pin low, per run."""
    delays = []
    rng = np.random.default_rng(0)
    frame = Motor(60).encode()
    with Harness(elf, speed=0, binary=binary) as h:
        t = 0.2
        h.run_until(t, lambda e: 2000)
        for _ in range(runs):
            t += float(rng.uniform(0.0, 0.002))  # a different phase against Timer0's tick
            h.run_until(t, lambda e: 2000)
            h.write(frame)
            events = h.run_until(t + 0.4, lambda e: 2000)
            t += 0.4
            sent = next(e for e in events if e.kind == "K")
            off = next(e for e in events if e.kind == "M" and e.value == 0.0)
            delays.append(off.time - (sent.time + len(frame) * BYTE_S))
    return delays


def host_over_pty(elf: Path | None, binary: Path, speed: float, steps: int) -> dict[str, float]:
    """SerialRig against the firmware (``elf``) or, with None, the Python virtual rig."""
    env = {**os.environ, HARNESS_ENV: str(binary)}
    rig_args = (
        ["airsled.hardware.virtual_rig"]
        if elf is None
        else ["airsled.hardware.firmware_rig", str(elf)]
    )
    proc = subprocess.Popen(
        [sys.executable, "-m", *rig_args, f"--speed={speed}"],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=env,
    )
    try:
        assert proc.stdout is not None
        select.select([proc.stdout], [], [], 30.0)
        path = proc.stdout.readline().strip()
        with SerialRig(path, RigProfile(model="realistic"), max_missing_steps=steps) as rig:
            for i in range(steps):
                rig.step(5 if i % 40 < 20 else 4)
            s = rig.timing.summary()
        return {
            "missing": s["missing_steps"],
            "overruns": s["overruns"],
            "jitter_p99_ms": s["abs_jitter_p99_s"] * 1e3,
        }
    finally:
        proc.terminate()
        _, err = proc.communicate(timeout=10)
        if elf is not None:
            print("   rig:", err.strip().splitlines()[-1] if err.strip() else "(no output)")


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--elf", type=Path, default=ROOT / "firmware/build/nano/airsled.elf")
    parser.add_argument("--quick", action="store_true", help="fewer runs and steps")
    args = parser.parse_args()
    if not args.elf.exists():
        subprocess.run(["bash", str(ROOT / "firmware/build.sh")], check=True)
    binary = build_harness()
    quick = args.quick

    rates = throughput(args.elf, binary, 2.0 if quick else 10.0)
    print("stepped mode, x real time: " + ", ".join(f"{v:.0f}x ({k})" for k, v in rates.items()))

    d = np.array(failsafe_delays(args.elf, binary, 10 if quick else 40)) * 1e3
    print(f"failsafe: {d.min():.3f} .. {d.max():.3f} ms (mean {d.mean():.3f}, {d.size} runs)")

    for speed in (1.0, 5.0, 10.0, 20.0):
        steps = int((100 if quick else 400) * min(speed, 5.0))
        for name, elf in (("firmware", args.elf), ("virtual rig", None)):
            r = host_over_pty(elf, binary, speed, steps)
            print(
                f"host over the pty at {speed:g}x, {steps} steps, {name}: {r['missing']} "
                f"missing, {r['overruns']} over-runs, |jitter| p99 {r['jitter_p99_ms']:.2f} ms"
            )
    return 0


if __name__ == "__main__":
    sys.exit(main())
