/* servo_timer.cpp — see servo_timer.h.
 *
 * Timer1 runs free at the CPU clock (prescaler 1: one tick = one cycle = 62.5 ns) and
 * compare A fires once per event.  An event is either an edge (raise channel k and lower
 * channel k - 1 in one write to PORTD; after the last channel, lower it) or, during the
 * gap that fills the 20 ms frame, a bare reschedule (the gap is longer than the 4.1 ms
 * the 16-bit timer spans, so it is cut into chunks).
 *
 * The edge is cycle-exact: the interrupt may start late (the CPU finishes its current
 * instruction, or is inside the UART interrupt, or in a short cli() section), so the
 * handler reads TCNT1, which says exactly how many cycles late it is, and pads with the
 * complementary number of NOPs before writing PORTD.  Every edge thus lands at its compare
 * point + a fixed offset, and a pulse is exactly its scheduled cycle count, as long as the
 * lateness is below EDGE_LATENCY_MAX cycles (the UART handlers take well under 100).
 */
#include "servo_timer.h"

#include <avr/interrupt.h>
#include <avr/io.h>

#if F_CPU != 16000000UL
#error "servo_timer is written for a 16 MHz clock (16 timer cycles per microsecond)"
#endif

#define CYCLES_PER_US 16u
#define FRAME_CYCLES ((uint32_t)SERVO_FRAME_US * CYCLES_PER_US) /* 320000 */
#define GAP_CHUNK 40000u                                         /* 2.5 ms, < 65536 */
#define GAP_MIN 16000u /* 1 ms: if the pulses ever filled the frame, it grows instead */
#define CYCLES_PER_MS (1000u * CYCLES_PER_US)
#ifndef EDGE_LATENCY_MAX
#define EDGE_LATENCY_MAX 200 /* NOPs in the pad: lateness compensated up to 12.5 us */
#endif
#define ALL_PINS ((uint8_t)(((1u << SERVO_MAX_CHANNELS) - 1u) << SERVO_FIRST_PIN))

static uint8_t n_channels;

/* owned by the ISR */
static uint16_t cur_cycles[SERVO_MAX_CHANNELS];
static uint8_t cur_mask;    /* pins that get pulses this frame (0 when released) */
static uint8_t next_bits;   /* what the next edge writes into the servo pins */
static uint8_t slot;        /* next edge: 0..n-1 raises channel slot; n lowers the last */
static uint8_t in_gap;      /* the next event is a gap chunk, not an edge */
static uint32_t gap_left;   /* cycles of the gap not yet scheduled */
static uint32_t used;       /* cycles of this frame's pulse train so far */
static uint16_t next_ocr;   /* the compare value last written to OCR1A */
static uint16_t last_delta; /* cycles between the previous event and this one */
static uint16_t ms_frac;    /* cycles toward the next millisecond */

/* handed over from / read by the main loop */
static volatile uint16_t shadow_cycles[SERVO_MAX_CHANNELS];
static volatile uint8_t shadow_mask;
static volatile uint8_t shadow_ready;
static volatile uint8_t frame_flag;
static volatile uint32_t clock_ms;

static inline uint8_t pin_bit(uint8_t k) { return (uint8_t)(1u << (SERVO_FIRST_PIN + k)); }

/* Write bits into the servo pins exactly EDGE_LATENCY_MAX + a constant cycles after the
 * compare match whose OCR1A low byte is ocr_lo. */
static inline void timed_edge(uint8_t ocr_lo, uint8_t bits)
{
    uint8_t t, d;
    uint16_t z;
    asm volatile(
        "lds  %[t], %[tcnt]           \n\t" /* cycles since boot, low byte */
        "sub  %[t], %[ocr]            \n\t" /* t = cycles since the match (< 256) */
        "ldi  %[d], %[kmax]           \n\t"
        "sub  %[d], %[t]              \n\t" /* d = pad length = KMAX - lateness */
        "brcc 1f                      \n\t" /* 2 cycles taken, 1 + 1 below: equal */
        "clr  %[d]                    \n\t" /* later than KMAX: no pad at all */
        "1:                           \n\t"
        "ldi  %A[z], lo8(pm(2f))      \n\t"
        "ldi  %B[z], hi8(pm(2f))      \n\t"
        "sub  %A[z], %[d]             \n\t"
        "sbc  %B[z], __zero_reg__     \n\t"
        "ijmp                         \n\t" /* into the pad: d NOPs before label 2 */
        ".rept %[kmax]                \n\t"
        "nop                          \n\t"
        ".endr                        \n\t"
        "2:                           \n\t"
        "in   %[t], %[port]           \n\t"
        "andi %[t], %[keep]           \n\t"
        "or   %[t], %[bits]           \n\t"
        "out  %[port], %[t]           \n\t" /* the edge */
        : [t] "=&d"(t), [d] "=&d"(d), [z] "=&z"(z)
        : [tcnt] "i"(_SFR_MEM_ADDR(TCNT1L)), [ocr] "r"(ocr_lo), [kmax] "M"(EDGE_LATENCY_MAX),
          [port] "I"(_SFR_IO_ADDR(PORTD)), [keep] "M"((uint8_t)~ALL_PINS), [bits] "r"(bits)
        : "memory");
}

