"""Capturing a real dataset, as the paper collected its own (Sec. IV): each gesture of a table named in turn, the
operator poses it, and synchronised triplets from the three cameras are saved with the gesture's angles as labels,
in the dataset layout (docs/dataset.md), so real and synthetic roots mix in ``theta-sim train``.

Resumable: run the same command again and it continues where the last run stopped, gesture by gesture; labels.csv
is rewritten whole (atomically) after every triplet, so a run stopped at any moment leaves a valid dataset.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

import cv2

from theta_sim.dataset.labels import read_labels
from theta_sim.dataset.layout import GESTURES_CSV, IMAGE_DIR, LABELS_CSV, LabelRow, write_labels
from theta_sim.errors import ThetaSimError
from theta_sim.files import write_atomic
from theta_sim.gestures import Gesture
from theta_sim.loop.sources import FrameSource
from theta_sim.twin.cameras import CAMERA_NAMES


@dataclass(frozen=True)
class CaptureReport:
    captured: int  # triplets taken in this run
    total: int  # samples in the dataset now
    skipped_gestures: int  # already complete from an earlier run


def _sample_id(gesture: Gesture, k: int) -> str:
    return f"real-g{gesture.gesture_id:02d}-{k:04d}"


def _existing_rows(out: Path) -> list[LabelRow]:
    path = out / LABELS_CSV
    if not path.exists():
        return []
    table = read_labels(path)
    if table.problems:
        raise ThetaSimError(f"{path}: {table.problems[0]}; fix or move it before capturing into {out}")
    return [LabelRow(r.sample_id, r.gesture_id, r.gesture_name, tuple(float(a) for a in r.angles), r.views,
                     r.masks) for r in table.records]


def capture_dataset(source: FrameSource, gestures: Sequence[Gesture], frames_per_gesture: int, out: Path,
                    gesture_table: str, *, ready: Callable[[Gesture, int], None],
                    say: Callable[[str], None] = print) -> CaptureReport:
    """``ready(gesture, still_to_take)`` returns when the operator holds the gesture (the CLI waits for Enter)."""
    if frames_per_gesture < 1:
        raise ThetaSimError(f"frames per gesture must be at least 1, got {frames_per_gesture}")
    out = Path(out)
    rows = _existing_rows(out)
    taken = {}
    for row in rows:
        taken[row.gesture_id] = taken.get(row.gesture_id, 0) + 1
    write_atomic(out / GESTURES_CSV, gesture_table.encode())
    captured = skipped = 0
    for number, gesture in enumerate(gestures, start=1):
        done = taken.get(gesture.gesture_id, 0)
        if done >= frames_per_gesture:
            skipped += 1
            continue
        say(f"[{number}/{len(gestures)}] {gesture.gesture_id}. {gesture.name}: "
            f"{frames_per_gesture - done} triplets to take")
        ready(gesture, frames_per_gesture - done)
        for k in range(done, frames_per_gesture):
            triplet = source.read()
            if triplet is None:
                raise ThetaSimError("the cameras' recording ended before the capture did")
            sample_id = _sample_id(gesture, k)
            views = tuple(f"{IMAGE_DIR}/{sample_id}_{name}.png" for name in CAMERA_NAMES)
            for name, relative in zip(CAMERA_NAMES, views):
                ok, png = cv2.imencode(".png", cv2.cvtColor(triplet.views[name], cv2.COLOR_RGB2BGR))
                if not ok:
                    raise ThetaSimError(f"cannot encode the {name} view of {sample_id} as PNG")
                write_atomic(out / relative, png.tobytes())
            rows.append(LabelRow(sample_id, gesture.gesture_id, gesture.name, tuple(gesture.angles), views,
                                 ("",) * len(CAMERA_NAMES)))
            write_labels(out / LABELS_CSV, rows)  # after the images: a row never names a missing file
            captured += 1
    return CaptureReport(captured, len(rows), skipped)
