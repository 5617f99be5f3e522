"""THETA perception: bins, metrics, losses, models, pretrained loading, ONNX, training, policy files, evaluate."""

from __future__ import annotations

import json
import os
import shutil

import numpy as np
import pytest
import torch

from theta_sim.cli import main
from theta_sim.errors import ThetaSimError
from theta_sim.joints import angle_to_bin, bin_centres_deg
from theta_sim.perception.bins import expected_angles, predicted_bins, softmax
from theta_sim.perception.losses import (expected_angle_loss, focal_loss, inverse_frequency_weights, two_hot,
                                        two_hot_loss)
from theta_sim.perception.metrics import angle_metrics, classification_metrics, confusion
from theta_sim.perception.models import AngleClassifier, Segmenter, load_pretrained


def test_temperature_changes_confidence_but_not_the_argmax():
    logits = np.random.default_rng(0).normal(size=(4, 15, 10))
    sharp, soft = softmax(logits, 1.0), softmax(logits, 2.0)
    assert (sharp.max(-1) > soft.max(-1)).all()
    assert (sharp.argmax(-1) == soft.argmax(-1)).all() and (predicted_bins(logits) == sharp.argmax(-1)).all()


def test_expected_angle_of_a_certain_bin_is_its_centre():
    logits = np.full((15, 10), -1e4)
    logits[:, 3] = 0
    np.testing.assert_allclose(expected_angles(logits), bin_centres_deg()[3])


def test_metrics_against_hand_computed_values():
    true = np.zeros((4, 15), int)
    true[2:, 0] = 1  # joint 0: bins 0, 0, 1, 1; every other joint always bin 0
    predicted = true.copy()
    predicted[3, 0] = 0  # one miss on joint 0: predicted 0 where 1 is true
    result = classification_metrics(true, predicted)
    assert result["accuracy"] == pytest.approx(59 / 60)
    # classes present: (0, 0) P 2/3 R 1; (0, 1) P 1 R 1/2; fourteen (j, 0) P 1 R 1
    assert result["precision"] == pytest.approx((2 / 3 + 1 + 14) / 16)
    assert result["recall"] == pytest.approx((1 + 0.5 + 14) / 16)
    f1 = (2 * (2 / 3) / (2 / 3 + 1) + 2 * 0.5 / 1.5 + 14) / 16
    assert result["f1"] == pytest.approx(f1)
    assert confusion(true, predicted)[1, 0] == 1 and confusion(true, predicted).sum() == 60
    angles = angle_metrics(np.full((4, 15), 95.0), np.zeros((4, 15), int), np.full((4, 15), 97.0))
    assert angles["mae_deg"] == pytest.approx(2.0) and angles["n_samples"] == 4 and angles["accuracy"] == 1.0


def test_focal_loss_is_cross_entropy_at_gamma_zero_and_weights_scale_it():
    torch.manual_seed(0)
    logits, bins = torch.randn(8, 15, 10), torch.randint(0, 10, (8, 15))
    ce = torch.nn.functional.cross_entropy(logits.reshape(-1, 10), bins.reshape(-1))
    assert float(focal_loss(logits, bins, gamma=0.0)) == pytest.approx(float(ce), rel=1e-6)
    assert float(focal_loss(logits, bins)) < float(ce)  # down-weights the easy ones
    doubled = torch.full((15, 10), 2.0)
    assert float(focal_loss(logits, bins, doubled)) == pytest.approx(2 * float(focal_loss(logits, bins)), rel=1e-6)


def test_the_angle_loss_is_the_expected_angles_error_in_bin_widths():
    logits = torch.full((1, 15, 10), -1e4)
    logits[..., 3] = 0.0  # certain of bin 3, centre 121.5
    truth = torch.full((1, 15), 130.5)
    assert float(expected_angle_loss(logits, truth, temperature=2.0)) == pytest.approx(1.0)  # 9 deg = one bin
    assert float(expected_angle_loss(logits, truth - 9.0, temperature=2.0)) == pytest.approx(0.0, abs=1e-6)


