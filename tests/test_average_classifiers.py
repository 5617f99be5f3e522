"""scripts/average_classifiers.py: a policy whose classifier is the mean of a lineage's classifiers."""

from __future__ import annotations

import importlib.util
import json
from pathlib import Path

import numpy as np
import pytest

SCRIPT = Path(__file__).resolve().parents[1] / "scripts" / "average_classifiers.py"


@pytest.fixture(scope="module")
def script():
    spec = importlib.util.spec_from_file_location("average_classifiers", SCRIPT)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def _weights(path: Path) -> list[np.ndarray]:
    import onnx
    from onnx import numpy_helper

    return [numpy_helper.to_array(item) for item in onnx.load(str(path)).graph.initializer]


def _logits(policy_dir: Path, stacks: np.ndarray) -> np.ndarray:
    import onnxruntime as ort

    session = ort.InferenceSession(str(policy_dir / "classifier.onnx"), providers=["CPUExecutionProvider"])
    return session.run(None, {session.get_inputs()[0].name: stacks})[0]


def test_the_average_holds_the_mean_of_each_weight_and_runs_as_a_policy(script, lineage, tmp_path):
    from theta_sim.perception.policy import Policy

    parent_policy, child_policy = lineage
    out = tmp_path / "soup"
    assert script.main([str(out), str(parent_policy), str(child_policy), "--name", "soup"]) == 0
    parent, child, mean = (_weights(p / "classifier.onnx") for p in (parent_policy, child_policy, out))
    moved = [np.abs(a - b).max() for a, b in zip(parent, child) if a.dtype == np.float32]
    assert max(moved) > 1e-3  # the child's training moved its weights, so the mean is a third network
    for a, b, m in zip(parent, child, mean):
        assert np.allclose(m, (a.astype(np.float64) + b) / 2, atol=1e-6) if a.dtype == np.float32 else \
            np.array_equal(m, a)
    meta = json.loads((out / "policy.json").read_text())
    assert meta["name"] == "soup" and meta["classifier"]["averaged_from"] == [parent_policy.name, child_policy.name]
    assert "started_from" not in meta["classifier"] and meta["classifier"]["onnx_vs_torch_max_abs"] < 1e-3
    assert meta["segmenter"] == json.loads((child_policy / "policy.json").read_text())["segmenter"]
    from theta_sim.twin.cameras import CAMERA_NAMES

    rng = np.random.default_rng(0)
    views = {name: rng.integers(0, 255, (48, 48, 3), dtype=np.uint8) for name in CAMERA_NAMES}
    assert Policy(out).predict(views).angles.shape == (15,)


def test_a_policy_averaged_with_itself_is_unchanged(script, lineage, tmp_path):
    out, policy = tmp_path / "same", lineage[0]
    assert script.main([str(out), str(policy), str(policy)]) == 0
    stacks = np.random.default_rng(1).random((2, 9, 32, 32), dtype=np.float32)
    assert np.allclose(_logits(out, stacks), _logits(policy, stacks), atol=1e-5)


def test_other_networks_an_occupied_folder_and_broken_files_are_refused(script, tiny_policy, lineage,
                                                                        train_classifier, tmp_path, capsys):
    import shutil

    parent = lineage[0]
    wider = train_classifier(tiny_policy, tmp_path / "wider", width="0.5")
    assert script.main([str(tmp_path / "a"), str(parent), str(wider)]) != 0
    assert "width_mult" in capsys.readouterr().err
    assert not (tmp_path / "a").exists()  # nothing written for a refused average
    assert script.main([str(tmp_path / "a"), str(tiny_policy), str(parent)]) != 0  # whole views against crops
    assert "crop" in capsys.readouterr().err

    assert script.main([str(tmp_path / "b"), str(parent)]) != 0
    assert "two or more" in capsys.readouterr().err

    assert script.main([str(parent), str(parent), str(parent)]) != 0
    assert "already holds a policy" in capsys.readouterr().err
    (tmp_path / "busy").mkdir()
    (tmp_path / "busy" / "notes.txt").write_text("a user's file")
    assert script.main([str(tmp_path / "busy"), str(parent), str(parent)]) != 0
    assert "not an empty folder" in capsys.readouterr().err
    assert (tmp_path / "busy" / "notes.txt").read_text() == "a user's file"

    broken = tmp_path / "broken"
    shutil.copytree(parent, broken)
    data = (broken / "classifier.onnx").read_bytes()
    (broken / "classifier.onnx").write_bytes(data[: len(data) // 2])
    assert script.main([str(tmp_path / "c"), str(parent), str(broken)]) != 0
    assert "cannot read" in capsys.readouterr().err
