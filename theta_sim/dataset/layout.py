"""The on-disk layout of a THETA dataset, real or synthetic (documented in docs/dataset.md).

    DIR/labels.csv           one row per sample: LABEL_COLUMNS
    DIR/gesture_angles.csv   the gesture table the samples were drawn from (the paper's layout)
    DIR/manifest.json        how it was made: seed, arguments, versions, image size, counts (synthetic only)
    DIR/images/...           PNGs named in labels.csv by paths relative to DIR; masks optional (empty cell)
    DIR/keypoints.csv        optional: the 21 hand keypoints of each sample in 3-D and in every view
"""

from __future__ import annotations

import csv
import io
import json
from dataclasses import dataclass
from pathlib import Path

from theta_sim.errors import ThetaSimError
from theta_sim.files import write_atomic
from theta_sim.joints import JOINT_NAMES
from theta_sim.operator.layout import KEYPOINT_NAMES
from theta_sim.twin.cameras import CAMERA_NAMES

LABELS_CSV = "labels.csv"
GESTURES_CSV = "gesture_angles.csv"
MANIFEST_JSON = "manifest.json"
IMAGE_DIR = "images"

VIEW_COLUMNS: tuple[str, ...] = CAMERA_NAMES  # front, left, right: RGB PNGs
MASK_COLUMNS: tuple[str, ...] = tuple(f"{view}_mask" for view in CAMERA_NAMES)  # binary PNGs, 255 = hand
LABEL_COLUMNS: tuple[str, ...] = ("sample_id", "gesture_id", "gesture_name", *JOINT_NAMES, *VIEW_COLUMNS,
                                  *MASK_COLUMNS)
REQUIRED_COLUMNS: tuple[str, ...] = ("sample_id", "gesture_id", "gesture_name", *JOINT_NAMES, *VIEW_COLUMNS)  # masks optional
KEYPOINTS_CSV = "keypoints.csv"
# keypoints.csv: sample_id; each keypoint's x, y, z in the rig frame (m: origin at the rig centre, x towards the
# front camera, z up); then per view each keypoint's pixel u (right), v (down) and visible (1/0).
KEYPOINT_3D_COLUMNS: tuple[str, ...] = tuple(f"{k}_{axis}" for k in KEYPOINT_NAMES for axis in "xyz")
KEYPOINT_VIEW_COLUMNS: tuple[str, ...] = tuple(f"{view}_{k}_{field}" for view in CAMERA_NAMES for k in KEYPOINT_NAMES
                                               for field in ("u", "v", "visible"))
KEYPOINT_COLUMNS: tuple[str, ...] = ("sample_id", *KEYPOINT_3D_COLUMNS, *KEYPOINT_VIEW_COLUMNS)
RANDOM_POSE_GESTURE_ID = 0  # gesture_id of samples drawn from the continuous joint space, not from the table
RANDOM_POSE_NAME = "random pose"


@dataclass(frozen=True)
class LabelRow:
    sample_id: str
    gesture_id: int
    gesture_name: str
    angles: tuple[float, ...]  # 15 interior degrees, JOINT_NAMES order
    views: tuple[str, ...]  # relative paths, VIEW_COLUMNS order
    masks: tuple[str, ...]  # relative paths or "" where a dataset has no masks, MASK_COLUMNS order

    def cells(self) -> list[str]:
        return [self.sample_id, str(self.gesture_id), self.gesture_name, *(f"{a:.3f}" for a in self.angles),
                *self.views, *self.masks]


@dataclass(frozen=True)
class KeypointRow:
    sample_id: str
    points_rig: tuple[tuple[float, float, float], ...]  # 21 x 3, metres
    views: tuple[tuple[tuple[float, float, bool], ...], ...]  # per view (CAMERA_NAMES order), 21 x (u, v, visible)

    def cells(self) -> list[str]:
        cells = [self.sample_id, *(f"{c:.6f}" for point in self.points_rig for c in point)]
        for view in self.views:
            for u, v, visible in view:
                cells += [f"{u:.3f}", f"{v:.3f}", "1" if visible else "0"]
        return cells


def _csv_text(header: tuple[str, ...], rows) -> str:
    """A CSV file's text: the header, then each row's cells()."""
    buffer = io.StringIO()
    writer = csv.writer(buffer, lineterminator="\n")
    writer.writerow(header)
    writer.writerows(row.cells() for row in rows)
    return buffer.getvalue()


def keypoints_text(rows: list[KeypointRow]) -> str:
    return _csv_text(KEYPOINT_COLUMNS, rows)


