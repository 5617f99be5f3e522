"""Policies combined from several policies' classifiers: an ensemble, whose classifier is the mean of their bin
logits as one ONNX file, and an average, one network whose weights are the mean of theirs.

Classifiers that learned from different samples make partly different errors, so the mean of their logits can be nearer
the truth than either (measured on theta-crop: docs/perception.md, "Ensembles"). The members' graphs are copied side by
side into one graph, their names prefixed ``member<k>/``, all fed by the one input ``views``; a Mean node gives the
policy's output ``logits`` (batch, 15, 10), and each member's own logits stay outputs of the graph
(``member<k>/logits``) after it, so a member can be checked or taken out again (``extract_member``) with nothing but the
policy's file. A policy runs an ensemble as any classifier: it reads the first output.

An average (``average_policy``) costs one classifier run, as any policy; it only means something for versions of one
lineage, each trained on from another's exported weights (measured on theta-crop: docs/perception.md, "Ensembles").

Every member must share the policy's segmenter, crop, image size, bins and temperature: each classifier learned
from that segmenter's masks, cut that way. The new policy keeps the first member's segmenter and settings.
"""

from __future__ import annotations

import hashlib
import json
import shutil
from pathlib import Path

import numpy as np

from theta_sim.errors import ThetaSimError
from theta_sim.files import staged_folder, write_atomic
from theta_sim.perception.policy import POLICY_JSON, read_policy_json

INPUT, OUTPUT = "views", "logits"  # the classifier's names, as export.py writes them
SAME_IN_ALL = ("image_size", "bin_edges_deg", "temperature", "hsv_band", "crop")
SAME_CLASSIFIER = ("arch", "width_mult", "fusion", "trained_on")
CHECK_INPUTS = 4  # random stacks on which the merged graph is checked against its members run alone
READ_BACK_INPUTS = 8  # random stacks on which an averaged graph, read back into torch, is checked
LINEAGE = ("started_from", "taught_by", "distill", "member_of",  # how a member's classifier came about
           "averaged_from")  # a member that is itself an average
TRAINING_RECORDS = ("metrics-classifier.json", "curves-classifier.png", "metrics-segmenter.json",
                    "curves-segmenter.png")  # an ensemble or average keeps its first member's, named so on its card
TOLERANCE = 1e-4  # float32 logits of order 10; a mean computed in another order differs by far less


def member_prefix(index: int) -> str:
    return f"member{index}/"


def merge_classifiers(sources: list[Path], target: Path) -> float:
    """Write ``target``: one ONNX graph whose output is the mean of the ``sources`` classifiers' bin logits.
    Returns the largest difference, on random inputs, from the mean of the members run on their own."""
    import onnx
    from onnx import compose, helper

    if len(sources) < 2:
        raise ThetaSimError("an ensemble needs two or more classifiers")
    models = [_load(path) for path in sources]
    first = models[0].graph
    for path, model in zip(sources[1:], models[1:]):
        if _signature(model) != _signature(models[0]):
            raise ThetaSimError(f"{path} takes or gives other shapes than {sources[0]} "
                                f"({_signature(model)} against {_signature(models[0])}): not the same classifier")
        if _opsets(model) != _opsets(models[0]):
            raise ThetaSimError(f"{path} was exported for opsets {_opsets(model)}, {sources[0]} for "
                                f"{_opsets(models[0])}: export both with the same theta-sim")
    nodes, initializers, outputs = [], [], []
    for index, model in enumerate(models):
        prefix = member_prefix(index)
        renamed = compose.add_prefix(model, prefix).graph
        # the members read the one input; Identity costs nothing once onnxruntime folds it away
        nodes.append(helper.make_node("Identity", [INPUT], [prefix + INPUT], name=f"{prefix}input"))
        nodes += renamed.node
        initializers += renamed.initializer
        outputs.append(renamed.output[0])
    mean = helper.make_node("Mean", [output.name for output in outputs], [OUTPUT], name="mean_of_members")
    graph = helper.make_graph(nodes + [mean], "ensemble", [first.input[0]],
                              [_renamed(first.output[0], OUTPUT)] + outputs, initializers)
    merged = helper.make_model(graph, opset_imports=list(models[0].opset_import),
                               producer_name="theta-sim ensemble")
    merged.ir_version = models[0].ir_version
    onnx.checker.check_model(merged)
    target.parent.mkdir(parents=True, exist_ok=True)
    onnx.save(merged, str(target))
    return _check(sources, target)


def members_of(path: Path) -> int:
    """How many members the ensemble graph at ``path`` holds (0: it is a single classifier)."""
    outputs = [output.name for output in _load(path).graph.output]
    return sum(1 for name in outputs if name.startswith("member") and name.endswith("/" + OUTPUT))


