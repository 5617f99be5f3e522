"""THETA's gesture table (``gesture_angles.csv``): loading, strict validation, look-up and the paper's jitter.

Every gesture is 15 interior angles in degrees (180 = straight, 90 = right angle) in ``JOINT_NAMES`` order.
The loader maps columns by name, so a file may order its columns freely, and it rejects anything it would
otherwise have to guess about; every error names the file, the 1-based line and the column.
"""

from __future__ import annotations

import csv
import math
import re
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from theta_sim.errors import CommandError, GestureFileError
from theta_sim.joints import JOINT_NAMES, MAX_INTERIOR_DEG, MIN_INTERIOR_DEG, NUM_JOINTS

# The 40 gestures shipped with theta-sim. The paper lists its 40 gestures only by example: its Table I gives the index
# MCP and PIP of ids 1-3 (Closed Fist 90/90, Open Palm 180/180, Number One 180/180). Every other value here, and
# gestures 4-40, were chosen by theta-sim to cover the joint space; they are not the paper's measured table.
GESTURE_CSV: Path = Path(__file__).resolve().parent / "data" / "gesture_angles.csv"

ID_COLUMN = "gesture_id"
NAME_COLUMN = "gesture_name"
COLUMNS: tuple[str, ...] = (ID_COLUMN, NAME_COLUMN, *JOINT_NAMES)

_POSITIVE_INT = re.compile(r"[0-9]+")  # ASCII digits only: int() would also take '+3', ' 3', '٣' or '1_0'


def _name_key(name: str) -> str:
    """Look-up key: case, spaces, '_' and '-' do not matter, so 'closed_fist' finds 'Closed Fist'."""
    return " ".join(re.split(r"[\s_\-]+", name.strip().casefold())).strip()


@dataclass(frozen=True)
class Gesture:
    """One row of the gesture table: an id, a name and 15 interior angles (degrees, ``JOINT_NAMES`` order)."""

    gesture_id: int
    name: str
    angles: tuple[float, ...]

    def __post_init__(self) -> None:
        # Store plain floats so equality and hashing do not depend on what the caller passed in.
        angles = tuple(float(a) for a in self.angles)
        if len(angles) != NUM_JOINTS:
            raise CommandError(f"gesture {self.name!r} has {len(angles)} angles; expected {NUM_JOINTS}")
        object.__setattr__(self, "angles", angles)

    def as_dict(self) -> dict[str, float]:
        """Angles keyed by joint name."""
        return dict(zip(JOINT_NAMES, self.angles))

    @property
    def array(self) -> np.ndarray:
        """A fresh (15,) float array, so callers may modify it without touching the gesture."""
        return np.array(self.angles, dtype=float)


def _fail(file: str, line: int, column: str | None, message: str) -> GestureFileError:
    where = f"{file}, row {line}" + (f", column {column!r}" if column is not None else "")
    return GestureFileError(f"{where}: {message}")


def _check_header(file: str, header: list[str]) -> dict[str, int]:
    """Column name -> cell index; a header with missing, extra or repeated columns is an error."""
    names = [cell.strip() for cell in header]
    index: dict[str, int] = {}
    for i, name in enumerate(names):
        if name in index:
            raise _fail(file, 1, name, "column appears twice in the header")
        index[name] = i
    extra = [n for n in names if n not in COLUMNS]
    if extra:
        raise _fail(
            file, 1, extra[0],
            f"unexpected column(s) {', '.join(map(repr, extra))}; expected exactly: {', '.join(COLUMNS)}",
        )
    missing = [c for c in COLUMNS if c not in index]
    if missing:
        raise _fail(file, 1, missing[0], f"header lacks column(s): {', '.join(missing)}")
    return index


def _parse_angle(file: str, line: int, column: str, cell: str) -> float:
    try:
        value = float(cell)
    except ValueError:
        raise _fail(file, line, column, f"{cell!r} is not a number") from None
    if not math.isfinite(value):
        raise _fail(file, line, column, f"{cell!r} is not a finite number")
    if not MIN_INTERIOR_DEG <= value <= MAX_INTERIOR_DEG:
        raise _fail(
            file, line, column,
            f"{cell!r} is outside [{MIN_INTERIOR_DEG:g}, {MAX_INTERIOR_DEG:g}] interior degrees",
        )
    return value


