"""theta-sim quantize: an int8 copy of a policy that loads, runs, stays near fp32 and leaves the original alone."""

import json

import numpy as np
import onnx

from theta_sim.cli import main
from theta_sim.dataset.labels import load_labels
from theta_sim.perception.evaluate import read_views
from theta_sim.perception.policy import Policy


def _files(folder):
    return {path.name: path.read_bytes() for path in folder.iterdir() if path.is_file()}


def test_an_int8_copy_loads_predicts_near_fp32_and_leaves_the_original_alone(tiny_data, tiny_policy, tmp_path,
                                                                               capsys):
    before = _files(tiny_policy)
    out = tmp_path / "tiny-int8"
    assert main(["quantize", "--policy", str(tiny_policy), "--data", str(tiny_data), "--out", str(out),
                 "--samples", "8", "--quiet"]) == 0
    assert "masks agree with fp32 at IoU" in capsys.readouterr().out
    assert _files(tiny_policy) == before
    assert sorted(path.name for path in out.iterdir()) == ["classifier.int8.onnx", "policy.json",
                                                           "segmenter.int8.onnx"]
    for role in ("segmenter", "classifier"):
        operators = {node.op_type for node in onnx.load(str(out / f"{role}.int8.onnx")).graph.node}
        assert {"QuantizeLinear", "DequantizeLinear"} <= operators, role

    meta = json.loads((out / "policy.json").read_text())
    assert meta["name"] == f"{json.loads(before['policy.json'])['name']}-int8" and "card" not in meta
    report = meta["quantization"]
    assert report["samples"] == 8 and report["calibration"] == "percentile"
    assert 0.5 < report["mask_iou_vs_fp32"] <= 1 and 0.5 < report["classifier_bins_agree_vs_fp32"] <= 1

    fp32, int8 = Policy(tiny_policy), Policy(out)
    records = load_labels(tiny_data).records[:6]
    differences = [np.abs(fp32.predict(views).angles - int8.predict(views).angles).mean()
                   for views in (read_views(tiny_data, record) for record in records)]
    # int8 rounds activations to 1/255 of their range: the expected angles move by a few degrees at most
    assert np.median(differences) < 5.0, differences


def test_the_int8_copy_never_overwrites_the_policy_itself(tiny_data, tiny_policy, capsys):
    before = _files(tiny_policy)
    assert main(["quantize", "--policy", str(tiny_policy), "--data", str(tiny_data), "--out", str(tiny_policy),
                 "--samples", "2", "--quiet"]) == 2
    assert "is the policy itself" in capsys.readouterr().err
    assert _files(tiny_policy) == before


def test_an_out_folder_holding_another_policy_is_refused(tiny_data, tiny_policy, tmp_path, capsys):
    other = tmp_path / "other"
    other.mkdir()
    (other / "policy.json").write_text(json.dumps({"name": "someone-elses"}))
    assert main(["quantize", "--policy", str(tiny_policy), "--data", str(tiny_data), "--out", str(other),
                 "--samples", "2", "--quiet"]) == 2
    assert "holds another policy ('someone-elses')" in capsys.readouterr().err
    assert json.loads((other / "policy.json").read_text()) == {"name": "someone-elses"}
