"""The actuator interface and its pure parts: joint <-> servo mapping, calibration, validation, registry, SimHand.

No rendering here. The RecordingHand fake (tests/conftest.py) keeps every horn vector a Hand hands to its backend,
so ``hand.written`` is the ground truth for "what reached the servos".
"""

from __future__ import annotations

import copy
import json
import random
from pathlib import Path

import numpy as np
import pytest

from theta_sim.actuation import servo_map
from theta_sim.actuation.calibration import (
    CALIBRATION_JSON,
    Calibration,
    ServoCalibration,
    load_calibration,
)
from theta_sim.actuation.hand import Sent, validate_command
from theta_sim.actuation.registry import backend_class, backend_names, create_hand
from theta_sim.actuation.servo_map import (
    ServoMap,
    cable_pulls_for,
    coupling_error_deg,
    equilibrium_matrix,
    moment_arm_matrix,
    pull_to_horn_deg,
)
from theta_sim.actuation.sim import SimHand
from theta_sim.errors import BackendError, CalibrationError, CommandError
from theta_sim.joints import DIGITS, FINGERS, JOINT_NAMES, MAX_INTERIOR_DEG, MIN_INTERIOR_DEG, joint_index
from theta_sim.twin.dimensions import SERVO_NAMES, SERVOS

N = len(JOINT_NAMES)
SHIPPED = json.loads(CALIBRATION_JSON.read_text())
DEVICE_IDS = tuple(SHIPPED["devices"])
# Every digit's PIP and DIP share one tendon, the thumb's too (it is built like a finger, as the DexHand's is).
PIPS = [joint_index(f"{d}_pip") for d in DIGITS]
DIPS = [joint_index(f"{d}_dip") for d in DIGITS]
COUPLED = sorted(PIPS + DIPS)
RecordingHand = backend_class("recording")  # the fake registered by tests/conftest.py


def _random_commands(seed: int, count: int, *, coupled_equal: bool) -> np.ndarray:
    rng = np.random.default_rng(seed)
    commands = rng.uniform(MIN_INTERIOR_DEG, MAX_INTERIOR_DEG, size=(count, N))
    commands[:4] = rng.choice([MIN_INTERIOR_DEG, MAX_INTERIOR_DEG], size=(4, N))  # the corners of the range too
    if coupled_equal:
        commands[:, DIPS] = commands[:, PIPS]
    else:
        # Every finger's DIP differs from its PIP by 1..40 degrees, on whichever side stays inside the range.
        gap = rng.uniform(1.0, 40.0, size=(count, len(DIGITS)))
        pips = commands[:, PIPS]
        up = rng.random((count, len(DIGITS))) < 0.5
        up = np.where(pips + gap > MAX_INTERIOR_DEG, False, np.where(pips - gap < MIN_INTERIOR_DEG, True, up))
        commands[:, DIPS] = np.where(up, pips + gap, pips - gap)
    return commands


def _with_servo(base: Calibration, name: str, servo: ServoCalibration) -> Calibration:
    servos = dict(base.servos)
    servos[name] = servo
    return Calibration(f"{base.device_id}+{name}", servos)


def _inverted_calibration() -> Calibration:
    return _with_servo(load_calibration(), "index_knuckle_ulnar",
                       ServoCalibration(min_deg=50.0, max_deg=170.0, offset_deg=160.0, inverted=True))


def _connected_recording(calibration: Calibration | None = None) -> RecordingHand:
    hand = RecordingHand(calibration=calibration)
    hand.connect()
    return hand


def _assert_sent_equal(a: Sent, b: Sent) -> None:
    np.testing.assert_array_equal(a.servos, b.servos)
    np.testing.assert_array_equal(a.joints, b.joints)
    np.testing.assert_array_equal(a.requested, b.requested)
    assert a.clamped_joints == b.clamped_joints
    assert a.clamped_servos == b.clamped_servos


# ---- the mapping -------------------------------------------------------------------------------------------------

@pytest.mark.parametrize("seed", [0, 1, 2])
def test_round_trip_is_exact_when_pip_equals_dip(seed):
    mapping = ServoMap(load_calibration())
    for command in _random_commands(seed, 100, coupled_equal=True):
        np.testing.assert_allclose(mapping.joint_angles(mapping.servo_angles(command)), command, rtol=0, atol=1e-6)


