"""A trained THETA policy: its folder, and live inference with numpy, OpenCV and onnxruntime only (no torch).

    policies/<name>/policy.json      what the policy is: format version, image size, bins, HSV band (or none),
                                     temperature, files, and the metrics of its model card
    policies/<name>/segmenter.onnx   RGB (N, 3, H, W) ImageNet-normalised -> (N, 2, H, W) hand / background logits
    policies/<name>/classifier.onnx  stack_views layout (N, 9, H, W) in [0, 1] -> (N, 15, 10) bin logits
    policies/<name>/MODEL_CARD.md    how it was trained and how well it does on held-out renders

The pipeline (paper, Sec. III): each view resized to the policy's size, segmented (soft mask > 0.5, then a
morphological opening and closing), optionally HSV-filtered (the band saved with the policy), the background set to
black, the three views stacked in CAMERA_NAMES order, classified; angles are the expected value of the softmax
(temperature T) over the bin centres, bins its argmax. A policy with a ``crop`` (format version 2) cuts each view to
a square around its hand, at the view's own resolution, before stacking (theta_sim.perception.crop).
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from theta_sim.errors import ThetaSimError
from theta_sim.joints import NUM_BINS, NUM_JOINTS, bin_edges_deg
from theta_sim.perception import architectures
from theta_sim.perception.bins import TEMPERATURE, expected_angles, predicted_bins
from theta_sim.perception.crop import HandCrop, shrink_to
from theta_sim.perception.hsv import HsvBand
from theta_sim.perception.views import stack_views
from theta_sim.twin.cameras import CAMERA_NAMES

POLICY_DIR = Path(__file__).resolve().parents[2] / "policies"
POLICY_JSON = "policy.json"
FORMAT = "theta-sim-policy"
FORMAT_VERSION = 2  # 2 added the hand crop; version 1 policies (whole views) still load
READABLE_VERSIONS = (1, 2)
DEFAULT_POLICY = "theta-crop"
MASK_THRESHOLD = 0.5  # the paper's soft-mask threshold
MORPHOLOGY_PX = 3
SEGMENTER_MEAN = np.array(architectures.SEGMENTER_MEAN, np.float32)
SEGMENTER_STD = np.array(architectures.SEGMENTER_STD, np.float32)
_LOGIT_THRESHOLD = float(np.log(MASK_THRESHOLD / (1 - MASK_THRESHOLD)))
_NORMALISE_SCALE = (1 / (255 * SEGMENTER_STD)).astype(np.float32)  # per channel: x * scale + offset
_NORMALISE_OFFSET = (-SEGMENTER_MEAN / SEGMENTER_STD).astype(np.float32)


@dataclass(frozen=True)
class Prediction:
    angles: np.ndarray  # (15,) interior degrees, JOINT_NAMES order (expected value)
    bins: np.ndarray  # (15,) argmax bins
    logits: np.ndarray  # (15, 10)
    masks: dict[str, np.ndarray]  # per view: the hand mask used (bool, policy size)


def resolve_policy(name_or_path: str | Path | None) -> Path:
    """A policy folder from a path, or a name under policies/ (default: the shipped policy)."""
    if name_or_path is None:
        name_or_path = DEFAULT_POLICY
    path = Path(name_or_path)
    if not path.is_dir() and (POLICY_DIR / str(name_or_path)).is_dir():
        path = POLICY_DIR / str(name_or_path)
    if not path.is_dir():
        shipped = sorted(p.name for p in POLICY_DIR.glob("*") if (p / POLICY_JSON).is_file())
        raise ThetaSimError(f"no policy {name_or_path!r}: not a folder, nor one of the shipped policies "
                            f"({', '.join(shipped) or 'none'})")
    return path


def read_policy_json(folder: Path) -> dict:
    path = folder / POLICY_JSON
    try:
        meta = json.loads(path.read_text())
    except FileNotFoundError:
        raise ThetaSimError(f"{folder} is not a policy: it has no {POLICY_JSON}") from None
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as error:
        raise ThetaSimError(f"{path} is unreadable or not JSON ({error})") from None
    if not isinstance(meta, dict) or meta.get("format") != FORMAT:
        found = meta.get("format") if isinstance(meta, dict) else None
        raise ThetaSimError(f"{path} is not a theta-sim policy (format {found!r})")
    if meta.get("format_version") not in READABLE_VERSIONS:
        raise ThetaSimError(f"{path}: policy format version {meta.get('format_version')!r}; this theta-sim reads "
                            f"versions {', '.join(map(str, READABLE_VERSIONS))}")
    edges = meta.get("bin_edges_deg")
    if edges is None or not np.allclose(edges, bin_edges_deg()):
        raise ThetaSimError(f"{path}: its bins {edges} are not this theta-sim's 10 bins over [90, 180]")
    size, files = meta.get("image_size"), meta.get("files")
    if not (isinstance(size, list) and len(size) == 2 and all(isinstance(n, int) and n > 0 for n in size)):
        raise ThetaSimError(f"{path}: image_size {size!r} is not [width, height] in pixels")
    if not (isinstance(files, dict) and all(isinstance(files.get(role), str) for role in ("segmenter", "classifier"))):
        raise ThetaSimError(f"{path}: files {files!r} does not name a segmenter and a classifier file")
    if not all(isinstance(meta.get(role), dict) for role in ("segmenter", "classifier")):
        raise ThetaSimError(f"{path}: it does not describe its segmenter and classifier")
    return meta


def _session(path: Path, threads: int, role: str):
    """An onnxruntime CPU session for a policy's ``role`` model; a missing or broken file is one clear error."""
    import onnxruntime as ort

    options = ort.SessionOptions()
    options.intra_op_num_threads, options.inter_op_num_threads = threads, 1
    # trained weights leave denormal activations, which x86 computes slowly; flushing them changes no decision
    options.add_session_config_entry("session.set_denormal_as_zero", "1")
    # two sessions run one after the other: a session's threads spinning after its run steal the other's cores
    options.add_session_config_entry("session.intra_op.allow_spinning", "0")
    try:
        return ort.InferenceSession(str(path), options, providers=["CPUExecutionProvider"])
    except Exception as error:  # onnxruntime raises its own exception types for missing and broken files
        raise ThetaSimError(f"cannot load the policy's {role} {path}: {type(error).__name__}: "
                            f"{str(error).splitlines()[0]}") from None


