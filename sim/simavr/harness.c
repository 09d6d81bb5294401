/*
 * airsled-simavr -- the airsled Nano firmware (the very ELF a user flashes) running in simavr,
 * cycle-counted, with its I/O on a tiny line protocol. docs/firmware.md explains the design.
 *
 *   airsled-simavr [options] FIRMWARE.elf      (controller on stdin/stdout)
 *
 * The harness is the microcontroller and nothing else: an ATmega328P at 16 MHz with VCC = AVCC
 * = AREF = 5 V (set before the ELF is loaded: the ADC would silently scale against 3.3 V). The
 * physics, the IR sensor's curve and noise, the motor board and the pseudo-terminal the host
 * opens all live in Python (src/airsled/hardware/firmware_rig.py), so the project keeps one
 * rig model. What crosses this process boundary is what crosses the Nano's pins:
 *
 *   UART0 TX/RX bytes, the ADC0 input voltage (asked for at a conversion trigger, unless the
 *   controller said it still holds), the motor pin's PWM duty (read from the Timer0 registers
 *   and the port), and RESET (the DTR pulse).
 *
 * Time: the simulated clock is the cycle counter (16 cycles per microsecond). At --speed K > 0
 * the harness throttles by cycle count, so simulated time runs K times the wall clock (simavr
 * itself only syncs to the wall clock while the MCU sleeps, and then only at 1x). --speed 0 is
 * the stepped mode: the MCU runs only when told to (G), as fast as the host CPU allows; tests
 * use it to measure firmware timing in simulated time, free of wall-clock noise.
 *
 * Line protocol (ASCII, one message per line, numbers in decimal, bytes in hex):
 *
 *   controller -> harness                       harness -> controller
 *   W <hex>     bytes to the MCU's RX pin        READY <hz> <speed>   once, at start
 *   V <mV> [<c>] answer to A: the ADC input,     T <cycle> <hex>      bytes the MCU transmitted
 *               held until cycle c (no A before)
 *   R <cycles>  reset, held this long            K <cycle> <hex>      bytes put into its receiver
 *   G <cycle>   stepped: run until cycle         A <cycle> <channel>  ADC conversion started: send V
 *   Q           quit                             M <cycle> <duty>     motor pin duty changed (0..1)
 *                                                B <cycle> <hold>     RESET asserted (after R)
 *                                                P <cycle>            stepped: reached G's cycle
 *                                                S <cycle> <lag_us>   heartbeat, every 100 ms sim
 *                                                E <text>             fatal error; the harness exits
 *
 * Why a process and not a ctypes binding: simavr runs one call per instruction (~10^7 a
 * simulated second when the firmware is busy), which Python cannot drive; a crash or abort() of the simulator cannot take the host
 * down; the harness gets its own core; and no Python code mirrors simavr's struct layouts.
 */
#define _GNU_SOURCE
#include <errno.h>
#include <getopt.h>
#include <inttypes.h>
#include <poll.h>
#include <signal.h>
#include <stdarg.h>
#include <stdbool.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>
#include <unistd.h>

#include <avr_adc.h>
#include <avr_timer.h>
#include <avr_uart.h>
#include <sim_avr.h>
#include <sim_elf.h>
#include <sim_irq.h>

/* ATmega328P data-space addresses (datasheet, "Register Summary": I/O address + 0x20). */
enum {
    REG_DDRD = 0x2A,
    REG_PORTD = 0x2B,
    REG_TCCR0A = 0x44,
    REG_TCCR0B = 0x45,
    REG_OCR0A = 0x47,
    REG_OCR0B = 0x48,
};

#define HEARTBEAT_US 100000u /* S line every 100 ms of simulated time */
#define RX_QUEUE_SIZE 65536u
#define TX_LINE_BYTES 64u       /* T lines carry at most this many bytes */
#define MOTOR_SETTLE_CYCLES 16u /* 1 us: a new motor duty is reported once it has held */
#define IN_LINE_MAX 16384u      /* W lines carry at most 4096 bytes (8192 hex digits) */

