"""Wire formats of the real hand: ``theta`` v1 here, the stock ``dexhand-v1`` in ``dexhand_v1`` (spec:
``docs/serial-protocol.md``).

Bytes in, values out and back; no port and no clock, so the serial backend, firmware fakes and tests share one codec.
"""

from __future__ import annotations

import math
import struct
from collections.abc import Sequence
from dataclasses import dataclass
from enum import IntEnum
from typing import Literal

from theta_sim.errors import ThetaSimError

PROTOCOLS: tuple[str, ...] = ("dexhand-v1", "theta")


class ProtocolError(ThetaSimError, ValueError):
    """A value that cannot be encoded, or bytes that are not a valid frame of the protocol."""


# --- CRC-16/CCITT-FALSE: poly 0x1021, init 0xFFFF, no reflection, no final XOR --------------------------------
def _crc_entry(crc: int) -> int:
    for _ in range(8):
        crc = ((crc << 1) ^ 0x1021) if crc & 0x8000 else (crc << 1)
    return crc & 0xFFFF


_CRC_TABLE = tuple(_crc_entry(byte << 8) for byte in range(256))  # one byte at a time instead of one bit


def crc16_ccitt_false(data: bytes, crc: int = 0xFFFF) -> int:
    """CRC-16/CCITT-FALSE of ``data``; pass a previous result as ``crc`` to continue over more bytes."""
    for byte in data:
        crc = ((crc << 8) & 0xFFFF) ^ _CRC_TABLE[(crc >> 8) ^ byte]
    return crc


# --- theta v1 ----------------------------------------------------------------------------------------------------
SYNC, VERSION = b"\xa5\x5a", 0x01
COMMAND, HEARTBEAT, ACK = 0x01, 0x02, 0x81  # frame types; bit 7 set = hand to host
MAX_PAYLOAD = 64
HEADER_LEN, CRC_LEN = 6, 2  # header: sync, version, type, seq, length
MAX_FRAME_LEN = HEADER_LEN + MAX_PAYLOAD + CRC_LEN  # 72
NUM_TARGETS = 15  # servo horn targets, in theta_sim.twin.dimensions.SERVO_NAMES order
COMMAND_PAYLOAD_LEN, ACK_PAYLOAD_LEN = 2 * NUM_TARGETS, 1 + 2 * NUM_TARGETS  # 30, 31
MAX_HORN_DEG = 180.0

_TARGETS = struct.Struct(f"<{NUM_TARGETS}H")


class Status(IntEnum):
    """First payload byte of an ACK."""
    OK = 0
    CLAMPED = 1
    BAD_CRC = 2
    BAD_LENGTH = 3
    BAD_VERSION = 4
    BAD_TYPE = 5
    WATCHDOG = 6
    BOOT = 7


def round_half_up(value: float) -> int:
    # Not round(): Python rounds halves to even, the firmware (and most people) expect 90.5 -> 91.
    return math.floor(value + 0.5)


def _floats(values: Sequence[float], what: str, *, horn: bool) -> list[float]:
    """15 finite floats (within 0..180 if ``horn``), or ProtocolError naming the first bad one."""
    try:
        floats = [float(v) for v in values]
    except (TypeError, ValueError) as exc:
        raise ProtocolError(f"{what}: every value must be a number ({exc})") from None
    if len(floats) != NUM_TARGETS:
        raise ProtocolError(f"{what}: expected {NUM_TARGETS} values, got {len(floats)}")
    for i, v in enumerate(floats):
        # Horn targets are not clamped here: the caller clamps to each servo's limits, so 200 deg is a bug upstream.
        if not math.isfinite(v) or (horn and not 0.0 <= v <= MAX_HORN_DEG):
            raise ProtocolError(f"{what}: value {i} is {v}, " + ("not within 0..180 deg" if horn else "not finite"))
    return floats


