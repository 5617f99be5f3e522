"""The generated twin against its dimension table (theta_sim/twin/dimensions.py, numbers from the DexHand URDF).

Every finger hinge must lie on the table's hinge line within 1 mm with its axis within 1 degree, the fingertips
where the tip meshes end, the phalanges as wide as the meshes, the palm box as the table says; the left hand is
the mirror of the right. With a local copy of the DexHand URDF package (THETA_DEXHAND_DESCRIPTION=DIR), the table
itself is checked against the URDF too; the package is not ours to ship, so CI runs without it.
"""

from __future__ import annotations

import os
from pathlib import Path

import mujoco
import numpy as np
import pytest

from theta_sim.joints import DIGITS, FINGERS
from theta_sim.twin import dimensions as dims
from theta_sim.twin.model import HAND_XML, LEFT_HAND_XML

MIRROR = np.array([1.0, -1.0, 1.0])
HINGE_TOLERANCE_M = 0.001
AXIS_TOLERANCE_DEG = 1.0


def _palm_frame(path: Path):
    model = mujoco.MjModel.from_xml_path(str(path))
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    origin = data.body("palm").xpos.copy()  # the palm body is not rotated
    return model, data, origin


def _line_distance(point, on_line, axis) -> float:
    axis = np.asarray(axis) / np.linalg.norm(axis)
    offset = np.asarray(point) - np.asarray(on_line)
    return float(np.linalg.norm(offset - offset.dot(axis) * axis))


def _angle_deg(a, b) -> float:
    a, b = np.asarray(a) / np.linalg.norm(a), np.asarray(b) / np.linalg.norm(b)
    return float(np.degrees(np.arccos(np.clip(a.dot(b), -1.0, 1.0))))


def _hinges(finger: dims.FingerDims) -> dict[str, tuple]:
    return {"abduction": (finger.abduction_pos, finger.abduction_axis), "mcp": (finger.mcp_pos, finger.flexion_axis),
            "pip": (finger.pip_pos, finger.flexion_axis), "dip": (finger.dip_pos, finger.flexion_axis)}


@pytest.mark.parametrize("side, path, flip", [("right", HAND_XML, np.ones(3)), ("left", LEFT_HAND_XML, MIRROR)])
@pytest.mark.parametrize("finger", FINGERS)
def test_every_finger_hinge_lies_on_the_tables_hinge_line(side, path, flip, finger):
    model, data, origin = _palm_frame(path)
    for joint, (pos, axis) in _hinges(dims.FINGER_DIMS[finger]).items():
        name = f"{finger}_{joint}"
        twin_pos, twin_axis = data.joint(name).xanchor - origin, data.joint(name).xaxis
        # The left hand is the right mirrored (y -> -y); a mirrored hinge axis turns the other way: a -> -M a.
        table_pos, table_axis = np.asarray(pos) * flip, (np.asarray(axis) if side == "right" else -MIRROR * axis)
        assert _line_distance(twin_pos, table_pos, table_axis) <= HINGE_TOLERANCE_M, name
        assert _angle_deg(twin_axis, table_axis) <= AXIS_TOLERANCE_DEG, name


def _turn(vector, axis, angle: float) -> np.ndarray:
    quat = np.zeros(4)
    mujoco.mju_axisAngle2Quat(quat, np.asarray(axis, dtype=float), angle)
    turned = np.zeros(3)
    mujoco.mju_rotVecQuat(turned, np.asarray(vector, dtype=float), quat)
    return turned


