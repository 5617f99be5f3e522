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
const uint8_t GROUP_A_FIRST = 0, GROUP_A_COUNT = 8;  // at most 8 x 2.3 ms = 18.4 ms per frame
const uint8_t GROUP_B_FIRST = 8, GROUP_B_COUNT = NUM_SERVOS - 8;

// The compare match comes LEAD_TICKS before an edge. What can hold the interrupt off is one other interrupt
// (Timer1's compare outranks the UART's and Timer0's: the ATmega2560 serves pending interrupts in vector order)
// or one section with interrupts off, each a few dozen instructions. In simavr under the fuzz stream
// (tests/test_fuzz_firmware.py) the interrupt ran at most 12.5 us after its match; 40 us is three times that.
const uint16_t LEAD_TICKS = 40 * TICKS_PER_US;
// An edge nearer than this is waited for at once: a compare match set on a tick already past would come a whole
// counter cycle (32 ms) late.
const int16_t REARM_TICKS = LEAD_TICKS + 16 * TICKS_PER_US;
// The two groups' edges this close are written in one pass, the second right after the first one's pin writes
// (about 1 us) rather than after its bookkeeping (several us).
const uint16_t COINCIDENT_TICKS = 20 * TICKS_PER_US;
// A pulse rises about 11 cycles after the previous one's fall (the second of the two pin writes) but falls on
// its tick: scheduled one tick (8 cycles) longer, it comes out within a few cycles of its length on average.
const uint16_t RAISE_DELAY_TICKS = 1;
// How far inside its limits every pulse is held: more than an edge's worst error, the poll loop's exit (one
// iteration, under 1 us) plus one coincident write (under 1 us).
const uint16_t PULSE_GUARD_TICKS = 2 * TICKS_PER_US;

struct Pin {
  volatile uint8_t* port;
  uint8_t mask;
};

struct Group {
  uint8_t first, count;
  int8_t current;      // servo (within the group) whose pulse is high, -1 in the rest between frames
  uint16_t next_edge;  // tick of the group's next edge
  uint16_t used;       // ticks of the frame spent on pulses so far
  Pin lower, raise;    // the pins the next edge lowers and raises (mask 0: none)
};

Pin pins[NUM_SERVOS];
uint16_t guard_min[NUM_SERVOS], guard_max[NUM_SERVOS];  // pulse ticks allowed, from the limits
volatile uint16_t pulse_ticks[NUM_SERVOS];
Group group_a;
Group group_b;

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

void set_guards(const ServoLimits limits[NUM_SERVOS]) {
  for (uint8_t i = 0; i < NUM_SERVOS; i++) {
    uint16_t lo = ticks_ceil(limits[i].min_tenths) + PULSE_GUARD_TICKS;
    uint16_t hi = ticks_floor(limits[i].max_tenths) - PULSE_GUARD_TICKS;
    if (lo > hi) {  // limits narrower than the guard: hold the middle
      lo = hi = (uint16_t)((ticks_ceil(limits[i].min_tenths) + ticks_floor(limits[i].max_tenths)) / 2);
    }
    guard_min[i] = lo;
    guard_max[i] = hi;
  }
}

// The high pin goes low and, at the same instant, the next servo's pin goes high. The pins were chosen at the
// previous edge, so these two writes are all there is to do on the tick.
inline void write_edge(const Group& g) {
  *g.lower.port &= ~g.lower.mask;
  *g.raise.port |= g.raise.mask;
}

// Moves the group past the edge just written: the pins of its next edge, and its tick. After the group's last
// servo the next edge starts the next frame. Edges follow from the previous edge, not from when the interrupt ran,
// so nothing ever stretches the frame.
void advance(Group& g) {
  g.current++;
  if (g.current < (int8_t)g.count) {
    const uint8_t servo = g.first + g.current;
    const uint16_t ticks = pulse_ticks[servo] + RAISE_DELAY_TICKS;
    g.next_edge += ticks;
    g.used += ticks;
    g.lower = pins[servo];
    if (g.current + 1 < (int8_t)g.count) {
      g.raise = pins[servo + 1];
    } else {
      g.raise.mask = 0;
    }
  } else {
    g.current = -1;
    g.next_edge += FRAME_TICKS - g.used;
    g.used = 0;
    g.lower.mask = 0;
    g.raise = pins[g.first];
  }
}

