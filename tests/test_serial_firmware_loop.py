"""The real SerialHand driving the real firmware in simavr: command -> ACK -> servo pulses, and the watchdog."""

from __future__ import annotations

import os
import select
import subprocess
import time

import numpy as np
import pytest
from test_firmware_sim import ELF, HOST, firmware_build, pulse_us  # noqa: F401  (firmware_build: a fixture)

from theta_sim.actuation.registry import create_hand
from theta_sim.gestures import find_gesture, load_gestures


def _pty_line(process: subprocess.Popen, timeout: float = 20.0) -> str:
    deadline, out = time.monotonic() + timeout, b""
    while time.monotonic() < deadline:
        if select.select([process.stdout], [], [], 0.1)[0]:
            out += os.read(process.stdout.fileno(), 4096)
            for line in out.splitlines():
                if line.startswith(b"PTY "):
                    return line.split()[1].decode()
    raise AssertionError(f"no PTY line from theta_sim_host: {out!r}")


def _last_pulses(path) -> np.ndarray:
    """The last complete report line (the host may be writing the next one)."""
    lines = [line.split() for line in path.read_text().splitlines() if line.startswith("PULSES")]
    complete = [line for line in lines if len(line) >= 16 and "T" in line]
    return np.array([float(v) for v in complete[-1][1:16]])


@pytest.fixture
def simulated_mega(firmware_build, tmp_path):  # noqa: F811
    pulses = tmp_path / "pulses.log"
    process = subprocess.Popen([str(HOST), "-w", str(ELF), str(pulses)], stdin=subprocess.PIPE,
                               stdout=subprocess.PIPE, stderr=subprocess.DEVNULL)
    try:
        port = _pty_line(process)
        process.stdin.write(b"go\n")  # start the firmware; its BOOT may pass before SerialHand opens the port
        process.stdin.flush()
        yield port, pulses
    finally:
        process.terminate()
        process.wait(timeout=10)


def test_serial_hand_drives_the_simulated_firmware(simulated_mega):
    port, pulses = simulated_mega
    fist = find_gesture(load_gestures(), "Closed Fist").angles
    with create_hand("serial", device_id="sim", port=port, ack_timeout_s=2.0) as hand:
        sent = hand.send(fist)
        assert hand.stats.statuses[-1] == "OK"
        np.testing.assert_allclose(hand.read(), sent.joints, atol=0.3)  # what the firmware acknowledged
        for _ in range(6):  # keep the watchdog fed while a few 100 ms pulse reports accumulate
            time.sleep(0.1)
            hand.heartbeat()
        expected = np.array([pulse_us(round(v * 10)) for v in sent.servos])
        np.testing.assert_allclose(_last_pulses(pulses), expected, atol=10.0)  # on the pins, in microseconds
        deadline = time.monotonic() + 10.0  # silence: the firmware's watchdog releases every cable (500 ms of
        while hand.stats.watchdog_events == 0 and time.monotonic() < deadline:  # simulated time, however fast)
            hand._receive()
            time.sleep(0.02)
        assert hand.stats.watchdog_events == 1
        hand.heartbeat()
        assert np.all(hand.read() > 170)  # the safe pose is the open hand


def test_the_full_loop_drives_the_simulated_firmware(simulated_mega, tmp_path):
    """Issue 9: the simulated rig -> the shipped policy -> SerialHand -> the firmware in simavr. What the firmware
    applies (its ACKs, then its pulses) is what the loop sent."""
    from theta_sim.loop.sequence import SequenceRecorder, gesture_sequence, read_sequence
    from theta_sim.loop.sources import SimSource
    from theta_sim.loop.teleop import run_teleop
    from theta_sim.perception.policy import Policy

    port, pulses = simulated_mega
    gestures = load_gestures()
    tour = gesture_sequence([find_gesture(gestures, "Open Palm"), find_gesture(gestures, "Closed Fist")],
                            hold_s=0.4, move_s=0.2)
    policy = Policy()
    with SimSource(tour, fps=10) as source, \
            create_hand("serial", device_id="sim", port=port, ack_timeout_s=2.0) as hand:
        summary = run_teleop(source, lambda views: policy.predict(views).angles, hand,
                             record=SequenceRecorder(tmp_path / "sent.csv"))
        assert summary.frames == source.frames and hand.stats.lost == 0
        last = read_sequence(tmp_path / "sent.csv").angles[-1]
        servos = hand.servo_map.servo_angles(last)
        np.testing.assert_allclose(hand.read(), hand.servo_map.joint_angles(servos), atol=0.3)  # acknowledged
        for _ in range(4):
            time.sleep(0.1)
            hand.heartbeat()
        expected = np.array([pulse_us(round(v * 10)) for v in servos])
        np.testing.assert_allclose(_last_pulses(pulses), expected, atol=10.0)  # on the pins
    assert summary.mae_deg < 10.0  # the predictions were about the pose performed
