"""The firmware's limits table is generated from the calibration the host uses, and the shipped one is current."""

from __future__ import annotations

import re

from theta_sim.actuation.calibration import load_calibration
from theta_sim.actuation.firmware_limits import BEGIN, END, HAND_CONFIG_H, limits_block, write_limits
from theta_sim.actuation.serial_hand import SerialHand
from theta_sim.cli import main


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
