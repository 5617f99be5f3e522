"""Numbers the documentation states, measured again: a changed twin or firmware cannot leave a stale figure behind.

Each test reads its figures out of the document's own sentence, measures them, and compares at the precision the
document writes them with.
"""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest

from theta_sim.actuation import servo_map
from theta_sim.actuation.sim import SimHand
from theta_sim.gestures import find_gesture, load_gestures
from theta_sim.joints import JOINT_NAMES
from theta_sim.twin.contacts import touching_parts

DEXHAND_README = Path(__file__).resolve().parents[1] / "assets" / "dexhand" / "README.md"
MCP = [i for i, name in enumerate(JOINT_NAMES) if name.endswith("_mcp")]
THUMB = [JOINT_NAMES.index(f"thumb_{joint}") for joint in ("mcp", "pip", "dip")]
FINGER_FLEXIONS = [i for i, name in enumerate(JOINT_NAMES) if not name.startswith("thumb")]
PIP_DIP = [i for i, name in enumerate(JOINT_NAMES) if not name.endswith("_mcp")]


def _sentence(pattern: str) -> re.Match:
    text = " ".join(DEXHAND_README.read_text().split())  # the README wraps its lines anywhere
    match = re.search(pattern, text)
    assert match, f"{DEXHAND_README.name} no longer says: {pattern}"
    return match


def _settle_every_gesture(contacts: bool) -> dict:
    import mujoco

    results = {}
    with SimHand() as hand:
        if not contacts:
            hand.model.opt.disableflags |= mujoco.mjtDisableBit.mjDSBL_CONTACT
        for gesture in load_gestures():
            hand.reset()
            sent = hand.send(gesture.angles)
            hand.settle(1.0)
            touching = bool(touching_parts(*hand.simulation()))
            results[gesture.name] = (np.array(sent.requested), hand.read(), touching)
    return results


@pytest.fixture(scope="module")
def settled():
    """Every shipped gesture on the twin after 1 s, contacts off: (command, reached, touching), as the README
    measured them."""
    return _settle_every_gesture(contacts=False)


@pytest.fixture(scope="module")
def settled_with_contacts():
    return _settle_every_gesture(contacts=True)


def test_the_fist_shortfall_is_what_the_model_readme_says(settled):
    found = _sentence(r'"Closed Fist" stops ([\d.]+) to ([\d.]+) deg short on the fingers and (-?[\d.]+) / (-?[\d.]+) / '
                      r'(-?[\d.]+) deg on the thumb')
    low, high, *thumb = map(float, found.groups())
    command, reached, _ = settled[find_gesture(load_gestures(), "Closed Fist").name]
    short = reached - command
    assert round(short[FINGER_FLEXIONS].min(), 2) == low and round(short[FINGER_FLEXIONS].max(), 2) == high
    assert [round(v, 2) for v in short[THUMB]] == thumb


def test_the_forty_gestures_reach_what_the_model_readme_says(settled):
    found = _sentence(r"MCPs within ([\d.]+) deg of the command; PIP/DIP within ([\d.]+) deg of the coupled target")
    mcp_said, pip_dip_said = map(float, found.groups())
    mcp_worst = pip_dip_worst = 0.0
    for command, reached, _ in settled.values():
        mcp_worst = max(mcp_worst, np.abs(reached - command)[MCP].max())
        pip_dip_worst = max(pip_dip_worst, np.abs(reached - servo_map.reachable_deg(command))[PIP_DIP].max())
    assert (round(mcp_worst, 2), round(pip_dip_worst, 2)) == (mcp_said, pip_dip_said)


def test_the_contacts_in_the_forty_gestures_are_what_the_model_readme_says(settled_with_contacts):
    found = _sentence(r"(\d+) of the 40 gestures end with the thumb touching the palm or a finger, and a digit stopped "
                      r"that way misses its command by up to ([\d.]+) deg")
    count, worst = int(found.group(1)), float(found.group(2))
    touching = [(command, reached) for command, reached, touches in settled_with_contacts.values() if touches]
    assert len(touching) == count
    shortfalls = [np.abs(reached - servo_map.reachable_deg(command)).max() for command, reached in touching]
    assert round(max(shortfalls), 1) == worst


def test_the_largest_coupling_error_is_what_the_model_readme_says():
    found = _sentence(r"in the shipped 40 gestures the largest is ([\d.]+) deg")
    worst = max(servo_map.coupling_error_deg(np.array(g.angles)).max() for g in load_gestures())
    assert round(worst, 1) == float(found.group(1))


def test_the_pinch_table_is_what_the_model_readme_says():
    import mujoco

    from theta_sim.operator.contacts import PINCH_CONTACTS
    from theta_sim.twin.model import HAND_XML
    from theta_sim.twin.pinch import nearest_thumb_pose, pose_kinematically, tip_gap

    model = mujoco.MjModel.from_xml_path(str(HAND_XML))
    data = mujoco.MjData(model)
    text = " ".join(DEXHAND_README.read_text().split())
    rows = re.findall(r"\| ([A-Z][\w -]+?) \| (\d+) \| ([\d.]+) \| (\d+) / (\d+) \|", text)
    assert {name for name, *_ in rows} == set(PINCH_CONTACTS), rows
    for name, table_gap, nearest, mcp, outer in rows:
        angles, fingers = find_gesture(load_gestures(), name).angles, PINCH_CONTACTS[name]
        pose_kinematically(model, data, angles)
        assert round(tip_gap(data, fingers) * 1000) == int(table_gap), name
        found_mcp, found_outer, gap = nearest_thumb_pose(model, data, angles, fingers)
        assert (round(gap * 1000, 1), round(found_mcp), round(found_outer)) == (float(nearest), int(mcp), int(outer))


def test_the_retargeting_table_is_what_the_model_readme_says():
    import mujoco

    from theta_sim.operator.contacts import PINCH_CONTACTS
    from theta_sim.twin.model import HAND_XML
    from theta_sim.twin.pinch import pose_kinematically, tip_gap
    from theta_sim.twin.retarget import PinchRetarget

    model = mujoco.MjModel.from_xml_path(str(HAND_XML))
    data = mujoco.MjData(model)
    retarget = PinchRetarget()
    text = " ".join(DEXHAND_README.read_text().split())
    rows = re.findall(r"\| ([A-Z][\w -]+?) \| (\d+) \| ([\d.]+) \| ([+-]\d+) \((\w+)\) \|", text)
    assert {name for name, *_ in rows} == {e.name for e in retarget.examples}, rows
    for name, table_gap, retargeted_gap, move, joint in rows:
        angles, fingers = np.array(find_gesture(load_gestures(), name).angles), PINCH_CONTACTS[name]
        pose_kinematically(model, data, angles)
        assert round(tip_gap(data, fingers) * 1000) == int(table_gap), name
        out = retarget(angles)
        pose_kinematically(model, data, out)
        assert round(tip_gap(data, fingers) * 1000, 1) == float(retargeted_gap), name
        largest = int(np.argmax(np.abs(out - angles)))
        assert (JOINT_NAMES[largest], round(out[largest] - angles[largest])) == (joint, int(move)), name
    pinky = _sentence(r"the best fit leaves ([\d.]+) mm, with the thumb's PIP moved (\d+) deg")
    (unreachable,) = retarget.unreachable
    assert round(unreachable.gap_m * 1000, 1) == float(pinky.group(1))
    moved = unreachable.dexhand_deg - unreachable.operator_deg
    assert round(moved[JOINT_NAMES.index("thumb_pip")]) == int(pinky.group(2))
