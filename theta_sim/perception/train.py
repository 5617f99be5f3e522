"""Train THETA's segmenter and classifier on rendered (and real) datasets; resumable, repeatable, data-parallel.

One loop serves both models. Each epoch: a pass over the training split, a pass over the validation split (every
tenth sample by a hash of its id, so the split does not depend on the order or number of roots), a checkpoint
(``checkpoint-<model>.pt``: weights, optimiser, epoch, history) and ``metrics-<model>.json``, and a curve PNG.
``resume=True`` continues from the checkpoint after a kill. With ``torchrun --nproc-per-node N`` (gloo on CPU,
NCCL on GPUs) each process trains on its share of every batch's samples and DDP averages the gradients, so the
replicas stay identical.

The classifier sees masked views (hand pixels kept, the rest black): by default the ground-truth masks, which is what
the policy's segmenter aims for at inference; with ``crop_masks`` the masks of a trained policy's segmenter, exactly
as that segmenter will give them at inference, so the classifier learns the masks it will really be fed. With
``crop_size`` each view is cut around its hand first (theta_sim.perception.crop), by the same code the policy runs.
The segmenter learns the ground-truth masks from the plain views.
"""

from __future__ import annotations

import json
import os
import time
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path

import numpy as np
import torch
from torch import nn
from tqdm import tqdm

from theta_sim.errors import ThetaSimError
from theta_sim.files import write_atomic
from theta_sim.joints import angle_to_bin
from theta_sim.perception.architectures import FUSIONS, NEW_CHANNELS, SEGMENTER_MEAN, SEGMENTER_STD, SEGMENTERS, require
from theta_sim.perception.bins import TEMPERATURE
from theta_sim.perception.losses import (distillation_loss, expected_angle_loss, focal_loss, inverse_frequency_weights,
                                         two_hot_loss)
from theta_sim.perception.models import AngleClassifier, Segmenter
from theta_sim.perception.training_data import (KEYPOINT_UNIT_M, keypoint_pixels, keypoint_targets, load_arrays,
                                                load_crop_arrays)

MODELS = ("classifier", "segmenter")
SCHEDULES = ("constant", "cosine")
BIN_TARGETS = ("hard", "two-hot")  # the focal loss on the true bin (the paper's), or losses.two_hot_loss
KEYPOINT_BETA = 0.05  # smooth L1 turns quadratic within 5 mm (in KEYPOINT_UNIT_M)
# Models and batches are kept channels-last (NHWC) in memory while training, which spares oneDNN's convolutions
# their layout reorders: a training step is faster on a CPU (benchmarks/train_speed.py, docs/benchmarks.md)
MEMORY_FORMAT = torch.channels_last


# Settings that only one of the two models uses: resuming the other compares neither (a classifier's checkpoint
# does not care which --segmenter was given, a segmenter's not which --width).
_ONLY_FOR = {"segmenter": ("segmenter",),
             "classifier": ("width_mult", "crop_size", "crop_margin", "crop_masks", "augment", "angle_loss",
                            "fusion", "keypoint_loss", "heatmap_loss", "bin_targets", "teacher", "distill")}


def _applying(model: str, settings: dict) -> dict:
    """``settings`` without those that only the other model uses."""
    other = "classifier" if model == "segmenter" else "segmenter"
    return {key: value for key, value in settings.items() if key not in _ONLY_FOR[other]}