static struct {
    /* options */
    const char *elf_path;
    const char *mcu;
    uint32_t frequency;
    uint32_t millivolts;
    double speed;           /* 0: stepped */
    int motor_pin;          /* Arduino pin: 5 (PD5, OC0B) or 6 (PD6, OC0A) */
    uint32_t sync_us;       /* throttle granularity: wall-clock us (stepped: simulated us) */
    uint32_t max_lag_us;    /* behind the wall clock by more than this: re-anchor */

    avr_t *avr;
    FILE *out;              /* the protocol's output (the original stdout) */
    avr_irq_t *adc_irq;
    avr_irq_t *uart_irq;

    /* host -> MCU bytes not yet in the UART's receiver */
    uint8_t rx_queue[RX_QUEUE_SIZE];
    size_t rx_head, rx_len;
    bool uart_xoff;

    /* MCU -> host bytes not yet written as a T line */
    uint8_t tx[TX_LINE_BYTES];
    size_t tx_len;

    /* input line assembly */
    char in_buf[IN_LINE_MAX];
    size_t in_len;
    bool in_eof;

    /* state */
    bool quit;
    int64_t pending_reset;  /* cycles to hold RESET, -1: none */
    avr_cycle_count_t hold_until; /* RESET released at this cycle (0: running) */
    bool holding;
    avr_cycle_count_t go_until;   /* stepped mode: run until here */
    bool go_pending;
    double duty;            /* last reported motor duty (-1: none yet) */
    double pending_duty;    /* a new duty, reported once it has settled */
    avr_cycle_count_t pending_cycle;
    bool motor_pending;
    uint8_t regs[6];        /* last seen DDRD PORTD TCCR0A TCCR0B OCR0A OCR0B */
    bool awaiting_adc;
    uint32_t adc_answer;
    avr_cycle_count_t adc_answer_until;
    bool adc_answered;
    uint32_t adc_held[16];  /* an input known to hold its value ... */
    avr_cycle_count_t adc_held_until[16];  /* ... until this cycle (exclusive) */
} H = {
    .mcu = "atmega328p",
    .frequency = 16000000u,
    .millivolts = 5000u,
    .speed = 1.0,
    .motor_pin = 5,
    .sync_us = 500u,
    .max_lag_us = 250000u,
    .pending_reset = -1,
    .duty = -1.0,
};

static void out_line(const char *fmt, ...) __attribute__((format(printf, 1, 2)));

static void flush_tx(void);

static void out_line(const char *fmt, ...)
{
    va_list ap;
    va_start(ap, fmt);
    vfprintf(H.out, fmt, ap);
    va_end(ap);
    fputc('\n', H.out);
}

static void die(const char *fmt, ...) __attribute__((format(printf, 1, 2), noreturn));

static void die(const char *fmt, ...)
{
    char msg[512];
    va_list ap;
    va_start(ap, fmt);
    vsnprintf(msg, sizeof msg, fmt, ap);
    va_end(ap);
    if (H.out != NULL) {
        flush_tx();
        out_line("E %s", msg);
        fflush(H.out);
    }
    fprintf(stderr, "airsled-simavr: %s\n", msg);
    exit(1);
}

static uint64_t now_ns(void)
{
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return (uint64_t)ts.tv_sec * 1000000000u + (uint64_t)ts.tv_nsec;
}

/* simavr's own log lines go to stderr, never into the protocol on stdout. */
static void logger(avr_t *avr, const int level, const char *format, va_list ap)
{
    if (avr == NULL || avr->log >= level) {
        vfprintf(stderr, format, ap);
    }
}

/* The MCU sleeps: simavr would usleep() to match the wall clock at 1x. Time is ours to keep. */
static void no_sleep(avr_t *avr, avr_cycle_count_t how_long)
{
    (void)avr;
    (void)how_long;
}

static void put_hex(const uint8_t *bytes, size_t n)
{
    static const char digits[] = "0123456789abcdef";
    for (size_t i = 0; i < n; i++) {
        fputc(digits[bytes[i] >> 4], H.out);
        fputc(digits[bytes[i] & 15], H.out);
    }
}

static void flush_tx(void)
{
    if (H.tx_len == 0) {
        return;
    }
    fprintf(H.out, "T %" PRIu64 " ", (uint64_t)H.avr->cycle);
    put_hex(H.tx, H.tx_len);
    fputc('\n', H.out);
    H.tx_len = 0;
}

