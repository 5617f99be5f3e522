"""The shipped gesture table, the strict CSV loader, gesture look-up and the paper's +-5 deg jitter."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from theta_sim.errors import CommandError, GestureFileError, ThetaSimError
from theta_sim.gestures import (
    COLUMNS,
    GESTURE_CSV,
    Gesture,
    find_gesture,
    jitter_angles,
    jitter_band,
    load_gestures,
)
from theta_sim.joints import FINGERS, JOINT_NAMES, bin_edges_deg, joint_index

GOOD_ROWS = [
    "1,Closed Fist," + ",".join(["120", "110", "120"] + ["90"] * 12),
    "2,Open Palm," + ",".join(["180"] * 15),
    "3,Number One," + ",".join(["130", "110", "120", "180", "180", "180"] + ["90"] * 9),
]
HEADER = ",".join(COLUMNS)


def _write(tmp_path: Path, lines: list[str], name: str = "gestures.csv") -> Path:
    path = tmp_path / name
    path.write_text("\n".join(lines) + "\n", encoding="utf-8")
    return path


def _cells(row: str) -> list[str]:
    return row.split(",")


def _with_cell(row: str, column: str, value: str) -> str:
    cells = _cells(row)
    cells[COLUMNS.index(column)] = value
    return ",".join(cells)


# --- the shipped file -------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def shipped() -> tuple[Gesture, ...]:
    return load_gestures()


def test_shipped_file_exists_and_is_the_default() -> None:
    assert GESTURE_CSV.is_file()
    assert GESTURE_CSV.name == "gesture_angles.csv"
    assert load_gestures(GESTURE_CSV) == load_gestures()


def test_shipped_header_is_in_joint_order() -> None:
    header = GESTURE_CSV.read_text(encoding="utf-8").splitlines()[0]
    assert header.split(",") == ["gesture_id", "gesture_name", *JOINT_NAMES]


def test_shipped_has_40_gestures_with_ids_1_to_40(shipped: tuple[Gesture, ...]) -> None:
    assert len(shipped) == 40
    assert [g.gesture_id for g in shipped] == list(range(1, 41))
    names = [g.name for g in shipped]
    assert len({n.casefold() for n in names}) == 40
    assert all(n.isascii() and "," not in n and n.strip() == n for n in names)


def test_shipped_matches_table_one(shipped: tuple[Gesture, ...]) -> None:
    # Paper, Table I: index MCP / PIP of the first three gestures.
    expected = {1: ("Closed Fist", 90, 90), 2: ("Open Palm", 180, 180), 3: ("Number One", 180, 180)}
    for gesture in shipped[:3]:
        name, mcp, pip = expected[gesture.gesture_id]
        assert gesture.name == name
        assert gesture.as_dict()["index_mcp"] == mcp
        assert gesture.as_dict()["index_pip"] == pip
    fist, palm, one = shipped[:3]
    assert all(fist.as_dict()[f"{f}_{lvl}"] == 90 for f in FINGERS for lvl in ("mcp", "pip", "dip"))
    assert np.all(palm.array == 180)
    assert all(one.as_dict()[f"{f}_mcp"] == 90 for f in FINGERS[1:])


def test_shipped_values_are_integers_in_range(shipped: tuple[Gesture, ...]) -> None:
    angles = np.array([g.angles for g in shipped])
    assert angles.shape == (40, 15)
    assert np.all(angles == np.round(angles))
    assert angles.min() >= 90 and angles.max() <= 180


@pytest.mark.parametrize("joint", JOINT_NAMES)
def test_shipped_covers_the_joint_range(shipped: tuple[Gesture, ...], joint: str) -> None:
    # THETA classifies each joint into 10 bins over [90, 180]; a table that leaves most bins empty
    # could not exercise the classifier or the twin across its range.
    values = np.array([g.angles[joint_index(joint)] for g in shipped])
    bins = np.clip(np.digitize(values, bin_edges_deg()[1:-1]), 0, 9)
    assert len(set(bins.tolist())) >= 5
    assert len(set(values.tolist())) >= 5
    assert np.any((values >= 100) & (values <= 170))


def test_shipped_pip_and_dip_mostly_move_together(shipped: tuple[Gesture, ...]) -> None:
    # One tendon bends each finger's PIP and DIP; only a few shapes may differ, and by 10 deg at most.
    gaps = np.array(
        [[g.as_dict()[f"{f}_pip"] - g.as_dict()[f"{f}_dip"] for f in FINGERS] for g in shipped]
    )
    assert np.abs(gaps).max() <= 10
    assert np.count_nonzero(gaps) <= 4


def test_gesture_dict_and_array(shipped: tuple[Gesture, ...]) -> None:
    one = shipped[2]
    assert list(one.as_dict()) == list(JOINT_NAMES)
    arr = one.array
    assert arr.shape == (15,) and arr.dtype == float
    arr[:] = 0  # a copy: the frozen gesture is unchanged
    assert one.angles[joint_index("index_mcp")] == 180.0


def test_gesture_rejects_wrong_length() -> None:
    with pytest.raises(CommandError, match="15"):
        Gesture(1, "Short", (180.0,) * 14)


# --- malformed files --------------------------------------------------------------------------------------


def test_columns_are_mapped_by_name(tmp_path: Path) -> None:
    order = list(reversed(range(len(COLUMNS))))
    lines = [",".join(COLUMNS[i] for i in order)]
    lines += [",".join(_cells(row)[i] for i in order) for row in GOOD_ROWS]
    assert load_gestures(_write(tmp_path, lines)) == load_gestures(_write(tmp_path, [HEADER, *GOOD_ROWS], "b.csv"))


def test_blank_lines_are_skipped_but_counted(tmp_path: Path) -> None:
    path = _write(tmp_path, [HEADER, GOOD_ROWS[0], "", GOOD_ROWS[1], _with_cell(GOOD_ROWS[2], "ring_mcp", "x")])
    with pytest.raises(GestureFileError, match=r"gestures\.csv, row 5, column 'ring_mcp'"):
        load_gestures(path)


def test_missing_file(tmp_path: Path) -> None:
    with pytest.raises(GestureFileError, match="nowhere.csv.*not found"):
        load_gestures(tmp_path / "nowhere.csv")


@pytest.mark.parametrize("text", ["", "\n\n", "  \n"])
def test_empty_file(tmp_path: Path, text: str) -> None:
    path = tmp_path / "empty.csv"
    path.write_text(text, encoding="utf-8")
    with pytest.raises(GestureFileError, match="empty.csv.*empty"):
        load_gestures(path)


def test_header_only(tmp_path: Path) -> None:
    with pytest.raises(GestureFileError, match="gestures.csv.*no gestures"):
        load_gestures(_write(tmp_path, [HEADER]))


# Each case: (lines of the file, the row the error must name, the column it must name, a word of the reason).
BAD_FILES = {
    "extra column": (
        [HEADER + ",comment", *(r + ",x" for r in GOOD_ROWS)], 1, "comment", "expected exactly",
    ),
    "missing column": (
        [",".join(c for c in COLUMNS if c != "middle_dip"),
         *(",".join(c for i, c in enumerate(_cells(r)) if COLUMNS[i] != "middle_dip") for r in GOOD_ROWS)],
        1, "middle_dip", "lacks",
    ),
    "misspelt column": (
        [HEADER.replace("thumb_pip", "thumb_pp"), *GOOD_ROWS], 1, "thumb_pp", "thumb_pip",
    ),
    "repeated column": (
        [HEADER.replace("pinky_dip", "pinky_pip"), *GOOD_ROWS], 1, "pinky_pip", "twice",
    ),
    "row too short": (
        [HEADER, GOOD_ROWS[0], GOOD_ROWS[1].rsplit(",", 1)[0], GOOD_ROWS[2]], 3, "pinky_dip", "cells",
    ),
    "row too long": (
        [HEADER, GOOD_ROWS[0], GOOD_ROWS[1] + ",180", GOOD_ROWS[2]], 3, "pinky_dip", "extra",
    ),
    "id not a number": (
        [HEADER, GOOD_ROWS[0], _with_cell(GOOD_ROWS[1], "gesture_id", "two"), GOOD_ROWS[2]], 3, "gesture_id",
        "positive integer",
    ),
    "id zero": (
        [HEADER, _with_cell(GOOD_ROWS[0], "gesture_id", "0"), *GOOD_ROWS[1:]], 2, "gesture_id", "positive integer",
    ),
    "id negative": (
        [HEADER, _with_cell(GOOD_ROWS[0], "gesture_id", "-1"), *GOOD_ROWS[1:]], 2, "gesture_id", "positive integer",
    ),
    "id fractional": (
        [HEADER, *GOOD_ROWS[:2], _with_cell(GOOD_ROWS[2], "gesture_id", "3.5")], 4, "gesture_id", "positive integer",
    ),
    "id empty": (
        [HEADER, *GOOD_ROWS[:2], _with_cell(GOOD_ROWS[2], "gesture_id", "")], 4, "gesture_id", "positive integer",
    ),
    "duplicate id": (
        [HEADER, *GOOD_ROWS[:2], _with_cell(GOOD_ROWS[2], "gesture_id", "1")], 4, "gesture_id", "duplicate",
    ),
    "empty name": (
        [HEADER, GOOD_ROWS[0], _with_cell(GOOD_ROWS[1], "gesture_name", "  "), GOOD_ROWS[2]], 3, "gesture_name",
        "empty",
    ),
    "duplicate name": (
        [HEADER, *GOOD_ROWS[:2], _with_cell(GOOD_ROWS[2], "gesture_name", "open palm")], 4, "gesture_name",
        "duplicate",
    ),
    "numeric name": (
        [HEADER, *GOOD_ROWS[:2], _with_cell(GOOD_ROWS[2], "gesture_name", "7")], 4, "gesture_name", "bare number",
    ),
    "angle not a number": (
        [HEADER, *GOOD_ROWS[:2], _with_cell(GOOD_ROWS[2], "index_pip", "abc")], 4, "index_pip", "not a number",
    ),
    "angle empty": (
        [HEADER, _with_cell(GOOD_ROWS[0], "thumb_mcp", ""), *GOOD_ROWS[1:]], 2, "thumb_mcp", "not a number",
    ),
    "angle nan": (
        [HEADER, GOOD_ROWS[0], _with_cell(GOOD_ROWS[1], "ring_dip", "nan"), GOOD_ROWS[2]], 3, "ring_dip",
        "finite",
    ),
    "angle inf": (
        [HEADER, GOOD_ROWS[0], _with_cell(GOOD_ROWS[1], "middle_mcp", "-inf"), GOOD_ROWS[2]], 3, "middle_mcp",
        "finite",
    ),
    "angle below range": (
        [HEADER, _with_cell(GOOD_ROWS[0], "pinky_mcp", "89.5"), *GOOD_ROWS[1:]], 2, "pinky_mcp", "outside",
    ),
    "angle above range": (
        [HEADER, GOOD_ROWS[0], _with_cell(GOOD_ROWS[1], "thumb_dip", "181"), GOOD_ROWS[2]], 3, "thumb_dip",
        "outside",
    ),
    "flexion radians instead of interior degrees": (
        [HEADER, _with_cell(GOOD_ROWS[0], "index_mcp", "1.57"), *GOOD_ROWS[1:]], 2, "index_mcp", "outside",
    ),
}


@pytest.mark.parametrize("case", list(BAD_FILES), ids=list(BAD_FILES))
def test_malformed_file_names_file_row_and_column(tmp_path: Path, case: str) -> None:
    lines, row, column, reason = BAD_FILES[case]
    path = _write(tmp_path, lines)
    with pytest.raises(GestureFileError) as info:
        load_gestures(path)
    message = str(info.value)
    assert "gestures.csv" in message
    assert f"row {row}" in message
    assert f"'{column}'" in message
    assert reason in message
    # One root exception for the CLI, and a ValueError for plain-Python callers.
    assert isinstance(info.value, ThetaSimError) and isinstance(info.value, ValueError)


def test_good_rows_load(tmp_path: Path) -> None:
    gestures = load_gestures(_write(tmp_path, [HEADER, *GOOD_ROWS]))
    assert [g.name for g in gestures] == ["Closed Fist", "Open Palm", "Number One"]
    assert gestures[2].as_dict()["index_mcp"] == 180.0


def test_byte_order_mark_is_accepted(tmp_path: Path) -> None:
    path = tmp_path / "excel.csv"
    path.write_text("\ufeff" + "\n".join([HEADER, *GOOD_ROWS]) + "\n", encoding="utf-8")
    assert len(load_gestures(path)) == 3


# --- find_gesture -----------------------------------------------------------------------------------------


@pytest.mark.parametrize("query", ["Open Palm", "open palm", "OPEN PALM", "open_palm", " Open-Palm ", "2"])
def test_find_gesture(shipped: tuple[Gesture, ...], query: str) -> None:
    assert find_gesture(shipped, query).gesture_id == 2


def test_find_gesture_unknown_lists_valid_names(shipped: tuple[Gesture, ...]) -> None:
    with pytest.raises(CommandError) as info:
        find_gesture(shipped, "jazz hands")
    message = str(info.value)
    assert "jazz hands" in message
    assert all(g.name in message for g in shipped)


def test_find_gesture_unknown_id(shipped: tuple[Gesture, ...]) -> None:
    with pytest.raises(CommandError, match="'41'"):
        find_gesture(shipped, "41")


# --- jitter_angles ----------------------------------------------------------------------------------------


def test_jitter_stays_within_amplitude_and_range(shipped: tuple[Gesture, ...]) -> None:
    rng = np.random.default_rng(0)
    for gesture in shipped:
        base = gesture.array
        for _ in range(20):
            out = jitter_angles(base, rng)
            assert out.shape == (15,)
            assert np.all(np.abs(out - base) <= 5.0 + 1e-12)
            assert np.all((out >= 90.0) & (out <= 180.0))


def test_jitter_uses_the_whole_band_away_from_limits() -> None:
    rng = np.random.default_rng(1)
    out = jitter_angles(np.full((2000, 15), 135.0), rng)
    assert out.min() < 130.5 and out.max() > 139.5
    assert abs(out.mean() - 135.0) < 0.2


def test_jitter_is_one_sided_at_the_limits() -> None:
    rng = np.random.default_rng(2)
    fist = jitter_angles(np.full(1000, 90.0), rng)
    palm = jitter_angles(np.full(1000, 180.0), rng)
    assert fist.min() >= 90.0 and fist.max() <= 95.0
    assert palm.max() <= 180.0 and palm.min() >= 175.0
    # Uniform over what is left of the band, not piled up on the limit as a clip would do.
    assert np.mean(fist == 90.0) < 0.01 and abs(fist.mean() - 92.5) < 0.3
    assert np.mean(palm == 180.0) < 0.01 and abs(palm.mean() - 177.5) < 0.3


def test_jitter_band_is_where_the_jitter_draws_from() -> None:
    low, high = jitter_band([90.0, 135.0, 178.0])
    assert low.tolist() == [90.0, 130.0, 173.0] and high.tolist() == [95.0, 140.0, 180.0]
    out = jitter_angles(np.tile([90.0, 135.0, 178.0], (500, 1)), np.random.default_rng(3))
    assert np.all(out >= low) and np.all(out <= high)


def test_jitter_is_reproducible_with_a_seed(shipped: tuple[Gesture, ...]) -> None:
    base = shipped[31].array
    a = jitter_angles(base, np.random.default_rng(42))
    b = jitter_angles(base, np.random.default_rng(42))
    c = jitter_angles(base, np.random.default_rng(43))
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a, c)


def test_jitter_does_not_modify_its_input() -> None:
    base = np.full(15, 135.0)
    jitter_angles(base, np.random.default_rng(0))
    assert np.all(base == 135.0)


def test_jitter_custom_and_zero_amplitude() -> None:
    base = np.full(15, 135.0)
    assert np.all(np.abs(jitter_angles(base, np.random.default_rng(0), amplitude_deg=1.0) - base) <= 1.0)
    np.testing.assert_array_equal(jitter_angles(base, np.random.default_rng(0), amplitude_deg=0.0), base)


@pytest.mark.parametrize("amplitude", [-1.0, float("nan"), float("inf")])
def test_jitter_rejects_bad_amplitude(amplitude: float) -> None:
    with pytest.raises(CommandError):
        jitter_angles(np.full(15, 135.0), np.random.default_rng(0), amplitude_deg=amplitude)


def test_jitter_rejects_nan_angles() -> None:
    with pytest.raises(CommandError):
        jitter_angles([float("nan")] * 15, np.random.default_rng(0))