@dataclass(frozen=True)
class TrainConfig:
    model: str = "classifier"  # classifier | segmenter
    size: tuple[int, int] = (160, 160)  # width, height the views are trained at
    epochs: int = 10
    batch: int = 32
    lr: float = 1e-3  # the paper's Adam learning rate
    width_mult: float = 0.75  # classifier: MobileNetV2 width (1.0 = the paper's)
    segmenter: str = "lraspp"  # architectures.SEGMENTERS: lraspp, lraspp-small (light), deeplabv3 (the paper's)
    seed: int = 0
    max_samples: int | None = None  # use only the first N training samples (quick runs)
    pretrained: str | None = None  # a local torchvision state-dict file
    crop_size: int | None = None  # classifier: cut each view around its hand to this square (None: whole views)
    crop_margin: float = 1.15
    crop_masks: str | None = None  # classifier: the segmenter (policy folder or checkpoint) masking the training
    # views as it will at inference (None: ground-truth masks)
    schedule: str = "constant"  # learning rate over the run: constant (the paper's) or cosine decay to zero
    angle_loss: float = 0.0  # weight of the expected-angle L1 term (in bin widths) added to the focal loss
    augment: bool = False  # classifier: random scale and shift of each input, a few per cent
    fusion: str = "stack"  # classifier: where the views meet (models.FUSIONS; stack = the paper's 9-channel input)
    keypoint_loss: float = 0.0  # classifier: weight of the auxiliary term placing the hand's 3-D keypoints (beyond
    # the paper; needs each root's keypoints.csv, which operator-hand renders have)
    heatmap_loss: float = 0.0  # classifier with crop_size: weight of the auxiliary term drawing each keypoint's
    # heat map in each view's crop (theta_sim.perception.heatmaps; needs keypoints.csv too)
    bin_targets: str = "hard"  # classifier: BIN_TARGETS; two-hot puts each angle between its two nearest centres
    init_from: str | None = None  # a policy folder whose network (classifier or segmenter) training starts from
    widen_channels: str = "fresh"  # classifier from a narrower policy: its extra channels (widen.NEW_CHANNELS)
    teacher: str | None = None  # classifier: a policy folder whose classifier's soft bins are learned as well
    distill: float = 0.5  # with a teacher: the share of the bin loss that is distillation_loss, the rest the labels'

    def __post_init__(self) -> None:
        if self.model not in MODELS:
            raise ThetaSimError(f"unknown model {self.model!r}; choose {' or '.join(MODELS)}")
        if self.epochs < 1 or self.batch < 1 or not self.lr > 0:
            raise ThetaSimError("epochs and batch must be >= 1 and lr > 0")
        if self.schedule not in SCHEDULES:
            raise ThetaSimError(f"unknown schedule {self.schedule!r}; choose {' or '.join(SCHEDULES)}")
        if self.bin_targets not in BIN_TARGETS:
            raise ThetaSimError(f"unknown bin targets {self.bin_targets!r}; choose {' or '.join(BIN_TARGETS)}")
        require("segmenter", self.segmenter, SEGMENTERS)
        require("widen channels", self.widen_channels, NEW_CHANNELS)
        require("fusion", self.fusion, FUSIONS)
        if min(self.angle_loss, self.keypoint_loss, self.heatmap_loss) < 0:
            raise ThetaSimError(f"angle_loss, keypoint_loss and heatmap_loss must be >= 0, not {self.angle_loss}, "
                                f"{self.keypoint_loss}, {self.heatmap_loss}")
        if self.heatmap_loss and self.crop_size is None:
            raise ThetaSimError("heatmap_loss (--heatmap-loss) draws the keypoints in the hand crops: give a "
                                "crop_size too (--crop N, e.g. --crop 96)")
        if self.init_from is not None and self.pretrained is not None:
            raise ThetaSimError("start from a policy (init_from) or from torchvision weights (pretrained), not both")
        if self.teacher is not None and (self.model != "classifier" or self.crop_size is None):
            raise ThetaSimError("a teacher (--teacher) teaches a classifier on hand crops: use it with --model "
                                "classifier and --crop N, as the teacher policy was trained")
        if not 0 < self.distill <= 1:
            raise ThetaSimError(f"distill (--distill) is the share of the bin loss learned from the teacher, in "
                                f"(0, 1]; not {self.distill}")
        if self.crop_masks is not None and self.crop_size is None:
            raise ThetaSimError("crop_masks (another policy's segmenter masks) is only used with a crop_size")

    @property
    def crop(self):
        from theta_sim.perception.crop import HandCrop

        return None if self.crop_size is None else HandCrop(self.crop_size, self.crop_margin)


@dataclass
class History:
    epochs: list[dict] = field(default_factory=list)


