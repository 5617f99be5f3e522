"""From bin logits to angles: the calibrated distribution over the 10 bins and its expected value (numpy only).

The paper classifies each joint into one of 10 bins and names the steps as a limitation; the expected value of the
softmax over the bin centres gives continuous angles from the same logits (reported as MAE in degrees).
"""

from __future__ import annotations

import numpy as np

from theta_sim.joints import bin_centres_deg

TEMPERATURE = 2.0  # the paper's softmax temperature at inference (Sec. III-C)


def softmax(logits: np.ndarray, temperature: float = TEMPERATURE) -> np.ndarray:
    """Softmax over the last axis (the bins) of logits / temperature."""
    scaled = np.asarray(logits, dtype=np.float64) / temperature
    scaled -= scaled.max(axis=-1, keepdims=True)
    weights = np.exp(scaled)
    return weights / weights.sum(axis=-1, keepdims=True)


def expected_angles(logits: np.ndarray, temperature: float = TEMPERATURE) -> np.ndarray:
    """(..., 15, 10) logits -> (..., 15) interior degrees: the probability-weighted mean of the bin centres."""
    return softmax(logits, temperature) @ bin_centres_deg()


def predicted_bins(logits: np.ndarray) -> np.ndarray:
    """The most likely bin of each joint (temperature changes confidence, never this)."""
    return np.asarray(logits).argmax(axis=-1)