def image_paths(sample_id: str) -> tuple[tuple[str, ...], tuple[str, ...]]:
    """Where a synthetic sample's three views and three masks go, relative to the dataset root."""
    views = tuple(f"{IMAGE_DIR}/{sample_id}_{view}.png" for view in VIEW_COLUMNS)
    masks = tuple(f"{IMAGE_DIR}/{sample_id}_{view}_mask.png" for view in VIEW_COLUMNS)
    return views, masks


def labels_text(rows: list[LabelRow]) -> str:
    return _csv_text(LABEL_COLUMNS, rows)


def write_labels(path: Path, rows: list[LabelRow]) -> Path:
    return write_atomic(path, labels_text(rows).encode())


def read_label_dicts(path: Path) -> list[dict[str, str]]:
    """Rows of a labels.csv as dicts keyed by column (no validation: see theta_sim.dataset.check)."""
    with open(path, newline="") as handle:
        return list(csv.DictReader(handle))


def _keypoint_rows(root: Path) -> tuple[Path, list[list[str]]]:
    """``root``'s keypoints.csv and its rows of cells (header checked): one clear error for a missing file or a
    foreign header."""
    path = Path(root) / KEYPOINTS_CSV
    try:
        with open(path, newline="") as handle:
            reader = csv.reader(handle)
            header = next(reader, None)
            rows = [cells for cells in reader if cells]
    except OSError as error:
        raise ThetaSimError(f"{path}: no keypoints to read ({error.strerror}); only operator-hand renders "
                            f"have them") from None
    if header is None or tuple(header) != KEYPOINT_COLUMNS:
        raise ThetaSimError(f"{path}: the header is not the keypoint columns of docs/dataset.md")
    return path, rows


def _short_row(path: Path, line: int, cells: list[str]) -> ThetaSimError:
    return ThetaSimError(f"{path} line {line}: {len(cells)} cells, the header has {len(KEYPOINT_COLUMNS)}")


def read_keypoints_rig(root: Path) -> dict[str, tuple[tuple[float, float, float], ...]]:
    """Each sample's 21 keypoints in the rig frame (metres, KEYPOINT_NAMES order) from ``root``'s keypoints.csv,
    by sample id. A missing file, a foreign header or a cell that is not a number is one clear error."""
    path, rows = _keypoint_rows(root)
    points = {}
    for line, cells in enumerate(rows, start=2):
        try:
            values = [float(cell) for cell in cells[1:1 + len(KEYPOINT_3D_COLUMNS)]]
        except ValueError:
            raise ThetaSimError(f"{path} line {line}: a 3-D keypoint cell is not a number") from None
        if len(values) != len(KEYPOINT_3D_COLUMNS):
            raise _short_row(path, line, cells)
        points[cells[0]] = tuple(tuple(values[i:i + 3]) for i in range(0, len(values), 3))
    return points


def read_keypoint_visibility(root: Path) -> dict[str, dict[str, dict[str, bool]]]:
    """Per sample id, per view (CAMERA_NAMES), per keypoint (KEYPOINT_NAMES): whether the renderer found it
    unoccluded in that view, from ``root``'s keypoints.csv."""
    return {cells[0]: {view: {k: cells[_COLUMN[f"{view}_{k}_visible"]] == "1" for k in KEYPOINT_NAMES}
                       for view in CAMERA_NAMES}
            for _, _, cells in _whole_rows(root)}


def read_keypoint_pixels(root: Path) -> dict[str, list[list[tuple[float, float]]]]:
    """Per sample id, per view (CAMERA_NAMES), each keypoint's pixel (u right, v down; KEYPOINT_NAMES order) in
    that view's image, from ``root``'s keypoints.csv, hidden or not."""
    pixels = {}
    for path, line, cells in _whole_rows(root):
        try:
            pixels[cells[0]] = [[(float(cells[_COLUMN[f"{view}_{k}_u"]]), float(cells[_COLUMN[f"{view}_{k}_v"]]))
                                 for k in KEYPOINT_NAMES] for view in CAMERA_NAMES]
        except ValueError:
            raise ThetaSimError(f"{path} line {line}: a keypoint's pixel cell is not a number") from None
    return pixels


_COLUMN = {name: i for i, name in enumerate(KEYPOINT_COLUMNS)}  # keypoints.csv's column index by name


def _whole_rows(root: Path):
    """(path, line number, cells) for each row of ``root``'s keypoints.csv, every one as long as the header."""
    path, rows = _keypoint_rows(root)
    for line, cells in enumerate(rows, start=2):
        if len(cells) != len(KEYPOINT_COLUMNS):
            raise _short_row(path, line, cells)
        yield path, line, cells


def write_manifest(path: Path, manifest: dict) -> Path:
    return write_atomic(path, (json.dumps(manifest, indent=2, sort_keys=True) + "\n").encode())
