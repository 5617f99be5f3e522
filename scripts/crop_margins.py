"""Would averaging the classifier over a few hand crops help? A cropping policy on a dataset, each sample segmented
once and cut at several margins (box side over the hand's extent; the policy's own is one of them), scored at each
margin alone and averaged over groups of margins.

Usage: .venv/bin/python scripts/crop_margins.py DATASET [--policy POLICY] [--margins M [M ...]] [--max-samples N]
Prints the MAE of the expected angles (degrees) on all samples, the jittered gestures and the random poses: for each
margin alone, then for the policy's margin with the others added one at a time, both as the mean of the expected
angles and as the expected angle of the mean logits. Each extra cut costs one classifier run (about 1 ms in ONNX,
docs/benchmarks.md). Use a validation set, not a held-out test set.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

import theta_sim  # noqa: F401  (MUJOCO_GL default, thread settings)
from theta_sim.arguments import at_least_one
from theta_sim.dataset.labels import load_labels, sample_kinds
from theta_sim.errors import ThetaSimError, exit_status
from theta_sim.joints import NUM_BINS, NUM_JOINTS
from theta_sim.perception.bins import expected_angles
from theta_sim.perception.crop import HandCrop
from theta_sim.perception.evaluate import read_views
from theta_sim.perception.policy import Policy, classifier_views
from theta_sim.perception.views import stack_views


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("data", type=Path)
    parser.add_argument("--policy", help="policy name or folder (default: the shipped one)")
    parser.add_argument("--margins", type=float, nargs="+", default=[1.05, 1.25, 1.35], metavar="M",
                        help="margins cut besides the policy's own (default: 1.05 1.25 1.35)")
    parser.add_argument("--max-samples", type=at_least_one)
    args = parser.parse_args()
    return exit_status(report, args, prog=Path(__file__).name)


def report(args: argparse.Namespace) -> None:
    policy = Policy(args.policy)
    if policy.crop is None:
        raise ThetaSimError(f"{policy.folder.name} classifies whole views, not hand crops: nothing to cut")
    margins = [policy.crop.margin] + [m for m in args.margins if m != policy.crop.margin]
    crops = [HandCrop(policy.crop.size, margin, policy.crop.frame_aspect) for margin in margins]
    records = load_labels(args.data).records[: args.max_samples]
    logits = np.empty((len(margins), len(records), NUM_JOINTS, NUM_BINS), np.float32)
    for i, record in enumerate(records):
        originals, resized, masks = policy.segmenter.segment_views(read_views(args.data, record))
        for k, crop in enumerate(crops):
            stacked = stack_views(classifier_views(originals, resized, masks, crop))[None]
            logits[k, i] = policy.classifier.run(None, {"views": stacked})[0][0]
    labels = np.array([record.angles for record in records])
    subsets = {"all": np.ones(len(records), bool), **sample_kinds(records)}

    def scores(angles: np.ndarray) -> str:
        error = np.abs(angles - labels)
        return ", ".join(f"{name} {error[chosen].mean():.2f}" for name, chosen in subsets.items() if chosen.any())

    def angles_of(stack: np.ndarray) -> np.ndarray:
        return np.array([expected_angles(sample, policy.temperature) for sample in stack])

    print(f"{policy.folder.name} on {args.data} ({len(records)} samples), MAE in degrees")
    for margin, stack in zip(margins, logits):
        own = " (the policy's own)" if margin == margins[0] else ""
        print(f"margin {margin:g}{own}: {scores(angles_of(stack))}")
    for count in range(2, len(margins) + 1):
        group = " + ".join(f"{m:g}" for m in margins[:count])
        print(f"margins {group}, mean angles: {scores(np.mean([angles_of(s) for s in logits[:count]], axis=0))}")
        print(f"margins {group}, mean logits: {scores(angles_of(logits[:count].mean(axis=0)))}")


if __name__ == "__main__":
    raise SystemExit(main())