def extract_member(source: Path, index: int, target: Path) -> None:
    """Write ``target``: member ``index`` of the ensemble graph at ``source`` as a classifier of its own, the same
    network that went in (its names keep their prefix)."""
    import onnx.utils

    count = members_of(source)
    if count == 0:
        raise ThetaSimError(f"{source} is a single classifier, not an ensemble")
    if not 0 <= index < count:
        raise ThetaSimError(f"{source} has members 0 to {count - 1}; there is no member {index}")
    target.parent.mkdir(parents=True, exist_ok=True)
    onnx.utils.extract_model(str(source), str(target), [INPUT], [member_prefix(index) + OUTPUT],
                             check_model=True)


def ensemble_policy(members: list[Path], out: Path) -> Path:
    """Write the policy folder ``out``: the first member's policy with, as its classifier, the mean of all the
    members' classifiers. Built beside ``out`` and moved in at the end, so a failed run leaves ``out`` as it was."""
    from theta_sim.perception.policy import Policy

    out = Path(out)
    folders = _distinct_members(members, out, "an ensemble")
    metas = _compatible_members(folders)
    base, base_folder = metas[0], folders[0]
    with staged_folder(out, last=POLICY_JSON) as staging:
        files = {"segmenter": "segmenter.onnx", "classifier": "classifier.onnx"}
        _copy_first_members_files(base_folder, base, staging)
        difference = merge_classifiers([folder / meta["files"]["classifier"] for folder, meta in zip(folders, metas)],
                                       staging / files["classifier"])
        classifier = {key: base["classifier"][key] for key in SAME_CLASSIFIER if key in base["classifier"]}
        classifier["ensemble"] = {
            "combine": "mean of the members' bin logits",
            "members": [{"name": meta["name"], **{key: value for key, value in meta["classifier"].items()
                                                  if key not in SAME_CLASSIFIER}} for meta in metas],
            "vs_members_max_abs": difference}
        meta = {**base, "name": out.name, "files": files, "classifier": classifier,
                "segmenter": {**base["segmenter"], "copied_from": base["name"]}}
        meta.pop("card", None)  # the members' held-out figures are not the ensemble's
        write_atomic(staging / POLICY_JSON, (json.dumps(meta, indent=2) + "\n").encode())
        Policy(staging)  # it loads as any policy does
    return out


def average_policy(members: list[Path | str], out: Path) -> Path:
    """Write the policy folder ``out``: the first member's policy with, as its classifier, one network whose every
    weight is the mean of that weight over the members' classifiers ("model soup"; Wortsman et al. 2022).

    The mean is taken over the exported ONNX weights, each batch norm folded into the convolution before it.
    Training that goes on from a policy (``theta-sim train --init-from``) starts from exactly those weights, so the
    versions of one such lineage share them as a parametrisation and their mean is a network between them; the
    weights of unrelated trainings have no such meaning, and their mean is useless. Unlike an ensemble it costs one
    classifier run. Built beside ``out`` and moved in at the end."""
    from theta_sim.perception.policy import Policy

    out = Path(out)
    folders = _distinct_members(members, out, "an average")
    metas = _compatible_members(folders)
    base, base_folder = metas[0], folders[0]
    sources = [folder / meta["files"]["classifier"] for folder, meta in zip(folders, metas)]
    mean = mean_graph([_load(path) for path in sources], sources)
    with staged_folder(out, last=POLICY_JSON) as staging:
        _copy_first_members_files(base_folder, base, staging)
        write_atomic(staging / "classifier.onnx", mean.SerializeToString())
        # the first member's own lineage (started from, taught by) is not the average's: each member's is kept
        classifier = {key: base["classifier"][key] for key in (*SAME_CLASSIFIER, "crop_masks_from")
                      if key in base["classifier"]}
        classifier["averaged_from"] = [meta["name"] for meta in metas]
        classifier["members"] = [{"name": meta["name"], **{key: meta["classifier"][key] for key in LINEAGE
                                                           if key in meta["classifier"]}} for meta in metas]
        classifier["onnx_vs_torch_max_abs"] = _read_back_difference(staging / "classifier.onnx", base)
        meta = {**base, "name": out.name, "files": {"segmenter": "segmenter.onnx", "classifier": "classifier.onnx"},
                "classifier": classifier, "segmenter": {**base["segmenter"], "copied_from": base["name"]}}
        meta.pop("card", None)  # the card's figures are the first member's, not this network's
        write_atomic(staging / POLICY_JSON, (json.dumps(meta, indent=2) + "\n").encode())
        Policy(staging)
    return out


