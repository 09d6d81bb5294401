"""``airsled virtual-rig``: the command's options and body, import-light.

The emulation itself (:mod:`airsled.hardware.virtual_nano`: numba, numpy) is imported when the
command runs, so that ``airsled --help`` and ``airsled virtual-rig --help`` start at once.
"""

from __future__ import annotations

import dataclasses
import math
import sys
from pathlib import Path
from typing import TYPE_CHECKING, Annotated

import typer

from airsled.hardware.device_options import check_link, check_speed, option

if TYPE_CHECKING:
    from airsled.hardware.virtual_nano import VirtualRig

__all__ = ["check_link", "check_speed", "virtual_rig_command"]


def virtual_rig_command(
    speed: Annotated[
        float,
        option(
            "Physical time per wall-clock time (K): the device runs "
            "K times faster and advertises its periods divided by K. 0: stepped, the "
            "device advances one control period per MOTOR command (tests, slow hosts)."
        ),
    ] = 1.0,
    seed: Annotated[int | None, option("Seed of the physics noise and the faults.")] = None,
    start_x: Annotated[float, option("Where the sled rests at start (m).")] = 0.0,
    boot_delay: Annotated[float, option("Bootloader time after a reset (s; Nano 0.5-1).")] = 0.7,
    byte_drop: Annotated[float, option("Probability that a byte on the line is lost.")] = 0.0,
    byte_corrupt: Annotated[float, option("Probability that a byte has a bit flipped.")] = 0.0,
    dropout_prob: Annotated[
        float, option("Chance, per ADC sample, that a sensor dropout begins.")
    ] = 0.0,
    dropout_after: Annotated[
        float | None, option("A sensor dropout begins this long after the host connects (s).")
    ] = None,
    dropout_for: Annotated[float, option("Length of each sensor dropout (s).")] = 0.5,
    disconnect_after: Annotated[
        float | None, option("The line goes dead this long after the host connects (s).")
    ] = None,
    reboot_after: Annotated[
        float | None, option("The device resets this long after the host connects (s).")
    ] = None,
    link: Annotated[str | None, option("Also create this symlink to the device path.")] = None,
    duration: Annotated[float | None, option("Stop after this many wall-clock seconds.")] = None,
    rig_profile: Annotated[
        Path | None, option("Rig profile TOML (airsled calibrate writes one); its realistic model.")
    ] = None,
    firmware: Annotated[
        Path | None,
        option(
            "Run this firmware ELF in simavr instead of the Python emulation (docs/firmware.md)."
        ),
    ] = None,
    realtime_priority: Annotated[
        int | None,
        option(
            "Run the device under SCHED_FIFO at this priority (1-99; Linux, needs "
            "CAP_SYS_NICE or an rtprio limit): a busy machine then cannot starve it. Pair with "
            "?realtime_priority=N in the host's rig spec."
        ),
    ] = None,
) -> None:
    """Emulate the rig's Arduino Nano on a pseudo-terminal, the realistic model behind it.

    Prints the device path first, on its own line: open it like any serial port.

    Example: airsled train --rig serial:/dev/pts/N

    Fault times are the rig's physical seconds after the host first opens the port.
    """
    try:  # the options' own checks first: the emulation (numba) is imported after them
        check_speed(speed)
        if not 0 <= boot_delay < math.inf:
            raise ValueError(
                f"--boot-delay must be a finite number of seconds >= 0, got {boot_delay}"
            )
        for name, value in (("--duration", duration), ("--start-x", start_x)):
            if value is not None and not math.isfinite(value):
                raise ValueError(f"{name} must be a finite number, got {value}")
        if duration is not None and duration <= 0:
            raise ValueError(f"--duration must be > 0 seconds, got {duration}")
        check_link(link)
        if realtime_priority is not None and not 1 <= realtime_priority <= 99:
            raise ValueError(f"--realtime-priority must be 1-99, got {realtime_priority}")
    except ValueError as exc:
        raise typer.BadParameter(str(exc)) from exc
    from airsled.config import load_profile
    from airsled.hardware.device_pty import serve
    from airsled.hardware.virtual_nano import Faults, VirtualRig

    try:
        faults = Faults(
            byte_drop=byte_drop,
            byte_corrupt=byte_corrupt,
            dropout_prob=dropout_prob,
            dropout_after=dropout_after,
            dropout_for=dropout_for,
            disconnect_after=disconnect_after,
            reboot_after=reboot_after,
        )
    except ValueError as exc:
        raise typer.BadParameter(str(exc)) from exc
    if realtime_priority is not None:
        from airsled.hardware.link import set_thread_realtime

        refused = set_thread_realtime(realtime_priority)
        if refused is not None:
            print(
                f"virtual airsled rig: real-time priority {realtime_priority} refused "
                f"({refused}); running with normal scheduling",
                file=sys.stderr,
                flush=True,
            )

    def ready(rig: VirtualRig) -> None:
        print(rig.path, flush=True)
        extra = f", link {link}" if link else ""
        period = (
            "stepped: one control period per MOTOR command"
            if rig.stepped
            else f"speed {speed:g}x, control period {rig.hello.control_period_us / 1000:g} ms"
        )
        print(
            f"virtual airsled rig: {period}{extra}; Ctrl-C to stop",
            file=sys.stderr,
            flush=True,
        )

    if firmware is not None:
        if faults != Faults():
            raise typer.BadParameter(
                "--firmware runs the real firmware in simavr; fault injection is the Python "
                "emulation's (drop the fault options)"
            )
        from airsled.hardware.firmware_rig import firmware_rig_command

        firmware_rig_command(
            firmware,
            speed=speed,
            seed=seed,
            start_x=start_x,
            boot_delay=boot_delay,
            link=link,
            duration=duration,
            rig_profile=rig_profile,
        )
        return
    profile = None
    if rig_profile is not None:
        profile = dataclasses.replace(load_profile(rig_profile), model="realistic")
    try:
        rig = VirtualRig(
            profile,
            speed=speed,
            seed=seed,
            faults=faults,
            start_x=start_x,
            boot_delay=boot_delay,
            symlink=link,
        )
    except ValueError as exc:  # the link could not be made, start_x off the track
        raise typer.BadParameter(str(exc)) from None
    reason = serve(rig, duration, ready)
    print(f"virtual airsled rig stopped: {reason}", file=sys.stderr, flush=True)
