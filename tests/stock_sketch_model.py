"""A model of the stock DexHand sketch on its USB serial port, so CI tests the dexhand-v1 path without the sketch.

Written from the sketch's behaviour as docs/stock-firmware.md records it (TheRobotStudio/V1.0-Dexhand,
``V1.0 DexHand_12/Hand_12b.ino`` at e88ebd7; ``Lnnn`` below are its line numbers); none of its code is here (it is
CC BY-NC-SA). What the model covers:

- the byte parser, rule for rule (L318-L425), including its error state and forced restarts;
- the clamps written back into ``angles[]`` (L457-L644) and the servo mixing in C integer arithmetic (L467-L613),
  checked against the spec's test vectors, which were measured on the sketch itself in simavr;
- time: bytes arrive at 115200 baud, the loop reads one per pass into a 63-byte receive ring that drops bytes
  when full, and each accepted frame blocks the loop for ``FRAME_BUSY_S``;
- the idle timer: ``IDLE_DEMO_S`` after the last byte the demo's first stage rewrites every servo (L676-L721);
- start-up: a reset on open, a bootloader that takes any early byte for a programming attempt and then waits
  seconds before starting the sketch, the banner (L144-L146) and ``delay(50)`` (L184) before ``loop()``.

``StockSketchOnPty`` puts the model behind a pseudo-terminal, so a real SerialHand (or the CLI) can drive it.
"""

from __future__ import annotations

import os
import threading
import time
from collections import deque
from dataclasses import dataclass

BYTE_S = 10 / 115200  # 8N1 at 115200 baud (L143)
PASS_S = 66.6e-6  # one pass of loop() [sim]
FRAME_BUSY_S = 16.5e-3  # loop blocked after an accepted frame, wrist servos not answering [sim]
RX_RING = 63  # HardwareSerial's 64-byte ring keeps one slot free
IDLE_DEMO_S = 15000 * PASS_S  # the demo starts at 15000 idle passes (L682): ~1.0 s
BOOT_TO_BANNER_S = 0.83  # reset to banner with the stock bootloader and no input [sim]
BANNER_TO_LOOP_S = 0.055  # the rest of setup(), delay(50) included (L150-L184) [sim]
PROGRAMMING_SILENCE_S = 5.0  # a byte during the bootloader window: it waits ~5 s of silence, then starts [sim]
BANNER = b"Connected on Serial\n\rFile   : Hand_12b.ino\r\nDate   : Dec 17 2026\r\n"  # L144-L146

# (low, high) clamp of each data byte, written back into angles[] (L457-L644); d19-d22 are never clamped.
CLAMPS = ((150, 170), (80, 100), (150, 175), (150, 175), (80, 100), (150, 175), (150, 170), (80, 100), (150, 175),
          (150, 170), (80, 100), (150, 175), (150, 170), (30, 60), (150, 170), (110, 135), (70, 110), (25, 65),
          (70, 115))
SERVOS = ("FON", "FII", "FTN", "MON", "MIN", "MTN", "ROI", "RII", "RTI", "LON", "LII", "LTI", "TON", "TII", "TTN",
          "TRN")
# The servos that knuckle flexion moves (with the tendon servos, the ones the idle demo takes over).
DEMO_STAGE_1 = dict(zip(SERVOS, (140, 40, 40, 40, 40, 40, 140, 140, 140, 50, 140, 140, 40, 40, 40, 120), strict=True))


def _cdiv(a: int, b: int) -> int:
    """C's integer division: truncates toward zero (Python's // floors)."""
    q = abs(a) // abs(b)
    return q if (a >= 0) == (b > 0) else -q


def _map(x: int, in_lo: int, in_hi: int, out_lo: int, out_hi: int) -> int:
    """Arduino's map() in long arithmetic (core WMath.cpp)."""
    return _cdiv((x - in_lo) * (out_hi - out_lo), in_hi - in_lo) + out_lo


def _servo_write(value: int) -> int:
    return min(max(value, 0), 180)  # Servo.write clamps to 0..180 degrees


