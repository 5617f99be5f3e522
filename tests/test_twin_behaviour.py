"""Datasheet tests of the twin: it reaches gestures, its springs open it, each servo moves only its own joints."""

from __future__ import annotations

import numpy as np
import pytest

from theta_sim.actuation.calibration import load_calibration
from theta_sim.actuation.sim import SimHand
from theta_sim.gestures import load_gestures
from theta_sim.joints import ABDUCTION_JOINT_NAMES, FINGERS, JOINT_NAMES, joint_index
from theta_sim.twin.dimensions import SERVOS

GESTURES = load_gestures()
MCP = [joint_index(n) for n in JOINT_NAMES if n.endswith("_mcp")]
PIP_DIP = [joint_index(n) for n in JOINT_NAMES if not n.endswith("_mcp")]
REACH_TOLERANCE_DEG = 3.0  # issue 2: MCPs within 3 deg of the command after 1 s


@pytest.mark.parametrize("gesture", GESTURES, ids=lambda g: g.name)
def test_gesture_is_reached_within_a_second(sim_hand, gesture):
    sim_hand.send(gesture.angles)
    sim_hand.settle(1.0)
    reached, command = sim_hand.read(), np.array(gesture.angles)
    assert np.all(np.abs(reached[MCP] - command[MCP]) <= REACH_TOLERANCE_DEG)
    # PIP/DIP: within the documented coupling error (|pip - dip| / 2 for a finger, 0 for the thumb) plus 3 deg.
    allowed = np.full(len(JOINT_NAMES), REACH_TOLERANCE_DEG)
    for finger in FINGERS:
        pip, dip = joint_index(f"{finger}_pip"), joint_index(f"{finger}_dip")
        allowed[[pip, dip]] += abs(command[pip] - command[dip]) / 2
    assert np.all(np.abs(reached[PIP_DIP] - command[PIP_DIP]) <= allowed[PIP_DIP])


def test_springs_open_the_hand_when_every_servo_is_slack(sim_hand):
    sim_hand.send([90.0] * 15)
    sim_hand.settle(1.0)
    assert np.all(sim_hand.read() < 100)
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


def test_a_fist_closes_within_half_a_second(sim_hand):
    sim_hand.send([90.0] * 15)
    sim_hand.settle(0.5)
    assert np.all(sim_hand.read() <= 95)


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
    moved = np.concatenate([180 - sim_hand.read(), np.abs(sim_hand.read_abduction_deg())])
    names = JOINT_NAMES + ABDUCTION_JOINT_NAMES
    expected = set(servo.joints)
    if servo.name.endswith(("_radial", "_ulnar")):
        assert sim_hand.read_abduction_deg()[ABDUCTION_JOINT_NAMES.index(f"{servo.digit}_abduction")] != 0
    for name, amount in zip(names, moved):
        if name in expected:
            assert amount > 3.0, f"{servo.name} should move {name}"
        else:
            assert amount < 0.05, f"{servo.name} moved {name} by {amount:.2f} deg"
