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
    assert sorted(path.name for path in tmp_path.iterdir()) == ["tiny-int8"]  # no staging folder left behind
    for role in ("segmenter", "classifier"):
        operators = {node.op_type for node in onnx.load(str(out / f"{role}.int8.onnx")).graph.node}
        assert {"QuantizeLinear", "DequantizeLinear"} <= operators, role

    meta = json.loads((out / "policy.json").read_text())
    assert meta["name"] == f"{json.loads(before['policy.json'])['name']}-int8" and "card" not in meta
    report = meta["quantization"]
    assert report["samples"] == 8 and report["calibration"] == "percentile"
    assert 0.5 < report["mask_iou_vs_fp32"] <= 1 and 0.5 < report["classifier_bins_agree_vs_fp32"] <= 1
    assert 0 < report["classifier_logits_max_abs_vs_fp32"]  # int8 really changed the numbers...
    assert all("onnx_vs_torch_max_abs" not in meta[role] for role in ("segmenter", "classifier"))

    fp32, int8 = Policy(tiny_policy), Policy(out)
    records = load_labels(tiny_data).records[:6]
    differences = []
    for views in (read_views(tiny_data, record) for record in records):
        reference, quantized = fp32.predict(views), int8.predict(views)
        differences.append(np.abs(reference.angles - quantized.angles).mean())
        # ...but little: the logits stay within a tenth of their spread
        spread = np.ptp(reference.logits)
        assert np.abs(reference.logits - quantized.logits).max() < 0.1 * spread + 0.05, (reference.logits, spread)
    assert np.median(differences) < 5.0, differences


def test_the_shipped_policys_int8_masks_match_its_float_masks_on_a_fresh_render(tmp_path):
    # the tiny policy's segmenter finds no hand yet, so its masks agree trivially; the shipped one's do not
    from theta_sim.dataset.render_job import RenderSpec, render_dataset, software_versions
    from theta_sim.perception.quantize import quantize_policy
    from theta_sim.render.randomization import RandomizationConfig

    data = tmp_path / "fresh"
    spec = RenderSpec(gesture_table="", per_gesture=0, random_count=4, seed=515151, width=320, height=240,
                      settle_s=0.0, randomization=RandomizationConfig.for_hand("operator").to_dict(),
                      software=software_versions())
    render_dataset(data, spec, progress=False)
    out = quantize_policy(None, [data], tmp_path / "shipped-int8", samples=4, progress=False)
    report = json.loads((out / "policy.json").read_text())["quantization"]
    views = read_views(data, load_labels(data).records[0])
    float_masks = Policy().predict(views).masks
    assert all(mask.mean() > 0.01 for mask in float_masks.values())  # a hand in every view
    assert report["mask_iou_vs_fp32"] > 0.9, report
    int8_masks = Policy(out).predict(views).masks
    for name, mask in float_masks.items():
        assert (mask & int8_masks[name]).sum() / (mask | int8_masks[name]).sum() > 0.85, name


def test_a_second_run_replaces_its_own_int8_copy_and_an_int8_copy_is_not_quantized_again(tiny_data, tiny_policy,
                                                                                         tmp_path, capsys):
    out = tmp_path / "again"
    for samples in ("2", "3"):
        assert main(["quantize", "--policy", str(tiny_policy), "--data", str(tiny_data), "--out", str(out),
                     "--samples", samples, "--quiet"]) == 0
    assert json.loads((out / "policy.json").read_text())["quantization"]["samples"] == 3
    assert main(["quantize", "--policy", str(out), "--data", str(tiny_data), "--out", str(tmp_path / "twice"),
                 "--samples", "2", "--quiet"]) == 2
    assert "is already an int8 copy" in capsys.readouterr().err and not (tmp_path / "twice").exists()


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
    assert "holds another policy ('someone-elses'), not an int8 copy" in capsys.readouterr().err
    assert json.loads((other / "policy.json").read_text()) == {"name": "someone-elses"}
