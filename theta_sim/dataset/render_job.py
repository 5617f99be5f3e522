"""Render a synthetic dataset: deterministic shards, any number of worker processes, resumable after any kill.

Output (layout in theta_sim.dataset.layout and docs/dataset.md), plus the job's own bookkeeping:

    DIR/job.json                 the job definition; a re-run must match it (then it resumes)
    DIR/shards/shard-NNNNN.csv   the label rows of a finished shard: its presence marks the shard done
    DIR/shards/shard-NNNNN.jsonl what each sample of the shard was rendered with (command, labels, pose, appearance)
    DIR/shards/shard-NNNNN.keypoints.csv  the shard's keypoint rows (operator hand)

Every file is written under a temporary name and renamed (theta_sim.files), images before the shard's CSV, so a
kill at any moment leaves finished shards intact and an unfinished one to redo; stale temporary files are removed
on the next run. Shards are fixed by the plan, never by the worker count, so the bytes do not depend on it.
"""

from __future__ import annotations

import functools
import json
import multiprocessing
import os
import shutil
from concurrent.futures import ProcessPoolExecutor
from concurrent.futures.process import BrokenProcessPool
from collections.abc import Iterable, Sequence
from dataclasses import asdict, dataclass
from importlib import metadata
from pathlib import Path

import numpy as np
from tqdm import tqdm

import theta_sim
from theta_sim.dataset.layout import (
    GESTURES_CSV,
    KEYPOINTS_CSV,
    LABELS_CSV,
    MANIFEST_JSON,
    KeypointRow,
    LabelRow,
    image_paths,
    keypoints_text,
    labels_text,
    write_manifest,
)
from theta_sim.dataset.subjects import HAND_MATERIALS, DexHandSubject, OperatorSubject, check_hand
from theta_sim.dataset.poses import PlannedSample, appearance_rng, plan_samples
from theta_sim.errors import ThetaSimError
from theta_sim.files import write_atomic
from theta_sim.gestures import load_gestures
from theta_sim.render.sheets import encode_png
from theta_sim.twin.cameras import CAMERA_NAMES

JOB_JSON = "job.json"
SHARD_DIR = "shards"
PARTIAL_DIR = ".partial"  # temporary files of writes in progress; removed when a job (re)starts
PARAMS_JSONL = "render_params.jsonl"
SHARD_SIZE = 20  # samples per shard: small enough that a kill loses seconds, large enough to keep files few


@dataclass(frozen=True)
class RenderSpec:
    """Everything that decides the bytes of a dataset (and nothing that does not, such as the worker count)."""

    gesture_table: str  # the CSV text of the gestures sampled ("" when only random poses)
    per_gesture: int
    random_count: int
    seed: int
    width: int
    height: int
    settle_s: float
    randomization: dict  # RandomizationConfig fields, JSON-ready
    software: dict  # versions that shape the pixels: a resume or merge under other versions is refused
    hand: str = "operator"  # the hand the cameras see: the operator's (a person's) or the DexHand twin
    variation: dict | None = None  # OperatorVariation fields (operator only; None = the defaults)

    @property
    def variation_config(self):
        from theta_sim.operator.variation import OperatorVariation

        return OperatorVariation.from_dict(self.variation or {})

    def to_json(self) -> str:
        return json.dumps(asdict(self), indent=2, sort_keys=True) + "\n"


def shard_ranges(count: int) -> list[range]:
    return [range(start, min(start + SHARD_SIZE, count)) for start in range(0, count, SHARD_SIZE)]


def shard_csv(out: Path, shard: int) -> Path:
    return out / SHARD_DIR / f"shard-{shard:05d}.csv"


def shard_keypoints(out: Path, shard: int) -> Path:
    return out / SHARD_DIR / f"shard-{shard:05d}.keypoints.csv"


def software_versions() -> dict:
    import cv2

    return {"theta-sim": theta_sim.__version__, "mujoco": metadata.version("mujoco"), "numpy": np.__version__,
            "opencv": cv2.__version__}


def plan_for(out: Path, spec: RenderSpec) -> list[PlannedSample]:
    gestures = load_gestures(out / GESTURES_CSV) if spec.gesture_table else ()
    return plan_samples(gestures, spec.per_gesture, spec.random_count, spec.seed, spec.hand,
                        spec.variation_config.independent_ratio)


