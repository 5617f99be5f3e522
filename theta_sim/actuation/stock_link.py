"""The host's side of a link to the stock DexHand sketch, which never answers: wait out the reset, pace the frames,
and keep the sketch from idling.

Three behaviours of the stock sketch (docs/stock-firmware.md, from ``Hand_12b.ino`` at e88ebd7) set the rules:

- Opening the port resets the Mega. Bytes sent before the sketch runs go to the bootloader and are lost (and
  hold the sketch back by seconds). The sketch prints a banner on the USB port when it starts (L144-L146), and
  nothing ever after, so the host waits for the banner's last line, then for the ``delay(50)`` that ends
  ``setup()`` (L184).
- About 1 s after the last byte it received, the sketch's idle demo takes the servos over (L676-L783). So the held
  frame is sent again every ``keepalive_s`` while nothing new is commanded.
- Each accepted frame blocks the sketch for about 16.5 ms (debug printing and wrist-servo timeouts); beyond about
  55 frames/s its receive buffer overflows and frames are lost. So frames go out at most every ``min_interval_s``;
  a command that comes sooner waits, and a newer command replaces it (the newest wins, nothing queues).
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable

from theta_sim.errors import BackendError

MIN_INTERVAL_S = 0.02  # 50 frames/s, under the ~55 frames/s at which the sketch starts losing frames
KEEPALIVE_S = 0.25  # the idle demo starts ~1.0 s after the last byte; timing varies +-20 % with the compiler
BANNER_END = b"Date   : "  # the banner's last line, "Date   : Mmm dd yyyy\r\n" (L146)
SETUP_DELAY_S = 0.06  # delay(50) at the end of setup() (L184), with a margin


def await_banner(read: Callable[[], bytes], timeout_s: float) -> bool:
    """Read until the banner's last line has come whole, or ``timeout_s`` passed (a port that does not reset the
    board on open shows no banner); then wait out the end of ``setup()``. True if the banner was seen."""
    received = bytearray()
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        received += read()
        start = received.find(BANNER_END)
        if start >= 0 and received.find(b"\n", start) >= 0:
            time.sleep(SETUP_DELAY_S)
            return True
    return False


class StockLink:
    """Writes stock frames through ``write`` at a bounded rate, and repeats the held one so the sketch never idles.

    ``submit`` writes at once when the last write is at least ``min_interval_s`` old, else leaves the frame to a
    background thread, which also resends the held frame after ``keepalive_s`` of quiet. A write error in the
    thread is raised by the next ``submit``.
    """

    def __init__(self, write: Callable[[bytes], None], stats, *, min_interval_s: float = MIN_INTERVAL_S,
                 keepalive_s: float | None = KEEPALIVE_S) -> None:
        self._write = write
        self.min_interval_s, self.keepalive_s = min_interval_s, keepalive_s
        # Counted into the caller's stats (serial_hand.LinkStats): sent (new frames written), resent (keep-alive
        # repeats), superseded (frames replaced by a newer one before they went out).
        self.stats = stats
        self._held: bytes | None = None  # the frame the hand should hold: the newest submitted
        self._pending = False  # the held frame has not been written yet
        self._last_write = -float("inf")
        self._error: BackendError | None = None
        self._stopping = False
        self._wake = threading.Condition()
        self._thread = threading.Thread(target=self._run, name="stock-link", daemon=True)
        self._thread.start()

    def submit(self, frame: bytes) -> None:
        with self._wake:
            self._raise_error()
            self.stats.superseded += int(self._pending)
            self._held, self._pending = frame, True
            if time.monotonic() - self._last_write >= self.min_interval_s:
                self._write_held(resend=False)
            self._wake.notify()  # the thread's next deadline moved either way

    def close(self) -> None:
        """Stop the thread (the frame in flight, if any, is written first)."""
        with self._wake:
            self._stopping = True
            self._wake.notify()
        self._thread.join()

    def _raise_error(self) -> None:
        if self._error is not None:
            raise self._error

    def _write_held(self, *, resend: bool) -> None:
        # Called with the lock held: the thread and submit() never write at the same time.
        self._write(self._held)
        self._last_write = time.monotonic()
        self._pending = False
        if resend:
            self.stats.resent += 1
        else:
            self.stats.sent += 1

    def _next_due(self) -> float | None:
        if self._held is None:
            return None
        if self._pending:
            return self._last_write + self.min_interval_s
        return None if self.keepalive_s is None else self._last_write + self.keepalive_s

    def _run(self) -> None:
        with self._wake:
            while not self._stopping and self._error is None:
                due = self._next_due()
                wait = None if due is None else due - time.monotonic()
                if wait is None or wait > 0:
                    self._wake.wait(wait)
                    continue
                try:
                    self._write_held(resend=not self._pending)
                except BackendError as error:
                    self._error = error
            if self._stopping and self._pending and self._error is None:
                time.sleep(max(0.0, self._last_write + self.min_interval_s - time.monotonic()))
                try:
                    self._write_held(resend=False)
                except BackendError as error:
                    self._error = error