@pytest.mark.parametrize("seed", [10, 11])
def test_round_trip_projects_unequal_pip_dip_onto_their_mean(seed):
    mapping = ServoMap(load_calibration())
    for command in _random_commands(seed, 100, coupled_equal=False):
        assert np.all(np.abs(command[PIPS] - command[DIPS]) > 0.5)
        expected = command.copy()
        mean = (command[PIPS] + command[DIPS]) / 2
        expected[PIPS] = mean
        expected[DIPS] = mean
        np.testing.assert_allclose(mapping.joint_angles(mapping.servo_angles(command)), expected, rtol=0, atol=1e-6)

        error = coupling_error_deg(command)
        expected_error = np.zeros(N)
        expected_error[PIPS] = np.abs(command[PIPS] - command[DIPS]) / 2
        expected_error[DIPS] = expected_error[PIPS]
        np.testing.assert_allclose(error, expected_error, rtol=0, atol=1e-6)
        assert np.all(error[COUPLED] > 0.25)


def test_coupling_error_is_zero_when_pip_equals_dip():
    for command in _random_commands(3, 20, coupled_equal=True):
        np.testing.assert_allclose(coupling_error_deg(command), 0.0, atol=1e-6)


def test_moment_arms_times_equilibrium_is_identity():
    product = moment_arm_matrix() @ equilibrium_matrix()
    assert product.shape == (len(SERVOS), len(SERVOS)) == (15, 15)
    np.testing.assert_allclose(product, np.eye(15), rtol=0, atol=1e-9)


def test_straight_hand_needs_no_pull_and_a_fist_pulls_every_cable():
    np.testing.assert_allclose(cable_pulls_for(np.full(N, 180.0)), 0.0, atol=1e-12)
    assert np.all(cable_pulls_for(np.full(N, 90.0)) > 0)


# ---- calibration applied by the mapping and the Hand ---------------------------------------------------------------

def test_inverted_servo_turns_down_from_its_offset_and_round_trips():
    calibration = _inverted_calibration()
    mapping = ServoMap(calibration)
    which = SERVO_NAMES.index("index_knuckle_ulnar")
    normal = SERVO_NAMES.index("index_knuckle_radial")
    assert calibration.servos["index_knuckle_ulnar"].direction == -1.0

    for command in _random_commands(4, 50, coupled_equal=True):
        pull_deg = pull_to_horn_deg(cable_pulls_for(command))
        horns = mapping.servo_angles(command)
        assert horns[which] == pytest.approx(160.0 - pull_deg[which], abs=1e-9)
        assert horns[normal] == pytest.approx(20.0 + pull_deg[normal], abs=1e-9)
        np.testing.assert_allclose(mapping.joint_angles(horns), command, rtol=0, atol=1e-6)

    fist = mapping.servo_angles(np.full(N, 90.0))
    assert fist[which] < 160.0 < fist[which] + 90.0  # pulling = turning towards 0


def test_inverted_servo_past_its_offset_leaves_the_cable_slack():
    mapping = ServoMap(_inverted_calibration())
    horns = mapping.servo_angles(np.full(N, 180.0))
    horns[SERVO_NAMES.index("index_knuckle_ulnar")] = 170.0  # above the offset: the cable is slack, not pushing
    assert mapping.cable_pulls(horns)[SERVO_NAMES.index("index_knuckle_ulnar")] == 0.0
    np.testing.assert_allclose(mapping.joint_angles(horns), 180.0, atol=1e-9)


