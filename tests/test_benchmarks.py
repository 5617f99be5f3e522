"""The benchmark script runs and writes its section without touching the others (timings are not asserted)."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

BENCHMARKS = Path(__file__).resolve().parents[1] / "benchmarks"


def run_benchmark(script: str, args: list[str], tmp_path: Path, timeout: int) -> str:
    """Run ``script`` into a benchmarks.md that already holds another section; the file's text afterwards, the
    other section checked to be kept."""
    out = tmp_path / "benchmarks.md"
    out.write_text("# Benchmarks\n\n<!-- other:start -->\nkept\n<!-- other:end -->\n")
    subprocess.run([sys.executable, str(BENCHMARKS / script), *args, "--out", str(out)], check=True,
                   capture_output=True, text=True, timeout=timeout)
    text = out.read_text()
    assert "<!-- other:start -->\nkept\n<!-- other:end -->" in text
    return text


def test_physics_benchmark_writes_its_section(tmp_path):
    text = run_benchmark("physics_speed.py", ["--repeats", "1", "--seconds", "0.05"], tmp_path, 120)
    assert "<!-- physics:start -->" in text and "steps/s" in text
    assert "bare `mj_step` (baseline)" in text and "SimHand" in text


def test_loop_benchmark_writes_its_section(tmp_path):
    text = run_benchmark("loop_speed.py", ["--frames", "5"], tmp_path, 300)
    assert "<!-- loop:start -->" in text and "Glass to command" in text
    assert "| perception |" in text and "Baseline" in text and "right after the source's render" in text


def test_training_benchmark_times_both_layouts_and_writes_its_section(tmp_path):
    text = run_benchmark("train_speed.py", ["--rounds", "1"], tmp_path, 300)
    assert "<!-- training:start -->" in text
    assert "| classifier | 32 samples, 128x128 crops |" in text and "| segmenter | 16 samples, 48 views" in text
