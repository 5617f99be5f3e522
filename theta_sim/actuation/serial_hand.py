"""SerialHand: the real DexHand over USB serial, behind the same interface as the twin.

Same 15-angle command, servo map and calibration as SimHand; the horn angles (already clamped to the calibration)
go out in the chosen protocol:

- ``theta``: our frame (docs/serial-protocol.md). Every frame is acknowledged with the targets the firmware holds;
  ``read()`` returns the joint angles those stand for. A missing ACK, a restarted firmware and lost frames are
  detected; with ``reconnect`` a vanished port is reopened with backoff.
- ``dexhand-v1``: the stock firmware's 28-byte frame, which carries joint angles mapped onto the stock sketch's
  byte bands (``dexhand_v1``) and is never acknowledged, so ``read()`` has nothing to report. ``connect`` waits for
  the sketch's start-up banner, and a ``StockLink`` paces the frames and resends the held one so the sketch's idle
  demo never starts.

pyserial is imported here only, when a SerialHand connects.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from theta_sim.actuation import dexhand_v1, protocols
from theta_sim.actuation.calibration import Calibration
from theta_sim.actuation.stock_link import KEEPALIVE_S, MIN_INTERVAL_S, StockLink, await_banner
from theta_sim.actuation.hand import Hand
from theta_sim.errors import BackendError

DEFAULT_BAUD = 115200  # stock DexHand firmware and ours (REFERENCE section 3)


def list_ports() -> list[tuple[str, str]]:
    """(device, description) of every serial port the OS reports."""
    from serial.tools import list_ports as serial_ports

    return [(port.device, port.description or "") for port in serial_ports.comports()]


@dataclass
class LinkStats:
    """What the host has noticed about the link, for logs and tests."""

    sent: int = 0
    acked: int = 0
    lost: int = 0  # ACKs whose sequence number skipped ahead
    bad_frames: int = 0  # CRC or version errors in what the firmware sent
    firmware_restarts: int = 0  # BOOT ACKs seen after the first
    watchdog_events: int = 0
    clamped_by_firmware: int = 0  # commands the firmware had to clamp: its limits are narrower than the host's
    reconnects: int = 0
    banner_seen: bool | None = None  # dexhand-v1: the stock sketch's start-up banner came at the last (re)connect
    resent: int = 0  # dexhand-v1: keep-alive repeats of the held frame (not in sent)
    superseded: int = 0  # dexhand-v1: commands replaced by a newer one before the pacing let them out
    statuses: list[str] = field(default_factory=list)  # status of every ACK, newest last (bounded)


class SerialHand(Hand):
    """A real hand on a serial port (a device path or any pyserial URL: ``loop://``, ``socket://host:port``)."""

    backend = "serial"

    # The firmware's limits table (firmware/theta_hand/hand_config.h) is generated from the same entry: host and
    # hand must agree on every servo's range. A real hand gets its own entry in both places.
    default_device_id = "sim"

    @dataclass(frozen=True)
    class Config:
        port: str = ""
        baud: int = DEFAULT_BAUD
        protocol: str = "theta"
        ack_timeout_s: float = 0.25  # a COMMAND + ACK take ~7 ms at 115200 baud; allow for a slow USB stack
        connect_timeout_s: float = 3.0  # opening the port resets a Mega (DTR): its bootloader takes 1-2 s
        write_timeout_s: float = 0.5
        reconnect: bool = False
        reconnect_give_up_s: float = 10.0
        slew_deg_per_s: float | None = None  # largest horn speed sent, per servo; None: as fast as commanded
        stock_sketch: str = dexhand_v1.DEFAULT_SKETCH  # dexhand-v1: the entry of the stock-firmware mapping
        stock_mapping_file: str | None = None  # dexhand-v1: a mapping file of your own (default: the shipped one)
        stock_keepalive_s: float | None = KEEPALIVE_S  # dexhand-v1: resend the held frame this often (None: never)
        stock_min_interval_s: float = MIN_INTERVAL_S  # dexhand-v1: at most one frame per this many seconds

    def __init__(self, config: Config | None = None, calibration: Calibration | None = None) -> None:
        config = config or self.Config()
        super().__init__(calibration, slew_deg_per_s=config.slew_deg_per_s)
        self.config = config
        if not self.config.port:
            raise BackendError("the serial backend needs a port (--port /dev/ttyACM0, or a pyserial URL); "
                               "`theta-sim ports` lists them")
        if self.config.protocol not in protocols.PROTOCOLS:
            raise BackendError(f"unknown protocol {self.config.protocol!r}; "
                               f"available: {', '.join(protocols.PROTOCOLS)}")
        self.stats = LinkStats()
        self._serial = None
        self._parser = protocols.FrameParser()
        self._seq = 0
        self._last_ack: protocols.Ack | None = None
        self._booted = False
        self._stock_mapping = None
        self._stock_link: StockLink | None = None
        if self.config.protocol == "dexhand-v1":
            self._stock_mapping = dexhand_v1.load_stock_mapping(self.config.stock_sketch,
                                                                self.config.stock_mapping_file)

    @property
    def reports_pose(self) -> bool:
        return self.config.protocol == "theta"  # dexhand-v1 has no acknowledgements

    # -- the port -----------------------------------------------------------------------------------------------
    def _open(self):
        import serial

        try:
            return serial.serial_for_url(self.config.port, baudrate=self.config.baud, timeout=0.005,
                                         write_timeout=self.config.write_timeout_s)
        except (serial.SerialException, ValueError, OSError) as error:
            ports = ", ".join(device for device, _ in list_ports()) or "none found"
            raise BackendError(f"cannot open serial port {self.config.port}: {error}; ports: {ports}") from None

    def _connect(self) -> None:
        self._serial = self._open()
        self._parser = protocols.FrameParser()
        if self.config.protocol == "theta":  # is anyone there speaking theta? (after the Mega's reset on open)
            self._exchange(protocols.encode_heartbeat(self._next_seq()), self.config.connect_timeout_s)
            return
        self._await_stock_banner()
        self._stock_link = StockLink(self._write, self.stats, min_interval_s=self.config.stock_min_interval_s,
                                     keepalive_s=self.config.stock_keepalive_s)

    def _await_stock_banner(self) -> None:
        # Opening the port reset the Mega: a frame sent now would go to its bootloader.
        self.stats.banner_seen = await_banner(lambda: self._serial.read(max(1, self._serial.in_waiting)),
                                              self.config.connect_timeout_s)

    def _disconnect(self) -> None:
        if self._stock_link is not None:
            link, self._stock_link = self._stock_link, None
            link.close()
        if self._serial is not None:
            self._serial.close()
            self._serial = None

    # -- sending ------------------------------------------------------------------------------------------------
    def _write_servos(self, horn_deg: np.ndarray) -> None:
        if self.config.protocol == "dexhand-v1":
            self._stock_link.submit(dexhand_v1.encode(self.servo_map.joint_angles(horn_deg), self._stock_mapping))
            return
        ack = self._exchange(protocols.encode_command(self._next_seq(), horn_deg))
        if ack.status == protocols.Status.CLAMPED:
            self.stats.clamped_by_firmware += 1

    def _holding(self, horn_deg: np.ndarray) -> None:
        # theta: the slew starts from what the firmware's last ACK says it holds (the connect heartbeat's, a
        # watchdog's or a reboot's safe pose included, see _note); dexhand-v1 never answers: from what was sent.
        if self.config.protocol == "dexhand-v1":
            super()._holding(horn_deg)

    HEARTBEAT_PERIOD_S = 0.1  # well inside the firmware's 500 ms watchdog

    def settle(self, seconds: float) -> None:
        """Hold the pose for ``seconds`` of wall time; with theta, heartbeats keep the firmware's watchdog fed (with
        dexhand-v1 the StockLink's keep-alive resends do the same for the stock sketch's idle timer)."""
        self._require_connected()
        end = time.monotonic() + seconds
        while (left := end - time.monotonic()) > 0:
            time.sleep(min(self.HEARTBEAT_PERIOD_S, left))
            if self.config.protocol == "theta":
                self.heartbeat()

    @property
    def time(self) -> float:
        """Wall-clock seconds (monotonic): a real hand lives in real time."""
        return time.monotonic()

    def heartbeat(self) -> protocols.Ack:
        """Tell the firmware the host is alive (its watchdog releases the hand after 500 ms of silence)."""
        self._require_connected()
        return self._exchange(protocols.encode_heartbeat(self._next_seq()))

    def _next_seq(self) -> int:
        seq, self._seq = self._seq, (self._seq + 1) & 0xFF
        return seq

    def _write(self, frame: bytes) -> None:
        import serial

        try:
            self._serial.write(frame)
        except serial.SerialTimeoutException:
            raise BackendError(f"writing to {self.config.port} timed out after {self.config.write_timeout_s} s: "
                               f"the port is blocked or the hand is not reading") from None
        except (serial.SerialException, OSError) as error:
            if not self.config.reconnect:
                raise BackendError(f"serial port {self.config.port} failed: {error} (unplugged? --reconnect "
                                   f"retries)") from None
            self._reconnect()
            try:
                self._serial.write(frame)
            except (serial.SerialException, OSError) as again:
                raise BackendError(f"serial port {self.config.port} failed again after reconnecting: {again}") from None

    def _exchange(self, frame: bytes, timeout_s: float | None = None) -> protocols.Ack:
        """Send one theta frame and wait for the ACK of its sequence number; a rejected frame is sent once more."""
        timeout_s = timeout_s or self.config.ack_timeout_s
        seq = frame[4]
        self._write(frame)
        self.stats.sent += 1
        deadline = time.monotonic() + timeout_s
        rejected = 0
        reconnects, restarts = self.stats.reconnects, self.stats.firmware_restarts
        while time.monotonic() < deadline:
            for ack in self._receive():
                if ack.seq != seq or ack.status in (protocols.Status.BOOT, protocols.Status.WATCHDOG):
                    continue
                if ack.status in (protocols.Status.OK, protocols.Status.CLAMPED):
                    return ack
                rejected += 1  # BAD_CRC / LENGTH / VERSION / TYPE: nothing moved on the hand
                if rejected > 1:
                    raise BackendError(f"the hand rejected frame {seq} twice ({ack.status.name}): the link "
                                       f"corrupts data; nothing was moved")
                self._write(frame)
                deadline = time.monotonic() + timeout_s
            restarted = self.stats.firmware_restarts != restarts  # it rebooted: what it had received is gone
            if self.stats.reconnects != reconnects or restarted:  # or the port came back: resend to the new one
                reconnects, restarts = self.stats.reconnects, self.stats.firmware_restarts
                self._write(frame)
                deadline = time.monotonic() + timeout_s
        self._parser = protocols.FrameParser()  # a corrupted length byte must not hold the next ACK back
        raise BackendError(f"the hand on {self.config.port} did not acknowledge frame {seq} within "
                           f"{timeout_s} s: is the theta firmware running (stock firmware: "
                           f"--protocol dexhand-v1)?")

    def _receive(self) -> list[protocols.Ack]:
        import serial

        try:
            data = self._serial.read(max(1, self._serial.in_waiting))
        except (serial.SerialException, OSError) as error:
            if not self.config.reconnect:
                raise BackendError(f"serial port {self.config.port} failed: {error}") from None
            self._reconnect()
            return []
        acks = []
        # Nothing came within the read timeout: the line is quiet, so a false header holding back a frame can go.
        for item in self._parser.feed(data) if data else self._parser.expire():
            if isinstance(item, protocols.ParseError) or item.type != protocols.ACK:
                self.stats.bad_frames += 1
                continue
            try:
                ack = protocols.Ack.from_frame(item)
            except protocols.ProtocolError:
                self.stats.bad_frames += 1
                continue
            self._note(ack)
            acks.append(ack)
        return acks

    def _note(self, ack: protocols.Ack) -> None:
        self.stats.statuses = (self.stats.statuses + [ack.status.name])[-64:]
        if ack.status == protocols.Status.BOOT:
            # A BOOT after we have heard from the firmware means it restarted under us (reset, brown-out).
            self.stats.firmware_restarts += int(self._booted or self._last_ack is not None)
            self._booted = True
            super()._holding(np.array(ack.applied_deg))  # it holds its safe pose now
            return
        if ack.status not in (protocols.Status.OK, protocols.Status.CLAMPED, protocols.Status.WATCHDOG):
            return  # a rejection: its sequence number may itself be the corrupted byte, and nothing moved
        if ack.status == protocols.Status.WATCHDOG:
            self.stats.watchdog_events += 1
        elif self._last_ack is not None:
            skipped = (ack.seq - self._last_ack.seq - 1) & 0xFF
            self.stats.lost += skipped if skipped < 128 else 0  # a repeat or an older ACK is not a loss
        self.stats.acked += 1
        self._last_ack = ack
        super()._holding(np.array(ack.applied_deg))

    def _reconnect(self) -> None:
        """Reopen the port with exponential backoff (0.1 s doubling to 2 s) until reconnect_give_up_s."""
        self._disconnect()
        give_up, delay = time.monotonic() + self.config.reconnect_give_up_s, 0.1
        while True:
            try:
                self._serial = self._open()
                self._parser = protocols.FrameParser()
                self.stats.reconnects += 1
                if self.config.protocol == "dexhand-v1":
                    self._await_stock_banner()  # the new port reset the Mega again
                return
            except BackendError:
                if time.monotonic() + delay > give_up:
                    raise BackendError(f"serial port {self.config.port} did not come back within "
                                       f"{self.config.reconnect_give_up_s} s") from None
                time.sleep(delay)
                delay = min(delay * 2, 2.0)

    # -- reading ------------------------------------------------------------------------------------------------
    def read(self) -> np.ndarray:
        """Joint angles of the targets the firmware last acknowledged (theta); dexhand-v1 cannot report."""
        self._require_connected()
        if not self.reports_pose:
            raise BackendError("protocol dexhand-v1 has no acknowledgements: the stock firmware cannot report "
                               "its pose")
        if self._last_ack is None:
            raise BackendError("the firmware has not acknowledged a command yet")
        return self.servo_map.joint_angles(np.array(self._last_ack.applied_deg))
