"""Firmware in the loop: firmware/theta_hand runs in simavr and is spoken to over a pty in the `theta` protocol.

``make -C firmware`` builds the sketch for the Arduino Mega 2560 and the simavr host (firmware/sim/theta_sim_host.c).
The host bridges the simulated UART to a pty and appends each servo's measured pulse width to a file every 100 ms of
simulated time, so these tests check both what the firmware says (ACKs) and what it does (servo pulses).

The frame encoder here is deliberately self-contained (struct + a bitwise CRC): it checks the firmware against
docs/serial-protocol.md, not against the package's own encoder.
"""

from __future__ import annotations

import json
import os
import select
import shutil
import struct
import subprocess
import time
from dataclasses import dataclass
from pathlib import Path

import pytest
import serial

from theta_sim.twin.dimensions import SERVO_NAMES

REPO = Path(__file__).resolve().parent.parent
FIRMWARE = REPO / "firmware"
ELF = FIRMWARE / "build" / "theta_hand.elf"
HOST = FIRMWARE / "build" / "theta_sim_host"
CALIBRATION = REPO / "theta_sim" / "data" / "calibration.json"

# docs/serial-protocol.md
SYNC = b"\xa5\x5a"
VERSION = 1
COMMAND, HEARTBEAT, ACK = 0x01, 0x02, 0x81
OK, CLAMPED, BAD_CRC, BAD_LENGTH, BAD_VERSION, BAD_TYPE, WATCHDOG, BOOT = range(8)
UNSOLICITED = (WATCHDOG, BOOT)
WATCHDOG_S = 0.5  # the firmware's default WATCHDOG_MS

PULSE_TOLERANCE_US = 10.0
EDGE_ERROR_US = 1.0  # the worst error servo_pulses.cpp allows itself (its guard is 2 us)
WALL_TIMEOUT_S = 10.0  # generous: the simulation may run slower than real time on a loaded CI machine


def crc16_ccitt_false(data: bytes) -> int:
    crc = 0xFFFF
    for byte in data:
        crc ^= byte << 8
        for _ in range(8):
            crc = ((crc << 1) ^ 0x1021) if crc & 0x8000 else crc << 1
            crc &= 0xFFFF
    return crc


def frame(frame_type: int, seq: int, payload: bytes = b"", version: int = VERSION) -> bytes:
    body = struct.pack("<BBBB", version, frame_type, seq, len(payload)) + payload
    return SYNC + body + struct.pack("<H", crc16_ccitt_false(body))


def command_payload(targets: list[int]) -> bytes:
    return struct.pack("<15H", *targets)


def pulse_us(target_tenths: int) -> float:
    """Horn angle 0..180 deg -> 700..2300 us (REFERENCE section 2)."""
    return 700.0 + target_tenths / 1800.0 * 1600.0


