"""Run a policy over a dataset of any image size and measure it with the paper's metrics (numpy + onnxruntime)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
from tqdm import tqdm

from theta_sim.dataset.labels import load_labels
from theta_sim.errors import ThetaSimError
from theta_sim.joints import angle_to_bin
from theta_sim.perception.metrics import angle_metrics, confusion
from theta_sim.perception.policy import Policy
from theta_sim.twin.cameras import CAMERA_NAMES


def evaluate(policy: Policy, root: Path, max_samples: int | None = None, progress: bool = True):
    """(metrics dict, confusion matrix) of ``policy`` on the dataset at ``root``."""
    records = load_labels(root).records[:max_samples]
    if not records:
        raise ThetaSimError(f"dataset {root} has no samples to evaluate")
    truth, bins, angles = [], [], []
    for record in tqdm(records, desc=f"evaluating on {Path(root).name}", unit="sample", disable=not progress):
        prediction = policy.predict(read_views(root, record))
        truth.append(record.angles)
        bins.append(prediction.bins)
        angles.append(prediction.angles)
    truth = np.array(truth)
    return angle_metrics(truth, np.array(bins), np.array(angles)), confusion(angle_to_bin(truth), np.array(bins))


def read_views(root: Path, record) -> dict[str, np.ndarray]:
    """A labels.csv record's three views as RGB uint8 by camera name, as Policy.predict takes them; a missing or
    unreadable image is one clear error."""
    import cv2

    views = {}
    for name, relative in zip(CAMERA_NAMES, record.views):
        image = cv2.imread(str(Path(root) / relative), cv2.IMREAD_COLOR)
        if image is None:
            raise ThetaSimError(f"{Path(root) / relative}: missing or unreadable image")
        views[name] = cv2.cvtColor(image, cv2.COLOR_BGR2RGB)
    return views


def confusion_png(matrix: np.ndarray, path: Path) -> Path:
    """The 10 x 10 bin confusion (rows true, columns predicted), each row shaded by its share, counts written."""
    import cv2

    from theta_sim.render.sheets import write_png

    cell, margin = 48, 60
    size = margin + cell * len(matrix)
    image = np.full((size, size, 3), 255, np.uint8)
    shares = matrix / np.maximum(matrix.sum(axis=1, keepdims=True), 1)
    for i in range(len(matrix)):
        for j in range(len(matrix)):
            shade = int(255 - 200 * shares[i, j])
            x, y = margin + j * cell, margin + i * cell
            cv2.rectangle(image, (x, y), (x + cell - 1, y + cell - 1), (shade, shade, 255), -1)
            cv2.putText(image, str(int(matrix[i, j])), (x + 4, y + cell // 2 + 4), cv2.FONT_HERSHEY_SIMPLEX, 0.35,
                        (0, 0, 0), 1, cv2.LINE_AA)
        cv2.putText(image, str(i), (margin - 20, margin + i * cell + cell // 2 + 4), cv2.FONT_HERSHEY_SIMPLEX, 0.4,
                    (0, 0, 0), 1, cv2.LINE_AA)
        cv2.putText(image, str(i), (margin + i * cell + cell // 2 - 4, margin - 10), cv2.FONT_HERSHEY_SIMPLEX, 0.4,
                    (0, 0, 0), 1, cv2.LINE_AA)
    cv2.putText(image, "true bin (rows) x predicted bin (columns)", (margin, 20), cv2.FONT_HERSHEY_SIMPLEX, 0.45,
                (0, 0, 0), 1, cv2.LINE_AA)
    return write_png(path, image)
