"""Every registered backend through the same checks, as dm_control's suite test runs every task: the actuator
interface means the same thing whichever hand is behind it. The serial backend talks to a firmware stand-in on a
pty; a backend registered without a way to build it here fails the test, so none is left out."""

from __future__ import annotations

from contextlib import contextmanager

import numpy as np
import pytest
from serial_fakes import FakeFirmware

from theta_sim.actuation.registry import backend_names, create_hand
from theta_sim.errors import BackendError, CommandError
from theta_sim.gestures import find_gesture, load_gestures
from theta_sim.joints import JOINT_NAMES

FIST = np.array(find_gesture(load_gestures(), "Closed Fist").angles)


@contextmanager
def _serial(**options):
    firmware = FakeFirmware()
    firmware.start()
    try:
        yield create_hand("serial", device_id="sim", port=firmware.port, **options)
    finally:
        firmware.stop()


@contextmanager
def _plain(name: str, **options):
    yield create_hand(name, **options)


BUILDERS = {"sim": lambda **o: _plain("sim", **o), "serial": _serial, "recording": lambda **o: _plain("recording", **o)}


def test_every_registered_backend_is_covered_here():
    assert set(backend_names()) <= set(BUILDERS), "add a builder for the new backend to BUILDERS"


@pytest.fixture(params=sorted(BUILDERS))
def build(request):
    assert request.param in backend_names()
    return BUILDERS[request.param]


def _in_range(hand, servos: np.ndarray) -> bool:
    return all(c.min_deg - 1e-9 <= v <= c.max_deg + 1e-9 for c, v in zip(hand.calibration.ordered(), servos))


def test_use_before_connect_is_a_clear_error(build):
    with build() as hand:
        with pytest.raises(BackendError, match="not connected"):
            hand.send(FIST)


def test_a_command_goes_out_inside_every_servos_range(build):
    with build() as unconnected, unconnected as hand:
        sent = hand.send(FIST)
        assert sent.servos.shape == (15,) and _in_range(hand, sent.servos)
        np.testing.assert_allclose(sent.requested, FIST)
        assert sent.clamped_joints == ()


def test_a_retarget_drives_every_backend_to_its_angles_and_never_past_a_limit(build):
    """The hand hook: the servos get the retargeted angles (clamped to the joint range like any command), and
    Sent says both what was asked and what the retarget made of it."""
    with build() as unconnected, unconnected as hand:
        plain = hand.send(FIST).servos
        hand.retarget = lambda angles: angles + 30.0  # pushes the fist's 90s to 120 and its 180s past the range
        sent = hand.send(FIST)
        np.testing.assert_allclose(sent.requested, FIST)
        np.testing.assert_allclose(sent.retargeted, np.minimum(FIST + 30.0, 180.0))
        np.testing.assert_allclose(sent.servos, hand.servo_map.servo_angles(sent.retargeted))
        assert not np.allclose(sent.servos, plain) and _in_range(hand, sent.servos)


def test_out_of_range_joints_are_clamped_and_named(build):
    with build() as unconnected, unconnected as hand:
        wild = np.full(15, 150.0)
        wild[JOINT_NAMES.index("index_pip")] = 250.0
        sent = hand.send(wild)
        assert sent.clamped_joints == ("index_pip",) and _in_range(hand, sent.servos)


@pytest.mark.parametrize("bad", [[150.0] * 14, [float("nan")] + [150.0] * 14, {"index_mcp": 150.0}, "fist"])
def test_a_bad_command_is_refused_and_nothing_moves(build, bad):
    with build() as unconnected, unconnected as hand:
        hand.send(FIST)
        before = hand.read() if hand.reports_pose else None
        with pytest.raises(CommandError):
            hand.send(bad)
        if hand.reports_pose:
            np.testing.assert_array_equal(hand.read(), before)


def test_settle_lets_time_pass_on_the_hands_clock(build):
    with build() as unconnected, unconnected as hand:
        hand.send(FIST)
        start = hand.time
        hand.settle(0.2)
        assert hand.time - start >= 0.2 - 1e-9
        if hand.clock == "simulated":
            assert hand.time - start < 0.2 + 0.01
        assert hand.clock in ("simulated", "wall")


def test_read_reports_fifteen_angles_when_the_backend_knows_them(build):
    with build() as unconnected, unconnected as hand:
        hand.send(FIST)
        hand.settle(0.3)
        if hand.reports_pose:
            angles = hand.read()
            assert angles.shape == (15,) and np.all(np.isfinite(angles))


def test_the_slew_limit_holds_on_every_backend(build):
    with build(slew_deg_per_s=50.0) as unconnected, unconnected as hand:
        first = hand.send(np.full(15, 180.0))
        hand.settle(0.1)
        second = hand.send(np.full(15, 90.0))  # a fist asks for tens of degrees of horn at once
        assert np.abs(second.servos - first.servos).max() <= 50.0 * 0.1 * 1.5 + 0.5  # wall clocks run on a bit
        assert _in_range(hand, second.servos)


def test_a_bad_slew_limit_is_refused(build):
    with pytest.raises(BackendError, match="slew limit"):
        with build(slew_deg_per_s=0.0):
            pass


def test_slack_releases_every_cable(build):
    with build() as unconnected, unconnected as hand:
        hand.send(FIST)
        slack = hand.slack().servos
        ends = [c.max_deg if c.inverted else c.min_deg for c in hand.calibration.ordered()]
        np.testing.assert_allclose(slack, ends)


def test_only_a_simulated_hand_offers_a_simulation(build):
    with build() as unconnected, unconnected as hand:
        simulation = hand.simulation()
        if hand.backend == "sim":
            model, data = simulation
            assert model.nu == 15 and data is not None
        elif hand.clock == "wall":
            assert simulation is None
