"""What a keypoint pipeline would ask of its 2-D keypoints: angles measured from keypoints triangulated out of the
three views, with pixel noise added, no network.

Usage: .venv/bin/python scripts/keypoint_ceiling.py DATASET [--max-samples N] [--noise PX [PX ...]]
                                                    [--hidden-factor K] [--seed S]
The labels of operator-hand renders are measured from the hand's 21 keypoints (docs/dataset.md), and keypoints.csv
gives each keypoint in 3-D and in each view's pixels. So a pipeline that found each keypoint in the views and
triangulated it would measure the angles the way the labels are made. This script does that with the true pixels
plus Gaussian noise of PX pixels (per axis, in the images as saved) and prints the MAE of the angles against the
labels, for the jittered gestures and the random poses apart:
- "exact cameras": each view's projection fitted to that sample's own 21 keypoints (the renderer jitters the
  cameras per sample, so this is a rig calibrated for each frame);
- "one calibration": each view's projection fitted once to all samples' keypoints, as a rig calibrated once would
  be; the per-sample camera jitter is then an error of its own.
Each keypoint is triangulated from the views that see it, or from all three when fewer than two do, with the noise of
a hidden keypoint K times as large (--hidden-factor): a network guesses an occluded keypoint worse. Angles are clipped
to the labels' range. Noise 0 with exact cameras gives back the labels: the check that the geometry is right.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

from theta_sim.dataset.labels import load_labels, sample_kinds
from theta_sim.dataset.layout import read_keypoint_pixels, read_keypoint_visibility, read_keypoints_rig
from theta_sim.errors import ThetaSimError, exit_status
from theta_sim.joints import JOINT_NAMES, LEVELS, MAX_INTERIOR_DEG, MIN_INTERIOR_DEG
from theta_sim.operator.keypoints import measure_angles
from theta_sim.operator.layout import KEYPOINT_NAMES
from theta_sim.twin.cameras import CAMERA_NAMES

NOISE_PX = (0.0, 0.5, 1.0, 2.0, 3.0, 4.0)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("data", type=Path, help="an operator-hand render (with keypoints.csv)")
    parser.add_argument("--max-samples", type=int, metavar="N", help="only the first N samples")
    parser.add_argument("--noise", type=float, nargs="+", default=NOISE_PX, metavar="PX",
                        help="standard deviations of the pixel noise, per axis (default: %(default)s)")
    parser.add_argument("--hidden-factor", type=float, default=3.0, metavar="K",
                        help="a hidden keypoint's noise over a seen one's (default: %(default)s)")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    return exit_status(report, args, prog=Path(__file__).name)


def fit_projection(points: np.ndarray, pixels: np.ndarray) -> np.ndarray:
    """The 3x4 pinhole projection taking ``points`` (N x 3) to ``pixels`` (N x 2), least squares (DLT, N >= 6)."""
    rows = []
    for (x, y, z), (u, v) in zip(points, pixels):
        rows.append([x, y, z, 1, 0, 0, 0, 0, -u * x, -u * y, -u * z, -u])
        rows.append([0, 0, 0, 0, x, y, z, 1, -v * x, -v * y, -v * z, -v])
    # points in metres and pixels in hundreds: scale the columns so the smallest singular vector is well resolved
    scale = np.abs(np.array(rows)).max(axis=0)
    return (np.linalg.svd(np.array(rows) / scale)[2][-1] / scale).reshape(3, 4)


def triangulate(projections: list[np.ndarray], pixels: list[np.ndarray]) -> np.ndarray:
    """One 3-D point from its pixel (u, v) in two or more views with known 3x4 projections (linear DLT)."""
    rows = []
    for projection, (u, v) in zip(projections, pixels):
        rows += [u * projection[2] - projection[0], v * projection[2] - projection[1]]
    point = np.linalg.svd(np.array(rows))[2][-1]
    return point[:3] / point[3]


def reprojection_px(projection: np.ndarray, points: np.ndarray, pixels: np.ndarray) -> np.ndarray:
    """How far (pixels) ``projection`` puts each of ``points`` from its ``pixels``."""
    homogeneous = np.column_stack([points, np.ones(len(points))]) @ projection.T
    return np.linalg.norm(homogeneous[:, :2] / homogeneous[:, 2:] - pixels, axis=1)


def report(args: argparse.Namespace) -> None:
    if args.max_samples is not None and args.max_samples < 1:
        raise ThetaSimError(f"--max-samples takes a whole number of at least 1, not {args.max_samples}")
    if any(noise < 0 for noise in args.noise):
        raise ThetaSimError(f"--noise takes standard deviations in pixels >= 0, got {args.noise}")
    if args.hidden_factor < 1:
        raise ThetaSimError(f"--hidden-factor takes a factor >= 1 (a hidden keypoint is found no better than a seen "
                            f"one), got {args.hidden_factor:g}")
    records = load_labels(args.data).records[: args.max_samples]
    rig, pixels, seen = (read_keypoints_rig(args.data), read_keypoint_pixels(args.data),
                         read_keypoint_visibility(args.data))
    ids = [record.sample_id for record in records]
    missing = [i for i in ids if i not in rig]
    if missing:
        raise ThetaSimError(f"{args.data}: keypoints.csv has no row for {len(missing)} samples of labels.csv "
                            f"(the first: {missing[0]}); render the dataset again or run `theta-sim dataset check`")
    points = np.array([rig[i] for i in ids])  # samples x 21 x 3
    uv = np.array([pixels[i] for i in ids])  # samples x 3 views x 21 x 2
    visible = np.array([[[seen[i][view][k] for k in KEYPOINT_NAMES] for view in CAMERA_NAMES] for i in ids])
    labels = np.array([record.angles for record in records])
    views = range(len(CAMERA_NAMES))
    once = [fit_projection(points.reshape(-1, 3), uv[:, v].reshape(-1, 2)) for v in views]
    # per sample, each view's projection
    cameras = {"exact cameras": [[fit_projection(points[s], uv[s, v]) for v in views] for s in range(len(ids))],
               "one calibration": [once] * len(ids)}
    residual = {name: np.median([reprojection_px(p[v], points[s], uv[s, v]) for s, p in enumerate(per_sample)
                                 for v in views]) for name, per_sample in cameras.items()}
    kinds = sample_kinds(records)
    print(f"{args.data}: {len(ids)} samples; keypoints seen by fewer than two views: "
          f"{(visible.sum(axis=1) < 2).mean():.1%}; camera fit, median reprojection error: exact cameras "
          f"{residual['exact cameras']:.3f} px, one calibration {residual['one calibration']:.2f} px")
    rng = np.random.default_rng(args.seed)
    print("| cameras | pixel noise (px) | gestures: MAE (deg) | random poses: MAE (deg) | MCPs | PIPs | DIPs |")
    print("|---|---:|---:|---:|---:|---:|---:|")
    for name, per_sample in cameras.items():
        for noise in args.noise:
            sigma = np.where(visible, noise, noise * args.hidden_factor)[..., None]
            noisy = uv + rng.normal(size=uv.shape) * sigma
            angles = np.empty_like(labels)
            for s, projections in enumerate(per_sample):
                triangulated = np.empty((len(KEYPOINT_NAMES), 3))
                for k in range(len(KEYPOINT_NAMES)):
                    seeing = np.flatnonzero(visible[s, :, k])
                    seeing = seeing if len(seeing) >= 2 else views
                    triangulated[k] = triangulate([projections[v] for v in seeing], [noisy[s, v, k] for v in seeing])
                angles[s] = measure_angles(triangulated)
            error = np.abs(np.clip(angles, MIN_INTERIOR_DEG, MAX_INTERIOR_DEG) - labels)
            random = error[kinds["random poses"]]
            levels = [random[:, [j for j, name in enumerate(JOINT_NAMES) if name.endswith(level)]].mean()
                      for level in LEVELS]
            print(f"| {name} | {noise:g} | {error[kinds['gestures']].mean():.2f} | {random.mean():.2f} | "
                  + " | ".join(f"{value:.2f}" for value in levels) + " |")


if __name__ == "__main__":
    sys.exit(main())