def load_gestures(path: str | Path | None = None) -> tuple[Gesture, ...]:
    """Read and strictly validate a gesture CSV (default: the shipped :data:`GESTURE_CSV`), in file order.

    Raises :class:`GestureFileError` naming the file, the row (1-based line) and the column of the first problem.
    """
    path = GESTURE_CSV if path is None else Path(path)
    file = path.name  # the error names the file as people know it, e.g. "gesture_angles.csv, row 5, ..."
    try:
        # utf-8-sig: a spreadsheet's byte-order mark would otherwise glue itself onto 'gesture_id'.
        with path.open(newline="", encoding="utf-8-sig") as fh:
            reader = csv.reader(fh)
            # line_num counts physical lines, so blank lines skipped below do not shift the row numbers.
            numbered = [(reader.line_num, row) for row in reader]
    except FileNotFoundError:
        raise GestureFileError(f"{file}: gesture file not found at {path}") from None
    except (OSError, UnicodeDecodeError, csv.Error) as exc:
        raise GestureFileError(f"{file}: cannot be read as a UTF-8 CSV file ({exc})") from None

    # Blank lines carry nothing; skipping them keeps a trailing empty line from failing a whole file.
    numbered = [(line, row) for line, row in numbered if any(cell.strip() for cell in row)]
    if not numbered:
        raise GestureFileError(f"{file}: file is empty; expected a header row: {', '.join(COLUMNS)}")
    header_line, header = numbered[0]
    if header_line != 1:
        raise _fail(file, header_line, None, "the header must be on the first line")
    index = _check_header(file, header)
    if len(numbered) == 1:
        raise GestureFileError(f"{file}: has a header but no gestures")

    gestures: list[Gesture] = []
    id_lines: dict[int, int] = {}
    name_lines: dict[str, int] = {}
    for line, row in numbered[1:]:
        if len(row) != len(header):
            # Name the column where the row and the header part ways, so the gap can be found.
            column = header[len(row)].strip() if len(row) < len(header) else header[-1].strip()
            place = f"column {column!r} and after are missing" if len(row) < len(header) else (
                f"extra cell(s) after column {column!r}")
            raise _fail(file, line, None, f"has {len(row)} cells but the header has {len(header)}; {place}")
        cells = {name: row[i].strip() for name, i in index.items()}

        raw_id = cells[ID_COLUMN]
        if not _POSITIVE_INT.fullmatch(raw_id) or int(raw_id) < 1:
            raise _fail(file, line, ID_COLUMN, f"{raw_id!r} is not a positive integer")
        gesture_id = int(raw_id)
        if gesture_id in id_lines:
            raise _fail(file, line, ID_COLUMN, f"duplicate id {gesture_id} (first on row {id_lines[gesture_id]})")
        id_lines[gesture_id] = line

        name = cells[NAME_COLUMN]
        key = _name_key(name)
        if not key:
            raise _fail(file, line, NAME_COLUMN, "the name is empty")
        if _POSITIVE_INT.fullmatch(key):
            # find_gesture reads a bare number as an id, so such a name could never be looked up by name.
            raise _fail(file, line, NAME_COLUMN, f"{name!r} is a bare number; names must contain a letter")
        if key in name_lines:
            raise _fail(file, line, NAME_COLUMN, f"duplicate name {name!r} (first on row {name_lines[key]})")
        name_lines[key] = line

        angles = tuple(_parse_angle(file, line, joint, cells[joint]) for joint in JOINT_NAMES)
        gestures.append(Gesture(gesture_id, name, angles))
    return tuple(gestures)


def find_gesture(gestures: Iterable[Gesture], name: str) -> Gesture:
    """The gesture called ``name`` (case, spaces, '_' and '-' ignored) or with id ``name`` (e.g. "3").

    Raises :class:`CommandError` listing the valid names when nothing matches.
    """
    gestures = tuple(gestures)
    key = _name_key(name)
    if _POSITIVE_INT.fullmatch(key):
        matches = [g for g in gestures if g.gesture_id == int(key)]
    else:
        matches = [g for g in gestures if _name_key(g.name) == key]
    if matches:
        return matches[0]
    valid = ", ".join(f"{g.gesture_id} {g.name}" for g in gestures)
    raise CommandError(f"unknown gesture {name!r}; valid gestures: {valid}")


# The paper's capture jitter (Sec. III-B): each angle of a recorded gesture within +-5 deg of the table's.
JITTER_DEG = 5.0


def jitter_band(
    angles: Sequence[float] | np.ndarray, amplitude_deg: float = JITTER_DEG
) -> tuple[np.ndarray, np.ndarray]:
    """Where ``jitter_angles`` draws each angle from: [angle - amplitude, angle + amplitude], cut to [90, 180]."""
    values = np.asarray(angles, dtype=float)
    return (np.clip(values - amplitude_deg, MIN_INTERIOR_DEG, MAX_INTERIOR_DEG),
            np.clip(values + amplitude_deg, MIN_INTERIOR_DEG, MAX_INTERIOR_DEG))


def jitter_angles(
    angles: Sequence[float] | np.ndarray, rng: np.random.Generator, amplitude_deg: float = JITTER_DEG
) -> np.ndarray:
    """The paper's capture jitter: add uniform noise in [-amplitude, +amplitude] degrees to every angle.

    The band is cut to [90, 180] because the twin's joints cannot leave that range, and the sample is uniform over
    what is left: a fist's 90 deg becomes uniform on 90..95, not 85..95 with half the samples piled on 90 (which a
    plain clip would do, skewing the angle bins). Works on any array shape.
    """
    values = np.asarray(angles, dtype=float)
    if not math.isfinite(amplitude_deg) or amplitude_deg < 0:
        raise CommandError(f"jitter amplitude must be a finite number >= 0 degrees, got {amplitude_deg!r}")
    if not np.all(np.isfinite(values)):
        raise CommandError("cannot jitter angles that contain NaN or infinity")
    return rng.uniform(*jitter_band(values, amplitude_deg))
