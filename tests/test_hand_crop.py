"""The hand crop: a square box in camera pixels at any view size, stray blobs ignored, training and policy alike."""

from __future__ import annotations

import numpy as np
import pytest

from theta_sim.errors import ThetaSimError
from theta_sim.perception.crop import HandCrop, main_blobs, upscale_mask


def _hand(width: int, height: int, box: tuple[float, float, float, float]) -> np.ndarray:
    """A bool mask with one rectangle, ``box`` in fractions of the view (x0, y0, x1, y1)."""
    mask = np.zeros((height, width), bool)
    x0, y0, x1, y1 = box
    mask[round(y0 * height):round(y1 * height), round(x0 * width):round(x1 * width)] = True
    return mask


def test_the_box_is_square_in_camera_pixels_whatever_the_view_size():
    crop = HandCrop(size=32, margin=1.0)
    # The same hand, a quarter of the frame wide and a third tall, in a 640x480 view and a squeezed 224x224 one.
    native = crop.box(_hand(640, 480, (0.25, 0.25, 0.5, 0.5833)))
    x0, y0, x1, y1 = native
    assert (x1 - x0, y1 - y0) == (160, 160)  # square, the taller side
    x0, y0, x1, y1 = crop.box(_hand(224, 224, (0.25, 0.25, 0.5, 0.5833)))
    assert y1 - y0 == 75 and x1 - x0 == 56  # 160 camera pixels: 224/480 tall, 224/640 wide
    assert crop.box(np.zeros((48, 64), bool)) == (0, 0, 64, 48)  # no hand: the whole view


def test_the_cut_keeps_the_hand_blackens_the_rest_and_pads_at_the_edge():
    image = np.full((120, 160, 3), 200, np.uint8)
    mask = _hand(160, 120, (0.0, 0.25, 0.25, 0.75))  # touches the left edge: the box runs off the view
    cut = HandCrop(size=24, margin=1.2).cut(image, mask)
    assert cut.shape == (24, 24, 3) and cut.dtype == np.uint8
    assert cut[12, 12].tolist() == [200, 200, 200]  # the hand's centre is the cut's centre
    assert cut[12, 0].tolist() == [0, 0, 0]  # outside the view: black
    assert cut[0, 12].tolist() == [0, 0, 0]  # inside the box but not the hand: black


def test_a_stray_blob_does_not_stretch_the_box():
    mask = _hand(100, 100, (0.4, 0.4, 0.6, 0.7))
    mask[2:4, 2:4] = True  # four false-positive pixels in a corner
    assert not main_blobs(mask)[3, 3] and main_blobs(mask)[50, 50]
    crop = HandCrop(size=16, margin=1.0)
    assert crop.box(main_blobs(mask)) == crop.box(_hand(100, 100, (0.4, 0.4, 0.6, 0.7)))


def test_upscaled_masks_stay_binary_and_keep_their_place():
    mask = _hand(40, 30, (0.25, 0.2, 0.5, 0.8))
    big = upscale_mask(mask, 160, 120)
    assert big.dtype == bool and big.shape == (120, 160)
    assert big[60, 60] and not big[60, 100]


def test_bad_crop_settings_are_refused():
    with pytest.raises(ThetaSimError, match="margin"):
        HandCrop(size=96, margin=0.5)
    with pytest.raises(ThetaSimError, match="size, margin and frame_aspect"):
        HandCrop.from_dict({"size": 96})
