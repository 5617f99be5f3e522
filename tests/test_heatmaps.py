"""The training-only keypoint heat maps: where the keypoints land in the crops, the loss, the read-out, training."""

from __future__ import annotations

import csv
import json
import shutil

import numpy as np
import pytest
import torch

from theta_sim.cli import main
from theta_sim.errors import ThetaSimError
from theta_sim.perception.heatmaps import heatmap_error_px, heatmap_loss, move_points, points_in_crops
from theta_sim.perception.models import AngleClassifier


def test_a_keypoint_lands_in_the_crop_where_the_box_puts_it():
    pixels = np.array([[[[110.0, 60.0], [100.0, 40.0]]] * 3], np.float32)  # (1 sample, 3 views, 2 keypoints, 2)
    boxes = np.array([[[100, 40, 140, 80]] * 3], np.int32)  # 40 x 40 view pixels, cut to 96 x 96
    points = points_in_crops(pixels, boxes, 96)
    assert np.allclose(points[0, 0], [[24.0, 48.0], [0.0, 0.0]])


def test_the_augmentation_moves_the_keypoints_with_the_image():
    from theta_sim.perception.train import _augment

    size, point = 48, torch.tensor([30.0, 14.0])
    image = torch.zeros(4, 9, size, size)
    image[:, :, int(point[1]), int(point[0])] = 1.0  # one bright pixel, centred at point + 0.5
    moved, scale, shift = _augment(image, torch.Generator().manual_seed(1))
    predicted = move_points((point + 0.5).expand(4, 3, 1, 2), scale, shift, size)
    for sample in range(4):
        ys, xs = torch.nonzero(moved[sample, 0] > 0, as_tuple=True)
        weights = moved[sample, 0][ys, xs]
        found = torch.stack([(xs.float() + 0.5) @ weights, (ys.float() + 0.5) @ weights]) / weights.sum()
        assert torch.allclose(found, predicted[sample, 0, 0], atol=0.3), (found, predicted[sample, 0, 0])


def _peaked(points: torch.Tensor, cells: int, size: int, sharpness: float) -> torch.Tensor:
    """Heat-map logits peaked at ``points`` (B, 3, K, 2; crop pixels)."""
    centres = (torch.arange(cells) + 0.5) * size / cells
    dx2 = (centres - points[..., :1]) ** 2
    dy2 = (centres - points[..., 1:]) ** 2
    return -sharpness * (dy2[..., :, None] + dx2[..., None, :])


def test_the_heatmap_loss_is_least_at_the_keypoint_and_ignores_keypoints_outside_their_crop():
    torch.manual_seed(0)
    points = torch.rand(2, 3, 21, 2) * 90 + 3
    sigma = 96 / 12  # HEATMAP_SIGMA_CELLS = 1: one cell of the 12 x 12 map
    exact = heatmap_loss(_peaked(points, 12, 96, 1 / (2 * sigma ** 2)), points, 96)
    assert float(exact) < 1e-4  # the target itself: no divergence
    off = heatmap_loss(_peaked(points + 16, 12, 96, 1 / (2 * sigma ** 2)), points, 96)
    assert float(off) > 0.5
    outside = points.clone()
    outside[:, :, :10] = -5.0  # ten keypoints left of the crop: whatever their maps say is not counted
    noisy = _peaked(points, 12, 96, 1 / (2 * sigma ** 2))
    noisy[:, :, :10] = torch.randn(2, 3, 10, 12, 12) * 5
    assert float(heatmap_loss(noisy, outside, 96)) < 1e-4
    assert float(heatmap_loss(noisy, torch.full_like(points, 200.0), 96)) == 0.0  # none inside: no loss
    errors = heatmap_error_px(_peaked(points, 12, 96, 1.0), points, 96)
    assert errors.shape == (2 * 3 * 21,) and float(errors.max()) <= 4 * 2 ** 0.5 + 1e-4  # within half a cell


