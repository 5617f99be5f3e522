"""check_dataset: a valid dataset passes; each kind of damage is reported by a message that names it."""

from __future__ import annotations

import json
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest
from _dataset_factory import (
    SIZE,
    make_dataset,
    mask_image,
    read_rows,
    set_cell,
    view_image,
    write_bgr,
    write_rows,
)

from theta_sim.dataset.check import check_dataset
from theta_sim.dataset.layout import LABEL_COLUMNS, LABELS_CSV, MANIFEST_JSON, VIEW_COLUMNS


@pytest.fixture
def dataset(tmp_path: Path) -> Path:
    root = tmp_path / "ds"
    make_dataset(root)
    return root


def test_valid_dataset_has_no_problems(dataset: Path) -> None:
    assert check_dataset(dataset) == []


def test_real_style_dataset_without_masks_or_manifest_is_valid(tmp_path: Path) -> None:
    make_dataset(tmp_path, masks=False, manifest=False)
    assert check_dataset(tmp_path) == []


def test_mask_columns_may_be_absent_entirely(tmp_path: Path) -> None:
    make_dataset(tmp_path, masks=False)
    columns = [c for c in LABEL_COLUMNS if not c.endswith("_mask")]
    write_rows(tmp_path, read_rows(tmp_path), columns)
    assert check_dataset(tmp_path) == []


def test_missing_root_and_labels(tmp_path: Path) -> None:
    assert "does not exist" in check_dataset(tmp_path / "nowhere")[0]
    problems = check_dataset(tmp_path)
    assert len(problems) == 1 and LABELS_CSV in problems[0] and "missing" in problems[0]


def _path(root: Path, index: int, column: str) -> Path:
    return root / read_rows(root)[index][column]


def _missing_file(root: Path) -> None:
    _path(root, 1, "left").unlink()


def _corrupt_png(root: Path) -> None:
    _path(root, 1, "left").write_bytes(b"\x89PNG\r\n\x1a\n this is not a PNG")