def _thumb_as_held() -> dims.FingerDims:
    """The table's thumb (URDF zero pose) with `thumb_yaw` at the calibrated rotation and `thumb_roll` at its
    centre, composed here with MuJoCo's quaternions rather than the generator's own code."""
    thumb, chain = dims.THUMB_DIMS, dims.THUMB_DIMS.chain

    def held(point, rolled=True):
        point = np.asarray(point, dtype=float)
        if rolled:
            point = chain.abduction_pos + _turn(point - chain.abduction_pos, chain.abduction_axis,
                                                dims.THUMB_ROLL_CENTRE_RAD)
        return thumb.rotation_pos + _turn(point - thumb.rotation_pos, thumb.rotation_axis, dims.THUMB_ROTATION_RAD)

    flexion = _turn(_turn(chain.flexion_axis, chain.abduction_axis, dims.THUMB_ROLL_CENTRE_RAD),
                    thumb.rotation_axis, dims.THUMB_ROTATION_RAD)
    return dims.FingerDims("thumb", held(chain.abduction_pos, False),
                           _turn(chain.abduction_axis, thumb.rotation_axis, dims.THUMB_ROTATION_RAD),
                           held(chain.mcp_pos), held(chain.pip_pos), held(chain.dip_pos), flexion, chain.widths,
                           chain.tip_length)


@pytest.mark.parametrize("side, path, flip", [("right", HAND_XML, np.ones(3)), ("left", LEFT_HAND_XML, MIRROR)])
def test_every_thumb_hinge_lies_on_the_urdfs_at_the_held_rotation(side, path, flip):
    model, data, origin = _palm_frame(path)
    for joint, (pos, axis) in _hinges(_thumb_as_held()).items():
        name = {"abduction": "thumb_roll"}.get(joint, f"thumb_{joint}")
        twin_pos, twin_axis = data.joint(name).xanchor - origin, data.joint(name).xaxis
        table_pos, table_axis = np.asarray(pos) * flip, (np.asarray(axis) if side == "right" else -MIRROR * axis)
        assert _line_distance(twin_pos, table_pos, table_axis) <= HINGE_TOLERANCE_M, name
        assert _angle_deg(twin_axis, table_axis) <= AXIS_TOLERANCE_DEG, name


def test_the_thumb_flexes_across_the_palm_towards_the_fingers():
    # Flexion swings the thumb tip down towards the palm face (-x), across towards the pinky (-y) and up towards the
    # fingertips (+z): the plane of the DexHand's thumb_pitch, not the palm plane the old twin's thumb curled in.
    model, data, origin = _palm_frame(HAND_XML)
    straight = data.site("thumb_tip").xpos.copy()
    data.joint("thumb_mcp").qpos = 0.5
    mujoco.mj_kinematics(model, data)
    moved = data.site("thumb_tip").xpos - straight
    assert moved[0] < -0.02 and moved[1] < -0.02 and moved[2] > 0.0, moved


def _digit_table(digit: str) -> dims.FingerDims:
    return _thumb_as_held() if digit == "thumb" else dims.FINGER_DIMS[digit]


@pytest.mark.parametrize("finger", DIGITS)
def test_fingertips_and_widths_follow_the_meshes(finger):
    model, data, origin = _palm_frame(HAND_XML)
    table = _digit_table(finger)
    assert data.site(f"{finger}_tip").xpos - origin == pytest.approx(
        _expected_tip(table), abs=HINGE_TOLERANCE_M)
    for segment, width in zip(("proximal", "middle", "distal"), table.widths):
        body = model.body(f"{finger}_{segment}").id
        radii = [model.geom_size[g][0] for g in range(model.ngeom)
                 if model.geom_bodyid[g] == body and model.geom_type[g] == mujoco.mjtGeom.mjGEOM_CAPSULE]
        assert len(radii) == 2 and radii == pytest.approx([width / 2] * 2), segment  # visual and collision


def _expected_tip(table: dims.FingerDims) -> np.ndarray:
    axis = np.asarray(table.flexion_axis) / np.linalg.norm(table.flexion_axis)
    along = np.subtract(table.dip_pos, table.pip_pos)
    along /= np.linalg.norm(along)
    return np.asarray(table.dip_pos) + along * table.tip_length - axis * table.widths[2] / 2


