"""Calibration: fit a rig profile to measurements from a real rig (paper §3.3, Fig. 2;
docs/calibration.md).

* :mod:`~airsled.calibration.thrust`: propeller force samples -> thrust curve and noise.
* :mod:`~airsled.calibration.sensor`: IR sensor readings -> V(d) = k / d + V0 and a C header.
* :mod:`~airsled.calibration.data`: synthetic data from a profile; the shipped example files.
* :mod:`~airsled.calibration.cli`: the ``airsled calibrate`` commands.

docs/calibration.md says how to take the measurements and what each fitted number means.
"""

from typing import Any

# Imported on first use (numpy, scipy): ``airsled calibrate --help`` imports this package.
_WHERE = {
    "CalibrationError": "csvtable",
    "SensorCalibration": "sensor",
    "SensorReadings": "sensor",
    "firmware_header": "sensor",
    "fit_sensor": "sensor",
    "read_sensor_readings": "sensor",
    "ForceSamples": "thrust",
    "ThrustCalibration": "thrust",
    "fit_thrust": "thrust",
    "plot_thrust": "thrust",
    "read_forces": "thrust",
}
__all__ = sorted(_WHERE)


def __getattr__(name: str) -> Any:
    if name in _WHERE:
        import importlib

        return getattr(importlib.import_module(f"airsled.calibration.{_WHERE[name]}"), name)
    raise AttributeError(f"module 'airsled.calibration' has no attribute {name!r}")
