"""The one reader of ``labels.csv``: parse and validate every row by one set of rules.

``dataset check`` lists every problem it finds (:func:`read_labels`); ``ThetaDataset``, ``dataset preview`` and
``dataset merge`` refuse a table with any (:func:`load_labels`), naming the first. So a label that one tool
rejects, none accepts. Image files themselves are checked by :mod:`theta_sim.dataset.check`.
"""

from __future__ import annotations

import csv
import math
import re
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from theta_sim.dataset.layout import LABELS_CSV, MASK_COLUMNS, RANDOM_POSE_GESTURE_ID, REQUIRED_COLUMNS, VIEW_COLUMNS
from theta_sim.errors import ThetaSimError
from theta_sim.joints import JOINT_NAMES

# Labels are measured (real data, by protractor in the paper), reached (the twin) or posed (the operator) angles:
# the paper's +-5 deg jitter and a twin's soft joint stops let them pass the [90, 180] joint range a little, so only
# far-off values are broken cells. Binning puts the margin in the end bins (theta_sim.joints.angle_to_bin).
LABEL_RANGE_DEG = (80.0, 190.0)
_INTEGER = re.compile(r"[+-]?[0-9]+")


@dataclass(frozen=True)
class LabelRecord:
    """One row of labels.csv, parsed. Fields that failed to parse are None (the table's problems say why)."""

    line: int
    sample_id: str
    gesture_id: int | None
    gesture_name: str
    angles: np.ndarray | None  # (15,) float64, JOINT_NAMES order
    views: tuple[str, ...]  # VIEW_COLUMNS order, relative to the root
    masks: tuple[str, ...]  # MASK_COLUMNS order; "" where the row has none

    @property
    def where(self) -> str:
        return f"{LABELS_CSV} line {self.line} (sample {self.sample_id!r})" if self.sample_id \
            else f"{LABELS_CSV} line {self.line}"


@dataclass
class LabelTable:
    header: list[str] = field(default_factory=list)
    records: list[LabelRecord] = field(default_factory=list)
    problems: list[str] = field(default_factory=list)
    has_masks: bool = False  # the header carries the three mask columns


def _angle(where: str, column: str, cell: str, problems: list[str]) -> float | None:
    if not cell:
        problems.append(f"{where}: {column} is missing")
        return None
    try:
        value = float(cell)
    except ValueError:
        problems.append(f"{where}: {column} {cell!r} is not a number")
        return None
    if not math.isfinite(value):
        problems.append(f"{where}: {column} {cell!r} is not finite")
        return None
    if not LABEL_RANGE_DEG[0] <= value <= LABEL_RANGE_DEG[1]:
        problems.append(f"{where}: {column} {cell!r} is outside the plausible label range "
                        f"[{LABEL_RANGE_DEG[0]:g}, {LABEL_RANGE_DEG[1]:g}] interior degrees")
        return None
    return value


def _check_header(header: list[str], problems: list[str]) -> bool:
    duplicated = sorted(name for name, n in Counter(header).items() if n > 1)
    if duplicated:
        problems.append(f"{LABELS_CSV} header repeats columns: {', '.join(duplicated)}")
    missing = [name for name in REQUIRED_COLUMNS if name not in header]
    if missing:
        problems.append(f"{LABELS_CSV} header lacks required columns: {', '.join(missing)}")
    present_masks = [name for name in MASK_COLUMNS if name in header]
    if present_masks and len(present_masks) != len(MASK_COLUMNS):
        lacking = [name for name in MASK_COLUMNS if name not in header]
        problems.append(f"{LABELS_CSV} header has some mask columns but lacks {', '.join(lacking)} "
                        f"(give all three or none)")
    return len(present_masks) == len(MASK_COLUMNS)


