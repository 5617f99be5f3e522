// The hand's configuration: watchdog time, servo pins and per-servo limits, all in SERVO_NAMES order
// (theta_sim/twin/dimensions.py). Edit this file to fit a real hand; nothing else in the sketch holds a number
// that depends on the hand.
#ifndef THETA_HAND_CONFIG_H
#define THETA_HAND_CONFIG_H

#include <stdint.h>

// No valid frame for this long moves every servo to its safe angle (docs/serial-protocol.md, "Watchdog").
#ifndef WATCHDOG_MS
#define WATCHDOG_MS 500
#endif

#define SERIAL_BAUD 115200
#define NUM_SERVOS 15

// Servo pulse: horn angle 0..180 deg -> 700..2300 us (Emax ES3352-class micro servos, shared/REFERENCE.md
// section 2), one pulse per servo every 20 ms (50 Hz).
#define PULSE_MIN_US 700
#define PULSE_MAX_US 2300
#define ANGLE_MAX_TENTHS 1800
#define FRAME_US 20000

// Servo signal pins (Arduino Mega digital pins), in servo order. D22..D36 are PA0..PA7 and PC7..PC1 on the Mega's
// double header, free of the UARTs, SPI, I2C and the timer outputs. firmware/sim/theta_sim_host.c watches the
// same pins by port and bit: change both together.
static const uint8_t SERVO_PINS[NUM_SERVOS] = {
    22,  //  0 thumb_rotation        PA0
    23,  //  1 thumb_flexor          PA1
    24,  //  2 thumb_tip_flexor      PA2
    25,  //  3 index_knuckle_radial  PA3
    26,  //  4 index_knuckle_ulnar   PA4
    27,  //  5 index_tendon          PA5
    28,  //  6 middle_knuckle_radial PA6
    29,  //  7 middle_knuckle_ulnar  PA7
    30,  //  8 middle_tendon         PC7
    31,  //  9 ring_knuckle_radial   PC6
    32,  // 10 ring_knuckle_ulnar    PC5
    33,  // 11 ring_tendon           PC4
    34,  // 12 pinky_knuckle_radial  PC3
    35,  // 13 pinky_knuckle_ulnar   PC2
    36,  // 14 pinky_tendon          PC1
};

struct ServoLimits {
  uint16_t min_tenths;   // lowest horn target accepted, tenths of a degree
  uint16_t max_tenths;   // highest horn target accepted
  uint16_t safe_tenths;  // slack angle: the cable released, so the springs open the finger
};

// BEGIN GENERATED LIMITS: `theta-sim firmware-limits --device-id sim` writes this
// table from theta_sim/data/calibration.json (min_deg / max_deg x 10). The safe angle is the end of travel
// away from pulling (min_deg; max_deg for an inverted servo), as Hand.slack() sends.
static const ServoLimits SERVO_LIMITS[NUM_SERVOS] = {
    {100, 950, 100},   //  0 thumb_rotation
    {100, 770, 100},   //  1 thumb_flexor
    {100, 770, 100},   //  2 thumb_tip_flexor
    {100, 1070, 100},  //  3 index_knuckle_radial
    {100, 1070, 100},  //  4 index_knuckle_ulnar
    {100, 1310, 100},  //  5 index_tendon
    {100, 1070, 100},  //  6 middle_knuckle_radial
    {100, 1070, 100},  //  7 middle_knuckle_ulnar
    {100, 1310, 100},  //  8 middle_tendon
    {100, 1070, 100},  //  9 ring_knuckle_radial
    {100, 1070, 100},  // 10 ring_knuckle_ulnar
    {100, 1310, 100},  // 11 ring_tendon
    {100, 1070, 100},  // 12 pinky_knuckle_radial
    {100, 1070, 100},  // 13 pinky_knuckle_ulnar
    {100, 1310, 100},  // 14 pinky_tendon
};
// END GENERATED LIMITS

#endif  // THETA_HAND_CONFIG_H