def test_two_hot_targets_split_an_angle_between_its_two_nearest_centres():
    angles = torch.tensor([[100.0, 130.5, 94.5, 175.5, 91.0, 179.9, 140.2, 97.0, 160.0, 120.0, 133.3, 150.1, 110.0,
                            170.0, 125.0]])
    targets = two_hot(angles)
    assert targets.shape == (1, 15, 10) and torch.allclose(targets.sum(-1), torch.ones(1, 15))
    centres = torch.as_tensor(bin_centres_deg(), dtype=torch.float32)
    # the targets' expected value is the angle, held to the outermost centres beyond them
    assert torch.allclose(targets @ centres, angles.clamp(94.5, 175.5), atol=1e-4)
    assert ((targets > 0).sum(-1) <= 2).all()  # at most two bins, side by side
    assert np.array_equal(targets.argmax(-1).numpy(), angle_to_bin(angles.numpy()))  # none on a bin edge here
    # 100 deg lies 5.5 of 9 deg from 94.5 on the way to 103.5
    assert targets[0, 0, :2].tolist() == pytest.approx([3.5 / 9, 5.5 / 9])
    assert targets[0, 4, 0] == 1 and targets[0, 5, 9] == 1  # 91 and 179.9 deg: wholly in the end bins


def test_the_two_hot_loss_is_least_for_the_logits_whose_expected_angle_is_the_label():
    angles = torch.full((1, 15), 133.0)
    bins = torch.from_numpy(angle_to_bin(angles.numpy())).long()
    matched = 2.0 * torch.log(two_hot(angles).clamp_min(1e-9))  # softmax at T = 2 gives the targets back
    certain = torch.full((1, 15, 10), -20.0)
    certain[..., 4] = 20.0  # all on 133's own bin, centre 130.5
    assert float(two_hot_loss(matched, angles, bins, None, 2.0)) < float(two_hot_loss(certain, angles, bins, None, 2.0))
    assert float(expected_angle_loss(matched, angles, 2.0)) == pytest.approx(0.0, abs=1e-4)
    doubled = torch.full((15, 10), 2.0)
    assert float(two_hot_loss(certain, angles, bins, doubled, 2.0)) == pytest.approx(
        2 * float(two_hot_loss(certain, angles, bins, None, 2.0)), rel=1e-6)


def test_inverse_frequency_weights_favour_rare_bins():
    bins = torch.zeros((10, 15), dtype=torch.long)
    bins[:2, :] = 1  # bin 1 is four times rarer than bin 0
    weights = inverse_frequency_weights(bins)
    assert weights[0, 1] == pytest.approx(4 * weights[0, 0])
    assert weights[:, :2].mean(dim=1).allclose(torch.ones(15))  # mean 1 over the bins that occur
    assert (weights[:, 2:] == weights.max(dim=1, keepdim=True).values).all()  # absent bins: the largest weight


def test_model_shapes():
    assert AngleClassifier(0.35)(torch.rand(2, 9, 64, 64)).shape == (2, 15, 10)
    with pytest.raises(ThetaSimError, match="unknown segmenter"):
        Segmenter("unet")


@pytest.mark.parametrize("kind", ["lraspp", "lraspp-small"])
def test_light_segmenters_shapes_and_norms(kind):
    segmenter = Segmenter(kind)
    assert segmenter(torch.rand(2, 3, 64, 48)).shape == (2, 2, 64, 48)
    norms = [m for m in segmenter.modules() if isinstance(m, torch.nn.BatchNorm2d)]
    assert norms and all(m.momentum == 0.1 for m in norms)  # eval mode must work after a short training


