"""A policy's ONNX networks carried back into torch, so that training can go on from a shipped policy (for instance
on real webcam data) when its checkpoints are gone: a policy folder is all a user has.

The ONNX files hold every weight the network runs with, but the exporter folds each batch norm into the
convolution before it (W' = W * gamma / sqrt(var + eps), b' = beta + (b - mean) * gamma / sqrt(var + eps)). Put back,
each convolution gets W' and its batch norm the affine map that adds b' after it. That map is exact in eval mode
for any running mean and variance once gamma = sqrt(var + eps) and beta = mean + b'; so the mean and variance are
set to the statistics of the convolution's output on real inputs (``calibration``), which keeps the network close
to the policy in train mode too, where batch norm divides by the batch's own statistics.

Convolutions and linear layers are matched in the order they run in torch, which is the order the exporter traced
them in, each pair checked by its weight's shape; the result is checked against onnxruntime on the calibration
inputs.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch
from torch import nn

from theta_sim.errors import ThetaSimError
from theta_sim.perception.export import TOLERANCE  # the export's own check, the same bound on the way back

_LAYERS = (nn.Conv2d, nn.Linear)


def load_onnx_weights(model: nn.Module, onnx_path: Path, calibration: torch.Tensor) -> float:
    """Set ``model``'s weights to those of the ONNX network at ``onnx_path`` (exported from a model built the
    same way), calibrating its batch norms on ``calibration`` (a batch of real inputs); returns the largest
    difference from onnxruntime on that batch. A file of another architecture is a clear error."""
    onnx_layers = _onnx_layers(Path(onnx_path))
    model = model.eval()
    ran, norm_after = _layers_in_running_order(model, calibration)
    if len(ran) != len(onnx_layers):
        raise ThetaSimError(f"{onnx_path} has {len(onnx_layers)} convolution and linear layers, this model "
                            f"{len(ran)}: it was exported from another architecture")
    biases = {}
    with torch.no_grad():
        for index, ((name, layer), (weight, bias)) in enumerate(zip(ran, onnx_layers)):
            if tuple(layer.weight.shape) != weight.shape:
                raise ThetaSimError(f"{onnx_path}: layer {index} ({name}) is {tuple(layer.weight.shape)} in this "
                                    f"model and {weight.shape} in the file: another architecture or width")
            layer.weight.copy_(torch.from_numpy(weight))
            norm = norm_after.get(name)
            if norm is not None:  # folded: the batch norm adds the bias
                biases[name] = torch.from_numpy(bias if bias is not None else np.zeros(weight.shape[0], np.float32))
                _set_norm(norm, torch.zeros(weight.shape[0]), torch.ones(weight.shape[0]) - norm.eps, biases[name])
            elif layer.bias is not None:
                layer.bias.copy_(torch.from_numpy(bias) if bias is not None else torch.zeros_like(layer.bias))
            elif bias is not None and np.any(bias != 0):
                raise ThetaSimError(f"{onnx_path}: layer {index} ({name}) has a bias in the file but none here")
        _calibrate(model, calibration, {name: norm_after[name] for name in biases}, biases)
    return _difference(model, Path(onnx_path), calibration)


def _onnx_layers(path: Path) -> list[tuple[np.ndarray, np.ndarray | None]]:
    """(weight, bias or None) of each Conv and Gemm node of the file, in the graph's order."""
    import onnx
    from onnx import numpy_helper

    try:
        graph = onnx.load(str(path)).graph
    except Exception as error:  # a missing file (OSError), or protobuf's DecodeError for a truncated or foreign one
        raise ThetaSimError(f"cannot read {path} as ONNX: {type(error).__name__}: {error}") from None
    constants = {tensor.name: numpy_helper.to_array(tensor) for tensor in graph.initializer}
    for node in graph.node:  # the TorchScript exporter keeps some folded tensors as Constant nodes
        if node.op_type == "Constant" and node.attribute and node.attribute[0].HasField("t"):
            constants[node.output[0]] = numpy_helper.to_array(node.attribute[0].t)
    layers = []
    for node in graph.node:
        if node.op_type not in ("Conv", "Gemm"):
            continue
        try:
            weight = constants[node.input[1]]
            bias = constants[node.input[2]] if len(node.input) > 2 and node.input[2] else None
        except KeyError:
            raise ThetaSimError(f"{path}: node {node.name} takes its weights at run time, not from the file") \
                from None
        if node.op_type == "Gemm" and not any(a.name == "transB" and a.i == 1 for a in node.attribute):
            weight = weight.T  # torch's Linear keeps (out, in)
        layers.append((np.array(weight, np.float32), None if bias is None else np.array(bias, np.float32)))  # writable
    return layers


