"""theta-sim render end to end: layout, determinism, resume after SIGKILL, labels, masks, merge."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import cv2
import numpy as np
import pytest

import theta_sim  # noqa: F401  (MUJOCO_GL default before mujoco)
import mujoco
from theta_sim.actuation.sim import SimHand
from theta_sim.dataset.check import check_dataset
from theta_sim.dataset.layout import LABEL_COLUMNS, MASK_COLUMNS, VIEW_COLUMNS, read_label_dicts
from theta_sim.dataset.merge import merge_datasets
from theta_sim.dataset.render_job import RenderSpec, render_dataset, software_versions
from theta_sim.errors import ThetaSimError
from theta_sim.gestures import GESTURE_CSV
from theta_sim.joints import JOINT_NAMES
from theta_sim.render.capture import MaskedThreeViewCapture
from theta_sim.render.randomization import RandomizationConfig

SIZE = (64, 48)
SETTLE_S = 0.3  # shorter than the default 1 s: these tests check the pipeline, not the physics
TWO_GESTURES = "\n".join(GESTURE_CSV.read_text().splitlines()[:3]) + "\n"  # header + Closed Fist + Open Palm


def _spec(random_count=21, per_gesture=2, seed=5, randomization=None) -> RenderSpec:
    """A DexHand job (this module tests the twin's renders; tests/test_operator_render.py the operator's)."""
    return RenderSpec(gesture_table=TWO_GESTURES if per_gesture else "", per_gesture=per_gesture,
                      random_count=random_count, seed=seed, width=SIZE[0], height=SIZE[1], settle_s=SETTLE_S,
                      randomization=(randomization or RandomizationConfig()).to_dict(), software=software_versions(),
                      hand="dexhand")


def _files(root: Path) -> dict[str, bytes]:
    return {str(p.relative_to(root)): p.read_bytes() for p in sorted(root.rglob("*")) if p.is_file()}


@pytest.fixture(scope="module")
def rendered(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("render") / "data"
    assert render_dataset(out, _spec(), workers=1, progress=False)
    return out


def test_layout_and_manifest(rendered):
    rows = read_label_dicts(rendered / "labels.csv")
    assert len(rows) == 25 and list(rows[0]) == list(LABEL_COLUMNS)
    manifest = json.loads((rendered / "manifest.json").read_text())
    assert manifest["counts"] == {"samples": 25, "gesture_samples": 4, "random_samples": 21, "shards": 2}
    assert manifest["image_size"] == list(SIZE) and manifest["seed"] == 5
    assert {"mujoco", "numpy"} <= set(manifest["versions"])
    assert (rendered / "gesture_angles.csv").read_text() == TWO_GESTURES
    assert [r["gesture_name"] for r in rows[:4]] == ["Closed Fist", "Closed Fist", "Open Palm", "Open Palm"]
    assert check_dataset(rendered) == []
    assert not (rendered / ".partial").exists()  # the writes' scratch folder is gone once the dataset is whole
    params = [json.loads(line) for line in (rendered / "render_params.jsonl").read_text().splitlines()]
    assert [p["sample_id"] for p in params] == [r["sample_id"] for r in rows]
    assert all({"lights", "hand", "cameras", "background"} <= set(p["appearance"]) for p in params)


def test_labels_are_the_angles_the_twin_reached(rendered):
    rows = read_label_dicts(rendered / "labels.csv")
    params = [json.loads(line) for line in (rendered / "render_params.jsonl").read_text().splitlines()]
    with SimHand() as hand:
        for row, record in list(zip(rows, params))[:6]:
            hand.reset()
            hand.send(record["command"])
            hand.settle(SETTLE_S)
            labels = np.array([float(row[name]) for name in JOINT_NAMES])
            np.testing.assert_allclose(labels, hand.read(), atol=2e-3)  # the label is the reached pose...
            assert np.array(record["labels"]) == pytest.approx(labels, abs=1e-3)
    commands = np.array([p["command"] for p in params])
    labels = np.array([[float(r[n]) for n in JOINT_NAMES] for r in rows])
    assert np.abs(commands - labels).max() > 0.1  # ...which is not simply the command


def test_the_three_views_differ_and_show_the_hand(rendered):
    row = read_label_dicts(rendered / "labels.csv")[0]
    views = [cv2.imread(str(rendered / row[c])) for c in VIEW_COLUMNS]
    masks = [cv2.imread(str(rendered / row[c]), cv2.IMREAD_UNCHANGED) for c in MASK_COLUMNS]
    for mask in masks:
        assert set(np.unique(mask)) <= {0, 255} and (mask > 0).mean() > 0.02
    for a in range(3):
        for b in range(a + 1, 3):
            assert np.abs(views[a].astype(int) - views[b].astype(int)).mean() > 2
            assert not np.array_equal(masks[a], masks[b])


def test_same_seed_same_bytes_whatever_the_worker_count(rendered, tmp_path):
    out = tmp_path / "two-workers"
    assert render_dataset(out, _spec(), workers=2, progress=False)
    assert _files(out) == _files(rendered)


@pytest.mark.parametrize("hand_options", [["--hand", "dexhand", "--settle", str(SETTLE_S)], ["--hand", "operator"]],
                         ids=["dexhand", "operator"])
def test_a_killed_render_resumes_to_the_same_dataset(tmp_path, hand_options):
    out = tmp_path / "killed"
    command = [sys.executable, "-m", "theta_sim.cli", "render", "--out", str(out), "--random", "60", "--seed", "9",
               "--size", "64x48", *hand_options, "--quiet"]
    process = subprocess.Popen(command, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.monotonic() + 120
    while not (out / "shards" / "shard-00000.csv").exists():  # kill it once one shard of three is done
        assert process.poll() is None and time.monotonic() < deadline, "render ended before it could be killed"
        time.sleep(0.05)
    time.sleep(0.3)  # land the kill in the middle of the next shard's images
    os.kill(process.pid, signal.SIGKILL)
    process.wait()
    assert not (out / "labels.csv").exists()
    subprocess.run(command, check=True, timeout=300)
    reference = tmp_path / "uninterrupted"
    subprocess.run(command[:5] + [str(reference)] + command[6:], check=True, timeout=300)
    assert _files(out) == _files(reference)
    assert not list(out.rglob(".*.tmp")) and check_dataset(out) == []


def test_masks_cover_the_hand_and_nothing_else():
    # Independent evidence: render each view with and without the hand's visual geoms (shadows off); the pixels
    # that change are the hand's, and they must agree with the segmentation mask up to anti-aliased edges.
    with SimHand() as hand:
        hand.send([120.0] * 15)
        hand.settle(0.5)
        with MaskedThreeViewCapture(hand.model, 160, 120) as capture:
            masks = {name: mask for name, (_, mask) in capture.capture(hand.data).items()}
        renderer = mujoco.Renderer(hand.model, 120, 160)
        renderer.scene.flags[mujoco.mjtRndFlag.mjRND_SHADOW] = False
        hidden = mujoco.MjvOption()
        hidden.geomgroup[2] = 0  # group 2: the hand's visual geoms
        kernel = np.ones((5, 5), np.uint8)
        for name, mask in masks.items():
            renderer.update_scene(hand.data, camera=name)
            renderer.scene.flags[mujoco.mjtRndFlag.mjRND_SHADOW] = False
            with_hand = renderer.render().astype(int)
            renderer.update_scene(hand.data, camera=name, scene_option=hidden)
            renderer.scene.flags[mujoco.mjtRndFlag.mjRND_SHADOW] = False
            without_hand = renderer.render().astype(int)
            renderer.update_scene(hand.data, camera=name)
            renderer.enable_segmentation_rendering()
            forearm = renderer.render()[..., 0] == hand.model.geom("forearm").id  # hidden too, but not hand
            renderer.disable_segmentation_rendering()
            changed = np.abs(with_hand - without_hand).max(axis=2) > 12
            changed &= ~cv2.dilate(forearm.astype(np.uint8), kernel).astype(bool)
            near_mask = cv2.dilate(mask.astype(np.uint8), kernel).astype(bool)
            assert changed.sum() > 200, f"{name}: the hand is not in view"
            assert not np.any(changed & ~near_mask), f"{name}: pixels outside the mask show the hand"
            assert (changed & mask).sum() / mask.sum() > 0.9, f"{name}: the mask covers pixels that are not hand"
        renderer.close()


def test_plain_background_fills_exactly_the_pixels_outside_the_mask(tmp_path):
    plain = RandomizationConfig(backgrounds=("plain",), noise_std_max=0.0, blur_probability=0.0,
                                exposure_range=(1.0, 1.0))
    out = tmp_path / "plain"
    assert render_dataset(out, _spec(random_count=3, per_gesture=0, randomization=plain), progress=False)
    params = [json.loads(line) for line in (out / "render_params.jsonl").read_text().splitlines()]
    for row, record in zip(read_label_dicts(out / "labels.csv"), params):
        colour = np.array(record["appearance"]["background"]["rgb"])
        for view, mask_column in zip(VIEW_COLUMNS, MASK_COLUMNS):
            rgb = cv2.imread(str(out / row[view]))[..., ::-1].astype(int)
            mask = cv2.imread(str(out / row[mask_column]), cv2.IMREAD_UNCHANGED) > 0
            expected = np.round(colour * 255)  # recorded as 0..1
            assert np.all(np.abs(rgb[~mask] - expected) <= 1)
            assert np.abs(rgb[mask] - expected).max(axis=1).mean() > 10


def test_shards_rendered_apart_merge_into_the_same_dataset(rendered, tmp_path):
    parts = [tmp_path / "part-0", tmp_path / "part-1"]
    for index, part in enumerate(parts):
        assert not render_dataset(part, _spec(), shard_of=(index, 2), progress=False)  # incomplete alone
    merged = tmp_path / "merged"
    assert merge_datasets(merged, parts) == 25
    mine, reference = _files(merged), _files(rendered)
    assert mine == reference


def test_merge_refuses_a_missing_shard_and_a_different_job(tmp_path):
    part = tmp_path / "part-0"
    render_dataset(part, _spec(random_count=21, per_gesture=0), shard_of=(0, 2), progress=False)
    with pytest.raises(ThetaSimError, match="missing: 1.*nothing was written"):
        merge_datasets(tmp_path / "merged", [part])
    assert not (tmp_path / "merged").exists()  # no half-built dataset left behind
    other = tmp_path / "other"
    render_dataset(other, _spec(random_count=21, per_gesture=0, seed=6), shard_of=(1, 2), progress=False)
    with pytest.raises(ThetaSimError, match="different render jobs"):
        merge_datasets(tmp_path / "merged2", [part, other])


def test_a_different_job_in_the_same_folder_is_refused(rendered):
    with pytest.raises(ThetaSimError, match="different render job"):
        render_dataset(rendered, _spec(seed=99), progress=False)


def test_a_non_empty_folder_without_a_job_is_refused(tmp_path):
    (tmp_path / "precious.txt").write_text("keep me")
    with pytest.raises(ThetaSimError, match="not empty"):
        render_dataset(tmp_path, _spec(), progress=False)
    assert (tmp_path / "precious.txt").read_text() == "keep me"


def test_torch_dataset_reads_a_render(rendered):
    from theta_sim.dataset.torch_dataset import ThetaDataset

    dataset = ThetaDataset(rendered, with_masks=True)
    item = dataset[0]
    assert tuple(item["image"].shape) == (9, SIZE[1], SIZE[0]) and tuple(item["mask"].shape) == (3, SIZE[1], SIZE[0])
    row = read_label_dicts(rendered / "labels.csv")[0]
    assert item["angles"].tolist() == pytest.approx([float(row[n]) for n in JOINT_NAMES], abs=1e-4)



@pytest.mark.parametrize("change, message", [
    ({"settle_s": -1.0}, "--settle"),
    ({"seed": -1}, "--seed"),
    ({"random_count": -1}, "sample counts"),
    ({"random_count": 0, "per_gesture": 0}, "nothing to render"),
    ({"width": 4000}, "off-screen buffer"),
])
def test_a_bad_job_is_refused_before_any_file_is_written(tmp_path, change, message):
    import dataclasses

    out = tmp_path / "never"
    with pytest.raises(ThetaSimError, match=message):
        render_dataset(out, dataclasses.replace(_spec(), **change), progress=False)
    assert not out.exists()


def test_merge_refuses_a_non_empty_folder_without_a_job(rendered, tmp_path):
    (tmp_path / "images").mkdir()
    (tmp_path / "images" / "0000001_front.png").write_bytes(b"not ours")
    with pytest.raises(ThetaSimError, match="not empty"):
        merge_datasets(tmp_path, [rendered])


def test_a_worker_that_cannot_render_is_one_error_line(tmp_path):
    env = {key: value for key, value in os.environ.items() if key not in ("DISPLAY", "WAYLAND_DISPLAY")}
    env["MUJOCO_GL"] = "glfw"  # needs a display this machine does not have
    result = subprocess.run([sys.executable, "-m", "theta_sim.cli", "render", "--out", str(tmp_path / "x"),
                             "--random", "40", "--size", "64x48", "--workers", "2", "--quiet"],
                            env=env, capture_output=True, text=True, timeout=120)
    assert result.returncode == 2
    assert result.stderr.strip().count("\n") == 0 and "MUJOCO_GL" in result.stderr