@pytest.mark.parametrize("calibration", [
    pytest.param(load_calibration("sim"), id="sim"),
    pytest.param(load_calibration("dexhand-example"), id="dexhand-example"),
    pytest.param(_inverted_calibration(), id="one-inverted"),
    pytest.param(_with_servo(load_calibration(), "index_tendon", ServoCalibration(15.0, 40.0, 20.0)), id="tight"),
])
def test_every_horn_sent_stays_inside_the_calibrated_range(calibration):
    hand = _connected_recording(calibration)
    lo = np.array([s.min_deg for s in calibration.ordered()])
    hi = np.array([s.max_deg for s in calibration.ordered()])
    rng = np.random.default_rng(5)
    extremes = [-1e9, -360.0, 0.0, 45.0, 85.0, 89.999, 90.0, 180.0, 180.001, 185.0, 360.0, 1e9]
    commands = [rng.uniform(60.0, 210.0, N) for _ in range(100)]
    commands += [rng.choice(extremes, N) for _ in range(100)]
    commands += [np.full(N, x) for x in extremes]
    for command in commands:
        sent = hand.send(command, clamp=True)
        written = hand.written[-1]
        np.testing.assert_array_equal(written, sent.servos)
        assert np.all(written >= lo) and np.all(written <= hi), command
        assert np.all(sent.requested >= MIN_INTERIOR_DEG) and np.all(sent.requested <= MAX_INTERIOR_DEG)
    for horns in [rng.uniform(-1000.0, 1000.0, N) for _ in range(50)] + [np.full(N, -1e9), np.full(N, 1e9)]:
        hand.send_servos(horns)
        assert np.all(hand.written[-1] >= lo) and np.all(hand.written[-1] <= hi)
    assert len(hand.written) == len(commands) + 52


def test_tight_servo_maximum_clamps_and_is_reported():
    base = load_calibration()
    calibration = _with_servo(base, "index_tendon", ServoCalibration(min_deg=10.0, max_deg=60.0, offset_deg=20.0))
    hand = _connected_recording(calibration)
    sent = hand.send(np.full(N, 90.0))
    which = SERVO_NAMES.index("index_tendon")
    assert sent.clamped_servos == ("index_tendon",)
    assert sent.servos[which] == 60.0 == hand.written[-1][which]
    assert sent.clamped_joints == ()
    # The clamped cable pulls less than a fist needs, so the index PIP/DIP stay open; everything else reaches 90.
    index_pd = [joint_index("index_pip"), joint_index("index_dip")]
    assert np.all(sent.joints[index_pd] > 100.0)
    others = [i for i in range(N) if i not in index_pd]
    np.testing.assert_allclose(sent.joints[others], 90.0, atol=1e-6)
    np.testing.assert_array_equal(sent.requested, np.full(N, 90.0))

    # A pose within reach of the tight servo is not reported as clamped.
    assert hand.send(np.full(N, 180.0)).clamped_servos == ()
    assert hand.send_servos(np.full(N, 65.0)).clamped_servos == ("index_tendon",)


def test_slack_releases_every_cable(recording_hand):
    sent = recording_hand.slack()
    np.testing.assert_allclose(sent.joints, 180.0, atol=1e-9)
    hand = _connected_recording(load_calibration("dexhand-example"))
    sent = hand.slack()
    np.testing.assert_allclose(sent.joints, 180.0, atol=1e-9)
    assert sent.clamped_servos == ()


# ---- joint limits ----------------------------------------------------------------------------------------------------

def test_out_of_range_joints_are_clamped_and_named(recording_hand):
    command = np.full(N, 150.0)
    command[joint_index("thumb_mcp")] = 185.0
    command[joint_index("ring_mcp")] = 85.0
    sent = recording_hand.send(command)
    assert sent.requested[joint_index("thumb_mcp")] == 180.0
    assert sent.requested[joint_index("ring_mcp")] == 90.0
    assert sent.clamped_joints == ("thumb_mcp", "ring_mcp")
    expected = command.copy()
    expected[joint_index("thumb_mcp")], expected[joint_index("ring_mcp")] = 180.0, 90.0
    np.testing.assert_allclose(sent.joints, expected, atol=1e-6)
    assert recording_hand.send(np.full(N, 150.0)).clamped_joints == ()
    assert sent.as_dict()["clamped_joints"] == ["thumb_mcp", "ring_mcp"]