def mix(angles: list[int]) -> tuple[dict[str, int], tuple[int, int, int]]:
    """Servo writes and wrist positions for clamped angles[] (L467-L650). Non-integer map() limits are truncated."""
    a = angles
    h = _cdiv(93 - a[1], 2)
    writes = {"FON": _map(a[0] + h, 143, 173, 30, 150), "FII": _map(a[0] - h, 173, 143, 30, 150),
              "FTN": _map(a[2], 175, 150, 30, 150)}
    h = _cdiv(100 - a[4], 2)
    writes |= {"MON": _map(a[3] - h, 175, 140, 30, 150), "MIN": _map(a[3] + h, 175, 140, 30, 150),
               "MTN": _map(a[5], 175, 150, 30, 150)}
    h = _cdiv(90 - a[7], 2)
    writes |= {"ROI": _map(a[6] + h, 145, 175, 30, 150) - 10, "RII": _map(a[6] - h, 145, 175, 30, 150) + 10,
               "RTI": _map(a[8], 150, 175, 30, 150)}
    h = _cdiv(90 - a[10], 2)
    writes |= {"LON": _map(a[9] + h, 175, 145, 30, 150), "LII": _map(a[9] - h, 145, 175, 30, 150),
               "LTI": _map(a[11], 150, 175, 30, 150)}
    h = _cdiv(45 - a[13], 2)
    writes |= {"TON": _map(a[12] + h, 177, 142, 30, 150), "TII": _map(a[12] - h, 142, 177, 30, 150),
               "TTN": _map(a[14], 170, 150, 30, 150), "TRN": _map(a[15], 110, 135, 100, 150)}
    pitch, yaw = a[16] - 90, a[17] - 45
    wrist = (_map(pitch - yaw, 40, -40, 100, 724), _map(pitch + yaw, -40, 40, 300, 924), _map(a[18], 70, 115, 400, 800))
    return {name: _servo_write(v) for name, v in writes.items()}, wrist


@dataclass(frozen=True)
class Applied:
    """One accepted frame: when the loop applied it, the bytes as received, as clamped, and what they drove."""
    t: float
    raw: tuple[int, ...]
    clamped: tuple[int, ...]
    servos: dict[str, int]
    wrist: tuple[int, int, int]


