"""Wire formats of the real hand: byte-exact vectors, round trips, and a parser that survives a noisy line."""

from __future__ import annotations

import math
import random
import re
import struct
from pathlib import Path

import pytest

from theta_sim.actuation import dexhand_v1
from theta_sim.actuation import protocols as p
from theta_sim.actuation.protocols import Ack, Frame, FrameParser, ParseError, ProtocolError, Status
from theta_sim.errors import ThetaSimError

# --- independent reference: the spec's CRC bit by bit, frames assembled by hand ------------------------------------


def bitwise_crc(data: bytes) -> int:
    """CRC-16/CCITT-FALSE the slow, obvious way, to check the module's table-driven one."""
    crc = 0xFFFF
    for byte in data:
        crc ^= byte << 8
        for _ in range(8):
            crc = ((crc << 1) ^ 0x1021) & 0xFFFF if crc & 0x8000 else (crc << 1) & 0xFFFF
    return crc


def reference_frame(type_: int, seq: int, payload: bytes) -> bytes:
    body = bytes([0x01, type_, seq, len(payload)]) + payload
    return b"\xa5\x5a" + body + struct.pack("<H", bitwise_crc(body))


def reference_dexhand(data: list[int]) -> bytes:
    assert len(data) == 23
    return bytes([0xFE, 0xFE, *data, 255 - (sum(data) & 0xFF), 0xFD, 0xFD])


# The vectors of docs/serial-protocol.md, written out once (from reference_frame, never from the encoder).
VECTORS = {
    "heartbeat_seq7": "A5 5A 01 02 07 00 83 05",
    "command_seq1_all90": "A5 5A 01 01 01 1E" + " 84 03" * 15 + " B1 0D",
    "command_seq255_ramp": "A5 5A 01 01 FF 1E 00 00 7B 00 F6 00 71 01 EC 01 67 02 E2 02 5D 03 D8 03 53 04 CE 04 49 05"
    " C4 05 3F 06 BA 06 48 3E",
    "ack_ok_seq1_all90": "A5 5A 01 81 01 1F 00" + " 84 03" * 15 + " B6 4B",
    "dexhand_open_palm": "FE FE AA 5D AF AF 64 AF AA 5A AF AA 5A AF AA 2D AA 78 5A 2D 5A 00 00 00 00 47 FD FD",
    "dexhand_closed_fist": "FE FE 96 5D 96 96 64 96 96 5A 96 96 5A 96 9D 2D 9C 78 5A 2D 5A 00 00 00 00 1B FD FD",
}
RAMP_DEG = [round(12.3 * i, 1) for i in range(15)]  # 0, 12.3, ..., 172.2
OPEN_PALM = [180.0] * 15
CLOSED_FIST = [120.0, 110.0, 120.0] + [90.0] * 12  # gesture_angles.csv id 1, JOINT_NAMES order
ENCODED = {
    "heartbeat_seq7": lambda: p.encode_heartbeat(7),
    "command_seq1_all90": lambda: p.encode_command(1, [90.0] * 15),
    "command_seq255_ramp": lambda: p.encode_command(255, RAMP_DEG),
    "ack_ok_seq1_all90": lambda: p.encode_ack(1, Status.OK, [90.0] * 15),
    "dexhand_open_palm": lambda: dexhand_v1.encode(OPEN_PALM, dexhand_v1.load_stock_mapping()),
    "dexhand_closed_fist": lambda: dexhand_v1.encode(CLOSED_FIST, dexhand_v1.load_stock_mapping()),
}
REFERENCE = {
    "heartbeat_seq7": reference_frame(0x02, 7, b""),
    "command_seq1_all90": reference_frame(0x01, 1, struct.pack("<15H", *[900] * 15)),
    "command_seq255_ramp": reference_frame(0x01, 255, struct.pack("<15H", *[123 * i for i in range(15)])),
    "ack_ok_seq1_all90": reference_frame(0x81, 1, b"\x00" + struct.pack("<15H", *[900] * 15)),
    # Per digit: flexion (its band's top when straight), the yaw centre, the tendon (its band's top); index, middle,
    # ring, pinky, thumb; then the thumb rotation 120, the wrist at 90 / 45 / 90, four padding bytes.
    "dexhand_open_palm": reference_dexhand([170, 93, 175, 175, 100, 175, 170, 90, 175, 170, 90, 175, 170, 45, 170,
                                            120, 90, 45, 90, 0, 0, 0, 0]),
    # Everything at 90 sits at the bands' low end, 150. Thumb MCP 120: 150 + 30/90 * 20 = 156.7 -> 157; its tendon
    # follows the mean of PIP 110 and DIP 120: 150 + 25/90 * 20 = 155.6 -> 156.
    "dexhand_closed_fist": reference_dexhand([150, 93, 150, 150, 100, 150, 150, 90, 150, 150, 90, 150, 157, 45, 156,
                                              120, 90, 45, 90, 0, 0, 0, 0]),
}
THETA_VECTORS = [bytes.fromhex(v) for k, v in VECTORS.items() if not k.startswith("dexhand")]


