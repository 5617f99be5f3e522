"""Is a policy's error where the cameras cannot see? Its angle error per joint, split by how many of the three views
see the keypoint that the joint moves (an MCP moves the PIP keypoint, a PIP the DIP, a DIP the fingertip; the
thumb's three hinges its MCP, IP and tip keypoints), from the dataset's keypoints.csv (operator-hand renders).

Usage: .venv/bin/python scripts/error_by_visibility.py DATASET [--policy POLICY] [--max-samples N]
Runs the full pipeline (Policy.predict) on each sample and prints, for the random poses and the jittered gestures
apart: the share of joints and the MAE (expected angles, degrees) for each count of views, 0 to 3, overall and for
the MCP, PIP and DIP joints. If the error fell as more views see a joint, occlusion would bound it; if it does not,
the classifier does not read what the views show. A keypoint counts as seen when the renderer found it unoccluded
in that view (render_job, docs/dataset.md); the segment beside it may still be hidden in part. Use a validation
set, not a held-out test set.
"""

from __future__ import annotations

import argparse
import csv
from pathlib import Path

import numpy as np

import theta_sim  # noqa: F401  (MUJOCO_GL default, thread settings)
from theta_sim.dataset.labels import load_labels
from theta_sim.dataset.layout import KEYPOINT_COLUMNS, KEYPOINTS_CSV, RANDOM_POSE_GESTURE_ID
from theta_sim.errors import ThetaSimError, exit_status
from theta_sim.joints import JOINT_NAMES, LEVELS
from theta_sim.operator.layout import FINGER_KEYPOINT_PREFIX, KEYPOINT_NAMES
from theta_sim.perception.policy import Policy
from theta_sim.twin.cameras import CAMERA_NAMES

# the keypoints along each digit after its three hinges, in the order of LEVELS (mcp, pip, dip): what each joint moves
MOVED_KEYPOINT = {"thumb": ("thumb_mcp", "thumb_ip", "thumb_tip"),
                  **{digit: tuple(f"{prefix}_{k}" for k in ("pip", "dip", "tip"))
                     for digit, prefix in FINGER_KEYPOINT_PREFIX.items()}}
assert all(k in KEYPOINT_NAMES for moved in MOVED_KEYPOINT.values() for k in moved)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("data", type=Path)
    parser.add_argument("--policy", help="policy folder or shipped name (default: the shipped policy)")
    parser.add_argument("--max-samples", type=_at_least_one, metavar="N", help="only the first N samples")
    args = parser.parse_args()
    return exit_status(report, args, prog=Path(__file__).name)


def _at_least_one(text: str) -> int:
    if not text.isdigit() or int(text) < 1:
        raise argparse.ArgumentTypeError(f"must be a whole number >= 1, not {text!r}")
    return int(text)


def _read_rgb(path: Path):
    import cv2

    image = cv2.imread(str(path))
    if image is None:
        raise ThetaSimError(f"{path}: missing or unreadable image")
    return cv2.cvtColor(image, cv2.COLOR_BGR2RGB)


def views_seeing(root: Path) -> dict[str, np.ndarray]:
    """Per sample id, (15,) how many views see the keypoint each joint (JOINT_NAMES order) moves."""
    path = root / KEYPOINTS_CSV
    if not path.is_file():
        raise ThetaSimError(f"{path}: no keypoints (only operator-hand renders have them)")
    with open(path, newline="") as handle:
        reader = csv.DictReader(handle)
        if tuple(reader.fieldnames or ()) != KEYPOINT_COLUMNS:
            raise ThetaSimError(f"{path}: the header is not the keypoint columns of docs/dataset.md")
        columns = [[f"{view}_{MOVED_KEYPOINT[digit][LEVELS.index(level)]}_visible" for view in CAMERA_NAMES]
                   for digit, level in (joint.split("_") for joint in JOINT_NAMES)]
        return {row["sample_id"]: np.array([sum(row[c] == "1" for c in joint) for joint in columns])
                for row in reader}


def report(args: argparse.Namespace) -> None:
    from tqdm import tqdm

    policy = Policy(args.policy)
    seen_by = views_seeing(args.data)
    records = load_labels(args.data).records[:args.max_samples]
    errors, seen, random = [], [], []
    for record in tqdm(records, desc="predicting", unit="sample"):
        if record.sample_id not in seen_by:
            raise ThetaSimError(f"{args.data / KEYPOINTS_CSV}: no keypoints for sample {record.sample_id!r}")
        views = {name: _read_rgb(args.data / view) for name, view in zip(CAMERA_NAMES, record.views)}
        errors.append(np.abs(policy.predict(views).angles - np.array(record.angles)))
        seen.append(seen_by[record.sample_id])
        random.append(record.gesture_id == RANDOM_POSE_GESTURE_ID)
    errors, seen, random = np.array(errors), np.array(seen), np.array(random)
    levels = np.array([joint.split("_")[1] for joint in JOINT_NAMES])
    print(f"{policy.meta['name']} on {args.data} ({len(errors)} samples); share of joints / MAE (deg) by how many "
          f"views see the keypoint the joint moves")
    for kind, rows in (("random poses", random), ("jittered gestures", ~random)):
        if not rows.any():
            continue
        print(f"\n{kind} ({int(rows.sum())}), MAE {errors[rows].mean():.2f} deg")
        counts = " | ".join(f"{n} view{'' if n == 1 else 's'}" for n in range(4))
        print(f"| joints | {counts} |\n|---|" + "---:|" * 4)
        for name, columns in (("all", np.ones(len(JOINT_NAMES), bool)),
                              *((level.upper() + "s", levels == level) for level in LEVELS)):
            cells = []
            for count in range(4):
                chosen = (seen[rows][:, columns] == count)
                cells.append(f"{chosen.mean() * 100:.0f} % / {errors[rows][:, columns][chosen].mean():.1f}"
                             if chosen.any() else "-")
            print(f"| {name} | " + " | ".join(cells) + " |")


if __name__ == "__main__":
    raise SystemExit(main())
