"""``theta-sim render`` and ``theta-sim dataset check|merge|preview``: making datasets and looking after them."""

from __future__ import annotations

from pathlib import Path

from theta_sim.arguments import parse_size
from theta_sim.errors import CommandError, ThetaSimError
from theta_sim.posing import DEFAULT_SETTLE_S

DEFAULT_PER_GESTURE = 5


def add_dataset_parsers(sub) -> None:
    """The render and dataset commands, on the subparsers ``sub`` of theta-sim's parser."""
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


def _parse_shard(text: str) -> tuple[int, int]:
    """(part, parts) of an I/N shard such as 0/4."""
    try:
        part, parts = (int(v) for v in text.split("/"))
    except ValueError:
        raise CommandError(f"--shard must look like I/N (e.g. 0/4), got {text!r}") from None
    if not (parts >= 1 and 0 <= part < parts):
        raise CommandError(f"--shard {text}: need 0 <= I < N")
    return part, parts