def test_small_segmenter_taps_stride_8_and_16_and_exports(tmp_path):
    from theta_sim.perception.export import export_onnx

    segmenter = Segmenter("lraspp-small")
    taps = segmenter.net.backbone.eval()(torch.rand(1, 3, 64, 64))
    assert taps["low"].shape[2:] == (8, 8) and taps["high"].shape[2:] == (4, 4)  # LR-ASPP's two branches
    norms = [m for m in segmenter.modules() if isinstance(m, torch.nn.BatchNorm2d)]
    assert all(float(m.running_mean.abs().max()) == 0 for m in norms)  # building it ran a probe, in eval mode
    assert sum(p.numel() for p in segmenter.parameters()) < sum(p.numel() for p in Segmenter("lraspp").parameters())
    assert export_onnx(segmenter.eval(), torch.rand(1, 3, 48, 64), tmp_path / "s.onnx", "image", "logits") < 1e-4


def test_views_fusion_runs_each_view_alone_and_exports(tmp_path):
    from theta_sim.perception.export import export_onnx

    torch.manual_seed(0)
    model = AngleClassifier(0.35, fusion="views").eval()
    views = torch.rand(2, 9, 64, 64)
    assert model(views).shape == (2, 15, 10)
    assert model.net.features[0][0].in_channels == 3  # one RGB network shared by the three views
    # the same as running the shared network on each view by hand and joining the three pooled feature vectors
    pooled = [model.net.features(views[:, 3 * i:3 * i + 3]).mean(dim=(2, 3)) for i in range(3)]
    by_hand = model.net.classifier(torch.cat(pooled, dim=1)).view(2, 15, 10)
    assert torch.allclose(model(views), by_hand, atol=1e-6)
    assert export_onnx(model, torch.rand(1, 9, 64, 64), tmp_path / "c.onnx", "views", "logits") < 1e-4
    with pytest.raises(ThetaSimError, match="unknown fusion"):
        AngleClassifier(0.35, fusion="late")


def test_stem_fusion_keeps_the_views_apart_until_the_second_block(tmp_path):
    from theta_sim.perception.export import export_onnx

    torch.manual_seed(0)
    model = AngleClassifier(0.35, fusion="stem").eval()
    views = torch.rand(2, 9, 64, 64)
    assert model(views).shape == (2, 15, 10)
    stems = model.net.features[:2]
    per_view = stems[1][1].out_channels // 3
    changed = views.clone()
    changed[:, 3:6] = torch.rand(2, 3, 64, 64)  # only the left view
    difference = (stems(changed) - stems(views)).abs().amax(dim=(0, 2, 3))
    assert difference[:per_view].max() == 0 and difference[2 * per_view:].max() == 0  # front's and right's stems
    assert difference[per_view:2 * per_view].min() > 0  # the left view's stem
    single = AngleClassifier(0.35).net.features[2].conv[0][0].out_channels
    assert model.net.features[2].conv[0][0].out_channels == single  # the views meet at the single-image width
    assert model(changed).sub(model(views)).abs().max() > 0  # and the views do meet further on
    assert export_onnx(model, torch.rand(1, 9, 64, 64), tmp_path / "c.onnx", "views", "logits") < 1e-4


def test_pretrained_weights_load_from_a_local_file_and_freeze(tmp_path):
    from torchvision.models import mobilenet_v2

    imagenet_like = mobilenet_v2(weights=None, width_mult=0.35)  # 3-channel, 1000 classes, torchvision's keys
    path = tmp_path / "mobilenet_v2.pth"
    torch.save(imagenet_like.state_dict(), path)
    model = AngleClassifier(0.35)
    loaded = load_pretrained(model, path, freeze_prefixes=("net.features.1.",))
    assert "net.features.1.conv.0.0.weight" in loaded
    assert "net.features.0.0.weight" not in loaded and "net.classifier.1.weight" not in loaded  # shapes differ
    assert torch.equal(model.net.features[1].conv[0][0].weight, imagenet_like.features[1].conv[0][0].weight)
    assert not model.net.features[1].conv[0][0].weight.requires_grad
    assert model.net.features[2].conv[0][0].weight.requires_grad
    # a prefix over a layer the file could not fill (the 9-channel first convolution) leaves that layer learning
    load_pretrained(model, path, freeze_prefixes=("net.features.0.",))
    assert model.net.features[0][0].weight.requires_grad and not model.net.features[0][1].weight.requires_grad
    (tmp_path / "junk.pth").write_bytes(b"not a checkpoint")
    with pytest.raises(ThetaSimError, match="cannot read pretrained weights"):
        load_pretrained(model, tmp_path / "junk.pth")


