"""Join the outputs of ``theta-sim render --shard I/N`` runs (on one machine or many) into one dataset."""

from __future__ import annotations

import json
import os
import shutil
from collections.abc import Sequence
from pathlib import Path

from theta_sim.dataset.labels import load_labels
from theta_sim.dataset.layout import GESTURES_CSV
from theta_sim.dataset.render_job import JOB_JSON, SHARD_DIR, RenderSpec, finalize, plan_for, shard_csv, shard_ranges
from theta_sim.errors import ThetaSimError
from theta_sim.files import write_atomic


def _read_job(directory: Path) -> str:
    path = directory / JOB_JSON
    if not path.is_file():
        raise ThetaSimError(f"{directory} is not a render output: it has no {JOB_JSON}")
    return path.read_text()


def _copy(source: Path, target: Path) -> None:
    """Hard-link where the file system allows (a million images need no second copy), else copy."""
    if target.exists():
        return
    target.parent.mkdir(parents=True, exist_ok=True)
    tmp = target.with_name(f".{target.name}.{os.getpid()}.tmp")
    try:
        os.link(source, tmp)
    except OSError:
        shutil.copyfile(source, tmp)
    os.replace(tmp, target)


def merge_datasets(out: Path, sources: Sequence[Path]) -> int:
    """Collect every finished shard of ``sources`` into ``out`` and write its labels and manifest.

    All sources must come from the same job (identical job.json). Returns the number of samples; raises
    ThetaSimError naming the missing shards when the sources (with what ``out`` already holds) do not cover the
    whole plan, before anything is written.
    """
    if not sources:
        raise ThetaSimError("give at least one render output to merge")
    jobs = {source: _read_job(source) for source in sources}
    hands = {source: json.loads(text).get("hand", "operator") for source, text in jobs.items()}
    if len(set(hands.values())) > 1:
        listing = ", ".join(f"{source} ({hand})" for source, hand in hands.items())
        raise ThetaSimError(f"these outputs show different hands and cannot be one dataset: {listing}; merge the "
                            f"operator and DexHand renders separately")
    if len(set(jobs.values())) != 1:
        raise ThetaSimError(f"these outputs come from different render jobs: {', '.join(map(str, sources))}")
    job_text = next(iter(jobs.values()))
    if (out / JOB_JSON).exists():
        if _read_job(out) != job_text:
            raise ThetaSimError(f"{out} holds a different render job")
    elif out.exists() and any(out.iterdir()):
        raise ThetaSimError(f"{out} is not empty and holds no render job; merge into a new or empty folder")
    spec = RenderSpec(**json.loads(job_text))
    plan = plan_for(sources[0], spec)
    shards = range(len(shard_ranges(len(plan))))
    missing = [k for k in shards if not any(shard_csv(folder, k).exists() for folder in (*sources, out))]
    if missing:
        raise ThetaSimError(f"{len(missing)} of {len(shards)} shards are in none of the parts (missing: "
                            f"{_ranges(missing)}); render them with the same arguments and --shard, then merge "
                            f"again (nothing was written)")
    write_atomic(out / JOB_JSON, job_text.encode())
    _copy_if_new(sources[0] / GESTURES_CSV, out / GESTURES_CSV)
    for source in sources:
        if source.resolve() == out.resolve():
            continue
        for csv_path in sorted((source / SHARD_DIR).glob("shard-[0-9][0-9][0-9][0-9][0-9].csv")):
            for record in load_labels(source, csv_path).records:
                for relative in (*record.views, *record.masks):
                    if relative:
                        _copy(source / relative, out / relative)
            _copy(csv_path.with_suffix(".jsonl"), out / SHARD_DIR / csv_path.with_suffix(".jsonl").name)
            keypoints = csv_path.with_suffix(".keypoints.csv")
            if keypoints.exists():
                _copy(keypoints, out / SHARD_DIR / keypoints.name)
            _copy(csv_path, out / SHARD_DIR / csv_path.name)  # last, as in a render: marks the shard present
    missing = [k for k in shards if not shard_csv(out, k).exists()]
    if missing:  # a part's shard CSV vanished while merging
        raise ThetaSimError(f"shards missing after the merge: {_ranges(missing)}; merge again")
    finalize(out, spec, plan)
    return len(plan)


def _copy_if_new(source: Path, target: Path) -> None:
    if source.exists():
        _copy(source, target)


def _ranges(numbers: list[int]) -> str:
    """[0, 1, 2, 5, 7, 8] -> '0-2, 5, 7-8': a thousand missing shards stay one readable line."""
    spans, start = [], numbers[0]
    for previous, number in zip(numbers, [*numbers[1:], None]):
        if number != previous + 1:
            spans.append(f"{start}" if start == previous else f"{start}-{previous}")
            start = number
    return ", ".join(spans)
