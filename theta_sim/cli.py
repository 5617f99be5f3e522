"""``theta-sim``: the command line. Thin: parse, call the library, print. Errors end in one line, exit status 2."""

from __future__ import annotations

import argparse
import json
import os
import sys
from pathlib import Path

import theta_sim  # noqa: F401  (sets the MUJOCO_GL default before anything imports mujoco)
from theta_sim.errors import CommandError, ThetaSimError
from theta_sim.joints import JOINT_NAMES, NUM_JOINTS
from theta_sim.perception import architectures
from theta_sim.posing import DEFAULT_SETTLE_S

DEFAULT_PER_GESTURE = 5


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


def parse_size(text: str) -> tuple[int, int]:
    try:
        width, height = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise CommandError(f"--size must look like 640x480, got {text!r}") from None
    if not (16 <= width <= 1920 and 16 <= height <= 1080):
        raise CommandError(f"--size {text}: width and height must lie in 16..1920 and 16..1080")
    return width, height


def _parse_shard(text: str) -> tuple[int, int]:
    try:
        part, parts = (int(v) for v in text.split("/"))
    except ValueError:
        raise CommandError(f"--shard must look like I/N (e.g. 0/4), got {text!r}") from None
    if not (parts >= 1 and 0 <= part < parts):
        raise CommandError(f"--shard {text}: need 0 <= I < N")
    return part, parts


def at_least_one(text: str) -> int:
    """argparse type: a whole number >= 1 (a count of samples; scripts/ use it too)."""
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a whole number") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"{value} is not at least 1")
    return value


def cmd_render(args) -> None:

    from theta_sim.dataset.render_job import RenderSpec, render_dataset, software_versions
    from theta_sim.gestures import GESTURE_CSV, load_gestures
    from theta_sim.operator.variation import OperatorVariation
    from theta_sim.render.randomization import RandomizationConfig

    random_count = args.random or 0
    gesture_csv = args.gestures or (GESTURE_CSV if args.random is None else None)
    if gesture_csv is None and args.per_gesture is not None:
        raise CommandError(f"--per-gesture needs gestures to sample: add --gestures CSV (the shipped table is "
                           f"{GESTURE_CSV})")
    if gesture_csv is not None:
        load_gestures(gesture_csv)  # validate now: one clear line naming file, row and column
    width, height = parse_size(args.size)
    backgrounds = args.backgrounds.resolve() if args.backgrounds else None  # the same job from any directory
    operator = args.hand == "operator"
    if operator and args.settle is not None:
        raise CommandError("--settle is for --hand dexhand: the operator hand is posed kinematically, nothing settles")
    if not operator and args.independent_ratio is not None:
        raise CommandError("--independent-ratio is for --hand operator: the DexHand's PIP and DIP move together")
    config = RandomizationConfig.nominal(args.hand) if args.no_randomize else RandomizationConfig.for_hand(
        args.hand, camera_jitter_m=args.camera_jitter_m, camera_jitter_deg=args.camera_jitter_deg,
        background_dir=backgrounds)
    variation = None
    if operator:
        ratio = {} if args.independent_ratio is None else {"independent_ratio": args.independent_ratio}
        chosen = OperatorVariation.none() if args.no_randomize else OperatorVariation()
        variation = OperatorVariation.from_dict({**chosen.to_dict(), **ratio}).to_dict()
    per_gesture = args.per_gesture if args.per_gesture is not None else DEFAULT_PER_GESTURE
    spec = RenderSpec(gesture_table=Path(gesture_csv).read_text() if gesture_csv else "",
                      per_gesture=per_gesture if gesture_csv else 0, random_count=random_count,
                      seed=args.seed, width=width, height=height,
                      settle_s=0.0 if operator else (DEFAULT_SETTLE_S if args.settle is None else args.settle),
                      randomization=config.to_dict(), software=software_versions(), hand=args.hand,
                      variation=variation)
    complete = render_dataset(args.out, spec, args.workers, _parse_shard(args.shard), progress=not args.quiet)
    if complete:
        print(f"dataset complete: {args.out}")
    else:
        print(f"shard {args.shard} done in {args.out}; when every shard is rendered, join them with "
              f"`theta-sim dataset merge OUT {args.out} ...`")


