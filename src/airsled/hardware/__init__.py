"""Running the scheme on a physical rig: the serial protocol, the host's 20 Hz loop, the
virtual rig.

* :mod:`~airsled.hardware.protocol` -- frames, CRC and messages (docs/protocol.md);
* :mod:`~airsled.hardware.link` -- the reader thread that keeps the newest readings;
* :mod:`~airsled.hardware.serial_rig` -- :class:`SerialRig`, the Rig interface over serial;
* :mod:`~airsled.hardware.timing` -- per-step timing records and the timing figure;
* :mod:`~airsled.hardware.virtual_rig` -- a pseudo-terminal that behaves like the Nano;
* :mod:`~airsled.hardware.device` -- the firmware's constants (firmware/airsled/config.h).
"""

from airsled.hardware.serial_rig import SerialRig, open_rig, parse_rig_spec
from airsled.hardware.timing import StepTiming, TimingLog, plot_timing

__all__ = ["SerialRig", "StepTiming", "TimingLog", "open_rig", "parse_rig_spec", "plot_timing"]
