// Servo pulses without the Servo library (Debian's Arduino packages carry none), on Timer1 alone. The NUM_PULSES
// pulses (the 15 servos and the held thumb rotation) follow one another, each servo's starting as the previous one's
// ends; a frame starts every 20 ms, or as soon as the last pulse ends when they take longer (at every servo's
// maximum of hand_config.h, about 27 ms). The
// Arduino Servo library that the stock DexHand sketch uses runs 12 servos on a timer the same way.
//
// Every edge lands on its timer tick whatever delayed the interrupt: the compare match fires 40 us before the edge
// and the interrupt polls the timer until the edge's tick, then writes the pins. One chain, so no two edges ever
// meet. The stock DexHand's wiring (hand_config.h) puts only one servo on an output-compare pin, so hardware edges
// cannot serve the hand; this serves every pin alike. firmware/README.md ("Servo pulses") gives the bound and the
// measured error.
#ifndef THETA_SERVO_PULSES_H
#define THETA_SERVO_PULSES_H

#include <stdint.h>

#include "hand_config.h"

// Sets the pins as outputs and starts the pulses at these targets (tenths of a degree, 0..1800); no pulse will
// ever leave these limits.
void servo_pulses_begin(const uint8_t pins[NUM_PULSES], const ServoLimits limits[NUM_PULSES],
                        const uint16_t targets_tenths[NUM_PULSES]);

// New targets for every servo (tenths of a degree, 0..1800 -> PULSE_MIN_US..PULSE_MAX_US); each takes effect
// from the servo's next pulse, never halfway through one. Whatever the target, a pulse never leaves its servo's
// limits: each is held PULSE_GUARD_TICKS inside them, more than the edges' worst error.
void servo_pulses_set(const uint16_t targets_tenths[NUM_PULSES]);

// The longest the compare interrupt has waited to run since start-up, in timer ticks (0.5 us): the bound holds
// while it stays under the lead (40 us). A debugger, or the simulator host at exit, reads it.
extern "C" volatile uint16_t servo_pulses_max_latency_ticks;

#endif  // THETA_SERVO_PULSES_H