/* ---- the motor pin: PWM duty from Timer0's registers and the port ------------------------ */

/* Fraction of time the motor pin is high. Timer0 is the only timer simavr 1.6 models in PWM
 * (fast PWM, WGM 3/7; phase-correct WGM 1/5 handled too); analogWrite(0/255) are plain port
 * writes, so the port level counts whenever the compare output is disconnected. An input pin
 * (after RESET) drives nothing: the motor board's input reads low. */
static double motor_duty(const uint8_t *r)
{
    const uint8_t ddrd = r[0], portd = r[1], tccr0a = r[2], tccr0b = r[3];
    const uint8_t ocr0a = r[4], ocr0b = r[5];
    const uint8_t bit = (uint8_t)(1u << H.motor_pin);
    if (!(ddrd & bit)) {
        return 0.0;
    }
    const double port = (portd & bit) ? 1.0 : 0.0;
    const bool is_a = H.motor_pin == 6;
    const unsigned com = (tccr0a >> (is_a ? 6 : 4)) & 3u;
    const unsigned wgm = (tccr0a & 3u) | (((tccr0b >> 3) & 1u) << 2);
    const unsigned clock = tccr0b & 7u;
    const unsigned ocr = is_a ? ocr0a : ocr0b;
    if (com < 2 || clock == 0) {  /* disconnected (or toggle), or the timer stopped */
        return port;
    }
    double high;
    if (wgm == 3 || (wgm == 7 && !is_a)) {  /* fast PWM: high for OCR+1 of TOP+1 counts */
        const unsigned top = wgm == 3 ? 255u : ocr0a;
        high = ocr >= top ? 1.0 : (double)(ocr + 1u) / (double)(top + 1u);
    } else if (wgm == 1 || (wgm == 5 && !is_a)) {  /* phase correct: OCR of TOP */
        const unsigned top = wgm == 1 ? 255u : ocr0a;
        high = top == 0 ? 0.0 : (ocr >= top ? 1.0 : (double)ocr / (double)top);
    } else {  /* normal/CTC: set or clear on match, a static level in practice */
        return port;
    }
    return com == 3 ? 1.0 - high : high;  /* COM 3: inverting */
}

/* Called after every instruction: a change of any register the duty depends on is rare, so
 * the common path is six byte compares. A new duty is reported once it has held for
 * MOTOR_SETTLE_CYCLES: analogWrite() sets COM0B1 one instruction before it writes OCR0B, and
 * on the chip OCR0B is double-buffered (it takes effect at the timer's BOTTOM), so the
 * one-instruction state in between never reaches the pin. */
static inline void check_motor(void)
{
    const uint8_t *d = H.avr->data;
    if (H.motor_pending && H.avr->cycle - H.pending_cycle >= MOTOR_SETTLE_CYCLES) {
        H.motor_pending = false;
        if (H.pending_duty != H.duty) {
            H.duty = H.pending_duty;
            flush_tx();
            out_line("M %" PRIu64 " %.6f", (uint64_t)H.pending_cycle, H.duty);
        }
    }
    if (d[REG_OCR0B] == H.regs[5] && d[REG_TCCR0A] == H.regs[2] && d[REG_PORTD] == H.regs[1] &&
        d[REG_DDRD] == H.regs[0] && d[REG_TCCR0B] == H.regs[3] && d[REG_OCR0A] == H.regs[4]) {
        return;
    }
    H.regs[0] = d[REG_DDRD];
    H.regs[1] = d[REG_PORTD];
    H.regs[2] = d[REG_TCCR0A];
    H.regs[3] = d[REG_TCCR0B];
    H.regs[4] = d[REG_OCR0A];
    H.regs[5] = d[REG_OCR0B];
    const double duty = motor_duty(H.regs);
    if (!H.motor_pending || duty != H.pending_duty) {
        H.pending_duty = duty;
        H.pending_cycle = H.avr->cycle;
        H.motor_pending = true;
    }
}

/* ---- the controller's input ----------------------------------------------------------- */