def test_out_of_range_joints_raise_without_clamp(recording_hand):
    command = np.full(N, 150.0)
    command[joint_index("index_dip")] = 185.0
    command[joint_index("pinky_pip")] = 85.0
    with pytest.raises(CommandError) as info:
        recording_hand.send(command, clamp=False)
    assert "index_dip" in str(info.value) and "pinky_pip" in str(info.value)
    assert "185" in str(info.value) and "85" in str(info.value)
    assert "thumb_mcp" not in str(info.value)
    assert recording_hand.written == []
    with pytest.raises(CommandError, match="index_dip"):
        validate_command(command, clamp=False)
    # In range, clamp=False changes nothing.
    np.testing.assert_array_equal(recording_hand.send(np.full(N, 150.0), clamp=False).requested, np.full(N, 150.0))


# ---- bad input ------------------------------------------------------------------------------------------------------

def _with(index: int, value) -> list:
    values: list = [150.0] * N
    values[index] = value
    return values


_NAMED = dict(zip(JOINT_NAMES, [150.0] * N))

BAD_COMMANDS = [
    pytest.param([150.0] * 14, ["15", "got 14"], id="14-values"),
    pytest.param([150.0] * 16, ["15", "got 16"], id="16-values"),
    pytest.param([], ["15", "got 0"], id="empty"),
    pytest.param(np.zeros(0), ["15", "got 0"], id="empty-array"),
    pytest.param("a" * 15, ["15 numbers", "str"], id="string-of-15"),
    pytest.param("150", ["15 numbers", "str"], id="string"),
    pytest.param(None, ["15 numbers", "NoneType"], id="None"),
    pytest.param(150.0, ["15 numbers", "float"], id="scalar"),
    pytest.param(_with(3, float("nan")), ["'index_mcp'", "nan", "finite"], id="nan"),
    pytest.param(_with(0, float("inf")), ["'thumb_mcp'", "inf", "finite"], id="+inf"),
    pytest.param(_with(14, float("-inf")), ["'pinky_dip'", "-inf", "finite"], id="-inf"),
    pytest.param(np.array(_with(7, np.nan)), ["'middle_pip'", "finite"], id="nan-in-array"),
    pytest.param(_with(5, "abc"), ["'index_dip'", "'abc'", "not a number"], id="abc"),
    pytest.param(_with(5, "150"), ["'index_dip'", "'150'", "not a number"], id="numeric-string"),
    pytest.param(_with(2, None), ["'thumb_dip'", "None", "not a number"], id="None-element"),
    pytest.param(_with(9, True), ["'ring_mcp'", "True", "not a number"], id="bool-True"),
    pytest.param(_with(9, [150.0]), ["'ring_mcp'", "not a number"], id="nested-list"),
    pytest.param(np.array(150.0), ["15 numbers", "ndarray"], id="0-d-array"),
    pytest.param(_with(4, 10**400), ["'index_pip'", "not a finite number"], id="huge-int"),
    pytest.param({**_NAMED, "index_abduction": 0.0}, ["unknown", "'index_abduction'"], id="unknown-name"),
    pytest.param({**_NAMED, "Thumb_MCP": 150.0}, ["unknown", "'Thumb_MCP'"], id="miscased-name"),
    pytest.param({k: v for k, v in _NAMED.items() if k not in ("ring_dip", "thumb_pip")},
                 ["missing", "'thumb_pip'", "'ring_dip'"], id="missing-names"),
    pytest.param({}, ["missing", "'thumb_mcp'", "'pinky_dip'"], id="empty-mapping"),
    pytest.param({**_NAMED, "ring_pip": float("nan")}, ["'ring_pip'", "finite"], id="nan-in-mapping"),
    pytest.param({**_NAMED, "ring_pip": "x"}, ["'ring_pip'", "not a number"], id="string-in-mapping"),
]


@pytest.mark.parametrize("command, fragments", BAD_COMMANDS)
def test_bad_commands_raise_command_error_naming_the_problem(recording_hand, command, fragments):
    recording_hand.send(np.full(N, 150.0))
    before = [w.copy() for w in recording_hand.written]
    with pytest.raises(CommandError) as info:
        recording_hand.send(command)
    message = str(info.value)
    for fragment in fragments:
        assert fragment in message, (fragment, message)
    assert len(recording_hand.written) == len(before)
    for a, b in zip(recording_hand.written, before):
        np.testing.assert_array_equal(a, b)
    with pytest.raises(CommandError):
        recording_hand.send(command, clamp=False)
    with pytest.raises(CommandError):
        validate_command(command)
    assert len(recording_hand.written) == len(before)


