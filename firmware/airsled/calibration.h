/*
 * ADC code -> track position, the firmware's calibration (docs/calibration.md). Plain C.
 *
 * The same model as the simulator (airsled.rig.kernels.code_to_position): the centre of the
 * code's voltage bin, V(d) inverted, d = x + offset; codes at or below the far end of the
 * curve's validity (no reflection) map to track_length + offset.
 */
#ifndef AIRSLED_CALIBRATION_H
#define AIRSLED_CALIBRATION_H

#include <stdint.h>

#ifdef __cplusplus
extern "C" {
#endif

/* Position of the sled (m) for one 10-bit ADC code. */
float airsled_code_to_position(uint16_t code);

/* 1 when a position (m) lies inside the sensor's valid range, else 0. */
int airsled_position_in_range(float x);

/* The pair average in micrometres, rounded half away from zero (as lroundf). */
int32_t airsled_pair_average_um(float position_a, float position_b);

#ifdef __cplusplus
}
#endif

#endif /* AIRSLED_CALIBRATION_H */
