"""Put another segmenter into a policy folder, keeping its classifier, and say so in policy.json.

Usage: .venv/bin/python scripts/swap_segmenter.py POLICY_DIR SEGMENTER_CHECKPOINT
A classifier trained on its segmenter's masks (``--crop-masks``) learned that segmenter's mistakes, so a better
segmenter does not make a better policy by itself: measure the swapped policy on a validation set
(scripts/mask_ablation.py, ``theta-sim evaluate``) before keeping it. policy.json's ``segmenter`` entry records the
new segmenter, and ``classifier.crop_masks_from`` which segmenter's masks the classifier was trained on.
"""

from __future__ import annotations

import argparse
import json
import shutil
import sys
from pathlib import Path

import theta_sim  # noqa: F401  (thread settings)
from theta_sim.errors import ThetaSimError, exit_status
from theta_sim.files import write_atomic
from theta_sim.perception.export import segmenter_source
from theta_sim.perception.policy import POLICY_JSON, read_policy_json

SEGMENTER_RECORDS = ("metrics-segmenter.json", "curves-segmenter.png")  # what theta-sim train writes beside it


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("policy", type=Path, help="the policy folder to change")
    parser.add_argument("segmenter", type=Path,
                        help="a segmenter checkpoint (checkpoint-segmenter.pt) or a policy folder")
    args = parser.parse_args()
    return exit_status(swap, args, prog=Path(__file__).name)


def swap(args: argparse.Namespace) -> None:
    meta = read_policy_json(args.policy)
    source = segmenter_source(args.segmenter)
    if list(source.size) != list(meta["image_size"]):
        raise ThetaSimError(f"{args.segmenter} runs at {source.size}, the policy's segmenter at {meta['image_size']}")
    shutil.copyfile(source.onnx, args.policy / meta["files"]["segmenter"])
    if meta["classifier"].get("trained_on") == "segmenter masks":  # a classifier of true masks learned none
        meta["classifier"].setdefault("crop_masks_from", dict(meta["segmenter"]))
    meta["segmenter"] = dict(source.meta)
    write_atomic(args.policy / POLICY_JSON, (json.dumps(meta, indent=2) + "\n").encode())
    # The new segmenter's training record replaces the old one's, so the model card describes the one shipped.
    records = args.segmenter if args.segmenter.is_dir() else args.segmenter.parent
    for record in SEGMENTER_RECORDS:
        new, old = records / record, args.policy / record
        if new.is_file():
            if new.resolve() != old.resolve():
                shutil.copyfile(new, old)
        elif old.is_file():
            print(f"warning: {old} still describes the old segmenter (no {record} beside {args.segmenter})")
    print(f"{args.policy}: segmenter replaced by {args.segmenter}")


if __name__ == "__main__":
    sys.exit(main())