@pytest.mark.parametrize("kind, early", [
    ("lraspp", [f"net.backbone.{i}." for i in range(5)]),  # up to block 4, torchvision's low-level tap
    ("lraspp-small", [f"net.backbone.{i}." for i in range(3)]),
    ("deeplabv3", [f"net.backbone.{n}." for n in ("conv1", "bn1", "relu", "maxpool", "layer1", "layer2")]),
])
def test_a_segmenter_freezes_its_backbone_up_to_stride_8(kind, early):
    segmenter = Segmenter(kind)
    before = {k: v.clone() for k, v in segmenter.state_dict().items() if "running" in k}
    assert list(segmenter.early_layer_prefixes()) == early
    assert all(torch.equal(before[k], v) for k, v in segmenter.state_dict().items() if "running" in k)


def test_imagenet_mobilenet_v3_weights_fit_the_small_segmenters_backbone(tmp_path):
    from torchvision.models import mobilenet_v3_small

    imagenet_like = mobilenet_v3_small(weights=None)  # torchvision's keys: features.N..., classifier...
    path = tmp_path / "mobilenet_v3_small.pth"
    torch.save(imagenet_like.state_dict(), path)
    segmenter = Segmenter("lraspp-small")
    loaded = load_pretrained(segmenter, path, segmenter.early_layer_prefixes())
    assert "net.backbone.0.0.weight" in loaded and not any("classifier" in name for name in loaded)
    assert torch.equal(segmenter.net.backbone[5].block[0][0].weight, imagenet_like.features[5].block[0][0].weight)
    assert not segmenter.net.backbone[2].block[0][0].weight.requires_grad
    assert segmenter.net.backbone[3].block[0][0].weight.requires_grad


def test_a_file_that_is_no_checkpoint_is_one_clear_error(tmp_path):
    from theta_sim.perception.export import model_from_checkpoint

    (tmp_path / "junk.pt").write_bytes(b"not a checkpoint")
    torch.save({"weights": torch.zeros(2)}, tmp_path / "foreign.pt")
    with pytest.raises(ThetaSimError, match="cannot read checkpoint"):
        model_from_checkpoint(tmp_path / "junk.pt")
    with pytest.raises(ThetaSimError, match="not a checkpoint written by theta-sim train"):
        model_from_checkpoint(tmp_path / "foreign.pt")


def test_training_lowers_the_loss_and_writes_its_records(tiny_policy):
    history = json.loads((tiny_policy / "metrics-classifier.json").read_text())
    assert len(history) == 2 and history[1]["train_loss"] < history[0]["train_loss"]
    assert {"val_loss", "val_accuracy", "val_mae_deg"} <= set(history[-1])
    assert (tiny_policy / "curves-classifier.png").is_file() and (tiny_policy / "curves-segmenter.png").is_file()
    meta = json.loads((tiny_policy / "policy.json").read_text())
    assert meta["image_size"] == [48, 48] and meta["classifier"]["onnx_vs_torch_max_abs"] < 1e-3