def _record(line: int, cells: list[str], header: list[str], seen: dict[str, int], problems: list[str]) -> LabelRecord:
    row = dict(zip(header, cells + [""] * (len(header) - len(cells))))
    present = set(header)
    sample_id = row.get("sample_id", "").strip()
    where = f"{LABELS_CSV} line {line} (sample {sample_id!r})" if sample_id else f"{LABELS_CSV} line {line}"
    if len(cells) != len(header):
        problems.append(f"{where}: {len(cells)} cells, but the header has {len(header)}")
    if "sample_id" in present:
        if not sample_id:
            problems.append(f"{where}: sample_id is empty")
        elif sample_id in seen:
            problems.append(f"{where}: duplicate sample_id {sample_id!r} (first on line {seen[sample_id]})")
        else:
            seen[sample_id] = line
    gesture_id = None
    if "gesture_id" in present:
        cell = row["gesture_id"].strip()
        if _INTEGER.fullmatch(cell) and int(cell) >= 0:
            gesture_id = int(cell)
        else:
            problems.append(f"{where}: gesture_id {cell!r} is not an integer >= 0")
    gesture_name = row.get("gesture_name", "").strip()
    if "gesture_name" in present and not gesture_name:
        problems.append(f"{where}: gesture_name is empty")
    values = [_angle(where, name, row[name].strip(), problems) for name in JOINT_NAMES if name in present]
    angles = np.array(values, dtype=float) if len(values) == len(JOINT_NAMES) and None not in values else None
    views = tuple(row.get(name, "").strip() for name in VIEW_COLUMNS)
    for name, view in zip(VIEW_COLUMNS, views):
        if name in present and not view:  # masks may be empty cells (real data has none); every view is needed
            problems.append(f"{where}: {name} image path is empty")
    masks = tuple(row.get(name, "").strip() for name in MASK_COLUMNS)
    if any(masks) and not all(masks):
        problems.append(f"{where}: masks must be given for all three views or none")
    return LabelRecord(line, sample_id, gesture_id, gesture_name, angles, views, masks)


def read_labels(path: Path) -> LabelTable:
    """Every row of a labels.csv and every problem with it (an unreadable file is a problem, not an exception)."""
    table = LabelTable()
    try:
        with open(path, newline="", encoding="utf-8") as handle:
            reader = csv.reader(handle)
            header = next(reader, None)
            rows = [(reader.line_num, cells) for cells in reader if cells]  # blank lines carry no sample
    except (OSError, UnicodeDecodeError, csv.Error) as error:
        table.problems.append(f"{LABELS_CSV} cannot be read as CSV: {error}")
        return table
    if header is None:
        table.problems.append(f"{LABELS_CSV} is empty: no header")
        return table
    table.header = header
    table.has_masks = _check_header(header, table.problems)
    seen: dict[str, int] = {}
    table.records = [_record(line, cells, header, seen, table.problems) for line, cells in rows]
    return table


def load_labels(root: Path, csv_path: Path | None = None) -> LabelTable:
    """The labels of the dataset at ``root``, refused with the first problem when there is any."""
    root = Path(root)
    path = csv_path or root / LABELS_CSV
    if not path.is_file():
        raise ThetaSimError(f"dataset {root}: {path.name} is missing")
    table = read_labels(path)
    if table.problems:
        more = len(table.problems) - 1
        raise ThetaSimError(f"dataset {root}: {table.problems[0]}"
                            + (f" (and {more} more; `theta-sim dataset check {root}` lists them)" if more else ""))
    return table


def sample_kinds(records: list[LabelRecord]) -> dict[str, np.ndarray]:
    """Boolean masks over ``records`` for the two kinds of rendered sample the perception targets are set on:
    "gestures" (a gesture of the table, jittered) and "random poses" (RANDOM_POSE_GESTURE_ID). A record without a
    gesture id (real data) is neither."""
    ids = [record.gesture_id for record in records]
    return {"gestures": np.array([i not in (RANDOM_POSE_GESTURE_ID, None) for i in ids], bool),
            "random poses": np.array([i == RANDOM_POSE_GESTURE_ID for i in ids], bool)}
