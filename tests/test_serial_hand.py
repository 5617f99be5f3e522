"""SerialHand against a firmware stand-in on a pty: theta acks, the stock frame, and the faults a link can have."""

from __future__ import annotations

import json
import random
import time

import numpy as np
import pytest
from serial_fakes import FakeFirmware

from theta_sim.actuation import protocols
from theta_sim.actuation.calibration import load_calibration
from theta_sim.actuation.registry import create_hand
from theta_sim.actuation.serial_hand import SerialHand
from theta_sim.cli import main
from theta_sim.errors import BackendError
from theta_sim.gestures import find_gesture, load_gestures

FIST = find_gesture(load_gestures(), "Closed Fist").angles


@pytest.fixture
def firmware():
    fake = FakeFirmware()
    fake.start()
    yield fake
    fake.stop()


def _hand(port: str, **options) -> SerialHand:
    return create_hand("serial", device_id="sim", port=port, **options)


def test_theta_command_is_acknowledged_and_read_back(firmware):
    with _hand(firmware.port) as hand:
        sent = hand.send(FIST)
        seq, received = firmware.commands[-1]
        np.testing.assert_allclose(received, sent.servos, atol=0.05)  # tenths of a degree on the wire
        np.testing.assert_allclose(hand.read(), sent.joints, atol=0.3)
        assert hand.stats.acked == 2 and hand.stats.statuses[-1] == "OK"  # the connect heartbeat, the command
        assert seq == 1  # frame 0 was the heartbeat


def test_firmware_clamping_is_reported_and_read_reflects_it():
    calibration = load_calibration("sim").ordered()
    low = np.array([c.min_deg for c in calibration])
    high = np.array([c.max_deg for c in calibration]) - 20.0  # the firmware is stricter than the host
    fake = FakeFirmware(limits=(low, high))
    fake.start()
    try:
        with _hand(fake.port) as hand:
            sent = hand.send([90.0] * 15)
            assert hand.stats.statuses[-1] == "CLAMPED"
            assert np.all(hand.read() > sent.joints)  # held less bent than asked
    finally:
        fake.stop()


def test_a_missing_port_is_one_clear_error(capsys):
    assert main(["pose", "--gesture", "Open Palm", "--backend", "serial", "--port", "/dev/theta-nonexistent"]) == 2
    line = capsys.readouterr().err.strip()
    assert "cannot open serial port /dev/theta-nonexistent" in line and "\n" not in line


def test_a_silent_firmware_is_reported(tmp_path):
    fake = FakeFirmware(answer=False)
    fake.start()
    try:
        with pytest.raises(BackendError, match="did not acknowledge frame 0"):
            _hand(fake.port, ack_timeout_s=0.1, connect_timeout_s=0.2).connect()
    finally:
        fake.stop()


def test_garbage_on_the_line_before_every_ack_is_skipped():
    # A false sync with a long length, then seeded noise: the ACK behind them must still get through.
    noise = bytes([0xA5, 0x13, 0xFF, 0x5A, 0xA5, 0x5A, 0x01, 0x81, 0x02, 0x40]) + random.Random(3).randbytes(5)
    fake = FakeFirmware(garbage_before_ack=noise)
    fake.start()
    try:
        with _hand(fake.port) as hand:
            for _ in range(5):
                hand.send(FIST)
            assert hand.stats.acked == 6
    finally:
        fake.stop()


def test_a_dropped_ack_raises_and_the_link_recovers():
    fake = FakeFirmware(drop_ack_of={2})
    fake.start()
    try:
        with _hand(fake.port, ack_timeout_s=0.1) as hand:
            hand.send(FIST)  # frame 1
            with pytest.raises(BackendError, match="did not acknowledge frame 2"):
                hand.send(FIST)
            hand.send(FIST)  # frame 3 goes through
            assert hand.stats.statuses[-1] == "OK"
    finally:
        fake.stop()


def test_a_command_lost_in_a_firmware_reset_is_sent_again(firmware):
    with _hand(firmware.port) as hand:
        firmware.reboot_on.add(1)  # the hand resets as frame 1 arrives: BOOT instead of an ACK
        sent = hand.send(FIST)
        assert hand.stats.firmware_restarts == 1
        np.testing.assert_allclose(hand.read(), sent.joints, atol=0.3)  # the resent frame was applied


def test_a_firmware_restart_is_noticed(firmware):
    with _hand(firmware.port) as hand:
        hand.send(FIST)
        firmware.send_ack(0, protocols.Status.BOOT)  # reset mid-stream: BOOT, sequence numbers start again
        hand.send(FIST)
        assert hand.stats.firmware_restarts == 1


def test_a_vanished_port_is_a_clear_error(firmware):
    with _hand(firmware.port, ack_timeout_s=0.1) as hand:
        hand.send(FIST)
        firmware.stop()  # unplugged: both ends of the pty close
        with pytest.raises(BackendError, match="unplugged"):
            hand.send(FIST)


def test_serial_backend_needs_a_port_and_a_known_protocol():
    with pytest.raises(BackendError, match="needs a port"):
        create_hand("serial", device_id="sim")
    with pytest.raises(BackendError, match="unknown protocol 'morse'"):
        create_hand("serial", device_id="sim", port="loop://", protocol="morse")


