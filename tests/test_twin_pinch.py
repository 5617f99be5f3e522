"""The DexHand twin's thumb meets the fingertips it can reach, in the simulated hand with its contacts.

The gesture table's thumb angles are a human hand's; the DexHand's thumb needs its own to meet a fingertip
(theta_sim/twin/pinch.py finds them). With the rotation servo held at THUMB_ROTATION_RAD the thumb can meet the
index and middle fingertips and the pair of them; the ring and little fingertips and the OK sign's curled index are
beyond it (assets/dexhand/README.md, step 6, has the figures).
"""

from __future__ import annotations

import numpy as np
import pytest

from theta_sim.gestures import find_gesture, load_gestures
from theta_sim.joints import joint_index
from theta_sim.operator.contacts import CONTACT_TOLERANCE_M, PINCH_CONTACTS
from theta_sim.twin.pinch import nearest_thumb_pose, tip_gap

GESTURES = load_gestures()
REACHABLE = ("Pinch Thumb-Index", "Pinch Thumb-Middle", "Pinch Thumb-Two-Finger")


def test_the_held_rotation_lets_the_thumb_reach_the_index_and_middle_fingertips(sim_hand):
    model, data = sim_hand.simulation()
    reach = {name: nearest_thumb_pose(model, data, find_gesture(GESTURES, name).angles, fingers)[2]
             for name, fingers in PINCH_CONTACTS.items()}
    assert {name for name, gap in reach.items() if gap <= CONTACT_TOLERANCE_M} == set(REACHABLE), reach


@pytest.mark.parametrize("name", REACHABLE)
def test_the_thumb_tip_meets_the_fingertip_in_the_simulated_hand(sim_hand, name):
    gesture, fingers = find_gesture(GESTURES, name), PINCH_CONTACTS[name]
    model, data = sim_hand.simulation()
    thumb_mcp, thumb_outer, _ = nearest_thumb_pose(model, data, gesture.angles, fingers)
    sim_hand.reset()
    command = np.array(gesture.angles)
    thumb = [joint_index(f"thumb_{level}") for level in ("mcp", "pip", "dip")]
    command[thumb] = 180.0  # the fingers take their places first, then the thumb comes to them
    sim_hand.send(command)
    sim_hand.settle(0.5)
    command[thumb] = (thumb_mcp, thumb_outer, thumb_outer)
    sim_hand.send(command)
    sim_hand.settle(1.0)
    assert tip_gap(data, fingers) <= CONTACT_TOLERANCE_M