@functools.lru_cache(maxsize=2)
def _scene_model(hand: str):
    """The hand's scene compiled once per process: validation, the GL probe and the manifest only read from it."""
    from theta_sim.operator.hand import ASSET_DIR as OPERATOR_DIR
    from theta_sim.operator.mjcf import SCENE_FILES
    from theta_sim.twin.model import SCENE_XML, load_model

    return load_model(OPERATOR_DIR / SCENE_FILES["right"] if hand == "operator" else SCENE_XML)


def validate_spec(spec: RenderSpec) -> None:
    """Everything that can be wrong with a job, found before a single file is written."""
    if spec.per_gesture < 0 or spec.random_count < 0:
        raise ThetaSimError(f"sample counts must be >= 0 (per gesture {spec.per_gesture}, random {spec.random_count})")
    check_hand(spec.hand)
    if spec.hand != "operator" and spec.variation:
        raise ThetaSimError("hand variation (size, wrist, abduction) is for the operator hand; the DexHand is a robot")
    spec.variation_config  # noqa: B018  (validates the fields)
    if spec.seed < 0:
        raise ThetaSimError(f"--seed must be >= 0, got {spec.seed}")
    if not (spec.settle_s >= 0 and np.isfinite(spec.settle_s)):
        raise ThetaSimError(f"--settle must be a finite number of seconds >= 0, got {spec.settle_s}")
    if (spec.per_gesture if spec.gesture_table else 0) + spec.random_count == 0:
        raise ThetaSimError("nothing to render: give --random N and/or gestures with --per-gesture K >= 1")
    buffer = _scene_model(spec.hand).vis.global_
    if spec.width > buffer.offwidth or spec.height > buffer.offheight:
        raise ThetaSimError(f"--size {spec.width}x{spec.height} exceeds the scene's off-screen buffer "
                            f"{buffer.offwidth}x{buffer.offheight}")


def prepare(out: Path, spec: RenderSpec) -> list[PlannedSample]:
    """Create or re-open DIR for this job; refuse a DIR that holds a different job or other files."""
    validate_spec(spec)
    if out.exists() and not out.is_dir():
        raise ThetaSimError(f"--out {out} is a file, not a folder")
    job_path = out / JOB_JSON
    if job_path.exists():
        if job_path.read_text() != spec.to_json():
            raise ThetaSimError(f"{out} holds a different render job ({job_path}); use a new --out, or repeat the "
                                f"arguments (and software versions) it was started with to resume it")
    elif out.exists() and any(out.iterdir()):
        raise ThetaSimError(f"{out} is not empty and holds no render job; choose a new or empty --out")
    shutil.rmtree(out / PARTIAL_DIR, ignore_errors=True)  # left by a killed run: never part of the dataset
    write_atomic(job_path, spec.to_json().encode())  # first: from here on the folder is this job's
    write_atomic(out / GESTURES_CSV, (spec.gesture_table or _empty_gesture_table()).encode())
    return plan_for(out, spec)


def _empty_gesture_table() -> str:
    from theta_sim.gestures import COLUMNS

    return ",".join(COLUMNS) + "\n"