static bool parse_u64(const char *s, uint64_t *value)
{
    char *end;
    errno = 0;
    unsigned long long v = strtoull(s, &end, 10);
    if (errno != 0 || end == s || (*end != '\0' && *end != ' ')) {
        return false;
    }
    *value = v;
    return true;
}

static int hex_digit(char c)
{
    if (c >= '0' && c <= '9') return c - '0';
    if (c >= 'a' && c <= 'f') return c - 'a' + 10;
    if (c >= 'A' && c <= 'F') return c - 'A' + 10;
    return -1;
}

static void queue_rx(const char *hex)
{
    for (size_t i = 0; hex[i] != '\0' && hex[i + 1] != '\0'; i += 2) {
        int hi = hex_digit(hex[i]), lo = hex_digit(hex[i + 1]);
        if (hi < 0 || lo < 0) {
            die("bad hex in W line");
        }
        if (H.rx_len == RX_QUEUE_SIZE) {
            fprintf(stderr, "airsled-simavr: receive queue full, byte dropped\n");
            continue;
        }
        H.rx_queue[(H.rx_head + H.rx_len) % RX_QUEUE_SIZE] = (uint8_t)(hi << 4 | lo);
        H.rx_len++;
    }
}

static void handle_line(char *line)
{
    uint64_t value = 0;
    const char *arg = line[0] != '\0' && line[1] == ' ' ? line + 2 : "";
    switch (line[0]) {
    case 'W':
        if (!H.holding && H.pending_reset < 0) {
            queue_rx(arg);  /* during RESET and the bootloader the sketch never sees them */
        }
        break;
    case 'V': {
        const char *until = strchr(arg, ' ');
        uint64_t held = 0;
        if (!H.awaiting_adc || !parse_u64(arg, &value) ||
            (until != NULL && !parse_u64(until + 1, &held))) {
            die("unexpected or malformed V line: %s", line);
        }
        H.adc_answer = (uint32_t)value;
        H.adc_answer_until = held;
        H.adc_answered = true;
    } break;
    case 'R':
        if (!parse_u64(arg, &value)) {
            die("malformed R line: %s", line);
        }
        H.pending_reset = (int64_t)value;
        break;
    case 'G':
        if (!parse_u64(arg, &value)) {
            die("malformed G line: %s", line);
        }
        H.go_until = value;
        H.go_pending = true;
        break;
    case 'Q':
        H.quit = true;
        break;
    case '\0':
        break;
    default:
        die("unknown command: %s", line);
    }
}

/* Read what stdin has (waiting at most timeout_ns; -1: until something comes) and handle the
 * complete lines. Returns false on end of input. */
static bool read_input(int64_t timeout_ns)
{
    struct pollfd pfd = {.fd = STDIN_FILENO, .events = POLLIN};
    struct timespec ts = {(time_t)(timeout_ns / 1000000000), (long)(timeout_ns % 1000000000)};
    int ready = ppoll(&pfd, 1, timeout_ns < 0 ? NULL : &ts, NULL);
    if (ready < 0) {
        if (errno == EINTR) {
            return true;
        }
        die("poll: %s", strerror(errno));
    }
    if (ready == 0) {
        return true;
    }
    ssize_t n = read(STDIN_FILENO, H.in_buf + H.in_len, sizeof H.in_buf - H.in_len - 1);
    if (n < 0) {
        if (errno == EINTR || errno == EAGAIN) {
            return true;
        }
        die("read: %s", strerror(errno));
    }
    if (n == 0) {
        H.in_eof = true;
        H.quit = true;
        return false;
    }
    H.in_len += (size_t)n;
    size_t start = 0;
    for (size_t i = 0; i < H.in_len; i++) {
        if (H.in_buf[i] == '\n') {
            H.in_buf[i] = '\0';
            handle_line(H.in_buf + start);
            start = i + 1;
        }
    }
    memmove(H.in_buf, H.in_buf + start, H.in_len - start);
    H.in_len -= start;
    if (H.in_len == sizeof H.in_buf - 1) {
        die("input line too long");
    }
    return true;
}

/* ---- peripherals -------------------------------------------------------------------------- */

