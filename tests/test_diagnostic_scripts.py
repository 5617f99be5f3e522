"""The diagnostic scripts' own logic (scripts/ is not a package: loaded from its file)."""

from __future__ import annotations

import pytest

from theta_sim.dataset.layout import KEYPOINT_COLUMNS, KEYPOINTS_CSV
from theta_sim.errors import ThetaSimError
from theta_sim.joints import JOINT_NAMES


def test_error_by_visibility_counts_the_views_that_see_what_each_joint_moves(load_script, tmp_path):
    script = load_script("error_by_visibility")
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


def test_crop_margins_scores_the_policys_own_margin_as_the_pipeline_does(load_script, tiny_data, monkeypatch,
                                                                         capsys):
    import numpy as np

    from theta_sim.dataset.labels import load_labels
    from theta_sim.perception.evaluate import read_views
    from theta_sim.perception.policy import Policy

    script = load_script("crop_margins")
    monkeypatch.setattr("sys.argv", ["crop_margins.py", str(tiny_data), "--margins", "1.3", "--max-samples", "3"])
    assert script.main() == 0
    lines = capsys.readouterr().out.splitlines()
    policy = Policy()
    records = load_labels(tiny_data).records[:3]
    error = np.mean([np.abs(policy.predict(read_views(tiny_data, r)).angles - r.angles) for r in records])
    assert lines[1].startswith(f"margin {policy.crop.margin:g} (the policy's own): all {error:.2f}")
    assert lines[2].startswith("margin 1.3: all ")
    assert [line.split(",")[0] for line in lines[3:]] == [f"margins {policy.crop.margin:g} + 1.3"] * 2


def test_crop_margins_refuses_a_policy_without_a_crop(load_script, tiny_policy, monkeypatch, capsys):
    script = load_script("crop_margins")
    monkeypatch.setattr("sys.argv", ["crop_margins.py", str(tiny_policy.parent), "--policy", str(tiny_policy)])
    assert script.main() == 2
    assert "not hand crops" in capsys.readouterr().err


def test_keypoint_ceiling_recovers_a_camera_and_a_point_exactly(load_script):
    import numpy as np

    script = load_script("keypoint_ceiling")
    rng = np.random.default_rng(0)
    # a camera 0.5 m out along x looking back at the origin: focal 300 px, principal point (160, 120)
    rotation = np.array([[0.0, -1.0, 0.0], [0.0, 0.0, -1.0], [-1.0, 0.0, 0.0]])  # rows: image right, down, forward
    camera = np.diag([300.0, 300.0, 1.0]) @ np.column_stack([rotation, -rotation @ [0.5, 0.0, 0.0]])
    camera[:2] += np.outer([160.0, 120.0], camera[2])
    points = rng.uniform(-0.1, 0.1, (21, 3))
    homogeneous = np.column_stack([points, np.ones(21)]) @ camera.T
    pixels = homogeneous[:, :2] / homogeneous[:, 2:]
    fitted = script.fit_projection(points, pixels)
    assert np.allclose(fitted / fitted[2, 3], camera / camera[2, 3], atol=1e-9)
    assert script.reprojection_px(fitted, points, pixels).max() < 1e-6
    # a second view from the side: the point comes back from its two pixels
    side = np.diag([300.0, 300.0, 1.0]) @ np.column_stack([rotation @ np.array([[0.0, 1.0, 0.0], [-1.0, 0.0, 0.0],
                                                                                [0.0, 0.0, 1.0]]).T,
                                                            [0.0, 0.0, 0.5]])
    side[:2] += np.outer([160.0, 120.0], side[2])
    seen = [np.append(points[3], 1.0) @ p.T for p in (camera, side)]
    point = script.triangulate([camera, side], [s[:2] / s[2] for s in seen])
    assert np.allclose(point, points[3], atol=1e-9)


def test_keypoint_ceiling_gives_back_the_labels_without_noise_and_loses_them_with_it(load_script, tiny_data,
                                                                                     monkeypatch, capsys):
    script = load_script("keypoint_ceiling")
    monkeypatch.setattr("sys.argv", ["keypoint_ceiling.py", str(tiny_data), "--noise", "0", "2"])
    assert script.main() == 0
    table = [[c.strip() for c in line.strip("|").split("|")] for line in capsys.readouterr().out.splitlines()[3:]]
    rows = {tuple(cells[:2]): [float(c) for c in cells[2:]] for cells in table}
    # gestures and random poses: the labels come back, but for the pixels' 3 decimals in 48x48 views
    assert max(rows[("exact cameras", "0")][:2]) <= 0.05
    assert min(rows[("exact cameras", "2")][:2]) > 0.5
    assert min(rows[("one calibration", "0")][:2]) > 0.0  # the renderer jitters each sample's cameras

    monkeypatch.setattr("sys.argv", ["keypoint_ceiling.py", str(tiny_data), "--noise", "-1"])
    assert script.main() == 2
    assert "--noise" in capsys.readouterr().err