def _pack_tenths(horn_deg: Sequence[float], what: str) -> bytes:
    return _TARGETS.pack(*(round_half_up(v * 10.0) for v in _floats(horn_deg, what, horn=True)))


def _status(value: int) -> Status:
    try:
        return Status(value)
    except ValueError:
        raise ProtocolError(f"unknown ACK status {value!r}") from None


def encode_frame(type_: int, seq: int, payload: bytes = b"", *, version: int = VERSION) -> bytes:
    """Any theta frame; ``version`` is a parameter only so tests can build frames of an unknown version."""
    if len(payload) > MAX_PAYLOAD:
        raise ProtocolError(f"payload of {len(payload)} bytes exceeds {MAX_PAYLOAD}")
    for name, value in (("version", version), ("type", type_), ("seq", seq)):
        # The caller wraps its counter (seq & 0xFF): an out-of-range seq here is a bug, not something to hide.
        if isinstance(value, bool) or not isinstance(value, int) or not 0 <= value <= 0xFF:
            raise ProtocolError(f"{name} must be an integer 0..255, got {value!r}")
    body = bytes((version, type_, seq, len(payload))) + bytes(payload)
    return SYNC + body + crc16_ccitt_false(body).to_bytes(2, "little")


def encode_command(seq: int, horn_deg: Sequence[float]) -> bytes:
    """COMMAND: 15 servo horn targets in degrees (0..180), sent as uint16 tenths of a degree."""
    return encode_frame(COMMAND, seq, _pack_tenths(horn_deg, "COMMAND"))


def encode_heartbeat(seq: int) -> bytes:
    """HEARTBEAT: empty payload, 'the host is alive, hold the pose'."""
    return encode_frame(HEARTBEAT, seq)


def encode_ack(seq: int, status: int, applied_deg: Sequence[float]) -> bytes:
    """ACK as the firmware sends it; used by firmware fakes in tests."""
    return encode_frame(ACK, seq, bytes((_status(status),)) + _pack_tenths(applied_deg, "ACK"))


@dataclass(frozen=True)
class Frame:
    """One theta frame whose CRC checked out."""
    version: int
    type: int
    seq: int
    payload: bytes


def _unpack_targets(frame: Frame, kind: int, length: int, offset: int) -> tuple[float, ...]:
    name = "ACK" if kind == ACK else "COMMAND"
    if frame.version != VERSION or frame.type != kind:
        raise ProtocolError(f"not a v{VERSION} {name} frame: version {frame.version}, type 0x{frame.type:02X}")
    if len(frame.payload) != length:
        raise ProtocolError(f"{name} payload must be {length} bytes, got {len(frame.payload)}")
    return tuple(t / 10.0 for t in _TARGETS.unpack_from(frame.payload, offset))


def decode_command(frame: Frame) -> tuple[float, ...]:
    """The 15 horn targets (degrees) of a COMMAND frame; for firmware fakes."""
    return _unpack_targets(frame, COMMAND, COMMAND_PAYLOAD_LEN, 0)


@dataclass(frozen=True)
class Ack:
    """The hand's answer: which frame, what happened, and the targets the servos now hold (degrees)."""
    seq: int
    status: Status
    applied_deg: tuple[float, ...]

    @classmethod
    def from_frame(cls, frame: Frame) -> Ack:
        applied = _unpack_targets(frame, ACK, ACK_PAYLOAD_LEN, 1)
        return cls(frame.seq, _status(frame.payload[0]), applied)


@dataclass(frozen=True)
class ParseError:
    """Rejected frame-shaped bytes, reported (not raised) so the link keeps running; bad_crc fields may be noise."""
    kind: Literal["bad_crc", "bad_version"]
    seq: int
    type: int = 0
    version: int = VERSION


