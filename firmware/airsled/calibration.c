/* ADC code -> track position; see calibration.h and config.h. */
#include "calibration.h"

#include <math.h>

#include "config.h"

float airsled_code_to_position(uint16_t code)
{
    const float volts = ((float)code + 0.5f) * AIRSLED_ADC_VREF_V / (float)AIRSLED_ADC_LEVELS;
    const float far = AIRSLED_TRACK_LENGTH_M + AIRSLED_SENSOR_OFFSET_M;
    if (volts - AIRSLED_SENSOR_V0_V <= AIRSLED_SENSOR_K_VM / (far + AIRSLED_SENSOR_OFFSET_M)) {
        return far;
    }
    return AIRSLED_SENSOR_K_VM / (volts - AIRSLED_SENSOR_V0_V) - AIRSLED_SENSOR_OFFSET_M;
}

int airsled_position_in_range(float x)
{
    return x >= AIRSLED_RANGE_MIN_M && x <= AIRSLED_RANGE_MAX_M;
}

int32_t airsled_pair_average_um(float position_a, float position_b)
{
    return (int32_t)lroundf((position_a + position_b) * 0.5f * 1.0e6f);
}
