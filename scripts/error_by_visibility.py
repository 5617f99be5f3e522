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
from pathlib import Path

import numpy as np

import theta_sim  # noqa: F401  (MUJOCO_GL default, thread settings)
from theta_sim.arguments import at_least_one
from theta_sim.dataset.labels import load_labels, sample_kinds
from theta_sim.dataset.layout import KEYPOINTS_CSV, read_keypoint_visibility
from theta_sim.errors import ThetaSimError, exit_status
from theta_sim.joints import JOINT_NAMES, LEVELS
from theta_sim.operator.layout import FINGER_KEYPOINT_PREFIX, KEYPOINT_NAMES
from theta_sim.perception.evaluate import read_views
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
    parser.add_argument("--max-samples", type=at_least_one, metavar="N", help="only the first N samples")
    args = parser.parse_args()
    return exit_status(report, args, prog=Path(__file__).name)


def views_seeing(root: Path) -> dict[str, np.ndarray]:
    """Per sample id, (15,) how many views see the keypoint each joint (JOINT_NAMES order) moves."""
    moved = [MOVED_KEYPOINT[digit][LEVELS.index(level)] for digit, level in (j.split("_") for j in JOINT_NAMES)]
    return {sample_id: np.array([sum(views[view][k] for view in CAMERA_NAMES) for k in moved])
            for sample_id, views in read_keypoint_visibility(root).items()}


def report(args: argparse.Namespace) -> None:
    from tqdm import tqdm

    policy = Policy(args.policy)
    seen_by = views_seeing(args.data)
    records = load_labels(args.data).records[:args.max_samples]
    errors, seen = [], []
    for record in tqdm(records, desc="predicting", unit="sample"):
        if record.sample_id not in seen_by:
            raise ThetaSimError(f"{args.data / KEYPOINTS_CSV}: no keypoints for sample {record.sample_id!r}")
        errors.append(np.abs(policy.predict(read_views(args.data, record)).angles - np.array(record.angles)))
        seen.append(seen_by[record.sample_id])
    errors, seen, kinds = np.array(errors), np.array(seen), sample_kinds(records)
    levels = np.array([joint.split("_")[1] for joint in JOINT_NAMES])
    print(f"{policy.meta['name']} on {args.data} ({len(errors)} samples); share of joints / MAE (deg) by how many "
          f"views see the keypoint the joint moves")
    for kind, rows in (("random poses", kinds["random poses"]), ("jittered gestures", kinds["gestures"])):
        if not rows.any():
            continue
        print(f"\n{kind} ({int(rows.sum())}), MAE {errors[rows].mean():.2f} deg")
        counts = " | ".join(f"{n} view{'' if n == 1 else 's'}" for n in range(4))
        print(f"| joints | {counts} |\n|---|" + "---:|" * 4)
        for name, columns in (("all", np.ones(len(JOINT_NAMES), bool)),
                              *((level.upper() + "s", levels == level) for level in LEVELS)):
            kind_seen, kind_errors = seen[rows][:, columns], errors[rows][:, columns]
            cells = [f"{(kind_seen == n).mean() * 100:.0f} % / {kind_errors[kind_seen == n].mean():.1f}"
                     if (kind_seen == n).any() else "-" for n in range(4)]
            print(f"| {name} | " + " | ".join(cells) + " |")


if __name__ == "__main__":
    raise SystemExit(main())
