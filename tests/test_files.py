"""theta_sim.files: a folder built beside its place and moved in whole, or not at all."""

from __future__ import annotations

import pytest

from theta_sim.files import staged_folder


def test_a_finished_folder_moves_in_with_its_last_file_and_without_scratch(tmp_path):
    out = tmp_path / "policy"
    with staged_folder(out, last="policy.json") as staging:
        (staging / "policy.json").write_text("{}")
        (staging / "classifier.onnx").write_bytes(b"model")
        (staging / ".classifier.prepared.onnx").write_bytes(b"scratch")
        assert not out.exists()  # nothing is visible before the block ends
    assert sorted(p.name for p in out.iterdir()) == ["classifier.onnx", "policy.json"]
    assert not (tmp_path / ".policy.partial").exists()


def test_a_failed_build_leaves_the_folder_as_it_was(tmp_path):
    out = tmp_path / "policy"
    out.mkdir()
    (out / "policy.json").write_text("old")
    with pytest.raises(RuntimeError):
        with staged_folder(out, last="policy.json") as staging:
            (staging / "policy.json").write_text("new")
            raise RuntimeError("the export failed")
    assert (out / "policy.json").read_text() == "old"
    assert not (tmp_path / ".policy.partial").exists()
