"""The hand crop: each view cut to a square around its segmented hand before the classifier sees it (numpy + OpenCV).

Beyond the paper, which feeds the whole 224x224 frame: there the hand is about a third of the frame's height
(measured on theta-sim's rig: a median 96 of 240 rows on 600 views), so most of the classifier's input is black
background. Cutting each view to its hand and resizing the cut to ``size`` x ``size`` gives a 96x96 input about as
many hand pixels as a whole 224x224 view (a median hand of 70 x 84 against 56 x 90) from a fifth of the input
pixels, and makes the input independent of where the hand is and of the subject's hand size.

The box is square in the camera's own pixels: a view of any size shows a frame of ``frame_aspect`` (the rig's and the
paper's webcams are 640x480), so a 224x224 view, squeezed horizontally, gets a box 0.75 as wide as tall and its cut
looks like a 640x480 one's. Training (theta_sim.perception.training_data) and live inference
(theta_sim.perception.policy) both crop with :meth:`HandCrop.cut_upscaled_with_box` (through
``policy.classifier_crops_with_boxes``).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

from theta_sim.errors import ThetaSimError
from theta_sim.twin.cameras import CAMERAS

FRAME_ASPECT = CAMERAS[0].width / CAMERAS[0].height  # the rig's webcams' frame, 640 / 480
KEEP_COMPONENT_SHARE = 0.1  # mask blobs smaller than this share of the largest are stray pixels, not a finger


@dataclass(frozen=True)
class HandCrop:
    size: int = 96  # side of the cut the classifier sees, pixels
    margin: float = 1.15  # box side over the hand's larger extent
    frame_aspect: float = FRAME_ASPECT

    def __post_init__(self) -> None:
        if self.size < 8 or not self.margin >= 1.0 or not self.frame_aspect > 0:
            raise ThetaSimError(f"a hand crop needs size >= 8, margin >= 1 and a positive frame aspect, got {self}")

    def to_dict(self) -> dict:
        return asdict(self)

    @classmethod
    def from_dict(cls, data: dict) -> HandCrop:
        try:
            return cls(int(data["size"]), float(data["margin"]), float(data["frame_aspect"]))
        except (KeyError, TypeError, ValueError) as error:
            raise ThetaSimError(f"a hand crop needs size, margin and frame_aspect, got {data!r} ({error})") from None

    def box(self, mask: np.ndarray) -> tuple[int, int, int, int]:
        """(x0, y0, x1, y1) in the mask's pixels, square in the camera's pixels; the whole view when no hand."""
        ys, xs = np.nonzero(mask)
        extent = None if len(xs) == 0 else (xs.min(), ys.min(), xs.max() + 1, ys.max() + 1)
        return self._box(extent, mask.shape)

    def _box(self, extent: tuple[int, int, int, int] | None, shape: tuple[int, int]) -> tuple[int, int, int, int]:
        """box() from the hand's extent (x_min, y_min, x_end, y_end), None when there is no hand."""
        height, width = shape
        if extent is None:
            return 0, 0, width, height
        left, top, right, bottom = extent
        squeeze = (width / height) / self.frame_aspect  # view pixels per camera pixel across, relative to down
        centre_x, centre_y = (left + right) / 2, (top + bottom) / 2
        side = max((right - left) / squeeze, bottom - top) * self.margin
        box_width, box_height = max(1, round(side * squeeze)), max(1, round(side))
        x0, y0 = round(centre_x - box_width / 2), round(centre_y - box_height / 2)
        return x0, y0, x0 + box_width, y0 + box_height

    def cut(self, image: np.ndarray, mask: np.ndarray) -> np.ndarray:
        """The masked hand of ``image`` (RGB uint8 H x W x 3; ``mask`` bool H x W) as uint8 size x size x 3:
        pixels outside the hand black, the box's part outside the view black."""
        if image.shape[:2] != mask.shape:
            raise ThetaSimError(f"hand crop: image {image.shape[:2]} and mask {mask.shape} differ in size")
        mask, extent = _main_blobs_and_extent(mask)
        return self._cut(image, mask, self._box(extent, mask.shape))

    def cut_upscaled(self, image: np.ndarray, small_mask: np.ndarray) -> np.ndarray:
        """:meth:`cut` with the mask found at a smaller size (the segmenter's): stray blobs are dropped and the
        hand's extent found at that size, where it costs a tenth, then the mask is scaled up to the image."""
        return self.cut_upscaled_with_box(image, small_mask)[0]

    def cut_upscaled_with_box(self, image: np.ndarray, small_mask: np.ndarray):
        """:meth:`cut_upscaled` and the box it cut, (x0, y0, x1, y1) in ``image``'s pixels: training maps the
        hand's keypoints into the cut with it."""
        height, width = image.shape[:2]
        small_mask, extent = _main_blobs_and_extent(small_mask)
        if extent is not None:
            sx, sy = width / small_mask.shape[1], height / small_mask.shape[0]
            extent = (extent[0] * sx, extent[1] * sy, extent[2] * sx, extent[3] * sy)
        box = self._box(extent, (height, width))
        return self._cut(image, upscale_mask(small_mask, width, height), box), box

    def _cut(self, image: np.ndarray, mask: np.ndarray, box: tuple[int, int, int, int]) -> np.ndarray:
        import cv2

        x0, y0, x1, y1 = box
        height, width = mask.shape
        canvas = np.zeros((y1 - y0, x1 - x0, 3), np.uint8)
        sx0, sy0, sx1, sy1 = max(x0, 0), max(y0, 0), min(x1, width), min(y1, height)
        if sx1 > sx0 and sy1 > sy0:
            keep = mask[sy0:sy1, sx0:sx1].view(np.uint8)  # bool and uint8 share their bytes: no copy
            cv2.copyTo(image[sy0:sy1, sx0:sx1], keep, canvas[sy0 - y0:sy1 - y0, sx0 - x0:sx1 - x0])
        return shrink_to(canvas, self.size, self.size)


