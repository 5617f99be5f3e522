"""Mechanics of the twin under commands nobody would choose: random servo targets anywhere inside the calibration.

Fingers must not sink into each other, the thumb or the palm (at most 1 mm), and no servo may drive a joint more
than 1 degree past its range: what the firmware allows, the twin must survive as the real hand does.
"""

from __future__ import annotations

import numpy as np
import pytest

from theta_sim.actuation.registry import create_hand

MAX_PENETRATION_M = 0.001
MAX_OVERSHOOT_DEG = 1.0
COMMANDS = 300


@pytest.fixture(scope="module")
def random_command_extremes():
    """Worst penetration between two hand bodies and worst excursion past a joint's range, over random commands."""
    rng = np.random.default_rng(20261217)
    with create_hand("sim") as hand:
        model, data = hand.model, hand.data
        limits = np.array([(c.min_deg, c.max_deg) for c in hand.calibration.ordered()])
        hinges = [j for j in range(model.njnt) if model.jnt_limited[j]]
        worst_penetration, worst_pair, worst_overshoot, worst_joint = 0.0, None, 0.0, None
        for _ in range(COMMANDS):
            hand.send_servos(rng.uniform(limits[:, 0], limits[:, 1]))
            hand.step(0.4)
            for contact in data.contact[:data.ncon]:
                bodies = model.geom_bodyid[contact.geom1], model.geom_bodyid[contact.geom2]
                if 0 not in bodies and -contact.dist > worst_penetration:
                    worst_penetration, worst_pair = -contact.dist, tuple(model.body(b).name for b in bodies)
            for j in hinges:
                low, high = model.jnt_range[j]
                past = np.degrees(max(low - data.qpos[model.jnt_qposadr[j]], data.qpos[model.jnt_qposadr[j]] - high))
                if past > worst_overshoot:
                    worst_overshoot, worst_joint = past, model.joint(j).name
    return worst_penetration, worst_pair, worst_overshoot, worst_joint


def test_no_part_of_the_hand_sinks_into_another(random_command_extremes):
    penetration, pair, _, _ = random_command_extremes
    assert penetration <= MAX_PENETRATION_M, f"{pair} interpenetrate by {penetration * 1000:.2f} mm"


def test_no_servo_drives_a_joint_past_its_range(random_command_extremes):
    _, _, overshoot, joint = random_command_extremes
    assert overshoot <= MAX_OVERSHOOT_DEG, f"{joint} is {overshoot:.2f} deg past its range"


def test_fingers_really_touch_under_random_commands(random_command_extremes):
    # The checks above would pass trivially if the hand's parts did not collide at all (as before this test).
    penetration, pair, _, _ = random_command_extremes
    assert pair is not None and penetration > 0.0
