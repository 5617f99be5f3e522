"""Int8 copies of a policy's two networks for the real-time path.

onnxruntime's static quantization (QDQ format, int8 weights per output channel, uint8 activations) with activation
ranges calibrated on a rendered dataset run through the policy itself: the segmenter on the views as the policy
resizes and normalises them, the classifier on the stacks the fp32 policy cuts from them. The copy is a policy
folder of its own wherever ``out`` says (load it by that folder, or put it under policies/ to load it by name); the
fp32 policy is never overwritten.
"""

from __future__ import annotations

import contextlib
import io
import json
import logging
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from tqdm import tqdm

from theta_sim.dataset.labels import load_labels
from theta_sim.errors import ThetaSimError
from theta_sim.files import staged_folder, write_atomic
from theta_sim.perception.policy import POLICY_JSON, Policy, classifier_views
from theta_sim.perception.views import stack_views

INPUTS = {"segmenter": "image", "classifier": "views"}  # each network's input name, as export.py writes it
# Percentile calibration (each activation's range set by the 99.999th percentile of its magnitude, within the values
# seen) kept the segmenter's masks closer to fp32 than min-max or entropy on the selection set (docs/perception.md,
# "Int8 policies").
CALIBRATIONS = ("percentile", "minmax", "entropy")
# The histogram calibrators keep every activation of every calibration sample in memory: a 64-sample run (the
# README's example policy, 160x160 views) was seen at 4.9 GB resident.
MAX_SAMPLES = 256


@dataclass(frozen=True)
class CalibrationSet:
    """The two networks' inputs for the calibration samples: segmenter batches (3, 3, H, W) float32 and classifier
    stacks (1, 9, S, S) float32, one of each per sample."""
    segmenter: list[np.ndarray]
    classifier: list[np.ndarray]


