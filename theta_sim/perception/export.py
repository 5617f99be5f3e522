"""Turn trained checkpoints into a policy folder: both models in ONNX, checked against torch, and policy.json."""

from __future__ import annotations

import json
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from theta_sim.errors import ThetaSimError
from theta_sim.files import write_atomic
from theta_sim.joints import bin_edges_deg
from theta_sim.perception.bins import TEMPERATURE
from theta_sim.perception.policy import FORMAT, FORMAT_VERSION, POLICY_JSON
from theta_sim.perception.train import TrainConfig, build_model

ONNX_OPSET = 17
FILES = {"segmenter": "segmenter.onnx", "classifier": "classifier.onnx"}
TOLERANCE = 1e-3  # largest |onnxruntime - torch| accepted on random inputs, in logits


def model_from_checkpoint(path: Path) -> tuple[torch.nn.Module, TrainConfig]:
    """The model and settings of a ``checkpoint-<model>.pt`` that ``theta-sim train`` wrote."""
    import pickle

    try:
        state = torch.load(path, map_location="cpu", weights_only=False)
    except (OSError, RuntimeError, EOFError, pickle.UnpicklingError) as error:
        raise ThetaSimError(f"cannot read checkpoint {path}: {error}") from None
    if not isinstance(state, dict) or not {"config", "model"} <= state.keys():
        raise ThetaSimError(f"{path} is not a checkpoint written by theta-sim train (no config and model in it)")
    try:
        config = TrainConfig(**{**state["config"], "size": tuple(state["config"]["size"])})
        model = build_model(config)
        model.load_state_dict(state["model"])
    except (TypeError, KeyError, RuntimeError) as error:  # settings or weights of another theta-sim version
        raise ThetaSimError(f"{path} does not match this theta-sim's models: {error}") from None
    return model.eval(), config


class _OneInput(torch.nn.Module):
    """A model called with its first argument only: the TorchScript exporter passes every optional argument of
    forward (the classifier's with_keypoints) as a traced tensor otherwise."""

    def __init__(self, model: torch.nn.Module) -> None:
        super().__init__()
        self.model = model

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.model(x)


def export_onnx(model: torch.nn.Module, example: torch.Tensor, path: Path, input_name: str, output_name: str) -> float:
    """Write ``model`` as ONNX (batch dimension dynamic); returns the largest difference from torch on random input."""
    import onnxruntime as ort

    import warnings

    path.parent.mkdir(parents=True, exist_ok=True)
    with warnings.catch_warnings():  # the TorchScript exporter: the dynamo one would need onnxscript as well
        warnings.simplefilter("ignore", DeprecationWarning)
        torch.onnx.export(_OneInput(model).train(model.training), example, str(path), dynamo=False,
                          opset_version=ONNX_OPSET,
                          input_names=[input_name], output_names=[output_name],
                          dynamic_axes={input_name: {0: "batch"}, output_name: {0: "batch"}})
    session = ort.InferenceSession(str(path), providers=["CPUExecutionProvider"])
    probe = torch.rand(2, *example.shape[1:])
    with torch.no_grad():
        expected = model(probe).numpy()
    difference = float(np.abs(session.run(None, {input_name: probe.numpy()})[0] - expected).max())
    if difference > TOLERANCE:
        raise ThetaSimError(f"{path}: onnxruntime differs from torch by {difference:g} (> {TOLERANCE:g})")
    return difference


@dataclass(frozen=True)
class SegmenterSource:
    """A trained segmenter as ONNX: the file, the size it runs at, the HSV band its policy applies after it, and
    what policy.json says of it."""

    onnx: Path
    size: tuple[int, int]
    hsv_band: dict | None
    meta: dict