def build_model(config: TrainConfig) -> nn.Module:
    """The untrained network a config describes (training and export build it the same way)."""
    if config.model == "segmenter":
        return Segmenter(config.segmenter)
    from theta_sim.operator.layout import KEYPOINT_NAMES

    return AngleClassifier(config.width_mult, fusion=config.fusion,
                           keypoints=len(KEYPOINT_NAMES) - 1 if config.keypoint_loss else 0,
                           heatmaps=len(KEYPOINT_NAMES) if config.heatmap_loss else 0)


def _build(config: TrainConfig) -> nn.Module:
    model = build_model(config)
    if config.pretrained:
        from theta_sim.perception.models import load_pretrained

        # The paper freezes the early layers: all but the last two feature blocks of MobileNetV2 (Sec. III-C), and
        # the segmenter's backbone up to output stride 8 (its "early layers", Sec. III-B).
        freeze = tuple(f"net.features.{i}." for i in range(17)) if config.model == "classifier" else \
            model.early_layer_prefixes()
        load_pretrained(model, Path(config.pretrained), freeze)
    return model


CALIBRATION_SAMPLES = 64  # training samples whose activations set the batch norms of a policy's network


def _start_from_policy(model: nn.Module, config: TrainConfig, views, masks, train_index: np.ndarray) -> str:
    """Load the ONNX network of the policy ``config.init_from`` names into ``model`` (onnx_weights), after checking
    that the policy's architecture is the one ``config`` builds; returns what it started from, in words."""
    from theta_sim.perception.onnx_weights import load_onnx_weights
    from theta_sim.perception.policy import read_policy_json

    folder = Path(config.init_from)
    meta = read_policy_json(folder)
    theirs = meta.get(config.model, {})
    if config.model == "classifier" and "ensemble" in theirs:  # several networks: which one to go on from?
        names = ", ".join(f"{k}: {member.get('name')}" for k, member in enumerate(theirs["ensemble"]["members"]))
        raise ThetaSimError(f"{folder}'s classifier is an ensemble ({names}): write the member to go on from as a "
                            f"policy of its own with `theta-sim ensemble {folder} --member K --out DIR`, and "
                            f"start from that")
    if config.model == "classifier":
        wanted = {"width_mult": config.width_mult, "fusion": config.fusion}
        given = {"width_mult": theirs.get("width_mult"), "fusion": theirs.get("fusion", "stack")}
        flags = f"--width {given['width_mult']} --fusion {given['fusion']}"
        also = " (or, for a stacked one, with a larger --width: it is widened)"
    else:
        wanted, given = {"arch": config.segmenter}, {"arch": theirs.get("arch")}
        flags, also = f"--segmenter {given['arch']}", ""
    # a narrower stacked classifier is carried into this wider one (theta_sim.perception.widen)
    widening = config.model == "classifier" and given["fusion"] == wanted["fusion"] == "stack" and \
        given["width_mult"] is not None and given["width_mult"] < wanted["width_mult"]
    if wanted != given and not widening:
        raise ThetaSimError(f"{folder}'s {config.model} is {given}, not {wanted}: train with {flags} to start "
                            f"from it{also}")
    chosen = np.sort(np.random.default_rng(config.seed).choice(
        train_index, min(CALIBRATION_SAMPLES, len(train_index)), replace=False))
    batch_views, batch_masks = torch.from_numpy(views[chosen]), _masks_of(masks, chosen)
    inputs = _classifier_batch(batch_views, batch_masks) if config.model == "classifier" else \
        _segmenter_batch(batch_views, batch_masks)[0]
    source = f"the {config.model} of the policy {folder.name}"
    if not widening:
        load_onnx_weights(model, folder / meta["files"][config.model], inputs.contiguous())
        return source
    from theta_sim.perception.widen import widen_classifier

    narrow = build_model(replace(config, width_mult=given["width_mult"]))
    load_onnx_weights(narrow, folder / meta["files"][config.model], inputs.contiguous())
    widen_classifier(narrow, model, seed=config.seed, new_channels=config.widen_channels)
    return (f"{source}, MobileNetV2 x{given['width_mult']} widened to x{config.width_mult} "
            f"(extra channels: {config.widen_channels})")


