"""A training-only dense target for the classifier: where each hand keypoint lies in each view's crop (beyond the
paper).

The bin loss says once per joint how bent it is; nothing tells the network where the fingers are in the crops, and
it does not learn to read them (docs/perception.md: it fits the random poses of its own training split no better
than those it never saw). This target asks, per view, for a heat map of each of the 21 keypoints, a Gaussian
around the keypoint's pixel in the crop, read out from the classifier's stride-8 and stride-16 features
(models.AngleClassifier's ``heatmaps``). Keypoints come from keypoints.csv's u, v, moved into the crop by the box
it was cut with. The read-out is dropped at export, so the policy and its speed are unchanged. Hidden keypoints
count too: where a hidden joint is follows from the visible ones, which is what the angles need as well.

The loss is the KL divergence from the target to the predicted softmax over the map's cells, averaged over the
keypoints that fall inside their crop.
"""

from __future__ import annotations

import numpy as np
import torch

HEATMAP_SIGMA_CELLS = 1.0  # the target's standard deviation, in cells of the stride-8 map (8 crop pixels)


def points_in_crops(pixels: np.ndarray, boxes: np.ndarray, size: int) -> np.ndarray:
    """Keypoints (N, 3 views, K, 2) in their view's pixels -> the same in pixels of the ``size`` x ``size`` crop
    cut from box (N, 3, 4) = (x0, y0, x1, y1); the cut box is resized to the crop whole."""
    boxes = boxes.astype(np.float32)[:, :, None, :]
    origin, extent = boxes[..., :2], boxes[..., 2:] - boxes[..., :2]
    return ((pixels - origin) / extent * size).astype(np.float32)


def move_points(points: torch.Tensor, scale: torch.Tensor, shift: torch.Tensor, size: int) -> torch.Tensor:
    """Crop keypoints (B, 3, K, 2) moved as train._augment moves the image: in normalised coordinates (-1 .. 1
    over the crop) the augmented image at n shows the original at n / scale + shift."""
    normalised = points * (2 / size) - 1
    moved = (normalised - shift[:, None, None, :]) * scale[:, None, None, None]
    return (moved + 1) * (size / 2)


def _cell_centres(cells: int, size: int) -> torch.Tensor:
    return (torch.arange(cells, dtype=torch.float32) + 0.5) * (size / cells)


def _inside(points: torch.Tensor, size: int) -> torch.Tensor:
    return ((points >= 0) & (points < size)).all(dim=-1)


def heatmap_loss(logits: torch.Tensor, points: torch.Tensor, size: int) -> torch.Tensor:
    """Mean KL divergence from Gaussian targets at ``points`` (B, 3, K, 2; crop pixels) to the softmax over each
    map of ``logits`` (B, 3, K, h, w), over the keypoints inside their crop (0 when there is none)."""
    _, _, _, height, width = logits.shape
    sigma = HEATMAP_SIGMA_CELLS * size / width
    xs, ys = _cell_centres(width, size), _cell_centres(height, size)
    dx2 = (xs - points[..., :1]) ** 2  # (B, 3, K, w)
    dy2 = (ys - points[..., 1:]) ** 2  # (B, 3, K, h)
    target = torch.exp(-(dy2[..., :, None] + dx2[..., None, :]) / (2 * sigma ** 2)).flatten(3)
    target = target / target.sum(-1, keepdim=True).clamp_min(1e-12)
    log_predicted = torch.log_softmax(logits.flatten(3), dim=-1)
    divergence = (torch.xlogy(target, target) - target * log_predicted).sum(-1)
    inside = _inside(points, size).float()
    return (divergence * inside).sum() / inside.sum().clamp_min(1)


def heatmap_error_px(logits: torch.Tensor, points: torch.Tensor, size: int) -> torch.Tensor:
    """Per keypoint inside its crop, the distance (crop pixels) from its place to the centre of its map's most
    likely cell: the read-out's error, for the training metrics."""
    _, _, _, height, width = logits.shape
    best = logits.flatten(3).argmax(-1)
    found = torch.stack([_cell_centres(width, size)[best % width], _cell_centres(height, size)[best // width]], -1)
    return (found - points).norm(dim=-1)[_inside(points, size)]