class FrameParser:
    """Streaming theta parser: feed it whatever the port returned, get the complete frames back in order."""

    def __init__(self, max_buffer: int = 4096) -> None:
        if max_buffer < MAX_FRAME_LEN:
            raise ProtocolError(f"max_buffer must hold one whole frame ({MAX_FRAME_LEN} bytes), got {max_buffer}")
        self.max_buffer = max_buffer
        self.discarded = 0  # bytes skipped as garbage, for link statistics
        self._buf = bytearray()

    @property
    def buffered(self) -> int:
        """Bytes held back as the start of a frame not yet complete (always < MAX_FRAME_LEN between calls)."""
        return len(self._buf)

    def feed(self, data: bytes) -> list[Frame | ParseError]:
        """Frames and errors completed by ``data``, in stream order; a partial frame waits for the next call."""
        out: list[Frame | ParseError] = []
        view = memoryview(data)
        while view:
            # Take the input in slices so the buffer never exceeds max_buffer, however much arrives at once;
            # parsing leaves < MAX_FRAME_LEN bytes behind, so each slice has room and no byte is ever dropped unread.
            room = self.max_buffer - len(self._buf)
            self._buf += view[:room]
            view = view[room:]
            self._parse(out)
        return out

    def expire(self) -> list[Frame | ParseError]:
        """The line went quiet (a read returned nothing) with a frame still incomplete. If a complete frame with a
        good CRC sits at a later sync, the incomplete candidate was noise whose length byte claims bytes that will
        never come (the firmware waits for the host): skip to that frame. Never earlier: while bytes keep coming,
        the candidate may be a real frame with another frame's bytes inside its payload."""
        out: list[Frame | ParseError] = []
        while (later := _later_valid_frame(self._buf)) > 0:
            self.discarded += later
            del self._buf[:later]
            self._parse(out)
        return out

    def _parse(self, out: list[Frame | ParseError]) -> None:
        buf = self._buf
        while True:
            start = buf.find(SYNC)
            if start < 0:
                keep = 1 if buf.endswith(SYNC[:1]) else 0  # a lone A5 may be the first half of the next sync
                self.discarded += len(buf) - keep
                del buf[: len(buf) - keep]
                return
            if start:
                self.discarded += start
                del buf[:start]
            if len(buf) < HEADER_LEN:
                return
            length = buf[5]
            if length > MAX_PAYLOAD:  # cannot start a frame: this sync was noise
                self.discarded += 1
                del buf[:1]
                continue
            end = HEADER_LEN + length + CRC_LEN
            if len(buf) < end:
                return  # the rest may yet come; expire() decides once the line is quiet
            version, type_, seq = buf[2], buf[3], buf[4]
            if crc16_ccitt_false(buf[2 : end - CRC_LEN]) != buf[end - 2] | (buf[end - 1] << 8):
                out.append(ParseError("bad_crc", seq, type_, version))
                # Drop only the sync byte, not the claimed frame: the length may be the corrupted byte, and a real
                # frame may start inside the span it claimed.
                self.discarded += 1
                del buf[:1]
                continue
            if version != VERSION:
                # A frame of another protocol version, or noise whose CRC matched by chance (1 in 65536): report
                # it, but drop only the sync byte, so a real frame inside its span is still found.
                out.append(ParseError("bad_version", seq, type_, version))
                self.discarded += 1
                del buf[:1]
                continue
            out.append(Frame(version, type_, seq, bytes(buf[HEADER_LEN : end - CRC_LEN])))
            del buf[:end]


def _later_valid_frame(buf: bytearray) -> int:
    """Offset of the first sync after offset 0 that starts a complete frame with a good CRC, or -1."""
    start = buf.find(SYNC, 1)
    while start >= 0:
        if len(buf) - start >= HEADER_LEN and buf[start + 5] <= MAX_PAYLOAD:
            end = start + HEADER_LEN + buf[start + 5] + CRC_LEN
            if end <= len(buf) and crc16_ccitt_false(buf[start + 2 : end - CRC_LEN]) == buf[end - 2] | (buf[end - 1] << 8):
                return start
        start = buf.find(SYNC, start + 1)
    return -1
