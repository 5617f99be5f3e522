"""A policy's ONNX networks read back into torch, and training that starts from a policy."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch

from theta_sim.errors import ThetaSimError


def _classifier(width=0.35):
    from theta_sim.perception.models import AngleClassifier

    return AngleClassifier(width)


def test_a_policys_networks_read_back_run_as_the_policy_does(tiny_policy):
    from theta_sim.perception.models import Segmenter
    from theta_sim.perception.onnx_weights import load_onnx_weights

    torch.manual_seed(0)
    views = torch.rand(12, 9, 48, 48)
    classifier = _classifier()
    assert load_onnx_weights(classifier, tiny_policy / "classifier.onnx", views) < 1e-4  # checked on onnxruntime
    images = torch.randn(6, 3, 48, 48)
    assert load_onnx_weights(Segmenter("lraspp"), tiny_policy / "segmenter.onnx", images) < 1e-4
    # the batch norms hold the calibration batch's statistics, so train mode (the batch's own statistics) runs that
    # batch as eval mode does: training starts from the policy, not from a network its first batch scrambles
    with torch.no_grad():
        trained_way = classifier.net.features.train()(views)
        policy_way = classifier.net.features.eval()(views)
    assert torch.allclose(trained_way, policy_way, atol=1e-3 * float(policy_way.abs().max()))


def test_a_network_of_another_width_or_a_broken_file_is_a_clear_error(tiny_policy, tmp_path):
    from theta_sim.perception.onnx_weights import load_onnx_weights

    views = torch.rand(4, 9, 48, 48)
    with pytest.raises(ThetaSimError, match="another architecture"):
        load_onnx_weights(_classifier(0.5), tiny_policy / "classifier.onnx", views)
    broken = tmp_path / "classifier.onnx"
    broken.write_bytes((tiny_policy / "classifier.onnx").read_bytes()[:5000])
    with pytest.raises(ThetaSimError, match="cannot read"):
        load_onnx_weights(_classifier(), broken, views)


def test_training_from_a_policy_starts_from_its_weights(tiny_data, tiny_policy, tmp_path, capsys):
    import onnx
    from onnx import numpy_helper

    from theta_sim.cli import main

    out = tmp_path / "go-on"
    # the policy's classifier saw whole 48x48 views; convolutions take crops of any size
    common = ["train", "--data", str(tiny_data), "--out", str(out), "--model", "classifier", "--crop", "32",
              "--crop-masks", str(tiny_policy), "--epochs", "1", "--batch", "8", "--init-from", str(tiny_policy),
              "--quiet"]
    assert main(common + ["--width", "0.25"]) != 0  # narrower than the policy's: only widening carries over
    assert "--width 0.35" in capsys.readouterr().err  # it says what to give
    assert main(common + ["--width", "0.35", "--lr", "1e-12"]) == 0  # a step too small to move a weight
    state = torch.load(out / "checkpoint-classifier.pt", map_location="cpu", weights_only=False)
    assert state["config"]["init_from"] == str(tiny_policy.resolve())
    graph = onnx.load(str(tiny_policy / "classifier.onnx")).graph
    first_conv = next(node for node in graph.node if node.op_type == "Conv")
    shipped = {t.name: numpy_helper.to_array(t) for t in graph.initializer}[first_conv.input[1]]
    assert np.allclose(state["model"]["net.features.0.0.weight"].numpy(), shipped, atol=1e-6)
    assert json.loads((out / "metrics-classifier.json").read_text())[0]["epoch"] == 1
    assert json.loads((out / "policy.json").read_text())["classifier"]["started_from"] == tiny_policy.name


def test_a_segmenter_trained_on_from_a_policy_says_so_where_it_ships(tiny_data, tiny_policy, tmp_path):
    from theta_sim.cli import main
    from theta_sim.perception.export import segmenter_source

    out = tmp_path / "segmenter-go-on"
    assert main(["train", "--data", str(tiny_data), "--out", str(out), "--model", "segmenter", "--size", "48x48",
                 "--epochs", "1", "--batch", "8", "--init-from", str(tiny_policy), "--quiet"]) == 0
    # a policy that ships this segmenter (write_policy, scripts/swap_segmenter.py) records where it started
    assert segmenter_source(out / "checkpoint-segmenter.pt").meta["started_from"] == tiny_policy.name
    from_scratch = tmp_path / "segmenter-new"
    assert main(["train", "--data", str(tiny_data), "--out", str(from_scratch), "--model", "segmenter", "--size",
                 "48x48", "--epochs", "1", "--batch", "8", "--quiet"]) == 0
    assert "started_from" not in segmenter_source(from_scratch / "checkpoint-segmenter.pt").meta


def test_training_a_wider_classifier_from_a_policy_keeps_its_filters(tiny_data, tiny_policy, tmp_path, capsys):
    import onnx
    from onnx import numpy_helper

    from theta_sim.cli import main

    out = tmp_path / "wider"
    assert main(["train", "--data", str(tiny_data), "--out", str(out), "--model", "classifier", "--crop", "32",
                 "--crop-masks", str(tiny_policy), "--epochs", "1", "--batch", "8", "--init-from",
                 str(tiny_policy), "--width", "1.0", "--lr", "1e-12", "--quiet"]) == 0
    log = capsys.readouterr().out  # the run says what it started from, and each epoch's figures
    assert f"starting from the classifier of the policy {tiny_policy.name}, MobileNetV2 x0.35 widened to x1.0" in log
    assert "classifier epoch 1/1: train_loss " in log
    state = torch.load(out / "checkpoint-classifier.pt", map_location="cpu", weights_only=False)
    graph = onnx.load(str(tiny_policy / "classifier.onnx")).graph
    first_conv = next(node for node in graph.node if node.op_type == "Conv")
    shipped = {t.name: numpy_helper.to_array(t) for t in graph.initializer}[first_conv.input[1]]
    wider = state["model"]["net.features.0.0.weight"].numpy()
    assert wider.shape[0] > shipped.shape[0]  # more filters: the policy's first, then the new ones
    assert np.allclose(wider[:shipped.shape[0]], shipped, atol=1e-6)