def _segmenter_batch(views: torch.Tensor, masks: torch.Tensor):
    """(B, 9, H, W) uint8 views and (B, 3, H, W) masks -> (3B, 3, H, W) normalised images and (3B, H, W) targets."""
    b, _, h, w = views.shape
    images = views.view(b * 3, 3, h, w).float() / 255
    mean = torch.tensor(SEGMENTER_MEAN).view(1, 3, 1, 1)
    std = torch.tensor(SEGMENTER_STD).view(1, 3, 1, 1)
    images = ((images - mean) / std).contiguous(memory_format=MEMORY_FORMAT)  # as the training model is
    return images, masks.reshape(b * 3, h, w).long()


def _classifier_batch(views: torch.Tensor, masks: torch.Tensor | None) -> torch.Tensor:
    """Masked views in stack_views' layout: hand pixels kept, the rest black, in [0, 1], channels-last in memory
    as the training model is. ``masks`` None: the views are masked already (load_crop_arrays)."""
    batch = views.float() / 255 if masks is None else views.float() * masks.repeat_interleave(3, dim=1) / 255
    return batch.contiguous(memory_format=MEMORY_FORMAT)


AUGMENT_SCALE, AUGMENT_SHIFT = 0.08, 0.05  # +-8 % size, +-5 % of the side: about the crop box's jitter between
# the ground-truth and a segmenter's masks


def _augment(batch: torch.Tensor, generator: torch.Generator):
    """Each sample's three views scaled and shifted together by a random few per cent (black comes in at edges);
    returns the batch and each sample's scale (n,) and shift (n, 2), which heatmaps.move_points applies to the
    keypoints."""
    n = batch.shape[0]
    scale = 1 + (torch.rand(n, generator=generator) * 2 - 1) * AUGMENT_SCALE
    shift = (torch.rand(n, 2, generator=generator) * 2 - 1) * AUGMENT_SHIFT * 2  # normalised coords span 2
    theta = torch.zeros(n, 2, 3)
    theta[:, 0, 0] = theta[:, 1, 1] = 1 / scale
    theta[:, :, 2] = shift
    grid = nn.functional.affine_grid(theta, list(batch.shape), align_corners=False)
    moved = nn.functional.grid_sample(batch, grid, mode="bilinear", padding_mode="zeros", align_corners=False)
    return moved, scale, shift


def _distributed() -> tuple[int, int]:
    """(rank, world size), initialising torch.distributed when launched by torchrun."""
    world = int(os.environ.get("WORLD_SIZE", "1"))
    if world > 1 and not torch.distributed.is_initialized():
        backend = "nccl" if torch.cuda.is_available() else "gloo"
        torch.distributed.init_process_group(backend)
    return (torch.distributed.get_rank() if world > 1 else 0), world


