// theta_hand: THETA's DexHand firmware for an Arduino Mega 2560, speaking the `theta` v1 protocol
// (docs/serial-protocol.md) over USB serial at 115200 baud.
//
// - Every frame received whole is answered with one ACK: the frame's sequence number, a status and the 15 targets
//   the servos now hold. Frames with a bad CRC, version, type or length move nothing.
// - COMMAND targets are clamped to each servo's limits (hand_config.h); status CLAMPED says one or more were.
// - At start-up the hand holds its safe pose and sends an unsolicited BOOT ACK (sequence number 0).
// - The thumb's rotation servo, not one of the 15, holds THUMB_ROTATION_HOLD_TENTHS throughout (hand_config.h).
// - No valid frame for WATCHDOG_MS moves every servo to its safe angle and sends one unsolicited WATCHDOG ACK.
//   The hand never moves on its own otherwise.
//
// Built in CI by firmware/Makefile and run in the simavr simulator (firmware/sim/theta_sim_host.c).

#include "hand_config.h"
#include "servo_pulses.h"
#include "theta_protocol.h"

static theta::Parser parser;
// Targets the servos hold now, tenths of a degree: the 15, then the thumb rotation's, which never changes.
static uint16_t applied[NUM_PULSES];
static uint8_t pulse_pins[NUM_PULSES];
static ServoLimits pulse_limits[NUM_PULSES];
static uint8_t last_seq = 0;           // sequence number of the last valid frame (the WATCHDOG ACK's)
static uint32_t last_valid_ms = 0;     // millis() at the last valid frame
static bool watchdog_armed = false;    // a valid frame arrived since start-up or the last watchdog trip

static void send_ack(uint8_t seq, uint8_t status) {
  uint8_t frame[theta::ACK_FRAME_LEN];
  const uint8_t n = theta::encode_ack(frame, seq, status, applied);
  Serial.write(frame, n);
}

static void go_safe() {
  for (uint8_t i = 0; i < NUM_SERVOS; i++) applied[i] = SERVO_LIMITS[i].safe_tenths;
  servo_pulses_set(applied);
}

// Clamps each target to its servo's limits and applies them all; returns CLAMPED if any was clamped.
static theta::Status apply_command(const uint8_t* payload) {
  theta::Status status = theta::STATUS_OK;
  for (uint8_t i = 0; i < NUM_SERVOS; i++) {
    uint16_t target = theta::get_u16(payload + 2 * i);
    if (target < SERVO_LIMITS[i].min_tenths) {
      target = SERVO_LIMITS[i].min_tenths;
      status = theta::STATUS_CLAMPED;
    } else if (target > SERVO_LIMITS[i].max_tenths) {
      target = SERVO_LIMITS[i].max_tenths;
      status = theta::STATUS_CLAMPED;
    }
    applied[i] = target;
  }
  servo_pulses_set(applied);
  return status;
}

static void handle_frame() {
  theta::Status status = theta::check_frame(parser);
  if (status == theta::STATUS_OK) {
    if (parser.type() == theta::TYPE_COMMAND) status = apply_command(parser.payload());
    last_valid_ms = millis();
    watchdog_armed = true;
    last_seq = parser.seq();  // only a valid frame's number: a corrupted frame's may be the corrupted byte
  }
  send_ack(parser.seq(), status);
  // A candidate with a bad CRC, or with a wrong version and a CRC right by chance, may be noise that met a sync
  // pair, with a good frame beginning inside it (as the host's parser does). A well-formed frame of this version
  // rejected for its type or length is a frame, and what it carries stays payload.
  if (status == theta::STATUS_BAD_CRC || status == theta::STATUS_BAD_VERSION) parser.rescan();
}

static void check_watchdog() {
  if (watchdog_armed && (uint32_t)(millis() - last_valid_ms) >= WATCHDOG_MS) {
    watchdog_armed = false;  // one WATCHDOG ACK per silence; the next valid frame re-arms it
    go_safe();
    send_ack(last_seq, theta::STATUS_WATCHDOG);
  }
}

void setup() {
  for (uint8_t i = 0; i < NUM_SERVOS; i++) {
    pulse_pins[i] = SERVO_PINS[i];
    pulse_limits[i] = SERVO_LIMITS[i];
    applied[i] = SERVO_LIMITS[i].safe_tenths;
  }
  pulse_pins[NUM_SERVOS] = THUMB_ROTATION_PIN;
  pulse_limits[NUM_SERVOS] = {THUMB_ROTATION_HOLD_TENTHS, THUMB_ROTATION_HOLD_TENTHS, THUMB_ROTATION_HOLD_TENTHS};
  applied[NUM_SERVOS] = THUMB_ROTATION_HOLD_TENTHS;
  servo_pulses_begin(pulse_pins, pulse_limits, applied);
  Serial.begin(SERIAL_BAUD);
  send_ack(0, theta::STATUS_BOOT);
}

// A host writes a frame in one go: 38 bytes take 3.3 ms at 115200 baud, so bytes arrive ~87 us apart. A frame
// begun but still incomplete when the line has been quiet for several milliseconds will not be completed: either
// its rest was lost or its length byte was noise. Its bytes are scanned again (a good frame may sit inside) and
// the parser starts over, instead of swallowing the next frame.
static const uint16_t FRAME_GAP_US = 5000;

void loop() {
  static uint32_t last_byte_us = 0;
  for (;;) {
    uint8_t byte;
    if (parser.replaying()) {  // bytes of a rejected or expired frame, scanned again before anything new
      byte = parser.next_replayed();
    } else if (Serial.available() > 0) {
      last_byte_us = micros();
      byte = (uint8_t)Serial.read();
    } else if (parser.pending() && (uint32_t)(micros() - last_byte_us) > FRAME_GAP_US) {
      parser.expire();  // only with nothing buffered: bytes still in the buffer arrived before the gap's end
      continue;
    } else {
      break;
    }
    if (parser.feed(byte)) handle_frame();
  }
  check_watchdog();
}