def _copy_first_members_files(folder: Path, meta: dict, staging: Path) -> None:
    """Copy the segmenter and the training records (curves, per-epoch metrics) of the first member, whose
    segmenter the new policy runs and whose training its card describes."""
    shutil.copyfile(folder / meta["files"]["segmenter"], staging / "segmenter.onnx")
    for record in TRAINING_RECORDS:
        if (folder / record).is_file():
            shutil.copyfile(folder / record, staging / record)


def mean_graph(graphs: list, names: list[Path]):
    """A copy of the first graph with each float weight the mean of that weight over ``graphs``: its initializers
    and the tensors of its Constant nodes (where the exporter keeps some folded weights). Weights are matched in
    order (the exporter's names can change between versions of it); the operators and shapes must agree, and any
    other weight (integer shapes and indices) must be equal in all."""
    from onnx import numpy_helper

    first = graphs[0]
    operators = [node.op_type for node in first.graph.node]
    weights = [[numpy_helper.to_array(tensor) for tensor in _weight_tensors(graph)] for graph in graphs]
    for graph, name, own in zip(graphs[1:], names[1:], weights[1:]):
        if [node.op_type for node in graph.graph.node] != operators or len(own) != len(weights[0]):
            raise ThetaSimError(f"{name} is another network than {names[0]} (its operators differ)")
        for index, (mine, theirs) in enumerate(zip(own, weights[0])):
            if mine.shape != theirs.shape or mine.dtype != theirs.dtype:
                raise ThetaSimError(f"{name}'s weight {index} is {mine.dtype} {mine.shape}, {names[0]}'s "
                                    f"{theirs.dtype} {theirs.shape}: another network")
            if not np.issubdtype(mine.dtype, np.floating) and not np.array_equal(mine, theirs):
                raise ThetaSimError(f"{name} differs from {names[0]} in a fixed value (weight {index}): "
                                    f"another network")
    mean = type(first)()
    mean.CopyFrom(first)
    for index, tensor in enumerate(_weight_tensors(mean)):
        stack = [own[index] for own in weights]
        if np.issubdtype(stack[0].dtype, np.floating):
            averaged = np.mean(np.stack(stack).astype(np.float64), axis=0).astype(stack[0].dtype)
            tensor.CopyFrom(numpy_helper.from_array(averaged, tensor.name))
    return mean


def _weight_tensors(model) -> list:
    """Every tensor a graph holds, in order: its initializers, then the values of its Constant nodes."""
    constants = [node.attribute[0].t for node in model.graph.node
                 if node.op_type == "Constant" and node.attribute and node.attribute[0].HasField("t")]
    return [*model.graph.initializer, *constants]


def _read_back_difference(path: Path, meta: dict) -> float:
    """The averaged file read back into torch as the architecture the policy names (onnx_weights), and the largest
    difference from onnxruntime on random stacks: the check export.py makes on a trained network."""
    import torch

    from theta_sim.perception.models import AngleClassifier
    from theta_sim.perception.onnx_weights import load_onnx_weights

    side = meta["crop"]["size"] if meta.get("crop") else None
    width, height = (side, side) if side else meta["image_size"]
    model = AngleClassifier(meta["classifier"]["width_mult"], fusion=meta["classifier"].get("fusion", "stack"))
    inputs = torch.rand(READ_BACK_INPUTS, 9, height, width, generator=torch.Generator().manual_seed(0))
    return load_onnx_weights(model, path, inputs)


def member_policy(source: Path | str, index: int, out: Path) -> Path:
    """Write the policy folder ``out``: the ensemble policy ``source`` with member ``index`` as its classifier,
    as that member was before it joined (for instance to train on from it with ``theta-sim train --init-from``)."""
    from theta_sim.perception.policy import Policy, resolve_policy

    folder = resolve_policy(source)
    meta = read_policy_json(folder)
    ensemble = meta["classifier"].get("ensemble")
    if ensemble is None:
        raise ThetaSimError(f"{folder}'s classifier is a single network, not an ensemble: it has no members")
    out = Path(out)
    if out.resolve() == folder.resolve():
        raise ThetaSimError(f"--out {out} is the ensemble itself; the member goes into a folder of its own")
    _check_new(out)
    with staged_folder(out, last=POLICY_JSON) as staging:
        files = dict(meta["files"])
        shutil.copyfile(folder / files["segmenter"], staging / files["segmenter"])
        extract_member(folder / files["classifier"], index, staging / files["classifier"])
        member = dict(ensemble["members"][index])
        classifier = {key: value for key, value in meta["classifier"].items() if key != "ensemble"}
        classifier.update({key: value for key, value in member.items() if key != "name"})
        classifier["member_of"] = meta["name"]
        new = {**meta, "name": out.name, "classifier": classifier}
        new.pop("card", None)
        write_atomic(staging / POLICY_JSON, (json.dumps(new, indent=2) + "\n").encode())
        Policy(staging)
    return out


