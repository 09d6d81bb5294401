/*
 * airsled -- firmware for the air-sled rig's Arduino Nano (ATmega328P, 16 MHz).
 *
 * What it does (paper §4.1, docs/algorithms.md, docs/protocol.md):
 *   - samples the IR distance sensor on A0 every 10 ms, converts the 10-bit ADC code to a
 *     track position (calibration.c), averages pairs of samples and streams each pair as a
 *     READING frame: the host reads the two newest and averages them again;
 *   - takes MOTOR commands 0..100 and drives the motor board's PWM input on D5;
 *   - failsafe: no valid MOTOR command for 250 ms -> motor 0 (the sled slides to the padded
 *     bottom end, the rig's safe rest), reported in STATUS;
 *   - sends the HELLO banner after boot (opening the port resets the Nano through DTR; the
 *     bootloader runs 0.5-1 s first) and again on HELLO_REQUEST.
 *
 * Wiring: sensor output -> A0 (10 uF across the sensor's supply against its current spikes);
 *         motor board PWM/throttle input -> D5; common ground.
 * Build:  firmware/build.sh (Debian gcc-avr + arduino-core-avr) or the Arduino IDE.
 */
#include <avr/sleep.h>

#include "calibration.h"
#include "config.h"
#include "protocol.h"

// D5 is OC0B: Timer0 fast PWM (~977 Hz), the timer that also runs micros(). Pins 5/6 are the
// fast-PWM ones; simavr 1.6 does not model the phase-correct PWM of Timers 1 and 2.
static const uint8_t MOTOR_PIN = 5;
static const uint8_t SENSOR_PIN = A0;

static airsled_decoder_t decoder;
static uint16_t invalid_frames;     // well-formed frames we could not accept
static uint16_t rx_errors_reported; // rx error count in the previous STATUS

static uint8_t motor;               // motor value applied now, 0..100
static bool failsafe;               // true: motor held at 0 (no valid command in time)
static uint16_t failsafe_trips;
static uint32_t last_command_us;

static uint32_t next_sample_us;
static uint32_t last_status_us;
static uint16_t reading_seq;
static uint8_t samples_in_pair;
static float first_position;
static uint16_t first_code;
static bool first_out_of_range;
static bool sensor_out_of_range;

static void send_frame(uint8_t type, const uint8_t *payload, uint8_t len)
{
    uint8_t frame[AIRSLED_MAX_FRAME];
    size_t n = airsled_encode_frame(type, payload, len, frame);
    Serial.write(frame, n);
}

static void send_hello(uint8_t reason)
{
    airsled_hello_t hello;
    uint8_t payload[AIRSLED_MAX_PAYLOAD];
    hello.protocol_version = AIRSLED_PROTOCOL_VERSION;
    hello.reason = reason;
    hello.fw_major = AIRSLED_FW_MAJOR;
    hello.fw_minor = AIRSLED_FW_MINOR;
    hello.fw_patch = AIRSLED_FW_PATCH;
    hello.samples_per_reading = AIRSLED_SAMPLES_PER_READING;
    hello.motor_max = AIRSLED_MOTOR_MAX;
    hello.reserved = 0;
    hello.sample_period_us = AIRSLED_SAMPLE_PERIOD_US;
    hello.control_period_us = AIRSLED_CONTROL_PERIOD_US;
    hello.failsafe_timeout_us = AIRSLED_FAILSAFE_TIMEOUT_US;
    hello.name_len = sizeof(AIRSLED_DEVICE_NAME) - 1;
    memcpy(hello.name, AIRSLED_DEVICE_NAME, hello.name_len);
    send_frame(AIRSLED_MSG_HELLO, payload, airsled_pack_hello(&hello, payload));
}

static uint16_t rx_errors()
{
    return (uint16_t)(decoder.crc_errors + invalid_frames);
}

static void send_status(uint32_t now)
{
    airsled_status_t status;
    uint8_t payload[AIRSLED_STATUS_SIZE];
    status.flags = 0;
    if (failsafe) {
        status.flags |= AIRSLED_STATUS_FAILSAFE;
    }
    if (sensor_out_of_range) {
        status.flags |= AIRSLED_STATUS_SENSOR_RANGE;
    }
    if (rx_errors() != rx_errors_reported) {
        status.flags |= AIRSLED_STATUS_RX_ERROR;
    }
    status.motor = motor;
    status.failsafe_trips = failsafe_trips;
    status.rx_errors = rx_errors();
    status.time_us = now;
    rx_errors_reported = status.rx_errors;
    last_status_us = now;
    send_frame(AIRSLED_MSG_STATUS, payload, airsled_pack_status(&status, payload));
}