def cmd_dataset_check(args) -> None:
    from theta_sim.dataset.check import check_dataset

    problems = check_dataset(args.dir)
    for problem in problems:
        print(problem)
    if problems:
        raise ThetaSimError(f"{args.dir}: {len(problems)} problem(s), listed above")
    print(f"{args.dir}: ok")


def cmd_dataset_merge(args) -> None:
    from theta_sim.dataset.merge import merge_datasets

    count = merge_datasets(args.out, args.sources)
    print(f"merged {len(args.sources)} output(s) into {args.out}: {count} samples")


def cmd_dataset_preview(args) -> None:
    from theta_sim.dataset.preview import preview_dataset

    path = preview_dataset(args.dir, args.png, args.samples, seed=args.seed, keypoints=not args.no_keypoints)
    print(f"wrote {path}")


def cmd_train(args) -> None:
    from theta_sim.perception.export import write_policy
    from theta_sim.perception.policy import resolve_policy
    from theta_sim.perception.train import TrainConfig, train
    from theta_sim.perception.training_data import load_arrays

    size = parse_size(args.size)
    models = ("segmenter", "classifier") if args.model == "both" else (args.model,)
    if args.crop_masks and args.model != "classifier":
        raise ThetaSimError("--crop-masks names the segmenter for --model classifier; with --model both and --crop "
                            "the classifier learns the masks of the segmenter trained before it")
    crop_masks = None
    if args.crop_masks:
        crop_masks = args.crop_masks if Path(args.crop_masks).is_file() else str(resolve_policy(args.crop_masks))
    elif args.crop and args.model == "both":
        crop_masks = str(args.out / "checkpoint-segmenter.pt")
    if args.keypoint_loss and "classifier" in models and not args.crop:
        from theta_sim.perception.training_data import keypoint_targets

        # whole views are loaded here, before train() reads the keypoints: a root without them fails now instead
        keypoint_targets(args.data, args.max_samples)
    init_from = str(resolve_policy(args.init_from).resolve()) if args.init_from else None
    arrays = None
    for model in models:
        classifier_only = {"crop_size": args.crop, "crop_masks": crop_masks, "augment": args.augment,
                           "angle_loss": args.angle_loss, "fusion": args.fusion,
                           "keypoint_loss": args.keypoint_loss,
                           "heatmap_loss": args.heatmap_loss,
                           "bin_targets": args.bin_targets,
                           "widen_channels": args.widen_channels,
                           "teacher": str(resolve_policy(args.teacher).resolve()) if args.teacher else None,
                           "distill": args.distill} if model == "classifier" else {}
        config = TrainConfig(model=model, size=size, epochs=args.epochs, batch=args.batch, lr=args.lr,
                             width_mult=args.width, segmenter=args.segmenter, seed=args.seed,
                             max_samples=args.max_samples, pretrained=args.pretrained, crop_margin=args.crop_margin,
                             schedule=args.schedule, init_from=init_from, **classifier_only)
        cropping = config.crop_size is not None
        if not cropping and arrays is None:  # whole views: one decode serves both models
            arrays = load_arrays(args.data, size, args.max_samples, progress=not args.quiet)
        last = train(args.data, args.out, config, resume=args.resume, progress=not args.quiet,
                     arrays=None if cropping else arrays)
        print(f"{model}: {json.dumps(last)}")
    classifier = args.out / "checkpoint-classifier.pt"
    segmenter = Path(crop_masks) if crop_masks else args.out / "checkpoint-segmenter.pt"
    first_process = os.environ.get("RANK", "0") == "0"  # under torchrun only one process writes the policy
    if first_process and classifier.is_file() and segmenter.exists():
        from theta_sim.perception.hsv import RED_GLOVE_BAND

        band = RED_GLOVE_BAND.to_dict() if args.hsv == "red" else None
        write_policy(args.out, classifier, segmenter, name=args.out.name, hsv_band=band)
        print(f"policy written: {args.out} (evaluate it with `theta-sim evaluate --policy {args.out} --data DIR`)")


