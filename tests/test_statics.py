"""The resting-pose model behind Sent.joints: slack cables, joint stops, and agreement with the simulated hand."""

from __future__ import annotations

import numpy as np
import pytest

from theta_sim.actuation import servo_map
from theta_sim.actuation.statics import SpringStatics
from theta_sim.joints import JOINT_NAMES
from theta_sim.twin.dimensions import SERVO_NAMES

LOWER, UPPER = servo_map.joint_limits()
STATICS = SpringStatics(servo_map.moment_arm_matrix(), servo_map.stiffness_vector(), LOWER, UPPER)


def test_every_slack_cable_leaves_the_hand_straight():
    np.testing.assert_array_equal(STATICS.settle(np.full(15, -0.01)), 0.0)


def test_overpulled_cables_hold_their_joints_at_the_stop():
    flexion = STATICS.settle(np.full(15, 0.05))  # 50 mm: far past what a right angle takes up
    np.testing.assert_allclose(flexion[: len(JOINT_NAMES)], np.pi / 2, atol=1e-9)


def test_one_sided_knuckle_pull_abducts_towards_its_side():
    pulls = np.zeros(15)
    pulls[SERVO_NAMES.index("index_knuckle_ulnar")] = 0.004
    flexion = dict(zip(servo_map.MODEL_JOINTS, STATICS.settle(pulls)))
    assert flexion["index_abduction"] > 0 and flexion["index_mcp"] > 0  # + abduction = towards the pinky
    assert 0.008 * flexion["index_mcp"] + 0.006 * flexion["index_abduction"] == pytest.approx(0.004, abs=1e-6)


def test_group_solver_agrees_with_the_exact_path_where_both_apply():
    rng = np.random.default_rng(3)
    for _ in range(20):
        command = rng.uniform(95, 175, 15)
        pulls = servo_map.cable_pulls_for(command)
        exact = STATICS.settle(pulls)
        by_group = np.zeros_like(exact)
        for group in STATICS.groups:
            by_group[list(group.joints)] = STATICS._settle_group(group, pulls[list(group.cables)])
        np.testing.assert_allclose(by_group, exact, atol=1e-5)


def _one_sided(hand, pulls_deg: dict[str, float]) -> np.ndarray:
    horns = np.array([c.offset_deg for c in hand.calibration.ordered()])
    for name, degrees in pulls_deg.items():
        horns[SERVO_NAMES.index(name)] += degrees
    return horns


@pytest.mark.parametrize("pulls_deg", [
    {"index_knuckle_ulnar": 30.0},
    {"middle_knuckle_radial": 80.0, "middle_knuckle_ulnar": 20.0},
    {"ring_tendon": 200.0},  # clamped by the calibration, still past the stops
    {name: 300.0 for name in SERVO_NAMES},  # every servo at its calibrated maximum
], ids=["ulnar only", "unequal knuckles", "tendon past the stops", "all at maximum"])
def test_sent_joints_predict_where_the_twin_settles(sim_hand, pulls_deg):
    import mujoco

    # The statics model has no gravity and no contacts (every servo at its maximum folds the thumb onto the fingers).
    sim_hand.model.opt.gravity[:] = 0
    sim_hand.model.opt.disableflags |= mujoco.mjtDisableBit.mjDSBL_CONTACT
    sent = sim_hand.send_servos(_one_sided(sim_hand, pulls_deg))
    sim_hand.settle(1.5)
    # Within 2.5 deg: the twin's servos are stiff springs, not rigid, and its joint stops are soft.
    np.testing.assert_allclose(sim_hand.read(), sent.joints, atol=2.5)
    assert np.all(sent.joints >= 90.0)

