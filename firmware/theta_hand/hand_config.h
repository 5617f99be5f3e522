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
// The pulse chain drives one more: the thumb's basal rotation servo, which THETA does not command. It holds
// THUMB_ROTATION_HOLD_TENTHS (generated below from the calibration entry) from power-up on, through the watchdog's
// safe pose too: it pulls no cable, and the thumb keeps the place the twin assumes (assets/dexhand/README.md, step 6).
#define NUM_PULSES (NUM_SERVOS + 1)
#define THUMB_ROTATION_PIN 24  // the stock sketch's TRN (Hand_12b.ino at e88ebd7, setup(), line 181)

// Servo pulse: horn angle 0..180 deg -> 700..2300 us (Emax ES3352-class micro servos, shared/REFERENCE.md
// section 2), one pulse per servo every 20 ms (50 Hz), or as often as the 16 pulses one after another allow.
#define PULSE_MIN_US 700
#define PULSE_MAX_US 2300
#define ANGLE_MAX_TENTHS 1800
#define FRAME_US 20000

// Servo signal pins (Arduino Mega digital pins), in servo order: the stock DexHand's wiring, so this firmware
// flashes onto a hand built for the stock sketch with no rewiring. Each servo sits on the pin its stock counterpart
// is attached to in TheRobotStudio/V1.0-Dexhand, "V1.0 DexHand_12/Hand_12b.ino" at commit e88ebd7, setup(),
// lines 162-181 (the stock name and line in the comment). Two assumptions, to check on a built hand:
// - "Outward" knuckle servos abduct the finger away from the middle finger (radial for the index and, by choice,
//   the middle; ulnar for ring and little). If a finger yaws the wrong way, swap its two knuckle pins here.
// - The thumb's knuckle pair (TO 47, TI 45) flexes and rolls it as the stock sketch mixes them; which of the two
//   rolls the thumb which way is a choice, as for the fingers: if it rolls the wrong way, swap the two pins.
// The stock sketch marks FI, RO, RI, RT, LI and LT as inverted (mounted mirror-wise, lines 37-52): give those
// servos `"inverted": true` in the hand's calibration entry (theta_sim/data/calibration.json).
// firmware/sim/theta_sim_host.c reads this same table (it includes this file).
static const uint8_t SERVO_PINS[NUM_SERVOS] = {
    47,  //  0 thumb_knuckle_outward TO  (TON, line 178)
    45,  //  1 thumb_knuckle_inward  TI  (TII, line 179)
    46,  //  2 thumb_tendon          TT  (TTN, line 180)
    50,  //  3 index_knuckle_radial  FO  (FON, line 162)
    51,  //  4 index_knuckle_ulnar   FI  (FII, line 163)
    48,  //  5 index_tendon          FT  (FTN, line 164)
    52,  //  6 middle_knuckle_radial MO  (MON, line 166)
    53,  //  7 middle_knuckle_ulnar  MI  (MIN, line 167)
    49,  //  8 middle_tendon         MT  (MTN, line 168)
    31,  //  9 ring_knuckle_radial   RI  (RII, line 171)
    30,  // 10 ring_knuckle_ulnar    RO  (ROI, line 170)
    26,  // 11 ring_tendon           RT  (RTI, line 172)
    29,  // 12 pinky_knuckle_radial  LI  (LII, line 175)
    28,  // 13 pinky_knuckle_ulnar   LO  (LON, line 174)
    27,  // 14 pinky_tendon          LT  (LTI, line 176)
};

// typedef: the simulator host includes this file as C.
typedef struct ServoLimits {
  uint16_t min_tenths;   // lowest horn target accepted, tenths of a degree
  uint16_t max_tenths;   // highest horn target accepted
  uint16_t safe_tenths;  // slack angle: the cable released, so the springs open the finger
} ServoLimits;

// BEGIN GENERATED LIMITS: `theta-sim firmware-limits --device-id sim` writes this
// table from theta_sim/data/calibration.json (min_deg / max_deg x 10). The safe angle is the end of travel
// away from pulling (min_deg; max_deg for an inverted servo), as Hand.slack() sends.
static const ServoLimits SERVO_LIMITS[NUM_SERVOS] = {
    {100, 1010, 100},  //  0 thumb_knuckle_outward
    {100, 1010, 100},  //  1 thumb_knuckle_inward
    {100, 1310, 100},  //  2 thumb_tendon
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
// The thumb's rotation servo, not one of the 15, holds this angle (thumb_rotation_hold_deg x 10).
#define THUMB_ROTATION_HOLD_TENTHS 1200
// END GENERATED LIMITS

#endif  // THETA_HAND_CONFIG_H
