"""Perception latency at batch 1 on 2 CPU threads: each stage in torch (eager) and onnxruntime, and the whole
pipeline from three images to 15 angles, for the shipped configuration and the paper-faithful one.

Stages: segmentation (three views, one batch of 3), HSV filter (three views), the hand crop where the policy has one
(three 640x480 views cut around a hand-sized mask), classifier (one 9-channel stack). A third row times the other
light segmenter (LR-ASPP on MobileNetV3-Large or -Small) under the shipped classifier. A shipped classifier that is
an ensemble (theta_sim.perception.ensemble) is timed as the mean of that many MobileNetV2s, in torch as in ONNX. The
end-to-end rate is the shipped policy's ``Policy.predict`` (onnxruntime), what the real-time loop runs. Models of the
paper-faithful configuration (224x224, MobileNetV2 width 1.0, DeepLabV3-ResNet50) are untrained here: latency does
not depend on the weights. Run: ``.venv/bin/python benchmarks/perception_speed.py``; writes its section of
docs/benchmarks.md.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

import numpy as np  # noqa: E402
import torch  # noqa: E402
from report import BENCHMARKS_MD, machine_line, write_section  # noqa: E402

from theta_sim.perception.crop import HandCrop  # noqa: E402
from theta_sim.perception.export import export_onnx  # noqa: E402
from theta_sim.perception.hsv import RED_GLOVE_BAND  # noqa: E402
from theta_sim.perception.models import AngleClassifier, Segmenter  # noqa: E402
from theta_sim.perception.policy import DEFAULT_POLICY, Policy  # noqa: E402

THREADS = 2


def median_ms(call, repeats: int) -> float:
    call()  # warm-up: first calls allocate
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        call()
        times.append((time.perf_counter() - start) * 1000)
    return statistics.median(times)


class MeanOfLogits(torch.nn.Module):
    """Several classifiers' mean bin logits: what an ensemble policy's one ONNX graph computes."""

    def __init__(self, members: list[torch.nn.Module]):
        super().__init__()
        self.members = torch.nn.ModuleList(members)

    def forward(self, views: torch.Tensor) -> torch.Tensor:
        return torch.stack([member(views) for member in self.members]).mean(dim=0)


def stage_latencies(size: tuple[int, int], classifier_size: tuple[int, int], width_mult: float, members: int,
                    segmenter: str, crop: dict | None, repeats: int) -> dict:
    import onnxruntime as ort

    torch.set_num_threads(THREADS)
    w, h = size
    classifier = AngleClassifier(width_mult) if members == 1 else \
        MeanOfLogits([AngleClassifier(width_mult) for _ in range(members)])
    classifier, seg = classifier.eval(), Segmenter(segmenter).eval()
    views, images = torch.rand(1, 9, classifier_size[1], classifier_size[0]), torch.rand(3, 3, h, w)
    options = ort.SessionOptions()
    options.intra_op_num_threads, options.inter_op_num_threads = THREADS, 1
    result = {}
    with tempfile.TemporaryDirectory() as scratch, torch.no_grad():
        for name, model, example, batch, input_name in (("classifier", classifier, views[:1], views, "views"),
                                                        ("segmenter", seg, images[:1], images, "image")):
            path = Path(scratch) / f"{name}.onnx"
            export_onnx(model, example, path, input_name, "logits")
            session = ort.InferenceSession(str(path), options, providers=["CPUExecutionProvider"])
            feed = {input_name: batch.numpy()}
            result[f"{name}_torch"] = median_ms(lambda: model(batch), repeats)
            result[f"{name}_onnx"] = median_ms(lambda: session.run(None, feed), repeats)
    frames = [np.random.default_rng(k).integers(0, 256, (h, w, 3), dtype=np.uint8) for k in range(3)]
    result["hsv"] = median_ms(lambda: [RED_GLOVE_BAND.mask(f) for f in frames], repeats)
    result["crop"] = 0.0
    if crop is not None:
        cutter = HandCrop.from_dict(crop)
        full = [np.random.default_rng(k).integers(0, 256, (480, 640, 3), dtype=np.uint8) for k in range(3)]
        hand = np.zeros((h, w), bool)
        hand[h // 3:2 * h // 3, w // 3:w // 2] = True  # about a hand's share of the view
        # as the policy cuts: the mask at the segmenter's size, scaled up inside the cut
        result["crop"] = median_ms(lambda: [cutter.cut_upscaled(f, hand) for f in full], repeats)
    return result


def rendered_views() -> dict[str, np.ndarray]:
    """Three 640x480 views of one rendered operator-hand sample (a real hand to segment and cut, not noise)."""
    import cv2

    from theta_sim.dataset.labels import load_labels
    from theta_sim.dataset.render_job import RenderSpec, render_dataset, software_versions
    from theta_sim.gestures import GESTURE_CSV
    from theta_sim.render.randomization import RandomizationConfig

    with tempfile.TemporaryDirectory() as scratch:
        table = "\n".join(GESTURE_CSV.read_text().splitlines()[:2]) + "\n"
        spec = RenderSpec(gesture_table=table, per_gesture=1, random_count=0, seed=5, width=640, height=480,
                          settle_s=0.0, randomization=RandomizationConfig.for_hand("operator").to_dict(),
                          software=software_versions())
        render_dataset(Path(scratch), spec, progress=False)
        record = load_labels(Path(scratch)).records[0]
        return {name: cv2.cvtColor(cv2.imread(str(Path(scratch) / relative)), cv2.COLOR_BGR2RGB)
                for name, relative in zip(("front", "left", "right"), record.views)}


def end_to_end_hz(repeats: int) -> tuple[float, list[int]]:
    frames = rendered_views()
    policy = Policy(DEFAULT_POLICY, threads=THREADS)
    return 1000 / median_ms(lambda: policy.predict(frames), repeats), policy.meta["image_size"]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--repeats", type=int, default=20, help="runs per measurement (median)")
    parser.add_argument("--out", type=Path, default=BENCHMARKS_MD, help="markdown file to update")
    args = parser.parse_args()
    meta = Policy(DEFAULT_POLICY).meta
    size, crop = tuple(meta["image_size"]), meta.get("crop")
    members = len(meta["classifier"].get("ensemble", {}).get("members", [None]))
    shipped = (size, (crop["size"],) * 2 if crop else size, meta["classifier"]["width_mult"], members,
               meta["segmenter"]["arch"], crop)
    configurations = {"shipped": shipped}
    for other in ("lraspp", "lraspp-small"):  # the other light segmenter under the shipped classifier, to compare
        if other != shipped[4]:
            configurations[f"shipped classifier, {other} segmenter"] = (*shipped[:4], other, crop)
    configurations["paper-faithful"] = ((224, 224), (224, 224), 1.0, 1, "deeplabv3", None)
    rows, speedups = [], {}
    for label, (size, classifier_size, width, members, segmenter, crop) in configurations.items():
        t = stage_latencies(size, classifier_size, width, members, segmenter, crop, args.repeats)
        torch_total = t["segmenter_torch"] + t["hsv"] + t["crop"] + t["classifier_torch"]
        onnx_total = t["segmenter_onnx"] + t["hsv"] + t["crop"] + t["classifier_onnx"]
        models_torch, models_onnx = t["segmenter_torch"] + t["classifier_torch"], t["segmenter_onnx"] + t["classifier_onnx"]
        speedups[label] = (torch_total / onnx_total, models_torch / models_onnx)
        cut = f", hand crop {classifier_size[0]}x{classifier_size[1]}" if crop else ""
        classifier_words = f"MobileNetV2 x{width:g}" if members == 1 else f"mean of {members} MobileNetV2 x{width:g}"
        rows.append(f"| {label}: {size[0]}x{size[1]}{cut}, {classifier_words}, {segmenter} | "
                    f"{t['segmenter_torch']:.1f} | {t['segmenter_onnx']:.1f} | {t['hsv']:.2f} | {t['crop']:.2f} | "
                    f"{t['classifier_torch']:.1f} | {t['classifier_onnx']:.1f} | {1000 / torch_total:.1f} | "
                    f"{1000 / onnx_total:.1f} | {torch_total / onnx_total:.1f} | {models_torch / models_onnx:.1f} |")
    hz, policy_size = end_to_end_hz(args.repeats)
    verdict = "met" if hz >= 30 else "**not met**"
    stages, networks = speedups["shipped"]
    onnx_verdict = "met" if stages >= 4 else "**not met**"
    body = f"""## Perception: latency at batch 1, {THREADS} CPU threads