BAD_SERVO_COMMANDS = [
    pytest.param([50.0] * 14, ["15", "got 14"], id="14-values"),
    pytest.param([50.0] * 16, ["15", "got 16"], id="16-values"),
    pytest.param([], ["got 0"], id="empty"),
    pytest.param(None, ["15 numbers"], id="None"),
    pytest.param([50.0] * 5 + [float("nan")] + [50.0] * 9, ["'index_tendon'", "finite"], id="nan"),
    pytest.param([float("inf")] + [50.0] * 14, ["'thumb_knuckle_outward'", "finite"], id="inf"),
    pytest.param([50.0] * 14 + ["x"], ["'pinky_tendon'", "not a number"], id="string"),
    pytest.param({"index_mcp": 50.0}, ["unknown", "'index_mcp'", "missing"], id="joint-names-for-servos"),
]


@pytest.mark.parametrize("horns, fragments", BAD_SERVO_COMMANDS)
def test_bad_servo_commands_raise_command_error(recording_hand, horns, fragments):
    with pytest.raises(CommandError) as info:
        recording_hand.send_servos(horns)
    for fragment in fragments:
        assert fragment in str(info.value), (fragment, str(info.value))
    assert recording_hand.written == []


def test_command_error_is_a_value_error():
    with pytest.raises(ValueError):
        validate_command([1.0])


# ---- commands by name -------------------------------------------------------------------------------------------------

def test_mapping_by_name_equals_the_list_in_joint_order(recording_hand):
    rng = np.random.default_rng(7)
    for _ in range(10):
        values = rng.uniform(80.0, 190.0, N)  # some out of range: the clamp report must agree too
        by_list = recording_hand.send(list(values))
        by_array = recording_hand.send(values)
        by_dict = recording_hand.send(dict(zip(JOINT_NAMES, values)))
        pairs = list(zip(JOINT_NAMES, values))
        random.Random(int(rng.integers(1 << 30))).shuffle(pairs)
        assert [name for name, _ in pairs] != list(JOINT_NAMES)
        by_shuffled = recording_hand.send(dict(pairs))
        for other in (by_array, by_dict, by_shuffled):
            _assert_sent_equal(by_list, other)
    written = recording_hand.written
    for i in range(0, len(written), 4):
        for j in range(1, 4):
            np.testing.assert_array_equal(written[i], written[i + j])


def test_servo_mapping_by_name_equals_the_list(recording_hand):
    horns = np.linspace(15.0, 100.0, N)
    shuffled = dict(reversed(list(zip(SERVO_NAMES, horns))))
    _assert_sent_equal(recording_hand.send_servos(list(horns)), recording_hand.send_servos(shuffled))


def test_sent_as_dict_names_everything(recording_hand):
    data = recording_hand.send(np.full(N, 120.0)).as_dict()
    assert list(data["requested"]) == list(JOINT_NAMES) == list(data["joints"])
    assert list(data["servos"]) == list(SERVO_NAMES)
    json.dumps(data)
    assert recording_hand.send_servos(np.full(N, 30.0)).as_dict()["requested"] is None


# ---- calibration files --------------------------------------------------------------------------------------------------

def _write(tmp_path: Path, document, name: str = "calibration.json") -> Path:
    path = tmp_path / name
    path.write_text(document if isinstance(document, str) else json.dumps(document))
    return path


def _edited(edit) -> dict:
    document = copy.deepcopy(SHIPPED)
    edit(document["devices"]["sim"]["servos"])
    return document


