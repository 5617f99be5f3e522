"""Pose-sequence files: a CSV of time ``t`` (seconds, increasing) and the 15 joint angles (interior degrees, named
columns in JOINT_NAMES order). The sim source plays one; ``teleop --record`` writes one; ``replay`` plays one back.

    t,thumb_mcp,thumb_pip,...,pinky_dip
    0.000,180.0,...,180.0
"""

from __future__ import annotations

import csv
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from theta_sim.errors import ThetaSimError
from theta_sim.joints import JOINT_NAMES, MAX_INTERIOR_DEG, MIN_INTERIOR_DEG

HEADER = ("t", *JOINT_NAMES)


class SequenceError(ThetaSimError, ValueError):
    """A malformed pose-sequence file; the message names the file, row and column."""


@dataclass(frozen=True)
class PoseSequence:
    times: np.ndarray  # (N,) seconds, strictly increasing
    angles: np.ndarray  # (N, 15) interior degrees, JOINT_NAMES order

    def __post_init__(self) -> None:
        if self.times.ndim != 1 or len(self.times) == 0 or self.angles.shape != (len(self.times), len(JOINT_NAMES)):
            raise SequenceError(f"a pose sequence needs N times and N x 15 angles, got {self.times.shape} and "
                                f"{self.angles.shape}")
        if np.any(np.diff(self.times) <= 0):
            raise SequenceError("a pose sequence's times must increase")

    @property
    def duration(self) -> float:
        return float(self.times[-1] - self.times[0])

    def at(self, t: float) -> np.ndarray:
        """The 15 angles at time ``t``, linearly between the rows (held at the ends)."""
        return np.array([np.interp(t, self.times, column) for column in self.angles.T])


def read_sequence(path: str | Path) -> PoseSequence:
    path = Path(path)
    try:
        with path.open(newline="") as handle:
            rows = list(csv.reader(handle))
    except OSError as error:
        raise SequenceError(f"{path}: cannot read the pose sequence: {error.strerror}") from None
    if not rows or tuple(cell.strip() for cell in rows[0]) != HEADER:
        raise SequenceError(f"{path}: the header must be {','.join(HEADER)}")
    times, angles = [], []
    for number, row in enumerate(rows[1:], start=2):
        if not row:
            continue
        if len(row) != len(HEADER):
            raise SequenceError(f"{path}, row {number}: {len(row)} columns, expected {len(HEADER)}")
        values = []
        for column, cell in zip(HEADER, row):
            try:
                value = float(cell)
            except ValueError:
                raise SequenceError(f"{path}, row {number}, column {column}: {cell!r} is not a number") from None
            if not math.isfinite(value):
                raise SequenceError(f"{path}, row {number}, column {column}: {cell!r} is not a finite number")
            if column != "t" and not MIN_INTERIOR_DEG <= value <= MAX_INTERIOR_DEG:
                raise SequenceError(f"{path}, row {number}, column {column}: {value:g} deg is outside "
                                    f"[{MIN_INTERIOR_DEG:g}, {MAX_INTERIOR_DEG:g}]")
            values.append(value)
        if times and values[0] <= times[-1]:
            raise SequenceError(f"{path}, row {number}: t = {values[0]:g} does not come after {times[-1]:g}")
        times.append(values[0])
        angles.append(values[1:])
    if not times:
        raise SequenceError(f"{path}: no rows")
    return PoseSequence(np.array(times), np.array(angles))


class SequenceRecorder:
    """Appends one row per command and flushes it, so a run stopped at any moment leaves a complete file."""

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._handle = self.path.open("w", newline="")
        self._writer = csv.writer(self._handle)
        self._writer.writerow(HEADER)
        self._handle.flush()
        self._last_t = -math.inf
        self.rows = 0

    def add(self, t: float, angles: np.ndarray) -> None:
        if t <= self._last_t:  # two commands in the same clock tick: keep the file's times increasing
            t = self._last_t + 1e-6
        self._writer.writerow([f"{t:.6f}", *(f"{float(a):.3f}" for a in angles)])
        self._handle.flush()
        self._last_t, self.rows = t, self.rows + 1

    def close(self) -> None:
        if not self._handle.closed:
            self._handle.close()

    def __enter__(self) -> SequenceRecorder:
        return self

    def __exit__(self, *exc_info) -> None:
        self.close()


def gesture_sequence(gestures, hold_s: float = 1.0, move_s: float = 0.5) -> PoseSequence:
    """A scripted sequence: each gesture held ``hold_s``, ``move_s`` of straight-line transition between them."""
    times, angles, t = [], [], 0.0
    for gesture in gestures:
        for offset in (0.0, hold_s):
            times.append(t + offset)
            angles.append(list(gesture.angles))
        t += hold_s + move_s
    return PoseSequence(np.array(times), np.clip(np.array(angles), MIN_INTERIOR_DEG, MAX_INTERIOR_DEG))