def train(roots: list[Path], out: Path, config: TrainConfig, resume: bool = False, progress: bool = True,
          arrays=None) -> dict:
    """Train one model into ``out``; returns the last epoch's metrics. ``arrays``: preloaded load_arrays()."""
    rank, world = _distributed()
    out = Path(out)
    checkpoint_path = out / f"checkpoint-{config.model}.pt"
    torch.manual_seed(config.seed)
    np.random.seed(config.seed)
    # read before the views, which can take many minutes: a root without keypoints fails at once
    keypoints = keypoint_targets(roots, config.max_samples) if config.keypoint_loss else None
    pixels = keypoint_pixels(roots, config.max_samples) if config.heatmap_loss else None
    if arrays is None:
        arrays = load_crop_arrays(roots, config, progress and rank == 0, cache=out) if config.crop_size else \
            load_arrays(roots, config.size, config.max_samples, progress and rank == 0)
    views, masks, angles, validation, boxes = arrays
    if keypoints is not None:
        keypoints = torch.from_numpy(keypoints[:len(angles)])
    crop_points = None  # each keypoint's place in each view's crop, for the heat maps
    if pixels is not None:
        from theta_sim.perception.heatmaps import points_in_crops

        crop_points = torch.from_numpy(points_in_crops(pixels[:len(angles)], boxes, config.crop_size))
    train_index, val_index = np.flatnonzero(~validation), np.flatnonzero(validation)
    if len(train_index) == 0:
        raise ThetaSimError("no training samples (every sample fell into the validation split)")
    model = _build(config)
    resuming = resume and checkpoint_path.is_file()
    if config.init_from and not resuming:  # a resumed run's weights come from its checkpoint
        source = _start_from_policy(model, config, views, masks, train_index)
        if rank == 0:
            print(f"{config.model}: starting from {source}", flush=True)
    model = model.to(memory_format=MEMORY_FORMAT)
    if world > 1:
        model = nn.parallel.DistributedDataParallel(model)
    optimiser = torch.optim.Adam([p for p in model.parameters() if p.requires_grad], lr=config.lr)
    history, start = History(), 0
    if resuming:
        state = torch.load(checkpoint_path, map_location="cpu", weights_only=False)
        # With a constant learning rate more epochs may follow (a longer run is the same run continued); any other
        # change of settings would mix two trainings in one model. Settings newer than the checkpoint take their
        # defaults.
        saved = {**asdict(TrainConfig(model=config.model)), **state["config"]}
        free = {"epochs": None} if config.schedule == "constant" else {}
        if _applying(config.model, {**saved, **free}) != _applying(config.model, {**asdict(config), **free}):
            grow = " (--epochs may grow)" if free else " (a cosine schedule fixes --epochs too)"
            raise ThetaSimError(f"{checkpoint_path} was trained with other settings; resume with the same "
                                f"ones{grow} or use a new --out")
        _unwrap(model).load_state_dict(state["model"])
        optimiser.load_state_dict(state["optimiser"])
        history, start = History(state["history"]), state["epoch"]
    teacher = _teacher_session(config) if config.teacher else None
    bins = torch.from_numpy(angle_to_bin(angles)).long()
    weights = inverse_frequency_weights(bins[train_index])
    steps_per_epoch = len(range(0, len(train_index), config.batch))
    angle_targets = torch.from_numpy(angles)
    for epoch in range(start, config.epochs):
        began = time.time()
        rng = np.random.default_rng([config.seed, epoch])
        order = rng.permutation(train_index)
        model.train()
        losses = []
        generator = torch.Generator().manual_seed(config.seed * 100_003 + epoch * 1009 + rank)
        batches = range(0, len(order), config.batch)
        for step, first in enumerate(tqdm(batches, desc=f"{config.model} epoch {epoch + 1}/{config.epochs}",
                                          unit="batch", disable=not progress or rank != 0)):
            chosen = order[first:first + config.batch][rank::world]  # this replica's share of the batch
            for group in optimiser.param_groups:
                group["lr"] = _learning_rate(config, epoch * steps_per_epoch + step, steps_per_epoch)
            if len(chosen) == 0:
                continue
            loss = _loss(model, config, views, masks, bins, angle_targets, keypoints, crop_points, weights, chosen,
                         generator, teacher)
            optimiser.zero_grad()
            loss.backward()
            optimiser.step()
            losses.append(loss.item())
        metrics = {"epoch": epoch + 1, "train_loss": float(np.mean(losses)), "seconds": round(time.time() - began, 1),
                   **_validate(model, config, views, masks, angles, bins, weights, val_index, keypoints,
                               crop_points)}
        history.epochs.append(metrics)
        if rank == 0:
            _save(out, checkpoint_path, model, optimiser, config, history, epoch + 1)
            # one line per epoch, so a long run's log shows its curve as it goes (all of it: metrics-*.json)
            shown = ", ".join(f"{key} {value:.4g}" for key, value in metrics.items() if key != "epoch")
            print(f"{config.model} epoch {epoch + 1}/{config.epochs}: {shown}", flush=True)
    if world > 1:
        _check_replicas(_unwrap(model))
        torch.distributed.barrier()
    return history.epochs[-1]


def _check_replicas(model: nn.Module) -> None:
    """DDP keeps every replica's weights identical; prove it: each rank's weights against rank 0's."""
    flat = torch.cat([p.detach().reshape(-1) for p in model.state_dict().values() if p.is_floating_point()])
    reference = flat.clone()
    torch.distributed.broadcast(reference, src=0)
    differs = torch.tensor([float((flat - reference).abs().max())])
    torch.distributed.all_reduce(differs, op=torch.distributed.ReduceOp.MAX)
    if float(differs) > 0:
        raise ThetaSimError(f"data-parallel replicas diverged (largest weight difference {float(differs):g})")