/* A conversion starts: the ADC samples its input now, so ask for the voltage and wait. */
static void on_adc_trigger(avr_irq_t *irq, uint32_t value, void *param)
{
    (void)irq;
    (void)param;
    union {
        avr_adc_mux_t mux;
        uint32_t v;
    } e = {.v = value};
    if (e.mux.kind != ADC_MUX_SINGLE) {
        return;
    }
    const unsigned channel = e.mux.src;
    if (channel > 15) {
        return;
    }
    if (H.avr->cycle < H.adc_held_until[channel]) {
        /* the controller said this input holds its value until then: no round trip */
        avr_raise_irq(H.adc_irq + ADC_IRQ_ADC0 + channel, H.adc_held[channel]);
        return;
    }
    flush_tx();
    out_line("A %" PRIu64 " %u", (uint64_t)H.avr->cycle, channel);
    fflush(H.out);
    H.awaiting_adc = true;
    H.adc_answered = false;
    while (!H.adc_answered) {
        if (!read_input(-1)) {
            die("end of input while the ADC waits for its voltage");
        }
    }
    H.awaiting_adc = false;
    H.adc_held[channel] = H.adc_answer;
    H.adc_held_until[channel] = H.adc_answer_until;
    avr_raise_irq(H.adc_irq + ADC_IRQ_ADC0 + channel, H.adc_answer);
}

static void on_uart_output(avr_irq_t *irq, uint32_t value, void *param)
{
    (void)irq;
    (void)param;
    H.tx[H.tx_len++] = (uint8_t)value;
    if (H.tx_len == TX_LINE_BYTES) {
        flush_tx();
    }
}

static void on_uart_xon(avr_irq_t *irq, uint32_t value, void *param)
{
    (void)irq;
    (void)param;
    if (value) {
        H.uart_xoff = false;
    }
}

static void on_uart_xoff(avr_irq_t *irq, uint32_t value, void *param)
{
    (void)irq;
    (void)param;
    H.uart_xoff = value != 0;
}

/* Move queued host bytes into the UART's receive FIFO while it signals room; it delivers them
 * to the firmware one character time apart (the baud rate set in UBRR0). */
static void feed_uart(void)
{
    if (H.rx_len == 0 || H.holding) {
        return;
    }
    uint8_t fed[TX_LINE_BYTES];
    size_t n = 0;
    while (H.rx_len > 0 && !H.uart_xoff && n < sizeof fed) {
        uint8_t byte = H.rx_queue[H.rx_head];
        H.rx_head = (H.rx_head + 1) % RX_QUEUE_SIZE;
        H.rx_len--;
        fed[n++] = byte;
        avr_raise_irq(H.uart_irq + UART_IRQ_INPUT, byte);
    }
    if (n > 0) {
        flush_tx();
        fprintf(H.out, "K %" PRIu64 " ", (uint64_t)H.avr->cycle);
        put_hex(fed, n);
        fputc('\n', H.out);
    }
}

/* DTR pulses RESET: registers cleared (the motor pin becomes an input), the firmware restarts
 * after the bootloader's time, during which bytes from the host are not the sketch's. */
static void do_reset(avr_cycle_count_t hold)
{
    flush_tx();  /* what the MCU sent before RESET, then the reset's mark */
    out_line("B %" PRIu64 " %" PRIu64, (uint64_t)H.avr->cycle, (uint64_t)hold);
    avr_reset(H.avr);
    H.uart_xoff = false;
    H.rx_len = 0;
    H.holding = hold > 0;
    H.hold_until = H.avr->cycle + hold;
    check_motor();
}

/* ---- a fix to simavr's timer model ------------------------------------------------------ */

static void fill_mode(avr_timer_t *timer, unsigned wgm, unsigned bits)
{
    avr_timer_wgm_t *mode = &timer->wgm_op[wgm];
    if (mode->kind == avr_timer_wgm_none && mode->size == 0) {
        mode->kind = avr_timer_wgm_fc_pwm;
        mode->size = bits;
    }
}

