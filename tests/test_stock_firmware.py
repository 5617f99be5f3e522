"""The dexhand-v1 path against a model of the stock DexHand sketch (tests/stock_sketch_model.py).

First the model is held to what was measured on the sketch itself (docs/stock-firmware.md: test vectors and frame
losses found in simavr); then the encoder and the SerialHand are held to the model: every byte means what the
sketch reads, nothing saturates, the link beats the idle timer, no frame goes to the bootloader, and the pacing
never overruns the sketch.
"""

from __future__ import annotations

import json
import math
import random
import time

import numpy as np
import pytest
import serial
from stock_sketch_model import CLAMPS, IDLE_DEMO_S, StockSketchModel, StockSketchOnPty, mix

from theta_sim.actuation import dexhand_v1
from theta_sim.actuation.protocols import ProtocolError
from theta_sim.actuation.registry import create_hand
from theta_sim.cli import main
from theta_sim.errors import CalibrationError
from theta_sim.gestures import load_gestures
from theta_sim.joints import joint_index

MAPPING = dexhand_v1.load_stock_mapping()


def _frame(data: list[int]) -> bytes:
    return bytes([0xFE, 0xFE, *data, (0xFF - (sum(data) & 0xFF)) & 0xFF, 0xFD, 0xFD])


def _accepted(stream: bytes) -> list[tuple[int, ...]]:
    """Feed a byte stream slowly enough that timing plays no part; the raw data of every accepted frame."""
    model = StockSketchModel()
    for i in range(0, len(stream), 28):
        model.receive(stream[i:i + 28], 2.0 + i / 28 * 0.05)
    model.run_until(2.0 + len(stream) / 28 * 0.05 + 0.1)
    return [a.raw for a in model.applied]


# --- the model against the sketch's measured behaviour ------------------------------------------------------------

VECTOR_1 = [160, 93, 160, 160, 100, 160, 160, 90, 160, 160, 90, 160, 160, 45, 160, 120, 90, 45, 90, 0, 0, 0, 0]


@pytest.mark.parametrize("data, servos, wrist", [
    # docs/stock-firmware.md section 3, "Test vectors": servo writes FON ... TRN and wrist positions, from simavr.
    (VECTOR_1, [98, 82, 102, 81, 81, 102, 80, 100, 78, 90, 90, 78, 88, 91, 90, 120], (412, 612, 577)),
    ([0] * 23, [82, 146, 150, 150, 81, 150, 60, 40, 30, 110, 30, 30, 98, 33, 150, 100], (412, 300, 400)),
    ([255] * 23, [126, 30, 30, 30, 30, 30, 100, 160, 150, 70, 150, 150, 78, 150, 30, 150], (412, 924, 800)),
])
def test_the_model_reproduces_the_sketchs_measured_servo_writes(data, servos, wrist):
    model = StockSketchModel()
    model.receive(_frame(data), 2.0)
    model.run_until(2.1)
    (applied,) = model.applied
    assert list(applied.servos.values()) == servos and applied.wrist == wrist


def test_the_model_loses_frames_where_the_sketch_does():
    # docs/stock-firmware.md section 1.3: extra byte 1 frame, junk between frames 1, dropped byte 2, bad checksum 3.
    frames = [_frame([150 + i] + VECTOR_1[1:]) for i in range(8)]
    whole = [f[2:25] for f in frames]
    assert _accepted(b"".join(frames)) == [tuple(d) for d in whole]
    extra = frames[0][:10] + b"\x11" + frames[0][10:]
    assert len(_accepted(extra + b"".join(frames[1:]))) == 7
    assert len(_accepted(frames[0] + b"\x11\x22" + b"".join(frames[1:]))) == 7
    dropped = frames[0][:10] + frames[0][11:]
    assert len(_accepted(dropped + b"".join(frames[1:]))) == 6
    bad = bytearray(frames[0])
    bad[25] ^= 0x01
    assert len(_accepted(bytes(bad) + b"".join(frames[1:]))) == 5


def test_the_model_starts_the_idle_demo_a_second_after_the_last_byte():
    model = StockSketchModel()  # loop() starts 0.885 s after the reset
    model.receive(_frame(VECTOR_1), 1.0)
    model.run_until(1.0 + IDLE_DEMO_S)
    assert model.demo_starts == [] and model.servos["FON"] == 98
    model.run_until(1.1 + IDLE_DEMO_S)
    assert len(model.demo_starts) == 1 and model.servos["FON"] == 140  # the demo's own pose replaced the frame's
    model.run_until(10.0)
    assert len(model.demo_starts) == 1  # it runs once per quiet spell


# --- the encoder ---------------------------------------------------------------------------------------------------


