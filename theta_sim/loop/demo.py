"""``theta-sim demo``: the whole loop with no hardware, to watch. The operator hand performs a scripted gesture tour
in the simulated rig, the shipped policy estimates its angles from the three cameras, and the DexHand twin follows.

Writes into the output folder:
- ``demo.mp4``: per frame the three camera views, the twin, and traces of three joints (performed and predicted);
- ``angles.png``: performed, predicted and reached angles of all 15 joints over the tour;
- ``report.json``: frames, loop_hz (perception, smoothing and send; the rig's rendering is the cameras' stand-in and
  not counted), MAE of the predictions against the performed angles, and of the twin's pose against the performed
  angles and against the target its mechanism can reach (the PIP/DIP coupling), per joint too.
"""

from __future__ import annotations

import json
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from theta_sim.files import write_atomic
from theta_sim.joints import JOINT_NAMES
from theta_sim.loop.one_euro import OneEuroConfig, OneEuroFilter
from theta_sim.loop.replay import Mp4Writer
from theta_sim.loop.sequence import PoseSequence

TRACE_JOINTS = ("index_pip", "middle_mcp", "thumb_mcp")
COLOURS = {"performed": (40, 40, 40), "predicted": (200, 60, 60), "reached": (40, 140, 40)}  # RGB


@dataclass
class DemoRecord:
    performed: list[np.ndarray] = field(default_factory=list)
    predicted: list[np.ndarray] = field(default_factory=list)
    reached: list[np.ndarray] = field(default_factory=list)
    reachable: list[np.ndarray] = field(default_factory=list)  # what the twin's mechanism settles at for the command
    loop_s: list[float] = field(default_factory=list)


def _trace_panel(record: DemoRecord, width: int, height: int, frames: int) -> np.ndarray:
    """Performed (dark) and predicted (red) angle of TRACE_JOINTS so far, one strip each, 90..180 deg."""
    import cv2

    panel = np.full((height, width, 3), 255, np.uint8)
    strip = height // len(TRACE_JOINTS)
    for row, joint in enumerate(TRACE_JOINTS):
        j = JOINT_NAMES.index(joint)
        top = row * strip
        cv2.putText(panel, joint, (4, top + 14), cv2.FONT_HERSHEY_SIMPLEX, 0.4, (0, 0, 0), 1, cv2.LINE_AA)
        for series, colour in (("performed", COLOURS["performed"]), ("predicted", COLOURS["predicted"])):
            values = [v[j] for v in getattr(record, series)]
            points = [(int(k * (width - 1) / max(frames - 1, 1)),
                       top + strip - 4 - int((min(max(v, 90.0), 180.0) - 90.0) / 90.0 * (strip - 20)))
                      for k, v in enumerate(values)]
            for a, b in zip(points, points[1:]):
                cv2.line(panel, a, b, colour, 1, cv2.LINE_AA)
        cv2.line(panel, (0, top + strip - 1), (width, top + strip - 1), (200, 200, 200), 1)
    return panel


def _angles_png(record: DemoRecord, path: Path, fps: float) -> None:
    """15 panels (one per joint, five digits by three joints): performed, predicted and reached over time."""
    import cv2

    from theta_sim.render.sheets import grid, write_png

    width, height = 300, 140
    tiles = []
    for j, joint in enumerate(JOINT_NAMES):
        tile = np.full((height, width, 3), 255, np.uint8)
        cv2.putText(tile, joint, (6, 16), cv2.FONT_HERSHEY_SIMPLEX, 0.45, (0, 0, 0), 1, cv2.LINE_AA)
        for series, colour in COLOURS.items():
            values = [v[j] for v in getattr(record, series)]
            points = [(10 + int(k * (width - 20) / max(len(values) - 1, 1)),
                       height - 10 - int((min(max(v, 90.0), 180.0) - 90.0) / 90.0 * (height - 40)))
                      for k, v in enumerate(values)]
            for a, b in zip(points, points[1:]):
                cv2.line(tile, a, b, colour, 1, cv2.LINE_AA)
        cv2.rectangle(tile, (10, 30), (width - 10, height - 10), (200, 200, 200), 1)
        tiles.append(tile)
    sheet = grid(tiles, 3)
    legend = np.full((30, sheet.shape[1], 3), 255, np.uint8)
    x = 10
    for series, colour in COLOURS.items():
        cv2.line(legend, (x, 15), (x + 30, 15), colour, 2)
        cv2.putText(legend, series, (x + 36, 20), cv2.FONT_HERSHEY_SIMPLEX, 0.5, (0, 0, 0), 1, cv2.LINE_AA)
        x += 160
    seconds = len(record.performed) / fps
    cv2.putText(legend, f"{seconds:.1f} s, 90-180 deg per panel", (x + 20, 20), cv2.FONT_HERSHEY_SIMPLEX, 0.5,
                (0, 0, 0), 1, cv2.LINE_AA)
    write_png(path, np.vstack([legend, sheet]))