/* simavr 1.6's ATmega328P mode tables leave out the phase-correct PWM modes. Arduino's init()
 * puts Timers 1 and 2 in phase-correct 8-bit mode (WGM 1, for analogWrite on pins 3, 9, 10,
 * 11), which simavr then runs with TOP = 0: an overflow every 64 cycles, which wakes the
 * sleeping CPU's simulation ~500,000 times a simulated second and makes it ~2.7x slower. The
 * missing entries are filled with simavr's nearest kind (phase-and-frequency-correct, TOP =
 * 2^bits - 1): overflow flags then come every 256 prescaled counts instead of the hardware's
 * 510. The firmware uses neither these timers' flags nor their pins (its motor PWM is Timer0's
 * fast PWM); entries a later simavr defines are left alone. */
static void patch_timer_modes(avr_t *avr)
{
    for (avr_io_t *io = avr->io_port; io != NULL; io = io->next) {
        if (io->kind == NULL || strcmp(io->kind, "timer") != 0) {
            continue;
        }
        avr_timer_t *timer = (avr_timer_t *)io;
        fill_mode(timer, 1, 8);
        if (timer->name == '1') {
            fill_mode(timer, 2, 9);
            fill_mode(timer, 3, 10);
        }
    }
}

/* ---- running -------------------------------------------------------------------------------- */

/* A no-op cycle timer at the end of a slice: a sleeping MCU's simulation jumps to the next
 * timer event, so without it the slice would end at the next Timer0 tick (up to 1 ms late)
 * and host bytes would only ever enter the UART right after a tick. */
static avr_cycle_count_t slice_end(avr_t *avr, avr_cycle_count_t when, void *param)
{
    (void)avr;
    (void)when;
    (void)param;
    return 0;
}

/* Run the MCU (or hold it in reset) until the cycle counter reaches `until`. */
static void run_until(avr_cycle_count_t until)
{
    avr_t *avr = H.avr;
    if (!H.holding && until > avr->cycle) {
        avr_cycle_timer_cancel(avr, slice_end, NULL);
        avr_cycle_timer_register(avr, until - avr->cycle, slice_end, NULL);
    }
    while (avr->cycle < until && !H.quit) {
        if (H.pending_reset >= 0) {
            do_reset((avr_cycle_count_t)H.pending_reset);
            H.pending_reset = -1;
        }
        if (H.holding) {
            if (avr->cycle >= H.hold_until) {
                H.holding = false;
                continue;
            }
            avr->cycle = H.hold_until < until ? H.hold_until : until;
            check_motor();  /* reports the reset's duty 0 (stamped at the reset) */
            continue;
        }
        if (H.rx_len > 0 && !H.uart_xoff) {
            feed_uart();  /* before the run: a sleeping MCU's run jumps ahead to its next event */
        }
        int state = avr_run(avr);
        check_motor();
        if (state == cpu_Done || state == cpu_Crashed) {
            die("the firmware stopped at cycle %" PRIu64 " (%s)", (uint64_t)avr->cycle,
                state == cpu_Done ? "sleep with interrupts off" : "crashed");
        }
    }
}

static void run_throttled(void)
{
    /* sync_us of wall-clock time: the MCU runs in slices of that many microseconds x speed */
    const double slice_us = (double)H.sync_us * (H.speed > 1.0 ? H.speed : 1.0);
    const avr_cycle_count_t sync = (avr_cycle_count_t)(slice_us * (H.frequency / 1000000u));
    const avr_cycle_count_t beat = (avr_cycle_count_t)HEARTBEAT_US * (H.frequency / 1000000u);
    const double ns_per_cycle = 1e9 / ((double)H.frequency * H.speed);
    uint64_t wall0 = now_ns();
    avr_cycle_count_t cycle0 = H.avr->cycle;
    avr_cycle_count_t next_beat = cycle0 + beat;
    unsigned late = 0;
    while (!H.quit) {
        run_until(H.avr->cycle + sync);
        flush_tx();
        fflush(H.out);
        /* Keep simulated time in step with the wall clock: wait (reading the controller) until
         * the wall clock has caught up with the cycle counter. */
        uint64_t target = wall0 + (uint64_t)((double)(H.avr->cycle - cycle0) * ns_per_cycle);
        int64_t lag_ns;
        for (;;) {
            uint64_t now = now_ns();
            if (now >= target) {
                lag_ns = (int64_t)(now - target);
                break;
            }
            /* Bytes that arrive meanwhile enter the UART at this cycle, which the wall clock
             * has not reached yet: waiting the full time delays nothing. */
            read_input((int64_t)(target - now));
            if (H.quit) {
                return;
            }
        }
        read_input(0);
        if (lag_ns > (int64_t)H.max_lag_us * 1000) {
            /* The host stalled us (or the CPU cannot keep up): do not replay the backlog. */
            wall0 = now_ns();
            cycle0 = H.avr->cycle;
            late++;
            fprintf(stderr, "airsled-simavr: %.1f ms behind the wall clock; re-anchored (%u)\n",
                    lag_ns / 1e6, late);
        }
        if (H.avr->cycle >= next_beat) {
            next_beat += beat;
            out_line("S %" PRIu64 " %" PRId64, (uint64_t)H.avr->cycle, lag_ns / 1000);
        }
    }
}

