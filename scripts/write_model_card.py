"""Evaluate a policy on held-out renders and write its MODEL_CARD.md (and the metrics into policy.json).

Usage: .venv/bin/python scripts/write_model_card.py POLICY_DIR --commands SCRIPT --heldout NAME=DIR [NAME=DIR ...]
    [--notes NOTES.md] [--history WHERE]
The card gives the commands that rendered the training data and trained the policy (SCRIPT, as run), how long
training took and where it ended (from the policy folder's metrics-classifier.json and metrics-segmenter.json), and
what the policy scored on each held-out set, computed here.
"""

from __future__ import annotations

import argparse
import json
import platform
import sys
from pathlib import Path

import theta_sim  # noqa: F401
from theta_sim.errors import ThetaSimError, exit_status
from theta_sim.files import write_atomic
from theta_sim.perception.evaluate import confusion_png, evaluate
from theta_sim.perception.policy import POLICY_JSON, Policy

PAPER = {"accuracy": 0.9718, "precision": 0.8906, "recall": 0.9872, "f1": 0.9274}


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("policy", type=Path)
    parser.add_argument("--heldout", nargs="+", required=True, metavar="NAME=DIR")
    parser.add_argument("--commands", type=Path, required=True, help="the shell script that rendered and trained")
    parser.add_argument("--notes", type=Path, help="markdown appended as the card's last sections (what the numbers "
                        "mean, what is left)")
    parser.add_argument("--history", default="the sections below", help="where the card's reader finds how the "
                        "versions a network was trained on from were made (default: %(default)s)")
    args = parser.parse_args()
    return exit_status(write_card, args, prog=Path(__file__).name)