class ShardRenderer:
    """One process's renderer: a subject (hand), a masked capture, a randomiser. Renders whole shards of the plan."""

    def __init__(self, out: Path, spec: RenderSpec) -> None:
        from theta_sim.render.capture import MaskedThreeViewCapture
        from theta_sim.render.randomization import BackgroundSource, RandomizationConfig, SceneRandomizer

        self.out, self.spec = out, spec
        self.plan = plan_for(out, spec)
        self.config = RandomizationConfig.from_dict(spec.randomization)
        gestures = load_gestures(out / GESTURES_CSV) if spec.gesture_table else ()
        self.subject = OperatorSubject(spec.seed, spec.variation or {}, gestures=gestures) \
            if spec.hand == "operator" else DexHandSubject(spec.settle_s)
        self.capture = MaskedThreeViewCapture(self.subject.model, spec.width, spec.height)
        self.randomizer = SceneRandomizer(self.subject.model, HAND_MATERIALS[spec.hand])
        self.backgrounds = BackgroundSource(self.config)
        if spec.hand == "operator":
            from theta_sim.operator.keypoints import keypoint_bodies

            self._keypoint_bodies = keypoint_bodies(self.subject.model)

    def render_shard(self, shard: int, on_sample=None) -> int:
        rows, params, keypoints = [], [], []
        for index in shard_ranges(len(self.plan))[shard]:
            row, record, keypoint_row = self.render_sample(self.plan[index])
            rows.append(row)
            params.append(json.dumps(record, sort_keys=True))
            if keypoint_row is not None:
                keypoints.append(keypoint_row)
            if on_sample:
                on_sample()
        tmp = self.out / PARTIAL_DIR
        write_atomic(shard_csv(self.out, shard).with_suffix(".jsonl"), ("\n".join(params) + "\n").encode(), tmp)
        if keypoints:
            write_atomic(shard_keypoints(self.out, shard), keypoints_text(keypoints).encode(), tmp)
        os.sync()  # the shard's images reach the disk before the CSV that says they are there (power loss)
        write_atomic(shard_csv(self.out, shard), labels_text(rows).encode(), tmp)  # last: marks the shard done
        return len(rows)

    def render_sample(self, sample: PlannedSample) -> tuple[LabelRow, dict, KeypointRow | None]:
        from theta_sim.render.randomization import finish_image, sample_appearance

        appearance = sample_appearance(self.config, appearance_rng(self.spec.seed, sample.index))
        subject = self.subject
        subject.reset()  # the twin starts every sample from rest, so a sample does not depend on the one before
        self.randomizer.apply(appearance, subject.data)
        try:
            posed = subject.pose(sample)
            views = self.capture.capture(subject.data)
            keypoint_row = None if posed.keypoints_world is None else self._keypoint_row(sample, posed)
        finally:
            self.randomizer.restore(subject.data)
        reached = posed.labels
        view_paths, mask_paths = image_paths(sample.sample_id)
        for view_index, name in enumerate(CAMERA_NAMES):
            rgb, mask = views[name]
            finished = finish_image(rgb, mask, appearance, view_index, self.backgrounds)
            tmp = self.out / PARTIAL_DIR
            write_atomic(self.out / view_paths[view_index], encode_png(finished), tmp)
            write_atomic(self.out / mask_paths[view_index], encode_png(mask.astype(np.uint8) * 255), tmp)
        row = LabelRow(sample.sample_id, sample.gesture_id, sample.gesture_name, tuple(reached), view_paths,
                       mask_paths)
        # The command at full precision: where the thumb comes to rest on a finger, a thousandth of a degree more or
        # less can settle it a little elsewhere, and a replay of the record must find the same pose.
        record = {"sample_id": sample.sample_id, "command": [float(a) for a in sample.command],
                  "labels": [round(float(a), 3) for a in reached], "appearance": appearance, **posed.record}
        return row, record, keypoint_row

    def _keypoint_row(self, sample: PlannedSample, posed) -> KeypointRow:
        """The 21 keypoints in the rig frame and, per view, their pixels and visibility (computed while the
        randomised cameras are still in place)."""
        from theta_sim.operator.hand import RIG_CENTRE
        from theta_sim.operator.keypoints import project, visibility

        model, data = self.subject.model, self.subject.data
        views = []
        for name in CAMERA_NAMES:
            pixels, depth = project(posed.keypoints_world, model, data, name, self.spec.width, self.spec.height)
            seen = visibility(pixels, depth, self.capture.last_geom_ids[name], model.geom_bodyid,
                              self._keypoint_bodies)
            views.append(tuple((float(u), float(v), bool(s)) for (u, v), s in zip(pixels, seen)))
        points = posed.keypoints_world - RIG_CENTRE
        return KeypointRow(sample.sample_id, tuple(tuple(float(c) for c in p) for p in points), tuple(views))

    def close(self) -> None:
        self.capture.close()
        self.subject.close()


# -- worker processes: each has its own GL context, so they are separate processes (spawned, not forked) ---------
_WORKER: ShardRenderer | None = None


