"""The training samples in memory: whole views and masks, or views already masked and cut around the hand (the
cut views kept in a cache so a resumed run does not cut them again), the validation split and the keypoint targets.
theta_sim.perception.train learns from them; `theta-sim train` and scripts/ read them too."""

from __future__ import annotations

import hashlib
import json
import os
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
from tqdm import tqdm

from theta_sim.errors import ThetaSimError
from theta_sim.joints import JOINT_NAMES
from theta_sim.twin.cameras import CAMERA_NAMES

if TYPE_CHECKING:
    from theta_sim.perception.train import TrainConfig

VALIDATION_EVERY = 10  # one sample in ten, by id hash, is the validation split
KEYPOINT_UNIT_M = 0.1  # keypoint targets in tenths of a metre: a hand's keypoints then span about 2 units


def is_validation(sample_id: str, root: Path) -> bool:
    """Whether a sample of ``root`` is in the validation split: by a hash of the root's name and the sample's id."""
    digest = hashlib.sha256(f"{root.name}/{sample_id}".encode()).digest()
    return digest[0] % VALIDATION_EVERY == 0


def load_arrays(roots: list[Path], size: tuple[int, int], max_samples: int | None = None, progress: bool = True):
    """All samples of ``roots`` in memory as uint8 arrays: views (N, 9, H, W), masks (N, 3, H, W), angles (N, 15),
    a validation flag per sample, and no crop boxes (None; see load_crop_arrays). Decoding once keeps the epochs
    fast on a small CPU."""
    from theta_sim.dataset.torch_dataset import ThetaDataset

    dataset = ThetaDataset(roots, size=size, with_masks=True)
    count = len(dataset) if max_samples is None else min(len(dataset), max_samples)
    views = np.empty((count, 9, size[1], size[0]), np.uint8)
    masks = np.empty((count, 3, size[1], size[0]), np.uint8)
    angles = np.empty((count, 15), np.float32)
    validation = np.empty(count, bool)
    for i in tqdm(range(count), desc="loading samples", unit="sample", disable=not progress):
        item = dataset[i]
        views[i] = (item["image"].numpy() * 255 + 0.5).astype(np.uint8)
        masks[i] = item["mask"].numpy().astype(np.uint8)
        angles[i] = item["angles"].numpy()
        validation[i] = is_validation(item["sample_id"], dataset.samples[i].root)
    return views, masks, angles, validation, None


_worker_segmenter = None  # per worker process of load_crop_arrays: the HandSegmenter that masks the views


def _init_crop_worker(segmenter: tuple | None) -> None:
    global _worker_segmenter
    import torch

    torch.set_num_threads(1)
    if segmenter is not None:
        from theta_sim.perception.hsv import HsvBand
        from theta_sim.perception.policy import HandSegmenter

        path, size, band = segmenter
        _worker_segmenter = HandSegmenter(Path(path), size, None if band is None else HsvBand.from_dict(band), 1)


def crop_segmenter(crop_masks: str | None) -> tuple | None:
    """(ONNX file, size, HSV band) for the crop workers of the segmenter named by TrainConfig.crop_masks (a policy
    folder or a segmenter checkpoint); None for ground-truth masks."""
    from theta_sim.perception.export import segmenter_source

    if crop_masks is None:
        return None
    source = segmenter_source(Path(crop_masks))
    return str(source.onnx), source.size, source.hsv_band


def _imread(path: Path, flags: int) -> np.ndarray:
    import cv2

    image = cv2.imread(str(path), flags)
    if image is None:
        raise ThetaSimError(f"{path}: missing or unreadable image")
    return image