def _servos(interior: list[float]) -> dict[str, int]:
    data = dexhand_v1.data_bytes(interior, MAPPING)
    return mix([min(max(v, lo), hi) for v, (lo, hi) in zip(data, CLAMPS)] + data[19:])[0]


def _with(name: str, value: float, base: float = 135.0) -> list[float]:
    angles = [base] * 15
    angles[joint_index(name)] = value
    return angles


def test_every_byte_is_one_the_sketch_applies_unchanged():
    rng = random.Random(10)
    poses = [[rng.uniform(80.0, 190.0) for _ in range(15)] for _ in range(300)]
    poses += [g.angles for g in load_gestures()]
    for pose in poses:
        data = dexhand_v1.data_bytes(pose, MAPPING)
        assert all(lo <= v <= hi for v, (lo, hi) in zip(data, CLAMPS)), data  # no clamp in the sketch changes it


@pytest.mark.parametrize("digit, knuckle, tendon", [
    ("index", ("FON", "FII"), "FTN"), ("middle", ("MON", "MIN"), "MTN"), ("ring", ("ROI", "RII"), "RTI"),
    ("pinky", ("LON", "LII"), "LTI"), ("thumb", ("TON", "TII"), "TTN")])
def test_each_joint_moves_its_own_servos_and_no_others(digit, knuckle, tendon):
    base = _servos([135.0] * 15)
    for level, moved in (("mcp", set(knuckle)), ("pip", {tendon}), ("dip", {tendon})):
        servos = _servos(_with(f"{digit}_{level}", 95.0))
        changed = {name for name in servos if servos[name] != base[name]}
        assert changed == moved, (level, changed)
    # MCP flexion turns both knuckle servos by the same amount: the yaw byte sits at the sketch's centre.
    straight, bent = _servos(_with(f"{digit}_mcp", 180.0)), _servos(_with(f"{digit}_mcp", 90.0))
    a, b = knuckle
    assert abs(abs(straight[a] - bent[a]) - abs(straight[b] - bent[b])) <= 4  # integer steps of map()


def test_the_thumb_rotation_and_the_wrist_hold_the_sketchs_neutral():
    model = StockSketchModel()
    model.receive(dexhand_v1.encode([150.0] * 15, MAPPING), 2.0)
    model.run_until(2.1)
    (applied,) = model.applied
    assert applied.servos["TRN"] == 120  # the sketch's own rest rotation
    assert applied.wrist == (412, 612, 577)  # pitch 90, yaw 45, rotation 90: the map()s' centres (L648-L650)


def test_half_closed_is_not_a_fist():
    # Interior angles sent as bytes saturated below 150: 135 everywhere looked exactly like a fist.
    fist, half, open_ = _servos([90.0] * 15), _servos([135.0] * 15), _servos([180.0] * 15)
    for name in ("FTN", "MTN", "RTI", "LTI", "TTN", "TON", "LON"):
        assert len({fist[name], half[name], open_[name]}) == 3, name
    resolution = [dexhand_v1.data_bytes(_with("index_mcp", float(a)), MAPPING)[0] for a in range(90, 181)]
    assert resolution == sorted(resolution) and len(set(resolution)) == 21  # every byte of the 150-170 band


def test_the_checksum_never_equals_the_resync_byte():
    rng = random.Random(11)
    for _ in range(3000):
        frame = dexhand_v1.encode([rng.uniform(90.0, 180.0) for _ in range(15)], MAPPING)
        assert frame[25] != 0xFE and (sum(frame[2:25]) + frame[25]) & 0xFF == 0xFF
    # A fist with the index straight (flex byte +20) and the middle MCP at 169.2 (its byte +22): the data would sum
    # to 2305 = 1 (mod 256) and the checksum be FE; the last padding byte steers it to FD.
    pose = [90.0] * 15
    pose[joint_index("index_mcp")], pose[joint_index("middle_mcp")] = 180.0, 169.2
    frame = dexhand_v1.encode(pose, MAPPING)
    assert frame[24] == 1 and frame[25] == 0xFD


@pytest.mark.parametrize("values", [[90.0] * 14, [90.0] * 16, [90.0] * 14 + [math.nan], [90.0] * 14 + ["x"]])
def test_bad_angles_are_refused(values):
    with pytest.raises(ProtocolError):
        dexhand_v1.encode(values, MAPPING)


def test_decode_refuses_what_is_not_a_frame():
    good = dexhand_v1.encode([150.0] * 15, MAPPING)
    assert dexhand_v1.decode(good) == tuple(good[2:25])
    for bad in (good[:-1], good + b"\xfd", b"\xfe\x00" + good[2:], good[:-1] + b"\x00", good[:10] + b"\x01" + good[11:]):
        with pytest.raises(ProtocolError):
            dexhand_v1.decode(bad)