def _load(path: Path):
    import onnx

    try:
        return onnx.load(str(path))
    except Exception as error:  # a missing file (OSError), or protobuf's DecodeError for a truncated or foreign one
        raise ThetaSimError(f"cannot read {path} as ONNX: {type(error).__name__}: {error}") from None


def _shape(value_info) -> list:
    return [d.dim_value or d.dim_param for d in value_info.type.tensor_type.shape.dim]


def _signature(model) -> tuple:
    graph = model.graph
    if len(graph.input) != 1 or graph.input[0].name != INPUT:
        return ("inputs", [i.name for i in graph.input])
    return (_shape(graph.input[0]), _shape(graph.output[0]), graph.output[0].type.tensor_type.elem_type)


def _opsets(model) -> dict:
    return {opset.domain: opset.version for opset in model.opset_import}


def _renamed(value_info, name: str):
    copy = type(value_info)()
    copy.CopyFrom(value_info)
    copy.name = name
    return copy


def _check(sources: list[Path], target: Path) -> float:
    """The merged graph's mean against the members run alone, on random stacks of the members' input shape."""
    import onnxruntime as ort

    sessions = [ort.InferenceSession(str(path), providers=["CPUExecutionProvider"]) for path in sources]
    merged = ort.InferenceSession(str(target), providers=["CPUExecutionProvider"])
    shape = [side if isinstance(side, int) else 1 for side in sessions[0].get_inputs()[0].shape]
    inputs = np.random.default_rng(0).random((CHECK_INPUTS, *shape[1:]), dtype=np.float32)
    difference = 0.0
    for stack in inputs:
        feed = {INPUT: stack[None]}
        expected = np.mean([session.run(None, feed)[0] for session in sessions], axis=0)
        difference = max(difference, float(np.abs(merged.run([OUTPUT], feed)[0] - expected).max()))
    if difference > TOLERANCE:
        raise ThetaSimError(f"{target}: the merged classifier differs from its members' mean by {difference:g}")
    return difference


def _distinct_members(members: list[Path | str], out: Path, what: str) -> list[Path]:
    """The members' policy folders, two or more, none named twice and none the folder ``out`` to be written."""
    from theta_sim.perception.policy import resolve_policy

    folders = [resolve_policy(member) for member in members]
    if len(folders) < 2:
        raise ThetaSimError(f"{what} needs two or more policies (or --member K to take one out of an ensemble)")
    if len({folder.resolve() for folder in folders}) < len(folders):
        raise ThetaSimError("a policy is named twice: its members would not be independent")
    if any(Path(out).resolve() == folder.resolve() for folder in folders):
        raise ThetaSimError(f"--out {out} is one of the members; the new policy goes into a folder of its own")
    _check_new(Path(out))
    return folders


def _compatible_members(folders: list[Path]) -> list[dict]:
    """The members' policy.json, after checking that one policy can run any of their classifiers: float
    networks, no ensemble among them, and the first member's segmenter, crop, size, bins and temperature."""
    metas = [read_policy_json(folder) for folder in folders]
    base, base_folder = metas[0], folders[0]
    base_segmenter = _digest(base_folder / base["files"]["segmenter"])
    for folder, meta in zip(folders, metas):
        if "ensemble" in meta["classifier"]:
            raise ThetaSimError(f"{folder} is an ensemble already; name its members instead")
        if "quantization" in meta:
            raise ThetaSimError(f"{folder} is an int8 copy; combine float policies, then quantize the result")
        differing = [key for key in SAME_IN_ALL if meta.get(key) != base.get(key)]
        differing += [f"classifier {key}" for key in SAME_CLASSIFIER
                      if meta["classifier"].get(key) != base["classifier"].get(key)]
        if _digest(folder / meta["files"]["segmenter"]) != base_segmenter:
            differing.append("segmenter (each classifier learned its own segmenter's masks)")
        if differing:
            raise ThetaSimError(f"{folder} and {base_folder} differ in {', '.join(differing)}: one policy cannot "
                                f"run both classifiers")
    return metas


def _digest(path: Path) -> str:
    try:
        return hashlib.sha256(Path(path).read_bytes()).hexdigest()
    except OSError as error:
        raise ThetaSimError(f"cannot read {path}: {error.strerror}") from None


def _check_new(out: Path) -> None:
    if out.exists() and (not out.is_dir() or any(out.iterdir())):
        raise ThetaSimError(f"--out {out} exists and is not an empty folder; give a new one")