def write_card(args: argparse.Namespace) -> None:
    policy = Policy(args.policy)
    heldout = [item.split("=", 1) for item in args.heldout]
    if any(len(pair) != 2 or not all(pair) for pair in heldout):
        raise ThetaSimError(f"--heldout takes NAME=DIR pairs, got {' '.join(args.heldout)}")
    missing = [f"metrics-{m}.json" for m in ("classifier", "segmenter")
               if not (args.policy / f"metrics-{m}.json").is_file()]
    if missing:
        raise ThetaSimError(f"{args.policy} has no {' or '.join(missing)}: copy it in from the folder that trained "
                            f"that model (theta-sim train writes it beside the checkpoint)")
    results = {}
    for name, folder in heldout:
        metrics, matrix = evaluate(policy, Path(folder), progress=False)
        confusion_png(matrix, args.policy / f"confusion-{name}.png")
        job = json.loads((Path(folder) / "job.json").read_text())
        results[name] = {"metrics": metrics, "seed": job["seed"], "samples": metrics["n_samples"]}
    history = {m: json.loads((args.policy / f"metrics-{m}.json").read_text()) for m in ("classifier", "segmenter")}
    meta = dict(policy.meta)
    meta["card"] = {name: {k: r["metrics"][k] for k in ("n_samples", "accuracy", "precision", "recall", "f1",
                                                          "mae_deg")} for name, r in results.items()}
    write_atomic(args.policy / POLICY_JSON, (json.dumps(meta, indent=2) + "\n").encode())
    rows = "\n".join(f"| {name} (seed {r['seed']}, {r['samples']} samples) | {r['metrics']['accuracy']:.4f} | "
                     f"{r['metrics']['precision']:.4f} | {r['metrics']['recall']:.4f} | {r['metrics']['f1']:.4f} | "
                     f"{r['metrics']['mae_deg']:.2f} |" for name, r in results.items())
    train_seconds = {m: sum(e["seconds"] for e in h) for m, h in history.items()}
    crop = meta.get("crop")
    size = f"{meta['image_size'][0]}x{meta['image_size'][1]}"
    inputs = (f"segmenter input {size} (each 640x480-framed view resized);\n  the classifier sees each view cut "
              f"to a {crop['size']}x{crop['size']} square around its segmented hand\n  (box {crop['margin']} x the "
              f"hand's extent, cut at the view's own resolution)") if crop else \
        f"input {size} (each 640x480-framed view resized)"
    if meta["classifier"].get("trained_on") != "segmenter masks":
        masks = "with ground-truth masks"
    elif "crop_masks_from" in meta["classifier"]:  # scripts/swap_segmenter.py put another segmenter in
        masks = f"with the masks of the {meta['classifier']['crop_masks_from']['arch']} segmenter it learned from"
    else:
        masks = "with the segmenter's own masks, as at inference"
    notes = "\n" + args.notes.read_text().strip() + "\n" if args.notes else ""
    fusion = {"views": "one 3-channel network shared by the three views, their pooled features joined (fusion "
                       "\"views\")",
              "stem": "9 channels, a first convolution and block of its own for each view (fusion \"stem\")"
              }.get(meta["classifier"].get("fusion"), "9 channels")
    last = {m: h[-1] for m, h in history.items()}
    # train --init-from: these epochs came on top of the starting policy's own
    started_from = {m: meta[m].get("started_from") for m in ("classifier", "segmenter")}
    went_on = {m: f", going on from the policy {policy}" if policy else "" for m, policy in started_from.items()}
    classifier_words = f"MobileNetV2 x{meta['classifier']['width_mult']}"
    export_words = f"classifier\n  {meta['classifier'].get('onnx_vs_torch_max_abs', 0):.2g}"
    member_note = ""
    ensemble = meta["classifier"].get("ensemble")
    averaged = meta["classifier"].get("averaged_from")
    if ensemble:  # theta-sim ensemble: each member's lineage is kept in policy.json
        lineages = ensemble["members"]
    elif averaged:  # theta-sim ensemble --average-weights (older averages kept only the names)
        lineages = meta["classifier"].get("members", [{"name": name} for name in averaged])
    if ensemble or averaged:  # the curves and metrics copied in are the first member's
        named = [m["name"] if m["name"] != meta["name"] else f"an earlier version of {meta['name']}"
                 for m in lineages]
        first = lineages[0]
        went_on["classifier"] = f" of its first member, {named[0]}" + (
            f", going on from the policy {first['started_from']}" if first.get("started_from") else "")
        member_note = " (its first member's)"
    if ensemble:
        classifier_words = (f"the mean of {len(named)} MobileNetV2 x{meta['classifier']['width_mult']}\n"
                            f"  classifiers' bin logits ({'; '.join(named)})")
        export_words = ("classifiers\n  " + ", ".join(f"{n} {m.get('onnx_vs_torch_max_abs', 0):.2g}"
                                                    for n, m in zip(named, lineages))
                        + f"\n  (their mean, one graph, against the members run alone: "
                          f"{ensemble['vs_members_max_abs']:.2g})")
    elif averaged:
        classifier_words = (f"MobileNetV2 x{meta['classifier']['width_mult']} whose weights are the\n"
                            f"  element-wise mean of {len(named)} classifiers' ({'; '.join(named)})")
    # the card's notes tell how the starting policy was made, from scratch or itself trained on from another
    # a policy trained on from another (a candidate's folder, say) names it as the commands below do
    source = {m: f"an earlier version of the policy {policy}'s {m}" if policy == meta["name"] else
              f"the {m} of the policy {policy} (made by the commands below)" for m, policy in started_from.items()}
    lineage = "".join(f"\nIts {m} was trained on from {source[m]}\n(how each "
                      f"version was made: {args.history})." for m, policy in started_from.items() if policy)
    if ensemble or averaged:
        how = (" is an ensemble (`theta-sim ensemble`) of" if ensemble else "'s weights are the element-wise mean "
               "(`theta-sim ensemble --average-weights`) of those of")
        lineage += (f"\nIts classifier{how}\n" + ";\n".join(
            n + (f", trained on from the policy {m['started_from']}" if m.get("started_from") else "")
            + (f", taught by the policy {m['taught_by']}" if m.get("taught_by") else "")
            + (f", itself the mean of the weights of {', '.join(m['averaged_from'])}" if m.get("averaged_from") else "")
            for n, m in zip(named, lineages)) + f"\n(how each version was made: {args.history}).")
    if meta["classifier"].get("taught_by"):  # theta-sim train --teacher
        teacher, share = meta["classifier"]["taught_by"], meta["classifier"]["distill"]
        lineage += (f"\nIts classifier learned in part from the classifier of the policy {teacher} (distillation: "
                    f"a share\n{share} of its bin loss, `theta-sim train --teacher`).")
    wall_time = {m: f"{train_seconds[m] / 60:.1f} min ({len(h)} epoch{'s' if len(h) > 1 else ''}{went_on[m]})"
                 for m, h in history.items()}
    card = f"""# Model card: {meta['name']}

THETA's perception pipeline trained from scratch on synthetic renders of theta-sim's operator hand (no pretrained
weights: none can be downloaded on the machine that trained it).{lineage}

- Segmenter: {meta['segmenter']['arch']}, classifier: {classifier_words}, {fusion},
  15 x 10 bins; {inputs}; HSV filter: {'none' if meta['hsv_band'] is None else meta['hsv_band']}; softmax temperature {meta['temperature']}.
- ONNX against torch on random inputs, largest difference in logits: {export_words}, segmenter {meta['segmenter']['onnx_vs_torch_max_abs']:.2g}.

## How it was made

```bash
{args.commands.read_text().strip()}
```

Machine: {platform.processor() or platform.machine()}, 2 CPU cores, no GPU. Training wall time (epochs summed):
classifier {wall_time['classifier']},
segmenter {wall_time['segmenter']}. Last epoch on the validation split
(one sample in ten of the training roots): classifier{member_note} bin accuracy {last['classifier'].get('val_accuracy', 0):.3f},
MAE {last['classifier'].get('val_mae_deg', 0):.2f} deg ({masks}); segmenter IoU
{last['segmenter'].get('val_iou', 0):.3f}. Curves: `curves-classifier.png`, `curves-segmenter.png`.

## Held-out results

Rendered with seeds never used in training; the full pipeline (the policy's own segmentation, not ground-truth
masks). Metric definitions: docs/perception.md.

| set | accuracy | precision | recall | F1 | MAE (deg) |
|---|---:|---:|---:|---:|---:|
{rows}
| the paper's test set (Sec. IV) | {PAPER['accuracy']:.4f} | {PAPER['precision']:.4f} | {PAPER['recall']:.4f} | {PAPER['f1']:.4f} | - |

Confusion matrices: `confusion-<set>.png`.
{notes}"""
    write_atomic(args.policy / "MODEL_CARD.md", card.encode())
    print(card)


if __name__ == "__main__":
    sys.exit(main())