def test_a_classifier_trained_on_two_hot_targets_learns_and_resumes_only_with_them(tiny_data, tmp_path, capsys):
    out = tmp_path / "two-hot"
    argv = ["train", "--data", str(tiny_data), "--out", str(out), "--size", "48x48", "--batch", "8", "--width",
            "0.35", "--model", "classifier", "--bin-targets", "two-hot", "--quiet"]
    assert main([*argv, "--epochs", "2"]) == 0
    history = json.loads((out / "metrics-classifier.json").read_text())
    assert history[1]["train_loss"] < history[0]["train_loss"]
    assert torch.load(out / "checkpoint-classifier.pt", weights_only=False)["config"]["bin_targets"] == "two-hot"
    hard = [arg for arg in argv if arg not in ("--bin-targets", "two-hot")]
    assert main([*hard, "--epochs", "3", "--resume"]) == 2  # the focal loss would mix two trainings in one model
    assert "other settings" in capsys.readouterr().err


def test_resume_continues_from_the_checkpoint(tiny_data, tiny_policy, tmp_path):
    out = tmp_path / "resumed"
    shutil.copytree(tiny_policy, out)
    argv = ["train", "--data", str(tiny_data), "--out", str(out), "--size", "48x48", "--batch", "8", "--width",
            "0.35", "--model", "classifier", "--quiet", "--resume"]
    assert main([*argv, "--epochs", "3", "--lr", "0.01"]) == 2  # other settings: refused, never mixed
    assert len(json.loads((out / "metrics-classifier.json").read_text())) == 2
    # a longer run continues where the checkpoint stopped; --segmenter is the segmenter's, not the classifier's
    assert main([*argv, "--epochs", "3", "--segmenter", "lraspp-small"]) == 0
    history = json.loads((out / "metrics-classifier.json").read_text())
    assert [e["epoch"] for e in history] == [1, 2, 3]