CALIBRATION_EDITS = [
    pytest.param(lambda s: s.pop("index_tendon"), ["missing servos ['index_tendon']"], id="missing-servo"),
    pytest.param(lambda s: s.__setitem__("wrist", dict(s["index_tendon"])), ["unknown servos ['wrist']"],
                 id="unknown-servo"),
    pytest.param(lambda s: s["index_tendon"].update(min_deg=140.0), ["'index_tendon'", "min_deg < max_deg"],
                 id="min-above-max"),
    pytest.param(lambda s: s["index_tendon"].update(min_deg=131.0), ["'index_tendon'", "min_deg < max_deg"],
                 id="min-equals-max"),
    pytest.param(lambda s: s["thumb_tendon"].update(max_deg=200.0), ["'thumb_tendon'", "180"], id="max-past-travel"),
    pytest.param(lambda s: s["thumb_tendon"].update(min_deg=-5.0), ["'thumb_tendon'", "0 <= min_deg"],
                 id="min-below-travel"),
    pytest.param(lambda s: s["ring_tendon"].update(offset_deg=5.0), ["'ring_tendon'", "offset_deg 5", "outside"],
                 id="offset-below-range"),
    pytest.param(lambda s: s["ring_tendon"].update(offset_deg=150.0), ["'ring_tendon'", "offset_deg 150", "outside"],
                 id="offset-above-range"),
    pytest.param(lambda s: s["pinky_tendon"].update(min_deg="10"), ["'pinky_tendon'", "min_deg", "finite number"],
                 id="string-number"),
    pytest.param(lambda s: s["pinky_tendon"].update(max_deg=None), ["'pinky_tendon'", "max_deg", "finite number"],
                 id="null-number"),
    pytest.param(lambda s: s["pinky_tendon"].update(offset_deg=True), ["'pinky_tendon'", "offset_deg",
                                                                       "finite number"], id="bool-number"),
    pytest.param(lambda s: s["middle_tendon"].update(inverted="yes"), ["'middle_tendon'", "inverted", "'yes'"],
                 id="inverted-string"),
    pytest.param(lambda s: s["middle_tendon"].update(inverted=1), ["'middle_tendon'", "inverted", "true or false"],
                 id="inverted-int"),
    pytest.param(lambda s: s["middle_tendon"].update(gain=2.0), ["'middle_tendon'", "'gain'"], id="extra-key"),
    pytest.param(lambda s: s["middle_tendon"].pop("offset_deg"), ["'middle_tendon'", "offset_deg"],
                 id="missing-key"),
    pytest.param(lambda s: s.__setitem__("middle_tendon", 42), ["'middle_tendon'", "object"], id="not-an-object"),
]


@pytest.mark.parametrize("edit, fragments", CALIBRATION_EDITS)
def test_bad_calibration_entries_raise_calibration_error(tmp_path, edit, fragments):
    path = _write(tmp_path, _edited(edit))
    with pytest.raises(CalibrationError) as info:
        load_calibration("sim", path)
    message = str(info.value)
    assert "'sim'" in message
    for fragment in fragments:
        assert fragment in message, (fragment, message)


@pytest.mark.parametrize("hold", [200.0, -1.0, "120", None, True, float("inf")])
def test_a_bad_thumb_rotation_hold_angle_raises_calibration_error(tmp_path, hold):
    document = copy.deepcopy(SHIPPED)
    document["devices"]["sim"]["thumb_rotation_hold_deg"] = hold
    with pytest.raises(CalibrationError, match="thumb_rotation_hold_deg") as info:
        load_calibration("sim", _write(tmp_path, json.dumps(document)))
    assert "'sim'" in str(info.value)


def test_the_thumb_rotation_hold_angle_is_read_per_device(tmp_path):
    document = copy.deepcopy(SHIPPED)
    document["devices"]["sim"]["thumb_rotation_hold_deg"] = 131.5
    assert load_calibration("sim", _write(tmp_path, json.dumps(document))).thumb_rotation_hold_deg == 131.5
    del document["devices"]["sim"]["thumb_rotation_hold_deg"]  # an entry from before it existed: the stock rest
    assert load_calibration("sim", _write(tmp_path, json.dumps(document))).thumb_rotation_hold_deg == 120.0


def test_missing_calibration_file(tmp_path):
    path = tmp_path / "nope.json"
    with pytest.raises(CalibrationError, match="does not exist") as info:
        load_calibration("sim", path)
    assert str(path) in str(info.value)


