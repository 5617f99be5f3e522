"""Would int8 make the shipped segmenter faster? onnxruntime's static quantisation of the shipped policy's segmenter
against the float model it ships, on 2 CPU threads: latency of the three views as one batch, and the masks.

The segmenter is most of the ONNX path's time (docs/benchmarks.md, perception), so it is where a faster ONNX path
would have to come from. Both int8 layouts onnxruntime writes are measured: QDQ (quantise / dequantise pairs around
float operators, fused by the runtime) and QOperator (integer operators), weights int8 per output channel,
activations uint8 calibrated on rendered operator-hand views (min-max ranges, onnxruntime's default; `theta-sim
quantize` defaults to percentile ranges, which kept the masks closer on the selection set).
Masks: the share of pixels on which the int8 mask agrees with the float one, and each model's IoU against the
render's ground truth, on views never used to calibrate. Whether int8 convolutions beat float ones depends on
the CPU (integer dot-product instructions such as AVX-VNNI); the machine line names it, and the flags this
script found are printed with the table.
Run: ``.venv/bin/python benchmarks/segmenter_int8.py``; writes its section of docs/benchmarks.md.
"""

from __future__ import annotations

import argparse
import re
import statistics
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

import numpy as np  # noqa: E402
from perception_speed import THREADS  # noqa: E402
from report import BENCHMARKS_MD, machine_line, write_section  # noqa: E402

from theta_sim.perception.policy import DEFAULT_POLICY, HandSegmenter, Policy  # noqa: E402
from theta_sim.perception.quantize import quantize_network  # noqa: E402
from theta_sim.twin.cameras import CAMERA_NAMES  # noqa: E402

LAYOUTS = ("QDQ", "QOperator")


def rendered_samples(count: int, seed: int, folder: Path) -> list[tuple[list[np.ndarray], list[np.ndarray]]]:
    """``count`` random operator-hand poses at 320x240 (the training renders' size): per sample the three RGB views
    and their ground-truth masks, in CAMERA_NAMES order."""
    import cv2

    from theta_sim.dataset.labels import load_labels
    from theta_sim.dataset.render_job import RenderSpec, render_dataset, software_versions
    from theta_sim.render.randomization import RandomizationConfig

    spec = RenderSpec(gesture_table="", per_gesture=0, random_count=count, seed=seed, width=320, height=240,
                      settle_s=0.0, randomization=RandomizationConfig.for_hand("operator").to_dict(),
                      software=software_versions())
    render_dataset(folder, spec, progress=False)
    samples = []
    for record in load_labels(folder).records:
        views = [cv2.cvtColor(cv2.imread(str(folder / v)), cv2.COLOR_BGR2RGB) for v in record.views]
        masks = [cv2.imread(str(folder / m), cv2.IMREAD_GRAYSCALE) > 127 for m in record.masks]
        samples.append((views, masks))
    return samples


def iou(masks: list[np.ndarray], truths: list[np.ndarray]) -> float:
    both = sum(int((m & t).sum()) for m, t in zip(masks, truths))
    either = sum(int((m | t).sum()) for m, t in zip(masks, truths))
    return both / max(either, 1)


def interleaved_ms(calls: dict[str, Callable[[], object]], rounds: int) -> dict[str, list[float]]:
    """Each call's times in milliseconds, one per round; every round times each call once, in turn, starting one
    further along each round so that no call always runs first."""
    for call in calls.values():
        call()  # warm-up: first calls allocate
    names = list(calls)
    times = {name: [] for name in names}
    for round_index in range(rounds):
        shift = round_index % len(names)
        for name in names[shift:] + names[:shift]:
            start = time.perf_counter()
            calls[name]()
            times[name].append((time.perf_counter() - start) * 1000)
    return times


def cpu_flags() -> str:
    try:
        text = Path("/proc/cpuinfo").read_text()
    except OSError:
        return "unknown"
    flags = set(re.search(r"^flags\s*:\s*(.+)$", text, re.MULTILINE).group(1).split())
    wanted = ("avx2", "avx512f", "avx512_vnni", "avx_vnni", "amx_int8")
    return ", ".join(f"{f} {'yes' if f in flags else 'no'}" for f in wanted)


