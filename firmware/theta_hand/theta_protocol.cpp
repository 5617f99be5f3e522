#include "theta_protocol.h"

namespace theta {

uint16_t crc16_update(uint16_t crc, uint8_t byte) {
  crc ^= (uint16_t)byte << 8;
  for (uint8_t bit = 0; bit < 8; bit++) {
    crc = (crc & 0x8000) ? (uint16_t)((crc << 1) ^ 0x1021) : (uint16_t)(crc << 1);
  }
  return crc;
}

uint16_t crc16(const uint8_t* data, uint8_t len, uint16_t crc) {
  for (uint8_t i = 0; i < len; i++) crc = crc16_update(crc, data[i]);
  return crc;
}

bool Parser::feed(uint8_t byte) {
  switch (pos_) {
    case 0:  // looking for the first sync byte
      if (byte == SYNC0) buf_[pos_++] = byte;
      return false;
    case 1:  // second sync byte; A5 A5 5A still syncs on the second A5
      if (byte == SYNC1) {
        buf_[pos_++] = byte;
      } else if (byte != SYNC0) {
        pos_ = 0;
      }
      return false;
    case 5:  // payload length
      if (byte > MAX_PAYLOAD) {
        // Not a frame: drop the first sync byte and scan what followed it (the 5A cannot start a frame). Four
        // bytes cannot hold a whole frame, so the replay never completes one.
        uint8_t replay[4] = {buf_[2], buf_[3], buf_[4], byte};
        pos_ = 0;
        for (uint8_t i = 0; i < sizeof(replay); i++) feed(replay[i]);
        return false;
      }
      buf_[pos_++] = byte;
      total_ = HEADER_LEN + byte + CRC_LEN;
      return false;
    default:
      buf_[pos_++] = byte;
      if (pos_ > HEADER_LEN && pos_ == total_) {
        pos_ = 0;
        return true;
      }
      return false;
  }
}

void Parser::rescan() { queue_again(total_); }

void Parser::expire() {
  queue_again(pos_);
  pos_ = 0;
}

void Parser::queue_again(uint8_t frame_len) {
  // The frame's bytes came from the queue if one was being replayed, so frame[1..] and the queue's unread rest
  // together are at most the queue's length less one: the new queue always fits.
  uint8_t next[sizeof(replay_)];
  uint8_t n = 0;
  for (uint8_t i = 1; i < frame_len; i++) next[n++] = buf_[i];
  while (replaying() && n < sizeof(next)) next[n++] = next_replayed();
  for (uint8_t i = 0; i < n; i++) replay_[i] = next[i];
  replay_len_ = n;
  replay_pos_ = 0;
}

bool Parser::crc_ok() const {
  const uint8_t n = length();
  const uint16_t crc = crc16(buf_ + 2, (uint8_t)(4 + n));  // version .. payload
  return crc == get_u16(buf_ + HEADER_LEN + n);
}

Status check_frame(const Parser& frame) {
  if (!frame.crc_ok()) return STATUS_BAD_CRC;
  if (frame.version() != VERSION) return STATUS_BAD_VERSION;
  uint8_t expected_len;
  switch (frame.type()) {
    case TYPE_COMMAND: expected_len = COMMAND_LEN; break;
    case TYPE_HEARTBEAT: expected_len = HEARTBEAT_LEN; break;
    default: return STATUS_BAD_TYPE;
  }
  return frame.length() == expected_len ? STATUS_OK : STATUS_BAD_LENGTH;
}

uint8_t encode_ack(uint8_t* out, uint8_t seq, uint8_t status, const uint16_t targets[NUM_TARGETS]) {
  uint8_t n = 0;
  out[n++] = SYNC0;
  out[n++] = SYNC1;
  out[n++] = VERSION;
  out[n++] = TYPE_ACK;
  out[n++] = seq;
  out[n++] = ACK_LEN;
  out[n++] = status;
  for (uint8_t i = 0; i < NUM_TARGETS; i++) {
    out[n++] = (uint8_t)(targets[i] & 0xFF);
    out[n++] = (uint8_t)(targets[i] >> 8);
  }
  const uint16_t crc = crc16(out + 2, (uint8_t)(n - 2));
  out[n++] = (uint8_t)(crc & 0xFF);
  out[n++] = (uint8_t)(crc >> 8);
  return n;
}

}  // namespace theta