def frames_only(items: list) -> list[Frame]:
    return [item for item in items if isinstance(item, Frame)]


def errors_only(items: list) -> list[ParseError]:
    return [item for item in items if isinstance(item, ParseError)]


def parse_all(data: bytes, chunks: list[int] | None = None) -> list:
    """Feed ``data`` in pieces ending at the offsets in ``chunks`` and collect everything reported."""
    parser = FrameParser()
    out, start = [], 0
    for end in [*(chunks or []), len(data)]:
        out += parser.feed(data[start:end])
        start = end
    return out


# --- CRC and vectors ---------------------------------------------------------------------------------------------


def test_crc_check_value_and_agreement_with_bitwise_reference():
    assert p.crc16_ccitt_false(b"123456789") == 0x29B1
    assert bitwise_crc(b"123456789") == 0x29B1
    assert p.crc16_ccitt_false(b"") == 0xFFFF
    rng = random.Random(5)
    for n in range(0, 80, 7):
        data = rng.randbytes(n)
        assert p.crc16_ccitt_false(data) == bitwise_crc(data)
        assert p.crc16_ccitt_false(data[n // 2 :], p.crc16_ccitt_false(data[: n // 2])) == bitwise_crc(data)


@pytest.mark.parametrize("name", list(VECTORS))
def test_vector_table_matches_the_independent_reference(name):
    assert bytes.fromhex(VECTORS[name]) == REFERENCE[name]


@pytest.mark.parametrize("name", list(VECTORS))
def test_encoder_reproduces_vector(name):
    assert ENCODED[name]().hex(" ").upper() == VECTORS[name]


def test_the_spec_lists_the_same_vectors():
    doc = (Path(__file__).resolve().parents[1] / "docs" / "serial-protocol.md").read_text(encoding="utf-8")
    section = doc.split("### Test vectors", 1)[1].split("\n## ", 1)[0]
    blocks = [" ".join(block.split()) for block in re.findall(r"```\n([0-9A-F \n]+)```", section)]
    assert blocks == list(VECTORS.values())


def test_vectors_parse_back():
    heartbeat, cmd_all90, cmd_ramp, ack = (parse_all(v) for v in THETA_VECTORS)
    assert heartbeat == [Frame(1, p.HEARTBEAT, 7, b"")]
    assert p.decode_command(cmd_all90[0]) == (90.0,) * 15 and cmd_all90[0].seq == 1
    assert p.decode_command(cmd_ramp[0]) == tuple(RAMP_DEG) and cmd_ramp[0].seq == 255
    assert Ack.from_frame(ack[0]) == Ack(seq=1, status=Status.OK, applied_deg=(90.0,) * 15)
    assert dexhand_v1.decode(bytes.fromhex(VECTORS["dexhand_closed_fist"]))[12:16] == (157, 45, 156, 120)


def test_constants():
    assert p.PROTOCOLS == ("dexhand-v1", "theta")
    assert (p.COMMAND, p.HEARTBEAT, p.ACK, p.MAX_PAYLOAD, p.SYNC, p.VERSION) == (1, 2, 0x81, 64, b"\xa5\x5a", 1)
    assert [s.value for s in Status] == list(range(8))
    assert issubclass(ProtocolError, ThetaSimError)


# --- round trips -------------------------------------------------------------------------------------------------


def test_random_commands_and_acks_round_trip():
    rng = random.Random(11)
    stream, sent = b"", []
    for _ in range(300):
        seq = rng.randrange(256)
        values = [rng.uniform(0.0, 180.0) for _ in range(15)]
        tenths = tuple(math.floor(v * 10 + 0.5) / 10 for v in values)
        if rng.random() < 0.5:
            stream += p.encode_command(seq, values)
            sent.append(("cmd", seq, tenths))
        else:
            status = rng.choice(list(Status))
            stream += p.encode_ack(seq, status, values)
            sent.append(("ack", seq, status, tenths))
    frames = parse_all(stream)
    assert len(frames) == len(sent)
    for frame, expected in zip(frames, sent, strict=True):
        if expected[0] == "cmd":
            assert (frame.type, frame.seq, p.decode_command(frame)) == (p.COMMAND, *expected[1:])
        else:
            assert Ack.from_frame(frame) == Ack(*expected[1:])


def test_degrees_round_half_up_to_tenths():
    def sent(deg: float) -> int:
        return struct.unpack_from("<H", p.encode_command(0, [deg] * 15), 6)[0]

    assert [sent(d) for d in (0.0, 0.04, 0.05, 0.25, 90.04, 179.96, 180.0)] == [0, 0, 1, 3, 900, 1800, 1800]


# --- parser robustness -------------------------------------------------------------------------------------------


def test_split_at_every_byte_boundary():
    stream = b"".join(THETA_VECTORS)
    expected = parse_all(stream)
    assert len(expected) == 4
    for k in range(len(stream) + 1):
        assert parse_all(stream, [k]) == expected
    pair = THETA_VECTORS[0] + THETA_VECTORS[3]
    for i in range(len(pair) + 1):
        for j in range(i, len(pair) + 1):
            assert parse_all(pair, [i, j]) == parse_all(pair)
    assert parse_all(stream, list(range(len(stream)))) == expected  # one byte at a time


def test_garbage_before_between_and_after_frames_is_skipped():
    junk = [b"hello", b"\xa5", b"\x5a\x5a\xa5\xa5", b"\x00" * 50, b"\xa5\x00\x5a"]
    stream = junk[0] + b"".join(v + j for v, j in zip(THETA_VECTORS, junk[1:], strict=True))
    parser = FrameParser()
    items = parser.feed(stream)
    assert items == parse_all(b"".join(THETA_VECTORS))
    assert parser.buffered == 0
    assert parser.discarded == sum(map(len, junk))


@pytest.mark.parametrize("vector", range(len(THETA_VECTORS)))
def test_a_corrupted_byte_is_never_accepted_and_the_next_frame_survives(vector):
    frame = THETA_VECTORS[vector]
    follower = p.encode_heartbeat(42)
    for pos in range(len(frame)):
        for mask in (0x01, 0x10, 0x80, 0xFF):
            bad = bytearray(frame)
            bad[pos] ^= mask
            items = parse_all(bytes(bad) + follower + b"\x00" * p.MAX_FRAME_LEN)
            assert frames_only(items) == [Frame(1, p.HEARTBEAT, 42, b"")], (pos, mask)
            errors = errors_only(items)
            assert all(e.kind == "bad_crc" for e in errors), (pos, mask)
            # A broken sync hides the frame; a length over 64 is resynced silently; anything else fails the CRC.
            silent = pos < 2 or (pos == 5 and bad[5] > p.MAX_PAYLOAD)
            assert (errors == []) == silent, (pos, mask, errors)


def test_noise_bursts_interleaved_with_frames_lose_no_frame():
    rng = random.Random(2024)
    fake_headers = [b"\xa5\x5a", b"\xa5\x5a\x01\x01\x00\x40", b"\xa5\x5a\x01\x01\x00\xff", b"\xa5", b"\xa5\x5a\x01"]
    stream, sent = b"", []
    for i in range(400):
        noise = rng.randbytes(rng.randrange(0, 120))
        if rng.random() < 0.5:  # plant sync-like bytes so resync paths, not just skipping, are exercised
            cut = rng.randrange(len(noise) + 1)
            noise = noise[:cut] + rng.choice(fake_headers) + noise[cut:]
        values = [rng.uniform(0.0, 180.0) for _ in range(15)]
        frame = rng.choice([p.encode_heartbeat(i % 256), p.encode_command(i % 256, values)])
        stream += noise + frame
        sent.append(frame)
    stream += b"\x00" * p.MAX_FRAME_LEN  # flush a fake header that may still be waiting at the end
    cuts = sorted(rng.sample(range(len(stream)), 2000))
    recovered = frames_only(parse_all(stream, cuts))
    assert recovered == [parse_all(f)[0] for f in sent]


def test_length_over_64_drops_the_sync_and_rescans():
    for length in (65, 0x80, 0xFF):
        items = parse_all(bytes([0xA5, 0x5A, 0x01, 0x01, 0x00, length]) + THETA_VECTORS[1])
        assert items == parse_all(THETA_VECTORS[1])
    # A sync inside a false candidate's span: the candidate fails its CRC, the real frame behind it is found.
    items = parse_all(b"\xa5\x5a" + THETA_VECTORS[0])
    assert errors_only(items) and frames_only(items) == parse_all(THETA_VECTORS[0])


def test_unknown_version_is_reported_and_the_stream_continues():
    stream = p.encode_frame(p.COMMAND, 3, b"\x00" * 30, version=2) + THETA_VECTORS[0]
    items = parse_all(stream)
    assert items == [ParseError("bad_version", 3, type=p.COMMAND, version=2), Frame(1, p.HEARTBEAT, 7, b"")]


def test_bad_crc_reports_the_received_sequence_number():
    bad = bytearray(THETA_VECTORS[1])
    bad[-1] ^= 0x01
    assert parse_all(bytes(bad)) == [ParseError("bad_crc", 1, type=p.COMMAND, version=1)]


def test_buffer_stays_capped_and_big_reads_lose_nothing():
    class Watched(FrameParser):
        peak = 0

        def _parse(self, out):
            Watched.peak = max(Watched.peak, len(self._buf))
            super()._parse(out)

    rng = random.Random(3)
    frames = [p.encode_command(i, [float(i)] * 15) for i in range(100)]
    stream = b"".join(rng.randbytes(10_000) + f for f in frames)  # ~1 MB in one read
    parser = Watched(max_buffer=128)
    got = frames_only(parser.feed(stream))
    assert [f.seq for f in got] == list(range(100))
    assert Watched.peak <= 128
    assert parser.buffered < p.MAX_FRAME_LEN
    # A header that claims 64 bytes is held, not more, while its bytes are missing.
    assert parser.feed(b"\xa5\x5a\x01\x01\x00\x40" + b"\x00" * 30) == [] and parser.buffered == 36
    for _ in range(1000):
        parser.feed(rng.randbytes(50))
        assert parser.buffered < p.MAX_FRAME_LEN
    with pytest.raises(ProtocolError):
        FrameParser(max_buffer=p.MAX_FRAME_LEN - 1)


# --- encode and decode errors ------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "values",
    [[90.0] * 14, [90.0] * 16, [90.0] * 14 + [math.nan], [90.0] * 14 + [math.inf], [90.0] * 14 + [-0.1],
     [90.0] * 14 + [180.01], [90.0] * 14 + ["x"], None],
)
def test_command_rejects_bad_values(values):
    with pytest.raises(ProtocolError):
        p.encode_command(0, values)
    with pytest.raises(ProtocolError):
        p.encode_ack(0, Status.OK, values)


@pytest.mark.parametrize("seq", [-1, 256, 1.5, True, None])
def test_bad_sequence_numbers_are_rejected(seq):
    with pytest.raises(ProtocolError):
        p.encode_heartbeat(seq)


def test_other_encode_and_ack_errors():
    with pytest.raises(ProtocolError):
        p.encode_ack(0, 8, [90.0] * 15)
    with pytest.raises(ProtocolError):
        p.encode_frame(p.COMMAND, 0, b"\x00" * 65)
    assert len(p.encode_frame(p.COMMAND, 0, b"\x00" * 64)) == p.MAX_FRAME_LEN
    for frame in (Frame(1, p.COMMAND, 0, b"\x00" * 31), Frame(1, p.ACK, 0, b"\x00" * 30),
                  Frame(2, p.ACK, 0, b"\x00" * 31), Frame(1, p.ACK, 0, b"\x08" + b"\x00" * 30)):
        with pytest.raises(ProtocolError):
            Ack.from_frame(frame)
    with pytest.raises(ProtocolError):
        p.decode_command(Frame(1, p.HEARTBEAT, 0, b""))


def test_noise_posing_as_a_long_header_does_not_hold_back_the_frame_behind_it():
    # A5 5A + a length of 64: alone it would make the parser wait for 72 bytes the firmware never sends.
    noise = bytes([0xA5, 0x5A, 0x01, 0x81, 0x09, 0x40, 0x12])
    ack = p.encode_ack(3, Status.OK, [90.0] * 15)
    parser = FrameParser()
    assert parser.feed(noise + ack) == []  # bytes may still come to fill the claimed 64
    items = parser.expire()  # the line went quiet: the candidate was noise
    assert [type(i).__name__ for i in items] == ["Frame"] and items[0].seq == 3 and parser.buffered == 0


def _byte_by_byte(data: bytes) -> list:
    """Fed one byte per read, the line going quiet (expire) between reads, as a slow port delivers it."""
    parser, out = FrameParser(), []
    for byte in data:
        out += parser.feed(bytes([byte]))
    return out + parser.expire()


# Issue 11's finding: a candidate whose CRC matches by chance, with a wrong version, held a real frame in its span.
CHANCE_MATCH = bytes.fromhex(
    "a55a1e1f5940010240a581810400ef5aa6401e81011ea5bc5a0d7e0002131f00a04c2c081b81ac81a51fd4ec1e485a21a55a010f5f0c33"
    "d535343513e5da80b0d6ba326de81f0225")


def test_a_chance_crc_match_of_another_version_does_not_swallow_the_frame_inside_it():
    whole, single = FrameParser().feed(CHANCE_MATCH), _byte_by_byte(CHANCE_MATCH)
    assert frames_only(whole) == frames_only(single) and len(frames_only(whole)) == 1
    assert ParseError("bad_version", 0x59, type=0x1F, version=0x1E) in whole


def test_a_frame_whose_payload_holds_a_whole_frame_is_taken_whole_in_any_feed():
    inner = p.encode_frame(p.HEARTBEAT, 9, b"")
    outer = p.encode_frame(p.COMMAND, 4, inner + bytes(30 - len(inner)))
    for items in (parse_all(outer), parse_all(outer, list(range(1, len(outer)))), _byte_by_byte(outer)):
        assert items == [Frame(1, p.COMMAND, 4, inner + bytes(30 - len(inner)))]