inline void wait_for(uint16_t tick) {
  while ((int16_t)(TCNT1 - tick) < 0) {
  }
}

void start_group(Group& g, uint8_t first, uint8_t count, uint16_t first_edge) {
  g.first = first;
  g.count = count;
  g.current = -1;
  g.next_edge = first_edge;
  g.used = 0;
  g.lower.port = pins[first].port;
  g.lower.mask = 0;
  g.raise = pins[first];
}

}  // namespace

volatile uint16_t servo_pulses_max_latency_ticks = 0;

// Serves every edge that is due or near, then sets the compare match LEAD_TICKS before the next one.
ISR(TIMER1_COMPA_vect) {
  const uint16_t latency = TCNT1 - OCR1A;  // ticks since the compare match
  if (latency > servo_pulses_max_latency_ticks) servo_pulses_max_latency_ticks = latency;
  for (;;) {
    const bool a_first = (int16_t)(group_a.next_edge - group_b.next_edge) <= 0;
    Group& first = a_first ? group_a : group_b;
    Group& second = a_first ? group_b : group_a;
    if ((int16_t)(first.next_edge - TCNT1) > REARM_TICKS) {
      OCR1A = first.next_edge - LEAD_TICKS;
      return;
    }
    wait_for(first.next_edge);
    write_edge(first);
    const bool both = (uint16_t)(second.next_edge - first.next_edge) <= COINCIDENT_TICKS;
    if (both) {
      wait_for(second.next_edge);
      write_edge(second);
    }
    advance(first);
    if (both) advance(second);
  }
}

void servo_pulses_set(const uint16_t targets_tenths[NUM_SERVOS]) {
  uint16_t ticks[NUM_SERVOS];
  for (uint8_t i = 0; i < NUM_SERVOS; i++) ticks[i] = ticks_for(i, targets_tenths[i]);
  // One servo at a time: a 16-bit store must not be torn by the interrupt, but holding interrupts off for the
  // whole copy (about 19 us) would delay the edges' interrupt by as much.
  for (uint8_t i = 0; i < NUM_SERVOS; i++) {
    ATOMIC_BLOCK(ATOMIC_RESTORESTATE) { pulse_ticks[i] = ticks[i]; }
  }
}

void servo_pulses_begin(const uint8_t servo_pins[NUM_SERVOS], const ServoLimits limits[NUM_SERVOS],
                        const uint16_t targets_tenths[NUM_SERVOS]) {
  for (uint8_t i = 0; i < NUM_SERVOS; i++) {
    digitalWrite(servo_pins[i], LOW);
    pinMode(servo_pins[i], OUTPUT);
    pins[i].port = portOutputRegister(digitalPinToPort(servo_pins[i]));
    pins[i].mask = digitalPinToBitMask(servo_pins[i]);
  }
  set_guards(limits);
  servo_pulses_set(targets_tenths);
  ATOMIC_BLOCK(ATOMIC_RESTORESTATE) {
    // Arduino's init() set Timer1 up for analogWrite(); take it over: normal mode, clock / 8, interrupt on
    // compare A. Group B starts half a frame later so the groups' edges rarely meet.
    TCCR1A = 0;
    TCCR1B = 0;
    TCNT1 = 0;
    start_group(group_a, GROUP_A_FIRST, GROUP_A_COUNT, 2 * LEAD_TICKS);
    start_group(group_b, GROUP_B_FIRST, GROUP_B_COUNT, FRAME_TICKS / 2);
    OCR1A = group_a.next_edge - LEAD_TICKS;
    TIFR1 = _BV(OCF1A);
    TIMSK1 = _BV(OCIE1A);
    TCCR1B = _BV(CS11);
  }
}