def _wrong_size(root: Path) -> None:
    write_bgr(_path(root, 1, "left"), view_image("left", (SIZE[0] // 2, SIZE[1] // 2)))


def _wrong_size_mask(root: Path) -> None:
    write_bgr(_path(root, 1, "left_mask"), mask_image((SIZE[0] + 2, SIZE[1])))


def _four_channel_view(root: Path) -> None:
    bgr = view_image("left")
    write_bgr(_path(root, 1, "left"), np.dstack([bgr, np.full(bgr.shape[:2], 255, np.uint8)]))


def _grey_view(root: Path) -> None:
    write_bgr(_path(root, 1, "left"), view_image("left")[..., 1])


def _non_binary_mask(root: Path) -> None:
    mask = mask_image()
    mask[0, 0] = 128
    write_bgr(_path(root, 1, "left_mask"), mask)


def _colour_mask(root: Path) -> None:
    write_bgr(_path(root, 1, "left_mask"), np.dstack([mask_image()] * 3))


def _duplicate_id(root: Path) -> None:
    set_cell(root, 1, "sample_id", "s0000")


def _empty_id(root: Path) -> None:
    set_cell(root, 1, "sample_id", "")


def _bad_gesture_id(root: Path) -> None:
    set_cell(root, 1, "gesture_id", "two")


def _negative_gesture_id(root: Path) -> None:
    set_cell(root, 1, "gesture_id", "-1")


def _empty_gesture_name(root: Path) -> None:
    set_cell(root, 1, "gesture_name", "")


def _bad_angle(root: Path) -> None:
    set_cell(root, 1, "index_pip", "abc")


def _missing_angle(root: Path) -> None:
    set_cell(root, 1, "index_pip", "")


def _nan_angle(root: Path) -> None:
    set_cell(root, 1, "index_pip", "nan")


def _inf_angle(root: Path) -> None:
    set_cell(root, 1, "index_pip", "inf")


def _out_of_range_angle(root: Path) -> None:
    set_cell(root, 1, "index_pip", "200")


def _missing_column(root: Path) -> None:
    write_rows(root, read_rows(root), [c for c in LABEL_COLUMNS if c not in ("index_pip", "right")])


def _some_mask_columns(root: Path) -> None:
    write_rows(root, read_rows(root), [c for c in LABEL_COLUMNS if c != "right_mask"])


def _escaping_path(root: Path) -> None:
    outside = root.parent / "outside.png"
    write_bgr(outside, view_image("left"))
    set_cell(root, 1, "left", "../outside.png")


def _absolute_path(root: Path) -> None:
    set_cell(root, 1, "left", str(_path(root, 1, "left").resolve()))


def _empty_view(root: Path) -> None:
    set_cell(root, 1, "left", "")


def _partial_masks(root: Path) -> None:
    set_cell(root, 1, "left_mask", "")


def _short_row(root: Path) -> None:
    text = (root / LABELS_CSV).read_text().splitlines()
    text[2] = text[2].rsplit(",", 1)[0]
    (root / LABELS_CSV).write_text("\n".join(text) + "\n")


def _manifest_count(root: Path) -> None:
    (root / MANIFEST_JSON).write_text(json.dumps({"image_size": list(SIZE), "counts": {"samples": 5}}))


def _manifest_size(root: Path) -> None:
    (root / MANIFEST_JSON).write_text(json.dumps({"image_size": [640, 480], "counts": {"samples": 4}}))


def _manifest_json(root: Path) -> None:
    (root / MANIFEST_JSON).write_text('{"counts": {"samples": 4}')


def _no_rows(root: Path) -> None:
    write_rows(root, [])
    (root / MANIFEST_JSON).unlink()


# Each damage, applied to a fresh valid dataset, and words its message must contain. Damage to sample s0001 (row
# index 1) must also name that sample and its line in labels.csv (header = line 1, so line 3).
DAMAGES: dict[str, tuple[Callable[[Path], None], tuple[str, ...]]] = {
    "missing file": (_missing_file, ("left", "images/s0001_left.png", "missing")),
    "corrupt png": (_corrupt_png, ("images/s0001_left.png", "unreadable")),
    "wrong size view": (_wrong_size, ("images/s0001_left.png", "wrong size", "32x24", "64x48")),
    "wrong size mask": (_wrong_size_mask, ("images/s0001_left_mask.png", "wrong size", "66x48")),
    "4-channel view": (_four_channel_view, ("images/s0001_left.png", "3-channel", "4 channel")),
    "grey view": (_grey_view, ("images/s0001_left.png", "3-channel", "1 channel")),
    "non-binary mask": (_non_binary_mask, ("images/s0001_left_mask.png", "0 and 255")),
    "colour mask": (_colour_mask, ("images/s0001_left_mask.png", "single-channel")),
    "duplicate id": (_duplicate_id, ("duplicate sample_id", "s0000", "first on line 2")),
    "empty id": (_empty_id, ("sample_id is empty",)),
    "gesture_id not an integer": (_bad_gesture_id, ("gesture_id", "two")),
    "gesture_id negative": (_negative_gesture_id, ("gesture_id", "-1", ">= 0")),
    "gesture_name empty": (_empty_gesture_name, ("gesture_name is empty",)),
    "bad angle": (_bad_angle, ("index_pip", "abc", "not a number")),
    "missing angle": (_missing_angle, ("index_pip", "missing")),
    "NaN angle": (_nan_angle, ("index_pip", "nan", "not finite")),
    "inf angle": (_inf_angle, ("index_pip", "inf", "not finite")),
    "out of range angle": (_out_of_range_angle, ("index_pip", "200", "outside", "[80, 190]")),
    "missing column": (_missing_column, ("lacks required columns", "index_pip", "right")),
    "some mask columns": (_some_mask_columns, ("right_mask", "all three or none")),
    "path escaping root": (_escaping_path, ("left", "../outside.png", "escapes")),
    "absolute path": (_absolute_path, ("left", "absolute")),
    "empty view path": (_empty_view, ("left image path is empty",)),
    "partial masks": (_partial_masks, ("masks must be given for all three views or none",)),
    "short row": (_short_row, ("cells", "header")),
    "manifest count mismatch": (_manifest_count, (MANIFEST_JSON, "counts.samples is 5", "4 samples")),
    "manifest image size": (_manifest_size, ("wrong size", "640x480", "image_size")),
    "invalid manifest json": (_manifest_json, (MANIFEST_JSON, "not valid JSON")),
    "no rows": (_no_rows, ("no samples",)),
}
ROW_DAMAGES = {name for name in DAMAGES if name not in (
    "missing column", "some mask columns", "manifest count mismatch", "invalid manifest json", "no rows")}


@pytest.mark.parametrize("name", list(DAMAGES))
def test_damage_is_reported(dataset: Path, name: str) -> None:
    damage, words = DAMAGES[name]
    damage(dataset)
    problems = check_dataset(dataset)
    assert problems, f"{name}: no problem reported"
    matching = [p for p in problems if all(word in p for word in words)]
    assert matching, f"{name}: no message contains {words}: {problems}"
    if name in ROW_DAMAGES:
        assert any("line 3" in p for p in matching), matching
        if name not in ("empty id", "duplicate id"):  # those rows no longer carry the id s0001
            assert any("'s0001'" in p for p in matching), matching


def test_one_bad_file_is_blamed_not_the_majority(tmp_path: Path) -> None:
    """Without a manifest the most common size is the reference, so only the odd image is reported."""
    make_dataset(tmp_path, manifest=False)
    _wrong_size(tmp_path)
    problems = check_dataset(tmp_path)
    assert len(problems) == 1 and "s0001_left.png" in problems[0]


def test_every_problem_is_reported_at_once(dataset: Path) -> None:
    _missing_file(dataset)
    _nan_angle(dataset)  # rewrites labels.csv: same row, same paths
    _manifest_count(dataset)
    problems = check_dataset(dataset)
    assert len(problems) == 3, problems


def test_a_file_named_twice_is_allowed(dataset: Path) -> None:
    rows = read_rows(dataset)
    for view in VIEW_COLUMNS:
        rows[0][view] = rows[0]["front"]
    write_rows(dataset, rows)
    assert check_dataset(dataset) == []  # each file is decoded once, each reference still checked


def test_sample_kinds_split_gestures_from_random_poses_and_leave_rows_without_an_id_out():
    from theta_sim.dataset.labels import LabelRecord, sample_kinds

    records = [LabelRecord(line, f"{line:07d}", gesture_id, "", None, (), ())
               for line, gesture_id in enumerate((3, 0, None, 12), start=2)]
    kinds = sample_kinds(records)
    assert kinds["gestures"].tolist() == [True, False, False, True]
    assert kinds["random poses"].tolist() == [False, True, False, False]
