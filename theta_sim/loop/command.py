"""``theta-sim teleop``, ``replay``, ``demo`` and ``capture``: the THETA loop from a frame source into a hand backend,
playing pose sequences, the demo and recording real datasets."""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

from theta_sim.errors import CommandError

def _positive(text: str) -> float:
    """An argparse type: a finite number > 0."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None
    if not (math.isfinite(value) and value > 0):
        raise argparse.ArgumentTypeError(f"must be a finite number > 0, got {text}")
    return value


DEFAULT_TOUR = ("Open Palm", "Closed Fist", "Number One", "Number Two", "Thumbs Up", "OK Sign")


def add_teleop_parser(sub) -> None:
    from theta_sim.cli import add_backend_options

    teleop = sub.add_parser(
        "teleop", help="run the THETA loop: three cameras -> the shipped policy -> a hand",
        description="Capture triplets from a frame source, estimate 15 joint angles with a policy (segmentation, "
                    "HSV, 9-channel tensor, classifier, all onnxruntime), smooth them (One Euro) and send them to "
                    "a hand backend. Frames are dropped, never queued, when the loop is slower than the cameras. "
                    "A failing camera or Ctrl-C leaves the hand in its safe pose. Prints a status line while it "
                    "runs and the loop rate and per-stage latencies at the end.")
    teleop.add_argument("--source", choices=("sim", "video", "webcam"), default="sim",
                        help="sim: the operator hand in the simulated rig performs --sequence; video: three "
                             "recordings (--videos); webcam: three cameras (--cameras) (default %(default)s)")
    teleop.add_argument("--sequence", type=Path, metavar="CSV",
                        help="sim: pose sequence to perform (t and the 15 angles; default: a tour of "
                             f"{len(DEFAULT_TOUR)} gestures, 1 s each)")
    teleop.add_argument("--videos", nargs=3, type=Path, metavar=("FRONT", "LEFT", "RIGHT"),
                        help="video: three video files or image folders, in camera order")
    teleop.add_argument("--cameras", metavar="A,B,C",
                        help="webcam: three camera indices or device paths, in camera order (front, left, right)")
    teleop.add_argument("--size", default=None, metavar="WxH",
                        help="frame size: the sim render (default 320x240) or the webcam mode (default 640x480)")
    teleop.add_argument("--fps", type=_positive, default=30.0, help="frame rate of the source (default %(default)s)")
    teleop.add_argument("--max-skew-ms", type=float, default=40.0,
                        help="webcam: triplets whose frames were taken further apart are not used "
                             "(default %(default)s)")
    teleop.add_argument("--realtime", action="store_true",
                        help="sim: perform the sequence on the wall clock, skipping the frames the loop is too "
                             "slow for, as real cameras would (default: every frame in turn)")
    teleop.add_argument("--randomize", type=int, metavar="SEED",
                        help="sim: draw the session's scene (lights, skin, background, camera jitter, noise) as the "
                             "renderer randomises datasets, with this seed (default: the nominal scene)")
    teleop.add_argument("--frames", type=int, metavar="N", help="stop after N commands")
    teleop.add_argument("--policy", metavar="NAME_OR_DIR", help="policy to run (default: the shipped one)")
    teleop.add_argument("--no-smoothing", action="store_true", help="send the raw predictions (no One Euro filter)")
    teleop.add_argument("--min-cutoff", type=float, default=1.0,
                        help="One Euro cutoff for a still joint, Hz: lower steadies more (default %(default)s)")
    teleop.add_argument("--beta", type=float, default=0.05,
                        help="One Euro speed coefficient: higher lags less in fast moves (default %(default)s)")
    teleop.add_argument("--record", type=Path, metavar="CSV",
                        help="write every command sent as a pose sequence (t and the 15 angles)")
    teleop.add_argument("--json", action="store_true",
                        help="print one JSON object at the end: frames, skipped, rejected, loop_hz, stage_ms (median "
                             "capture, perception, smoothing, send), mae_deg and reached_mae_deg (sim source), "
                             "stopped_by")
    teleop.add_argument("--quiet", action="store_true", help="no status line")
    add_backend_options(teleop)
    teleop.set_defaults(run=cmd_teleop)


def add_replay_parser(sub) -> None:
    from theta_sim.cli import add_backend_options

    replay = sub.add_parser(
        "replay", help="play a pose-sequence file on the twin or a real hand (optionally to an MP4)",
        description="Send a pose sequence (CSV: t and the 15 angles, as teleop --record writes) to a hand at --fps, "
                    "interpolating between its rows. On the twin it runs in simulated time and --video renders the "
                    "three views to an MP4; on hardware it runs in real time.")
    replay.add_argument("--angles", type=Path, required=True, metavar="CSV", help="the pose-sequence file")
    replay.add_argument("--fps", type=_positive, default=30.0, help="command rate (default %(default)s)")
    replay.add_argument("--video", type=Path, metavar="OUT.mp4", help="render the twin replaying it to this MP4")
    replay.add_argument("--size", default="320x240", metavar="WxH", help="each view's size in the video "
                        "(default %(default)s)")
    replay.add_argument("--operator", action="store_true",
                        help="--video: show the operator hand performing the sequence in the rig above the twin "
                             "(the source views, where the sequence is what the operator performed)")
    add_backend_options(replay)
    replay.set_defaults(run=cmd_replay)


def cmd_replay(args) -> None:
    from theta_sim.arguments import parse_size
    from theta_sim.cli import create_backend
    from theta_sim.loop.replay import replay
    from theta_sim.loop.sequence import read_sequence

    sequence = read_sequence(args.angles)
    with create_backend(args) as hand:
        report = replay(sequence, hand, fps=args.fps, video=args.video, size=parse_size(args.size),
                        operator=args.operator)
    line = f"replayed {report.commands} commands over {report.duration_s:.2f} s on {args.backend}"
    if report.mae_deg is not None:
        line += f"; reached against commanded: MAE {report.mae_deg:.2f} deg"
    print(line)
    if report.video is not None:
        print(f"wrote {report.video}")


def add_demo_parser(sub) -> None:
    demo = sub.add_parser(
        "demo", help="the whole loop with no hardware: operator hand -> cameras -> shipped policy -> twin, to watch",
        description="The operator hand performs a tour of gestures in the simulated rig; the shipped policy "
                    "estimates its angles from the three cameras and the DexHand twin follows. Writes demo.mp4 "
                    "(camera views, the twin, angle traces), angles.png (performed, predicted and reached angles of "
                    "every joint) and report.json (frames, loop_hz, MAE against the performed angles and the "
                    "twin's reachable target) into --out.")
    demo.add_argument("--out", type=Path, default=Path("out/demo"), help="output folder (default %(default)s)")
    demo.add_argument("--frames", type=int, metavar="N", help="stop after N frames (default: the whole tour)")
    demo.add_argument("--fps", type=_positive, default=15.0, help="frames per second of the tour (default %(default)s)")
    demo.add_argument("--policy", metavar="NAME_OR_DIR", help="policy to run (default: the shipped one)")
    demo.add_argument("--quiet", action="store_true", help="no progress bar")
    demo.set_defaults(run=cmd_demo)


def cmd_demo(args) -> None:
    from theta_sim.gestures import find_gesture, load_gestures
    from theta_sim.loop.demo import run_demo
    from theta_sim.loop.sequence import gesture_sequence
    from theta_sim.perception.policy import Policy

    if args.frames is not None and args.frames < 2:
        raise CommandError(f"--frames must be at least 2, got {args.frames}")
    gestures = load_gestures()
    tour = gesture_sequence([find_gesture(gestures, name) for name in DEFAULT_TOUR])
    policy = Policy(args.policy)
    report = run_demo(args.out, tour, lambda views: policy.predict(views).angles, fps=args.fps, frames=args.frames,
                      progress=not args.quiet)
    mae = report["mae_deg"]
    print(f"{report['frames']} frames, loop {report['loop_hz']:.1f} Hz (rendering not counted); MAE predicted "
          f"{mae['predicted_vs_performed']:.2f} deg, twin {mae['reached_vs_performed']:.2f} deg against the performed "
          f"angles ({mae['reached_vs_reachable_target']:.2f} deg against its reachable target)")
    for name in ("demo.mp4", "angles.png", "report.json"):
        print(f"wrote {args.out / name}")


def add_capture_parser(sub) -> None:
    capture = sub.add_parser(
        "capture", help="capture a real dataset: each gesture named, posed by the operator, triplets saved",
        description="The paper's data collection with three webcams: each gesture of the table is named in the "
                    "terminal, the operator poses it and presses Enter, and synchronised triplets are saved in the "
                    "dataset layout with the gesture's angles as labels (no masks). Run the same command again to "
                    "resume; `theta-sim dataset check DIR` accepts the result and `theta-sim train` mixes it with "
                    "synthetic roots.")
    capture.add_argument("--cameras", required=True, metavar="A,B,C",
                         help="three camera indices or device paths, in camera order (front, left, right)")
    capture.add_argument("--gestures", "--gestures-csv", dest="gestures", type=Path, metavar="CSV",
                         help="gesture table (default: the shipped 40)")
    capture.add_argument("--frames-per-gesture", type=int, default=10, metavar="N",
                         help="triplets per gesture (default %(default)s)")
    capture.add_argument("--out", type=Path, required=True, metavar="DIR", help="dataset folder (new, or to resume)")
    capture.add_argument("--size", default="640x480", metavar="WxH", help="camera mode (default %(default)s)")
    capture.add_argument("--fps", type=_positive, default=30.0, help="camera frame rate (default %(default)s)")
    capture.add_argument("--max-skew-ms", type=float, default=40.0,
                         help="triplets whose frames were taken further apart are not saved (default %(default)s)")
    capture.set_defaults(run=cmd_capture)


def cmd_capture(args) -> None:
    from theta_sim.arguments import parse_size
    from theta_sim.gestures import GESTURE_CSV, load_gestures
    from theta_sim.loop.capture import capture_dataset
    from theta_sim.loop.sources import WebcamSource

    table = args.gestures or GESTURE_CSV
    gestures = load_gestures(table)

    def ready(gesture, left: int) -> None:
        input(f"  pose '{gesture.name}' with your hand in the rig, then press Enter to take {left} triplets ")

    source = WebcamSource(_devices(args.cameras), size=parse_size(args.size), fps=args.fps,
                          max_skew_s=args.max_skew_ms / 1000)
    with source:
        report = capture_dataset(source, gestures, args.frames_per_gesture, args.out, Path(table).read_text(),
                                 ready=ready)
    print(f"captured {report.captured} triplets; {args.out} holds {report.total} samples"
          + (f" ({report.skipped_gestures} gestures were complete already)" if report.skipped_gestures else ""))


def _devices(text: str) -> list:
    return [int(d) if d.strip().isdigit() else d.strip() for d in text.split(",")]


def _source(args):
    from theta_sim.arguments import parse_size
    from theta_sim.loop.sources import SimSource, VideoSource, WebcamSource

    if args.source == "sim":
        from theta_sim.gestures import find_gesture, load_gestures
        from theta_sim.loop.sequence import gesture_sequence, read_sequence

        if args.sequence is not None:
            sequence = read_sequence(args.sequence)
        else:
            gestures = load_gestures()
            sequence = gesture_sequence([find_gesture(gestures, name) for name in DEFAULT_TOUR])
        return SimSource(sequence, size=parse_size(args.size or "320x240"), fps=args.fps, realtime=args.realtime,
                         randomize_seed=args.randomize)
    if args.source == "video":
        if args.videos is None:
            raise CommandError("--source video needs --videos FRONT LEFT RIGHT")
        return VideoSource(args.videos, fps=args.fps)
    if args.cameras is None:
        raise CommandError("--source webcam needs --cameras A,B,C (indices like 0,2,4 or device paths)")
    return WebcamSource(_devices(args.cameras), size=parse_size(args.size or "640x480"), fps=args.fps,
                        max_skew_s=args.max_skew_ms / 1000)


def cmd_teleop(args) -> None:
    from theta_sim.cli import create_backend
    from theta_sim.loop.one_euro import OneEuroConfig
    from theta_sim.loop.sequence import SequenceRecorder
    from theta_sim.loop.teleop import run_teleop, status_line
    from theta_sim.perception.policy import Policy

    if args.frames is not None and args.frames < 1:
        raise CommandError(f"--frames must be at least 1, got {args.frames}")
    try:
        smoothing = None if args.no_smoothing else OneEuroConfig(args.min_cutoff, args.beta)
    except ValueError as error:
        raise CommandError(str(error)) from None
    policy = Policy(args.policy)
    source = _source(args)
    record = SequenceRecorder(args.record) if args.record else None
    with source, create_backend(args) as hand:
        summary = run_teleop(source, lambda views: policy.predict(views).angles, hand, smoothing=smoothing,
                             record=record, max_frames=args.frames,
                             status=None if args.quiet or args.json else status_line)
    if not (args.quiet or args.json):
        sys.stderr.write("\n")
    if args.json:
        print(json.dumps(summary.as_dict(), indent=2))
    else:
        print(summary.report())
    if record is not None:
        print(f"recorded {record.rows} commands to {record.path}", file=sys.stderr)
