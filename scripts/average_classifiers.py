"""A policy whose classifier is the element-wise mean of the weights of several policies' classifiers.

Usage: .venv/bin/python scripts/average_classifiers.py OUT POLICY POLICY [POLICY ...] [--name NAME]
The last POLICY gives the new policy everything but the classifier's weights: its segmenter, crop, HSV band and
training records. The mean is taken over the exported ONNX weights, in which each batch norm is folded into the
convolution before it. Training that goes on from a policy (``theta-sim train --init-from``) starts from exactly
those weights, so the versions of one such lineage share them as a parametrisation, and their mean is a network
between them ("model soup"; the weights of unrelated trainings have no such meaning and their mean is useless).
The graphs must be the same network: the same operators in the same order and weights of the same shapes.
Measure the result on a validation set (scripts/mask_ablation.py) before keeping it.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import sys
from pathlib import Path

import numpy as np

import theta_sim  # noqa: F401  (thread settings)
from theta_sim.errors import ThetaSimError, exit_status
from theta_sim.files import write_atomic
from theta_sim.perception.policy import POLICY_JSON, Policy, read_policy_json

# What must agree between the policies so that one set of weights means the same in all of them.
SAME_IN_ALL = ("image_size", "bin_edges_deg", "temperature", "crop")
SAME_CLASSIFIER = ("arch", "width_mult", "fusion")
CHECK_INPUTS = 8  # random stacks on which the averaged network, read back into torch, is checked on onnxruntime


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("out", type=Path, help="the new policy folder (must not hold a policy)")
    parser.add_argument("policies", type=Path, nargs="+", metavar="POLICY", help="policy folders, two or more")
    parser.add_argument("--name", help="the new policy's name (default: the folder's name)")
    args = parser.parse_args(argv)
    return exit_status(average, args, prog=Path(__file__).name)


def average(args: argparse.Namespace) -> None:
    if len(args.policies) < 2:
        raise ThetaSimError("averaging needs two or more policies")
    if (args.out / POLICY_JSON).exists():
        raise ThetaSimError(f"{args.out} already holds a policy; give a new folder")
    if args.out.exists() and (not args.out.is_dir() or any(args.out.iterdir())):
        raise ThetaSimError(f"{args.out} exists and is not an empty folder; give a new one")
    metas = [read_policy_json(folder) for folder in args.policies]
    base = metas[-1]
    for folder, meta in zip(args.policies, metas):
        differing = [key for key in SAME_IN_ALL if meta.get(key) != base.get(key)]
        differing += [f"classifier {key}" for key in SAME_CLASSIFIER
                      if meta["classifier"].get(key) != base["classifier"].get(key)]
        if differing:
            raise ThetaSimError(f"{folder} and {args.policies[-1]} differ in {', '.join(differing)}: their "
                                f"classifiers' weights cannot be averaged")
    graphs = [_load(folder / meta["files"]["classifier"]) for folder, meta in zip(args.policies, metas)]
    mean = mean_graph(graphs, args.policies)
    # Built beside --out and moved in whole, so a failure leaves no half-written policy behind.
    staging = args.out.with_name(f".{args.out.name}.partial")
    shutil.rmtree(staging, ignore_errors=True)
    staging.mkdir(parents=True)
    try:
        _write(staging, args, metas, mean)
        Policy(staging)  # loads as any policy does, or says why not
    except BaseException:
        shutil.rmtree(staging, ignore_errors=True)
        raise
    os.replace(staging, args.out)
    print(f"{args.out}: classifier averaged over {', '.join(map(str, args.policies))}")


def _write(folder: Path, args: argparse.Namespace, metas: list[dict], mean) -> None:
    """The averaged policy's files in ``folder``: the mean classifier, and the rest from the last policy."""
    import onnx

    base, last = metas[-1], args.policies[-1]
    classifier_file = folder / base["files"]["classifier"]
    write_atomic(classifier_file, mean.SerializeToString())
    shutil.copyfile(last / base["files"]["segmenter"], folder / base["files"]["segmenter"])
    for record in ("metrics-classifier.json", "curves-classifier.png", "metrics-segmenter.json",
                   "curves-segmenter.png"):
        if (last / record).is_file():
            shutil.copyfile(last / record, folder / record)
    onnx.checker.check_model(str(classifier_file))
    meta = dict(base, name=args.name or args.out.name)
    meta.pop("card", None)  # the card's figures are the last policy's, not this one's
    classifier = {key: value for key, value in base["classifier"].items() if key != "started_from"}
    classifier["averaged_from"] = [member["name"] for member in metas]
    classifier["onnx_vs_torch_max_abs"] = _read_back_difference(classifier_file, base)
    meta["classifier"] = classifier
    write_atomic(folder / POLICY_JSON, (json.dumps(meta, indent=2) + "\n").encode())


def _load(path: Path):
    import onnx

    try:
        return onnx.load(str(path))
    except Exception as error:  # onnx raises its own decode errors for truncated or foreign files
        raise ThetaSimError(f"cannot read {path}: {type(error).__name__}: {error}") from None


def mean_graph(graphs: list, names: list[Path]):
    """A copy of the first graph with each float weight the mean of that weight over ``graphs``. Weights are
    matched in order (the exporter's names can change between versions of it); the operators and shapes must
    agree, and any other weight (integer shapes and indices) must be equal in all."""
    from onnx import numpy_helper

    first = graphs[0]
    operators = [node.op_type for node in first.graph.node]
    weights = [[numpy_helper.to_array(item) for item in graph.graph.initializer] for graph in graphs]
    for graph, name, own in zip(graphs[1:], names[1:], weights[1:]):
        if [node.op_type for node in graph.graph.node] != operators or len(own) != len(weights[0]):
            raise ThetaSimError(f"{name}'s classifier is another network than {names[0]}'s (its operators differ)")
        for index, (mine, theirs) in enumerate(zip(own, weights[0])):
            if mine.shape != theirs.shape or mine.dtype != theirs.dtype:
                raise ThetaSimError(f"{name}'s classifier weight {index} is {mine.dtype} {mine.shape}, "
                                    f"{names[0]}'s {theirs.dtype} {theirs.shape}: another network")
            if not np.issubdtype(mine.dtype, np.floating) and not np.array_equal(mine, theirs):
                raise ThetaSimError(f"{name}'s classifier differs from {names[0]}'s in a fixed value (weight "
                                    f"{index}): another network")
    mean = type(first)()
    mean.CopyFrom(first)
    for index, item in enumerate(mean.graph.initializer):
        stack = [own[index] for own in weights]
        if np.issubdtype(stack[0].dtype, np.floating):
            averaged = np.mean(np.stack(stack).astype(np.float64), axis=0).astype(stack[0].dtype)
            item.CopyFrom(numpy_helper.from_array(averaged, item.name))
    return mean


def _read_back_difference(path: Path, meta: dict) -> float:
    """The averaged file read back into torch as the architecture the policy names (onnx_weights), and the largest
    difference from onnxruntime on random stacks: the check export.py makes on a trained network."""
    import torch

    from theta_sim.perception.models import AngleClassifier
    from theta_sim.perception.onnx_weights import load_onnx_weights

    side = meta["crop"]["size"] if meta.get("crop") else None
    width, height = (side, side) if side else meta["image_size"]
    model = AngleClassifier(meta["classifier"]["width_mult"], fusion=meta["classifier"].get("fusion", "stack"))
    inputs = torch.rand(CHECK_INPUTS, 9, height, width, generator=torch.Generator().manual_seed(0))
    return load_onnx_weights(model, path, inputs)


if __name__ == "__main__":
    sys.exit(main())