def _layers_in_running_order(model: nn.Module, example: torch.Tensor):
    """[(name, layer)] of the convolutions and linear layers a forward pass runs, in order, and {layer name: the
    batch norm that runs straight after it on its output}."""
    events, handles = [], []
    for name, module in model.named_modules():
        if isinstance(module, _LAYERS + (nn.BatchNorm2d,)):
            handles.append(module.register_forward_hook(
                lambda module, inputs, output, name=name: events.append((name, module, inputs[0], output))))
    try:
        with torch.no_grad():
            model(example)
    finally:
        for handle in handles:
            handle.remove()
    ran, norm_after, seen = [], {}, set()
    for i, (name, module, _, output) in enumerate(events):
        if not isinstance(module, _LAYERS) or name in seen:
            continue
        seen.add(name)
        ran.append((name, module))
        if i + 1 < len(events):
            _, following, following_input, _ = events[i + 1]
            if isinstance(following, nn.BatchNorm2d) and following_input is output:
                norm_after[name] = following
    return ran, norm_after


def _set_norm(norm: nn.BatchNorm2d, mean: torch.Tensor, var: torch.Tensor, bias: torch.Tensor) -> None:
    """Make ``norm`` add ``bias`` in eval mode, given running statistics ``mean`` and ``var``."""
    norm.running_mean.copy_(mean)
    norm.running_var.copy_(var)
    norm.weight.copy_(torch.sqrt(var + norm.eps))
    norm.bias.copy_(mean + bias)


def _calibrate(model: nn.Module, inputs: torch.Tensor, norms: dict[str, nn.BatchNorm2d],
               biases: dict[str, torch.Tensor]) -> None:
    """Each batch norm's running statistics from its convolution's output on ``inputs`` (eval mode: the network
    is already the policy's, so every layer sees what it will see)."""
    statistics, handles = {}, []
    layers = dict(model.named_modules())
    for name in norms:
        def keep(module, args, output, name=name):
            channels = output.transpose(0, 1).reshape(output.shape[1], -1)
            statistics[name] = (channels.mean(dim=1), channels.var(dim=1, unbiased=False))
        handles.append(layers[name].register_forward_hook(keep))
    try:
        model(inputs)
    finally:
        for handle in handles:
            handle.remove()
    for name, norm in norms.items():
        mean, var = statistics[name]
        _set_norm(norm, mean, var, biases[name])


def _difference(model: nn.Module, path: Path, inputs: torch.Tensor) -> float:
    import onnxruntime as ort

    session = ort.InferenceSession(str(path), providers=["CPUExecutionProvider"])
    wanted = session.get_inputs()[0].shape[2:]  # fixed when exported: a policy runs at one size
    if all(isinstance(side, int) for side in wanted) and list(inputs.shape[2:]) != list(wanted):
        # trained on at another size (a whole-view policy's classifier going on with crops): checked at its own
        inputs = nn.functional.interpolate(inputs, size=tuple(wanted), mode="bilinear", align_corners=False)
    feed = {session.get_inputs()[0].name: inputs.contiguous().numpy()}
    with torch.no_grad():
        difference = float(np.abs(session.run(None, feed)[0] - model(inputs).numpy()).max())
    if difference > TOLERANCE:
        raise ThetaSimError(f"{path}: the weights loaded into torch differ from onnxruntime by {difference:g} "
                            f"(> {TOLERANCE:g}); was it exported from this architecture?")
    return difference