def generated_pulse_us(servo: int, target_tenths: int) -> float:
    """The pulse servo_pulses.cpp means to make: the nearest tick of 0.5 us, held 2 us inside the servo's limits
    (its guard against the edges' error)."""
    ticks = 1400 + (3200 * min(target_tenths, 1800) + 900) // 1800
    lowest = 1400 + -(-3200 * LO[servo] // 1800) + 4
    highest = 1400 + 3200 * HI[servo] // 1800 - 4
    return min(max(ticks, lowest), highest) / 2


def sim_limits() -> tuple[list[int], list[int], list[int]]:
    """(min, max, safe) per servo in tenths of a degree, from the calibration the firmware's table copies."""
    servos = json.loads(CALIBRATION.read_text())["devices"]["sim"]["servos"]
    lo = [round(servos[name]["min_deg"] * 10) for name in SERVO_NAMES]
    hi = [round(servos[name]["max_deg"] * 10) for name in SERVO_NAMES]
    safe = [h if servos[name]["inverted"] else l for name, l, h in zip(SERVO_NAMES, lo, hi)]
    return lo, hi, safe


LO, HI, SAFE = sim_limits()
# The angle the firmware holds the thumb's rotation servo at (not one of the 15), from the same calibration entry.
HOLD_TENTHS = round(json.loads(CALIBRATION.read_text())["devices"]["sim"]["thumb_rotation_hold_deg"] * 10)
# Inside every servo's limits, all different, so a servo swapped with another shows up.
TARGETS = [450, 300, 600, 200, 900, 1200, 500, 700, 1000, 150, 350, 1300, 1050, 800, 250]


@dataclass(frozen=True)
class Ack:
    seq: int
    status: int
    targets: list[int]


@dataclass(frozen=True)
class Pulses:
    widths_us: list[float]
    sim_ms: int


class SimulatedHand:
    """The host process, its pty opened with pyserial, and the pulse file it writes."""

    boot: Ack  # the first ACK: BOOT, or a heartbeat's OK if BOOT was lost

    def __init__(self, workdir: Path) -> None:
        self.pulses_path = workdir / "pulses.log"
        self.log_path = workdir / "host.log"
        self._log = self.log_path.open("wb")
        self.proc = subprocess.Popen(
            [str(HOST), "-w", str(ELF), str(self.pulses_path)],
            stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=self._log,
        )
        try:
            self.port = serial.Serial(self._read_pty_path(), 115200, timeout=0.05)
        except Exception:
            self.proc.kill()
            self.proc.wait()
            self._log.close()
            raise
        self._rx = bytearray()
        self.unsolicited: list[Ack] = []  # BOOT / WATCHDOG ACKs met while waiting for another
        self.stray: list[Ack] = []  # ACKs for sequence numbers nobody was waiting for
        self._seq = 0
        # The host waits for this line before it starts the firmware: the pty is open, so BOOT cannot be lost.
        self.proc.stdin.write(b"go\n")
        self.proc.stdin.flush()
        self.started_wall = time.monotonic()

    def _read_pty_path(self) -> str:
        """The pty from the host's "PTY /dev/pts/N" line (simavr prints a few notes before it)."""
        deadline = time.monotonic() + WALL_TIMEOUT_S
        out = b""
        fd = self.proc.stdout.fileno()
        while time.monotonic() < deadline:
            ready, _, _ = select.select([fd], [], [], 0.1)
            if not ready:
                continue
            chunk = os.read(fd, 4096)
            if not chunk:
                break  # the host exited
            out += chunk
            for line in out.splitlines(keepends=True):
                if line.startswith(b"PTY ") and line.endswith(b"\n"):
                    return line.split()[1].decode()
        raise RuntimeError(f"theta_sim_host printed no PTY line (stdout: {out!r}); log: {self.host_log()}")

    def host_log(self) -> str:
        if not self._log.closed:
            self._log.flush()
        return self.log_path.read_text(errors="replace")[-2000:]

    def close(self) -> None:
        self.port.close()
        if self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(timeout=5)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()
        self.proc.stdin.close()
        self.proc.stdout.close()
        self._log.close()

    # -- frames -------------------------------------------------------------------------------------------------
    @property
    def last_seq(self) -> int:
        return self._seq

    def next_seq(self) -> int:
        self._seq = (self._seq + 1) & 0xFF
        return self._seq

    def send(self, data: bytes) -> None:
        self.port.write(data)
        self.port.flush()

    def read_ack(self, timeout: float = WALL_TIMEOUT_S) -> Ack | None:
        """The next ACK frame from the hand (CRC checked), or None after timeout seconds."""
        deadline = time.monotonic() + timeout
        while True:
            ack = self._parse_ack()
            if ack is not None:
                return ack
            if time.monotonic() > deadline:
                return None
            self._rx += self.port.read(64)

    def _parse_ack(self) -> Ack | None:
        while True:
            start = self._rx.find(SYNC)
            if start < 0:
                del self._rx[:-1]
                return None
            del self._rx[:start]
            if len(self._rx) < 6:
                return None
            length = self._rx[5]
            if len(self._rx) < 8 + length:
                return None
            raw = bytes(self._rx[: 8 + length])
            body, (crc,) = raw[2:-2], struct.unpack("<H", raw[-2:])
            if crc != crc16_ccitt_false(body) or body[1] != ACK or length != 31:
                del self._rx[:1]
                continue
            del self._rx[: 8 + length]
            return Ack(seq=body[2], status=body[4], targets=list(struct.unpack("<15H", body[5:])))

    def await_ack(self, data: bytes, seq: int, statuses: tuple[int, ...] | None = None) -> Ack | None:
        """Sends a frame and returns the ACK with its sequence number (and one of ``statuses``, if given), or None
        after WALL_TIMEOUT_S; other ACKs met on the way are kept in unsolicited or stray."""
        self.send(data)
        deadline = time.monotonic() + WALL_TIMEOUT_S
        while time.monotonic() < deadline:
            ack = self.read_ack(deadline - time.monotonic())
            if ack is None:
                break
            if ack.status in UNSOLICITED:
                self.unsolicited.append(ack)
            elif ack.seq == seq and (statuses is None or ack.status in statuses):
                return ack
            else:
                self.stray.append(ack)
        return None

    def transact(self, data: bytes, seq: int) -> Ack:
        """Sends a frame and returns its ACK, whatever its status."""
        ack = self.await_ack(data, seq)
        if ack is None:
            raise AssertionError(f"no ACK for seq {seq} within {WALL_TIMEOUT_S} s; host log: {self.host_log()}")
        return ack

    def command(self, targets: list[int]) -> Ack:
        seq = self.next_seq()
        return self.transact(frame(COMMAND, seq, command_payload(targets)), seq)

    def heartbeat(self) -> Ack:
        seq = self.next_seq()
        return self.transact(frame(HEARTBEAT, seq), seq)

    # -- pulses -------------------------------------------------------------------------------------------------
    def last_pulses(self) -> Pulses | None:
        if not self.pulses_path.exists():
            return None
        lines = [line for line in self.pulses_path.read_text().splitlines() if line.startswith("PULSES ")]
        if not lines or not lines[-1].endswith(tuple("0123456789")):
            lines = lines[:-1]  # a line still being written
        if not lines:
            return None
        fields = lines[-1].split()
        assert len(fields) == 18 and fields[16] == "T", lines[-1]
        return Pulses([float(f) for f in fields[1:16]], int(fields[17]))

    def held_after(self, sim_ms: int) -> list[tuple[float, float, float]]:
        """(median, shortest, longest) pulse of the held thumb rotation servo, per 100 ms line after sim_ms."""
        out = []
        for line in self.pulses_path.read_text().splitlines():
            fields = line.split()
            if line.startswith("HELD ") and len(fields) == 6 and int(fields[5]) > sim_ms:
                out.append(tuple(float(f) for f in fields[1:4]))
        return out

    def extremes_after(self, sim_ms: int) -> list[tuple[list[float], list[float]]]:
        """(shortest, longest) pulse of each servo, per 100 ms line stamped after sim_ms (whole lines only)."""
        out = []
        for line in self.pulses_path.read_text().splitlines():
            fields = line.split()
            if line.startswith("EXTREMES ") and len(fields) == 33 and int(fields[32]) > sim_ms:
                values = [float(f) for f in fields[1:31]]
                out.append((values[0::2], values[1::2]))
        return out

    def wait_sim_ms(self, sim_ms: int, *, feed_watchdog: bool) -> Pulses:
        """The first pulse line at or after sim_ms; sends heartbeats meanwhile if feed_watchdog."""
        deadline = time.monotonic() + WALL_TIMEOUT_S
        while time.monotonic() < deadline:
            pulses = self.last_pulses()
            if pulses is not None and pulses.sim_ms >= sim_ms:
                return pulses
            if feed_watchdog:
                assert self.heartbeat().status == OK
            time.sleep(0.03)
        raise AssertionError(f"simulated time did not reach {sim_ms} ms; host log: {self.host_log()}")

    def settled_pulses(self, *, feed_watchdog: bool = True) -> Pulses:
        """Pulses measured wholly after everything sent so far took effect.

        A line covers the 100 ms of simulated time before its stamp; the simulation has already passed the last
        ACK, so a line stamped 200 ms after the newest line seen now measures only pulses that began after it.
        """
        now = self.last_pulses()
        return self.wait_sim_ms((now.sim_ms if now else 0) + 200, feed_watchdog=feed_watchdog)

    def sim_speed(self) -> float:
        """Simulated seconds per wall second since the firmware started (to within ~0.1 s of simulated time)."""
        pulses = self.last_pulses()
        wall = time.monotonic() - self.started_wall
        return (pulses.sim_ms / 1000.0) / wall if pulses and wall > 0 else 1.0


def _missing_tools() -> list[str]:
    """The two things only the firmware needs; anything else missing is a build failure, not a skip."""
    missing = [tool for tool in ("avr-g++",) if shutil.which(tool) is None]
    missing += [path for path in ("/usr/include/simavr/sim_avr.h", "/usr/include/simavr/avr_uart.h")
                if not os.path.exists(path)]
    return missing


@pytest.fixture(scope="session")
def firmware_build() -> None:
    missing = _missing_tools()
    if missing:
        pytest.skip(f"firmware toolchain missing ({', '.join(missing)}): run scripts/install-system-deps.sh "
                    "(make test does)")
    result = subprocess.run(["make", "-C", str(FIRMWARE)], capture_output=True, text=True)
    assert result.returncode == 0, f"make -C firmware failed:\n{result.stdout[-3000:]}\n{result.stderr[-3000:]}"
    assert ELF.exists() and HOST.exists()


@pytest.fixture(scope="module")
def hand(firmware_build, tmp_path_factory):
    sim = SimulatedHand(tmp_path_factory.mktemp("firmware_sim"))
    try:
        boot = sim.read_ack(timeout=WALL_TIMEOUT_S)
        if boot is None or boot.status != BOOT:
            # BOOT was lost (sent before the pty was open): a heartbeat still shows the pose the hand holds.
            sim.boot = sim.heartbeat()
        else:
            sim.boot = boot
        yield sim
    finally:
        sim.close()


def assert_pulses(pulses: Pulses, targets: list[int]) -> None:
    for name, width, target in zip(SERVO_NAMES, pulses.widths_us, targets):
        assert abs(width - pulse_us(target)) <= PULSE_TOLERANCE_US, (
            f"{name}: pulse {width} us, expected {pulse_us(target):.1f} us for target {target} "
            f"(all: {pulses.widths_us})")


def test_builds_without_sketch_warnings(firmware_build):
    sketch = FIRMWARE / "theta_hand"
    for source in [*sketch.glob("*.ino"), *sketch.glob("*.cpp")]:
        (FIRMWARE / "build" / "sketch" / f"{source.name}.o").unlink(missing_ok=True)  # recompile: show warnings
    result = subprocess.run(["make", "-C", str(FIRMWARE), "firmware"], capture_output=True, text=True)
    assert result.returncode == 0, result.stderr
    assert "warning" not in result.stderr.lower(), result.stderr


def test_crc_check_value():
    assert crc16_ccitt_false(b"123456789") == 0x29B1


def test_boots_into_the_safe_pose(hand):
    assert hand.boot.status in (BOOT, OK)
    if hand.boot.status == BOOT:
        assert hand.boot.seq == 0
    assert hand.boot.targets == SAFE
    assert_pulses(hand.settled_pulses(), SAFE)


def test_command_is_acknowledged_and_drives_the_pulses(hand):
    ack = hand.command(TARGETS)
    assert (ack.seq, ack.status, ack.targets) == (hand.last_seq, OK, TARGETS)
    assert_pulses(hand.settled_pulses(), TARGETS)


def test_heartbeat_holds_the_pose(hand):
    hand.command(TARGETS)
    ack = hand.heartbeat()
    assert (ack.status, ack.targets) == (OK, TARGETS)


def test_out_of_range_targets_are_clamped(hand):
    wild = [0, 1800, 65535, 50, 2000, 5, 1100, 1071, 1311, 99, 1069, 100, 1070, 1310, 800]
    expected = [min(max(t, lo), hi) for t, lo, hi in zip(wild, LO, HI)]
    ack = hand.command(wild)
    assert (ack.status, ack.targets) == (CLAMPED, expected)
    assert_pulses(hand.settled_pulses(), expected)


@pytest.mark.parametrize("status, make_frame", [
    (BAD_CRC, lambda seq: bytearray(frame(COMMAND, seq, command_payload([1000] * 15)))),
    (BAD_LENGTH, lambda seq: frame(COMMAND, seq, command_payload([1000] * 15)[:28])),
    (BAD_LENGTH, lambda seq: frame(HEARTBEAT, seq, b"\x00")),
    (BAD_VERSION, lambda seq: frame(COMMAND, seq, command_payload([1000] * 15), version=2)),
    (BAD_TYPE, lambda seq: frame(0x09, seq, command_payload([1000] * 15))),
], ids=["bad_crc", "bad_length_command", "bad_length_heartbeat", "bad_version", "bad_type"])
def test_bad_frames_move_nothing(hand, status, make_frame):
    hand.command(TARGETS)
    seq = hand.next_seq()
    data = make_frame(seq)
    if status == BAD_CRC:
        data[-1] ^= 0xFF
    ack = hand.transact(bytes(data), seq)
    assert (ack.seq, ack.status, ack.targets) == (seq, status, TARGETS)
    assert_pulses(hand.settled_pulses(), TARGETS)


def test_a_good_frame_right_after_noise_is_not_lost(hand):
    """Issue 11, finding 2: noise ``a5 5a 40`` makes a false header that swallows the start of the heartbeat written
    with it in one go; the false frame fails its CRC, and the firmware scans its bytes again and finds the frame."""
    hand.command(TARGETS)
    seq = hand.next_seq()
    heartbeat = frame(HEARTBEAT, seq)
    ack = hand.transact(bytes.fromhex("a55a40") + heartbeat, seq)
    assert (ack.seq, ack.status) == (seq, OK)
    assert any(stray.status == BAD_CRC for stray in hand.stray)  # the false frame was answered, as any whole frame


def test_recovers_after_garbage(hand):
    hand.command(TARGETS)
    # Noise, a lone sync byte, and a sync pair whose length (0xC8 > 64) cannot start a frame.
    garbage = b"\x00\xff\x13\xa5\x37\x5a\xa5\x5a\x01\x01\x09\xc8\x42\xa5"
    targets = [t - 50 for t in TARGETS]  # still inside the limits
    seq = hand.next_seq()
    hand.stray.clear()
    ack = hand.transact(garbage + frame(COMMAND, seq, command_payload(targets)), seq)
    assert (ack.status, ack.targets) == (OK, targets)
    assert hand.stray == [] and hand.read_ack(timeout=0.3) is None, "garbage must not be answered"
    assert_pulses(hand.settled_pulses(), targets)


def test_a_truncated_frame_does_not_swallow_the_next_one(hand):
    hand.command(TARGETS)
    truncated = frame(COMMAND, hand.next_seq(), command_payload([t - 30 for t in TARGETS]))[:20]
    hand.send(truncated)  # the rest never comes: the line went quiet
    time.sleep(0.1)  # far longer than the firmware's 5 ms gap, in simulated time too (the host runs paced)
    seq = hand.next_seq()
    ack = hand.transact(frame(COMMAND, seq, command_payload(TARGETS)), seq)
    assert (ack.seq, ack.status) == (seq, OK)


def test_never_moves_on_its_own_while_fed(hand):
    hand.command(TARGETS)
    hand.unsolicited.clear()
    start = hand.last_pulses().sim_ms
    pulses = hand.wait_sim_ms(start + int(3 * WATCHDOG_S * 1000), feed_watchdog=True)
    assert hand.unsolicited == []
    assert_pulses(pulses, TARGETS)


def test_the_watchdog_ack_carries_the_last_valid_frames_number(hand):
    """docs/serial-protocol.md: after frames OK, BAD_TYPE, BAD_CRC the WATCHDOG ACK carries the OK frame's number."""
    valid = hand.command(TARGETS)
    assert valid.status == OK
    seq = hand.next_seq()
    assert hand.transact(frame(0x09, seq, command_payload(TARGETS)), seq).status == BAD_TYPE
    seq = hand.next_seq()
    corrupted = bytearray(frame(COMMAND, seq, command_payload(TARGETS)))
    corrupted[-1] ^= 0xFF
    assert hand.transact(bytes(corrupted), seq).status == BAD_CRC
    watchdog = hand.read_ack(timeout=WALL_TIMEOUT_S)
    assert watchdog is not None and (watchdog.status, watchdog.seq) == (WATCHDOG, valid.seq)


def test_the_thumb_rotation_servo_holds_its_angle_whatever_the_commands(hand):
    start = hand.settled_pulses().sim_ms
    for targets in (TARGETS, HI, LO):
        assert hand.command(targets).status == OK
        hand.settled_pulses()
    held = hand.held_after(start)
    assert len(held) >= 3, hand.host_log()
    for median, shortest, longest in held:  # every pulse of every 100 ms: the hold angle, to within an edge's error
        for width in (median, shortest, longest):
            assert abs(width - pulse_us(HOLD_TENTHS)) <= 1.0, (held, pulse_us(HOLD_TENTHS))


def test_watchdog_goes_to_the_safe_pose(hand):
    ack = hand.command(TARGETS)
    assert ack.status == OK
    sent = time.monotonic()
    watchdog = hand.read_ack(timeout=WALL_TIMEOUT_S)
    waited_wall = time.monotonic() - sent
    assert watchdog is not None, f"no WATCHDOG ACK within {WALL_TIMEOUT_S} s; host log: {hand.host_log()}"
    assert (watchdog.status, watchdog.seq, watchdog.targets) == (WATCHDOG, ack.seq, SAFE)
    speed = hand.sim_speed()
    waited_sim = waited_wall * speed
    print(f"watchdog after {waited_wall:.3f} s wall, ~{waited_sim:.3f} s simulated "
          f"(simulation at {speed:.2f}x real time)")
    assert 0.7 * WATCHDOG_S <= waited_sim <= 1.5 * WATCHDOG_S + 0.2
    assert_pulses(hand.settled_pulses(feed_watchdog=False), SAFE)
    # One WATCHDOG ACK per silence, and no movement after it; the thumb's rotation stays where it was held.
    assert hand.read_ack(timeout=2 * WATCHDOG_S / max(speed, 0.1)) is None
    assert_pulses(hand.last_pulses(), SAFE)
    assert all(abs(median - pulse_us(HOLD_TENTHS)) <= 1.0 for median, _, _ in hand.held_after(0))


@pytest.mark.parametrize("hex_frame", [
    "a55a01019d1e8403bc02bc02e803e803b004e803ef011e05f401f401f401f401f401f401ff3d",
    "a55a01015d1e5802580258025802580258025802b8026400f401f401f401f401f401f4017437",
    # Every servo at its maximum: 15 pulses one after another take longer than 20 ms, so frames follow at once.
    frame(COMMAND, 0x42, command_payload(HI)).hex(),
], ids=["middle_tendon_at_its_maximum", "middle_tendon_at_its_minimum", "every_servo_at_its_maximum"])
def test_pulses_stay_inside_the_limits_under_serial_load(hand, hex_frame):
    """Issue 11, finding 1: with edges written whenever the interrupt ran, these targets at a limit came out 16 us
    above the maximum and 18 us below the minimum while frames streamed in. Every edge now lands on its tick."""
    raw = bytes.fromhex(hex_frame)
    ack = hand.transact(raw, raw[4])
    assert ack.status == OK
    start = hand.settled_pulses().sim_ms  # later lines hold only pulses after the command took effect
    hand.port.timeout = 0.002  # answer each ACK at once: frames in and ACKs out back to back
    try:
        while hand.last_pulses().sim_ms < start + 1000:
            assert hand.heartbeat().status == OK
    finally:
        hand.port.timeout = 0.05
    periods = hand.extremes_after(start)
    assert len(periods) >= 9
    worst = 0.0
    for shortest, longest in periods:
        for servo, (name, lo_us, hi_us) in enumerate(zip(SERVO_NAMES, shortest, longest)):
            expected = generated_pulse_us(servo, ack.targets[servo])
            assert pulse_us(LO[servo]) <= lo_us and hi_us <= pulse_us(HI[servo]), (name, lo_us, hi_us)
            worst = max(worst, expected - lo_us, hi_us - expected)
    print(f"worst pulse error over {len(periods)} x 100 ms of streamed heartbeats: {worst:.3f} us")
    assert worst <= EDGE_ERROR_US
