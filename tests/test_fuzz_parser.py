"""The host's theta parser under fuzzing: seeded random inputs of every kind a noisy line makes, fed whole and in
random pieces, checked against an independent reference (bitwise CRC, frames assembled by hand).

Per input the parser must raise nothing, accept no frame that was not really on the line with a good CRC, and lose
no good frame that was written whole (a frame carried inside another frame's payload is part of that frame, not a
frame of its own). An accepted frame that nobody wrote is allowed only as noise whose CRC matched by chance (1 in
65536 per false header); the test counts them and fails if they are more than chance explains.
"""

from __future__ import annotations

import random
import time

from tests.test_protocols import reference_frame

from theta_sim.actuation.protocols import Frame, FrameParser

INPUTS = 100_000
SEED = 20261214
BYTE_BY_BYTE_EVERY = 10  # every tenth input is also fed one byte per read


def _good_frame(rng: random.Random) -> bytes:
    return reference_frame(rng.choice((0x01, 0x02, 0x81, rng.randrange(256))), rng.randrange(256),
                           rng.randbytes(rng.randrange(65)))


def _noise(rng: random.Random, longest: int = 24) -> bytes:
    data = bytearray(rng.randbytes(rng.randrange(longest + 1)))
    for _ in range(rng.randrange(3)):  # sync bytes and false headers are what really trouble a parser
        data[rng.randrange(len(data) + 1):0] = rng.choice((b"\xa5", b"\xa5\x5a", b"\xa5\x5a\x01",
                                                         b"\xa5\x5a\x01\x81" + bytes([rng.randrange(256), rng.randrange(80)])))
    return bytes(data)


def _flipped(rng: random.Random, frame: bytes) -> bytes:
    """1 to 3 distinct bits flipped (the same bit twice would give the good frame back)."""
    data = bytearray(frame)
    for bit in rng.sample(range(8 * len(data)), rng.randrange(1, 4)):
        data[bit // 8] ^= 1 << (bit % 8)
    return bytes(data)


def make_input(rng: random.Random) -> tuple[bytes, list[bytes]]:
    """(bytes on the line, the good frames written whole, in order)."""
    parts, good = [], []
    for _ in range(rng.randrange(1, 5)):
        kind = rng.randrange(6)
        if kind == 0:  # random bytes alone
            parts.append(rng.randbytes(rng.randrange(80)))
            continue
        if kind == 1:  # a corrupted frame: bit flips
            parts.append(_flipped(rng, _good_frame(rng)))
            continue
        if kind == 2:  # a truncated frame (its rest lost)
            frame = _good_frame(rng)
            parts.append(frame[:rng.randrange(1, len(frame))])
            continue
        if kind == 3:  # a frame whose payload holds a whole frame
            inner = reference_frame(0x02, rng.randrange(256), b"")
            padding = rng.randrange(0, 64 - len(inner) + 1)
            frame = reference_frame(0x01, rng.randrange(256), rng.randbytes(padding) + inner)
        else:  # a good frame, alone or in noise
            frame = _good_frame(rng)
        parts.append(_noise(rng) if kind == 5 else b"")
        parts.append(frame)
        good.append(frame)
    return b"".join(parts), good


def _feed(data: bytes, pieces: list[int]) -> list:
    parser, out, start = FrameParser(), [], 0
    for end in [*pieces, len(data)]:
        out += parser.feed(data[start:end])
        start = end
    return out + parser.expire()  # the line then goes quiet


def _check(data: bytes, good: list[bytes], items: list, how: str) -> int:
    """Asserts the properties; returns the number of accepted frames nobody wrote (chance CRC matches)."""
    accepted = [reference_frame(i.type, i.seq, i.payload) if i.version == 0x01 else None
                for i in items if isinstance(i, Frame)]
    assert None not in accepted, f"{how}: a frame of another version was accepted: {data.hex()}"
    for frame in accepted:
        assert frame in data, f"{how}: accepted a frame that was not on the line: {frame.hex()} in {data.hex()}"
    remaining = iter(accepted)
    missing = [frame for frame in good if not any(frame == got for got in remaining)]  # in order
    strangers = len(accepted) - (len(good) - len(missing))
    assert not missing or strangers, f"{how}: lost {missing[0].hex()} of {data.hex()}"
    return strangers


def test_the_parser_survives_100000_fuzzed_inputs_fed_whole_and_in_pieces():
    rng = random.Random(SEED)
    began, chance_inputs, frames, byte_by_byte = time.monotonic(), 0, 0, 0
    for number in range(INPUTS):
        data, good = make_input(rng)
        frames += len(good)
        strangers = _check(data, good, _feed(data, []), "whole")
        cuts = sorted(rng.sample(range(1, len(data)), min(len(data) - 1, rng.randrange(1, 8)))) if len(data) > 1 \
            else []
        strangers += _check(data, good, _feed(data, cuts), f"in pieces at {cuts}")
        if number % BYTE_BY_BYTE_EVERY == 0:
            byte_by_byte += 1
            strangers += _check(data, good, _feed(data, list(range(1, len(data)))), "byte by byte")
        chance_inputs += strangers > 0
    print(f"{INPUTS} inputs ({frames} good frames; {byte_by_byte} also byte by byte) in "
          f"{time.monotonic() - began:.1f} s; {chance_inputs} with a chance CRC match accepted")
    # About one false header per input: chance alone (1 in 65536 each) explains a few of 100000. With this seed, 2:
    # a false header whose CRC matched by chance is a frame to any parser (the protocol cannot tell them apart).
    assert chance_inputs <= 5