class HandSegmenter:
    """The segmentation stage alone: an ONNX segmenter run at its size (width, height), its soft mask thresholded
    and cleaned, then HSV-filtered when a band is given. Policies run it; training runs it to cut its inputs."""

    def __init__(self, path: Path, size: tuple[int, int], hsv_band: HsvBand | None = None, threads: int = 2):
        self.session = _session(path, threads, "segmenter")
        self.width, self.height = size
        self.hsv_band = hsv_band

    def resize(self, image: np.ndarray) -> np.ndarray:
        """A view of any size at the segmenter's size, as segment_views resizes it."""
        # A 640x480 view is halved exactly first, so it takes the path a 320x240 training render took.
        return shrink_to(image, self.width, self.height)

    def network_input(self, images: list[np.ndarray]) -> np.ndarray:
        """The (batch, 3, H, W) float32 feed of the segmenter network for RGB images already at its size."""
        # (x / 255 - mean) / std as one multiply-add per pixel, one colour plane at a time straight into the
        # (batch, 3, H, W) layout: four times faster than transposing the whole batch first
        height, width = images[0].shape[:2]
        batch = np.empty((len(images), 3, height, width), np.float32)
        for i, image in enumerate(images):
            for channel in range(3):
                np.multiply(image[:, :, channel], _NORMALISE_SCALE[channel], out=batch[i, channel])
                batch[i, channel] += _NORMALISE_OFFSET[channel]
        return batch

    def segment(self, images: list[np.ndarray]) -> list[np.ndarray]:
        """Hand masks (bool, segmenter size) of RGB images already at the segmenter's size, batched in one run."""
        import cv2

        logits = self.session.run(None, {"image": self.network_input(images)})[0]
        # softmax over the two classes, thresholded: p(hand) > t exactly where logit(hand) - logit(background)
        # exceeds log(t / (1 - t)), so no exponential is needed
        margin = logits[:, 1] - logits[:, 0]
        kernel = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (MORPHOLOGY_PX, MORPHOLOGY_PX))
        masks = []
        for view_margin in margin:
            mask = (view_margin > _LOGIT_THRESHOLD).astype(np.uint8)
            mask = cv2.morphologyEx(cv2.morphologyEx(mask, cv2.MORPH_OPEN, kernel), cv2.MORPH_CLOSE, kernel)
            masks.append(mask.astype(bool))
        return masks

    def segment_views(self, views: dict[str, np.ndarray]):
        """Three RGB uint8 views by camera name (any size) -> in CAMERA_NAMES order the views as given, the same
        resized to the segmenter's size, and their hand masks at that size (segmented, then HSV-filtered)."""
        if not set(CAMERA_NAMES) <= set(views):
            raise ThetaSimError(f"predict needs the views {', '.join(CAMERA_NAMES)}, got {sorted(views)}")
        originals = [_checked_view(name, views[name]) for name in CAMERA_NAMES]
        images = [self.resize(view) for view in originals]
        masks = self.segment(images)
        if self.hsv_band is not None:
            masks = [mask & self.hsv_band.mask(image) for mask, image in zip(masks, images)]
        return originals, images, masks