@pytest.mark.parametrize("text", ["{", "", "not json", '{"devices": {"sim": }}'])
def test_invalid_json_calibration_file(tmp_path, text):
    path = _write(tmp_path, text)
    with pytest.raises(CalibrationError, match="not valid JSON") as info:
        load_calibration("sim", path)
    assert str(path) in str(info.value)


@pytest.mark.parametrize("document", [[], {"servos": {}}, {"devices": []}, {"devices": {"sim": []}},
                                      {"devices": {"sim": {"servos": []}}}])
def test_calibration_file_of_the_wrong_shape(tmp_path, document):
    with pytest.raises(CalibrationError) as info:
        load_calibration("sim", _write(tmp_path, document))
    assert "expected" in str(info.value)


def test_unknown_device_lists_the_available_ids(tmp_path):
    with pytest.raises(CalibrationError) as info:
        load_calibration("my-hand")
    message = str(info.value)
    assert "'my-hand'" in message
    for device_id in DEVICE_IDS:
        assert device_id in message
    document = copy.deepcopy(SHIPPED)
    document["devices"]["left-hand"] = document["devices"]["sim"]
    with pytest.raises(CalibrationError, match="available: dexhand-example, left-hand, sim"):
        load_calibration("right-hand", _write(tmp_path, document))


def test_calibration_path_that_is_a_directory(tmp_path):
    with pytest.raises(CalibrationError, match=str(tmp_path)):
        load_calibration("sim", tmp_path)


def test_calibration_file_that_is_not_utf8(tmp_path):
    path = tmp_path / "binary.json"
    path.write_bytes(b"\xff\xfe\x00\x01 not text")
    with pytest.raises(CalibrationError, match="binary.json"):
        load_calibration("sim", path)


def test_calibration_with_a_huge_integer(tmp_path):
    text = json.dumps(SHIPPED).replace('"max_deg": 131', '"max_deg": 1' + "0" * 400, 1)
    assert "0" * 400 in text
    with pytest.raises(CalibrationError, match="max_deg"):
        load_calibration("sim", _write(tmp_path, text))


def test_calibration_error_is_a_value_error():
    with pytest.raises(ValueError):
        ServoCalibration(min_deg=100.0, max_deg=50.0, offset_deg=60.0)


def test_calibration_object_rejects_missing_and_unknown_servos():
    servos = dict(load_calibration().servos)
    servos.pop("thumb_tendon")
    servos["elbow"] = servos["index_tendon"]
    with pytest.raises(CalibrationError) as info:
        Calibration("x", servos)
    assert "'thumb_tendon'" in str(info.value) and "'elbow'" in str(info.value)


@pytest.mark.parametrize("device_id", DEVICE_IDS)
def test_shipped_calibration_loads_and_covers_a_full_fist(device_id):
    assert set(DEVICE_IDS) >= {"sim", "dexhand-example"}
    calibration = load_calibration(device_id)
    assert calibration.device_id == device_id
    assert tuple(calibration.servos) == SERVO_NAMES
    needed = pull_to_horn_deg(servo_map.cable_pulls_for(np.full(N, 90.0)))
    for name, servo, need in zip(SERVO_NAMES, calibration.ordered(), needed):
        available = servo.offset_deg - servo.min_deg if servo.inverted else servo.max_deg - servo.offset_deg
        assert available >= need, (device_id, name, available, need)
    # And so a fist is sent without clamping and round-trips exactly.
    hand = _connected_recording(calibration)
    sent = hand.send(np.full(N, 90.0))
    assert sent.clamped_servos == ()
    np.testing.assert_allclose(sent.joints, 90.0, atol=1e-6)


def test_example_device_inverts_the_servo_facing_each_knuckle_pairs_other():
    calibration = load_calibration("dexhand-example")
    inverted = {name for name, servo in calibration.servos.items() if servo.inverted}
    assert inverted == {f"{f}_knuckle_ulnar" for f in FINGERS} | {"thumb_knuckle_inward"}
    mapping = ServoMap(calibration)
    for command in _random_commands(8, 30, coupled_equal=True):
        np.testing.assert_allclose(mapping.joint_angles(mapping.servo_angles(command)), command, atol=1e-6)


# ---- backends ------------------------------------------------------------------------------------------------------------

