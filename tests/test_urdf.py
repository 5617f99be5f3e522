"""The URDF export agrees with the MuJoCo model it is built from: joints, limits, fingertip kinematics, meshes."""

from __future__ import annotations

import xml.etree.ElementTree as ET
from pathlib import Path

import mujoco
import numpy as np
import pytest
import trimesh
import yourdfpy

from theta_sim.errors import ThetaSimError
from theta_sim.joints import SIDEWAYS_JOINT_NAMES, DIGITS, JOINT_NAMES
from theta_sim.twin.mjcf import build_hand_xml
from theta_sim.twin.urdf import DEFAULT_MODEL, export_urdf

TIPS = tuple(f"{digit}_tip" for digit in DIGITS)
NUM_POSES = 20


@pytest.fixture(scope="module")
def model() -> mujoco.MjModel:
    return mujoco.MjModel.from_xml_path(str(DEFAULT_MODEL))


@pytest.fixture(scope="module")
def urdf_path(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return export_urdf(tmp_path_factory.mktemp("urdf") / "dexhand_right.urdf")


@pytest.fixture(scope="module")
def urdf(urdf_path: Path) -> yourdfpy.URDF:
    return yourdfpy.URDF.load(str(urdf_path), build_scene_graph=True, load_meshes=True)


def _mujoco_tips(model: mujoco.MjModel, data: mujoco.MjData, pose: dict[str, float]) -> dict[str, np.ndarray]:
    """4x4 pose of each fingertip site in the palm frame after setting ``pose`` (joint name -> rad)."""
    data.qpos[:] = model.qpos0
    for name, value in pose.items():
        data.qpos[model.jnt_qposadr[model.joint(name).id]] = value
    mujoco.mj_kinematics(model, data)
    palm = model.body("palm").id
    palm_rot, palm_pos = data.xmat[palm].reshape(3, 3), data.xpos[palm]
    tips = {}
    for tip in TIPS:
        site = model.site(tip).id
        transform = np.eye(4)
        transform[:3, :3] = palm_rot.T @ data.site_xmat[site].reshape(3, 3)
        transform[:3, 3] = palm_rot.T @ (data.site_xpos[site] - palm_pos)
        tips[tip] = transform
    return tips


def test_actuated_joints_and_limits_match_mujoco(urdf: yourdfpy.URDF, model: mujoco.MjModel) -> None:
    assert set(urdf.actuated_joint_names) == set(JOINT_NAMES) | set(SIDEWAYS_JOINT_NAMES)
    assert len(urdf.actuated_joint_names) == 20
    for name in urdf.actuated_joint_names:
        joint = urdf.joint_map[name]
        assert joint.type == "revolute"
        lower, upper = model.jnt_range[model.joint(name).id]
        assert joint.limit.lower == pytest.approx(lower, abs=1e-12)
        assert joint.limit.upper == pytest.approx(upper, abs=1e-12)
        assert joint.limit.effort > 0 and joint.limit.velocity > 0


def test_links_and_fixed_joints(urdf: yourdfpy.URDF, model: mujoco.MjModel) -> None:
    bodies = {model.body(b).name for b in range(1, model.nbody)}
    assert set(urdf.link_map) == bodies | set(TIPS)
    assert urdf.base_link == "palm"
    for tip in TIPS:
        assert urdf.joint_map[f"{tip}_fixed"].type == "fixed"


def _assert_fk_matches(urdf: yourdfpy.URDF, model: mujoco.MjModel) -> None:
    """Fingertip poses in the palm frame agree for NUM_POSES random poses within the joint limits."""
    data = mujoco.MjData(model)
    rng = np.random.default_rng(20240611)
    names = list(urdf.actuated_joint_names)
    lows = np.array([model.jnt_range[model.joint(n).id][0] for n in names])
    highs = np.array([model.jnt_range[model.joint(n).id][1] for n in names])
    seen = []
    for _ in range(NUM_POSES):
        pose = dict(zip(names, rng.uniform(lows, highs)))
        urdf.update_cfg(pose)
        expected = _mujoco_tips(model, data, pose)
        for tip in TIPS:
            got = urdf.get_transform(tip, "palm")
            np.testing.assert_allclose(got[:3, 3], expected[tip][:3, 3], rtol=0, atol=1e-6, err_msg=tip)
            np.testing.assert_allclose(got[:3, :3], expected[tip][:3, :3], rtol=0, atol=1e-9, err_msg=tip)
        seen.append(np.concatenate([expected[tip][:3, 3] for tip in TIPS]))
    # The poses must really move the fingertips (centimetres), or the comparison above would prove nothing.
    assert np.ptp(np.array(seen), axis=0).max() > 0.02


def test_fingertip_kinematics_match_mujoco(urdf: yourdfpy.URDF, model: mujoco.MjModel) -> None:
    _assert_fk_matches(urdf, model)


def test_hinges_off_the_body_origin_are_exported(tmp_path: Path) -> None:
    # The DexHand's hinges sit at their body origins; move every one off it so the jnt_pos handling is exercised.
    root = ET.fromstring(build_hand_xml())
    for joint in root.iter("joint"):
        if joint.get("name"):
            joint.set("pos", "0.002 -0.003 0.004")
    xml = tmp_path / "offset_hinges.xml"
    xml.write_text(ET.tostring(root, encoding="unicode"))
    model = mujoco.MjModel.from_xml_path(str(xml))
    assert np.all(model.jnt_pos != 0)
    urdf = yourdfpy.URDF.load(str(export_urdf(tmp_path / "offset.urdf", xml)), build_scene_graph=True)
    _assert_fk_matches(urdf, model)


def test_visual_meshes_exist_and_are_plausible(urdf_path: Path, urdf: yourdfpy.URDF, model: mujoco.MjModel) -> None:
    with_visual = {model.body(model.geom_bodyid[g]).name for g in range(model.ngeom) if model.geom_group[g] == 2}
    assert with_visual, "the model should have visual geoms"
    for link in with_visual:
        stl = urdf_path.parent / "meshes" / f"{link}.stl"
        assert stl.is_file(), stl
        mesh = trimesh.load(stl, force="mesh")
        assert len(mesh.faces) > 0, link
        extents = mesh.bounding_box.extents
        assert np.all(extents > 1e-3) and np.all(extents < 0.2), (link, extents)
        assert [v.geometry.mesh.filename for v in urdf.link_map[link].visuals] == [f"meshes/{link}.stl"]


def test_total_mass_matches_mujoco(urdf: yourdfpy.URDF, model: mujoco.MjModel) -> None:
    mass = sum(link.inertial.mass for link in urdf.link_map.values() if link.inertial is not None)
    assert mass == pytest.approx(model.body_mass.sum(), rel=1e-12)


def test_inertia_in_palm_frame_matches_mujoco(urdf: yourdfpy.URDF, model: mujoco.MjModel) -> None:
    data = mujoco.MjData(model)
    names = list(urdf.actuated_joint_names)
    pose = dict(zip(names, np.random.default_rng(7).uniform(0.1, 0.3, len(names))))
    urdf.update_cfg(pose)
    _mujoco_tips(model, data, pose)  # sets qpos and runs mj_kinematics
    palm = model.body("palm").id
    palm_rot, palm_pos = data.xmat[palm].reshape(3, 3), data.xpos[palm]
    for body in range(1, model.nbody):
        if model.body_mass[body] == 0:
            continue
        link = urdf.link_map[model.body(body).name]
        frame = urdf.get_transform(link.name, "palm") @ link.inertial.origin
        np.testing.assert_allclose(frame[:3, 3], palm_rot.T @ (data.xipos[body] - palm_pos), atol=1e-9)
        principal = palm_rot.T @ data.ximat[body].reshape(3, 3)
        expected = principal @ np.diag(model.body_inertia[body]) @ principal.T
        got = frame[:3, :3] @ link.inertial.inertia @ frame[:3, :3].T
        np.testing.assert_allclose(got, expected, rtol=0, atol=1e-12 * model.body_inertia[body].max() + 1e-15)


def test_missing_output_directory_is_created(tmp_path: Path) -> None:
    path = export_urdf(tmp_path / "missing" / "hand.urdf")
    assert path.is_file() and (path.parent / "meshes" / "palm.stl").is_file()


def test_output_path_that_is_a_directory_raises(tmp_path: Path) -> None:
    with pytest.raises(ThetaSimError, match="is a directory"):
        export_urdf(tmp_path)