{machine_line(("torch", "torchvision", "onnxruntime", "numpy", "opencv-python-headless"))}

Median of {args.repeats} runs per stage, milliseconds. Segmentation: the three views as one batch of 3; HSV: the
band on three views; crop: three 640x480 views cut around a hand-sized mask; classifier: one 9-channel stack. Rates
(Hz) are of the stages summed; "ONNX speed-up" is torch over ONNX for those sums (HSV and crop, numpy and OpenCV,
count in both), "networks alone" for the segmenter and classifier only.

| configuration | segment, torch | segment, ONNX | HSV | crop | classify, torch | classify, ONNX | torch Hz | ONNX Hz | ONNX speed-up | networks alone |
|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|
{chr(10).join(rows)}

End to end, the shipped policy `{DEFAULT_POLICY}` (`Policy.predict`: three rendered 640x480 views of the operator hand
resized to
{policy_size[0]}x{policy_size[1]}, segmented, masked, cut around the hand where the policy crops, stacked, classified,
expected angles): **{hz:.1f} Hz**; target
30 Hz: {verdict}. ONNX over torch eager, shipped configuration: {stages:.1f}x for the stages summed ({networks:.1f}x for
the networks alone); target 4x: {onnx_verdict}.
"""
    print(f"wrote {write_section('perception', body, args.out)}")


if __name__ == "__main__":
    main()