def test_unknown_backend_lists_the_available_ones():
    with pytest.raises(BackendError) as info:
        create_hand("serial-over-bluetooth")
    message = str(info.value)
    assert "'serial-over-bluetooth'" in message
    for name in backend_names():
        assert name in message
    assert {"sim", "recording"} <= set(backend_names())


def test_unknown_backend_option_lists_the_options():
    with pytest.raises(BackendError) as info:
        create_hand("sim", baudrate=115200)
    assert "baudrate" in str(info.value) and "scene" in str(info.value)
    with pytest.raises(BackendError, match="speed"):
        create_hand("recording", speed=2)


def test_create_hand_uses_the_requested_calibration():
    hand = create_hand("recording", device_id="dexhand-example")
    assert isinstance(hand, RecordingHand)
    assert hand.calibration.device_id == "dexhand-example"
    assert create_hand("recording").calibration.device_id == "sim"
    with pytest.raises(CalibrationError, match="available"):
        create_hand("recording", device_id="nosuch")


def test_send_before_connect_raises_backend_error():
    hand = create_hand("recording")
    assert not hand.is_connected
    with pytest.raises(BackendError, match="connect"):
        hand.send(np.full(N, 150.0))
    with pytest.raises(BackendError, match="connect"):
        hand.send_servos(np.full(N, 50.0))
    assert hand.written == []
    sim = SimHand()
    for call in (lambda: sim.send(np.full(N, 150.0)), sim.read, lambda: sim.step(0.1), sim.reset):
        with pytest.raises(BackendError):
            call()


def test_context_manager_connects_and_disconnects():
    hand = create_hand("recording")
    with hand as entered:
        assert entered is hand and hand.is_connected
        hand.send(np.full(N, 150.0))
    assert not hand.is_connected
    with pytest.raises(BackendError):
        hand.send(np.full(N, 150.0))
    with pytest.raises(RuntimeError), SimHand() as sim:
        assert sim.is_connected and sim.model is not None
        raise RuntimeError("boom")
    assert not sim.is_connected and sim.model is None


# ---- the twin ------------------------------------------------------------------------------------------------------------

def test_sim_hand_reaches_the_command(sim_hand):
    # A pose in which no digit touches another (the thumb half raised), so every joint is where its cables put it.
    command = np.array([160, 150, 150, 100, 110, 110, 150, 95, 95, 120, 160, 160, 170, 130, 130], dtype=float)
    sent = sim_hand.send(command)
    np.testing.assert_allclose(sent.joints, command, atol=1e-6)
    sim_hand.settle(1.0)
    reached = sim_hand.read()
    assert reached.shape == (N,)
    np.testing.assert_allclose(reached, command, atol=2.0)
    np.testing.assert_allclose(sim_hand.read_sideways_deg(), 0.0, atol=1.0)
    assert sim_hand.time == pytest.approx(1.0, abs=sim_hand.model.opt.timestep)


@pytest.mark.parametrize("seconds", [-1, -0.001, float("nan"), float("inf"), float("-inf")])
def test_sim_step_rejects_bad_durations(sim_hand, seconds):
    with pytest.raises(CommandError, match="simulated time"):
        sim_hand.step(seconds)
    assert sim_hand.time == 0.0


@pytest.mark.parametrize("seconds", [None, "1"])
def test_sim_step_rejects_non_numbers(sim_hand, seconds):
    with pytest.raises(CommandError, match="simulated time"):
        sim_hand.step(seconds)


def test_sim_reset_returns_to_the_straight_hand(sim_hand):
    np.testing.assert_allclose(sim_hand.read(), 180.0, atol=1e-9)
    sim_hand.send(np.full(N, 100.0))
    sim_hand.settle(0.5)
    assert np.all(sim_hand.read() < 160.0)  # the thumb stops on the curled index finger, short of 100
    sim_hand.reset()
    assert sim_hand.time == 0.0
    np.testing.assert_allclose(sim_hand.read(), 180.0, atol=1e-9)
    sim_hand.step(0.5)  # the targets were released too: the hand stays open
    np.testing.assert_allclose(sim_hand.read(), 180.0, atol=1.0)
