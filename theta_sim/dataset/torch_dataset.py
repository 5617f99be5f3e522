"""THETA datasets as a PyTorch ``Dataset``: any mix of real and synthetic roots, in the classifier's 9-channel layout.

The only theta-sim module that imports torch, so the rest of the package (twin, renderer, CLI) works without it.
Labels are parsed and validated when the dataset is built, so a bad cell fails at once, not hours into training;
images are read lazily in ``__getitem__`` (each DataLoader worker reads its own).
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch.utils.data import Dataset

from theta_sim.dataset.labels import load_labels
from theta_sim.dataset.layout import MASK_COLUMNS
from theta_sim.errors import ThetaSimError
from theta_sim.joints import bin_edges_deg
from theta_sim.perception.crop import shrink_to
from theta_sim.perception.views import stack_views



@dataclass(frozen=True)
class _Sample:
    """One labels.csv row, parsed: small and picklable, so DataLoader workers get copies cheaply."""

    root: Path
    line: int
    sample_id: str
    gesture_id: int
    angles: np.ndarray  # (15,) float32, JOINT_NAMES order
    views: tuple[str, ...]  # VIEW_COLUMNS order, relative to root
    masks: tuple[str, ...]  # MASK_COLUMNS order; "" where the row has none


def _as_roots(roots: Path | str | Sequence[Path | str]) -> list[Path]:
    # A str is itself a Sequence: one path, not a list of one-letter paths.
    if isinstance(roots, (str, os.PathLike)):
        return [Path(roots)]
    return [Path(root) for root in roots]


def _parse_rows(root: Path, with_masks: bool) -> list[_Sample]:
    """The root's labels through the one labels.csv reader (its rules are dataset check's)."""
    table = load_labels(root)
    samples = []
    for record in table.records:
        if with_masks and not all(record.masks):
            raise ThetaSimError(f"dataset {root} has no masks (line {record.line}, sample {record.sample_id!r}), "
                                f"but with_masks=True needs {', '.join(MASK_COLUMNS)} on every row")
        samples.append(_Sample(root, record.line, record.sample_id, record.gesture_id,
                               record.angles.astype(np.float32), record.views, record.masks))
    return samples


class ThetaDataset(Dataset[dict[str, Any]]):
    """The samples of one or more dataset roots, concatenated in the order given.

    Items are dicts: "image" float32 (9, H, W) in [0, 1] (front RGB, left RGB, right RGB); "angles" float32 (15,)
    interior degrees in JOINT_NAMES order; "mask" float32 (3, H, W) in {0, 1} when ``with_masks``; "sample_id";
    "gesture_id". ``size`` = (width, height) resizes every image (INTER_AREA), so roots of different image
    sizes can be mixed in one batch.
    """

    def __init__(self, roots: Path | str | Sequence[Path | str], *, size: tuple[int, int] | None = None,
                 with_masks: bool = False) -> None:
        self.roots = _as_roots(roots)
        if not self.roots:
            raise ThetaSimError("ThetaDataset needs at least one dataset root")
        if size is not None and (len(size) != 2 or min(size) < 1):
            raise ThetaSimError(f"size must be (width, height) in positive pixels, not {size!r}")
        self.size = None if size is None else (int(size[0]), int(size[1]))
        self.with_masks = with_masks
        self.samples: list[_Sample] = [sample for root in self.roots for sample in _parse_rows(root, with_masks)]

    def __len__(self) -> int:
        return len(self.samples)

    def _read(self, sample: _Sample, relative: str, mask: bool) -> np.ndarray:
        import cv2

        path = sample.root / relative
        image = cv2.imread(str(path), cv2.IMREAD_GRAYSCALE if mask else cv2.IMREAD_COLOR)
        if image is None:
            raise ThetaSimError(f"{path} (sample {sample.sample_id!r}): missing or unreadable image")
        if self.size is not None:
            image = shrink_to(image, *self.size)  # the same resize as live inference (HandSegmenter)
        return image if mask else cv2.cvtColor(image, cv2.COLOR_BGR2RGB)  # cv2 reads BGR; the model wants RGB

    def __getitem__(self, index: int) -> dict[str, Any]:
        sample = self.samples[index]
        views = [self._read(sample, relative, mask=False) for relative in sample.views]
        shapes = {view.shape for view in views}
        if len(shapes) != 1:
            raise ThetaSimError(f"sample {sample.sample_id!r} of {sample.root}: its views differ in size "
                                f"{sorted(shapes)}; pass size=(W, H) to resize them")
        item: dict[str, Any] = {
            "image": torch.from_numpy(stack_views(views)),  # the one 9-channel layout (perception.views)
            "angles": torch.from_numpy(sample.angles.copy()),
            "sample_id": sample.sample_id,
            "gesture_id": sample.gesture_id,
        }
        if self.with_masks:
            masks = [self._read(sample, relative, mask=True) for relative in sample.masks]
            if any(mask.shape != views[0].shape[:2] for mask in masks):
                raise ThetaSimError(f"sample {sample.sample_id!r} of {sample.root}: its masks differ in size "
                                    f"from its views")
            # Thresholded after INTER_AREA, so a resized mask is binary again.
            item["mask"] = torch.from_numpy((np.stack(masks) > 127).astype(np.float32))
        return item


def angle_bins(angles: torch.Tensor) -> torch.Tensor:
    """:func:`theta_sim.joints.angle_to_bin` for tensors (on any device): the same edges, the same rule.

    A value on an inner edge goes to the upper bin; 180 is in the last bin; values outside [90, 180] go to the end
    bins. NaN has no bin and raises ThetaSimError.
    """
    values = angles if angles.is_floating_point() else angles.to(torch.float64)
    if torch.isnan(values).any():
        raise ThetaSimError("angle_bins: NaN angles have no bin")
    inner = torch.as_tensor(bin_edges_deg()[1:-1], dtype=values.dtype, device=values.device)
    return torch.bucketize(values, inner, right=True)
