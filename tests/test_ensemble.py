"""theta_sim.perception.ensemble and `theta-sim ensemble`: a policy whose classifier is the mean of several
classifiers' bin logits, and a member taken back out of it."""

from __future__ import annotations

import json
import shutil

import numpy as np
import pytest

from theta_sim.cli import main
from theta_sim.errors import ThetaSimError
from theta_sim.twin.cameras import CAMERA_NAMES


def _logits(policy_dir, stacks: np.ndarray) -> np.ndarray:
    import onnxruntime as ort

    session = ort.InferenceSession(str(policy_dir / "classifier.onnx"), providers=["CPUExecutionProvider"])
    return session.run(None, {"views": stacks})[0]


@pytest.fixture(scope="module")
def pair(lineage, tmp_path_factory):
    """The lineage's two classifiers as an ensemble policy, written by the command line."""
    out = tmp_path_factory.mktemp("ensemble") / "pair"
    assert main(["ensemble", str(lineage[0]), str(lineage[1]), "--out", str(out)]) == 0
    return out


def test_the_ensemble_runs_as_a_policy_on_the_mean_of_its_members_logits(pair, lineage):
    from theta_sim.perception.ensemble import members_of
    from theta_sim.perception.policy import Policy

    stacks = np.random.default_rng(2).random((3, 9, 32, 32), dtype=np.float32)
    parent, child = (_logits(folder, stacks) for folder in lineage)
    assert np.abs(parent - child).max() > 1e-2  # two different networks, so the mean is a third
    assert np.allclose(_logits(pair, stacks), (parent + child) / 2, atol=1e-5)
    assert members_of(pair / "classifier.onnx") == 2
    rng = np.random.default_rng(0)
    views = {name: rng.integers(0, 255, (48, 48, 3), dtype=np.uint8) for name in CAMERA_NAMES}
    # one segmenter for all: each member sees the same masks, so the policy's logits are its members' mean
    predictions = [Policy(folder).predict(views) for folder in (*lineage, pair)]
    assert np.allclose(predictions[2].logits, (predictions[0].logits + predictions[1].logits) / 2, atol=1e-5)
    meta = json.loads((pair / "policy.json").read_text())
    assert [m["name"] for m in meta["classifier"]["ensemble"]["members"]] == ["parent", "child"]
    assert meta["name"] == "pair" and "card" not in meta and meta["crop"] == json.loads(
        (lineage[0] / "policy.json").read_text())["crop"]


def test_a_member_comes_back_out_as_it_went_in_and_training_goes_on_from_it_not_the_ensemble(
        pair, lineage, tiny_data, tmp_path, capsys):
    stacks = np.random.default_rng(3).random((2, 9, 32, 32), dtype=np.float32)
    assert main(["ensemble", str(pair), "--member", "1", "--out", str(tmp_path / "child")]) == 0
    assert np.allclose(_logits(tmp_path / "child", stacks), _logits(lineage[1], stacks), atol=1e-6)
    meta = json.loads((tmp_path / "child" / "policy.json").read_text())
    assert meta["classifier"]["member_of"] == "pair" and meta["classifier"]["started_from"] == "parent"
    capsys.readouterr()
    assert main(["train", "--data", str(tiny_data), "--out", str(tmp_path / "next"), "--model", "classifier",
                 "--crop", "32", "--width", "0.35", "--epochs", "1", "--crop-masks", str(pair), "--init-from",
                 str(pair), "--quiet"]) != 0
    assert "--member K" in capsys.readouterr().err
    assert main(["ensemble", str(pair), "--member", "2", "--out", str(tmp_path / "none")]) != 0
    assert "no member 2" in capsys.readouterr().err


def test_members_that_cannot_share_one_policy_and_occupied_folders_are_refused(pair, lineage, tiny_policy,
                                                                               tmp_path, capsys):
    from theta_sim.perception.ensemble import ensemble_policy

    parent, child = lineage
    with pytest.raises(ThetaSimError, match="two or more"):
        ensemble_policy([parent], tmp_path / "one")
    with pytest.raises(ThetaSimError, match="named twice"):
        ensemble_policy([parent, parent], tmp_path / "twice")
    with pytest.raises(ThetaSimError, match="ensemble already"):
        ensemble_policy([pair, parent], tmp_path / "nested")
    with pytest.raises(ThetaSimError, match="one of the members"):
        ensemble_policy([parent, child], parent)
    with pytest.raises(ThetaSimError, match="crop"):  # tiny_policy runs on whole views, the lineage on crops
        ensemble_policy([parent, tiny_policy], tmp_path / "whole")
    other = tmp_path / "other-segmenter"
    shutil.copytree(child, other)
    segmenter = other / "segmenter.onnx"
    segmenter.write_bytes(segmenter.read_bytes() + b"\0")  # a different file, even if it still loads
    with pytest.raises(ThetaSimError, match="segmenter"):
        ensemble_policy([parent, other], tmp_path / "mixed")
    occupied = tmp_path / "occupied"
    occupied.mkdir()
    (occupied / "notes.txt").write_text("keep me")
    assert main(["ensemble", str(parent), str(child), "--out", str(occupied)]) != 0
    assert "not an empty folder" in capsys.readouterr().err
    assert [p.name for p in occupied.iterdir()] == ["notes.txt"]  # nothing lost, nothing written
    for refused in ("one", "twice", "nested", "whole", "mixed"):
        assert not (tmp_path / refused).exists()
