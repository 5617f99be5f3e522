"""``theta-sim train``, ``evaluate``, ``quantize`` and ``ensemble``: making, measuring and combining policies."""

from __future__ import annotations

import json
import os
from pathlib import Path

from theta_sim.arguments import at_least_one, parse_size
from theta_sim.errors import ThetaSimError
from theta_sim.perception import architectures


def add_perception_parsers(sub) -> None:
    """The train, evaluate, quantize and ensemble commands, on the subparsers ``sub`` of theta-sim's parser."""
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