def segmenter_source(source: Path) -> SegmenterSource:
    """The segmenter of a policy folder (its ONNX as it is), or a segmenter checkpoint exported to ONNX next to
    itself (``checkpoint-segmenter.onnx``). Training cuts its views with it; write_policy ships it."""
    from theta_sim.perception.policy import read_policy_json

    source = Path(source)
    if source.is_dir():
        meta = read_policy_json(source)
        return SegmenterSource(source / meta["files"]["segmenter"], tuple(meta["image_size"]), meta.get("hsv_band"),
                               dict(meta["segmenter"], copied_from=meta["name"]))
    model, config = model_from_checkpoint(source)
    if config.model != "segmenter":
        raise ThetaSimError(f"{source} is not a segmenter checkpoint (it holds a {config.model})")
    width, height = config.size
    onnx = source.with_suffix(".onnx")
    difference = export_onnx(model, torch.rand(1, 3, height, width), onnx, "image", "logits")
    return SegmenterSource(onnx, config.size, None, {"arch": config.segmenter, "onnx_vs_torch_max_abs": difference,
                                                     **_lineage(config)})


def _lineage(config: TrainConfig) -> dict:
    """What a network's policy.json entry says of the policy folder its training went on from (train --init-from)."""
    lineage = {"started_from": Path(config.init_from).name} if config.init_from else {}
    if config.teacher:  # train --teacher: its soft bins were learned as well
        lineage.update(taught_by=Path(config.teacher).name, distill=config.distill)
    return lineage


def write_policy(folder: Path, classifier_checkpoint: Path, segmenter: Path, name: str,
                 hsv_band: dict | None = None, card: dict | None = None) -> Path:
    """Export the classifier checkpoint into ``folder`` with a segmenter, and write its policy.json.

    ``segmenter``: a segmenter checkpoint or a policy folder (:func:`segmenter_source`); a classifier trained on a
    segmenter's masks (TrainConfig.crop_masks) must ship with that segmenter."""
    import shutil

    classifier, classifier_config = model_from_checkpoint(classifier_checkpoint)
    if classifier_config.model != "classifier":
        raise ThetaSimError(f"{classifier_checkpoint} is not a classifier checkpoint")
    chosen = segmenter_source(segmenter)
    crop = classifier_config.crop
    if crop is None and classifier_config.size != chosen.size:
        raise ThetaSimError(f"the classifier was trained at {classifier_config.size} and the segmenter at "
                            f"{chosen.size}; without a crop a policy runs both at one size")
    width, height = (crop.size, crop.size) if crop else classifier_config.size
    # Everything is checked and staged before the folder's files change, so a failed export leaves a policy that
    # was there as it was (never a new model beside an old policy.json).
    folder.mkdir(parents=True, exist_ok=True)
    staged = {role: folder / f".{file}.partial" for role, file in FILES.items()}
    for path in staged.values():  # left by an export that was killed: never to be moved in now
        path.unlink(missing_ok=True)
    try:
        difference = export_onnx(classifier, torch.rand(1, 9, height, width), staged["classifier"], "views",
                                 "logits")
        if chosen.onnx.resolve() != (folder / FILES["segmenter"]).resolve():
            shutil.copyfile(chosen.onnx, staged["segmenter"])
    except BaseException:
        for path in staged.values():
            path.unlink(missing_ok=True)
        raise
    for role, path in staged.items():
        if path.exists():
            os.replace(path, folder / FILES[role])
    meta = {"format": FORMAT, "format_version": FORMAT_VERSION if crop else 1, "name": name,
            "image_size": list(chosen.size), "bin_edges_deg": [float(e) for e in bin_edges_deg()],
            "temperature": TEMPERATURE, "hsv_band": hsv_band, **({"crop": crop.to_dict()} if crop else {}),
            "files": FILES,
            "classifier": {"arch": "mobilenet_v2", "width_mult": classifier_config.width_mult,
                           "fusion": classifier_config.fusion,
                           "trained_on": "segmenter masks" if classifier_config.crop_masks else "true masks",
                           **_lineage(classifier_config),
                           "onnx_vs_torch_max_abs": difference},
            "segmenter": chosen.meta,
            **({"card": card} if card else {})}
    write_atomic(folder / POLICY_JSON, (json.dumps(meta, indent=2) + "\n").encode())
    return folder