static void run_stepped(void)
{
    while (!H.quit) {
        if (!H.go_pending) {
            fflush(H.out);
            read_input(-1);
            continue;
        }
        /* read the controller between slices, so W lines sent meanwhile are seen in time */
        const avr_cycle_count_t slice = (avr_cycle_count_t)H.sync_us * (H.frequency / 1000000u);
        while (H.avr->cycle < H.go_until && !H.quit) {
            avr_cycle_count_t end = H.avr->cycle + slice;
            run_until(end < H.go_until ? end : H.go_until);
            read_input(0);
        }
        H.go_pending = false;
        flush_tx();
        out_line("P %" PRIu64, (uint64_t)H.avr->cycle);
    }
}

static void usage(FILE *f)
{
    fprintf(f,
            "usage: airsled-simavr [--speed K] [--motor-pin 5|6] [--mcu NAME] [--freq HZ]\n"
            "                      [--vcc MV] [--sync-us US] [--max-lag-us US] FIRMWARE.elf\n"
            "  --speed K   simulated time per wall-clock time (default 1); 0: stepped (G commands)\n"
            "  line protocol on stdin/stdout: see the comment at the top of harness.c\n");
}

static void parse_args(int argc, char **argv)
{
    static const struct option options[] = {
        {"speed", required_argument, NULL, 's'},  {"motor-pin", required_argument, NULL, 'p'},
        {"mcu", required_argument, NULL, 'm'},    {"freq", required_argument, NULL, 'f'},
        {"vcc", required_argument, NULL, 'v'},    {"sync-us", required_argument, NULL, 'y'},
        {"max-lag-us", required_argument, NULL, 'l'}, {"help", no_argument, NULL, 'h'},
        {NULL, 0, NULL, 0},
    };
    int c;
    while ((c = getopt_long(argc, argv, "h", options, NULL)) != -1) {
        switch (c) {
        case 's': H.speed = strtod(optarg, NULL); break;
        case 'p': H.motor_pin = atoi(optarg); break;
        case 'm': H.mcu = optarg; break;
        case 'f': H.frequency = (uint32_t)strtoul(optarg, NULL, 10); break;
        case 'v': H.millivolts = (uint32_t)strtoul(optarg, NULL, 10); break;
        case 'y': H.sync_us = (uint32_t)strtoul(optarg, NULL, 10); break;
        case 'l': H.max_lag_us = (uint32_t)strtoul(optarg, NULL, 10); break;
        case 'h': usage(stdout); exit(0);
        default: usage(stderr); exit(2);
        }
    }
    if (optind != argc - 1) {
        usage(stderr);
        exit(2);
    }
    H.elf_path = argv[optind];
    if (!(H.speed >= 0.0) || H.speed > 1e6) {
        fprintf(stderr, "airsled-simavr: --speed must be in [0, 1e6]\n");
        exit(2);
    }
    if (H.motor_pin != 5 && H.motor_pin != 6) {
        fprintf(stderr, "airsled-simavr: --motor-pin must be 5 or 6 (Timer0's PWM pins)\n");
        exit(2);
    }
    if (H.frequency < 1000000u || H.sync_us == 0) {
        fprintf(stderr, "airsled-simavr: --freq must be >= 1 MHz and --sync-us > 0\n");
        exit(2);
    }
}

