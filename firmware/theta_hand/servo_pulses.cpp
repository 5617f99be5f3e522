#include "servo_pulses.h"

#include <Arduino.h>
#include <util/atomic.h>

namespace {

// Timer1 counts at F_CPU / 8 = 2 MHz: 2 ticks per microsecond, a 20 ms frame is 40000 ticks. It runs free over
// 16 bits, so ticks are compared as signed differences (every wait is under 16 ms = 32768 ticks).
const uint8_t TICKS_PER_US = (uint8_t)(F_CPU / 8 / 1000000UL);
const uint16_t FRAME_TICKS = (uint16_t)((uint32_t)FRAME_US * TICKS_PER_US);
const uint16_t PULSE_MIN_TICKS = (uint16_t)PULSE_MIN_US * TICKS_PER_US;
const uint32_t PULSE_SPAN_TICKS = (uint32_t)(PULSE_MAX_US - PULSE_MIN_US) * TICKS_PER_US;
// The compare match comes LEAD_TICKS before an edge. What can hold the interrupt off is one other interrupt
// (Timer1's compare outranks the UART's and Timer0's: the ATmega2560 serves pending interrupts in vector order)
// or one section with interrupts off, each a few dozen instructions. In simavr under the fuzz stream
// (tests/test_fuzz_firmware.py) the interrupt ran at most 12.5 us after its match; 40 us is three times that.
const uint16_t LEAD_TICKS = 40 * TICKS_PER_US;
// An edge nearer than this is waited for at once: a compare match set on a tick already past would come a whole
// counter cycle (32 ms) late.
const int16_t REARM_TICKS = LEAD_TICKS + 16 * TICKS_PER_US;
// A pulse rises about 11 cycles after the previous one's fall (the second of the two pin writes) but falls on
// its tick: scheduled one tick (8 cycles) longer, it comes out within a few cycles of its length on average.
const uint16_t RAISE_DELAY_TICKS = 1;
// The shortest rest between frames: the next frame's first edge must come after this bookkeeping is done.
const uint16_t REST_MIN_TICKS = 100 * TICKS_PER_US;
// How far inside its limits every pulse is held: more than the worst error of a pulse's two edges, the poll
// loop's exit (under 0.6 us) on each (measured: firmware/README.md, "Servo pulses").
const uint16_t PULSE_GUARD_TICKS = 2 * TICKS_PER_US;

// Ticks are compared as signed 16-bit differences: the longest wait, the rest after the shortest pulses, must stay
// under 32768 ticks less the lead.
static_assert(FRAME_TICKS - NUM_PULSES * (uint32_t)PULSE_MIN_TICKS < 32768u - REARM_TICKS,
              "the rest between frames is too long for 16-bit tick differences");

struct Pin {
  volatile uint8_t* port;
  uint8_t mask;
};

// The servos' pulses follow one another: the edge that ends servo i's pulse starts servo i + 1's.
struct Chain {
  int8_t current;      // servo whose pulse is high, -1 in the rest between frames
  uint16_t next_edge;  // tick of the next edge
  uint32_t used;       // ticks of the frame spent on pulses so far (16 pulses can exceed 16 bits of ticks)
  Pin lower, raise;    // the pins the next edge lowers and raises (mask 0: none)
};

Pin pins[NUM_PULSES];
uint16_t guard_min[NUM_PULSES], guard_max[NUM_PULSES];  // pulse ticks allowed, from the limits
volatile uint16_t pulse_ticks[NUM_PULSES];
Chain chain;

// target (tenths of a degree) -> pulse ticks, rounded down or up.
uint16_t ticks_floor(uint16_t target_tenths) {
  return (uint16_t)(PULSE_MIN_TICKS + PULSE_SPAN_TICKS * target_tenths / ANGLE_MAX_TENTHS);
}
uint16_t ticks_ceil(uint16_t target_tenths) {
  return (uint16_t)(PULSE_MIN_TICKS + (PULSE_SPAN_TICKS * target_tenths + ANGLE_MAX_TENTHS - 1) / ANGLE_MAX_TENTHS);
}

uint16_t ticks_for(uint8_t servo, uint16_t target_tenths) {
  if (target_tenths > ANGLE_MAX_TENTHS) target_tenths = ANGLE_MAX_TENTHS;
  uint16_t ticks = (uint16_t)(PULSE_MIN_TICKS +
                              (PULSE_SPAN_TICKS * target_tenths + ANGLE_MAX_TENTHS / 2) / ANGLE_MAX_TENTHS);
  if (ticks < guard_min[servo]) ticks = guard_min[servo];
  if (ticks > guard_max[servo]) ticks = guard_max[servo];
  return ticks;
}

void set_guards(const ServoLimits limits[NUM_PULSES]) {
  for (uint8_t i = 0; i < NUM_PULSES; i++) {
    // A table out of order or beyond 180 deg (theta-sim firmware-limits never writes one) is read conservatively.
    const uint16_t max_tenths = limits[i].max_tenths < ANGLE_MAX_TENTHS ? limits[i].max_tenths : ANGLE_MAX_TENTHS;
    const uint16_t min_tenths = limits[i].min_tenths < max_tenths ? limits[i].min_tenths : max_tenths;
    uint16_t lo = ticks_ceil(min_tenths) + PULSE_GUARD_TICKS;
    uint16_t hi = ticks_floor(max_tenths) - PULSE_GUARD_TICKS;
    if (lo > hi) {  // limits narrower than twice the guard: hold their middle, the guard not guaranteed
      lo = hi = (uint16_t)((ticks_ceil(min_tenths) + ticks_floor(max_tenths)) / 2);
    }
    guard_min[i] = lo;
    guard_max[i] = hi;
  }
}

// The high pin goes low and, at the same instant, the next servo's pin goes high. The pins were chosen at the
// previous edge, so these two writes are all there is to do on the tick (a mask of 0 writes the port unchanged,
// which keeps every edge's timing the same).
inline void write_pins(const Pin& lower, const Pin& raise) {
  *lower.port &= ~lower.mask;
  *raise.port |= raise.mask;
}

// Moves the chain past the edge just written: the pins of its next edge, and its tick. After the last servo the
// next edge starts the next frame, 20 ms after this one began, or REST_MIN_TICKS after the last pulse if the pulses
// took longer. Edges follow
// from the previous edge, not from when the interrupt ran, so latency never moves one.
void advance(Chain& c) {
  c.current++;
  if (c.current < (int8_t)NUM_PULSES) {
    const uint16_t ticks = pulse_ticks[c.current] + RAISE_DELAY_TICKS;
    c.next_edge += ticks;
    c.used += ticks;
    c.lower = pins[c.current];
    if (c.current + 1 < (int8_t)NUM_PULSES) {
      c.raise = pins[c.current + 1];
    } else {
      c.raise.mask = 0;
    }
  } else {
    c.current = -1;
    c.next_edge += c.used + REST_MIN_TICKS < FRAME_TICKS ? (uint16_t)(FRAME_TICKS - c.used) : REST_MIN_TICKS;
    c.used = 0;
    c.lower.mask = 0;
    c.raise = pins[0];
  }
}

inline void wait_for(uint16_t tick) {
  while ((int16_t)(TCNT1 - tick) < 0) {
  }
}

}  // namespace

