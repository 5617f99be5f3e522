// The `theta` v1 serial protocol (docs/serial-protocol.md): frame constants, CRC-16/CCITT-FALSE, a byte-by-byte
// parser that resynchronises on garbage, the checks that decide an ACK's status, and the ACK encoder.
// Plain C++ with no Arduino dependency, so it can be compiled and tested on a PC as well.
#ifndef THETA_PROTOCOL_H
#define THETA_PROTOCOL_H

#include <stdint.h>

namespace theta {

const uint8_t SYNC0 = 0xA5;
const uint8_t SYNC1 = 0x5A;
const uint8_t VERSION = 0x01;
const uint8_t MAX_PAYLOAD = 64;
const uint8_t HEADER_LEN = 6;  // sync (2), version, type, seq, length
const uint8_t CRC_LEN = 2;
const uint8_t NUM_TARGETS = 15;

enum Type : uint8_t {
  TYPE_COMMAND = 0x01,    // host -> hand: 15 x uint16 targets, tenths of a degree
  TYPE_HEARTBEAT = 0x02,  // host -> hand: no payload, "hold the pose"
  TYPE_ACK = 0x81,        // hand -> host: status + 15 x uint16 applied targets
};

const uint8_t COMMAND_LEN = 2 * NUM_TARGETS;      // 30
const uint8_t HEARTBEAT_LEN = 0;
const uint8_t ACK_LEN = 1 + 2 * NUM_TARGETS;      // 31
const uint8_t ACK_FRAME_LEN = HEADER_LEN + ACK_LEN + CRC_LEN;  // 39

enum Status : uint8_t {
  STATUS_OK = 0,           // command applied as sent (or heartbeat received)
  STATUS_CLAMPED = 1,      // command applied, one or more targets clamped
  STATUS_BAD_CRC = 2,      // nothing moved
  STATUS_BAD_LENGTH = 3,   // nothing moved
  STATUS_BAD_VERSION = 4,  // nothing moved
  STATUS_BAD_TYPE = 5,     // nothing moved
  STATUS_WATCHDOG = 6,     // unsolicited: went to the safe pose
  STATUS_BOOT = 7,         // unsolicited, seq 0: (re)started, holding the safe pose
};

// CRC-16/CCITT-FALSE: polynomial 0x1021, initial value 0xFFFF, no reflection, no final XOR ("123456789" -> 0x29B1).
const uint16_t CRC_INIT = 0xFFFF;
uint16_t crc16_update(uint16_t crc, uint8_t byte);
uint16_t crc16(const uint8_t* data, uint8_t len, uint16_t crc = CRC_INIT);

// Collects one frame byte by byte. It scans for A5 5A; a length over MAX_PAYLOAD cannot start a frame, so it drops
// the first sync byte and scans the bytes after it again. A frame is "whole" once its two CRC bytes have arrived,
// whatever they hold: feed() then returns true and the accessors describe that frame until the next feed().
class Parser {
 public:
  Parser() : pos_(0), total_(0), replay_len_(0), replay_pos_(0) {}
  bool feed(uint8_t byte);

  // The whole frame just returned was rejected (a bad CRC, say): its length byte may be noise, and a real frame
  // may start inside it (noise right before a frame, no gap). Queue its bytes after the first sync byte (and what
  // was still queued) to be fed again before any new byte: replaying() / next_replayed().
  void rescan();
  // The line went quiet with a frame still incomplete: its length byte may be noise claiming bytes that will never
  // come, with a whole frame inside what did come. Queue those bytes after the first sync byte, as rescan() does.
  void expire();
  bool pending() const { return pos_ > 0; }  // a frame is begun but not yet whole
  bool replaying() const { return replay_pos_ < replay_len_; }
  uint8_t next_replayed() { return replay_[replay_pos_++]; }

  uint8_t version() const { return buf_[2]; }
  uint8_t type() const { return buf_[3]; }
  uint8_t seq() const { return buf_[4]; }
  uint8_t length() const { return buf_[5]; }
  const uint8_t* payload() const { return buf_ + HEADER_LEN; }
  bool crc_ok() const;

 private:
  uint8_t buf_[HEADER_LEN + MAX_PAYLOAD + CRC_LEN];
  uint8_t pos_;    // bytes of the current frame collected so far
  uint8_t total_;  // the current frame's length in bytes, once its length byte has arrived
  uint8_t replay_[HEADER_LEN + MAX_PAYLOAD + CRC_LEN];  // bytes to scan again (rescan)
  uint8_t replay_len_, replay_pos_;
  void queue_again(uint8_t frame_len);  // buf_[1..frame_len) and the queue's unread rest become the queue
};

// The status a whole frame earns before its content is acted on: BAD_CRC, BAD_VERSION, BAD_TYPE or BAD_LENGTH
// (checked in that order), else OK (a COMMAND may still be CLAMPED when applied).
Status check_frame(const Parser& frame);

// Little-endian uint16 at p.
inline uint16_t get_u16(const uint8_t* p) { return (uint16_t)(p[0] | ((uint16_t)p[1] << 8)); }

// Writes a whole ACK frame (ACK_FRAME_LEN bytes) into out; returns its length.
uint8_t encode_ack(uint8_t* out, uint8_t seq, uint8_t status, const uint16_t targets[NUM_TARGETS]);

}  // namespace theta

#endif  // THETA_PROTOCOL_H