def _crop_sample(task) -> tuple[np.ndarray, list]:
    """(9, size, size) uint8: one sample's three views masked and cut around the hand, as a policy would feed them;
    and the three boxes cut, (x0, y0, x1, y1) in each view's pixels."""
    import cv2

    from theta_sim.perception.crop import HandCrop
    from theta_sim.perception.policy import classifier_crops_with_boxes

    root, views, masks, crop = task
    originals = [cv2.cvtColor(_imread(root / relative, cv2.IMREAD_COLOR), cv2.COLOR_BGR2RGB) for relative in views]
    if _worker_segmenter is None:  # the ground truth, at the views' own size
        hands = [_imread(root / relative, cv2.IMREAD_GRAYSCALE) > 127 for relative in masks]
    else:  # the segmenter's masks, at its size
        originals, _, hands = _worker_segmenter.segment_views(dict(zip(CAMERA_NAMES, originals)))
    cut, boxes = classifier_crops_with_boxes(originals, hands, HandCrop.from_dict(crop))
    return np.concatenate(cut, axis=2).transpose(2, 0, 1), boxes


def load_crop_arrays(roots: list[Path], config: TrainConfig, progress: bool = True, workers: int | None = None,
                     cache: Path | None = None):
    """load_arrays for a cropping classifier: views (N, 9, size, size) uint8 already masked and cut (no masks:
    None), angles, the validation flags and the boxes cut (N, 3 views, 4) int32, (x0, y0, x1, y1) in each view's
    pixels. ``workers`` processes read and cut (default: the CPU count). With ``cache`` (a folder) each root's cut
    views and boxes are kept in .npy files named by what made them (root, count, crop, segmenter), so a resumed
    run does not cut them again, and a run that adds a root cuts only that root."""
    from theta_sim.dataset.labels import load_labels

    crop = config.crop.to_dict()
    per_root, angles, validation = [], [], []
    remaining = config.max_samples
    for root in map(Path, roots):
        records = load_labels(root).records
        if remaining is not None:
            records, remaining = records[:remaining], remaining - min(remaining, len(records))
        per_root.append((root, [(root, record.views, record.masks, crop) for record in records]))
        angles += [record.angles for record in records]
        validation += [is_validation(record.sample_id, root) for record in records]
    count = len(angles)
    views = np.empty((count, 9, config.crop_size, config.crop_size), np.uint8)
    boxes = np.empty((count, 3, 4), np.int32)
    to_cut, start = [], 0  # (root's tasks, its first row, its cache files) for the roots no cache holds
    for root, tasks in per_root:
        if not tasks:  # max_samples ran out before this root
            continue
        rows = slice(start, start + len(tasks))
        files = _crop_cache_files(cache, root, len(tasks), crop, config.crop_masks) if cache is not None else None
        if files is not None and all(path.is_file() for path in files):
            # mapped, not loaded: a root's cut views are gigabytes, copied straight into their rows
            views[rows], boxes[rows] = np.load(files[0], mmap_mode="r"), np.load(files[1])
        else:
            to_cut.append((tasks, rows, files))
        start += len(tasks)
    if to_cut:
        _cut_crops(to_cut, views, boxes, workers or os.cpu_count() or 1, config.crop_masks, progress)
    return views, None, np.array(angles, np.float32).reshape(count, len(JOINT_NAMES)), np.array(validation, bool), boxes


def _crop_cache_files(cache: Path, root: Path, count: int, crop: dict, crop_masks: str | None):
    """The (views, boxes) .npy files that keep ``root``'s first ``count`` cut samples in ``cache``. Their name
    changes with whatever changes the cut: the root's labels.csv (a root rendered again in place), the crop, and
    the segmenter's files (a policy folder whose segmenter was replaced, a checkpoint trained on)."""
    from theta_sim.dataset.layout import LABELS_CSV

    masks = None
    if crop_masks:
        source = Path(crop_masks).resolve()
        made_by = [source / "policy.json", source / _policy_segmenter_file(source)] if source.is_dir() else [source]
        masks = [str(source)] + [_file_stamp(path) for path in made_by]
    key = json.dumps([str(root.resolve()), _file_stamp(root / LABELS_CSV), count, crop, masks])
    views = Path(cache) / f"crops-{hashlib.sha256(key.encode()).hexdigest()[:16]}.npy"
    return views, views.with_suffix(".boxes.npy")


