"""The firmware's limits table is generated from the calibration the host uses, and the shipped one is current."""

from __future__ import annotations

import re

from theta_sim.actuation.calibration import load_calibration
from theta_sim.actuation.firmware_limits import BEGIN, END, HAND_CONFIG_H, limits_block, write_limits
from theta_sim.actuation.serial_hand import SerialHand
from theta_sim.cli import main
from theta_sim.twin.dimensions import SERVO_NAMES


def _entries(block: str) -> list[tuple[int, int, int]]:
    return [tuple(map(int, m)) for m in re.findall(r"\{(\d+), (\d+), (\d+)\}", block)]


def test_shipped_firmware_table_equals_the_serial_backends_default_calibration():
    text = HAND_CONFIG_H.read_text()
    shipped = text[text.index(BEGIN): text.index(END) + len(END) + 1]
    assert shipped == limits_block(load_calibration(SerialHand.default_device_id)), \
        "run `theta-sim firmware-limits --write` after editing calibration.json"


def test_inverted_servos_are_safe_at_their_maximum():
    calibration = load_calibration("dexhand-example")
    for servo, (low, high, safe) in zip(calibration.ordered(), _entries(limits_block(calibration))):
        assert (low, high) == (round(servo.min_deg * 10), round(servo.max_deg * 10))
        assert safe == (high if servo.inverted else low)  # the end of travel that releases the cable


def test_write_replaces_only_the_table(tmp_path, capsys):
    copy = tmp_path / "hand_config.h"
    copy.write_text(HAND_CONFIG_H.read_text())
    write_limits(load_calibration("dexhand-example"), copy)
    before, after = HAND_CONFIG_H.read_text(), copy.read_text()
    assert after.split(BEGIN)[0] == before.split(BEGIN)[0] and after.split(END)[1] == before.split(END)[1]
    assert main(["firmware-limits", "--device-id", "dexhand-example"]) == 0
    assert capsys.readouterr().out in after


def test_a_table_from_the_users_calibration_file_names_that_file(tmp_path, capsys):
    mine = tmp_path / "mycal.json"
    mine.write_text((HAND_CONFIG_H.parents[2] / "theta_sim" / "data" / "calibration.json").read_text())
    assert main(["firmware-limits", "--device-id", "dexhand-example", "--calibration", str(mine)]) == 0
    header = capsys.readouterr().out.splitlines()[:2]
    assert f"--calibration {mine}" in header[0] and str(mine) in " ".join(header)
    assert "theta_sim/data/calibration.json" not in " ".join(header)


# The stock DexHand sketch attaches its servos so (TheRobotStudio/V1.0-Dexhand, "V1.0 DexHand_12/Hand_12b.ino" at
# e88ebd7, setup(), lines 162-181), and each THETA servo takes its stock counterpart's pin (firmware/README.md).
STOCK_ATTACH = {"FON": 50, "FII": 51, "FTN": 48, "MON": 52, "MIN": 53, "MTN": 49, "ROI": 30, "RII": 31, "RTI": 26,
                "LON": 28, "LII": 29, "LTI": 27, "TON": 47, "TII": 45, "TTN": 46, "TRN": 24}
COUNTERPART = {"thumb_knuckle_outward": "TON", "thumb_knuckle_inward": "TII", "thumb_tendon": "TTN",
               "index_knuckle_radial": "FON", "index_knuckle_ulnar": "FII", "index_tendon": "FTN",
               "middle_knuckle_radial": "MON", "middle_knuckle_ulnar": "MIN", "middle_tendon": "MTN",
               "ring_knuckle_radial": "RII", "ring_knuckle_ulnar": "ROI", "ring_tendon": "RTI",
               "pinky_knuckle_radial": "LII", "pinky_knuckle_ulnar": "LON", "pinky_tendon": "LTI"}


def test_the_default_pins_are_the_stock_dexhands_wiring():
    text = HAND_CONFIG_H.read_text()
    table = text[text.index("SERVO_PINS[NUM_SERVOS] = {"):]
    table = table[: table.index("};")]
    pins = dict(re.findall(r"^\s*(\d+),\s*//\s*\d+ (\w+)", table, flags=re.M))
    assert list(pins.values()) == list(SERVO_NAMES), "SERVO_PINS must list the servos in SERVO_NAMES order"
    assert {name: int(pin) for pin, name in pins.items()} == {
        name: STOCK_ATTACH[COUNTERPART[name]] for name in SERVO_NAMES}
