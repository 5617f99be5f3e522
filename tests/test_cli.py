"""Whole ``theta-sim`` runs: in-process through ``theta_sim.cli.main`` and as real subprocesses of the console script.

The CLI's contract: it prints results on stdout, and every error ends in exactly one line on stderr with exit status 2,
never a traceback.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import xml.etree.ElementTree as ET
from pathlib import Path

import cv2
import numpy as np
import pytest

from theta_sim.cli import main
from theta_sim.gestures import COLUMNS as CSV_COLUMNS
from theta_sim.gestures import GESTURE_CSV
from theta_sim.joints import JOINT_NAMES, joint_index
from theta_sim.render.gesture_sheet import COLUMNS as SHEET_COLUMNS
from theta_sim.render.gesture_sheet import TILE_RENDER_SIZE
from theta_sim.render.sheets import LABEL_HEIGHT
from theta_sim.operator.hand import ASSET_DIR as OPERATOR_DIR
from theta_sim.twin.model import ASSET_DIR

SUBCOMMANDS = ("pose", "gestures", "export-urdf", "build-model")
OPTIONS = {
    "pose": ("--gesture", "--angles", "--settle", "--png", "--json", "--backend", "--device-id", "--calibration",
             "--gestures-csv"),
    "gestures": ("--png", "--gestures-csv", "--settle", "--quiet"),
    "export-urdf": ("OUT.urdf",),
    "build-model": ("--out",),
}
MCPS = [joint_index(f"{digit}_mcp") for digit in ("thumb", "index", "middle", "ring", "pinky")]
# A pose in which no digit touches another (thumb half raised, PIP = DIP), so the twin reaches every angle.
ANGLES = "160,150,150,100,110,110,150,95,95,120,160,160,170,130,130"


def _console_script() -> list[str]:
    script = Path(sys.executable).with_name("theta-sim")
    return [str(script)] if script.exists() else [sys.executable, "-m", "theta_sim.cli"]


def _run(args: list[str], cwd: Path, **env_changes) -> subprocess.CompletedProcess:
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONWARNINGS",)}
    for key, value in env_changes.items():
        if value is None:
            env.pop(key, None)
        else:
            env[key] = value
    return subprocess.run(_console_script() + args, cwd=cwd, env=env, capture_output=True, text=True, timeout=120)


def _error_line(capsys, argv: list[str]) -> str:
    """Run the CLI expecting failure; returns its single stderr line (and checks nothing went to stdout)."""
    assert main(argv) == 2
    out, err = capsys.readouterr()
    assert out == ""
    assert "Traceback" not in err
    lines = err.splitlines()
    assert len(lines) == 1, err
    assert lines[0].startswith(f"theta-sim {argv[0]}: error: ")
    return lines[0]


def _write_csv(path: Path, rows: list[list[str]]) -> Path:
    path.write_text("\n".join(",".join(row) for row in [list(CSV_COLUMNS)] + rows) + "\n")
    return path


def _gesture_row(gesture_id: int, name: str, angles) -> list[str]:
    return [str(gesture_id), name] + [f"{a:g}" for a in angles]


# ---- pose ---------------------------------------------------------------------------------------------------------

def test_pose_gesture_json(capsys):
    # Tripod Grasp: fingers curled, the thumb clear of them (in a fist it would rest on them, short of its angles).
    assert main(["pose", "--gesture", "Tripod Grasp", "--json"]) == 0
    out, err = capsys.readouterr()
    data = json.loads(out)
    assert {"joints", "command", "reached"} <= set(data)
    assert data["joints"] == list(JOINT_NAMES)
    command, reached = np.array(data["command"]), np.array(data["reached"])
    assert command.shape == reached.shape == (15,)
    np.testing.assert_array_equal(command[MCPS], [146, 146, 142, 108, 106])  # as the gesture table has it
    np.testing.assert_allclose(reached[MCPS], command[MCPS], atol=3.0)
    coupled = command.copy()  # one tendon bends each digit's PIP and DIP to their mean
    for digit in range(5):
        coupled[3 * digit + 1: 3 * digit + 3] = command[3 * digit + 1: 3 * digit + 3].mean()
    np.testing.assert_allclose(reached, coupled, atol=3.0)
    assert data["clamped_joints"] == [] and data["clamped_servos"] == []
    assert err == ""


def test_pose_says_what_touches_and_how_far_a_pinch_is_from_closing(capsys):
    assert main(["pose", "--gesture", "Closed Fist", "--json"]) == 0
    fist = json.loads(capsys.readouterr().out)
    assert ["index_distal", "thumb_proximal"] in fist["touching"]  # the thumb rests on the curled fingers
    assert fist["tip_gap_m"] is None  # not a touching gesture
    assert main(["pose", "--gesture", "Pinch Thumb-Index", "--retarget", "none"]) == 0
    table = capsys.readouterr().out
    gap = float(table.split("thumb tip to fingertip: ")[1].split(" mm")[0])
    assert 20 < gap < 60  # the table's thumb angles are a person's: the DexHand's tip stays short
    assert main(["pose", "--gesture", "Pinch Thumb-Index"]) == 0  # retargeted by default: the tips meet
    table = capsys.readouterr().out
    assert float(table.split("thumb tip to fingertip: ")[1].split(" mm")[0]) < 10
    assert "retarget" in table.splitlines()[1]  # the table shows the angles the hand was driven to
    assert main(["pose", "--gesture", "Open Palm", "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["touching"] == []


def test_pose_gesture_by_id_and_loose_name_agree(capsys):
    assert main(["pose", "--gesture", "closed_fist", "--json", "--settle", "0.3"]) == 0
    by_name = json.loads(capsys.readouterr().out)
    assert main(["pose", "--gesture", "1", "--json", "--settle", "0.3"]) == 0
    by_id = json.loads(capsys.readouterr().out)
    assert by_name == by_id


def test_pose_angles_png_and_table(capsys, tmp_path):
    png = tmp_path / "sub" / "x.png"
    assert main(["pose", "--angles", ANGLES, "--png", str(png)]) == 0
    out, err = capsys.readouterr()
    image = cv2.imread(str(png), cv2.IMREAD_UNCHANGED)
    assert image is not None
    assert image.ndim == 3 and image.shape[2] == 3
    assert image.shape[1] == 3 * 640
    assert image.shape[0] > 480
    assert image.std() > 5  # a picture, not a blank buffer
    assert f"wrote {png}" in err
    table = out.splitlines()
    assert table[0].startswith("custom angles")
    rows = {line.split()[0]: line.split()[1:] for line in table[2:] if line.split()}
    assert list(rows) == list(JOINT_NAMES)
    command = [float(a) for a in ANGLES.split(",")]
    for name, expected in zip(JOINT_NAMES, command):
        commanded, reached, error = map(float, rows[name])
        assert commanded == expected
        assert abs(reached - expected) < 3.0 and abs(error) < 3.0


def test_pose_reports_clamped_joints(capsys):
    angles = ANGLES.split(",")
    angles[0] = "185"
    assert main(["pose", "--angles", ",".join(angles), "--settle", "0.2"]) == 0
    out = capsys.readouterr().out
    assert "clamped" in out and "thumb_mcp" in out.splitlines()[-1]
    assert main(["pose", "--angles", ",".join(angles), "--settle", "0.2", "--json"]) == 0
    data = json.loads(capsys.readouterr().out)
    assert data["command"][0] == 185.0 and data["sent"][0] == 180.0 and data["clamped_joints"] == ["thumb_mcp"]


def test_pose_with_the_recording_backend(capsys):
    assert main(["pose", "--gesture", "Open Palm", "--json", "--backend", "recording"]) == 0
    data = json.loads(capsys.readouterr().out)
    np.testing.assert_allclose(data["reached"], 180.0, atol=1e-6)


def test_pose_unknown_gesture(capsys):
    line = _error_line(capsys, ["pose", "--gesture", "nosuch"])
    assert "'nosuch'" in line
    assert "Closed Fist" in line  # it lists what is valid


@pytest.mark.parametrize("angles, fragment", [
    ("1,2,3", "15"),
    ("1,2,3", "got 3"),
    (",".join(["150"] * 16), "got 16"),
    (",".join(["150"] * 7 + ["abc"] + ["150"] * 7), "'abc'"),
    (",".join(["150"] * 14 + [""]), "''"),
    (",".join(["150"] * 14 + ["nan"]), "finite"),
])
def test_pose_bad_angles(capsys, angles, fragment):
    assert fragment in _error_line(capsys, ["pose", "--angles", angles])


@pytest.mark.parametrize("settle", ["-1", "-0.5", "nan", "inf"])
def test_pose_bad_settle(capsys, settle):
    line = _error_line(capsys, ["pose", "--gesture", "Open Palm", "--settle", settle])
    assert "settle" in line or "simulated time" in line


def test_pose_unknown_backend_and_device(capsys):
    line = _error_line(capsys, ["pose", "--gesture", "1", "--backend", "nosuch"])
    assert "'nosuch'" in line and "sim" in line
    line = _error_line(capsys, ["pose", "--gesture", "1", "--device-id", "my-hand"])
    assert "'my-hand'" in line and "dexhand-example" in line


def test_pose_png_needs_the_simulated_hand(capsys, tmp_path):
    line = _error_line(capsys, ["pose", "--gesture", "1", "--backend", "recording", "--png", str(tmp_path / "a.png")])
    assert "recording" in line and "--png" in line
    assert not (tmp_path / "a.png").exists()


def test_pose_bad_calibration_file(capsys, tmp_path):
    bad = tmp_path / "cal.json"
    bad.write_text("{")
    line = _error_line(capsys, ["pose", "--gesture", "1", "--calibration", str(bad)])
    assert str(bad) in line and "JSON" in line


@pytest.mark.parametrize("rows, where", [
    ([_gesture_row(1, "Fist", [90] * 15), _gesture_row(2, "Bad", [150] * 15)], None),
    ([_gesture_row(1, "Fist", [90] * 15), ["2", "Bad"] + ["150"] * 4 + ["abc"] + ["150"] * 10], ("3", "index_pip")),
    ([["x", "Fist"] + ["90"] * 15], ("2", "gesture_id")),
    ([_gesture_row(1, "Fist", [90] * 14 + [200])], ("2", "pinky_dip")),
])
def test_malformed_gesture_csv(capsys, tmp_path, rows, where):
    if where is None:  # a sanity row: the valid file loads and the second gesture poses
        csv = _write_csv(tmp_path / "ok.csv", rows)
        assert main(["pose", "--gesture", "Bad", "--gestures-csv", str(csv), "--json", "--settle", "0"]) == 0
        assert json.loads(capsys.readouterr().out)["command"] == [150.0] * 15
        return
    csv = _write_csv(tmp_path / "bad_table.csv", rows)
    row, column = where
    for argv in (["pose", "--gesture", "1", "--gestures-csv", str(csv)],
                 ["gestures", "--png", str(tmp_path / "s.png"), "--gestures-csv", str(csv), "--quiet"]):
        line = _error_line(capsys, argv)
        assert "bad_table.csv" in line
        assert f"row {row}" in line
        assert f"column '{column}'" in line
    assert not (tmp_path / "s.png").exists()


# ---- gestures, export-urdf, build-model -----------------------------------------------------------------------------

def test_gesture_sheet(capsys, tmp_path):
    lines = GESTURE_CSV.read_text().splitlines()
    csv = tmp_path / "three.csv"
    csv.write_text("\n".join(lines[:4]) + "\n")
    sheet = tmp_path / "sheet.png"
    assert main(["gestures", "--png", str(sheet), "--gestures-csv", str(csv), "--settle", "0.3", "--quiet"]) == 0
    out, _ = capsys.readouterr()
    assert out.strip() == f"wrote {sheet} (3 gestures)"
    assert sheet.stat().st_size > 0
    image = cv2.imread(str(sheet), cv2.IMREAD_UNCHANGED)
    assert image is not None and image.ndim == 3 and image.shape[2] == 3
    tile_width, tile_height = TILE_RENDER_SIZE[0] // 2, TILE_RENDER_SIZE[1] // 2
    assert image.shape[1] == SHEET_COLUMNS * 3 * tile_width
    assert image.shape[0] == tile_height + 2 * LABEL_HEIGHT  # 3 gestures: one row of tiles
    filled = image[:, : 3 * 3 * tile_width]
    empty = image[:, 3 * 3 * tile_width:]
    assert filled.std() > 5 and np.all(empty == 255)


def test_export_urdf(capsys, tmp_path):
    out_path = tmp_path / "hand.urdf"
    assert main(["export-urdf", str(out_path)]) == 0
    assert capsys.readouterr().out.strip() == f"wrote {out_path}"
    robot = ET.parse(out_path).getroot()
    assert robot.tag == "robot"
    joints = {j.get("name") for j in robot.iter("joint")}
    assert set(JOINT_NAMES) <= joints
    meshes = sorted((tmp_path / "meshes").glob("*.stl"))
    assert meshes and all(m.stat().st_size > 0 for m in meshes)
    referenced = {Path(m.get("filename")).name for m in robot.iter("mesh")}
    assert referenced <= {m.name for m in meshes}


def test_export_urdf_creates_a_missing_directory(capsys, tmp_path):
    assert main(["export-urdf", str(tmp_path / "new" / "hand.urdf")]) == 0  # the README's `out/dexhand.urdf` case
    assert (tmp_path / "new" / "hand.urdf").is_file()


@pytest.mark.parametrize("hand, folder, files", [
    ("dexhand", ASSET_DIR, ["dexhand_left.xml", "dexhand_right.xml", "scene.xml", "scene_left.xml"]),
    ("operator", OPERATOR_DIR, ["operator_left.xml", "operator_right.xml", "scene.xml", "scene_left.xml"]),
])
def test_build_model_reproduces_the_committed_xml(capsys, tmp_path, hand, folder, files):
    out_dir = tmp_path / "model"
    assert main(["build-model", "--hand", hand, "--out", str(out_dir)]) == 0
    out = capsys.readouterr().out
    written = sorted(p.name for p in out_dir.iterdir())
    assert written == files
    for name in written:
        assert f"wrote {out_dir / name}" in out
        assert (out_dir / name).read_text() == (folder / name).read_text(), f"{name} differs from {folder}"


def test_build_model_out_needs_one_hand(capsys, tmp_path):
    assert "--out needs --hand" in _error_line(capsys, ["build-model", "--out", str(tmp_path / "m")])


def test_build_model_into_a_file_path_is_one_error_line(capsys, tmp_path):
    blocker = tmp_path / "a_file"
    blocker.write_text("")
    line = _error_line(capsys, ["build-model", "--hand", "dexhand", "--out", str(blocker / "model")])
    assert "a_file" in line


def test_pose_png_under_a_file_is_one_error_line(capsys, tmp_path):
    blocker = tmp_path / "a_file"
    blocker.write_text("")
    line = _error_line(capsys, ["pose", "--gesture", "1", "--settle", "0", "--png", str(blocker / "x.png")])
    assert "a_file" in line


def test_pose_png_needs_a_png_name(capsys, tmp_path):
    line = _error_line(capsys, ["pose", "--gesture", "1", "--settle", "0", "--png", str(tmp_path / "x.jpg")])
    assert "x.jpg" in line and ".png" in line


# ---- help and usage ----------------------------------------------------------------------------------------------------

def _help(capsys, monkeypatch, argv: list[str]) -> str:
    monkeypatch.setenv("COLUMNS", "120")
    with pytest.raises(SystemExit) as info:
        main(argv)
    assert info.value.code == 0
    out, err = capsys.readouterr()
    assert err == ""
    return out


def test_top_level_help(capsys, monkeypatch):
    out = _help(capsys, monkeypatch, ["--help"])
    for command in SUBCOMMANDS:
        assert command in out
    for name in JOINT_NAMES:
        assert name in out
    assert "--version" in out


@pytest.mark.parametrize("command", SUBCOMMANDS)
def test_subcommand_help(capsys, monkeypatch, command):
    out = _help(capsys, monkeypatch, [command, "--help"])
    assert out.startswith(f"usage: theta-sim {command}")
    for option in OPTIONS[command]:
        assert option in out, option


def test_version(capsys):
    with pytest.raises(SystemExit) as info:
        main(["--version"])
    assert info.value.code == 0
    assert capsys.readouterr().out.startswith("theta-sim ")


@pytest.mark.parametrize("argv", [[], ["nosuch"], ["pose"], ["pose", "--gesture", "1", "--angles", ANGLES],
                                  ["gestures"], ["export-urdf"], ["pose", "--gesture", "1", "--settle", "soon"]])
def test_usage_errors_exit_2(capsys, argv):
    with pytest.raises(SystemExit) as info:
        main(argv)
    assert info.value.code == 2
    out, err = capsys.readouterr()
    assert out == "" and "usage: theta-sim" in err and "Traceback" not in err


# ---- real processes ------------------------------------------------------------------------------------------------------

def test_console_script_pose_json(tmp_path):
    result = _run(["pose", "--gesture", "Tripod Grasp", "--json"], tmp_path)
    assert result.returncode == 0, result.stderr
    data = json.loads(result.stdout)
    assert data["joints"] == list(JOINT_NAMES)
    np.testing.assert_allclose(np.array(data["reached"])[MCPS], np.array(data["command"])[MCPS], atol=3.0)

    result = _run(["pose", "--gesture", "nosuch"], tmp_path)
    assert result.returncode == 2 and result.stdout == ""
    assert len(result.stderr.splitlines()) == 1 and "'nosuch'" in result.stderr


def _no_gl(tmp_path: Path) -> subprocess.CompletedProcess:
    return _run(["pose", "--gesture", "Open Palm", "--png", "x.png"], tmp_path,
                MUJOCO_GL="glfw", DISPLAY=None, WAYLAND_DISPLAY=None)


def test_rendering_without_a_gl_backend_fails_cleanly(tmp_path):
    result = _no_gl(tmp_path)
    assert result.returncode == 2, result.stderr
    assert "Traceback" not in result.stderr
    last = result.stderr.splitlines()[-1]
    assert last.startswith("theta-sim pose: error: ")
    assert "MUJOCO_GL" in last and "egl" in last
    assert not (tmp_path / "x.png").exists()


def test_rendering_without_a_gl_backend_is_one_stderr_line(tmp_path):
    result = _no_gl(tmp_path)
    assert result.returncode == 2
    assert len(result.stderr.splitlines()) == 1, result.stderr


def test_invalid_mujoco_gl_value_is_one_error_line(tmp_path):
    result = _run(["pose", "--gesture", "Open Palm"], tmp_path, MUJOCO_GL="nosuch-gl")
    assert result.returncode == 2, result.stderr
    lines = result.stderr.splitlines()
    assert len(lines) == 1 and "MUJOCO_GL" in lines[0]


def test_settle_reports_the_simulated_time_actually_run(capsys):
    assert main(["pose", "--gesture", "Open Palm", "--settle", "0.001", "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["settled_s"] == 0.002  # one whole 2 ms step, never less than asked


def test_settle_nan_is_one_error_line(capsys):
    line = _error_line(capsys, ["pose", "--gesture", "Open Palm", "--settle", "nan"])
    assert "settle" in line and "nan" in line


def test_osmesa_renders_too(tmp_path):
    # OSMesa is the second off-screen backend (Debian libosmesa6, installed by scripts/install-system-deps.sh).
    png = tmp_path / "osmesa.png"
    env = {**os.environ, "MUJOCO_GL": "osmesa", "PYOPENGL_PLATFORM": "osmesa"}
    result = subprocess.run([sys.executable, "-m", "theta_sim.cli", "pose", "--gesture", "Open Palm", "--png",
                             str(png)], env=env, capture_output=True, text=True, timeout=120)
    assert result.returncode == 0, result.stderr
    assert cv2.imread(str(png)) is not None


def test_pose_operator_json_reports_labels_measured_from_keypoints(capsys):
    assert main(["pose", "--hand", "operator", "--gesture", "OK Sign", "--json"]) == 0
    report = json.loads(capsys.readouterr().out)
    assert report["hand"] == "operator" and report["joints"] == list(JOINT_NAMES)
    assert report["measured"] == pytest.approx(report["sent"], abs=1e-3)
    assert len(report["keypoints_rig_m"]) == 21 and report["tip_gap_m"] < 0.010


def test_pose_operator_clamps_and_refuses_the_serial_backend(capsys):
    assert main(["pose", "--hand", "operator", "--angles", ",".join(["200"] + ["150"] * 14), "--json"]) == 0
    report = json.loads(capsys.readouterr().out)
    assert report["sent"][0] == 180.0 and report["clamped_joints"] == ["thumb_mcp"]
    line = _error_line(capsys, ["pose", "--hand", "operator", "--gesture", "Open Palm", "--backend", "serial"])
    assert "--hand operator" in line and "dexhand" in line


def test_render_settle_is_refused_for_the_operator(capsys, tmp_path):
    line = _error_line(capsys, ["render", "--out", str(tmp_path / "x"), "--random", "2", "--settle", "0.5"])
    assert "--settle" in line and not (tmp_path / "x").exists()


def _every_parser(parser: argparse.ArgumentParser, path: tuple[str, ...] = ()):
    """(command path, parser) for the top level and every subcommand, nested ones (dataset check, ...) included."""
    yield path, parser
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for name, child in action.choices.items():
                yield from _every_parser(child, (*path, name))


def test_every_subcommand_and_every_option_explains_itself():
    from theta_sim.cli import build_parser

    undescribed, unexplained = [], []
    for path, parser in _every_parser(build_parser()):
        if path and not parser.description:
            undescribed.append(" ".join(path))
        for action in parser._actions:
            if isinstance(action, (argparse._HelpAction, argparse._VersionAction, argparse._SubParsersAction)):
                continue
            if not action.help or action.help == argparse.SUPPRESS:
                unexplained.append(f"{' '.join(path) or 'theta-sim'} {'/'.join(action.option_strings) or action.dest}")
    assert (undescribed, unexplained) == ([], [])


@pytest.mark.parametrize("command", [["render", "--out", "x"], ["gestures", "--png", "x.png"],
                                     ["capture", "--cameras", "0,1,2", "--out", "x"]])
def test_a_gesture_table_is_named_the_same_way_in_every_command_that_reads_one(command):
    from theta_sim.cli import build_parser

    parser = build_parser()
    read = [vars(parser.parse_args(command + [spelling, "table.csv"])) for spelling in ("--gestures", "--gestures-csv")]
    assert read[0] == read[1] and Path("table.csv") in read[0].values()
