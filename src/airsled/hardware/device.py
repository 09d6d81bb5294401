"""What the flashed Nano is: its firmware constants, mirrored from ``firmware/airsled/config.h``.

The virtual rig behaves like this device; the serial rig checks what a device announces in its
:class:`~airsled.hardware.protocol.Hello` against it. ``tests/test_hardware_firmware.py`` reads
``config.h`` and checks that every value here matches it and that the calibration matches the
simulator's :class:`~airsled.params.RigProfile` (docs/algorithms.md).
"""

from __future__ import annotations

from dataclasses import dataclass

from airsled.hardware.protocol import PROTOCOL_VERSION, Hello


@dataclass(frozen=True)
class DeviceConfig:
    """The Nano firmware's constants (``config.h``), with units."""

    firmware_version: tuple[int, int, int] = (1, 0, 0)
    name: str = "airsled"
    baud: int = 115200
    """Serial line speed, 8N1."""
    sample_period_us: int = 10_000
    """ADC sampling period (RigProfile.adc_period)."""
    control_period_us: int = 50_000
    """The host's step period the firmware is built for (paper §3.3, 20 Hz)."""
    failsafe_timeout_us: int = 250_000
    """Motor to 0 when no valid MOTOR command arrives for this long (docs/protocol.md)."""
    status_period_us: int = 250_000
    """STATUS is sent at least this often."""
    samples_per_reading: int = 2
    """The Nano averages pairs of samples (paper §4.1; RigProfile.pair_average)."""
    motor_max: int = 100
    range_min_m: float = -0.05
    """Nearest valid position: the sensor's rated 20 cm less a 5 cm allowance (d = 0.15 m)."""
    range_max_m: float = 1.30
    """Farthest valid position: the sensor's rated 150 cm (d = 1.5 m)."""

    def hello(self, reason: int = Hello.BOOT, speed: float = 1.0, stepped: bool = False) -> Hello:
        """The banner this device sends; ``speed`` > 1 scales its periods (virtual rig only).

        ``stepped``: a simulated device in stepped mode (``virtual-rig --speed 0``) advertises
        a control period of 0: it keeps no time of its own, and advances one control period
        for each MOTOR command it receives (docs/protocol.md, "Stepped devices").
        """
        return Hello(
            protocol_version=PROTOCOL_VERSION,
            reason=reason,
            firmware_version=self.firmware_version,
            samples_per_reading=self.samples_per_reading,
            motor_max=self.motor_max,
            sample_period_us=round(self.sample_period_us / speed),
            control_period_us=0 if stepped else round(self.control_period_us / speed),
            failsafe_timeout_us=round(self.failsafe_timeout_us / speed),
            name=self.name,
        )


NANO = DeviceConfig()
"""The firmware as shipped in ``firmware/airsled``."""
