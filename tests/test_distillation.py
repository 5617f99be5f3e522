"""train --teacher: a classifier learning another policy's soft bins (knowledge distillation)."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch

from theta_sim.cli import main
from theta_sim.perception.losses import distillation_loss


def test_the_distillation_loss_is_zero_only_where_the_student_matches_the_teacher():
    teacher = torch.randn(4, 15, 10)
    assert distillation_loss(teacher, teacher, 2.0).item() == pytest.approx(0.0, abs=1e-6)
    student = teacher + torch.randn(4, 15, 10)
    assert distillation_loss(student, teacher, 2.0).item() > 0.01
    student.requires_grad_(True)
    distillation_loss(student, teacher, 2.0).backward()
    stepped = student.detach() - 0.5 * student.grad  # a step down its gradient moves the student toward the teacher
    assert distillation_loss(stepped, teacher, 2.0) < distillation_loss(student.detach(), teacher, 2.0)


def _kl_to(teacher_dir, student_dir, stacks: np.ndarray) -> float:
    import onnxruntime as ort

    logits = [torch.from_numpy(ort.InferenceSession(str(folder / "classifier.onnx")).run(None, {"views": stacks})[0])
              for folder in (teacher_dir, student_dir)]
    return float(distillation_loss(logits[1], logits[0], 2.0))


def test_a_student_taught_by_a_policy_moves_toward_it_and_says_so(tiny_data, lineage, tmp_path, capsys):
    parent, child = lineage
    common = ["train", "--data", str(tiny_data), "--model", "classifier", "--crop", "32", "--width", "0.35",
              "--epochs", "2", "--batch", "8", "--lr", "1e-2", "--crop-masks", str(parent), "--init-from",
              str(parent), "--quiet"]
    assert main([*common, "--out", str(tmp_path / "taught"), "--teacher", str(child), "--distill", "1"]) == 0
    meta = json.loads((tmp_path / "taught" / "policy.json").read_text())["classifier"]
    assert meta["taught_by"] == "child" and meta["distill"] == 1.0 and meta["started_from"] == "parent"
    stacks = np.random.default_rng(4).random((8, 9, 32, 32), dtype=np.float32)
    assert _kl_to(child, tmp_path / "taught", stacks) < _kl_to(child, parent, stacks)
    capsys.readouterr()
    assert main([*common, "--out", str(tmp_path / "whole"), "--teacher", str(child), "--crop", "24"]) != 0
    assert "crops it never saw" in capsys.readouterr().err
    assert main([*common, "--out", str(tmp_path / "none"), "--teacher", str(child), "--distill", "0"]) != 0
    assert "(0, 1]" in capsys.readouterr().err
