"""Shared fixtures, and a recording fake backend (kept here: production code never imports test doubles)."""

from __future__ import annotations

# torchvision's ops import torch._dynamo, which imports triton; triton's LLVM loaded into a process where Mesa's
# llvmpipe (off-screen rendering) already runs crashes it (seen: a segfault importing triton after a render). The
# other order is safe, so the test process loads them first. (A user's process renders or trains, rarely both.)
import torchvision.ops  # noqa: E402,F401

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest

from theta_sim.actuation.hand import Hand
from theta_sim.actuation.registry import register_backend
from theta_sim.actuation.sim import SimHand


@register_backend("recording")
class RecordingHand(Hand):
    """Keeps every horn vector it is sent; read() answers with the joint angles those horns stand for. Its clock is
    simulated: only settle() moves it."""

    default_device_id = "sim"
    clock = "simulated"

    @dataclass(frozen=True)
    class Config:
        slew_deg_per_s: float | None = None

    def __init__(self, config=None, calibration=None) -> None:
        config = config or self.Config()
        super().__init__(calibration, slew_deg_per_s=config.slew_deg_per_s)
        self.written: list[np.ndarray] = []
        self._now = 0.0

    @property
    def time(self) -> float:
        return self._now

    def settle(self, seconds: float) -> None:
        self._now += seconds

    def _connect(self) -> None:
        pass

    def _disconnect(self) -> None:
        pass

    def _write_servos(self, horn_deg: np.ndarray) -> None:
        self.written.append(horn_deg.copy())

    def read(self) -> np.ndarray:
        return self.servo_map.joint_angles(self.written[-1])


@pytest.fixture
def sim_hand():
    with SimHand() as hand:
        yield hand


@pytest.fixture
def recording_hand():
    with RecordingHand() as hand:
        yield hand


# perception tests (test_perception, test_heatmaps): a tiny operator-hand render and a policy trained on it, made
# once per session
@pytest.fixture(scope="session")
def tiny_data(tmp_path_factory):
    from theta_sim.dataset.render_job import RenderSpec, render_dataset, software_versions
    from theta_sim.gestures import GESTURE_CSV
    from theta_sim.render.randomization import RandomizationConfig

    out = tmp_path_factory.mktemp("perception") / "data"
    table = "\n".join(GESTURE_CSV.read_text().splitlines()[:4]) + "\n"
    spec = RenderSpec(gesture_table=table, per_gesture=8, random_count=16, seed=3, width=48, height=48,
                      settle_s=0.0, randomization=RandomizationConfig.for_hand("operator").to_dict(),
                      software=software_versions())
    render_dataset(out, spec, progress=False)
    return out


@pytest.fixture(scope="session")
def tiny_policy(tiny_data, tmp_path_factory):
    from theta_sim.cli import main

    out = tmp_path_factory.mktemp("policy") / "tiny"
    assert main(["train", "--data", str(tiny_data), "--out", str(out), "--size", "48x48", "--epochs", "2",
                 "--batch", "8", "--width", "0.35", "--quiet"]) == 0
    return out


@pytest.fixture(scope="session")
def train_classifier(tiny_data):
    """train_classifier(start, out, width="0.35"): a classifier on 32x32 hand crops of tiny_data under ``start``'s
    masks, trained for an epoch from ``start``'s weights (train --init-from) when its width is tiny_policy's."""
    def train(start: Path, out: Path, width: str = "0.35") -> Path:
        from theta_sim.cli import main

        assert main(["train", "--data", str(tiny_data), "--out", str(out), "--model", "classifier", "--crop", "32",
                     "--width", width, "--epochs", "1", "--batch", "8", "--lr", "1e-2", "--crop-masks", str(start),
                     *(["--init-from", str(start)] if width == "0.35" else []), "--quiet"]) == 0
        return out
    return train


@pytest.fixture(scope="session")
def lineage(tiny_policy, train_classifier, tmp_path_factory):
    """Two versions of one lineage sharing tiny_policy's segmenter: tiny_policy trained on, and that trained on
    again (test_average_weights, test_ensemble)."""
    folder = tmp_path_factory.mktemp("lineage")
    parent = train_classifier(tiny_policy, folder / "parent")
    return parent, train_classifier(parent, folder / "child")


@pytest.fixture(scope="session")
def load_script():
    """load_script(name): the module scripts/<name>.py (scripts/ is not a package: loaded from its file)."""
    import importlib.util

    scripts = Path(__file__).resolve().parents[1] / "scripts"

    def load(name: str):
        spec = importlib.util.spec_from_file_location(name, scripts / f"{name}.py")
        module = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(module)
        return module
    return load