def test_ports_lists_each_port_or_says_there_are_none(capsys, monkeypatch):
    from theta_sim.actuation import serial_hand

    monkeypatch.setattr(serial_hand, "list_ports", lambda: [("/dev/ttyACM0", "Arduino Mega 2560")])
    assert main(["ports"]) == 0
    assert capsys.readouterr().out == "/dev/ttyACM0\tArduino Mega 2560\n"
    monkeypatch.setattr(serial_hand, "list_ports", lambda: [])
    assert main(["ports"]) == 0
    assert "no serial ports found" in capsys.readouterr().out


class _RejectingFirmware(FakeFirmware):
    """Answers every COMMAND with BAD_CRC, as a hand on a link that corrupts every frame would."""

    def _answer(self, item) -> None:
        if isinstance(item, protocols.Frame) and item.type == protocols.COMMAND:
            return self.send_ack(item.seq, protocols.Status.BAD_CRC)
        super()._answer(item)


def test_a_rejected_command_is_an_error_not_a_success():
    fake = _RejectingFirmware()
    fake.start()
    try:
        with _hand(fake.port) as hand:
            with pytest.raises(BackendError, match="rejected frame 1 twice"):
                hand.send(FIST)
    finally:
        fake.stop()


def test_repeated_acks_are_not_counted_as_lost_frames(firmware):
    with _hand(firmware.port) as hand:
        hand.send(FIST)
        firmware.send_ack(1, protocols.Status.OK)  # a duplicate of the last ACK
        hand.send(FIST)
        assert hand.stats.lost == 0


def test_slew_limit_caps_the_speed_of_every_servo(firmware):
    start = time.monotonic()
    with _hand(firmware.port, slew_deg_per_s=100.0) as hand:
        held = np.array(firmware.applied)  # what the hand reported holding when we connected
        first = hand.send([90.0] * 15)  # a fist asks for up to ~110 deg of horn at once
        elapsed = time.monotonic() - start  # at least the time since the hand's report
        step = np.abs(first.servos - np.clip(held, 10.0, None))
        assert step.max() <= 100.0 * elapsed + 1e-6  # even the first command is limited
        unslewed = hand.servo_map.servo_angles(np.full(15, 90.0))
        assert np.all(first.servos < unslewed - 1.0)
        np.testing.assert_allclose(firmware.commands[-1][1], first.servos, atol=0.05)  # what went out
        calibration = hand.calibration.ordered()
        assert all(c.min_deg <= v <= c.max_deg for c, v in zip(calibration, first.servos))


def test_commands_faster_than_the_link_keep_only_the_newest():
    from theta_sim.actuation.latest import LatestCommandSender

    firmware = FakeFirmware(ack_delay_s=0.01)  # a link that takes 10 ms per command
    firmware.start()
    commands = [[90.0 + i * 0.9] * 15 for i in range(100)]  # submitted in a few ms: far faster than the link
    with _hand(firmware.port) as hand:
        with LatestCommandSender(hand) as sender:
            for command in commands:
                sender.submit(command)
        assert sender.sent + sender.dropped == len(commands) and sender.dropped > 0
        np.testing.assert_allclose(sender.last_sent.requested, commands[-1])  # the newest always arrives
        np.testing.assert_allclose(firmware.commands[-1][1], sender.last_sent.servos, atol=0.05)
        assert len(firmware.commands) == sender.sent  # nothing else was queued behind the link
    firmware.stop()


def test_a_blocked_port_times_out_with_a_clear_error():
    import os as _os

    master, slave = _os.openpty()  # nobody ever reads the master side: the pty buffer fills, then writes block
    try:
        # dexhand-v1 needs no answer; unpaced and without waiting for a banner, the buffer fills at once.
        with _hand(_os.ttyname(slave), protocol="dexhand-v1", write_timeout_s=0.2, connect_timeout_s=0.1,
                   stock_min_interval_s=0.0) as hand:
            with pytest.raises(BackendError, match="timed out"):
                for _ in range(10_000):
                    hand.send(FIST)
    finally:
        _os.close(master)
        _os.close(slave)


def test_reconnect_rides_out_an_unplugged_link():
    from serial_fakes import TcpFirmware

    hand_side = TcpFirmware()
    hand_side.start()
    try:
        with _hand(hand_side.url, reconnect=True, ack_timeout_s=1.0) as hand:
            hand.send(FIST)
            hand_side.unplug(for_s=0.4)  # the cable is out for 0.4 s, then back
            sent = hand.send([150.0] * 15)
            assert hand.stats.reconnects >= 1 and hand_side.connections >= 2
            np.testing.assert_allclose(hand.read(), sent.joints, atol=0.3)
    finally:
        hand_side.stop()


def test_without_reconnect_an_unplugged_link_is_an_error():
    from serial_fakes import TcpFirmware

    hand_side = TcpFirmware()
    hand_side.start()
    try:
        with _hand(hand_side.url, ack_timeout_s=0.5) as hand:
            hand.send(FIST)
            hand_side.unplug(for_s=5.0)
            with pytest.raises(BackendError):
                hand.send(FIST)
    finally:
        hand_side.stop()


def test_pose_holds_a_theta_hand_with_heartbeats_while_it_settles(firmware, capsys):
    assert main(["pose", "--gesture", "Closed Fist", "--backend", "serial", "--port", firmware.port,
                 "--protocol", "theta", "--device-id", "sim", "--settle", "0.35", "--json"]) == 0
    report = json.loads(capsys.readouterr().out)
    heartbeats = [f for f in protocols.FrameParser().feed(bytes(firmware.received)) if f.type == protocols.HEARTBEAT]
    assert len(heartbeats) >= 1 + 3  # the connect check, then one per 100 ms of settling
    assert report["settled_s"] >= 0.35 and report["reached"] is not None
