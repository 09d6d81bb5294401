"""The calibration files' formats and minimum sizes: light constants (no numpy, no scipy), so
that ``airsled calibrate --help`` can quote them without importing the fitting code."""

from __future__ import annotations

__all__ = ["FORCES_HEADER", "MIN_DISTANCES", "MIN_SAMPLES_PER_MOTOR", "SENSOR_HEADER"]

FORCES_HEADER = "motor,force_n[,time_s]"

#: Fewest force samples per motor value (0.2 s at 1 kHz). With 200 samples at the paper's noise
#: (5 mN) the raw std is known to about 4 % (1 sd) and the mean to 0.35 mN (2 mm/s^2, half a
#: step's std), and the three-parameter triangular fit is stable. Telling a triangle from a normal
#: distribution by KS distance needs more: a symmetric one (c = 0.5) has the smaller D in about
#: half the fits at 200 samples and 9 in 10 at 1000. The paper logged 5000 (5 s at 1 kHz).
MIN_SAMPLES_PER_MOTOR = 200

SENSOR_HEADER = "distance_m,adc (or distance_m,volts; position_m in place of distance_m)"

#: Fewest distinct distances: the position form has three parameters; one more checks the shape.
MIN_DISTANCES = 4