def _start_worker(out: Path, spec: RenderSpec, workers: int) -> None:
    global _WORKER
    # Mesa's software renderer (llvmpipe) already spreads one context over every core; W processes doing that
    # fight each other, so each gets its share of the cores (unless the user chose LP_NUM_THREADS).
    os.environ.setdefault("LP_NUM_THREADS", str(max(1, (os.cpu_count() or 1) // workers)))
    _WORKER = ShardRenderer(out, spec)


def _render_in_worker(shard: int) -> int:
    return _WORKER.render_shard(shard)


def render_dataset(out: Path, spec: RenderSpec, workers: int = 1, shard_of: tuple[int, int] = (0, 1),
                   progress: bool = True) -> bool:
    """Render the shards of this job that belong to ``shard_of`` = (I, N) and are not done yet.

    Returns True when the dataset is complete (labels.csv and manifest.json written), False when other shards
    (another ``--shard I/N`` run) are still missing.
    """
    if workers < 1:
        raise ThetaSimError(f"--workers must be >= 1, got {workers}")
    part, parts = shard_of
    plan = prepare(out, spec)
    shards = [k for k in range(len(shard_ranges(len(plan)))) if k % parts == part]
    pending = [k for k in shards if not shard_csv(out, k).exists()]
    total = sum(len(shard_ranges(len(plan))[k]) for k in pending)
    with tqdm(total=total, desc=f"rendering {out.name}", unit="sample", disable=not progress) as bar:
        if workers == 1 or len(pending) <= 1:
            renderer = ShardRenderer(out, spec) if pending else None
            try:
                for k in pending:
                    renderer.render_shard(k, on_sample=lambda: bar.update(1))
            finally:
                if renderer:
                    renderer.close()
        else:
            _probe_renderer(spec)  # a GL problem is one clear error here, not a traceback from every worker
            context = multiprocessing.get_context("spawn")
            try:
                with ProcessPoolExecutor(min(workers, len(pending)), mp_context=context, initializer=_start_worker,
                                         initargs=(out, spec, workers)) as pool:
                    for done in pool.map(_render_in_worker, pending):
                        bar.update(done)
            except BrokenProcessPool:
                raise ThetaSimError("a render worker died (killed, out of memory, or a crash in the GL driver); "
                                    "run the same command again to resume") from None
    return finalize(out, spec, plan)


def _probe_renderer(spec: RenderSpec) -> None:
    from theta_sim.render.views import make_renderer
    make_renderer(_scene_model(spec.hand), spec.width, spec.height).close()


def finalize(out: Path, spec: RenderSpec, plan: Sequence[PlannedSample]) -> bool:
    """Join the shards into labels.csv, render_params.jsonl and manifest.json, once every shard is there."""
    shards = range(len(shard_ranges(len(plan))))
    if not all(shard_csv(out, k).exists() for k in shards):
        return False
    header, *rows = _join_lines(shard_csv(out, k) for k in shards)
    write_atomic(out / LABELS_CSV, ("\n".join([header, *rows]) + "\n").encode())
    params = [line for k in shards for line in shard_csv(out, k).with_suffix(".jsonl").read_text().splitlines()]
    write_atomic(out / PARAMS_JSONL, ("\n".join(params) + "\n").encode())
    if spec.hand == "operator":
        header, *rows = _join_lines(shard_keypoints(out, k) for k in shards)
        write_atomic(out / KEYPOINTS_CSV, ("\n".join([header, *rows]) + "\n").encode())
    write_manifest(out / MANIFEST_JSON, manifest(spec, plan))
    try:  # the writes' scratch folder is not part of a finished dataset; left alone if anything is still in it
        (out / PARTIAL_DIR).rmdir()
    except OSError:
        pass
    return True


def _join_lines(paths: Iterable[Path]) -> list[str]:
    lines: list[str] = []
    for path in paths:
        header, *rows = path.read_text().splitlines()
        if not lines:
            lines.append(header)
        lines.extend(rows)
    return lines


LABEL_MEANING = {
    "operator": "interior degrees (180 = straight) measured from the operator hand's keypoints; equal to the posed "
                "angles (docs/dataset.md, keypoints)",
    "dexhand": "angles the twin reached after settle_s, interior degrees (180 = straight)",
}


def manifest(spec: RenderSpec, plan: Sequence[PlannedSample]) -> dict:
    model = _scene_model(spec.hand)
    gesture_samples = sum(1 for s in plan if s.gesture_id != 0)
    return {
        "generator": f"theta-sim {spec.software.get('theta-sim')}",
        "versions": spec.software,  # the versions the job was started (and is resumed only) with
        "seed": spec.seed,
        "hand": spec.hand,
        "arguments": {"per_gesture": spec.per_gesture, "random": spec.random_count, "settle_s": spec.settle_s},
        "image_size": [spec.width, spec.height],
        "cameras": list(CAMERA_NAMES),
        "counts": {"samples": len(plan), "gesture_samples": gesture_samples,
                   "random_samples": len(plan) - gesture_samples, "shards": len(shard_ranges(len(plan)))},
        "render": {"shadow_map": int(model.vis.quality.shadowsize), "multisamples": int(model.vis.quality.offsamples)},
        "randomization": spec.randomization,
        **({"variation": spec.variation_config.to_dict(), "keypoints": KEYPOINTS_CSV} if spec.hand == "operator"
           else {}),
        "labels": LABEL_MEANING[spec.hand],
    }
