"""Datasheet tests of the twin: it reaches gestures, its springs open it, each servo moves only its own joints."""

from __future__ import annotations

import numpy as np
import pytest

from theta_sim.actuation.calibration import load_calibration
from theta_sim.actuation.sim import SimHand
from theta_sim.gestures import load_gestures
from theta_sim.joints import JOINT_NAMES, SIDEWAYS_JOINT_NAMES, joint_index
from theta_sim.twin.contacts import touching_digits
from theta_sim.twin.dimensions import SERVOS

GESTURES = load_gestures()
THUMB = [joint_index(n) for n in JOINT_NAMES if n.startswith("thumb_")]
FINGER_JOINTS = [joint_index(n) for n in JOINT_NAMES if not n.startswith("thumb_")]
REACH_TOLERANCE_DEG = 3.0  # issue 2: MCPs within 3 deg of the command after 1 s


def _expected(sim_hand, command) -> np.ndarray:
    """What the cables can set: the command with each digit's PIP and DIP at their mean (the shared tendon)."""
    return sim_hand.servo_map.joint_angles(sim_hand.servo_map.servo_angles(np.asarray(command, dtype=float)))


@pytest.mark.parametrize("gesture", GESTURES, ids=lambda g: g.name)
def test_gesture_is_reached_within_a_second_unless_a_contact_holds_the_digit(sim_hand, gesture):
    sim_hand.send(gesture.angles)
    sim_hand.settle(1.0)
    error = np.abs(sim_hand.read() - _expected(sim_hand, gesture.angles))
    touching = touching_digits(*sim_hand.simulation())
    for name, amount in zip(JOINT_NAMES, error):
        # The thumb folds onto the palm or onto curled fingers in many gestures, as the DexHand's would: a digit
        # stopped by another part of the hand is physics. Every other joint is where its cables put it.
        if name.split("_")[0] not in touching:
            assert amount <= REACH_TOLERANCE_DEG, (name, round(float(amount), 1), sorted(touching))


@pytest.mark.parametrize("gesture", GESTURES, ids=lambda g: g.name)
def test_without_contacts_every_gesture_is_reached_within_a_second(sim_hand, gesture):
    import mujoco

    sim_hand.model.opt.disableflags |= mujoco.mjtDisableBit.mjDSBL_CONTACT
    sim_hand.send(gesture.angles)
    sim_hand.settle(1.0)
    # MCPs within 3 deg; PIP/DIP within 3 deg of their mean, the documented coupling error.
    error = np.abs(sim_hand.read() - _expected(sim_hand, gesture.angles))
    assert np.all(error <= REACH_TOLERANCE_DEG), dict(zip(JOINT_NAMES, error.round(1)))


def _make_a_fist(sim_hand) -> None:
    """Fingers first, then the thumb folds onto them (all at once, the thumb would block the index finger)."""
    fingers_only = np.full(len(JOINT_NAMES), 90.0)
    fingers_only[THUMB] = 180.0
    sim_hand.send(fingers_only)
    sim_hand.settle(0.5)
    sim_hand.send([90.0] * 15)
    sim_hand.settle(0.5)


def test_springs_open_the_hand_when_every_servo_is_slack(sim_hand):
    _make_a_fist(sim_hand)
    assert np.all(sim_hand.read()[FINGER_JOINTS] < 100)
    sim_hand.slack()
    sim_hand.settle(1.0)
    assert np.all(sim_hand.read() >= 170), dict(zip(JOINT_NAMES, sim_hand.read().round(1)))


def test_slack_opens_a_hand_with_inverted_servos():
    # dexhand-example mounts the ulnar knuckle servos mirrored: slack means turning them *up* to their maximum.
    with SimHand(calibration=load_calibration("dexhand-example")) as hand:
        hand.send([90.0] * 15)
        hand.settle(1.0)
        hand.slack()
        hand.settle(1.0)
        assert np.all(hand.read() >= 170)


def test_a_fist_closes_within_half_a_second_and_the_thumb_rests_on_it(sim_hand):
    fingers_only = np.full(len(JOINT_NAMES), 90.0)
    fingers_only[THUMB] = 180.0
    sim_hand.send(fingers_only)
    sim_hand.settle(0.5)
    assert np.all(sim_hand.read()[FINGER_JOINTS] <= 95)
    sim_hand.send([90.0] * 15)
    sim_hand.settle(0.5)
    # The DexHand's thumb is longer than a human's: at full flexion it lies on the curled index and middle fingers
    # and stops there, short of 90 deg, without opening them.
    reached = sim_hand.read()
    assert np.all(reached[FINGER_JOINTS] <= 95)
    assert reached[joint_index("thumb_mcp")] < 160 and {"thumb", "index"} <= touching_digits(*sim_hand.simulation())


@pytest.mark.parametrize("servo", SERVOS, ids=lambda s: s.name)
def test_each_servo_moves_its_own_joints_and_no_others(sim_hand, servo):
    # Without gravity and contacts: a curled finger's weight tips its other joints by ~1 deg against their springs
    # (cables cannot push), and a finger abducted into its neighbour pushes it; both are physics, not cross-talk
    # between servos, which is what this test looks for.
    import mujoco

    sim_hand.model.opt.gravity[:] = 0
    sim_hand.model.opt.disableflags |= mujoco.mjtDisableBit.mjDSBL_CONTACT
    horns = np.array([c.offset_deg for c in sim_hand.calibration.ordered()])  # every cable just taut
    index = [s.name for s in SERVOS].index(servo.name)
    horns[index] += 30.0 * sim_hand.calibration.ordered()[index].direction  # pull this one cable by 30 deg of horn
    sim_hand.send_servos(horns)
    sim_hand.settle(1.0)
    moved = np.concatenate([180 - sim_hand.read(), np.abs(sim_hand.read_sideways_deg())])
    names = JOINT_NAMES + SIDEWAYS_JOINT_NAMES
    expected = set(servo.joints)
    sideways = [joint for joint in servo.joints if joint in SIDEWAYS_JOINT_NAMES]  # a knuckle servo's one
    if sideways:
        assert sim_hand.read_sideways_deg()[SIDEWAYS_JOINT_NAMES.index(sideways[0])] != 0
    for name, amount in zip(names, moved):
        if name in expected:
            assert amount > 3.0, f"{servo.name} should move {name}"
        else:
            assert amount < 0.05, f"{servo.name} moved {name} by {amount:.2f} deg"