def main() -> None:
    import cv2

    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--repeats", type=int, default=60, help="rounds, each timing every model once (median)")
    parser.add_argument("--samples", type=int, default=24, help="rendered samples; half calibrate, half are scored")
    parser.add_argument("--out", type=Path, default=BENCHMARKS_MD, help="markdown file to update")
    args = parser.parse_args()
    if args.repeats < 1:
        parser.error("--repeats must be at least 1")
    if args.samples < 2:
        parser.error("--samples must be at least 2 (half calibrate, half are scored)")
    policy = Policy(DEFAULT_POLICY, threads=THREADS)
    source = policy.folder / policy.meta["files"]["segmenter"]
    float_segmenter = policy.segmenter
    with tempfile.TemporaryDirectory() as scratch:
        scratch = Path(scratch)
        samples = rendered_samples(args.samples, seed=4242, folder=scratch / "renders")
        half = len(samples) // 2
        calibration = [float_segmenter.network_input([float_segmenter.resize(v) for v in views])
                       for views, _ in samples[:half]]
        scored = samples[half:]
        truths = [cv2.resize(m.astype(np.uint8), (float_segmenter.width, float_segmenter.height),
                             interpolation=cv2.INTER_NEAREST).astype(bool) for _, masks in scored for m in masks]
        float_masks = [m for views, _ in scored for m in float_segmenter.segment_views(dict(zip(CAMERA_NAMES,
                                                                                               views)))[2]]
        batch = calibration[0]
        sessions = {"float32": float_segmenter}
        for layout in LAYOUTS:
            path = scratch / f"segmenter-{layout}.onnx"
            quantize_network(source, path, "image", feeds=calibration, calibration="minmax", layout=layout)
            sessions[layout] = HandSegmenter(path, (float_segmenter.width, float_segmenter.height), None, THREADS)
        times = interleaved_ms({name: (lambda s=seg: s.session.run(None, {"image": batch}))
                                for name, seg in sessions.items()}, args.repeats)
        baseline = statistics.median(times["float32"])
        rows = [f"| float32, as shipped (baseline) | {baseline:.1f} | 1.00 | 1.000 | {iou(float_masks, truths):.3f} |"]
        for layout in LAYOUTS:
            masks = [m for views, _ in scored for m in sessions[layout].segment_views(dict(zip(CAMERA_NAMES,
                                                                                              views)))[2]]
            agree = np.mean([np.mean(a == b) for a, b in zip(masks, float_masks)])
            # the ratio within each round, so that the machine's drift between rounds cancels
            speedup = statistics.median(f / q for f, q in zip(times["float32"], times[layout]))
            rows.append(f"| int8, {layout} | {statistics.median(times[layout]):.1f} | {speedup:.2f} | {agree:.3f} | "
                        f"{iou(masks, truths):.3f} |")
    body = f"""## Segmenter in int8: onnxruntime static quantisation of `{DEFAULT_POLICY}`'s segmenter

{machine_line(("onnxruntime", "onnx", "numpy"))}; CPU flags: {cpu_flags()}

Three {float_segmenter.width}x{float_segmenter.height} views as one batch, {THREADS} threads, the policy's session
options; median of {args.repeats} rounds, milliseconds; each round runs every model once, in turn (a
different one first each round), so that a machine whose speed drifts slows them alike. Calibration (min-max
ranges): {half} rendered random operator-hand poses (3 views each); masks scored on {len(scored)} others
({3 * len(scored)} views), thresholded and cleaned as the policy does. Speed-up is the median over rounds of float over int8 in the same round (above 1: int8 is
faster).

| segmenter | ms, 3 views | speed-up | pixels agreeing with float | IoU against the truth |
|---|---:|---:|---:|---:|
{chr(10).join(rows)}
"""
    print(body)
    print(f"wrote {write_section('segmenter-int8', body, args.out)}")


if __name__ == "__main__":
    main()
