"""The benchmark script runs and writes its section without touching the others (timings are not asserted)."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

BENCHMARKS = Path(__file__).resolve().parents[1] / "benchmarks"


def test_physics_benchmark_writes_its_section(tmp_path):
    out = tmp_path / "benchmarks.md"
    out.write_text("# Benchmarks\n\n<!-- other:start -->\nkept\n<!-- other:end -->\n")
    subprocess.run([sys.executable, str(BENCHMARKS / "physics_speed.py"), "--repeats", "1", "--seconds", "0.05",
                    "--out", str(out)], check=True, capture_output=True, text=True, timeout=120)
    text = out.read_text()
    assert "kept" in text and "<!-- physics:start -->" in text and "steps/s" in text
    assert "bare `mj_step` (baseline)" in text and "SimHand" in text


def test_loop_benchmark_writes_its_section(tmp_path):
    out = tmp_path / "benchmarks.md"
    out.write_text("# Benchmarks\n\n<!-- other:start -->\nkept\n<!-- other:end -->\n")
    subprocess.run([sys.executable, str(BENCHMARKS / "loop_speed.py"), "--frames", "5", "--out", str(out)],
                   check=True, capture_output=True, text=True, timeout=300)
    text = out.read_text()
    assert "kept" in text and "<!-- loop:start -->" in text and "Glass to command" in text
    assert "| perception |" in text and "Baseline" in text


def test_training_benchmark_times_both_layouts_and_writes_its_section(tmp_path):
    out = tmp_path / "benchmarks.md"
    out.write_text("# Benchmarks\n\n<!-- other:start -->\nkept\n<!-- other:end -->\n")
    subprocess.run([sys.executable, str(BENCHMARKS / "train_speed.py"), "--rounds", "1", "--out", str(out)],
                   check=True, capture_output=True, text=True, timeout=300)
    text = out.read_text()
    assert "kept" in text and "<!-- training:start -->" in text
    assert "| classifier | 32 samples, 96x96 crops |" in text and "| segmenter | 16 samples, 48 views" in text
