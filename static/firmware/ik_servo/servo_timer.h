/*
 * servo_timer.h — up to six hobby-servo pulse trains from Timer1, no Servo library.
 *
 * Channel k drives Arduino digital pin 2 + k (PD2..PD7 on the ATmega328P).
 * Timer1 runs free at F_CPU (62.5 ns per tick at 16 MHz); one compare-A
 * interrupt per edge raises channel k and lowers channel k - 1 in a single
 * write to PORTD, timed to the cycle (the handler measures its own lateness
 * on TCNT1 and pads it out), so each pulse is exactly pulse_us * 16 cycles
 * even when the UART interrupt was running at the compare match.  One frame
 * is 20 ms: the channels' pulses back to back, then a gap.
 */
#ifndef SERVO_TIMER_H
#define SERVO_TIMER_H

#include <stdint.h>

#define SERVO_MAX_CHANNELS 6
#define SERVO_FIRST_PIN 2 /* Arduino D2 = PD2 */
#define SERVO_FRAME_US 20000u

/* Write the first pulse widths [us] into the table, drive the
 * pins low as outputs, then start Timer1.  enabled = 0 starts with no pulses. */
void servo_begin(uint8_t channels, const uint16_t *pulse_us, uint8_t enabled);

/* Hand over the widths [us] for the next frame (taken at the end of the
 * current pulse train).  enabled = 0 sends no pulses (released servos). */
void servo_set(const uint16_t *pulse_us, uint8_t enabled);

/* 1 once per 20 ms frame, when the frame's pulses start: time to step the slew. */
uint8_t servo_frame_started(void);

/* 1 if servo_set() would be taken: the ISR has picked up the last widths. */
uint8_t servo_set_free(void);

/* 1 if servo_frame_started() would return 1 (does not clear it). */
uint8_t servo_frame_pending(void);

/* Milliseconds since servo_begin, from Timer1 (no Timer0): the interrupt counts
 * whole events, this adds the cycles since the last one from TCNT1. */
uint32_t servo_clock_ms(void);

#endif