def _unwrap(model: nn.Module) -> nn.Module:
    return model.module if isinstance(model, nn.parallel.DistributedDataParallel) else model


def _learning_rate(config: TrainConfig, step: int, steps_per_epoch: int) -> float:
    if config.schedule == "constant":
        return config.lr
    import math

    return config.lr * 0.5 * (1 + math.cos(math.pi * step / (config.epochs * steps_per_epoch)))


def _masks_of(masks, chosen):
    return None if masks is None else torch.from_numpy(masks[chosen])


def _teacher_session(config: TrainConfig):
    """An onnxruntime session of the teacher policy's classifier, checked to take the crops this run cuts."""
    from theta_sim.perception.policy import _session, read_policy_json

    folder = Path(config.teacher)
    meta = read_policy_json(folder)
    crop = meta.get("crop") or {}
    if crop.get("size") != config.crop_size or crop.get("margin") != config.crop_margin:
        raise ThetaSimError(f"the teacher {folder} cuts {crop.get('size')} px crops at margin {crop.get('margin')}, "
                            f"this run {config.crop_size} at {config.crop_margin}: it would be taught on crops it "
                            f"never saw")
    return _session(folder / meta["files"]["classifier"], torch.get_num_threads(), "classifier (the teacher)")


def _loss(model, config, views, masks, bins, angle_targets, keypoints, crop_points, weights, chosen,
          generator, teacher=None) -> torch.Tensor:
    batch_views, batch_masks = torch.from_numpy(views[chosen]), _masks_of(masks, chosen)
    if config.model == "classifier":
        from theta_sim.perception.heatmaps import heatmap_loss, move_points

        batch = _classifier_batch(batch_views, batch_masks)
        in_crops = None if crop_points is None else crop_points[chosen]
        if config.augment:  # scaling and shifting the crops moves no keypoint relative to the wrist
            batch, scale, shift = _augment(batch, generator)
            batch = batch.contiguous(memory_format=MEMORY_FORMAT)
            if in_crops is not None:  # but it moves them in the crops
                in_crops = move_points(in_crops, scale, shift, config.crop_size)
        logits, points, maps = _classifier_outputs(model, config, batch)
        if config.bin_targets == "two-hot":
            loss = two_hot_loss(logits, angle_targets[chosen], bins[chosen], weights, TEMPERATURE)
        else:
            loss = focal_loss(logits, bins[chosen], weights)
        if teacher is not None:  # on the same augmented pixels the student sees
            taught = torch.from_numpy(teacher.run(None, {"views": batch.contiguous().numpy()})[0])
            loss = (1 - config.distill) * loss + config.distill * distillation_loss(logits, taught, TEMPERATURE)
        if config.angle_loss:
            loss = loss + config.angle_loss * expected_angle_loss(logits, angle_targets[chosen], TEMPERATURE)
        if config.keypoint_loss:
            loss = loss + config.keypoint_loss * nn.functional.smooth_l1_loss(points, keypoints[chosen],
                                                                              beta=KEYPOINT_BETA)
        if config.heatmap_loss:
            loss = loss + config.heatmap_loss * heatmap_loss(maps, in_crops, config.crop_size)
        return loss
    images, targets = _segmenter_batch(batch_views, batch_masks)
    return nn.functional.cross_entropy(model(images), targets)


def _classifier_outputs(model, config: TrainConfig, batch: torch.Tensor):
    """(logits, 3-D keypoints or None, heat maps or None) from one forward call, which DDP needs."""
    extras = {"with_keypoints": bool(config.keypoint_loss), "with_heatmaps": bool(config.heatmap_loss)}
    if not any(extras.values()):
        return model(batch), None, None
    outputs = list(model(batch, **extras))
    logits = outputs.pop(0)
    points = outputs.pop(0) if config.keypoint_loss else None
    maps = outputs.pop(0) if config.heatmap_loss else None
    return logits, points, maps


