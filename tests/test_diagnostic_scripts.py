"""The diagnostic scripts' own logic (scripts/ is not a package: loaded from its file)."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import pytest

from theta_sim.dataset.layout import KEYPOINT_COLUMNS, KEYPOINTS_CSV
from theta_sim.errors import ThetaSimError
from theta_sim.joints import JOINT_NAMES

SCRIPTS = Path(__file__).resolve().parents[1] / "scripts"


def _script(name: str):
    spec = importlib.util.spec_from_file_location(name, SCRIPTS / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_error_by_visibility_counts_the_views_that_see_what_each_joint_moves(tmp_path):
    script = _script("error_by_visibility")
    seen = {"front_index_finger_dip_visible", "left_index_finger_dip_visible", "right_index_finger_dip_visible",
            "front_thumb_tip_visible", "right_pinky_pip_visible",
            "front_index_finger_pip_visible"}  # the index PIP keypoint: what the index MCP moves
    row = ["0000007"] + ["1" if c in seen else ("0" if c.endswith("_visible") else "0.5") for c in KEYPOINT_COLUMNS[1:]]
    (tmp_path / KEYPOINTS_CSV).write_text(",".join(KEYPOINT_COLUMNS) + "\n" + ",".join(row) + "\n")
    counts = dict(zip(JOINT_NAMES, script.views_seeing(tmp_path)["0000007"]))
    assert counts["index_pip"] == 3 and counts["index_mcp"] == 1 and counts["index_dip"] == 0
    assert counts["thumb_dip"] == 1 and counts["pinky_mcp"] == 1 and counts["thumb_mcp"] == 0
    assert sum(counts.values()) == 6

    (tmp_path / KEYPOINTS_CSV).write_text("sample_id,x\n0000007,1\n")
    with pytest.raises(ThetaSimError, match="header"):
        script.views_seeing(tmp_path)
    with pytest.raises(ThetaSimError, match="no keypoints"):
        script.views_seeing(tmp_path / "missing")