def cmd_evaluate(args) -> None:
    from theta_sim.perception.evaluate import confusion_png, evaluate
    from theta_sim.perception.policy import Policy

    policy = Policy(args.policy)
    metrics, matrix = evaluate(policy, args.data, args.max_samples, progress=not (args.quiet or args.json))
    if args.confusion:
        confusion_png(matrix, args.confusion)
    if args.json:
        print(json.dumps({"policy": policy.meta["name"], **metrics}, indent=2))
        return
    print(f"policy {policy.meta['name']} on {args.data}: {metrics['n_samples']} samples")
    for key in ("accuracy", "precision", "recall", "f1", "mae_deg"):
        print(f"{key:<10}{metrics[key]:>10.4f}")
    print(f"{'joint':<12}{'accuracy':>10}{'MAE deg':>10}")
    for joint, values in metrics["per_joint"].items():
        print(f"{joint:<12}{values['accuracy']:>10.3f}{values['mae_deg']:>10.2f}")


def cmd_quantize(args) -> None:
    from theta_sim.perception.quantize import quantize_policy

    out = quantize_policy(args.policy, args.data, args.out, args.samples, args.calibration, progress=not args.quiet)
    report = json.loads((out / "policy.json").read_text())["quantization"]
    print(f"wrote {out}: int8 copy of {report['from']}, calibrated ({report['calibration']}) on {report['samples']} "
          f"samples; masks agree with fp32 at IoU {report['mask_iou_vs_fp32']:.4f}, classifier bins at "
          f"{report['classifier_bins_agree_vs_fp32']:.4f}. Measure it before use: theta-sim evaluate --policy {out}")


