"""The firmware under fuzzing, in simavr: a seeded stream of noise, bit-flipped, truncated and nested frames, each
followed on the line by a good frame with no gap, and commands with targets anywhere in 0..65535.

Asserted over the whole stream: every good frame is answered with its own ACK (OK, or CLAMPED with the clamped
targets), no noise is ever answered as a good frame, the firmware never restarts (no second BOOT) and never hangs,
and not one servo pulse leaves its servo's limits (the simulator host times every pulse).

The stream is sent stop-and-wait, as SerialHand sends: the next write only after the good frame's ACK.
"""

from __future__ import annotations

import random
import re
import struct
import time

import pytest

from tests.test_firmware_sim import (
    BOOT, CLAMPED, COMMAND, HEARTBEAT, HI, LO, OK, WALL_TIMEOUT_S, SimulatedHand, command_payload, firmware_build,
    frame,
)  # firmware_build: the fixture that builds the firmware and the host

SEED = 20261217
CASES = 2000
LEAD_US = 40.0  # servo_pulses.cpp: the compare match comes this long before each edge
READ_TIMEOUT_S = 0.002  # pyserial's read returns after this when fewer bytes came: an ACK is answered promptly


def _flipped(rng: random.Random, data: bytes) -> bytes:
    """1 to 3 distinct bits flipped (the same bit twice would give the frame back)."""
    out = bytearray(data)
    for bit in rng.sample(range(8 * len(out)), rng.randrange(1, 4)):
        out[bit // 8] ^= 1 << (bit % 8)
    return bytes(out)


def _noise(rng: random.Random) -> bytes:
    """Random bytes with sync bytes and false headers in them (a length byte up to 64 claims bytes that are not
    its own; over 64 it cannot start a frame)."""
    data = bytearray(rng.randbytes(rng.randrange(40)))
    for _ in range(rng.randrange(1, 3)):
        data[rng.randrange(len(data) + 1):0] = rng.choice((
            b"\xa5", b"\xa5\x5a", b"\xa5\x5a\x01",
            b"\xa5\x5a\x01" + bytes([rng.choice((0x01, 0x02, 0x81)), rng.randrange(256), rng.randrange(80)])))
    return bytes(data)


def _targets(rng: random.Random) -> list[int]:
    kind = rng.randrange(3)
    if kind == 0:  # inside the limits
        return [rng.randint(lo, hi) for lo, hi in zip(LO, HI)]
    if kind == 1:  # anywhere a uint16 reaches
        return [rng.randrange(65536) for _ in LO]
    return [rng.choice((0, lo - 1, lo, hi, hi + 1, 1800, 65535)) for lo, hi in zip(LO, HI)]


def _before(rng: random.Random) -> tuple[str, bytes]:
    """What the line carries right before a good frame, and its name."""
    some_frame = (frame(COMMAND, rng.randrange(256), command_payload(_targets(rng))) if rng.random() < 0.5
                  else frame(HEARTBEAT, rng.randrange(256)))
    kind = rng.randrange(4)
    if kind == 0:
        return "noise", _noise(rng)
    if kind == 1:
        return "bit flips", _flipped(rng, some_frame)
    if kind == 2:
        return "truncated", some_frame[:rng.randrange(1, len(some_frame))]
    return "nothing", b""


def _good_frame(rng: random.Random, seq: int) -> tuple[bytes, list[int] | None]:
    """A good frame and the targets it commands (None: a heartbeat). One command in five carries a whole
    heartbeat frame in its targets' bytes: part of the command, never a frame of its own."""
    kind = rng.randrange(10)
    if kind < 3:
        return frame(HEARTBEAT, seq), None
    if kind < 5:
        inner = frame(HEARTBEAT, (seq + 128) & 0xFF)
        at = rng.randrange(0, 30 - len(inner) + 1)
        payload = bytearray(rng.randbytes(30))
        payload[at:at + len(inner)] = inner
        return frame(COMMAND, seq, bytes(payload)), list(struct.unpack("<15H", payload))
    targets = _targets(rng)
    return frame(COMMAND, seq, command_payload(targets)), targets


def _expected(targets: list[int]) -> tuple[int, list[int]]:
    clamped = [min(max(t, lo), hi) for t, lo, hi in zip(targets, LO, HI)]
    return (OK if clamped == targets else CLAMPED), clamped


def _answer(hand: SimulatedHand, seq: int, data: bytes):
    """The ACK of the good frame with this sequence number: noise earns ACKs too, possibly with the same number,
    but never OK or CLAMPED."""
    return hand.await_ack(data, seq, (OK, CLAMPED))


@pytest.fixture()
def fuzzed_hand(firmware_build, tmp_path):
    hand = SimulatedHand(tmp_path)
    hand.port.timeout = READ_TIMEOUT_S
    try:
        boot = hand.read_ack(timeout=WALL_TIMEOUT_S)
        assert boot is not None and boot.status == BOOT, f"no BOOT ACK; host log: {hand.host_log()}"
        yield hand
    finally:
        hand.close()


def test_the_firmware_survives_a_fuzzed_stream(fuzzed_hand):
    hand, rng = fuzzed_hand, random.Random(SEED)
    began, kinds, line_bytes = time.monotonic(), {}, 0
    for case in range(CASES):
        kind, before = _before(rng)
        seq = hand.next_seq()
        good, targets = _good_frame(rng, seq)
        data = before + good
        ack = _answer(hand, seq, data)
        assert ack is not None, (f"case {case} ({kind}): no ACK for the good frame {good.hex()} after "
                                 f"{before.hex()}; host log: {hand.host_log()}")
        if targets is not None:
            assert (ack.status, ack.targets) == _expected(targets), f"case {case} ({kind}): {data.hex()}"
        kinds[kind] = kinds.get(kind, 0) + 1
        line_bytes += len(data)
    assert not [ack for ack in hand.unsolicited if ack.status == BOOT], "the firmware restarted"
    assert not [ack for ack in hand.stray if ack.status in (OK, CLAMPED)], "noise was answered as a good frame"
    elapsed = time.monotonic() - began
    time.sleep(0.25)  # the last pulses logged
    hand.close()
    summary = re.search(r"(\d+) pulses timed, (\d+) outside their servo's limits \(worst by ([\d.]+) us\)",
                        hand.host_log())
    assert summary, hand.host_log()
    timed, outside, worst = int(summary[1]), int(summary[2]), float(summary[3])
    latency = re.search(r"servo interrupt latency at most ([\d.]+) us", hand.host_log())
    assert latency, hand.host_log()
    print(f"{CASES} good frames after {kinds}; {line_bytes} bytes on the line, {len(hand.stray)} ACKs for noise; "
          f"{timed} pulses, {outside} outside the limits (worst by {worst} us); servo interrupt latency at most "
          f"{latency[1]} us; {elapsed:.1f} s")
    assert timed > 1000 and outside == 0, f"{outside} pulses outside the limits, worst by {worst} us"
    assert float(latency[1]) < LEAD_US, "the servo interrupt waited longer than its lead: edges came late"


def test_a_long_burst_does_not_deafen_the_simulator(fuzzed_hand):
    """Issue 11, finding 3: with Debian's uart_pty, 1,100 bytes of 00 and then a valid frame were never answered."""
    hand = fuzzed_hand
    seq = hand.next_seq()
    ack = _answer(hand, seq, bytes(1100) + frame(HEARTBEAT, seq))
    assert ack is not None and ack.status == OK, hand.host_log()
    seq = hand.next_seq()
    ack = _answer(hand, seq, frame(HEARTBEAT, seq))
    assert ack is not None and ack.status == OK, "deaf after the burst"


def test_a_good_frame_inside_an_incomplete_false_frame_is_found_when_the_line_goes_quiet(fuzzed_hand):
    """A false header whose length byte (64) claims more bytes than follow: the heartbeat after it sits inside a
    frame that never completes. When the line has been quiet for the firmware's gap, it scans those bytes again."""
    hand = fuzzed_hand
    seq = hand.next_seq()
    ack = _answer(hand, seq, bytes.fromhex("a55a01810940") + frame(HEARTBEAT, seq))
    assert ack is not None and ack.status == OK