@torch.no_grad()
def _validate(model, config, views, masks, angles, bins, weights, val_index, keypoints=None,
              crop_points=None) -> dict:
    from theta_sim.perception.bins import expected_angles
    from theta_sim.perception.heatmaps import heatmap_error_px

    if len(val_index) == 0:
        return {}
    model.eval()
    losses, predictions, intersections, unions, keypoint_errors, heatmap_errors = [], [], 0, 0, [], []
    for first in range(0, len(val_index), config.batch):
        chosen = val_index[first:first + config.batch]
        batch_views, batch_masks = torch.from_numpy(views[chosen]), _masks_of(masks, chosen)
        if config.model == "classifier":
            batch = _classifier_batch(batch_views, batch_masks)
            logits, points, maps = _classifier_outputs(model, config, batch)
            if points is not None:
                keypoint_errors.append((points - keypoints[chosen]).norm(dim=-1).flatten())
            if maps is not None:
                heatmap_errors.append(heatmap_error_px(maps, crop_points[chosen], config.crop_size))
            losses.append(float(focal_loss(logits, bins[chosen], weights)))
            predictions.append(logits.numpy())
        else:
            images, targets = _segmenter_batch(batch_views, batch_masks)
            logits = model(images)
            losses.append(float(nn.functional.cross_entropy(logits, targets)))
            hand = logits.argmax(dim=1) == 1
            intersections += int((hand & (targets == 1)).sum())
            unions += int((hand | (targets == 1)).sum())
    result = {"val_loss": float(np.mean(losses))}
    if config.model == "classifier":
        logits = np.concatenate(predictions)
        result["val_accuracy"] = float(np.mean(logits.argmax(-1) == bins[val_index].numpy()))
        result["val_mae_deg"] = float(np.mean(np.abs(expected_angles(logits) - angles[val_index])))
        if keypoint_errors:  # mean distance of a predicted keypoint from its true place
            result["val_keypoint_mm"] = float(torch.cat(keypoint_errors).mean()) * KEYPOINT_UNIT_M * 1000
        if heatmap_errors:  # crop pixels from each keypoint to its heat map's peak
            result["val_heatmap_px"] = float(torch.cat(heatmap_errors).mean())
    else:
        result["val_iou"] = intersections / max(unions, 1)
    return result


def _save(out: Path, checkpoint_path: Path, model, optimiser, config: TrainConfig, history: History,
          epoch: int) -> None:
    import io

    buffer = io.BytesIO()
    torch.save({"model": _unwrap(model).state_dict(), "optimiser": optimiser.state_dict(), "epoch": epoch,
                "history": history.epochs, "config": asdict(config)}, buffer)
    write_atomic(checkpoint_path, buffer.getvalue())
    write_atomic(out / f"metrics-{config.model}.json", (json.dumps(history.epochs, indent=2) + "\n").encode())
    write_curves(out / f"curves-{config.model}.png", history.epochs)


def write_curves(path: Path, epochs: list[dict]) -> None:
    """Loss (train, validation) and the validation score per epoch, drawn with OpenCV (no plotting library)."""
    import cv2

    from theta_sim.render.sheets import write_png

    width, height, margin = 640, 320, 40
    image = np.full((height, width, 3), 255, np.uint8)
    series = {"train_loss": (200, 60, 60), "val_loss": (60, 60, 200),
              "val_accuracy": (40, 160, 40), "val_iou": (40, 160, 40)}
    drawn = 0
    for key, colour in series.items():
        values = [e[key] for e in epochs if key in e]
        if not values:
            continue
        top = max(values) if key.endswith("loss") else 1.0
        points = [(margin + int(i * (width - 2 * margin) / max(len(values) - 1, 1)),
                   height - margin - int(v / max(top, 1e-9) * (height - 2 * margin))) for i, v in enumerate(values)]
        for a, b in zip(points, points[1:]):
            cv2.line(image, a, b, colour, 2, cv2.LINE_AA)
        cv2.putText(image, f"{key} {values[-1]:.3f}", (margin + 180 * drawn, 20),
                    cv2.FONT_HERSHEY_SIMPLEX, 0.45, colour, 1, cv2.LINE_AA)
        drawn += 1
    cv2.rectangle(image, (margin, margin), (width - margin, height - margin), (120, 120, 120), 1)
    write_png(path, image)
