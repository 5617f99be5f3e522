"""What bin accuracy on jittered gestures asks of a classifier: two reference predictors, no network.

Usage: .venv/bin/python scripts/jitter_ceiling.py [--samples N] [--seed S]
The held-out gesture sets jitter each of the 40 gestures' 15 angles by up to +-5 deg (``jitter_angles``), and the
bins are 9 deg wide, so a label often lies on the other side of a bin edge from its gesture's nominal angle.
Prints:
- the accuracy of a predictor that knows which gesture it sees but not the jitter (it answers each joint's most
  frequent bin for that gesture), and its MAE (it answers the middle of each angle's jitter band);
- the accuracy of a predictor that sees the true angle with Gaussian noise of a given standard deviation.
A classifier near the first figures has learned to recognise the gestures, not to measure the angles.
"""

from __future__ import annotations

import argparse

import numpy as np

from theta_sim.gestures import JITTER_DEG, jitter_angles, jitter_band, load_gestures
from theta_sim.joints import MAX_INTERIOR_DEG, MIN_INTERIOR_DEG, NUM_BINS, angle_to_bin

NOISE_DEG = (0.5, 1.0, 2.0, 3.0, 4.0)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--samples", type=int, default=2000, help="jittered samples per gesture (default %(default)s)")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    rng = np.random.default_rng(args.seed)
    nominal = np.stack([gesture.array for gesture in load_gestures()])
    truth = np.concatenate([jitter_angles(np.tile(angles, (args.samples, 1)), rng) for angles in nominal])
    true_bins = angle_to_bin(truth)
    per_gesture = true_bins.reshape(len(nominal), args.samples, -1)
    # Each joint's most frequent bin for its gesture: the best a jitter-blind predictor can answer.
    modal = np.stack([[np.bincount(column, minlength=NUM_BINS).argmax() for column in gesture.T]
                      for gesture in per_gesture])
    blind_accuracy = float((per_gesture == modal[:, None, :]).mean())
    centre = np.mean(jitter_band(nominal), axis=0)
    blind_mae = float(np.abs(truth - np.repeat(centre, args.samples, axis=0)).mean())
    print(f"{len(nominal)} gestures x {args.samples} jittered samples (+-{JITTER_DEG:g} deg), 9 deg bins")
    print(f"knows the gesture, not the jitter: bin accuracy {blind_accuracy:.4f}, MAE {blind_mae:.2f} deg")
    for sigma in NOISE_DEG:
        seen = np.clip(truth + rng.normal(0.0, sigma, truth.shape), MIN_INTERIOR_DEG, MAX_INTERIOR_DEG)
        accuracy = float((angle_to_bin(seen) == true_bins).mean())
        print(f"sees the angle with {sigma:.1f} deg Gaussian noise: bin accuracy {accuracy:.4f}")


if __name__ == "__main__":
    main()
