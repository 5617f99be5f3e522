"""The paper's metrics over joints x bins, and the mean absolute error in degrees (numpy only).

- accuracy: share of (sample, joint) pairs whose predicted bin is the true bin;
- precision, recall, F1: per class, a class being one (joint, bin) pair, then the unweighted mean over the classes
  that occur in the truth (macro average). A class absent from the truth is left out of all three, even where it
  is predicted: those predictions still count as misses of their true classes, in accuracy and in recall. The
  paper reports precision 0.8906, recall 0.9872, F1 0.9274 without saying how it averaged; this is our definition;
- mae_deg: mean |predicted angle - true angle| over all (sample, joint) pairs, and per joint.
"""

from __future__ import annotations

import numpy as np

from theta_sim.joints import JOINT_NAMES, NUM_BINS, angle_to_bin


def classification_metrics(true_bins: np.ndarray, predicted: np.ndarray) -> dict:
    """accuracy, precision, recall, f1 (macro over joint x bin classes) and per-joint accuracy."""
    true_bins, predicted = np.asarray(true_bins), np.asarray(predicted)
    if true_bins.shape != predicted.shape or true_bins.ndim != 2 or true_bins.shape[1] != len(JOINT_NAMES):
        raise ValueError(f"expected two (samples, 15) bin arrays, got {true_bins.shape} and {predicted.shape}")
    precisions, recalls, f1s = [], [], []
    for j in range(len(JOINT_NAMES)):
        for b in range(NUM_BINS):
            is_true, is_predicted = true_bins[:, j] == b, predicted[:, j] == b
            hits = np.sum(is_true & is_predicted)
            if not is_true.any():
                continue  # a class absent from the truth has no recall; macro averages over present classes
            recall = hits / is_true.sum()
            precision = hits / is_predicted.sum() if is_predicted.any() else 0.0
            precisions.append(precision)
            recalls.append(recall)
            f1s.append(0.0 if precision + recall == 0 else 2 * precision * recall / (precision + recall))
    return {"accuracy": float(np.mean(true_bins == predicted)), "precision": float(np.mean(precisions)),
            "recall": float(np.mean(recalls)), "f1": float(np.mean(f1s)),
            "per_joint_accuracy": {name: float(np.mean(true_bins[:, j] == predicted[:, j]))
                                   for j, name in enumerate(JOINT_NAMES)}}


def angle_metrics(true_angles: np.ndarray, predicted_bins: np.ndarray, predicted_angles: np.ndarray) -> dict:
    """Everything `theta-sim evaluate` reports, from true angles and the predicted bins and angles."""
    true_angles = np.asarray(true_angles, dtype=float)
    result = classification_metrics(angle_to_bin(true_angles), predicted_bins)
    error = np.abs(np.asarray(predicted_angles, dtype=float) - true_angles)
    result["n_samples"] = int(true_angles.shape[0])
    result["mae_deg"] = float(error.mean())
    result["per_joint"] = {name: {"accuracy": result["per_joint_accuracy"][name], "mae_deg": float(error[:, j].mean())}
                           for j, name in enumerate(JOINT_NAMES)}
    del result["per_joint_accuracy"]
    return result


def confusion(true_bins: np.ndarray, predicted: np.ndarray) -> np.ndarray:
    """10 x 10 counts over all joints: rows the true bin, columns the predicted."""
    matrix = np.zeros((NUM_BINS, NUM_BINS), dtype=np.int64)
    np.add.at(matrix, (np.asarray(true_bins).ravel(), np.asarray(predicted).ravel()), 1)
    return matrix
