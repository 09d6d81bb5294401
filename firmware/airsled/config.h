/*
 * airsled firmware configuration: every number the Nano uses, with its unit and source.
 *
 * The calibration and timing constants must match src/airsled/params.py (RigProfile) and
 * src/airsled/hardware/device.py (DeviceConfig); tests/test_hardware_firmware.py checks them.
 * Plain C, no Arduino headers (the host unit tests include it).
 */
#ifndef AIRSLED_CONFIG_H
#define AIRSLED_CONFIG_H

/* Firmware version, reported in HELLO. */
#define AIRSLED_FW_MAJOR 1
#define AIRSLED_FW_MINOR 0
#define AIRSLED_FW_PATCH 0
#define AIRSLED_DEVICE_NAME "airsled"

/* Serial line: 115200 8N1 (the Nano's USB-serial bridge; 2.1 % baud error at 16 MHz, in spec). */
#define AIRSLED_BAUD 115200UL

/* Timing (microseconds). */
#define AIRSLED_SAMPLE_PERIOD_US 10000UL    /* ADC sampling period (RigProfile.adc_period) */
#define AIRSLED_CONTROL_PERIOD_US 50000UL   /* host step period, advertised (paper §3.3, 20 Hz) */
#define AIRSLED_FAILSAFE_TIMEOUT_US 250000UL /* motor to 0 without a valid MOTOR (docs/protocol.md) */
#define AIRSLED_STATUS_PERIOD_US 250000UL   /* STATUS at least this often */
#define AIRSLED_SAMPLES_PER_READING 2       /* the Nano averages pairs (paper §4.1) */

/* A calibrated rig: `airsled calibrate sensor READINGS.csv --out rig.toml
 * --header firmware/airsled/airsled_calibration.h` writes this header next to the sketch, and its
 * values replace the defaults below (docs/calibration.md). Without it the defaults stand. */
#if defined(__has_include)
#if __has_include("airsled_calibration.h")
#include "airsled_calibration.h"
#endif
#endif

/* IR sensor calibration (docs/algorithms.md, Sharp GP2Y0A02YK0F fit; RigProfile.sensor_*):
 * V(d) = K / d + V0 with d = x + OFFSET. */
#ifndef AIRSLED_SENSOR_K_VM
#define AIRSLED_SENSOR_K_VM 0.4846f  /* V*m: 2.5 V at 0.2 m, 0.4 V at 1.5 m (datasheet fit) */
#endif
#ifndef AIRSLED_SENSOR_V0_V
#define AIRSLED_SENSOR_V0_V 0.077f   /* V */
#endif
#ifndef AIRSLED_SENSOR_OFFSET_M
#define AIRSLED_SENSOR_OFFSET_M 0.20f /* m: x = 0 sits 20 cm from the sensor */
#endif
#ifndef AIRSLED_TRACK_LENGTH_M
#define AIRSLED_TRACK_LENGTH_M 1.2f  /* m (paper §3.3) */
#endif

/* ADC: 10 bit against AVCC = 5 V (ATmega328P datasheet). */
#ifndef AIRSLED_ADC_VREF_V
#define AIRSLED_ADC_VREF_V 5.0f
#endif
#ifndef AIRSLED_ADC_LEVELS
#define AIRSLED_ADC_LEVELS 1024
#endif

/* Valid sensor range as track positions: the GP2Y0A02's rated 20-150 cm (d in [0.15, 1.5] m
 * with 5 cm allowance at the near end for the fold of its curve) -> x in [-0.05, 1.30] m. */
#ifndef AIRSLED_RANGE_MIN_M
#define AIRSLED_RANGE_MIN_M (-0.05f)
#endif
#ifndef AIRSLED_RANGE_MAX_M
#define AIRSLED_RANGE_MAX_M 1.30f
#endif

#endif /* AIRSLED_CONFIG_H */
