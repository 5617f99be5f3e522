"""Menagerie-style checks of assets/dexhand: files present, XML up to date, scenes survive random servo commands."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from theta_sim.joints import SIDEWAYS_JOINT_NAMES, JOINT_NAMES
from theta_sim.twin import mjcf
from theta_sim.twin.cameras import CAMERA_NAMES, RIG_RADIUS
from theta_sim.twin.dimensions import SERVO_NAMES, SERVOS
from theta_sim.twin.model import ASSET_DIR, HAND_XML, LEFT_HAND_XML, SCENE_XML

MODEL_FILES = ("dexhand_right.xml", "scene.xml", "dexhand_left.xml", "scene_left.xml", "README.md", "LICENSE",
               "CHANGELOG.md", "dexhand.png")
SCENES = tuple(sorted(ASSET_DIR.glob("*.xml")))  # every MJCF in the folder, so a new scene is tested too


@pytest.mark.parametrize("name", MODEL_FILES)
def test_model_folder_has_file(name):
    path = ASSET_DIR / name
    assert path.is_file() and path.stat().st_size > 0, f"{path} is missing or empty"


@pytest.mark.parametrize("side", mjcf.SIDES)
def test_generated_xml_is_up_to_date(side):
    hand, scene = ASSET_DIR / mjcf.HAND_FILES[side], ASSET_DIR / mjcf.SCENE_FILES[side]
    assert hand.read_text() == mjcf.build_hand_xml(side), "run `make model` after editing twin/dimensions.py"
    assert scene.read_text() == mjcf.build_scene_xml(side), "run `make model` after editing twin/dimensions.py"


def test_left_hand_is_the_mirror_image_of_the_right():
    right, left = (mujoco.MjModel.from_xml_path(str(p)) for p in (HAND_XML, LEFT_HAND_XML))
    right_data, left_data = mujoco.MjData(right), mujoco.MjData(left)
    rng = np.random.default_rng(2)
    for _ in range(10):
        right_data.qpos[:] = rng.uniform(*right.jnt_range.T)
        left_data.qpos[:] = right_data.qpos  # same joint order and ranges on both sides
        mujoco.mj_kinematics(right, right_data)
        mujoco.mj_kinematics(left, left_data)
        np.testing.assert_allclose(left_data.site_xpos, right_data.site_xpos * [1, -1, 1], atol=1e-9)
    assert right.body_mass.sum() == pytest.approx(left.body_mass.sum())


@pytest.mark.parametrize("path", (HAND_XML, LEFT_HAND_XML), ids=lambda p: p.name)
def test_joints_actuators_and_tendons_are_named(path):
    model = mujoco.MjModel.from_xml_path(str(path))
    joints = [model.joint(i).name for i in range(model.njnt)]
    assert set(joints) == set(JOINT_NAMES) | set(SIDEWAYS_JOINT_NAMES)
    assert [j for j in joints if j in JOINT_NAMES] == list(JOINT_NAMES), "model order differs from JOINT_NAMES"
    assert model.nu == 15
    assert [model.actuator(i).name for i in range(model.nu)] == list(SERVO_NAMES)
    for i in range(model.nu):  # every motor pulls a tendon; none acts on a joint directly
        assert model.actuator_trntype[i] == mujoco.mjtTrn.mjTRN_TENDON
        assert model.tendon(model.actuator_trnid[i, 0]).name == SERVO_NAMES[i]
    assert all(model.jnt_stiffness[model.joint(j).id] > 0 for j in joints), "every joint needs a return spring"


def test_servo_forces_only_pull():
    model = mujoco.MjModel.from_xml_path(str(HAND_XML))
    assert np.all(model.actuator_forcerange[:, 0] == 0) and np.all(model.actuator_forcerange[:, 1] > 0)


def test_cameras_sit_on_the_rig_circle_120_degrees_apart():
    model = mujoco.MjModel.from_xml_path(str(SCENE_XML))
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    centre = np.array([0, 0, mjcf.hand_centre_height()])
    directions = []
    for name in CAMERA_NAMES:
        cam = model.camera(name)
        offset = data.cam(name).xpos - centre
        assert np.linalg.norm(offset) == pytest.approx(RIG_RADIUS, abs=1e-7)
        view = -data.cam(name).xmat.reshape(3, 3)[:, 2]  # cameras look along their -z
        assert np.allclose(view, -offset / np.linalg.norm(offset), atol=1e-6), f"{name} is not aimed at the hand"
        assert tuple(model.cam_resolution[cam.id]) == (640, 480)
        directions.append(offset / np.linalg.norm(offset))
    for a in range(3):
        for b in range(a + 1, 3):
            assert np.degrees(np.arccos(directions[a] @ directions[b])) == pytest.approx(120, abs=1e-4)


@pytest.mark.parametrize("scene", SCENES, ids=lambda p: p.name)
def test_scene_survives_random_full_range_servo_commands(scene):
    model = mujoco.MjModel.from_xml_path(str(scene))
    data = mujoco.MjData(model)
    rng = np.random.default_rng(0)
    low, high = model.actuator_ctrlrange.T
    steps_per_command = 25  # a new random target every 50 ms
    for step in range(int(1.0 / model.opt.timestep)):
        if step % steps_per_command == 0:
            data.ctrl[:] = rng.uniform(low, high)
        mujoco.mj_step(model, data)
    assert [w.number for w in data.warning] == [0] * len(data.warning), "MuJoCo warned during random commands"
    assert np.all(np.isfinite(data.qpos))


def test_every_servo_spec_has_a_tendon_with_its_moment_arms():
    model = mujoco.MjModel.from_xml_path(str(HAND_XML))
    data = mujoco.MjData(model)
    rng = np.random.default_rng(1)
    data.qpos[:] = rng.uniform(0, 0.3, model.nq)
    mujoco.mj_forward(model, data)
    for servo in SERVOS:
        expected = sum(arm * data.joint(joint).qpos[0] for joint, arm in servo.pulls)
        assert data.ten_length[model.tendon(servo.name).id] == pytest.approx(expected, abs=1e-12)