def shrink_to(image: np.ndarray, width: int, height: int) -> np.ndarray:
    """``image`` resized to width x height: area-averaged when shrinking, halving exactly while it is at least twice
    the size (a whole-factor INTER_AREA is a plain box average, several times faster than an odd factor), linear
    when growing. Live inference and training both shrink their views and crops with it."""
    import cv2

    while image.shape[0] >= 2 * height and image.shape[1] >= 2 * width:
        image = cv2.resize(image, (image.shape[1] // 2, image.shape[0] // 2), interpolation=cv2.INTER_AREA)
    if image.shape[:2] == (height, width):
        return image
    shrinking = image.shape[0] > height
    return cv2.resize(image, (width, height), interpolation=cv2.INTER_AREA if shrinking else cv2.INTER_LINEAR)


def main_blobs(mask: np.ndarray) -> np.ndarray:
    """``mask`` without stray blobs: the connected parts at least KEEP_COMPONENT_SHARE of the largest one's area,
    so a false positive in the background does not stretch the box."""
    return _main_blobs_and_extent(mask)[0]


def _main_blobs_and_extent(mask: np.ndarray):
    """main_blobs() and the kept parts' extent (x_min, y_min, x_end, y_end), None if no hand: the extent comes from
    the component statistics, so the cut needs no second pass over the full-size mask (it runs every frame)."""
    import cv2

    count, labels, stats, _ = cv2.connectedComponentsWithStats(mask.astype(np.uint8), connectivity=8)
    if count == 1:  # background alone
        return mask.astype(bool), None
    areas = stats[1:, cv2.CC_STAT_AREA]
    kept = np.zeros(count, bool)  # per label: keep it? (a table lookup: np.isin is ten times slower here)
    kept[1:] = areas >= KEEP_COMPONENT_SHARE * areas.max()
    boxes = stats[kept, :4]  # left, top, width, height of each kept part
    extent = (boxes[:, 0].min(), boxes[:, 1].min(), (boxes[:, 0] + boxes[:, 2]).max(),
              (boxes[:, 1] + boxes[:, 3]).max())
    return (mask.astype(bool) if count == 2 else kept[labels]), extent


def upscale_mask(mask: np.ndarray, width: int, height: int) -> np.ndarray:
    """A bool mask resized to width x height with smooth edges (linear, then > 0.5), as the crop cuts at the
    view's own resolution from a mask found at the segmenter's."""
    import cv2

    if mask.shape == (height, width):
        return mask.astype(bool)
    return cv2.resize(mask.astype(np.float32), (width, height), interpolation=cv2.INTER_LINEAR) > 0.5
