"""`theta-sim ensemble --average-weights`: a policy whose classifier is the mean of a lineage's classifiers'
weights."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from theta_sim.cli import main


def _weights(path: Path) -> list[np.ndarray]:
    import onnx
    from onnx import numpy_helper

    return [numpy_helper.to_array(item) for item in onnx.load(str(path)).graph.initializer]


def _logits(policy_dir: Path, stacks: np.ndarray) -> np.ndarray:
    import onnxruntime as ort

    session = ort.InferenceSession(str(policy_dir / "classifier.onnx"), providers=["CPUExecutionProvider"])
    return session.run(None, {session.get_inputs()[0].name: stacks})[0]


def _average(*argv) -> int:
    return main(["ensemble", "--average-weights", *map(str, argv)])


def test_the_average_holds_the_mean_of_each_weight_and_runs_as_a_policy(lineage, tmp_path):
    from theta_sim.perception.policy import Policy

    parent_policy, child_policy = lineage
    out = tmp_path / "soup"
    assert _average(parent_policy, child_policy, "--out", out) == 0
    parent, child, mean = (_weights(p / "classifier.onnx") for p in (parent_policy, child_policy, out))
    moved = [np.abs(a - b).max() for a, b in zip(parent, child) if a.dtype == np.float32]
    assert max(moved) > 1e-3  # the child's training moved its weights, so the mean is a third network
    for a, b, m in zip(parent, child, mean):
        assert np.allclose(m, (a.astype(np.float64) + b) / 2, atol=1e-6) if a.dtype == np.float32 else \
            np.array_equal(m, a)
    meta = json.loads((out / "policy.json").read_text())
    assert meta["name"] == "soup" and meta["classifier"]["averaged_from"] == [parent_policy.name, child_policy.name]
    assert "started_from" not in meta["classifier"] and meta["classifier"]["onnx_vs_torch_max_abs"] < 1e-3
    assert [m.get("started_from") for m in meta["classifier"]["members"]] == ["tiny", "parent"]
    assert meta["segmenter"] == {**json.loads((parent_policy / "policy.json").read_text())["segmenter"],
                                 "copied_from": "parent"}
    assert (out / "metrics-classifier.json").read_bytes() == (parent_policy / "metrics-classifier.json").read_bytes()
    from theta_sim.twin.cameras import CAMERA_NAMES

    rng = np.random.default_rng(0)
    views = {name: rng.integers(0, 255, (48, 48, 3), dtype=np.uint8) for name in CAMERA_NAMES}
    assert Policy(out).predict(views).angles.shape == (15,)


def test_the_average_of_two_lies_between_them(lineage, tmp_path):
    out = tmp_path / "soup"
    assert _average(*lineage, "--out", out) == 0
    # a network near both: its logits nearer each member's than the members are to each other
    stacks = np.random.default_rng(1).random((4, 9, 32, 32), dtype=np.float32)
    parent, child, mean = (_logits(p, stacks) for p in (*lineage, out))
    apart = np.abs(parent - child).mean()
    assert np.abs(mean - parent).mean() < apart and np.abs(mean - child).mean() < apart


def test_other_networks_an_occupied_folder_and_broken_files_are_refused(tiny_policy, lineage, train_classifier,
                                                                        tmp_path, capsys):
    import shutil

    parent = lineage[0]
    wider = train_classifier(tiny_policy, tmp_path / "wider", width="0.5")
    assert _average(parent, wider, "--out", tmp_path / "a") != 0
    assert "width_mult" in capsys.readouterr().err
    assert not (tmp_path / "a").exists()  # nothing written for a refused average
    assert _average(tiny_policy, parent, "--out", tmp_path / "a") != 0  # whole views against crops
    assert "crop" in capsys.readouterr().err
    assert _average(parent, "--out", tmp_path / "b") != 0
    assert "two or more" in capsys.readouterr().err
    assert _average(parent, parent, "--out", tmp_path / "b") != 0
    assert "named twice" in capsys.readouterr().err
    assert _average(parent, lineage[1], "--out", parent) != 0
    assert "one of the members" in capsys.readouterr().err
    assert _average(parent, lineage[1], "--out", tmp_path / "b", "--member", "0") != 0
    assert "give one of them" in capsys.readouterr().err

    (tmp_path / "busy").mkdir()
    (tmp_path / "busy" / "notes.txt").write_text("a user's file")
    assert _average(parent, lineage[1], "--out", tmp_path / "busy") != 0
    assert "not an empty folder" in capsys.readouterr().err
    assert [p.name for p in (tmp_path / "busy").iterdir()] == ["notes.txt"]

    other = tmp_path / "other-segmenter"
    shutil.copytree(lineage[1], other)
    (other / "segmenter.onnx").write_bytes((other / "segmenter.onnx").read_bytes() + b"\0")
    assert _average(parent, other, "--out", tmp_path / "b") != 0  # it learned another segmenter's masks
    assert "segmenter" in capsys.readouterr().err

    broken = tmp_path / "broken"
    shutil.copytree(lineage[1], broken)
    data = (broken / "classifier.onnx").read_bytes()
    (broken / "classifier.onnx").write_bytes(data[: len(data) // 2])
    assert _average(parent, broken, "--out", tmp_path / "c") != 0
    assert "cannot read" in capsys.readouterr().err
    assert not (tmp_path / "c").exists()