def calibration_set(policy: Policy, roots: list[Path], samples: int, progress: bool = True) -> CalibrationSet:
    """About ``samples`` samples, an equal share from each root spread evenly over its labels (a dataset lists its
    gestures before its random poses, so both appear), run through ``policy`` as Policy.predict runs them."""
    from theta_sim.perception.evaluate import read_views

    picked = []
    for root in map(Path, roots):
        records = load_labels(root).records
        share = min(len(records), -(-samples // len(roots)))
        picked += [(root, records[i]) for i in np.unique(np.linspace(0, len(records) - 1, share).round().astype(int))]
    if not picked:
        raise ThetaSimError(f"no samples to calibrate on in {', '.join(map(str, roots))}")
    segmenter_feeds, classifier_feeds = [], []
    for root, record in tqdm(picked, desc="calibration views", unit="sample", disable=not progress):
        originals, images, masks = policy.segmenter.segment_views(read_views(root, record))
        segmenter_feeds.append(policy.segmenter.network_input(images))
        classifier_feeds.append(stack_views(classifier_views(originals, images, masks, policy.crop))[None])
    return CalibrationSet(segmenter_feeds, classifier_feeds)


def quantize_network(source: Path, target: Path, input_name: str, feeds: list[np.ndarray],
                     calibration: str = "percentile", layout: str = "QDQ") -> None:
    """One ONNX network to int8 at ``target``, its activation ranges calibrated on ``feeds``. ``layout``: QDQ
    (quantise / dequantise pairs the runtime fuses around float operators, what policies use) or QOperator
    (integer operators)."""
    from onnxruntime.quantization import (CalibrationDataReader, CalibrationMethod, QuantFormat, QuantType,
                                          quant_pre_process, quantize_static)

    methods = {"percentile": CalibrationMethod.Percentile, "minmax": CalibrationMethod.MinMax,
               "entropy": CalibrationMethod.Entropy}
    if calibration not in methods:
        raise ThetaSimError(f"unknown calibration {calibration!r}; one of {', '.join(CALIBRATIONS)}")
    if layout not in ("QDQ", "QOperator"):
        raise ThetaSimError(f"unknown int8 layout {layout!r}; QDQ or QOperator")

    class Feeds(CalibrationDataReader):
        def __init__(self) -> None:
            self.items = iter(feeds)

        def get_next(self):
            feed = next(self.items, None)
            return None if feed is None else {input_name: feed}

    prepared = target.with_name(f".{target.stem}.prepared.onnx")
    # onnxruntime prints its calibration steps and warns of every tensor it leaves in float: noise for a user
    root_logger, level = logging.getLogger(), logging.getLogger().level
    root_logger.setLevel(logging.ERROR)
    try:
        with contextlib.redirect_stdout(io.StringIO()):
            quant_pre_process(str(source), str(prepared))  # shape inference and graph folding, as quantizing expects
            quantize_static(str(prepared), str(target), Feeds(), quant_format=getattr(QuantFormat, layout),
                            per_channel=True, activation_type=QuantType.QUInt8, weight_type=QuantType.QInt8,
                            calibrate_method=methods[calibration])
    finally:
        root_logger.setLevel(level)
        prepared.unlink(missing_ok=True)


def mask_agreement(policy: Policy, quantized: Policy, feeds: list[np.ndarray]) -> float:
    """Mean IoU of the int8 segmenter's masks against the fp32 one's on the calibration views, as thresholded
    before the morphological clean-up (the networks' own difference)."""
    ious = []
    for feed in feeds:
        reference = _masks(policy, feed)
        for a, b in zip(reference, _masks(quantized, feed)):
            union = np.logical_or(a, b).sum()
            ious.append(1.0 if union == 0 else np.logical_and(a, b).sum() / union)
    return float(np.mean(ious))


def _masks(policy: Policy, feed: np.ndarray) -> list[np.ndarray]:
    logits = policy.segmenter.session.run(None, {INPUTS["segmenter"]: feed})[0]
    return list(logits[:, 1] > logits[:, 0])


def quantize_policy(source: str | Path | None, roots: list[Path], out: Path, samples: int = 64,
                    calibration: str = "percentile", progress: bool = True) -> Path:
    """Write ``out``, a policy folder: ``source``'s policy.json with both networks as int8 copies calibrated on
    about ``samples`` samples of ``roots``, and how they were made and how far they moved from fp32. The folder is
    built beside ``out`` and moved in at the end, so a failed run leaves ``out`` as it was."""
    policy = Policy(source)
    out = Path(out)
    if "quantization" in policy.meta:
        raise ThetaSimError(f"{policy.folder} is already an int8 copy (of {policy.meta['quantization'].get('from')}); "
                            f"quantize the float policy")
    if not 1 <= samples <= MAX_SAMPLES:
        raise ThetaSimError(f"--samples {samples}: calibrate on 1 to {MAX_SAMPLES} samples (each is held in memory)")
    if out.resolve() == policy.folder.resolve():
        raise ThetaSimError(f"--out {out} is the policy itself; the int8 copy goes into a folder of its own")
    _check_replaceable(out, policy.folder)
    feeds = calibration_set(policy, roots, samples, progress)
    with staged_folder(out, last=POLICY_JSON) as staging:
        files = {role: f"{role}.int8.onnx" for role in INPUTS}
        for role, input_name in INPUTS.items():
            quantize_network(policy.folder / policy.meta["files"][role], staging / files[role], input_name,
                             getattr(feeds, role), calibration)
        meta = {**policy.meta, "name": f"{policy.meta['name']}-int8", "files": files}
        meta.pop("card", None)  # the fp32 policy's held-out figures are not this one's
        for role in INPUTS:  # its export check describes the fp32 file, not this one
            meta[role] = {key: value for key, value in meta[role].items() if key != "onnx_vs_torch_max_abs"}
        write_atomic(staging / POLICY_JSON, (json.dumps(meta, indent=2) + "\n").encode())
        quantized = Policy(staging)  # loaded as any policy is, to measure it; its policy.json then gains the figures
        views = INPUTS["classifier"]
        logits = [(policy.classifier.run(None, {views: f})[0], quantized.classifier.run(None, {views: f})[0])
                  for f in feeds.classifier]
        meta["quantization"] = {
            "method": "onnxruntime static QDQ: int8 weights per output channel, uint8 activations",
            "calibration": calibration, "samples": len(feeds.segmenter),
            "data": [str(root) for root in roots], "from": policy.meta["name"],
            "from_folder": str(policy.folder.resolve()),
            "mask_iou_vs_fp32": round(mask_agreement(policy, quantized, feeds.segmenter), 4),
            "classifier_bins_agree_vs_fp32": round(float(np.mean([(a.argmax(-1) == b.argmax(-1)).mean()
                                                                  for a, b in logits])), 4),
            "classifier_logits_max_abs_vs_fp32": round(float(max(np.abs(a - b).max() for a, b in logits)), 4)}
        write_atomic(staging / POLICY_JSON, (json.dumps(meta, indent=2) + "\n").encode())
    return out


def _check_replaceable(out: Path, source: Path) -> None:
    """``out`` may be new, empty, or an earlier int8 copy of the same policy folder; anything else is refused."""
    if not out.exists():
        return
    if not out.is_dir():
        raise ThetaSimError(f"--out {out} is a file; give a folder")
    if (out / POLICY_JSON).exists():
        try:
            meta = json.loads((out / POLICY_JSON).read_text())
        except (OSError, UnicodeDecodeError, ValueError):
            raise ThetaSimError(f"{out / POLICY_JSON} is unreadable; choose a new or empty --out") from None
        quantization = meta.get("quantization") if isinstance(meta, dict) else None
        if not (isinstance(quantization, dict) and quantization.get("from_folder") == str(source.resolve())):
            name = meta.get("name") if isinstance(meta, dict) else None
            raise ThetaSimError(f"{out} holds another policy ({name!r}), not an int8 copy of {source}; choose a new "
                                f"or empty --out")
    elif any(out.iterdir()):
        raise ThetaSimError(f"{out} is not empty and holds no policy; choose a new or empty --out")
