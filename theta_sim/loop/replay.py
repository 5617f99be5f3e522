"""Play a pose-sequence file on a hand: on the twin in simulated time (optionally rendered to an MP4), on hardware
in real time."""

from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from theta_sim.actuation.hand import Hand
from theta_sim.errors import CommandError
from theta_sim.loop.sequence import PoseSequence


@dataclass(frozen=True)
class ReplayReport:
    commands: int
    duration_s: float
    mae_deg: float | None  # reached against commanded, where the hand reports its pose
    video: Path | None


class Mp4Writer:
    """Frames (RGB uint8, all one size) to an MP4 file through OpenCV's FFmpeg backend."""

    def __init__(self, path: Path, fps: float) -> None:
        self.path, self.fps, self._writer = Path(path), fps, None

    def add(self, rgb: np.ndarray) -> None:
        import cv2

        if self._writer is None:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            height, width = rgb.shape[:2]
            self._writer = cv2.VideoWriter(str(self.path), cv2.VideoWriter_fourcc(*"mp4v"), self.fps, (width, height))
            if not self._writer.isOpened():
                raise CommandError(f"cannot write {self.path}: OpenCV has no MP4 encoder here")
        self._writer.write(cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR))

    def close(self) -> None:
        if self._writer is not None:
            self._writer.release()


def replay(sequence: PoseSequence, hand: Hand, *, fps: float = 30.0, video: Path | None = None,
           size: tuple[int, int] = (320, 240), operator: bool = False) -> ReplayReport:
    """Sends the sequence at ``fps`` (its angles between rows interpolated). A simulated hand settles one frame
    period after each command, so the replay takes simulated time only; a real one is paced by the wall clock.
    ``operator``: the video also shows the operator hand performing the sequence in the rig, above the twin (the
    source views, where the sequence is what the operator performed)."""
    if video is not None and hand.simulation() is None:
        raise CommandError(f"--video needs the simulated hand; backend {hand.backend!r} has no cameras")
    if operator and video is None:
        raise CommandError("--operator is for the video: give --video too")
    frames = int(sequence.duration * fps) + 1
    period = 1.0 / fps
    writer = renderer = source = None
    errors = []
    if video is not None:
        from theta_sim.render.sheets import side_by_side
        from theta_sim.render.views import ThreeViewRenderer

        writer = Mp4Writer(video, fps)
        renderer = ThreeViewRenderer(hand.simulation()[0], *size)
        if operator:
            from theta_sim.loop.sources import SimSource

            source = SimSource(sequence, size=size, fps=fps)
            source.open()
    started = time.monotonic()
    try:
        for k in range(frames):
            t = k * period
            if hand.clock == "wall":
                time.sleep(max(0.0, started + t - time.monotonic()))
            sent = hand.send(sequence.at(sequence.times[0] + t))
            if hand.clock == "simulated":
                hand.settle(period)
            if hand.reports_pose:
                errors.append(np.abs(hand.read() - sent.requested))
            if writer is not None:
                frame = side_by_side(renderer.render(hand.simulation()[1]), f"DexHand twin, t = {t:5.2f} s")
                if source is not None:
                    performed = source.read()
                    if performed is not None:
                        frame = np.vstack([side_by_side(performed.views, "operator"), frame])
                writer.add(frame)
    finally:
        if writer is not None:
            writer.close()
            renderer.close()
        if source is not None:
            source.close()
    return ReplayReport(frames, sequence.duration, float(np.mean(errors)) if errors else None, video)