def _file_stamp(path: Path) -> list:
    """[size, modification time in ns] of a file: what changes when it is written again."""
    status = path.stat()
    return [status.st_size, status.st_mtime_ns]


def _policy_segmenter_file(policy: Path) -> str:
    """The segmenter file a policy folder names in its policy.json."""
    from theta_sim.perception.policy import read_policy_json

    return read_policy_json(policy)["files"]["segmenter"]


def _cut_crops(to_cut, views: np.ndarray, boxes: np.ndarray, workers: int, crop_masks: str | None,
               progress: bool) -> None:
    """Cut the samples of ``to_cut`` ((tasks, rows, cache files or None) per root) into ``views`` and ``boxes``
    at their rows, one pool for all roots, and keep each root's cut in its cache files."""
    from concurrent.futures import ProcessPoolExecutor

    tasks = [task for root_tasks, _, _ in to_cut for task in root_tasks]
    rows = np.concatenate([np.arange(r.start, r.stop) for _, r, _ in to_cut])
    segmenter = crop_segmenter(crop_masks)
    with ProcessPoolExecutor(workers, initializer=_init_crop_worker, initargs=(segmenter,)) as pool:
        results = pool.map(_crop_sample, tasks, chunksize=32)
        for row, (cut, cut_boxes) in zip(rows, tqdm(results, total=len(tasks), desc="cutting hands",
                                                    unit="sample", disable=not progress)):
            views[row], boxes[row] = cut, cut_boxes
    for _, r, files in to_cut:
        if files is None:
            continue
        files[0].parent.mkdir(parents=True, exist_ok=True)
        for path, array in zip(files, (views[r], boxes[r])):
            partial = path.with_name(f"{path.stem}.{os.getpid()}.partial.npy")  # DDP ranks each write their own
            np.save(partial, array)
            partial.replace(path)


def keypoint_targets(roots: list[Path], count: int | None = None) -> np.ndarray:
    """(count, 20, 3) float32: the first ``count`` samples' (None: all) keypoints, all but the wrist, relative to
    the wrist, in the rig frame and KEYPOINT_UNIT_M, in the order load_arrays and load_crop_arrays read the samples.
    Relative to the wrist, they say how the hand is bent and turned, not where it stands in the rig."""
    from theta_sim.dataset.layout import read_keypoints_rig
    from theta_sim.operator.layout import KEYPOINT_NAMES

    wrist = KEYPOINT_NAMES.index("wrist")
    others = [i for i in range(len(KEYPOINT_NAMES)) if i != wrist]
    hands = _per_sample(roots, count, read_keypoints_rig)
    return (hands[:, others] - hands[:, wrist:wrist + 1]) / KEYPOINT_UNIT_M


def keypoint_pixels(roots: list[Path], count: int | None = None) -> np.ndarray:
    """(count, 3 views, 21, 2) float32: the first ``count`` samples' (None: all) keypoints' pixels (u, v) in each
    view's image (CAMERA_NAMES, KEYPOINT_NAMES order), in the order load_crop_arrays reads the samples."""
    from theta_sim.dataset.layout import read_keypoint_pixels

    return _per_sample(roots, count, read_keypoint_pixels)


def _per_sample(roots: list[Path], count: int | None, read) -> np.ndarray:
    """float32 array of ``read(root)[sample_id]`` for the first ``count`` samples (None: all) of ``roots``, in
    labels.csv order; a sample that keypoints.csv lacks is a clear error."""
    from theta_sim.dataset.labels import load_labels
    from theta_sim.dataset.layout import KEYPOINTS_CSV

    rows = []
    for root in map(Path, roots):
        remaining = None if count is None else count - len(rows)  # a slice to None keeps all
        if remaining == 0:
            break
        table = read(root)
        for record in load_labels(root).records[:remaining]:
            if record.sample_id not in table:
                raise ThetaSimError(f"{root / KEYPOINTS_CSV}: no keypoints for sample {record.sample_id!r}")
            rows.append(table[record.sample_id])
    return np.asarray(rows, np.float32)