def _mae(a: list[np.ndarray], b: list[np.ndarray]) -> tuple[float, dict[str, float]]:
    errors = np.abs(np.array(a) - np.array(b))
    return round(float(errors.mean()), 3), {n: round(float(e), 3) for n, e in zip(JOINT_NAMES, errors.mean(axis=0))}


def run_demo(out: Path, tour: PoseSequence, predict, *, fps: float = 15.0, size: tuple[int, int] = (320, 240),
             frames: int | None = None, progress: bool = True) -> dict:
    from theta_sim.actuation.sim import SimHand
    from theta_sim.loop.sources import SimSource
    from theta_sim.render.sheets import side_by_side
    from theta_sim.render.views import ThreeViewRenderer
    from theta_sim.twin.retarget import PinchRetarget

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    record = DemoRecord()
    smoother = OneEuroFilter(OneEuroConfig())
    writer = Mp4Writer(out / "demo.mp4", fps)
    with SimSource(tour, size=size, fps=fps) as source, SimHand() as hand, \
            ThreeViewRenderer(hand.model, *size) as twin_camera:
        hand.retarget = PinchRetarget()  # as teleop's default: the operator's pinches close on the DexHand
        total = source.frames if frames is None else min(frames, source.frames)
        bar = None
        if progress:
            from tqdm import tqdm

            bar = tqdm(total=total, unit="frame", desc="demo")
        try:
            for _ in range(total):
                triplet = source.read()
                began = time.perf_counter()
                angles = smoother(triplet.time, np.asarray(predict(triplet.views), dtype=float))
                sent = hand.send(angles)
                record.loop_s.append(time.perf_counter() - began)
                hand.settle(1.0 / fps)
                record.performed.append(triplet.truth)
                record.predicted.append(angles)
                record.reached.append(hand.read())
                record.reachable.append(sent.joints)
                cameras = side_by_side(triplet.views, f"operator, t = {triplet.time:5.2f} s")
                twin = twin_camera.render_camera(hand.data, "left")  # flexion shows best from the side
                panel = _trace_panel(record, cameras.shape[1] - twin.shape[1], twin.shape[0], total)
                bottom = side_by_side({"DexHand twin (left camera)": twin}, None)
                panel = np.vstack([panel, np.full((bottom.shape[0] - panel.shape[0], panel.shape[1], 3), 255,
                                                  np.uint8)])
                writer.add(np.vstack([cameras, np.hstack([bottom, panel])]))
                if bar is not None:
                    bar.update()
        finally:
            writer.close()
            if bar is not None:
                bar.close()
    _angles_png(record, out / "angles.png", fps)
    prediction, per_joint_prediction = _mae(record.predicted, record.performed)
    reached, per_joint_reached = _mae(record.reached, record.performed)
    reachable, _ = _mae(record.reached, record.reachable)
    report = {
        "frames": len(record.performed),
        "loop_hz": round(1.0 / float(np.median(record.loop_s)), 2),
        "mae_deg": {"predicted_vs_performed": prediction, "reached_vs_performed": reached,
                    "reached_vs_reachable_target": reachable},
        "per_joint_mae_deg": {"predicted_vs_performed": per_joint_prediction,
                              "reached_vs_performed": per_joint_reached},
        "fps": fps, "image_size": list(size),
        "files": {"video": "demo.mp4", "plot": "angles.png"},
    }
    write_atomic(out / "report.json", (json.dumps(report, indent=2) + "\n").encode())
    return report