def test_a_cropping_classifier_learns_the_masks_its_segmenter_will_feed_it(tiny_data, tiny_policy, tmp_path,
                                                                           capsys):
    import cv2

    from theta_sim.dataset.labels import load_labels
    from theta_sim.perception.policy import Policy
    from theta_sim.perception.train import TrainConfig
    from theta_sim.perception.training_data import load_crop_arrays

    out = tmp_path / "cropped"
    argv = ["train", "--data", str(tiny_data), "--out", str(out), "--model", "classifier", "--crop", "32",
            "--crop-masks", str(tiny_policy), "--batch", "8", "--width", "0.35", "--schedule", "cosine",
            "--angle-loss", "1", "--augment", "--quiet"]
    assert main([*argv, "--epochs", "2"]) == 0
    meta = json.loads((out / "policy.json").read_text())
    assert meta["format_version"] == 2 and meta["crop"]["size"] == 32 and meta["image_size"] == [48, 48]
    assert (out / "segmenter.onnx").read_bytes() == (tiny_policy / "segmenter.onnx").read_bytes()
    assert meta["segmenter"]["copied_from"] == "tiny"
    # What training cut is exactly what the policy cuts at inference.
    config = TrainConfig(crop_size=32, crop_masks=str(tiny_policy), max_samples=2)
    views, masks, _, _, _ = load_crop_arrays([tiny_data], config, progress=False, workers=1)
    record = load_labels(tiny_data).records[1]
    images = {name: cv2.cvtColor(cv2.imread(str(tiny_data / rel)), cv2.COLOR_BGR2RGB)
              for name, rel in zip(("front", "left", "right"), record.views)}
    kept, _ = Policy(out).hand_views(images)  # the exported policy: the copied segmenter, the crop
    assert masks is None and np.array_equal(views[1], np.concatenate(kept, axis=2).transpose(2, 0, 1))
    capsys.readouterr()  # training's own lines
    assert main(["evaluate", "--policy", str(out), "--data", str(tiny_data), "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["n_samples"] == 40
    assert main([*argv, "--epochs", "3", "--resume"]) == 2  # a cosine schedule is planned for its epochs
    assert "cosine schedule fixes --epochs" in capsys.readouterr().err


def test_the_crop_cache_keeps_each_root_so_adding_a_root_cuts_only_that_root(tiny_data, tiny_policy, tmp_path,
                                                                               monkeypatch):
    from theta_sim.perception import train, training_data

    other = tmp_path / "other"  # the same images, its samples in reverse order: a root mixed up shows
    shutil.copytree(tiny_data, other)
    header, *rows = (other / "labels.csv").read_text().splitlines()
    (other / "labels.csv").write_text("\n".join([header, *rows[::-1]]) + "\n")
    policy = tmp_path / "policy"
    shutil.copytree(tiny_policy, policy)
    config = train.TrainConfig(crop_size=32, crop_masks=str(policy))
    cache = tmp_path / "cache"

    def uncached(roots, run_config=config):
        return training_data.load_crop_arrays(roots, run_config, progress=False, workers=1)

    def cached(roots, run_config=config):
        return training_data.load_crop_arrays(roots, run_config, progress=False, workers=1, cache=cache)

    def same(got, expected):
        return all(np.array_equal(a, b) for a, b in zip(got, expected) if a is not None)  # masks: None

    expected = {"both": uncached([tiny_data, other]), "again": uncached([other, tiny_data])}  # cut afresh
    count = len(expected["both"][0]) // 2
    short = train.TrainConfig(crop_size=32, crop_masks=str(policy), max_samples=count + 3)  # the second root cut short
    expected["part"] = uncached([tiny_data, other], short)
    fresh = cached([tiny_data])
    assert len(list(cache.glob("crops-*.npy"))) == 2  # the views and the boxes of one root
    cut = []
    real_cut = training_data._cut_crops
    monkeypatch.setattr(training_data, "_cut_crops",
                        lambda to_cut, *rest: (cut.append(len(to_cut)), real_cut(to_cut, *rest)))
    both = cached([tiny_data, other])
    assert cut == [1] and len(list(cache.glob("crops-*.npy"))) == 4  # only the new root was cut
    assert len(fresh[0]) == count
    assert same(both, expected["both"])  # views, angles, validation flags and boxes
    assert not np.array_equal(both[2][:count], both[2][count:])  # the roots' rows do differ
    again = cached([other, tiny_data])
    assert cut == [1] and same(again, expected["again"])  # both from the cache, in the asked order
    part = cached([tiny_data, other], short)
    assert cut == [1, 1] and same(part, expected["part"])  # a root cut short is cached apart

    def a_second_later(path):
        os.utime(path, ns=(path.stat().st_atime_ns, path.stat().st_mtime_ns + 1_000_000_000))

    (other / "labels.csv").write_text("\n".join([header, *rows]) + "\n")  # rendered again in place: same count
    a_second_later(other / "labels.csv")
    cached([tiny_data, other])
    assert cut == [1, 1, 1]
    segmenter = policy / "segmenter.onnx"
    segmenter.write_bytes(segmenter.read_bytes())  # a new segmenter shipped in the same folder
    a_second_later(segmenter)
    cached([tiny_data])
    assert cut == [1, 1, 1, 1]


def test_keypoint_targets_are_each_samples_keypoints_relative_to_its_wrist(tiny_data, tmp_path):
    import csv

    from theta_sim.perception.training_data import keypoint_targets

    with open(tiny_data / "keypoints.csv", newline="") as handle:
        rows = list(csv.DictReader(handle))
    targets = keypoint_targets([tiny_data, tiny_data], len(rows) + 3)  # the second root's first 3 follow
    assert targets.shape == (len(rows) + 3, 20, 3)
    for index, row in ((5, rows[5]), (len(rows) + 2, rows[2])):
        wrist = np.array([float(row[f"wrist_{axis}"]) for axis in "xyz"])
        tip = np.array([float(row[f"pinky_tip_{axis}"]) for axis in "xyz"])  # the last keypoint
        assert np.allclose(targets[index, -1], (tip - wrist) / 0.1, atol=1e-5)
    bare = tmp_path / "no-keypoints"
    shutil.copytree(tiny_data, bare)
    (bare / "keypoints.csv").unlink()
    with pytest.raises(ThetaSimError, match="keypoints.csv.*only operator-hand renders"):
        keypoint_targets([bare], 4)
    # training asks for them before it reads any view, so it fails at once, not after the views are loaded
    assert main(["train", "--data", str(bare), "--out", str(tmp_path / "refused"), "--model", "classifier",
                 "--size", "48x48", "--keypoint-loss", "1", "--quiet"]) == 2


def test_the_keypoint_read_out_learns_and_stays_out_of_the_policy(tiny_data, tiny_policy, tmp_path):
    torch.manual_seed(0)
    model = AngleClassifier(0.35, keypoints=20)
    views, targets = torch.rand(8, 9, 48, 48), torch.rand(8, 20, 3)
    optimiser = torch.optim.Adam(model.parameters(), lr=1e-3)
    errors = []
    for _ in range(30):
        logits, points = model(views, with_keypoints=True)
        loss = torch.nn.functional.smooth_l1_loss(points, targets)
        optimiser.zero_grad()
        loss.backward()
        optimiser.step()
        errors.append(loss.item())
    assert logits.shape == (8, 15, 10) and errors[-1] < errors[0] / 2
    with pytest.raises(ThetaSimError, match="without a keypoint read-out"):
        AngleClassifier(0.35)(views, with_keypoints=True)
    import onnxruntime as ort

    from theta_sim.perception.policy import Policy

    out = tmp_path / "keypoints"
    assert main(["train", "--data", str(tiny_data), "--out", str(out), "--model", "classifier", "--crop", "24",
                 "--crop-masks", str(tiny_policy), "--epochs", "1", "--batch", "8", "--width", "0.35",
                 "--keypoint-loss", "1", "--quiet"]) == 0
    assert "val_keypoint_mm" in json.loads((out / "metrics-classifier.json").read_text())[-1]
    assert "keypoints.weight" in torch.load(out / "checkpoint-classifier.pt", weights_only=False)["model"]
    outputs = ort.InferenceSession(str(out / "classifier.onnx")).get_outputs()
    assert [o.name for o in outputs] == ["logits"]  # the read-out is not exported
    Policy(out)


def test_both_models_with_a_crop_train_the_classifier_on_the_new_segmenters_masks(tiny_data, tmp_path):
    out = tmp_path / "both"
    assert main(["train", "--data", str(tiny_data), "--out", str(out), "--size", "48x48", "--crop", "24",
                 "--epochs", "1", "--batch", "8", "--width", "0.35", "--quiet"]) == 0
    config = torch.load(out / "checkpoint-classifier.pt", weights_only=False)["config"]
    assert config["crop_masks"] == str(out / "checkpoint-segmenter.pt")
    meta = json.loads((out / "policy.json").read_text())
    assert meta["crop"]["size"] == 24 and meta["segmenter"]["arch"] == "lraspp"


def test_evaluate_prints_one_json_object(tiny_data, tiny_policy, capsys):
    assert main(["evaluate", "--policy", str(tiny_policy), "--data", str(tiny_data), "--json"]) == 0
    report = json.loads(capsys.readouterr().out)
    assert {"n_samples", "accuracy", "precision", "recall", "f1", "mae_deg", "per_joint"} <= set(report)
    assert report["n_samples"] == 40 and len(report["per_joint"]) == 15


def test_a_failed_export_leaves_the_policy_folder_as_it_was(tiny_policy, tmp_path, monkeypatch):
    from theta_sim.perception import export

    folder = tmp_path / "kept"
    shutil.copytree(tiny_policy, folder)
    (folder / "segmenter.onnx").write_bytes(b"the segmenter that was there")
    before = {path.name: path.read_bytes() for path in folder.iterdir() if path.is_file()}

    def disagreeing(*args, **kwargs):
        raise ThetaSimError("onnxruntime differs from torch")

    monkeypatch.setattr(export, "export_onnx", disagreeing)
    with pytest.raises(ThetaSimError, match="differs"):
        export.write_policy(folder, tiny_policy / "checkpoint-classifier.pt", tiny_policy, name="kept")
    assert {path.name: path.read_bytes() for path in folder.iterdir() if path.is_file()} == before


def test_a_sample_count_under_one_is_refused(tiny_data, capsys):
    with pytest.raises(SystemExit) as info:
        main(["evaluate", "--data", str(tiny_data), "--max-samples", "0"])
    assert info.value.code == 2 and "--max-samples: 0 is not at least 1" in capsys.readouterr().err


@pytest.mark.parametrize("damage, words", [
    (lambda p: (p / "policy.json").unlink(), "has no policy.json"),
    (lambda p: (p / "policy.json").write_text("{"), "not JSON"),
    (lambda p: (p / "classifier.onnx").write_bytes(b"\x00" * 10), "cannot load the policy's classifier"),
    (lambda p: (p / "segmenter.onnx").unlink(), "cannot load the policy's segmenter"),
    (lambda p: (p / "policy.json").write_text(json.dumps({k: v for k, v in json.loads(
        (p / "policy.json").read_text()).items() if k != "files"})), "does not name a segmenter and a classifier"),
])
def test_a_broken_policy_is_one_clear_line(tiny_policy, tmp_path, capsys, damage, words):
    broken = tmp_path / "broken"
    shutil.copytree(tiny_policy, broken)
    damage(broken)
    assert main(["evaluate", "--policy", str(broken), "--data", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert words in err and "Traceback" not in err and len(err.strip().splitlines()) == 1


def test_two_process_data_parallel_training_keeps_the_replicas_identical(tiny_data, tmp_path):
    import subprocess
    import sys

    out = tmp_path / "ddp"
    command = [sys.executable, "-m", "torch.distributed.run", "--nproc-per-node", "2", "--master-port", "29517",
               "-m", "theta_sim.cli", "train", "--data", str(tiny_data), "--out", str(out), "--model", "classifier",
               "--size", "32x32", "--epochs", "1", "--batch", "8", "--width", "0.35", "--quiet"]
    result = subprocess.run(command, capture_output=True, text=True, timeout=300,
                            env={**__import__("os").environ, "OMP_NUM_THREADS": "1"})
    assert result.returncode == 0, result.stderr[-2000:]  # train() checks the replicas and fails if they differ
    assert len(json.loads((out / "metrics-classifier.json").read_text())) == 1


def test_the_shipped_policy_loads_and_beats_chance_on_a_fresh_render(tmp_path):
    from theta_sim.dataset.render_job import RenderSpec, render_dataset, software_versions
    from theta_sim.gestures import GESTURE_CSV
    from theta_sim.perception.evaluate import evaluate
    from theta_sim.perception.policy import Policy
    from theta_sim.render.randomization import RandomizationConfig

    out = tmp_path / "fresh"
    spec = RenderSpec(gesture_table=GESTURE_CSV.read_text(), per_gesture=1, random_count=0, seed=424242, width=160,
                      height=160, settle_s=0.0, randomization=RandomizationConfig.for_hand("operator").to_dict(),
                      software=software_versions())
    render_dataset(out, spec, progress=False)
    metrics, _ = evaluate(Policy(), out, progress=False)  # the default: the shipped policy
    assert metrics["n_samples"] == 40
    print(f"shipped policy on 40 fresh 160x160 gestures: accuracy {metrics['accuracy']:.3f}, "
          f"MAE {metrics['mae_deg']:.2f} deg")
    # A random bin scores 0.10 and answering 135 everywhere ~22.5 deg; the model card measured 0.78 and 3.9 deg on
    # 120 held-out 224x224 gestures, so these bounds leave room for a smaller image and a small sample.
    assert metrics["accuracy"] > 0.55
    assert metrics["mae_deg"] < 8.0