static inline void schedule(uint16_t delta)
{
    next_ocr = (uint16_t)(next_ocr + delta);
    OCR1A = next_ocr;
    last_delta = delta;
}

ISR(TIMER1_COMPA_vect)
{
    uint16_t elapsed = last_delta;

    if (!in_gap) timed_edge((uint8_t)next_ocr, next_bits);

    if (in_gap) {
        uint16_t chunk = gap_left > GAP_CHUNK ? (uint16_t)GAP_CHUNK : (uint16_t)gap_left;
        gap_left -= chunk;
        if (gap_left == 0) in_gap = 0; /* the event after this chunk raises channel 0 */
        schedule(chunk);
    } else if (slot < n_channels) {
        uint16_t w = cur_cycles[slot];
        if (slot == 0) frame_flag = 1; /* the main loop steps the slew during the train */
        used += w;
        slot++;
        next_bits = (slot < n_channels) ? (uint8_t)(pin_bit(slot) & cur_mask) : 0;
        schedule(w);
    } else {
        /* all pins are low now: take the next frame's widths, then wait out the frame */
        uint8_t k;
        uint16_t chunk;
        if (shadow_ready) {
            for (k = 0; k < n_channels; k++) cur_cycles[k] = shadow_cycles[k];
            cur_mask = shadow_mask;
            shadow_ready = 0;
        }
        gap_left = used + GAP_MIN <= FRAME_CYCLES ? FRAME_CYCLES - used : GAP_MIN;
        used = 0;
        slot = 0;
        next_bits = (uint8_t)(pin_bit(0) & cur_mask);
        chunk = gap_left > GAP_CHUNK ? (uint16_t)GAP_CHUNK : (uint16_t)gap_left;
        gap_left -= chunk;
        in_gap = gap_left != 0;
        schedule(chunk);
    }

    /* the clock: the cycles from the previous event to this one (<= 40000, so
     * ms_frac stays below 56000 and this loops at most three times) */
    ms_frac = (uint16_t)(ms_frac + elapsed);
    while (ms_frac >= CYCLES_PER_MS) {
        ms_frac = (uint16_t)(ms_frac - CYCLES_PER_MS);
        clock_ms++;
    }
}

static uint8_t mask_for(uint8_t enabled)
{
    uint8_t k, m = 0;
    if (!enabled) return 0;
    for (k = 0; k < n_channels; k++) m |= pin_bit(k);
    return m;
}

void servo_begin(uint8_t channels, const uint16_t *pulse_us, uint8_t enabled)
{
    uint8_t k;
    if (channels > SERVO_MAX_CHANNELS) channels = SERVO_MAX_CHANNELS;
    n_channels = channels;

    /* 1. the pulse table is filled before anything is driven */
    for (k = 0; k < n_channels; k++) cur_cycles[k] = (uint16_t)(pulse_us[k] * CYCLES_PER_US);
    cur_mask = mask_for(enabled);
    shadow_ready = 0;
    slot = 0; /* the first event raises channel 0 */
    in_gap = 0;
    used = 0;
    next_bits = (uint8_t)(pin_bit(0) & cur_mask);

    /* 2. pins low, then outputs */
    PORTD &= (uint8_t)~mask_for(1);
    DDRD |= mask_for(1);

    /* 3. Timer1: normal mode (free running), no prescaler; first event in 1 ms */
    TCCR1A = 0;
    TCCR1B = 0;
    TCNT1 = 0;
    next_ocr = 0;
    schedule(CYCLES_PER_MS);
    TIFR1 = _BV(OCF1A);
    TIMSK1 = _BV(OCIE1A);
    TCCR1B = _BV(CS10);
}

void servo_set(const uint16_t *pulse_us, uint8_t enabled)
{
    uint8_t k;
    if (shadow_ready) return; /* the ISR has not taken the last one yet; next frame */
    for (k = 0; k < n_channels; k++)
        shadow_cycles[k] = (uint16_t)(pulse_us[k] * CYCLES_PER_US);
    shadow_mask = mask_for(enabled);
    shadow_ready = 1;
}

uint8_t servo_frame_started(void)
{
    uint8_t f;
    cli();
    f = frame_flag;
    frame_flag = 0;
    sei();
    return f;
}

uint8_t servo_set_free(void)
{
    return !shadow_ready;
}

uint8_t servo_frame_pending(void)
{
    return frame_flag;
}

uint32_t servo_clock_ms(void)
{
    uint32_t ms;
    uint16_t frac, since;
    uint8_t sreg = SREG;
    cli();
    ms = clock_ms;
    frac = ms_frac;
    /* cycles since the last event the ISR counted (events are <= 2.5 ms apart) */
    since = (uint16_t)(TCNT1 - (uint16_t)(next_ocr - last_delta));
    SREG = sreg;
    frac = (uint16_t)(frac + since); /* < 16000 + 40000 + a little: no overflow */
    while (frac >= CYCLES_PER_MS) {
        frac = (uint16_t)(frac - CYCLES_PER_MS);
        ms++;
    }
    return ms;
}