volatile uint16_t servo_pulses_max_latency_ticks = 0;

// Serves every edge that is due or near, then sets the compare match LEAD_TICKS before the next one.
ISR(TIMER1_COMPA_vect) {
  const uint16_t latency = TCNT1 - OCR1A;  // ticks since the compare match
  if (latency > servo_pulses_max_latency_ticks) servo_pulses_max_latency_ticks = latency;
  for (;;) {
    if ((int16_t)(chain.next_edge - TCNT1) > REARM_TICKS) {
      OCR1A = chain.next_edge - LEAD_TICKS;
      return;
    }
    wait_for(chain.next_edge);
    write_pins(chain.lower, chain.raise);
    advance(chain);
  }
}

void servo_pulses_set(const uint16_t targets_tenths[NUM_PULSES]) {
  uint16_t ticks[NUM_PULSES];
  for (uint8_t i = 0; i < NUM_PULSES; i++) ticks[i] = ticks_for(i, targets_tenths[i]);
  // One servo at a time: a 16-bit store must not be torn by the interrupt, but holding interrupts off for the
  // whole copy (about 19 us) would delay the edges' interrupt by as much.
  for (uint8_t i = 0; i < NUM_PULSES; i++) {
    ATOMIC_BLOCK(ATOMIC_RESTORESTATE) { pulse_ticks[i] = ticks[i]; }
  }
}

void servo_pulses_begin(const uint8_t servo_pins[NUM_PULSES], const ServoLimits limits[NUM_PULSES],
                        const uint16_t targets_tenths[NUM_PULSES]) {
  for (uint8_t i = 0; i < NUM_PULSES; i++) {
    digitalWrite(servo_pins[i], LOW);
    pinMode(servo_pins[i], OUTPUT);
    pins[i].port = portOutputRegister(digitalPinToPort(servo_pins[i]));
    pins[i].mask = digitalPinToBitMask(servo_pins[i]);
  }
  set_guards(limits);
  servo_pulses_set(targets_tenths);
  ATOMIC_BLOCK(ATOMIC_RESTORESTATE) {
    // Arduino's init() set Timer1 up for analogWrite(); take it over: normal mode, clock / 8, interrupt on
    // compare A.
    TCCR1A = 0;
    TCCR1B = 0;
    TCNT1 = 0;
    chain.current = -1;
    chain.next_edge = 2 * LEAD_TICKS;
    chain.used = 0;
    chain.lower.port = pins[0].port;
    chain.lower.mask = 0;
    chain.raise = pins[0];
    OCR1A = chain.next_edge - LEAD_TICKS;
    TIFR1 = _BV(OCF1A);
    TIMSK1 = _BV(OCIE1A);
    TCCR1B = _BV(CS11);
  }
}
