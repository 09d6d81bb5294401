/*
 * Host-side unit tests of the firmware's plain-C protocol and calibration code.
 *
 *   make -C firmware/tests test         # build with gcc and run; last line is the summary
 *
 * The binary also serves the Python tests (tests/test_hardware_firmware.py), which compare it
 * with the Python implementation byte for byte:
 *   test_protocol --decode        read a byte stream on stdin, print one line per frame
 *                                 ("TYPE HEXPAYLOAD"), then "crc_errors=N skipped=M"
 *   test_protocol --encode T HEX  print the frame of type T (decimal) and payload HEX
 *   test_protocol --calibration   print "code position_m" for every ADC code 0..1023
 */
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "calibration.h"
#include "config.h"
#include "protocol.h"

static int checks_run;
static int checks_failed;

#define CHECK(cond)                                                                   \
    do {                                                                              \
        checks_run++;                                                                 \
        if (!(cond)) {                                                                \
            checks_failed++;                                                          \
            fprintf(stderr, "FAIL %s:%d: %s\n", __FILE__, __LINE__, #cond);           \
        }                                                                             \
    } while (0)

/* Feed bytes and collect up to max frames. */
static int decode_all(airsled_decoder_t *d, const uint8_t *bytes, size_t n,
                      airsled_frame_t *frames, int max)
{
    int count = 0;
    size_t i;
    airsled_frame_t f;
    for (i = 0; i < n; ++i) {
        airsled_decoder_feed(d, bytes[i]);
        while (airsled_decoder_next(d, &f)) {
            if (count < max) {
                frames[count] = f;
            }
            count++;
        }
    }
    return count;
}

static void test_crc_check_value(void)
{
    const uint8_t text[] = "123456789";
    CHECK(airsled_crc16(0xFFFFu, text, 9) == 0x29B1u);
    CHECK(airsled_crc16(0xFFFFu, text, 0) == 0xFFFFu);
    /* continuing a CRC over a split buffer gives the same result */
    CHECK(airsled_crc16(airsled_crc16(0xFFFFu, text, 4), text + 4, 5) == 0x29B1u);
}

static void test_motor_frame_bytes(void)
{
    /* the example of docs/protocol.md: MOTOR 50 */
    uint8_t payload[1];
    uint8_t frame[AIRSLED_MAX_FRAME];
    const uint8_t expected[] = {0xA5, 0x5A, 0x01, 0x10, 0x32, 0x00, 0x00};
    size_t n = airsled_encode_frame(AIRSLED_MSG_MOTOR, payload, airsled_pack_motor(50, payload),
                                    frame);
    uint16_t crc = airsled_crc16(0xFFFFu, frame + 2, 3);
    CHECK(n == 7);
    CHECK(memcmp(frame, expected, 5) == 0);
    CHECK(frame[5] == (crc & 0xFF) && frame[6] == (crc >> 8));
    CHECK(airsled_encode_frame(AIRSLED_MSG_MOTOR, payload, AIRSLED_MAX_PAYLOAD + 1, frame) == 0);
}

static void test_round_trips(void)
{
    airsled_decoder_t d;
    airsled_frame_t frames[4];
    uint8_t payload[AIRSLED_MAX_PAYLOAD];
    uint8_t stream[4 * AIRSLED_MAX_FRAME];
    size_t n = 0;
    airsled_hello_t hello, hello2;
    airsled_reading_t reading, reading2;
    airsled_status_t status, status2;
    airsled_pong_t pong, pong2;

    memset(&hello, 0, sizeof(hello));
    hello.protocol_version = AIRSLED_PROTOCOL_VERSION;
    hello.reason = AIRSLED_BOOT;
    hello.fw_major = 1;
    hello.samples_per_reading = 2;
    hello.motor_max = 100;
    hello.sample_period_us = 10000;
    hello.control_period_us = 50000;
    hello.failsafe_timeout_us = 250000;
    hello.name_len = 7;
    memcpy(hello.name, "airsled", 7);
    n += airsled_encode_frame(AIRSLED_MSG_HELLO, payload, airsled_pack_hello(&hello, payload),
                              stream + n);

    reading.seq = 65535;
    reading.time_us = 0xFFFFFFF0u;
    reading.position_um = -101515;
    reading.code_a = 1023;
    reading.code_b = 0;
    reading.flags = AIRSLED_READING_OUT_OF_RANGE;
    n += airsled_encode_frame(AIRSLED_MSG_READING, payload,
                              airsled_pack_reading(&reading, payload), stream + n);

    status.flags = AIRSLED_STATUS_FAILSAFE | AIRSLED_STATUS_RX_ERROR;
    status.motor = 0;
    status.failsafe_trips = 3;
    status.rx_errors = 513;
    status.time_us = 123456789u;
    n += airsled_encode_frame(AIRSLED_MSG_STATUS, payload, airsled_pack_status(&status, payload),
                              stream + n);

    pong.nonce = 0xBEEF;
    pong.time_us = 42;
    n += airsled_encode_frame(AIRSLED_MSG_PONG, payload, airsled_pack_pong(&pong, payload),
                              stream + n);

    airsled_decoder_init(&d);
    CHECK(decode_all(&d, stream, n, frames, 4) == 4);
    CHECK(airsled_unpack_hello(&frames[0], &hello2));
    CHECK(hello2.control_period_us == 50000 && hello2.failsafe_timeout_us == 250000);
    CHECK(hello2.name_len == 7 && memcmp(hello2.name, "airsled", 7) == 0);
    CHECK(airsled_unpack_reading(&frames[1], &reading2));
    CHECK(reading2.seq == 65535 && reading2.time_us == 0xFFFFFFF0u);
    CHECK(reading2.position_um == -101515 && reading2.code_a == 1023 && reading2.code_b == 0);
    CHECK(reading2.flags == AIRSLED_READING_OUT_OF_RANGE);
    CHECK(airsled_unpack_status(&frames[2], &status2));
    CHECK(status2.flags == status.flags && status2.failsafe_trips == 3);
    CHECK(status2.rx_errors == 513 && status2.time_us == 123456789u);
    CHECK(airsled_unpack_pong(&frames[3], &pong2));
    CHECK(pong2.nonce == 0xBEEF && pong2.time_us == 42);
    /* a frame of one type does not unpack as another */
    CHECK(!airsled_unpack_status(&frames[1], &status2));
    CHECK(d.crc_errors == 0 && d.bytes_skipped == 0);
}

static void test_motor_validation(void)
{
    airsled_frame_t f;
    uint8_t motor = 77;
    f.type = AIRSLED_MSG_MOTOR;
    f.len = 1;
    f.payload[0] = 100;
    CHECK(airsled_unpack_motor(&f, &motor) && motor == 100);
    f.payload[0] = 101;
    CHECK(!airsled_unpack_motor(&f, &motor) && motor == 100);
    f.len = 2;
    f.payload[0] = 10;
    CHECK(!airsled_unpack_motor(&f, &motor));
}

static void test_resync_after_garbage(void)
{
    /* garbage that contains sync bytes and a huge length, a frame with a flipped bit, then
     * a good frame: only the good frame comes out. */
    airsled_decoder_t d;
    airsled_frame_t frames[4];
    uint8_t stream[128];
    uint8_t payload[2];
    size_t n = 0;
    const uint8_t garbage[] = {0x00, 0xA5, 0xA5, 0x5A, 0xFF, 0x13, 0xA5, 0x5A, 0x20, 0x02};
    uint16_t nonce = 0;
    memcpy(stream, garbage, sizeof(garbage));
    n += sizeof(garbage);
    n += airsled_encode_frame(AIRSLED_MSG_PING, payload, airsled_pack_ping(7, payload),
                              stream + n);
    stream[n - 3] ^= 0x04; /* corrupt the payload of that first PING */
    n += airsled_encode_frame(AIRSLED_MSG_PING, payload, airsled_pack_ping(8, payload),
                              stream + n);
    /* the garbage ends in a header claiming 32 bytes: the good frame comes out only once
     * enough bytes have followed to reject that header (here: idle-line zeros) */
    memset(stream + n, 0, 40);
    n += 40;
    airsled_decoder_init(&d);
    CHECK(decode_all(&d, stream, n, frames, 4) == 1);
    CHECK(airsled_unpack_ping(&frames[0], &nonce) && nonce == 8);
    CHECK(d.crc_errors >= 1);
    CHECK(d.bytes_skipped > 0);
}

static void test_frame_inside_rejected_frame(void)
{
    /* a header claiming 32 bytes swallows a real frame; the CRC fails, and the rescan finds
     * the real frame inside the rejected one. */
    airsled_decoder_t d;
    airsled_frame_t frames[4];
    uint8_t stream[80];
    uint8_t payload[2];
    size_t n = 0;
    uint16_t nonce = 0;
    stream[n++] = AIRSLED_SYNC0;
    stream[n++] = AIRSLED_SYNC1;
    stream[n++] = 32;
    stream[n++] = AIRSLED_MSG_READING;
    n += airsled_encode_frame(AIRSLED_MSG_PING, payload, airsled_pack_ping(0x1234, payload),
                              stream + n);
    while (n < 4 + 32 + 2) {
        stream[n++] = 0x11;
    }
    airsled_decoder_init(&d);
    CHECK(decode_all(&d, stream, n, frames, 4) == 1);
    CHECK(airsled_unpack_ping(&frames[0], &nonce) && nonce == 0x1234);
    CHECK(d.crc_errors == 1);
}

static void test_truncated_then_completed(void)
{
    airsled_decoder_t d;
    airsled_frame_t f;
    uint8_t payload[AIRSLED_MAX_PAYLOAD];
    uint8_t frame[AIRSLED_MAX_FRAME];
    airsled_status_t status;
    size_t i;
    size_t n;
    memset(&status, 0, sizeof(status));
    n = airsled_encode_frame(AIRSLED_MSG_STATUS, payload, airsled_pack_status(&status, payload),
                             frame);
    airsled_decoder_init(&d);
    for (i = 0; i + 1 < n; ++i) {
        airsled_decoder_feed(&d, frame[i]);
        CHECK(!airsled_decoder_next(&d, &f));
    }
    airsled_decoder_feed(&d, frame[n - 1]);
    CHECK(airsled_decoder_next(&d, &f) && f.type == AIRSLED_MSG_STATUS);
    CHECK(!airsled_decoder_next(&d, &f));
}

static int contains(const uint8_t *hay, size_t n, const uint8_t *needle, size_t m)
{
    size_t i;
    for (i = 0; i + m <= n; ++i) {
        if (memcmp(hay + i, needle, m) == 0) {
            return 1;
        }
    }
    return 0;
}

static void test_random_noise(void)
{
    /* 200 000 pseudo-random bytes: the decoder never holds more than one frame, and every
     * frame it emits is made of bytes that were really on the line, CRC included (so it
     * passed the CRC check on real data). Frames found by a rescan end at most one maximal
     * frame before the byte that completed them. */
    enum { HISTORY = 2 * AIRSLED_MAX_FRAME };
    airsled_decoder_t d;
    airsled_frame_t f;
    uint8_t history[HISTORY];
    uint32_t state = 12345u;
    long i;
    int overflow = 0;
    int not_on_line = 0;
    int emitted = 0;
    memset(history, 0, sizeof(history));
    airsled_decoder_init(&d);
    for (i = 0; i < 200000; ++i) {
        uint8_t byte;
        state = state * 1664525u + 1013904223u;
        /* plenty of sync bytes and short lengths, so that many candidates reach the CRC */
        switch ((state >> 16) & 7u) {
        case 0: byte = AIRSLED_SYNC0; break;
        case 1: byte = AIRSLED_SYNC1; break;
        case 2: byte = (uint8_t)((state >> 8) & 7u); break;
        default: byte = (uint8_t)(state >> 24); break;
        }
        memmove(history, history + 1, HISTORY - 1);
        history[HISTORY - 1] = byte;
        airsled_decoder_feed(&d, byte);
        if (d.n > AIRSLED_MAX_FRAME) {
            overflow++;
        }
        while (airsled_decoder_next(&d, &f)) {
            uint8_t frame[AIRSLED_MAX_FRAME];
            size_t n = airsled_encode_frame(f.type, f.payload, f.len, frame);
            emitted++;
            if (!contains(history, HISTORY, frame, n)) {
                not_on_line++;
            }
        }
    }
    CHECK(overflow == 0);
    CHECK(not_on_line == 0);
    CHECK(d.crc_errors > 0);
    (void)emitted;
}

static void test_calibration(void)
{
    /* x = 0 (d = 0.2 m): V = 0.4846/0.2 + 0.077 = 2.500 V -> code 512 */
    float x512 = airsled_code_to_position(512);
    float x_far = airsled_code_to_position(0);
    CHECK(x512 > -0.002f && x512 < 0.002f);
    CHECK(x_far == AIRSLED_TRACK_LENGTH_M + AIRSLED_SENSOR_OFFSET_M);
    CHECK(!airsled_position_in_range(x_far));
    CHECK(airsled_position_in_range(0.6f));
    CHECK(airsled_position_in_range(x512));
    CHECK(!airsled_position_in_range(airsled_code_to_position(1023)));
    /* monotone: more volts, nearer */
    {
        int code;
        int monotone = 1;
        for (code = 1; code < AIRSLED_ADC_LEVELS; ++code) {
            if (airsled_code_to_position((uint16_t)code) > airsled_code_to_position((uint16_t)(code - 1))) {
                monotone = 0;
            }
        }
        CHECK(monotone);
    }
    CHECK(airsled_pair_average_um(0.6f, 0.6f) == 600000);
    CHECK(airsled_pair_average_um(-0.1f, -0.1f) == -100000);
}

static int hex_value(char c)
{
    if (c >= '0' && c <= '9') return c - '0';
    if (c >= 'a' && c <= 'f') return c - 'a' + 10;
    if (c >= 'A' && c <= 'F') return c - 'A' + 10;
    return -1;
}

static int run_decode(void)
{
    airsled_decoder_t d;
    airsled_frame_t f;
    int c;
    airsled_decoder_init(&d);
    while ((c = getchar()) != EOF) {
        airsled_decoder_feed(&d, (uint8_t)c);
        while (airsled_decoder_next(&d, &f)) {
            int i;
            printf("%u ", f.type);
            for (i = 0; i < f.len; ++i) {
                printf("%02x", f.payload[i]);
            }
            printf("\n");
        }
    }
    printf("crc_errors=%u skipped=%u\n", d.crc_errors, d.bytes_skipped);
    return 0;
}

static int run_encode(const char *type, const char *hex)
{
    uint8_t payload[AIRSLED_MAX_PAYLOAD + 1];
    uint8_t frame[AIRSLED_MAX_FRAME];
    size_t len = strlen(hex) / 2;
    size_t i;
    size_t n;
    if (len > AIRSLED_MAX_PAYLOAD) {
        return 2;
    }
    for (i = 0; i < len; ++i) {
        payload[i] = (uint8_t)(hex_value(hex[2 * i]) * 16 + hex_value(hex[2 * i + 1]));
    }
    n = airsled_encode_frame((uint8_t)atoi(type), payload, (uint8_t)len, frame);
    for (i = 0; i < n; ++i) {
        printf("%02x", frame[i]);
    }
    printf("\n");
    return 0;
}

static int run_calibration(void)
{
    int code;
    for (code = 0; code < AIRSLED_ADC_LEVELS; ++code) {
        printf("%d %.9g\n", code, (double)airsled_code_to_position((uint16_t)code));
    }
    return 0;
}

/* xorshift32: the fuzz below is reproducible from its printed seed */
static uint32_t fuzz_next(uint32_t *state)
{
    uint32_t x = *state;
    x ^= x << 13;
    x ^= x >> 17;
    x ^= x << 5;
    *state = x;
    return x;
}

static void test_fuzz_mutated_frames(uint32_t seed, long rounds)
{
    /* Random valid frames with garbage between them, then mutated (bits flipped, bytes
     * inserted, deleted, duplicated; the stream cut anywhere). The decoder must never crash
     * (the sanitizers watch), never hold more than a frame, never emit a frame whose bytes
     * (CRC included) were not on the line, and always resynchronise: clean frames sent after
     * the mutated stream, behind one idle frame's worth of zeros, all come out, in order. */
    enum { CAP = 512, CLEAN = 4 };
    uint32_t state = seed ? seed : 1u;
    long round;
    int invented = 0, overflow = 0, lost_after = 0, emitted = 0;
    for (round = 0; round < rounds; ++round) {
        uint8_t stream[CAP], clean[CLEAN * AIRSLED_MAX_FRAME + AIRSLED_MAX_FRAME];
        size_t n = 0, nc = 0, i;
        int k, frames = (int)(fuzz_next(&state) % 5u), mutations;
        airsled_decoder_t d;
        airsled_frame_t f, want[CLEAN], got;
        int seen = 0;
        for (k = 0; k < frames; ++k) {
            uint8_t payload[AIRSLED_MAX_PAYLOAD];
            uint8_t len = (uint8_t)(fuzz_next(&state) % (AIRSLED_MAX_PAYLOAD + 1u));
            uint8_t type = (uint8_t)fuzz_next(&state);
            size_t g = fuzz_next(&state) % 12u;
            for (i = 0; i < len; ++i) {
                payload[i] = (uint8_t)fuzz_next(&state);
            }
            for (i = 0; i < g && n < CAP; ++i) { /* garbage, rich in sync bytes */
                uint32_t r = fuzz_next(&state);
                stream[n++] = (r & 3u) == 0 ? AIRSLED_SYNC0
                            : (r & 3u) == 1 ? AIRSLED_SYNC1 : (uint8_t)(r >> 8);
            }
            if (n + AIRSLED_MAX_FRAME <= CAP) {
                n += airsled_encode_frame(type, payload, len, stream + n);
            }
        }
        mutations = (int)(fuzz_next(&state) % 6u);
        for (k = 0; k < mutations && n > 0; ++k) {
            size_t at = fuzz_next(&state) % n;
            switch (fuzz_next(&state) % 4u) {
            case 0: stream[at] ^= (uint8_t)(1u << (fuzz_next(&state) % 8u)); break;
            case 1: /* insert a byte */
                if (n < CAP) {
                    memmove(stream + at + 1, stream + at, n - at);
                    stream[at] = (uint8_t)fuzz_next(&state);
                    n++;
                }
                break;
            case 2: /* delete a byte */
                memmove(stream + at, stream + at + 1, n - at - 1);
                n--;
                break;
            default: /* duplicate a byte */
                if (n < CAP) {
                    memmove(stream + at + 1, stream + at, n - at);
                    n++;
                }
                break;
            }
        }
        if (fuzz_next(&state) % 4u == 0) {
            n = fuzz_next(&state) % (n + 1); /* cut anywhere */
        }
        airsled_decoder_init(&d);
        for (i = 0; i < n; ++i) {
            airsled_decoder_feed(&d, stream[i]);
            if (d.n > AIRSLED_MAX_FRAME) {
                overflow++;
            }
            while (airsled_decoder_next(&d, &f)) {
                uint8_t frame[AIRSLED_MAX_FRAME];
                size_t m = airsled_encode_frame(f.type, f.payload, f.len, frame);
                emitted++;
                if (!contains(stream, n, frame, m)) {
                    invented++;
                }
            }
        }
        /* resynchronisation: idle zeros (a false header's worth), then clean frames */
        memset(clean, 0, AIRSLED_MAX_FRAME);
        nc = AIRSLED_MAX_FRAME;
        for (k = 0; k < CLEAN; ++k) {
            want[k].type = (uint8_t)(0x01u + fuzz_next(&state) % 4u);
            want[k].len = (uint8_t)(fuzz_next(&state) % (AIRSLED_MAX_PAYLOAD + 1u));
            for (i = 0; i < want[k].len; ++i) {
                want[k].payload[i] = (uint8_t)fuzz_next(&state);
            }
            nc += airsled_encode_frame(want[k].type, want[k].payload, want[k].len, clean + nc);
        }
        for (i = 0; i < nc; ++i) {
            airsled_decoder_feed(&d, clean[i]);
            while (airsled_decoder_next(&d, &got)) {
                /* frames from a mutated header may come out first; then exactly want[] */
                if (seen < CLEAN && got.type == want[seen].type && got.len == want[seen].len
                    && memcmp(got.payload, want[seen].payload, got.len) == 0) {
                    seen++;
                }
            }
        }
        if (seen != CLEAN) {
            lost_after++;
        }
    }
    printf("fuzz: seed %u, %ld rounds, %d frames emitted from mutated streams\n",
           (unsigned)seed, rounds, emitted);
    CHECK(overflow == 0);
    CHECK(invented == 0);
    CHECK(lost_after == 0);
}

int main(int argc, char **argv)
{
    if (argc >= 2 && strcmp(argv[1], "--decode") == 0) {
        return run_decode();
    }
    if (argc >= 4 && strcmp(argv[1], "--encode") == 0) {
        return run_encode(argv[2], argv[3]);
    }
    if (argc >= 2 && strcmp(argv[1], "--calibration") == 0) {
        return run_calibration();
    }
    test_crc_check_value();
    test_motor_frame_bytes();
    test_round_trips();
    test_motor_validation();
    test_resync_after_garbage();
    test_frame_inside_rejected_frame();
    test_truncated_then_completed();
    test_random_noise();
    test_fuzz_mutated_frames(getenv("AIRSLED_FUZZ_SEED")
                                 ? (uint32_t)strtoul(getenv("AIRSLED_FUZZ_SEED"), NULL, 0)
                                 : 0x5EEDu,
                             getenv("AIRSLED_FUZZ_ROUNDS")
                                 ? strtol(getenv("AIRSLED_FUZZ_ROUNDS"), NULL, 0)
                                 : 20000);
    test_calibration();
    printf("firmware protocol tests: %d checks, %d failed -- %s\n", checks_run, checks_failed,
           checks_failed ? "FAIL" : "PASS");
    return checks_failed ? 1 : 0;
}
