"""``theta-sim``: the command line. Thin: parse, call the library, print. Errors end in one line, exit status 2.

The hand and hardware commands are here; the dataset, perception and loop commands live beside their code
(theta_sim/dataset/command.py, theta_sim/perception/command.py, theta_sim/loop/command.py)."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import theta_sim  # noqa: F401  (sets the MUJOCO_GL default before anything imports mujoco)
from theta_sim.errors import CommandError, ThetaSimError
from theta_sim.joints import JOINT_NAMES, NUM_JOINTS
from theta_sim.posing import DEFAULT_SETTLE_S


def _parse_angles(text: str) -> list[float]:
    parts = [p.strip() for p in text.split(",")]
    if len(parts) != NUM_JOINTS:
        raise CommandError(f"--angles needs {NUM_JOINTS} comma-separated numbers ({', '.join(JOINT_NAMES)}), "
                           f"got {len(parts)}")
    try:
        return [float(p) for p in parts]
    except ValueError:
        bad = next(p for p in parts if not _is_float(p))
        raise CommandError(f"--angles: {bad!r} is not a number") from None


def _is_float(text: str) -> bool:
    try:
        float(text)
        return True
    except ValueError:
        return False


def _load_gestures(args):
    from theta_sim.gestures import load_gestures

    return load_gestures(args.gestures_csv)


def cmd_pose(args) -> None:
    from theta_sim.gestures import find_gesture
    from theta_sim.posing import drive_to

    if args.gesture is not None:
        gesture = find_gesture(_load_gestures(args), args.gesture)
        angles, label, name = list(gesture.angles), f"{gesture.gesture_id}. {gesture.name}", gesture.name
    else:
        angles, label, name = _parse_angles(args.angles), "custom angles", ""
    if args.hand == "operator":
        return _pose_operator(args, angles, label, name)
    from theta_sim.operator.contacts import contact_fingers

    with create_backend(args) as hand:
        report = drive_to(hand, angles, args.settle, pinch=contact_fingers(name))
        if args.png:
            if hand.simulation() is None:
                raise CommandError(f"--png needs the simulated hand; backend {hand.backend!r} has no cameras")
            _write_pose_png(*hand.simulation(), args.png, label)
    if args.json:
        print(json.dumps(report.as_dict(), indent=2))
    else:
        _print_pose_table(report, label)
    if args.png:
        print(f"wrote {args.png}", file=sys.stderr)


def _pose_operator(args, angles, label: str, gesture_name: str) -> None:
    from theta_sim.operator.hand import OperatorHand
    from theta_sim.operator.posing import pose_operator

    if args.backend != "sim":
        raise CommandError(f"--hand operator is a person's hand, posed in the simulated rig only; --backend "
                           f"{args.backend} drives the DexHand (use --hand dexhand)")
    with OperatorHand(args.side) as operator:
        report = pose_operator(operator, angles, gesture_name)
        if args.png:
            _write_pose_png(operator.model, operator.data, args.png, label)
    if args.json:
        print(json.dumps(report.as_dict(), indent=2))
    else:
        print(f"{label}: operator hand ({args.side}), posed kinematically; labels measured from its keypoints")
        print(f"{'joint':<12}{'command':>9}{'measured':>10}")
        for joint, commanded, measured in zip(JOINT_NAMES, report.command, report.measured):
            print(f"{joint:<12}{commanded:>9.1f}{measured:>10.1f}")
        if report.clamped_joints:
            print(f"clamped to [90, 180] deg: {', '.join(report.clamped_joints)}")
        if report.tip_gap_m is not None:
            print(f"thumb tip to fingertip: {report.tip_gap_m * 1000:.1f} mm")
    if args.png:
        print(f"wrote {args.png}", file=sys.stderr)


def _write_pose_png(model, data, path: Path, label: str) -> None:
    from theta_sim.render.sheets import side_by_side, write_png
    from theta_sim.render.views import ThreeViewRenderer

    with ThreeViewRenderer(model) as renderer:
        write_png(path, side_by_side(renderer.render(data), label))


def _print_pose_table(report, label: str) -> None:
    import numpy as np

    print(f"{label}: after {report.settled_s:g} s")
    requested, retargeted = report.sent.requested, report.sent.retargeted
    moved = retargeted is not None and not np.array_equal(retargeted, requested)
    # Where the retarget moved the command, the hand was driven to its angles: show them, and the error against them.
    asked = retargeted if moved else requested
    if report.reached is None:
        print(f"{'joint':<12}{'command':>9}{'sent':>9}   (the hand does not report its pose)")
        for name, commanded, sent in zip(JOINT_NAMES, report.command, asked):
            print(f"{name:<12}{commanded:>9.1f}{sent:>9.1f}")
    else:
        column = f"{'retarget':>9}" if moved else ""
        print(f"{'joint':<12}{'command':>9}{column}{'reached':>9}{'error':>8}")
        for name, commanded, target, reached in zip(JOINT_NAMES, report.command, asked, report.reached):
            middle = f"{target:>9.1f}" if moved else ""
            print(f"{name:<12}{commanded:>9.1f}{middle}{reached:>9.1f}{reached - target:>+8.1f}")
    if report.sent.clamped_joints:
        print(f"clamped to [90, 180] deg: {', '.join(report.sent.clamped_joints)}")
    if report.touching:  # a digit stopped by another part of the hand is short of its command: say which
        print(f"touching: {', '.join(' - '.join(pair) for pair in report.touching)}")
    if report.tip_gap_m is not None:
        if moved:
            note = "retargeted for the DexHand's thumb"
        elif retargeted is not None:
            note = "left as commanded: this pinch is out of the DexHand thumb's reach"
        else:
            note = "the gesture's own thumb angles, a person's: --retarget pinch closes the pinches the DexHand can"
        print(f"thumb tip to fingertip: {report.tip_gap_m * 1000:.1f} mm ({note}; assets/dexhand/README.md, step 6, "
              "says which pinches the DexHand's thumb can close)")


def cmd_gestures(args) -> None:
    from theta_sim.render.gesture_sheet import render_gesture_sheet

    gestures = _load_gestures(args)
    if args.select:
        from theta_sim.gestures import find_gesture

        gestures = [find_gesture(gestures, name.strip()) for name in args.select.split(",")]
    path = render_gesture_sheet(gestures, args.png, args.settle, progress=not args.quiet, hand=args.hand,
                                columns=1 if args.select and len(gestures) <= 6 else 5)
    print(f"wrote {path} ({len(gestures)} gestures)")


def cmd_ports(args) -> None:
    from theta_sim.actuation.serial_hand import list_ports

    ports = list_ports()
    for device, description in ports:
        print(f"{device}\t{description}")
    if not ports:
        print("no serial ports found (a hand on USB shows up as /dev/ttyACM* or /dev/ttyUSB*)")


def cmd_firmware_limits(args) -> None:
    from theta_sim.actuation.calibration import load_calibration
    from theta_sim.actuation.firmware_limits import limits_block, write_limits

    calibration = load_calibration(args.device_id, args.calibration)
    if args.write:
        path = write_limits(calibration, args.write, args.calibration)
        print(f"wrote the limits of {args.device_id!r} into {path}; rebuild and flash the firmware")
    else:
        print(limits_block(calibration, args.calibration), end="")


def cmd_export_urdf(args) -> None:
    from theta_sim.twin.model import ASSET_DIR
    from theta_sim.twin.mjcf import HAND_FILES
    from theta_sim.twin.urdf import export_urdf

    print(f"wrote {export_urdf(args.out, ASSET_DIR / HAND_FILES[args.side])}")


def cmd_build_model(args) -> None:
    from theta_sim.operator.hand import ASSET_DIR as OPERATOR_DIR
    from theta_sim.operator.mjcf import write_model as write_operator
    from theta_sim.twin.model import ASSET_DIR
    from theta_sim.twin.mjcf import write_model as write_dexhand

    if args.dexhand_description is not None:
        from theta_sim.twin.part_meshes import write_model_with_meshes

        if args.out is None:
            raise CommandError("--dexhand-description needs --out DIR: the DexHand's meshes are not ours to ship, so "
                               "they never go into assets/")
        for path in write_model_with_meshes(args.dexhand_description, args.out):
            print(f"wrote {path}")
        return
    if args.out is not None and args.hand == "both":
        raise CommandError("--out needs --hand dexhand or --hand operator (the two models live in two folders)")
    written = []
    if args.hand in ("dexhand", "both"):
        written += write_dexhand(args.out or ASSET_DIR)
    if args.hand in ("operator", "both"):
        written += write_operator(args.out or OPERATOR_DIR)
    for path in written:
        print(f"wrote {path}")


def add_backend_options(parser: argparse.ArgumentParser) -> None:
    """--backend and the options that build it (create_backend reads them)."""
    from theta_sim.actuation.registry import backend_names

    parser.add_argument("--backend", default="sim",
                        help=f"actuator backend: {', '.join(backend_names())} (default %(default)s)")
    parser.add_argument("--device-id",
                        help="calibration entry to use (default: sim, the twin's nominal servo ranges, which the "
                             "shipped firmware carries too; a real hand needs an entry of its own, README "
                             "\"Switching to the real hand\")")
    parser.add_argument("--port", help="serial backend: device path or pyserial URL (`theta-sim ports` lists them)")
    parser.add_argument("--baud", type=int, help="serial backend: baud rate (default 115200)")
    parser.add_argument("--protocol", choices=("theta", "dexhand-v1"),
                        help="serial backend: theta (ours, acknowledged; the default) or dexhand-v1 (the stock "
                             "DexHand firmware's frame, not acknowledged; the pose is resent every 0.25 s while "
                             "connected, so the stock sketch's idle demo never starts)")
    parser.add_argument("--reconnect", action="store_true",
                        help="serial backend: reopen a vanished port with backoff")
    parser.add_argument("--calibration", type=Path, metavar="JSON", help="calibration file (default: shipped)")
    parser.add_argument("--retarget", choices=("pinch", "none"), default="pinch",
                        help="pinch: near a touching gesture of the table, move the thumb and the touched fingers "
                             "so the DexHand's thumb tip meets the fingertip (its thumb is not a person's; "
                             "theta_sim/twin/retarget.py); none: send the angles as they are (default %(default)s)")
    parser.add_argument("--scene", type=Path, metavar="XML",
                        help="sim backend: the MJCF scene to simulate (default: the shipped twin; e.g. the twin with "
                             "the DexHand's own meshes that `build-model --dexhand-description` writes)")


def create_backend(args):
    """The Hand that add_backend_options' arguments name (not yet connected)."""
    from theta_sim.actuation.registry import create_hand

    options = {name: getattr(args, name) for name in ("port", "baud", "protocol") if getattr(args, name) is not None}
    if args.reconnect:
        options["reconnect"] = True
    if args.scene is not None:
        if args.backend != "sim":
            raise CommandError(f"--scene is for the sim backend, not {args.backend}")
        if not args.scene.is_file():
            raise CommandError(f"--scene {args.scene}: no such file")
        options["scene"] = args.scene
    hand = create_hand(args.backend, device_id=args.device_id, calibration_file=args.calibration, **options)
    if args.retarget == "pinch":
        from theta_sim.twin.retarget import PinchRetarget

        hand.retarget = PinchRetarget()
    return hand


