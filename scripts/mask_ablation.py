"""How much of a policy's error is the segmenter's? Its classifier on a dataset, fed with its own masks and with the
dataset's ground-truth masks, cut and stacked exactly as at inference.

Usage: .venv/bin/python scripts/mask_ablation.py DATASET [--policy POLICY] [--max-samples N] [--every K]
                                                 [--split training|validation]
Prints, for each kind of mask, the bin accuracy (argmax bins, as `theta-sim evaluate` counts it) and the MAE of the
expected angles in degrees, overall and per joint: on all samples, on the jittered gestures and on the random poses.
On the gestures it also prints how much of the +-5 deg jitter the predictions follow: the least-squares slope of
predicted minus expected angle on true minus expected, where the expected angle is the middle of the gesture's
jitter band (0: the gesture is recognised but the angle not measured; 1: the jitter is seen in full). The gestures
come from the dataset's own gesture_angles.csv.
Tune on a validation set, not on a held-out test set. On a training root, --split training measures how well the
classifier fits the samples it learned from (against --split validation, the samples `theta-sim train` held out of
that root): fitting the jitter there but not on new samples points at too little data, missing it on both at too
little resolution or capacity.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

import theta_sim  # noqa: F401  (MUJOCO_GL default, thread settings)
from theta_sim.dataset.labels import load_labels, sample_kinds
from theta_sim.gestures import jitter_band, load_gestures
from theta_sim.joints import JOINT_NAMES, angle_to_bin
from theta_sim.perception.bins import expected_angles, predicted_bins
from theta_sim.perception.policy import Policy, classifier_views
from theta_sim.perception.training_data import is_validation
from theta_sim.perception.views import stack_views
from theta_sim.twin.cameras import CAMERA_NAMES


def main() -> None:
    import cv2

    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("data", type=Path)
    parser.add_argument("--policy", help="policy name or folder (default: the shipped one)")
    parser.add_argument("--max-samples", type=int)
    parser.add_argument("--every", type=int, default=1, metavar="K", help="only every K-th sample (after --split)")
    parser.add_argument("--split", choices=("training", "validation"),
                        help="only the samples `theta-sim train` trains on, or holds out for validation, in this root")
    args = parser.parse_args()
    if args.every < 1:
        parser.error(f"--every takes a whole number of at least 1 (one sample in K), not {args.every}")
    policy = Policy(args.policy)
    records = load_labels(args.data).records
    if args.split:
        records = [r for r in records if is_validation(r.sample_id, args.data) == (args.split == "validation")]
    records = records[:: args.every][: args.max_samples]
    predictions: dict[str, list[np.ndarray]] = {"own masks": [], "ground-truth masks": []}
    bins: dict[str, list[np.ndarray]] = {kind: [] for kind in predictions}
    for record in records:
        views = [cv2.cvtColor(cv2.imread(str(args.data / view)), cv2.COLOR_BGR2RGB) for view in record.views]
        originals, resized, own = policy.segmenter.segment_views(dict(zip(CAMERA_NAMES, views)))
        truth = [cv2.resize((cv2.imread(str(args.data / mask), cv2.IMREAD_GRAYSCALE) > 127).astype(np.uint8),
                            (policy.width, policy.height), interpolation=cv2.INTER_NEAREST) > 0
                 for mask in record.masks]
        for kind, masks in (("own masks", own), ("ground-truth masks", truth)):
            kept = classifier_views(originals, resized, masks, policy.crop)
            logits = policy.classifier.run(None, {"views": stack_views(kept)[None]})[0][0]
            predictions[kind].append(expected_angles(logits, policy.temperature))
            bins[kind].append(predicted_bins(logits))
    labels = np.array([record.angles for record in records])
    ids = [record.gesture_id for record in records]
    subsets = {"all": np.ones(len(records), bool), **sample_kinds(records)}
    gestures = load_gestures(args.data / "gesture_angles.csv") if subsets["gestures"].any() else ()
    table = {gesture.gesture_id: np.array(gesture.angles) for gesture in gestures}
    print(f"{policy.folder.name} on {args.data} ({len(records)} samples)")
    for kind, angles in predictions.items():
        for subset, chosen in subsets.items():
            if not chosen.any():
                continue
            error = np.abs(np.array(angles)[chosen] - labels[chosen]).mean(axis=0)
            accuracy = (np.array(bins[kind])[chosen] == angle_to_bin(labels[chosen])).mean()
            print(f"{kind}, {subset} ({chosen.sum()}): bin accuracy {accuracy:.4f}, MAE {error.mean():.2f} deg; "
                  "per joint: " + ", ".join(f"{name} {value:.1f}" for name, value in zip(JOINT_NAMES, error)))
        if subsets["gestures"].any():
            chosen = subsets["gestures"]
            centre = np.array([np.mean(jitter_band(table[i]), axis=0) for i in np.array(ids, dtype=object)[chosen]])
            predicted, truth = np.array(angles)[chosen], labels[chosen]
            by_joint = {level: [JOINT_NAMES.index(name) for name in JOINT_NAMES if name.endswith(level)]
                        for level in ("mcp", "pip", "dip")}
            print(f"{kind}, gestures: follows {jitter_followed(predicted, truth, centre):.2f} of the jitter ("
                  + ", ".join(f"{level.upper()}s {jitter_followed(predicted[:, j], truth[:, j], centre[:, j]):.2f}"
                              for level, j in by_joint.items()) + ")")


def jitter_followed(predicted: np.ndarray, truth: np.ndarray, centre: np.ndarray) -> float:
    """Least-squares slope through the origin of (predicted - centre) on (truth - centre), over all joints."""
    jitter = (truth - centre).ravel()
    return float(np.dot((predicted - centre).ravel(), jitter) / np.dot(jitter, jitter))


if __name__ == "__main__":
    main()
