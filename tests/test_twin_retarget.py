"""Pinch retargeting (theta_sim/twin/retarget.py): the operator's pinches close on the DexHand, and nothing else moves.

The gesture table's touching gestures leave the twin's thumb tip 25-56 mm from the fingertip with their own angles
(a person's thumb); retargeted, every one the DexHand can reach closes within 10 mm, jittered as the datasets jitter,
kinematically and in the simulated hand with its contacts. The little finger stays out of reach, and every other
command passes through unchanged.
"""

from __future__ import annotations

import numpy as np
import pytest

from theta_sim.gestures import find_gesture, load_gestures
from theta_sim.operator.contacts import CONTACT_TOLERANCE_M, PINCH_CONTACTS
from theta_sim.twin.pinch import pose_kinematically, tip_gap
from theta_sim.twin.retarget import PinchRetarget

GESTURES = load_gestures()
CLOSES = ("Pinch Thumb-Index", "Pinch Thumb-Middle", "Pinch Thumb-Ring", "OK Sign", "Pinch Thumb-Two-Finger")
JITTER_DEG = 5.0  # the gesture datasets' jitter


@pytest.fixture(scope="module")
def retarget():
    return PinchRetarget()


@pytest.fixture(scope="module")
def twin():
    import mujoco

    from theta_sim.twin import mjcf

    model = mujoco.MjModel.from_xml_string(mjcf.build_hand_xml("right"))
    return model, mujoco.MjData(model)


def _gap(twin, command, fingers) -> float:
    """Thumb tip to fingertip where the full cable statics settle the twin for ``command`` (no contacts)."""
    pose_kinematically(*twin, command)
    return tip_gap(twin[1], fingers)


def test_every_touching_gesture_but_the_little_fingers_can_be_closed(retarget):
    assert {e.name for e in retarget.examples} == set(CLOSES)
    assert [e.name for e in retarget.unreachable] == ["Pinch Thumb-Pinky"]
    assert retarget.unreachable[0].gap_m > 0.015  # far out of reach, not a near miss


@pytest.mark.parametrize("name", CLOSES)
def test_a_retargeted_pinch_closes_with_its_jitter(retarget, twin, name):
    gesture, fingers = find_gesture(GESTURES, name), PINCH_CONTACTS[name]
    table = np.array(gesture.angles)
    assert _gap(twin, table, fingers) > 0.020  # as the table has it, the DexHand's thumb misses
    rng = np.random.default_rng(sum(map(ord, name)))
    commands = [table] + [np.clip(table + rng.uniform(-JITTER_DEG, JITTER_DEG, table.size), 90, 180)
                          for _ in range(8)]
    gaps = [_gap(twin, retarget(command), fingers) for command in commands]
    assert max(gaps) <= CONTACT_TOLERANCE_M, np.round(np.array(gaps) * 1000, 1)


def test_commands_away_from_the_touching_gestures_pass_unchanged(retarget):
    touching = set(PINCH_CONTACTS)
    for gesture in GESTURES:
        if gesture.name not in touching:
            assert np.array_equal(retarget(np.array(gesture.angles)), gesture.angles), gesture.name
    rng = np.random.default_rng(0)
    for command in rng.uniform(90, 180, (50, 15)):  # random poses lie far from every gesture
        assert np.array_equal(retarget(command), command)


def test_only_the_thumb_and_the_touched_fingers_move(retarget):
    for example in retarget.examples:
        moved = np.flatnonzero(~np.isclose(retarget(example.operator_deg), example.operator_deg))
        assert set(moved) <= set(example.digit_joints), example.name


def test_the_move_fades_in_without_a_jump(retarget):
    """Walking from the open palm into a pinch, the output changes as smoothly as the command (a discontinuity
    would jump by the whole move, 30 degrees and more)."""
    start = np.array(find_gesture(GESTURES, "Open Palm").angles)
    pinch = retarget.examples[[e.name for e in retarget.examples].index("Pinch Thumb-Index")]
    path = [start + t * (pinch.operator_deg - start) for t in np.linspace(0.0, 1.0, 241)]
    outputs = np.array([retarget(command) for command in path])
    weights = np.array([retarget.weights(command)[retarget.examples.index(pinch)] for command in path])
    assert weights[0] == 0.0 and weights[-1] == 1.0 and np.all(np.diff(weights) >= -1e-12)
    full_move = np.abs(outputs[-1] - path[-1]).max()
    assert full_move > 25.0
    assert np.abs(np.diff(outputs, axis=0)).max() < full_move / 5


def test_the_same_command_gives_the_same_angles_whatever_came_before(retarget):
    pinch = np.array(find_gesture(GESTURES, "Pinch Thumb-Middle").angles)
    first = retarget(pinch)
    retarget(np.array(find_gesture(GESTURES, "OK Sign").angles))
    assert np.array_equal(retarget(pinch), first)


@pytest.mark.parametrize("name", CLOSES)
def test_a_retargeting_twin_closes_the_pinch_with_its_contacts(sim_hand, retarget, name):
    """The hand hook: sent as the table has it, the twin retargets and the tips meet in the physics."""
    gesture, fingers = find_gesture(GESTURES, name), PINCH_CONTACTS[name]
    sim_hand.retarget = retarget
    sent = sim_hand.send(gesture.angles)
    sim_hand.settle(1.0)
    np.testing.assert_array_equal(sent.requested, gesture.angles)
    np.testing.assert_allclose(sent.retargeted, retarget(np.array(gesture.angles)))
    assert tip_gap(sim_hand.simulation()[1], fingers) <= CONTACT_TOLERANCE_M