def test_the_palm_box_is_the_tables():
    model, data, origin = _palm_frame(HAND_XML)
    geom = model.geom("palm_collision")
    assert model.geom_size[geom.id] == pytest.approx(dims.PALM_HALF_SIZE)
    assert data.geom("palm_collision").xpos - origin == pytest.approx(dims.PALM_CENTRE)


def test_segment_lengths_are_the_urdfs():
    # The URDF's joint-to-joint lengths, index / middle / ring / pinky (mm), as the model README quotes them.
    proximal = [round(dims.FINGER_DIMS[f].proximal * 1000, 1) for f in FINGERS]
    middle = [round(dims.FINGER_DIMS[f].middle * 1000, 1) for f in FINGERS]
    assert proximal == pytest.approx([45.2, 47.5, 45.2, 40.8], abs=0.15)
    assert middle == pytest.approx([30.0, 31.5, 30.0, 27.0], abs=0.15)
    thumb = dims.THUMB_DIMS.chain  # 60.2 and 40.0 mm, thumb_pitch -> thumb_knuckle -> thumb_tip
    assert (thumb.proximal * 1000, thumb.middle * 1000) == pytest.approx((60.2, 40.0), abs=0.15)


DESCRIPTION = os.environ.get("THETA_DEXHAND_DESCRIPTION")


@pytest.mark.skipif(not DESCRIPTION, reason="set THETA_DEXHAND_DESCRIPTION to a local dexhand_description package")
def test_the_table_is_the_urdfs():
    import yourdfpy

    urdf = yourdfpy.URDF.load(str(Path(DESCRIPTION) / "urdf" / "dexhand-right.urdf"), load_meshes=False,
                              build_scene_graph=True)
    palm = np.linalg.inv(urdf.get_transform("index_bulk_1"))
    for finger in FINGERS:
        table = dims.FINGER_DIMS[finger]
        for joint, (pos, axis) in _hinges(table).items():
            urdf_name = {"abduction": "yaw", "mcp": "pitch", "pip": "knuckle", "dip": "tip"}[joint]
            urdf_joint = urdf.joint_map[f"{finger}_{urdf_name}"]
            child = palm @ urdf.get_transform(urdf_joint.child)
            urdf_axis = child[:3, :3] @ urdf_joint.axis * (-1 if joint == "abduction" else 1)
            assert _line_distance(pos, child[:3, 3], urdf_axis) <= 0.0002, (finger, joint)
            assert _angle_deg(axis, urdf_axis) <= 0.05, (finger, joint)
    # The thumb: its table at the URDF's zero pose, and as the twin holds it (thumb_yaw and thumb_roll turned).
    urdf_names = {"abduction": "thumb_roll", "mcp": "thumb_pitch", "pip": "thumb_knuckle", "dip": "thumb_tip"}
    for table, config in ((dims.THUMB_DIMS.chain, {}),
                          (_thumb_as_held(), {"thumb_yaw": dims.THUMB_ROTATION_RAD,
                                              "thumb_roll": dims.THUMB_ROLL_CENTRE_RAD})):
        urdf.update_cfg(config or {"thumb_yaw": 0.0, "thumb_roll": 0.0})
        palm = np.linalg.inv(urdf.get_transform("index_bulk_1"))
        for joint, (pos, axis) in _hinges(table).items():
            urdf_joint = urdf.joint_map[urdf_names[joint]]
            child = palm @ urdf.get_transform(urdf_joint.child)
            urdf_axis = child[:3, :3] @ urdf_joint.axis
            assert _line_distance(pos, child[:3, 3], urdf_axis) <= 0.0002, ("thumb", joint, config)
            assert _angle_deg(axis, urdf_axis) <= 0.05, ("thumb", joint, config)
    yaw = urdf.joint_map["thumb_yaw"]
    assert dims.THUMB_DIMS.rotation_range == pytest.approx((yaw.limit.lower, yaw.limit.upper), abs=1e-4)