@pytest.mark.parametrize("fusion", ["stack", "views"])
def test_the_heatmap_read_out_has_a_map_per_view_and_keypoint_and_learns(fusion):
    torch.manual_seed(0)
    model = AngleClassifier(0.35, fusion=fusion, heatmaps=21)
    views, points = torch.rand(4, 9, 96, 96), torch.rand(4, 3, 21, 2) * 96
    optimiser = torch.optim.Adam(model.parameters(), lr=3e-3)
    losses = []
    for _ in range(25):
        logits, maps = model(views, with_heatmaps=True)
        loss = heatmap_loss(maps, points, 96)
        optimiser.zero_grad()
        loss.backward()
        optimiser.step()
        losses.append(loss.item())
    assert logits.shape == (4, 15, 10) and maps.shape == (4, 3, 21, 12, 12)
    assert losses[-1] < losses[0] / 2
    model.eval()
    assert torch.equal(model(views), model(views, with_heatmaps=True)[0])  # the read-out does not touch the logits
    with pytest.raises(ThetaSimError, match="without a heat-map read-out"):
        AngleClassifier(0.35)(views, with_heatmaps=True)


def test_keypoint_pixels_are_read_per_view_in_label_order(tiny_data):
    from theta_sim.perception.training_data import keypoint_pixels

    with open(tiny_data / "keypoints.csv", newline="") as handle:
        rows = list(csv.DictReader(handle))
    pixels = keypoint_pixels([tiny_data], 4)
    assert pixels.shape == (4, 3, 21, 2)
    row = rows[3]
    assert np.allclose(pixels[3, 2, -1], [float(row["right_pinky_tip_u"]), float(row["right_pinky_tip_v"])])
    assert np.allclose(pixels[3, 0, 0], [float(row["front_wrist_u"]), float(row["front_wrist_v"])])


def test_a_keypoint_pixel_that_is_not_a_number_is_a_clear_error(tiny_data, tmp_path):
    from theta_sim.dataset.layout import read_keypoint_pixels

    broken = tmp_path / "broken"
    shutil.copytree(tiny_data, broken)
    lines = (broken / "keypoints.csv").read_text().splitlines()
    header = lines[0].split(",")
    cells = lines[1].split(",")
    cells[header.index("left_thumb_tip_u")] = "n/a"
    (broken / "keypoints.csv").write_text("\n".join([lines[0], ",".join(cells), *lines[2:]]) + "\n")
    with pytest.raises(ThetaSimError, match="line 2: a keypoint's pixel cell is not a number"):
        read_keypoint_pixels(broken)


def test_the_crop_boxes_are_the_boxes_the_views_were_cut_with(tiny_data):
    import cv2

    from theta_sim.dataset.labels import load_labels
    from theta_sim.perception.crop import HandCrop
    from theta_sim.perception.train import TrainConfig
    from theta_sim.perception.training_data import load_crop_arrays

    config = TrainConfig(crop_size=32, max_samples=3)  # ground-truth masks
    views, _, _, _, boxes = load_crop_arrays([tiny_data], config, progress=False, workers=1)
    assert boxes.shape == (3, 3, 4) and boxes.dtype == np.int32
    record = load_labels(tiny_data).records[2]
    mask = cv2.imread(str(tiny_data / record.masks[1]), cv2.IMREAD_GRAYSCALE) > 127
    assert tuple(boxes[2, 1]) == HandCrop(32).box(mask)


def test_training_with_heatmaps_reports_their_error_and_keeps_them_out_of_the_policy(tiny_data, tiny_policy,
                                                                                    tmp_path):
    import onnxruntime as ort

    from theta_sim.perception.policy import Policy

    out = tmp_path / "heatmaps"
    assert main(["train", "--data", str(tiny_data), "--out", str(out), "--model", "classifier", "--crop", "32",
                 "--crop-masks", str(tiny_policy), "--epochs", "1", "--batch", "8", "--width", "0.35",
                 "--augment", "--heatmap-loss", "1", "--quiet"]) == 0
    assert json.loads((out / "metrics-classifier.json").read_text())[-1]["val_heatmap_px"] > 0
    assert any(name.startswith("heatmaps.") for name in
               torch.load(out / "checkpoint-classifier.pt", weights_only=False)["model"])
    outputs = ort.InferenceSession(str(out / "classifier.onnx")).get_outputs()
    assert [o.name for o in outputs] == ["logits"]  # the read-out is not exported
    Policy(out)
    # without a crop there is no crop to draw the keypoints in
    assert main(["train", "--data", str(tiny_data), "--out", str(tmp_path / "refused"), "--model", "classifier",
                 "--size", "48x48", "--heatmap-loss", "1", "--quiet"]) == 2
