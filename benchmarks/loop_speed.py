"""The teleoperation loop's rate and per-stage latency on 2 CPU threads: the simulated rig (nominal scene, 640x480
views, the webcams' size) performing a gesture tour, the shipped policy, the One Euro filter, the twin as backend.

The sim source's own rendering is the stand-in for a camera and is reported apart: the loop's rate is counted
without it (what the loop would reach behind real cameras). Glass-to-command latency is the time from a frame in
hand to its command sent (perception, smoothing, send). Baseline in the same run: ``Policy.predict`` alone on the
same frames, so the ratio shows what the loop adds. Run: ``.venv/bin/python benchmarks/loop_speed.py``; writes its
section of docs/benchmarks.md.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

from report import BENCHMARKS_MD, machine_line, write_section  # noqa: E402

from theta_sim.actuation.registry import create_hand  # noqa: E402
from theta_sim.gestures import find_gesture, load_gestures  # noqa: E402
from theta_sim.loop.command import DEFAULT_TOUR  # noqa: E402
from theta_sim.loop.sequence import gesture_sequence  # noqa: E402
from theta_sim.loop.sources import SimSource  # noqa: E402
from theta_sim.loop.teleop import STAGES, run_teleop  # noqa: E402
from theta_sim.twin.retarget import PinchRetarget  # noqa: E402
from theta_sim.perception.policy import DEFAULT_POLICY, Policy  # noqa: E402

THREADS = 2


def predict_seconds(policy: Policy, views) -> float:
    """Wall-clock seconds of one ``policy.predict`` on ``views``."""
    start = time.perf_counter()
    policy.predict(views)
    return time.perf_counter() - start


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--frames", type=int, default=120, help="frames of the tour to run (default %(default)s)")
    parser.add_argument("--out", type=Path, default=BENCHMARKS_MD, help="markdown file to update")
    args = parser.parse_args()
    gestures = load_gestures()
    tour = gesture_sequence([find_gesture(gestures, name) for name in DEFAULT_TOUR], hold_s=1.0, move_s=0.5)
    policy = Policy(DEFAULT_POLICY, threads=THREADS)
    kept: list[dict] = []

    def predict(views):
        if len(kept) < 30:
            kept.append(views)
        return policy.predict(views).angles

    with SimSource(tour, size=(640, 480), fps=30.0) as source, create_hand("sim") as hand:
        hand.retarget = PinchRetarget()  # as `theta-sim teleop` runs by default: the OK sign's pinch is fitted
        predict(source.read().views)  # warm-up: first calls allocate
        summary = run_teleop(source, predict, hand, max_frames=args.frames)
        render_ms = statistics.median(source.render_s) * 1000
        # The loop's order without the loop: each prediction right after the source's render, which shares the
        # two cores (and their caches) with perception; the baseline below has no render between predictions.
        after_render = []
        while len(after_render) < len(kept) and (frame := source.read()) is not None:
            after_render.append(predict_seconds(policy, frame.views))
    baseline_hz = 1 / statistics.median(predict_seconds(policy, views) for views in kept)
    # a --frames that runs the tour to its end leaves no frame to render afterwards
    after_render_line = (f"{1 / statistics.median(after_render):.1f} Hz" if after_render else
                         "not measured (the tour ended with the loop)")
    per_frame = {stage: summary.median_ms(stage) for stage in STAGES}
    loop_ms = sum(per_frame[stage] for stage in STAGES if stage != "capture")
    loop_hz = 1000 / loop_ms
    wall_without_render = summary.wall_s - sum(summary.stage_s["capture"])
    measured_hz = summary.frames / wall_without_render
    rows = "\n".join(f"| {stage} | {per_frame[stage]:.2f} |" for stage in STAGES)
    fitted = sum(seconds > 0.002 for seconds in summary.stage_s["send"])
    fitted_line = (f"{fitted} of the {summary.frames} frames took over 2 ms to send" if fitted else
                   f"these {summary.frames} frames end before it, so none paid for a fit")
    verdict_rate = "met" if loop_hz >= 30 else "**not met**"
    verdict_latency = "met" if loop_ms <= 50 else "**not met**"
    body = f"""## Teleoperation loop: simulated rig -> shipped policy -> twin

{machine_line(("mujoco", "onnxruntime", "numpy", "opencv-python-headless"))}

{summary.frames} frames of a {len(DEFAULT_TOUR)}-gesture tour at 640x480, `{DEFAULT_POLICY}`, One Euro filter on,
`SimHand` with pinch retargeting as `teleop` has it (one 1/30 s physics settle per frame, not counted: it stands for
time passing). Medians per frame, ms:

| stage | median ms |
|---|---:|
{rows}

"capture" is the sim source rendering three 640x480 views ({render_ms:.1f} ms median): a camera's stand-in, left
out of the loop's figures below.

- Glass to command (perception + smoothing + send): **{loop_ms:.1f} ms**; target at most 50 ms: {verdict_latency}.
- Loop rate without the render: **{loop_hz:.1f} Hz** from the medians ({measured_hz:.1f} Hz from the wall clock,
  physics settles included); target at least 30 Hz: {verdict_rate}.
- Baseline, `Policy.predict` alone on the same frames: {baseline_hz:.1f} Hz; the loop runs at
  {loop_hz / baseline_hz:.2f} x that. `Policy.predict` alone again, each call right after the source's render of a
  frame (as in the loop, without smoothing or send): {after_render_line}.
- Prediction error against the performed angles over the tour: MAE {summary.mae_deg:.2f} deg.
- "send" includes the pinch retargeting, which fits only near a touching gesture (the tour's last, the OK sign):
  {fitted_line}, the slowest send took {max(summary.stage_s["send"]) * 1000:.1f} ms.
"""
    print(f"wrote {write_section('loop', body, args.out)}")


if __name__ == "__main__":
    main()