int main(int argc, char **argv)
{
    parse_args(argc, argv);
    signal(SIGPIPE, SIG_IGN);

    /* The protocol keeps the original stdout; anything else that prints (simavr's own printf)
     * lands on stderr. */
    int proto_fd = dup(STDOUT_FILENO);
    if (proto_fd < 0 || dup2(STDERR_FILENO, STDOUT_FILENO) < 0) {
        perror("airsled-simavr: dup");
        return 1;
    }
    H.out = fdopen(proto_fd, "w");
    if (H.out == NULL) {
        perror("airsled-simavr: fdopen");
        return 1;
    }
    setvbuf(H.out, NULL, _IOFBF, 1 << 16);
    avr_global_logger_set(logger);

    /* Room for a header built with a different ELF_SYMBOLS than the library. */
    static union {
        elf_firmware_t f;
        char pad[sizeof(elf_firmware_t) + 1024];
    } fw;
    memset(&fw, 0, sizeof fw);
    if (elf_read_firmware(H.elf_path, &fw.f) != 0) {
        die("cannot read the ELF %s", H.elf_path);
    }
    /* Arduino's ELF carries no .mmcu section: the Nano is given here. */
    snprintf(fw.f.mmcu, sizeof fw.f.mmcu, "%s", H.mcu);
    fw.f.frequency = H.frequency;
    /* Before loading: the ADC reads avr->avcc at each conversion, and 0 means 3.3 V. */
    fw.f.vcc = fw.f.avcc = fw.f.aref = H.millivolts;

    H.avr = avr_make_mcu_by_name(fw.f.mmcu);
    if (H.avr == NULL) {
        die("simavr does not know the MCU %s", fw.f.mmcu);
    }
    avr_init(H.avr);
    H.avr->log = LOG_WARNING;
    avr_load_firmware(H.avr, &fw.f);
    if (H.avr->avcc != H.millivolts || H.avr->vcc != H.millivolts) {
        die("VCC/AVCC not set (%u/%u mV)", H.avr->vcc, H.avr->avcc);
    }
    H.avr->sleep = no_sleep;
    patch_timer_modes(H.avr);

    uint32_t flags = 0;
    avr_ioctl(H.avr, AVR_IOCTL_UART_GET_FLAGS('0'), &flags);
    flags &= ~(uint32_t)(AVR_UART_FLAG_POLL_SLEEP | AVR_UART_FLAG_STDIO);
    avr_ioctl(H.avr, AVR_IOCTL_UART_SET_FLAGS('0'), &flags);

    H.uart_irq = avr_io_getirq(H.avr, AVR_IOCTL_UART_GETIRQ('0'), 0);
    H.adc_irq = avr_io_getirq(H.avr, AVR_IOCTL_ADC_GETIRQ, 0);
    if (H.uart_irq == NULL || H.adc_irq == NULL) {
        die("the MCU %s has no UART0 or ADC", fw.f.mmcu);
    }
    avr_irq_register_notify(H.uart_irq + UART_IRQ_OUTPUT, on_uart_output, NULL);
    avr_irq_register_notify(H.uart_irq + UART_IRQ_OUT_XON, on_uart_xon, NULL);
    avr_irq_register_notify(H.uart_irq + UART_IRQ_OUT_XOFF, on_uart_xoff, NULL);
    avr_irq_register_notify(H.adc_irq + ADC_IRQ_OUT_TRIGGER, on_adc_trigger, NULL);

    out_line("READY %u %g", H.frequency, H.speed);
    memcpy(H.regs, (const uint8_t[6]){H.avr->data[REG_DDRD], H.avr->data[REG_PORTD],
                                      H.avr->data[REG_TCCR0A], H.avr->data[REG_TCCR0B],
                                      H.avr->data[REG_OCR0A], H.avr->data[REG_OCR0B]}, 6);
    H.duty = motor_duty(H.regs);
    out_line("M %" PRIu64 " %.6f", (uint64_t)H.avr->cycle, H.duty);
    fflush(H.out);

    if (H.speed > 0.0) {
        run_throttled();
    } else {
        run_stepped();
    }
    flush_tx();
    fflush(H.out);
    return 0;
}
