/*
 * airsled serial protocol, version 1 -- framing, CRC and message layouts.
 *
 * Plain C99, no Arduino headers: the same file is compiled into the Nano sketch and into the
 * host-side unit tests (firmware/tests). The normative description is docs/protocol.md; the
 * Python mirror is src/airsled/hardware/protocol.py. Keep the three in step.
 *
 * Frame on the wire (all multi-byte fields little-endian):
 *
 *   0xA5 0x5A | LEN | TYPE | PAYLOAD (LEN bytes, 0..32) | CRC16 low | CRC16 high
 *
 * CRC-16/CCITT-FALSE (poly 0x1021, init 0xFFFF, no reflection, xorout 0) over LEN, TYPE and
 * PAYLOAD. Check value: crc("123456789") = 0x29B1.
 */
#ifndef AIRSLED_PROTOCOL_H
#define AIRSLED_PROTOCOL_H

#include <stddef.h>
#include <stdint.h>

#ifdef __cplusplus
extern "C" {
#endif

#define AIRSLED_PROTOCOL_VERSION 1u

#define AIRSLED_SYNC0 0xA5u
#define AIRSLED_SYNC1 0x5Au
#define AIRSLED_MAX_PAYLOAD 32u
#define AIRSLED_HEADER_SIZE 4u  /* SYNC0 SYNC1 LEN TYPE */
#define AIRSLED_CRC_SIZE 2u
#define AIRSLED_MAX_FRAME (AIRSLED_HEADER_SIZE + AIRSLED_MAX_PAYLOAD + AIRSLED_CRC_SIZE)

/* Message types. Device -> host are 0x01..0x0F, host -> device 0x10..0x1F. */
enum {
    AIRSLED_MSG_HELLO = 0x01,         /* the ready banner, after boot or on request */
    AIRSLED_MSG_READING = 0x02,       /* one pair-averaged distance reading */
    AIRSLED_MSG_STATUS = 0x03,        /* failsafe, sensor range, counters */
    AIRSLED_MSG_PONG = 0x04,          /* answer to PING */
    AIRSLED_MSG_MOTOR = 0x10,         /* motor command 0..100 */
    AIRSLED_MSG_PING = 0x11,          /* liveness check, echoed as PONG */
    AIRSLED_MSG_HELLO_REQUEST = 0x12  /* ask the device to send HELLO again */
};

/* HELLO.reason */
enum { AIRSLED_BOOT = 0, AIRSLED_REQUESTED = 1 };

/* READING.flags */
#define AIRSLED_READING_OUT_OF_RANGE 0x01u

/* STATUS.flags */
#define AIRSLED_STATUS_FAILSAFE 0x01u       /* motor held at 0: no valid MOTOR within timeout */
#define AIRSLED_STATUS_SENSOR_RANGE 0x02u   /* the latest sample was out of the sensor's range */
#define AIRSLED_STATUS_RX_ERROR 0x04u       /* a bad frame arrived since the previous STATUS */

/* Payload sizes (HELLO: fixed part, then 0..12 bytes of ASCII device name). */
#define AIRSLED_HELLO_FIXED_SIZE 20u
#define AIRSLED_HELLO_MAX_NAME (AIRSLED_MAX_PAYLOAD - AIRSLED_HELLO_FIXED_SIZE)
#define AIRSLED_READING_SIZE 15u
#define AIRSLED_STATUS_SIZE 10u
#define AIRSLED_PONG_SIZE 6u
#define AIRSLED_MOTOR_SIZE 1u
#define AIRSLED_PING_SIZE 2u
#define AIRSLED_HELLO_REQUEST_SIZE 0u

#define AIRSLED_MOTOR_MAX 100u

typedef struct {
    uint8_t protocol_version;
    uint8_t reason; /* AIRSLED_BOOT or AIRSLED_REQUESTED */
    uint8_t fw_major, fw_minor, fw_patch;
    uint8_t samples_per_reading; /* the Nano averages this many ADC samples (2) */
    uint8_t motor_max;           /* largest accepted motor value (100) */
    uint8_t reserved;            /* 0 */
    uint32_t sample_period_us;   /* ADC sampling period */
    uint32_t control_period_us;  /* the host's step period this device is built for */
    uint32_t failsafe_timeout_us;
    uint8_t name_len;
    char name[AIRSLED_HELLO_MAX_NAME];
} airsled_hello_t;

typedef struct {
    uint16_t seq;         /* readings since boot, wraps */
    uint32_t time_us;     /* device time of the pair's last sample, us since boot, wraps */
    int32_t position_um;  /* pair average, micrometres along the track */
    uint16_t code_a;      /* raw 10-bit ADC codes of the two samples */
    uint16_t code_b;
    uint8_t flags;        /* AIRSLED_READING_* */
} airsled_reading_t;

typedef struct {
    uint8_t flags;            /* AIRSLED_STATUS_* */
    uint8_t motor;            /* motor value applied now */
    uint16_t failsafe_trips;  /* times the failsafe cut a running motor since boot */
    uint16_t rx_errors;       /* bad or invalid frames received since boot */
    uint32_t time_us;
} airsled_status_t;

typedef struct {
    uint16_t nonce;
    uint32_t time_us;
} airsled_pong_t;

typedef struct {
    uint8_t type;
    uint8_t len;
    uint8_t payload[AIRSLED_MAX_PAYLOAD];
} airsled_frame_t;

/* Stream decoder: feed bytes one at a time, then drain frames with airsled_decoder_next. */
typedef struct {
    uint8_t buf[AIRSLED_MAX_FRAME];
    uint8_t n;
    uint16_t crc_errors;      /* candidate frames rejected by the CRC (saturates) */
    uint16_t bytes_skipped;   /* bytes dropped while hunting for a frame (saturates) */
} airsled_decoder_t;

/* CRC-16/CCITT-FALSE; pass 0xFFFF as crc to start, or a previous result to continue. */
uint16_t airsled_crc16(uint16_t crc, const uint8_t *data, size_t len);

/* Write a frame into out (room for AIRSLED_MAX_FRAME bytes); returns its size, 0 if len > 32. */
size_t airsled_encode_frame(uint8_t type, const uint8_t *payload, uint8_t len, uint8_t *out);

void airsled_decoder_init(airsled_decoder_t *d);
void airsled_decoder_feed(airsled_decoder_t *d, uint8_t byte);
/* Returns 1 and fills *out while a complete, CRC-valid frame is buffered, else 0. */
int airsled_decoder_next(airsled_decoder_t *d, airsled_frame_t *out);

/* Payload packing: each returns the payload length written into p. */
uint8_t airsled_pack_hello(const airsled_hello_t *m, uint8_t *p);
uint8_t airsled_pack_reading(const airsled_reading_t *m, uint8_t *p);
uint8_t airsled_pack_status(const airsled_status_t *m, uint8_t *p);
uint8_t airsled_pack_pong(const airsled_pong_t *m, uint8_t *p);
uint8_t airsled_pack_motor(uint8_t motor, uint8_t *p);
uint8_t airsled_pack_ping(uint16_t nonce, uint8_t *p);

/* Payload unpacking: each returns 1 when the frame has the right type and length, else 0. */
int airsled_unpack_hello(const airsled_frame_t *f, airsled_hello_t *m);
int airsled_unpack_reading(const airsled_frame_t *f, airsled_reading_t *m);
int airsled_unpack_status(const airsled_frame_t *f, airsled_status_t *m);
int airsled_unpack_pong(const airsled_frame_t *f, airsled_pong_t *m);
/* MOTOR: also rejects values above AIRSLED_MOTOR_MAX (not a valid command). */
int airsled_unpack_motor(const airsled_frame_t *f, uint8_t *motor);
int airsled_unpack_ping(const airsled_frame_t *f, uint16_t *nonce);

#ifdef __cplusplus
}
#endif

#endif /* AIRSLED_PROTOCOL_H */
