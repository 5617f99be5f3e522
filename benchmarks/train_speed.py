"""How fast does a policy train on this CPU? One training step of the shipped recipes (the loss, its backward pass
and Adam's update, as theta_sim.perception.train runs them) with the model and batch laid out channels-first (NCHW,
PyTorch's default) and channels-last (NHWC, what training uses), on 2 CPU threads.

The steps are the shipped policy's latest (policies/theta-crop/MODEL_CARD.md): the classifier on batches of 32
128x128 hand crops, MobileNetV2 x1.4, with two-hot targets, the expected-angle loss and augmentation; the segmenter
(LR-ASPP, MobileNetV3-Large) on batches of 16 samples, 48 views at 192x144. The inputs are random: a convolution
costs the same whatever the pixels. Each round times every layout once, in turn, starting with a different one
each round; the speed-up is the median of the per-round ratios, as this host's speed drifts within a run.
Run: ``.venv/bin/python benchmarks/train_speed.py``; writes its section of docs/benchmarks.md.
"""

from __future__ import annotations

import argparse
import statistics
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

import numpy as np  # noqa: E402
import torch  # noqa: E402
from perception_speed import THREADS  # noqa: E402
from report import BENCHMARKS_MD, machine_line, write_section  # noqa: E402
from segmenter_int8 import interleaved_ms  # noqa: E402

from theta_sim.joints import angle_to_bin  # noqa: E402
from theta_sim.operator.layout import KEYPOINT_NAMES  # noqa: E402
from theta_sim.perception import train  # noqa: E402
from theta_sim.perception.losses import inverse_frequency_weights  # noqa: E402

LAYOUTS = {"channels-first (NCHW)": torch.contiguous_format, "channels-last (NHWC)": torch.channels_last}
# the shipped recipes (MODEL_CARD.md's commands) and their training samples per epoch (nine in ten of the roots)
RECIPES = {
    "classifier": (train.TrainConfig(model="classifier", batch=32, width_mult=1.4, crop_size=128, angle_loss=1.0,
                                      augment=True, schedule="cosine", bin_targets="two-hot"),
                   36_000),
    "segmenter": (train.TrainConfig(model="segmenter", size=(192, 144), batch=16, schedule="cosine"), 18_000),
}


def training_step(config: train.TrainConfig, layout: torch.memory_format, seed: int = 0):
    """A callable doing one training step of ``config`` on random data, with model and batch in ``layout``."""
    rng = np.random.default_rng(seed)
    n = config.batch
    if config.model == "classifier":
        side = config.crop_size
        views = rng.integers(0, 256, (n, 9, side, side), dtype=np.uint8)
        masks = None
        points = torch.from_numpy(rng.uniform(0, side, (n, 3, len(KEYPOINT_NAMES), 2)).astype(np.float32))
    else:
        width, height = config.size
        views = rng.integers(0, 256, (n, 9, height, width), dtype=np.uint8)
        masks = rng.integers(0, 2, (n, 3, height, width), dtype=np.uint8)
        points = None
    angles = rng.uniform(90, 180, (n, 15)).astype(np.float32)
    bins = torch.from_numpy(angle_to_bin(angles)).long()
    weights = inverse_frequency_weights(bins)
    torch.manual_seed(seed)
    model = train.build_model(config).to(memory_format=layout).train()
    optimiser = torch.optim.Adam(model.parameters(), lr=config.lr)
    generator = torch.Generator().manual_seed(seed)
    chosen = np.arange(n)

    def step() -> None:
        train.MEMORY_FORMAT = layout  # the batches' layout, as train() lays them out
        loss = train._loss(model, config, views, masks, bins, torch.from_numpy(angles), None, points, weights,
                           chosen, generator)
        optimiser.zero_grad()
        loss.backward()
        optimiser.step()

    return step


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--rounds", type=int, default=15, help="timing rounds per model (default 15)")
    parser.add_argument("--out", type=Path, default=BENCHMARKS_MD, help="the Markdown file to update")
    args = parser.parse_args()
    torch.set_num_threads(THREADS)
    shipped = train.MEMORY_FORMAT
    rows = []
    try:
        for model, (config, samples) in RECIPES.items():
            times = interleaved_ms({name: training_step(config, layout) for name, layout in LAYOUTS.items()},
                                   args.rounds)
            first, last = (times[name] for name in LAYOUTS)
            ratio = statistics.median(a / b for a, b in zip(first, last))
            steps = -(-samples // config.batch)
            rows.append((model, config, samples, statistics.median(first), statistics.median(last), ratio, steps))
            print(f"{model}: NCHW {statistics.median(first):.0f} ms, NHWC {statistics.median(last):.0f} ms, "
                  f"{ratio:.2f}x", flush=True)
    finally:
        train.MEMORY_FORMAT = shipped
    body = [
        f"## Training: one step of the shipped recipes, {THREADS} CPU threads",
        "",
        machine_line(("torch", "torchvision", "numpy")),
        "",
        f"Median of {args.rounds} rounds, milliseconds per step (loss, backward pass, Adam's update; random "
        "inputs);\neach round times both layouts in turn. The speed-up is the median of the per-round ratios. "
        "An epoch:\nthe shipped policy's training samples per epoch (nine in ten of its roots) at that median, "
        "without the\nvalidation pass.",
        "",
        "| model | batch | channels-first (NCHW) ms | channels-last (NHWC) ms | speed-up | epoch, NCHW (min) "
        "| epoch, NHWC (min) |",
        "|---|---|---:|---:|---:|---:|---:|",
    ]
    for model, config, samples, first, last, ratio, steps in rows:
        shape = f"{config.crop_size}x{config.crop_size} crops" if model == "classifier" else \
            f"{3 * config.batch} views at {config.size[0]}x{config.size[1]}"
        body.append(f"| {model} | {config.batch} samples, {shape} | {first:.0f} | {last:.0f} | {ratio:.2f}x "
                    f"| {first * steps / 60_000:.1f} | {last * steps / 60_000:.1f} |")
    body += ["", f"Training uses channels-last (`theta_sim.perception.train.MEMORY_FORMAT`); epochs of "
             f"{RECIPES['classifier'][1]:,} classifier and\n{RECIPES['segmenter'][1]:,} segmenter samples."]
    path = write_section("training", "\n".join(body) + "\n", args.out)
    print(f"wrote {path}")


if __name__ == "__main__":
    main()
