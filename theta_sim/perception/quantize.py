"""Int8 copies of a policy's two networks for the real-time path.

onnxruntime's static quantization (QDQ format, int8 weights per output channel, uint8 activations) with activation
ranges calibrated on a rendered dataset run through the policy itself: the segmenter on the views as the policy
resizes and normalises them, the classifier on the stacks the fp32 policy cuts from them. The copy is a policy
folder of its own, beside the original, so either one is chosen by name and the fp32 one is never overwritten.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from tqdm import tqdm

from theta_sim.dataset.labels import load_labels
from theta_sim.errors import ThetaSimError
from theta_sim.files import write_atomic
from theta_sim.perception.policy import POLICY_JSON, Policy, classifier_views
from theta_sim.perception.views import stack_views

INPUTS = {"segmenter": "image", "classifier": "views"}  # each network's input name, as export.py writes it
# Percentile calibration (activation ranges clipped to the 0.001 / 99.999 percentiles) kept the segmenter's masks
# closer to fp32 than min-max on the selection set (docs/perception.md, "Int8 policies").
CALIBRATIONS = ("percentile", "minmax", "entropy")


@dataclass(frozen=True)
class CalibrationSet:
    """The two networks' inputs for the calibration samples: segmenter batches (3, 3, H, W) float32 and classifier
    stacks (1, 9, S, S) float32, one of each per sample."""
    segmenter: list[np.ndarray]
    classifier: list[np.ndarray]


def calibration_set(policy: Policy, roots: list[Path], samples: int, progress: bool = True) -> CalibrationSet:
    """``samples`` samples spread evenly over the roots' labels (so gestures and random poses both appear), run
    through ``policy`` as Policy.predict runs them."""
    from theta_sim.perception.evaluate import read_views

    records = [(Path(root), record) for root in roots for record in load_labels(root).records]
    if not records:
        raise ThetaSimError(f"no samples to calibrate on in {', '.join(map(str, roots))}")
    picks = np.unique(np.linspace(0, len(records) - 1, min(samples, len(records))).round().astype(int))
    segmenter_feeds, classifier_feeds = [], []
    for index in tqdm(picks, desc="calibration views", unit="sample", disable=not progress):
        root, record = records[index]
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
    try:
        quant_pre_process(str(source), str(prepared))  # shape inference and graph folding, as quantizing expects
        quantize_static(str(prepared), str(target), Feeds(), quant_format=getattr(QuantFormat, layout),
                        per_channel=True, activation_type=QuantType.QUInt8, weight_type=QuantType.QInt8,
                        calibrate_method=methods[calibration])
    finally:
        prepared.unlink(missing_ok=True)
        for leftover in target.parent.glob("augmented_model*.onnx"):  # the calibrator's scratch copy
            leftover.unlink(missing_ok=True)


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
    logits = policy.segmenter.session.run(None, {"image": feed})[0]
    return list(logits[:, 1] > logits[:, 0])


def quantize_policy(source: str | Path | None, roots: list[Path], out: Path, samples: int = 64,
                    calibration: str = "percentile", progress: bool = True) -> Path:
    """Write ``out``, a policy folder: ``source``'s policy.json with both networks as int8 copies calibrated on
    ``samples`` samples of ``roots``, and how they were made and how far they moved from fp32."""
    policy = Policy(source)
    out = Path(out)
    if out.resolve() == policy.folder.resolve():
        raise ThetaSimError(f"--out {out} is the policy itself; the int8 copy goes into a folder of its own")
    if (out / POLICY_JSON).exists() and read_name(out) != f"{policy.meta['name']}-int8":
        raise ThetaSimError(f"{out} holds another policy ({read_name(out)!r}); choose an empty --out")
    feeds = calibration_set(policy, roots, samples, progress)
    out.mkdir(parents=True, exist_ok=True)
    files = {}
    for role, input_name in INPUTS.items():
        files[role] = f"{role}.int8.onnx"
        quantize_network(policy.folder / policy.meta["files"][role], out / files[role], input_name,
                         getattr(feeds, role), calibration)
    meta = {**policy.meta, "name": f"{policy.meta['name']}-int8", "files": files}
    meta.pop("card", None)  # the fp32 policy's held-out figures are not this one's
    write_atomic(out / POLICY_JSON, (json.dumps(meta, indent=2) + "\n").encode())
    quantized = Policy(out)  # loaded as any policy is, to measure it; its policy.json then gains the measurement
    logits = [(policy.classifier.run(None, {"views": f})[0], quantized.classifier.run(None, {"views": f})[0])
              for f in feeds.classifier]
    meta["quantization"] = {
        "method": "onnxruntime static QDQ: int8 weights per output channel, uint8 activations",
        "calibration": calibration, "samples": len(feeds.segmenter),
        "data": [str(root) for root in roots], "from": policy.meta["name"],
        "mask_iou_vs_fp32": round(mask_agreement(policy, quantized, feeds.segmenter), 4),
        "classifier_bins_agree_vs_fp32": round(float(np.mean([(a.argmax(-1) == b.argmax(-1)).mean()
                                                              for a, b in logits])), 4)}
    write_atomic(out / POLICY_JSON, (json.dumps(meta, indent=2) + "\n").encode())
    return out


def read_name(folder: Path) -> str | None:
    try:
        return json.loads((folder / POLICY_JSON).read_text()).get("name")
    except (OSError, ValueError, AttributeError):
        return None
