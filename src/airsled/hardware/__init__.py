"""Running the scheme on a physical rig: the serial protocol, the host's 20 Hz loop, the
virtual rig.

* :mod:`~airsled.hardware.protocol` -- frames, CRC and messages (docs/protocol.md);
* :mod:`~airsled.hardware.link` -- the reader thread that keeps the newest readings;
* :mod:`~airsled.hardware.serial_rig` -- :class:`SerialRig`, the Rig interface over serial;
* :mod:`~airsled.hardware.timing` -- per-step timing records and the timing figure;
* :mod:`~airsled.hardware.virtual_rig` -- a pseudo-terminal that behaves like the Nano
  (``airsled virtual-rig``; the device in :mod:`~airsled.hardware.virtual_nano`, the rig model
  at its pins in :mod:`~airsled.hardware.plant`, the firmware itself in simavr in
  :mod:`~airsled.hardware.firmware_rig`);
* :mod:`~airsled.hardware.device` -- the firmware's constants (firmware/airsled/config.h).
"""

from typing import Any

# Imported on first use (pyserial, numpy): ``airsled virtual-rig --help`` imports this package.
_WHERE = {
    "SerialRig": "serial_rig",
    "open_rig": "serial_rig",
    "parse_rig_spec": "serial_rig",
    "StepTiming": "timing",
    "TimingLog": "timing",
    "plot_timing": "timing",
}
__all__ = sorted(_WHERE)


def __getattr__(name: str) -> Any:
    if name in _WHERE:
        import importlib

        return getattr(importlib.import_module(f"airsled.hardware.{_WHERE[name]}"), name)
    raise AttributeError(f"module 'airsled.hardware' has no attribute {name!r}")