def test_a_broken_mapping_file_is_one_clear_error(tmp_path):
    with pytest.raises(CalibrationError, match="has no sketch 'Hand_99'"):
        dexhand_v1.load_stock_mapping("Hand_99")
    document = json.loads(dexhand_v1.MAPPING_JSON.read_text())
    document["sketches"]["Hand_12b-e88ebd7"]["digits"]["index"]["flex_band"] = [170, 150]
    path = tmp_path / "mine.json"
    path.write_text(json.dumps(document))
    with pytest.raises(CalibrationError, match="index: flex_band needs low < high"):
        dexhand_v1.load_stock_mapping(path=path)


# --- SerialHand on the modelled sketch -----------------------------------------------------------------------------


@pytest.fixture
def sketch():
    stand_in = StockSketchOnPty()
    stand_in.start()  # the reset: the bootloader runs from now
    yield stand_in
    stand_in.stop()


def _stock_hand(port: str, **options):
    return create_hand("serial", device_id="sim", port=port, protocol="dexhand-v1", **options)


def _expected(hand, sent) -> tuple[int, ...]:
    return tuple(dexhand_v1.data_bytes(hand.servo_map.joint_angles(sent.servos), MAPPING))


def test_connect_waits_out_the_reset_so_the_first_frame_is_applied(sketch):
    with _stock_hand(sketch.port) as hand:
        sent = hand.send([150.0] * 15)
        time.sleep(0.1)
        model = sketch.settle()
        assert hand.stats.banner_seen
    assert model.bootloader_bytes == 0 and model.applied[0].raw == _expected(hand, sent)


def test_a_frame_written_at_once_is_lost_to_the_bootloader(sketch):
    # The stock sketch on a naive host: what the dexhand-v1 path used to do before it waited for the banner.
    with serial.Serial(sketch.port, 115200) as port:
        port.write(dexhand_v1.encode([150.0] * 15, MAPPING))
        time.sleep(1.2)
    model = sketch.settle()
    assert model.bootloader_bytes == 28 and model.applied == []


@pytest.mark.parametrize("keepalive_s, demo", [(0.25, False), (None, True)])
def test_the_keepalive_beats_the_idle_demo(sketch, keepalive_s, demo):
    with _stock_hand(sketch.port, stock_keepalive_s=keepalive_s) as hand:
        sent = hand.send([120.0] * 15)
        time.sleep(2.0 * IDLE_DEMO_S)
        model = sketch.settle()
        assert bool(model.demo_starts) is demo
        if not demo:
            assert model.applied[-1].raw == _expected(hand, sent) and hand.stats.resent >= 5
            assert model.servos == model.applied[-1].servos


def test_commands_faster_than_the_sketch_are_paced_and_the_newest_wins(sketch):
    rng = np.random.default_rng(12)
    with _stock_hand(sketch.port) as hand:
        start = time.monotonic()
        for _ in range(150):  # far beyond the sketch's ~55 frames/s
            sent = hand.send(rng.uniform(90.0, 180.0, 15))
            time.sleep(0.002)
        elapsed = time.monotonic() - start
        time.sleep(0.1)
        model = sketch.settle()
        stats = hand.stats
    assert model.errors == 0 and model.dropped == 0 and model.restarts == 0
    assert len(model.applied) == stats.sent + stats.resent and stats.superseded > 0
    assert stats.sent <= elapsed / 0.02 + 2
    assert model.applied[-1].raw == _expected(hand, sent)
    span = model.applied[-1].t - model.applied[0].t
    assert (len(model.applied) - 1) / span < 52  # 50 frames/s, give or take the pty's delivery jitter


def test_unpaced_frames_overrun_the_modelled_sketch(sketch):
    # What the pacing protects against: the same frames back to back lose frames in the model too.
    time.sleep(1.0)
    frames = [dexhand_v1.encode(list(np.full(15, 90.0 + i)), MAPPING) for i in range(40)]
    with serial.Serial(sketch.port, 115200) as port:
        port.write(b"".join(frames))
        time.sleep(0.8)
    model = sketch.settle()
    assert model.dropped > 0 and len(model.applied) < len(frames)


def test_pose_on_the_stock_firmware_from_the_cli(sketch, capsys):
    assert main(["pose", "--gesture", "Open Palm", "--backend", "serial", "--port", sketch.port,
                 "--protocol", "dexhand-v1", "--device-id", "sim", "--json"]) == 0
    report = json.loads(capsys.readouterr().out)
    assert report["reached"] is None  # the stock firmware never answers
    model = sketch.settle()
    assert model.applied and model.applied[0].raw[:3] == (170, 93, 175)  # index straight, yaw centred
    assert model.bootloader_bytes == 0 and model.errors == 0
