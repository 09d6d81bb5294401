/*
 * airsled serial protocol, version 1 -- see protocol.h and docs/protocol.md.
 *
 * The decoder keeps at most one frame's worth of bytes. When a candidate frame fails (length
 * out of range, bad CRC) it drops only the first byte and scans the rest again, so a real
 * frame that starts inside garbage or inside a damaged frame is still found. The Python
 * decoder (airsled.hardware.protocol.FrameDecoder) runs the same algorithm.
 */
#include "protocol.h"

#include <string.h>

uint16_t airsled_crc16(uint16_t crc, const uint8_t *data, size_t len)
{
    size_t i;
    uint8_t bit;
    for (i = 0; i < len; ++i) {
        crc ^= (uint16_t)((uint16_t)data[i] << 8);
        for (bit = 0; bit < 8; ++bit) {
            if (crc & 0x8000u) {
                crc = (uint16_t)(((unsigned)crc << 1) ^ 0x1021u);
            } else {
                crc = (uint16_t)((unsigned)crc << 1);
            }
        }
    }
    return crc;
}

size_t airsled_encode_frame(uint8_t type, const uint8_t *payload, uint8_t len, uint8_t *out)
{
    uint16_t crc;
    if (len > AIRSLED_MAX_PAYLOAD) {
        return 0;
    }
    out[0] = AIRSLED_SYNC0;
    out[1] = AIRSLED_SYNC1;
    out[2] = len;
    out[3] = type;
    if (len > 0) {
        memcpy(out + AIRSLED_HEADER_SIZE, payload, len);
    }
    crc = airsled_crc16(0xFFFFu, out + 2, (size_t)len + 2u);
    out[AIRSLED_HEADER_SIZE + len] = (uint8_t)(crc & 0xFFu);
    out[AIRSLED_HEADER_SIZE + len + 1u] = (uint8_t)(crc >> 8);
    return (size_t)AIRSLED_HEADER_SIZE + len + AIRSLED_CRC_SIZE;
}

/* ---- decoder ------------------------------------------------------------------------- */

static void drop_front(airsled_decoder_t *d, uint8_t count)
{
    if (count >= d->n) {
        d->n = 0;
        return;
    }
    memmove(d->buf, d->buf + count, (size_t)(d->n - count));
    d->n = (uint8_t)(d->n - count);
}

static void skip_one(airsled_decoder_t *d)
{
    if (d->bytes_skipped != 0xFFFFu) {
        d->bytes_skipped++;
    }
    drop_front(d, 1);
}

void airsled_decoder_init(airsled_decoder_t *d)
{
    memset(d, 0, sizeof(*d));
}

void airsled_decoder_feed(airsled_decoder_t *d, uint8_t byte)
{
    /* Cannot fill up while the caller drains with airsled_decoder_next after each byte;
     * stay safe if it does not. */
    if (d->n >= AIRSLED_MAX_FRAME) {
        skip_one(d);
    }
    d->buf[d->n++] = byte;
}

int airsled_decoder_next(airsled_decoder_t *d, airsled_frame_t *out)
{
    while (d->n > 0) {
        uint8_t len;
        uint8_t total;
        uint16_t crc;
        uint16_t received;
        if (d->buf[0] != AIRSLED_SYNC0) {
            skip_one(d);
            continue;
        }
        if (d->n < 2) {
            return 0;
        }
        if (d->buf[1] != AIRSLED_SYNC1) {
            skip_one(d);
            continue;
        }
        if (d->n < 3) {
            return 0;
        }
        len = d->buf[2];
        if (len > AIRSLED_MAX_PAYLOAD) {
            skip_one(d);
            continue;
        }
        total = (uint8_t)(AIRSLED_HEADER_SIZE + len + AIRSLED_CRC_SIZE);
        if (d->n < total) {
            return 0;
        }
        crc = airsled_crc16(0xFFFFu, d->buf + 2, (size_t)len + 2u);
        received = (uint16_t)(d->buf[total - 2u] | ((uint16_t)d->buf[total - 1u] << 8));
        if (crc != received) {
            if (d->crc_errors != 0xFFFFu) {
                d->crc_errors++;
            }
            skip_one(d);
            continue;
        }
        out->type = d->buf[3];
        out->len = len;
        if (len > 0) {
            memcpy(out->payload, d->buf + AIRSLED_HEADER_SIZE, len);
        }
        drop_front(d, total);
        return 1;
    }
    return 0;
}

/* ---- little-endian helpers ------------------------------------------------------------ */

static void put_u16(uint8_t *p, uint16_t v)
{
    p[0] = (uint8_t)(v & 0xFFu);
    p[1] = (uint8_t)(v >> 8);
}

static void put_u32(uint8_t *p, uint32_t v)
{
    p[0] = (uint8_t)(v & 0xFFu);
    p[1] = (uint8_t)((v >> 8) & 0xFFu);
    p[2] = (uint8_t)((v >> 16) & 0xFFu);
    p[3] = (uint8_t)(v >> 24);
}

static uint16_t get_u16(const uint8_t *p)
{
    return (uint16_t)(p[0] | ((uint16_t)p[1] << 8));
}

static uint32_t get_u32(const uint8_t *p)
{
    return (uint32_t)p[0] | ((uint32_t)p[1] << 8) | ((uint32_t)p[2] << 16) |
           ((uint32_t)p[3] << 24);
}

/* ---- payloads -------------------------------------------------------------------------- */

