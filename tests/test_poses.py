"""Pose plans for dataset renders: deterministic, jittered as the paper says, covering every angle bin."""

from __future__ import annotations

import numpy as np
import pytest

from theta_sim.dataset.poses import human_prior_poses, independent_poses, operator_random_poses, plan_samples, \
    random_poses
from theta_sim.gestures import load_gestures
from theta_sim.joints import FINGERS, JOINT_NAMES, angle_to_bin, joint_index


def test_random_poses_fill_every_bin_of_every_joint():
    for poses in (random_poses(100, np.random.default_rng(0)), independent_poses(100, np.random.default_rng(0))):
        bins = angle_to_bin(poses)
        for j, name in enumerate(JOINT_NAMES):
            assert np.bincount(bins[:, j], minlength=10).min() == 10, name  # Latin hypercube: exactly n/10 per bin


def test_the_human_prior_bends_the_dip_with_the_pip_and_neighbours_alike():
    poses = 180 - human_prior_poses(2000, np.random.default_rng(2))  # flexion, degrees
    pip, dip = poses[:, joint_index("middle_pip")], poses[:, joint_index("middle_dip")]
    assert np.polyfit(pip, dip, 1)[0] == pytest.approx(2 / 3, abs=0.08)  # DIP ~ 2/3 PIP
    index, middle, pinky = (poses[:, joint_index(f"{f}_mcp")] for f in ("index", "middle", "pinky"))
    assert np.corrcoef(index, middle)[0, 1] > np.corrcoef(index, pinky)[0, 1] > 0
    assert (poses >= 0).all() and (poses <= 90).all()


def test_operator_random_poses_mix_by_the_ratio():
    poses, kinds = operator_random_poses(40, np.random.default_rng(3), 0.25)
    assert poses.shape == (40, 15) and kinds.count("independent") == 10 and kinds.count("prior") == 30


def test_random_poses_respect_the_pip_dip_coupling_and_the_range():
    poses = random_poses(50, np.random.default_rng(1))
    for finger in FINGERS:
        np.testing.assert_array_equal(poses[:, joint_index(f"{finger}_pip")], poses[:, joint_index(f"{finger}_dip")])
    assert poses.min() >= 90 and poses.max() <= 180


def test_gesture_samples_are_jittered_by_at_most_five_degrees():
    gestures = load_gestures()
    plan = plan_samples(gestures, per_gesture=3, random_count=0, seed=4)
    assert len(plan) == 120 and [s.sample_id for s in plan[:2]] == ["0000000", "0000001"]
    for sample in plan:
        base = next(g for g in gestures if g.gesture_id == sample.gesture_id).array
        assert np.abs(np.array(sample.command) - base).max() <= 5.0


def test_the_plan_depends_on_the_seed_only():
    gestures = load_gestures()[:5]
    assert plan_samples(gestures, 2, 30, seed=3) == plan_samples(gestures, 2, 30, seed=3)
    assert plan_samples(gestures, 2, 30, seed=3) != plan_samples(gestures, 2, 30, seed=4)


def test_reached_angles_of_random_poses_still_fill_every_bin():
    # The labels are what the twin reaches, not the commands; settling moves them by a degree or two at most,
    # which must not empty any bin. Contacts off: a strongly flexed thumb stops on the fingers, far from its
    # command, which is the hand's geometry, not settling (tests/test_twin_behaviour.py covers it).
    import mujoco

    from theta_sim.actuation.sim import SimHand

    commands = random_poses(30, np.random.default_rng(7))
    reached = []
    with SimHand() as hand:
        hand.model.opt.disableflags |= mujoco.mjtDisableBit.mjDSBL_CONTACT
        for command in commands:
            hand.reset()
            hand.send(command)
            hand.settle(1.0)
            reached.append(hand.read())
    bins = angle_to_bin(np.array(reached))
    for j, name in enumerate(JOINT_NAMES):
        assert len(np.unique(bins[:, j])) == 10, name
