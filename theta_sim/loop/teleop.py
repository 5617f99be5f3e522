"""The THETA loop (paper, Sec. III): camera triplet -> segmentation -> HSV -> 9-channel tensor -> classifier
(onnxruntime) -> smoothing -> the actuator interface -> any Hand backend.

Frames are never queued: the loop takes the newest triplet a source has when it is ready for one (webcams keep only
their newest frame; the real-time sim source skips the frames it was too slow for). A prediction that is not finite
never reaches the hand; a source that fails leaves the hand in its safe pose; so does Ctrl-C, with the recording
complete.
"""

from __future__ import annotations

import sys
import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from theta_sim.actuation.hand import Hand
from theta_sim.loop.one_euro import OneEuroConfig, OneEuroFilter
from theta_sim.loop.sequence import SequenceRecorder
from theta_sim.loop.sources import FrameSource, SourceError

STAGES = ("capture", "perception", "smoothing", "send")


@dataclass
class LoopSummary:
    frames: int = 0  # triplets turned into commands
    skipped: int = 0  # triplets the source dropped because the loop was busy (or too skewed)
    rejected: int = 0  # predictions that were not finite: the hand held its pose
    wall_s: float = 0.0
    stage_s: dict[str, list[float]] = field(default_factory=lambda: {stage: [] for stage in STAGES})
    errors_deg: list[np.ndarray] = field(default_factory=list)  # |prediction - truth| per frame, where known
    reached_errors_deg: list[np.ndarray] = field(default_factory=list)  # |hand's pose - truth| after settling
    stopped_by: str = "end of source"

    @property
    def loop_hz(self) -> float:
        return self.frames / self.wall_s if self.wall_s > 0 else 0.0

    def median_ms(self, stage: str) -> float:
        values = self.stage_s[stage]
        return float(np.median(values)) * 1000 if values else 0.0

    @property
    def mae_deg(self) -> float | None:
        return float(np.mean(self.errors_deg)) if self.errors_deg else None

    @property
    def reached_mae_deg(self) -> float | None:
        return float(np.mean(self.reached_errors_deg)) if self.reached_errors_deg else None

    def as_dict(self) -> dict:
        return {
            "frames": self.frames, "skipped": self.skipped, "rejected": self.rejected,
            "loop_hz": round(self.loop_hz, 2),
            "stage_ms": {stage: round(self.median_ms(stage), 2) for stage in STAGES},
            "mae_deg": None if self.mae_deg is None else round(self.mae_deg, 3),
            "reached_mae_deg": None if self.reached_mae_deg is None else round(self.reached_mae_deg, 3),
            "stopped_by": self.stopped_by,
        }

    def report(self) -> str:
        stages = ", ".join(f"{stage} {self.median_ms(stage):.1f} ms" for stage in STAGES)
        lines = [f"{self.frames} frames in {self.wall_s:.1f} s: {self.loop_hz:.1f} Hz "
                 f"({self.skipped} skipped, {self.rejected} rejected); stopped by {self.stopped_by}",
                 f"median per stage: {stages}"]
        if self.mae_deg is not None:
            lines.append(f"prediction error against the performed angles: MAE {self.mae_deg:.2f} deg")
        if self.reached_mae_deg is not None:
            lines.append(f"hand's pose against the performed angles: MAE {self.reached_mae_deg:.2f} deg")
        return "\n".join(lines)


def run_teleop(source: FrameSource, predict: Callable[[dict], np.ndarray], hand: Hand, *,
               smoothing: OneEuroConfig | None = OneEuroConfig(), record: SequenceRecorder | None = None,
               max_frames: int | None = None, status: Callable[[str], None] | None = None) -> LoopSummary:
    """Runs until the source ends, ``max_frames`` commands, a failure or Ctrl-C; the hand is left in its safe pose
    whenever the loop stops for any reason but the source's end. ``predict`` maps a triplet's views to 15 angles
    (``Policy.predict(...).angles``). On a simulated hand each frame settles for one frame period of simulated time,
    so the twin keeps pace with the cameras."""
    summary = LoopSummary()
    smoother = OneEuroFilter(smoothing) if smoothing is not None else None
    began = time.perf_counter()
    frame_period = 1.0 / source.fps
    try:
        while True:
            if max_frames is not None and summary.frames >= max_frames:
                summary.stopped_by = f"the frame limit ({max_frames})"
                break
            t0 = time.perf_counter()
            triplet = source.read()
            if triplet is None:
                break
            t1 = time.perf_counter()
            angles = np.asarray(predict(triplet.views), dtype=float)
            t2 = time.perf_counter()
            if angles.shape != (15,) or not np.all(np.isfinite(angles)):
                summary.rejected += 1  # never reaches a backend: the hand holds what it has
                continue
            if smoother is not None:
                angles = smoother(triplet.time, angles)
            t3 = time.perf_counter()
            hand.send(angles)
            t4 = time.perf_counter()
            for stage, seconds in zip(STAGES, (t1 - t0, t2 - t1, t3 - t2, t4 - t3)):
                summary.stage_s[stage].append(seconds)
            if record is not None:
                record.add(triplet.time, angles)
            if hand.clock == "simulated":
                hand.settle(frame_period)
            if triplet.truth is not None:
                summary.errors_deg.append(np.abs(angles - triplet.truth))
                if hand.reports_pose:
                    summary.reached_errors_deg.append(np.abs(hand.read() - triplet.truth))
            summary.frames += 1
            if status is not None and summary.frames % 10 == 0:
                summary.wall_s = time.perf_counter() - began
                status(f"{summary.frames} frames, {summary.loop_hz:.1f} Hz, perception "
                       f"{summary.median_ms('perception'):.0f} ms")
    except SourceError as error:
        summary.stopped_by = f"source failure: {error}"
        hand.slack()  # never stale predictions: the safe pose
    except KeyboardInterrupt:
        summary.stopped_by = "Ctrl-C"
        hand.slack()
    finally:
        summary.wall_s = time.perf_counter() - began
        summary.skipped = source.skipped
        if record is not None:
            record.close()
    return summary


def status_line(message: str) -> None:
    """A status line rewritten in place on a terminal."""
    sys.stderr.write(f"\r{message}\033[K")
    sys.stderr.flush()