uint8_t airsled_pack_hello(const airsled_hello_t *m, uint8_t *p)
{
    uint8_t name_len = m->name_len;
    if (name_len > AIRSLED_HELLO_MAX_NAME) {
        name_len = AIRSLED_HELLO_MAX_NAME;
    }
    p[0] = m->protocol_version;
    p[1] = m->reason;
    p[2] = m->fw_major;
    p[3] = m->fw_minor;
    p[4] = m->fw_patch;
    p[5] = m->samples_per_reading;
    p[6] = m->motor_max;
    p[7] = m->reserved;
    put_u32(p + 8, m->sample_period_us);
    put_u32(p + 12, m->control_period_us);
    put_u32(p + 16, m->failsafe_timeout_us);
    if (name_len > 0) {
        memcpy(p + AIRSLED_HELLO_FIXED_SIZE, m->name, name_len);
    }
    return (uint8_t)(AIRSLED_HELLO_FIXED_SIZE + name_len);
}

int airsled_unpack_hello(const airsled_frame_t *f, airsled_hello_t *m)
{
    const uint8_t *p = f->payload;
    if (f->type != AIRSLED_MSG_HELLO || f->len < AIRSLED_HELLO_FIXED_SIZE) {
        return 0;
    }
    m->protocol_version = p[0];
    m->reason = p[1];
    m->fw_major = p[2];
    m->fw_minor = p[3];
    m->fw_patch = p[4];
    m->samples_per_reading = p[5];
    m->motor_max = p[6];
    m->reserved = p[7];
    m->sample_period_us = get_u32(p + 8);
    m->control_period_us = get_u32(p + 12);
    m->failsafe_timeout_us = get_u32(p + 16);
    m->name_len = (uint8_t)(f->len - AIRSLED_HELLO_FIXED_SIZE);
    memcpy(m->name, p + AIRSLED_HELLO_FIXED_SIZE, m->name_len);
    return 1;
}

uint8_t airsled_pack_reading(const airsled_reading_t *m, uint8_t *p)
{
    put_u16(p, m->seq);
    put_u32(p + 2, m->time_us);
    put_u32(p + 6, (uint32_t)m->position_um);
    put_u16(p + 10, m->code_a);
    put_u16(p + 12, m->code_b);
    p[14] = m->flags;
    return AIRSLED_READING_SIZE;
}

int airsled_unpack_reading(const airsled_frame_t *f, airsled_reading_t *m)
{
    const uint8_t *p = f->payload;
    uint32_t raw;
    if (f->type != AIRSLED_MSG_READING || f->len != AIRSLED_READING_SIZE) {
        return 0;
    }
    m->seq = get_u16(p);
    m->time_us = get_u32(p + 2);
    raw = get_u32(p + 6);
    /* two's complement without relying on implementation-defined conversion */
    m->position_um = (raw & 0x80000000u) ? -(int32_t)(~raw) - 1 : (int32_t)raw;
    m->code_a = get_u16(p + 10);
    m->code_b = get_u16(p + 12);
    m->flags = p[14];
    return 1;
}

uint8_t airsled_pack_status(const airsled_status_t *m, uint8_t *p)
{
    p[0] = m->flags;
    p[1] = m->motor;
    put_u16(p + 2, m->failsafe_trips);
    put_u16(p + 4, m->rx_errors);
    put_u32(p + 6, m->time_us);
    return AIRSLED_STATUS_SIZE;
}

int airsled_unpack_status(const airsled_frame_t *f, airsled_status_t *m)
{
    const uint8_t *p = f->payload;
    if (f->type != AIRSLED_MSG_STATUS || f->len != AIRSLED_STATUS_SIZE) {
        return 0;
    }
    m->flags = p[0];
    m->motor = p[1];
    m->failsafe_trips = get_u16(p + 2);
    m->rx_errors = get_u16(p + 4);
    m->time_us = get_u32(p + 6);
    return 1;
}

uint8_t airsled_pack_pong(const airsled_pong_t *m, uint8_t *p)
{
    put_u16(p, m->nonce);
    put_u32(p + 2, m->time_us);
    return AIRSLED_PONG_SIZE;
}

int airsled_unpack_pong(const airsled_frame_t *f, airsled_pong_t *m)
{
    if (f->type != AIRSLED_MSG_PONG || f->len != AIRSLED_PONG_SIZE) {
        return 0;
    }
    m->nonce = get_u16(f->payload);
    m->time_us = get_u32(f->payload + 2);
    return 1;
}

uint8_t airsled_pack_motor(uint8_t motor, uint8_t *p)
{
    p[0] = motor;
    return AIRSLED_MOTOR_SIZE;
}

int airsled_unpack_motor(const airsled_frame_t *f, uint8_t *motor)
{
    if (f->type != AIRSLED_MSG_MOTOR || f->len != AIRSLED_MOTOR_SIZE ||
        f->payload[0] > AIRSLED_MOTOR_MAX) {
        return 0;
    }
    *motor = f->payload[0];
    return 1;
}

uint8_t airsled_pack_ping(uint16_t nonce, uint8_t *p)
{
    put_u16(p, nonce);
    return AIRSLED_PING_SIZE;
}

int airsled_unpack_ping(const airsled_frame_t *f, uint16_t *nonce)
{
    if (f->type != AIRSLED_MSG_PING || f->len != AIRSLED_PING_SIZE) {
        return 0;
    }
    *nonce = get_u16(f->payload);
    return 1;
}