class StockSketchModel:
    """The sketch after a reset at ``t0`` (seconds on any clock the caller keeps): feed it bytes with their time."""

    def __init__(self, t0: float = 0.0) -> None:
        self.banner_t = t0 + BOOT_TO_BANNER_S
        self.bootloader_bytes = 0  # bytes that reached the bootloader instead of the sketch
        self.dropped = 0  # bytes lost to a full receive ring
        self.errors = 0  # "Serial bus error" (rule I)
        self.restarts = 0  # "bus force restart" (rule B)
        self.applied: list[Applied] = []
        self.demo_starts: list[float] = []
        self.servos: dict[str, int] = {}  # last write of each PWM servo
        # parser state (L98-L109): all zero at power-on
        self._bytecount = self._bus_start = self._bus_end = self._checksum = self._lo = 0
        self._angles = [0] * 23
        self._ring: deque[tuple[float, int]] = deque()
        self._line_free = t0  # when the USB-serial chip can start the next byte
        self._cpu_free = 0.0
        self._idle_since: float | None = None
        self._demo_on = False

    @property
    def loop_t(self) -> float:
        return self.banner_t + BANNER_TO_LOOP_S

    # -- time -----------------------------------------------------------------------------------------------------
    def receive(self, data: bytes, t: float) -> None:
        """Bytes the host wrote at time ``t``: they come off the wire one every BYTE_S."""
        for byte in data:
            arrival = max(t, self._line_free) + BYTE_S
            self._line_free = arrival
            self.run_until(arrival)
            if arrival < self.banner_t:  # the bootloader reads it, and waits for more before it starts the sketch
                self.bootloader_bytes += 1
                self.banner_t = arrival + PROGRAMMING_SILENCE_S
            elif len(self._ring) >= RX_RING:
                self.dropped += 1
            else:
                self._ring.append((arrival, byte))

    def run_until(self, t: float) -> None:
        """Let the loop run up to time ``t``: read what is in the ring, and idle."""
        if t < self.loop_t:
            return
        if self._idle_since is None:
            self._idle_since = self._cpu_free = self.loop_t
        while self._ring:
            start = max(self._cpu_free, self._ring[0][0])
            if start > t:
                break
            self._idle_until(start)
            _, byte = self._ring.popleft()
            accepted = self._read(byte, start)
            self._cpu_free = start + PASS_S + (FRAME_BUSY_S if accepted else 0.0)
            self._idle_since = self._cpu_free
        self._idle_until(t)

    def _idle_until(self, t: float) -> None:
        # Every byte read resets the counter (L320, L672); 15000 idle passes start the demo (L682-L721).
        if not self._demo_on and t - self._idle_since >= IDLE_DEMO_S:
            self._demo_on = True
            self.demo_starts.append(self._idle_since + IDLE_DEMO_S)
            self.servos |= DEMO_STAGE_1

    # -- the parser (L318-L425) -----------------------------------------------------------------------------------
    def _read(self, b: int, t: float) -> bool:
        """One byte through the sketch's rules A-I; True when it completed an accepted frame."""
        self._demo_on = False  # default_stage = 0 (L673); the demo's pose stays until a frame overwrites it
        if self._bytecount >= 0:
            self._bytecount += 1
        n = self._bytecount
        if b == 0xFE and n == 1:
            self._bus_start = 1
        elif b == 0xFE and n == -1:
            self._bus_start, self._bytecount = 1, 1
            self.restarts += 1
        elif b == 0xFE and n == 2 and self._bus_start == 1:
            self._bus_start = 2
        elif n == 3 and self._bus_start == 2:
            self._angles[0] = self._checksum = b
        elif 4 <= n <= 25:
            self._angles[n - 3] = b
            self._checksum += b
        elif n == 26:
            self._checksum += b
            self._lo = self._checksum & 0xFF
        elif b == 0xFD and n == 27 and self._lo == 255:
            self._bus_end = 1
        elif b == 0xFD and n == 28 and self._bus_end == 1:
            self._bytecount = self._checksum = self._lo = self._bus_end = self._bus_start = 0
            self._apply(t)
            return True
        elif n > 28:
            self._bytecount = -1
            self._checksum = self._lo = self._bus_end = self._bus_start = 0
            self.errors += 1
        return False

    def _apply(self, t: float) -> None:
        raw = tuple(self._angles)
        for i, (low, high) in enumerate(CLAMPS):
            self._angles[i] = min(max(self._angles[i], low), high)
        servos, wrist = mix(self._angles)
        self.servos |= servos
        self.applied.append(Applied(t, raw, tuple(self._angles), servos, wrist))


class StockSketchOnPty(threading.Thread):
    """The model behind a pseudo-terminal: open ``port`` as a serial port. The reset happens at start()."""

    def __init__(self) -> None:
        super().__init__(daemon=True)
        self._master, self._slave = os.openpty()
        self.port = os.ttyname(self._slave)
        self.model = StockSketchModel(time.monotonic())
        self.lock = threading.Lock()  # hold it to read the model while the thread runs
        self._halt = threading.Event()

    def run(self) -> None:
        import select

        banner_sent = False
        while not self._halt.is_set():
            ready, _, _ = select.select([self._master], [], [], 0.002)
            now = time.monotonic()
            with self.lock:
                if ready:
                    try:
                        self.model.receive(os.read(self._master, 4096), now)
                    except OSError:  # the host closed its side
                        pass
                self.model.run_until(now)
                if not banner_sent and now >= self.model.banner_t:
                    os.write(self._master, BANNER)
                    banner_sent = True

    def settle(self) -> StockSketchModel:
        """The model brought up to now (the thread keeps running)."""
        with self.lock:
            self.model.run_until(time.monotonic())
            return self.model

    def stop(self) -> None:
        self._halt.set()
        self.join(timeout=2)
        os.close(self._master)
        os.close(self._slave)