def cmd_ensemble(args) -> None:
    from theta_sim.perception.ensemble import average_policy, ensemble_policy, member_policy

    if args.member is not None and args.average_weights:
        raise ThetaSimError("--member K takes a member out of an ensemble; --average-weights makes a new policy: "
                            "give one of them")
    if args.member is not None:
        if len(args.policies) != 1:
            raise ThetaSimError("--member K takes one member out of one ensemble policy; name only that policy")
        out = member_policy(args.policies[0], args.member, args.out)
        meta = json.loads((out / "policy.json").read_text())
        print(f"wrote {out}: member {args.member} of {args.policies[0]} as a policy of its own "
              f"(it started from {meta['classifier'].get('started_from', 'nothing recorded')})")
        return
    if args.average_weights:
        out = average_policy(args.policies, args.out)
        classifier = json.loads((out / "policy.json").read_text())["classifier"]
        print(f"wrote {out}: one classifier whose weights are the mean of {len(classifier['averaged_from'])} "
              f"classifiers' ({', '.join(classifier['averaged_from'])}), read back into torch within "
              f"{classifier['onnx_vs_torch_max_abs']:.2g}. Measure it before use: theta-sim evaluate --policy {out}")
        return
    out = ensemble_policy(args.policies, args.out)
    ensemble = json.loads((out / "policy.json").read_text())["classifier"]["ensemble"]
    print(f"wrote {out}: the mean of {len(ensemble['members'])} classifiers' bin logits "
          f"({', '.join(member['name'] for member in ensemble['members'])}), largest difference from the members "
          f"run alone {ensemble['vs_members_max_abs']:.2g}. Measure it before use: theta-sim evaluate --policy {out}")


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

    render = sub.add_parser(
        "render", help="render a synthetic three-view dataset with masks and domain randomisation",
        description="Pose a hand and render the front, left and right views with ground-truth hand masks. "
                    "--hand operator (default): a person's hand, varied in size, placement and abduction, posed "
                    "kinematically; labels are measured from its 21 keypoints (written to keypoints.csv). "
                    "--hand dexhand: the twin, driven by its servos and settled; labels are the angles it reached. "
                    "Same arguments and seed give the same bytes, whatever --workers; a killed run resumes when "
                    "repeated; --shard I/N renders one part of the job for a job engine (join the parts with "
                    "`theta-sim dataset merge`).")
    render.add_argument("--out", type=Path, required=True, metavar="DIR", help="output folder (new, or the same "
                        "job to resume)")
    render.add_argument("--gestures", "--gestures-csv", dest="gestures", type=Path, metavar="CSV",
                        help="gesture table to sample (the paper's layout), --per-gesture jittered samples of each. "
                             "Without --gestures and --random: the shipped 40 gestures. With --random alone: only "
                             "random poses. With both: the table's gestures and the random poses")
    render.add_argument("--hand", choices=("operator", "dexhand"), default="operator",
                        help="what the cameras see: the operator's hand or the DexHand twin (default %(default)s)")
    render.add_argument("--random", type=int, metavar="N",
                        help="N random poses (with --gestures: besides its gestures; operator: over [90, 180] per "
                             "joint and from a human-like prior; dexhand: over what it can reach)")
    render.add_argument("--independent-ratio", type=float, metavar="R",
                        help="--hand operator: share of random poses drawn joint by joint, the rest from the "
                             "human-like prior (default 0.5)")
    render.add_argument("--per-gesture", type=int, metavar="K",
                        help=f"samples per gesture, each with +-5 deg jitter (default {DEFAULT_PER_GESTURE})")
    render.add_argument("--seed", type=int, default=0, help="random seed (default %(default)s)")
    render.add_argument("--size", default="640x480", metavar="WxH", help="image size (default %(default)s)")
    render.add_argument("--workers", type=int, default=1, metavar="W", help="processes (default %(default)s)")
    render.add_argument("--shard", default="0/1", metavar="I/N", help="render only part I of N (default all)")
    render.add_argument("--settle", type=float, metavar="SECONDS",
                        help=f"--hand dexhand: simulated seconds per pose before the picture (default "
                             f"{DEFAULT_SETTLE_S})")
    render.add_argument("--backgrounds", type=Path, metavar="DIR", help="folder of your own background images")
    render.add_argument("--camera-jitter-m", type=float, default=0.01, metavar="M",
                        help="camera position jitter per axis, metres (default %(default)s)")
    render.add_argument("--camera-jitter-deg", type=float, default=2.0, metavar="DEG",
                        help="camera rotation jitter per axis, degrees (default %(default)s)")
    render.add_argument("--no-randomize", action="store_true",
                        help="nominal scene: no domain randomisation, and the nominal operator hand, centred")
    render.add_argument("--quiet", action="store_true", help="no progress bar")
    render.set_defaults(run=cmd_render)

    dataset = sub.add_parser("dataset", help="check, merge or preview a dataset",
                             description="Tools for datasets in the labels.csv layout (docs/dataset.md).")
    dataset_sub = dataset.add_subparsers(dest="dataset_command", required=True, metavar="ACTION")
    check = dataset_sub.add_parser(
        "check", help="validate files, sizes and labels; non-zero exit on problems",
        description="Check a dataset: every image and mask listed in labels.csv exists, decodes and has the size "
                    "of its sample's views; every label is a number in range; keypoints.csv, where present, "
                    "matches the samples. Prints one line per problem and exits with status 2 if there is any.")
    check.add_argument("dir", type=Path, metavar="DIR", help="the dataset root (the folder holding labels.csv)")
    check.set_defaults(run=cmd_dataset_check)
    merge = dataset_sub.add_parser(
        "merge", help="join the outputs of `render --shard I/N` runs into OUT",
        description="Join the parts of one sharded render (the same arguments, each with its --shard I/N) into "
                    "one dataset. Refuses parts of different jobs or hands, and checks that the parts together hold "
                    "every shard before writing anything.")
    merge.add_argument("out", type=Path, metavar="OUT", help="the merged dataset's folder: new, empty, or an earlier "
                       "merge of the same job (merging again adds what is missing)")
    merge.add_argument("sources", type=Path, nargs="+", metavar="DIR", help="the parts' --out folders")
    merge.set_defaults(run=cmd_dataset_merge)
    preview = dataset_sub.add_parser(
        "preview", help="write a contact sheet of samples with their labels",
        description="Draw samples of a dataset as a contact sheet: the three views of each, its gesture or "
                    "'random', its 15 labels, and the keypoint skeleton where the dataset has keypoints.csv.")
    preview.add_argument("dir", type=Path, metavar="DIR", help="the dataset root")
    preview.add_argument("--png", type=Path, required=True, metavar="FILE", help="the contact sheet to write")
    preview.add_argument("--samples", type=int, default=24, metavar="N", help="how many (default %(default)s)")
    preview.add_argument("--seed", type=int, help="pick samples at random with this seed (default: the first)")
    preview.add_argument("--no-keypoints", action="store_true",
                         help="leave off the keypoint skeleton drawn where the dataset has keypoints.csv")
    preview.set_defaults(run=cmd_dataset_preview)

    training = sub.add_parser(
        "train", help="train THETA's segmenter and/or classifier on datasets; writes a policy when both exist",
        description="Train the hand segmenter (LR-ASPP MobileNetV3 or the paper's DeepLabV3-ResNet50) and the "
                    "9-channel MobileNetV2 angle classifier (15 joints x 10 bins, focal loss with inverse bin "
                    "frequency weights, Adam) on one or more dataset roots, real and synthetic mixed. Checkpoints, "
                    "metrics JSON and a curve PNG per epoch go to OUT; --resume continues after a kill. When OUT "
                    "holds both models, it is exported as a policy (ONNX + policy.json). Data-parallel: launch with "
                    "`torchrun --nproc-per-node N -m theta_sim.cli train ...`.")
    training.add_argument("--data", type=Path, nargs="+", required=True, metavar="DIR", help="dataset roots")
    training.add_argument("--out", type=Path, required=True, metavar="POLICY_DIR",
                          help="folder for checkpoints, metrics and the policy")
    training.add_argument("--model", choices=("both", "classifier", "segmenter"), default="both",
                          help="which to train (default %(default)s: the segmenter, then the classifier)")
    training.add_argument("--size", default="160x160", metavar="WxH", help="training image size (default %(default)s)")
    training.add_argument("--epochs", type=int, default=10, help="epochs (default %(default)s)")
    training.add_argument("--batch", type=int, default=32, help="batch size (default %(default)s)")
    training.add_argument("--lr", type=float, default=1e-3,
                          help="Adam learning rate (default %(default)s, the paper's)")
    training.add_argument("--width", type=float, default=0.75,
                          help="MobileNetV2 width multiplier (default %(default)s; 1.0 is the paper's)")
    training.add_argument("--segmenter", choices=architectures.SEGMENTERS, default="lraspp",
                          help="segmenter architecture: LR-ASPP on MobileNetV3-Large or -Small, or the paper's "
                               "DeepLabV3-ResNet50 (default %(default)s)")
    training.add_argument("--hsv", choices=("none", "red"), default="none",
                          help="HSV filter saved with the policy: none, or the paper's red-glove band (default "
                               "%(default)s, since synthetic operator hands are mostly not gloved in red)")
    training.add_argument("--pretrained", metavar="FILE", help="local torchvision weights to start from (the early "
                          "layers are then frozen, as in the paper)")
    training.add_argument("--init-from", metavar="POLICY",
                          help="start from this policy's networks (a folder or shipped name, e.g. theta-crop), "
                               "read back from its ONNX files: to go on training a shipped policy, on real "
                               "webcam data for instance; give its --width, --fusion and --segmenter, or a larger "
                               "--width to carry its stacked classifier into a wider one computing the same "
                               "function (Net2WiderNet)")
    training.add_argument("--widen-channels", choices=architectures.NEW_CHANNELS, default="fresh",
                          help="--init-from with a larger --width: the wider classifier's extra channels are its own "
                               "random ones, read with zero weights at first, or copies of the policy's "
                               "(Net2WiderNet, with a little noise; copies stayed tied under Adam here); both start "
                               "from the policy's function (default %(default)s)")
    training.add_argument("--crop", type=int, metavar="N",
                          help="classifier: cut each view to an N x N square around its segmented hand (beyond the "
                               "paper, which feeds whole views; default: whole views at --size)")
    training.add_argument("--crop-margin", type=float, default=1.15,
                          help="crop box side over the hand's larger extent (default %(default)s)")
    training.add_argument("--crop-masks", metavar="POLICY",
                          help="--model classifier with --crop: learn the masks of this segmenter (a policy, or a "
                               "segmenter checkpoint) as it will give them at inference; the policy ships with it "
                               "(default: ground-truth masks; with --model both, the segmenter just trained)")
    training.add_argument("--schedule", choices=("constant", "cosine"), default="constant",
                          help="learning rate over the run (default %(default)s, the paper's; cosine decays it to "
                               "zero at the last epoch)")
    training.add_argument("--angle-loss", type=float, default=0.0, metavar="W",
                          help="classifier: add W x the expected angle's L1 error in bin widths to the focal loss "
                               "(default %(default)s: the paper's loss alone)")
    training.add_argument("--teacher", metavar="POLICY",
                          help="classifier with --crop: learn the soft bins of this policy's classifier too (knowledge "
                               "distillation; an ensemble's mean, say, into one network), run on each training batch")
    training.add_argument("--distill", type=float, default=0.5, metavar="A",
                          help="with --teacher: the share of the bin loss learned from the teacher's softmax at the "
                               "inference temperature, the rest from the labels (default %(default)s)")
    training.add_argument("--bin-targets", choices=("hard", "two-hot"), default="hard",
                          help="classifier: hard (the paper's focal loss on the true bin) or two-hot (each angle "
                               "split between its two nearest bin centres, cross-entropy at the inference "
                               "temperature, so the expected angle is trained too; beyond the paper); default "
                               "%(default)s")
    training.add_argument("--keypoint-loss", type=float, default=0.0, metavar="W",
                          help="classifier: add W x the error of a read-out of the hand's 3-D keypoints (relative "
                               "to the wrist, from each root's keypoints.csv) from the classifier's features, so "
                               "they must also say where each finger is; training only, the policy is unchanged "
                               "(beyond the paper; default %(default)s: off)")
    training.add_argument("--heatmap-loss", type=float, default=0.0, metavar="W",
                          help="classifier with --crop: add W x the error of a heat map per view of each of the "
                               "hand's 21 keypoints (from keypoints.csv's pixels, moved into the crop), read out "
                               "from the classifier's stride-8 and -16 features; training only, the policy is "
                               "unchanged (beyond the paper; default %(default)s: off)")
    training.add_argument("--augment", action="store_true",
                          help="classifier: scale and shift each input by a few per cent at random")
    training.add_argument("--fusion", choices=architectures.FUSIONS, default="stack",
                          help="classifier: where the three views meet: stack (the paper's 9-channel first "
                               "convolution), views (one network shared by the views, their features joined "
                               "before the last layer) or stem (a first convolution and block of its own for "
                               "each view, joined at the second block); the last two beyond the paper; default "
                               "%(default)s")
    training.add_argument("--seed", type=int, default=0, help="random seed (default %(default)s)")
    training.add_argument("--max-samples", type=at_least_one, metavar="N", help="use only the first N samples")
    training.add_argument("--resume", action="store_true", help="continue from OUT's checkpoints")
    training.add_argument("--quiet", action="store_true", help="no progress bars")
    training.set_defaults(run=cmd_train)

    evaluation = sub.add_parser(
        "evaluate", help="measure a policy on a dataset: accuracy, precision, recall, F1, MAE, per joint",
        description="Run the full pipeline (segment, HSV filter, 9-channel stack, classify) of a policy on every "
                    "sample of a dataset of any image size and report bin accuracy, macro precision / recall / F1 "
                    "over joint x bin classes, MAE in degrees of the expected angles, and a per-joint table.")
    evaluation.add_argument("--policy", metavar="NAME_OR_DIR", help="a policy folder or shipped name (default: the "
                            "shipped policy)")
    evaluation.add_argument("--data", type=Path, required=True, metavar="DIR", help="dataset root")
    evaluation.add_argument("--json", action="store_true", help="print exactly one JSON object")
    evaluation.add_argument("--confusion", type=Path, metavar="PNG", help="write the bin confusion matrix")
    evaluation.add_argument("--max-samples", type=at_least_one, metavar="N", help="only the first N samples")
    evaluation.add_argument("--quiet", action="store_true", help="no progress bar")
    evaluation.set_defaults(run=cmd_evaluate)

    from theta_sim.perception.quantize import CALIBRATIONS

    quantize = sub.add_parser(
        "quantize", help="write an int8 copy of a policy for faster inference",
        description="Quantize a policy's segmenter and classifier to int8 (onnxruntime static quantization, QDQ), "
                    "their activation ranges calibrated on samples of rendered datasets run through the policy. "
                    "The copy is a new policy folder (policy.json names its int8 files); the original is left as "
                    "it is. Int8 is faster on CPUs with VNNI and may cost accuracy: evaluate it on held-out data.")
    quantize.add_argument("--policy", metavar="NAME_OR_DIR", help="the policy to copy (default: the shipped one)")
    quantize.add_argument("--data", type=Path, nargs="+", required=True, metavar="DIR",
                          help="dataset roots to calibrate on (training data, not a test set)")
    quantize.add_argument("--out", type=Path, required=True, metavar="DIR", help="the new policy folder")
    quantize.add_argument("--samples", type=at_least_one, default=64, metavar="N",
                          help="calibration samples, spread over the datasets (default %(default)s)")
    quantize.add_argument("--calibration", choices=CALIBRATIONS, default="percentile",
                          help="how activation ranges are set (default %(default)s)")
    quantize.add_argument("--quiet", action="store_true", help="no progress bar")
    quantize.set_defaults(run=cmd_quantize)

    ensemble = sub.add_parser(
        "ensemble", help="combine the classifiers of several policies into one policy (the mean of their logits, "
                         "or of their weights)",
        description="Write a policy whose classifier is the mean of the bin logits of several policies' "
                    "classifiers, as one ONNX file; the members must share the segmenter, crop, image size, bins "
                    "and temperature (the first member's are kept, with its training curves and metrics). It costs "
                    "one classifier run per member. With "
                    "--average-weights, write one classifier whose every weight is the mean of the members' instead "
                    "(one run, as any policy); that only means something for versions of one lineage, each trained "
                    "on from another with `theta-sim train --init-from`. With --member K, write member K of an "
                    "ensemble policy back out as a policy of its own (to train on from it).")
    ensemble.add_argument("policies", nargs="+", metavar="POLICY",
                          help="policy names or folders: two or more to combine, or one ensemble with --member")
    ensemble.add_argument("--out", type=Path, required=True, metavar="DIR", help="the new policy folder")
    ensemble.add_argument("--member", type=int, metavar="K", help="take member K (from 0) out of one ensemble")
    ensemble.add_argument("--average-weights", action="store_true",
                          help="one network, the mean of the members' weights (versions of one lineage only)")
    ensemble.set_defaults(run=cmd_ensemble)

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
