"""Calibration: fit a rig profile to measurements from a real rig (paper §3.3, Fig. 2; issue #5).

* :mod:`~airsled.calibration.thrust`: propeller force samples -> thrust curve and noise.
* :mod:`~airsled.calibration.sensor`: IR sensor readings -> V(d) = k / d + V0 and a C header.
* :mod:`~airsled.calibration.data`: synthetic data from a profile; the shipped example files.
* :mod:`~airsled.calibration.cli`: the ``airsled calibrate`` commands.

docs/calibration.md says how to take the measurements and what each fitted number means.
"""

from airsled.calibration.csvtable import CalibrationError
from airsled.calibration.sensor import (
    SensorCalibration,
    SensorReadings,
    firmware_header,
    fit_sensor,
    read_sensor_readings,
)
from airsled.calibration.thrust import (
    ForceSamples,
    ThrustCalibration,
    fit_thrust,
    plot_thrust,
    read_forces,
)

__all__ = [
    "CalibrationError",
    "ForceSamples",
    "SensorCalibration",
    "SensorReadings",
    "ThrustCalibration",
    "firmware_header",
    "fit_sensor",
    "fit_thrust",
    "plot_thrust",
    "read_forces",
    "read_sensor_readings",
]