def build_parser() -> argparse.ArgumentParser:
    from theta_sim.actuation.firmware_limits import HAND_CONFIG_H
    from theta_sim.twin.model import ASSET_DIR

    parser = argparse.ArgumentParser(
        prog="theta-sim",
        description="THETA's DexHand as a MuJoCo digital twin: pose it, render datasets of the operator's hand, train "
                    "and evaluate perception, run the teleoperation loop, and drive the real hand over serial. "
                    "Angles are interior "
                    "degrees (180 = straight, 90 = right angle) in the order " + ", ".join(JOINT_NAMES) + ".")
    parser.add_argument("--version", action="version", version=f"theta-sim {theta_sim.__version__}")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")

    pose = sub.add_parser("pose", help="drive the hand to a gesture or 15 angles and report what it reached",
                          description="Drive the hand to a pose and report the commanded and reached angles.")
    which = pose.add_mutually_exclusive_group(required=True)
    which.add_argument("--gesture", metavar="NAME", help="a gesture name or id from the gesture table")
    which.add_argument("--angles", metavar="A1,...,A15",
                       help="15 interior angles in degrees, comma-separated, in the joint order above "
                            "(write --angles=... if the first value is negative)")
    pose.add_argument("--hand", choices=("dexhand", "operator"), default="dexhand",
                      help="dexhand: drive the robot (twin or real, by --backend); operator: pose the person's hand "
                           "the cameras watch, kinematically, and measure the labels from its keypoints "
                           "(default %(default)s)")
    pose.add_argument("--side", choices=("right", "left"), default="right",
                      help="--hand operator: which hand (default %(default)s)")
    pose.add_argument("--settle", type=float, default=DEFAULT_SETTLE_S, metavar="SECONDS",
                      help="seconds to let the DexHand settle on its own clock: simulated for the twin, wall "
                           "clock for a serial hand; --hand operator is posed kinematically and needs none "
                           "(default %(default)s)")
    pose.add_argument("--png", type=Path, metavar="FILE", help="write the three camera views side by side")
    pose.add_argument("--json", action="store_true",
                      help="print one JSON object. DexHand: joints, command, sent (after the joint-limit clamp), "
                           "retargeted (what the pinch retarget drove, null when it did not), reached (null where the "
                           "protocol cannot report it), servos (horn degrees by servo), clamped_joints, "
                           "clamped_servos, settled_s, touching, tip_gap_m. Operator: joints, command, sent, measured "
                           "(the labels from its keypoints), clamped_joints, extras_deg, keypoints_rig_m, tip_gap_m")
    add_backend_options(pose)
    pose.add_argument("--gestures-csv", type=Path, metavar="CSV", help="gesture table (default: shipped 40)")
    pose.set_defaults(run=cmd_pose)

    sheet = sub.add_parser("gestures", help="render a contact sheet of every gesture",
                           description="Pose the gestures of a table (all, or --select) on the DexHand twin or the "
                                       "operator's hand and write a contact sheet PNG.")
    sheet.add_argument("--png", type=Path, required=True, metavar="FILE", help="output PNG")
    sheet.add_argument("--gestures-csv", "--gestures", dest="gestures_csv", type=Path, metavar="CSV",
                       help="gesture table (default: shipped 40)")
    sheet.add_argument("--hand", choices=("dexhand", "operator"), default="dexhand",
                       help="the DexHand twin, or the operator's human hand (default %(default)s)")
    sheet.add_argument("--select", metavar="NAMES", help="only these gestures, comma-separated names or ids, in "
                       "this order (six or fewer are drawn at full tile size)")
    sheet.add_argument("--settle", type=float, default=DEFAULT_SETTLE_S, metavar="SECONDS",
                       help="simulated seconds per pose (default %(default)s)")
    sheet.add_argument("--quiet", action="store_true", help="no progress bar")
    sheet.set_defaults(run=cmd_gestures)

    urdf = sub.add_parser("export-urdf", help="write the twin's kinematics as URDF (with STL meshes beside it)",
                          description="Write links, joints, limits, inertials and visual meshes for ROS 2 / RViz.")
    urdf.add_argument("out", type=Path, metavar="OUT.urdf",
                      help="the URDF file to write; its STL meshes go into a meshes/ folder beside it")
    urdf.add_argument("--side", choices=("right", "left"), default="right", help="which hand (default %(default)s)")
    urdf.set_defaults(run=cmd_export_urdf)

    from theta_sim.dataset.command import add_dataset_parsers
    from theta_sim.perception.command import add_perception_parsers

    add_dataset_parsers(sub)
    add_perception_parsers(sub)

    ports = sub.add_parser("ports", help="list serial ports with their descriptions",
                           description="List the serial ports the OS reports, to find the hand's --port.")
    ports.set_defaults(run=cmd_ports)

    limits = sub.add_parser(
        "firmware-limits", help="the firmware's servo limits table for a calibration entry",
        description="Print (or write into firmware/theta_hand/hand_config.h) the firmware's per-servo min / max / "
                    "safe table from a calibration entry, so the hand and the host agree on every servo's range.")
    limits.add_argument("--device-id", default="sim", help="calibration entry (default %(default)s)")
    limits.add_argument("--calibration", type=Path, metavar="JSON", help="calibration file (default: shipped)")
    limits.add_argument("--write", type=Path, metavar="HAND_CONFIG_H", nargs="?",
                        const=HAND_CONFIG_H,
                        help="rewrite the table in this file (default: the firmware's hand_config.h)")
    limits.set_defaults(run=cmd_firmware_limits)

    from theta_sim.loop.command import add_capture_parser, add_demo_parser, add_replay_parser, add_teleop_parser

    add_teleop_parser(sub)
    add_replay_parser(sub)
    add_capture_parser(sub)
    add_demo_parser(sub)

    build = sub.add_parser("build-model", help="regenerate the MJCF files from the dimension tables",
                           description="Write assets/dexhand (from theta_sim/twin/dimensions.py) and "
                                       "assets/operator_hand (from theta_sim/operator/anthropometry.py and "
                                       "layout.py): each hand's right and left model and scenes.")
    build.add_argument("--hand", choices=("dexhand", "operator", "both"), default="both",
                       help="which model to write (default %(default)s)")
    build.add_argument("--out", type=Path, metavar="DIR",
                       help=f"folder to write to (default: {ASSET_DIR} and its operator_hand sibling)")
    build.add_argument("--dexhand-description", type=Path, metavar="DIR",
                       help="a local copy of the DexHand's URDF package (dexhand_description: urdf/ and meshes/): "
                            "write the right-hand twin and its scene into --out drawn with the real part meshes "
                            "(palm and fingers; collision stays simple); the meshes are copied to --out/meshes")
    build.set_defaults(run=cmd_build_model)
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        args.run(args)
    except BrokenPipeError:  # `theta-sim pose ... | head`: the reader left; not an error of ours
        sys.stderr.close()
        return 0
    except (ThetaSimError, OSError) as error:  # OSError: unwritable output paths and the like, still one line
        print(f"theta-sim {args.command}: error: {error}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