class Policy:
    """A loaded policy: ``predict(views)`` turns three RGB camera images into 15 joint angles."""

    def __init__(self, name_or_path: str | Path | None = None, threads: int = 2) -> None:
        self.folder = resolve_policy(name_or_path)
        self.meta = read_policy_json(self.folder)
        self.width, self.height = self.meta["image_size"]
        self.temperature = float(self.meta.get("temperature", TEMPERATURE))
        band = self.meta.get("hsv_band")
        crop = self.meta.get("crop")
        self.crop = None if crop is None else HandCrop.from_dict(crop)
        files = self.meta["files"]
        self.segmenter = HandSegmenter(self.folder / files["segmenter"], (self.width, self.height),
                                       None if band is None else HsvBand.from_dict(band), threads)
        self.classifier = _session(self.folder / files["classifier"], threads, "classifier")
        classifier = self.classifier.get_outputs()[0].shape
        if list(classifier[1:]) != [NUM_JOINTS, NUM_BINS]:
            raise ThetaSimError(f"{self.folder}: the classifier outputs {classifier}, not (batch, 15, 10)")

    def hand_views(self, views: dict[str, np.ndarray]) -> tuple[list[np.ndarray], list[np.ndarray]]:
        """What the classifier sees of three views: per view in CAMERA_NAMES order the masked (and, with a crop,
        cut) RGB uint8 image, and the hand mask at the policy's size."""
        originals, images, masks = self.segmenter.segment_views(views)
        return classifier_views(originals, images, masks, self.crop), masks

    def predict(self, views: dict[str, np.ndarray]) -> Prediction:
        """Three RGB uint8 images by camera name (any size; resized to the policy's) -> 15 angles."""
        kept, masks = self.hand_views(views)
        logits = self.classifier.run(None, {"views": stack_views(kept)[None]})[0][0]
        return Prediction(expected_angles(logits, self.temperature), predicted_bins(logits), logits,
                          dict(zip(CAMERA_NAMES, masks)))


def _checked_view(name: str, image: np.ndarray) -> np.ndarray:
    image = np.asarray(image)
    if image.dtype != np.uint8 or image.ndim != 3 or image.shape[2] != 3:
        raise ThetaSimError(f"the {name} view must be RGB uint8 H x W x 3, got {image.dtype} {image.shape}")
    return image


def classifier_views(originals: list[np.ndarray], resized: list[np.ndarray], masks: list[np.ndarray],
                     crop: HandCrop | None) -> list[np.ndarray]:
    """The classifier's three inputs from the views (``originals``, any size), the same resized to the segmenter's
    size and their masks at that size: without a crop the resized views with the background black, with one each
    original view cut around its hand (the mask scaled up to it). Training builds its inputs with this too."""
    if crop is None:
        return [np.where(mask[..., None], image, 0).astype(np.uint8) for mask, image in zip(masks, resized)]
    return classifier_crops_with_boxes(originals, masks, crop)[0]


def classifier_crops_with_boxes(originals: list[np.ndarray], masks: list[np.ndarray], crop: HandCrop):
    """classifier_views with a crop, and the three boxes it cut ((x0, y0, x1, y1) in each original's pixels)."""
    cut = [crop.cut_upscaled_with_box(view, mask) for mask, view in zip(masks, originals)]
    return [image for image, _ in cut], [box for _, box in cut]