static void set_motor(uint8_t value)
{
    motor = value;
    // 0..100 -> duty 0..255, rounded; analogWrite(pin, 0) drives the pin low (PWM off).
    analogWrite(MOTOR_PIN, (uint8_t)(((uint16_t)value * 255u + 50u) / 100u));
}

static void handle_frame(const airsled_frame_t *frame, uint32_t now)
{
    uint8_t value;
    uint16_t nonce;
    if (airsled_unpack_motor(frame, &value)) {
        set_motor(value);
        last_command_us = now;
        if (failsafe) {
            failsafe = false;
            send_status(now);
        }
    } else if (airsled_unpack_ping(frame, &nonce)) {
        airsled_pong_t pong;
        uint8_t payload[AIRSLED_PONG_SIZE];
        pong.nonce = nonce;
        pong.time_us = now;
        send_frame(AIRSLED_MSG_PONG, payload, airsled_pack_pong(&pong, payload));
    } else if (frame->type == AIRSLED_MSG_HELLO_REQUEST && frame->len == 0) {
        send_hello(AIRSLED_REQUESTED);
    } else {
        invalid_frames++;
    }
}

static void sample_sensor(uint32_t now)
{
    uint16_t code = (uint16_t)analogRead(SENSOR_PIN);
    float position = airsled_code_to_position(code);
    bool out_of_range = !airsled_position_in_range(position);
    sensor_out_of_range = out_of_range;
    if (samples_in_pair == 0) {
        first_position = position;
        first_code = code;
        first_out_of_range = out_of_range;
        samples_in_pair = 1;
        return;
    }
    airsled_reading_t reading;
    uint8_t payload[AIRSLED_READING_SIZE];
    reading.seq = reading_seq++;
    reading.time_us = now;
    reading.position_um = airsled_pair_average_um(first_position, position);
    reading.code_a = first_code;
    reading.code_b = code;
    reading.flags = (first_out_of_range || out_of_range) ? AIRSLED_READING_OUT_OF_RANGE : 0;
    samples_in_pair = 0;
    send_frame(AIRSLED_MSG_READING, payload, airsled_pack_reading(&reading, payload));
}

void setup()
{
    pinMode(MOTOR_PIN, OUTPUT);
    set_motor(0);
    failsafe = true;  // no command yet: held at 0, but not counted as a trip
    airsled_decoder_init(&decoder);
    Serial.begin(AIRSLED_BAUD);
    set_sleep_mode(SLEEP_MODE_IDLE);
    uint32_t now = micros();
    send_hello(AIRSLED_BOOT);
    send_status(now);
    next_sample_us = now + AIRSLED_SAMPLE_PERIOD_US;
}

void loop()
{
    uint32_t now = micros();

    while (Serial.available() > 0) {
        airsled_frame_t frame;
        airsled_decoder_feed(&decoder, (uint8_t)Serial.read());
        while (airsled_decoder_next(&decoder, &frame)) {
            handle_frame(&frame, now);
        }
    }

    // The failsafe first: a sample (analogRead, the calibration, a frame) takes ~0.4 ms, which
    // would otherwise add to the failsafe's latency of up to one Timer0 tick.
    if (!failsafe && now - last_command_us >= AIRSLED_FAILSAFE_TIMEOUT_US) {
        set_motor(0);
        failsafe = true;
        failsafe_trips++;
        send_status(now);
    }

    if ((int32_t)(now - next_sample_us) >= 0) {
        // Fixed rate: the schedule advances by whole periods, never from "now", so it
        // does not drift with the loop's own timing.
        next_sample_us += AIRSLED_SAMPLE_PERIOD_US;
        sample_sensor(now);
    }

    if (now - last_status_us >= AIRSLED_STATUS_PERIOD_US) {
        send_status(now);
    }

    // Idle until the next interrupt (Timer0 ticks every 1.024 ms, a received byte wakes at
    // once): nothing is due before the next sample.
    if (Serial.available() == 0 && (int32_t)(micros() - next_sample_us) < 0) {
        sleep_mode();
    }
}
