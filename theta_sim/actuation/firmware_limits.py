"""The firmware's per-servo limits table, generated from a calibration entry, so host and hand always agree.

``firmware/theta_hand/hand_config.h`` holds the table between two marker lines; ``theta-sim firmware-limits``
prints it for any device id or rewrites it in place, and a test keeps the shipped file equal to device "sim".
"""

from __future__ import annotations

import re
from pathlib import Path

from theta_sim.actuation.calibration import Calibration
from theta_sim.errors import ThetaSimError
from theta_sim.files import write_atomic
from theta_sim.twin.dimensions import SERVO_NAMES

HAND_CONFIG_H = Path(__file__).resolve().parents[2] / "firmware" / "theta_hand" / "hand_config.h"
BEGIN = "// BEGIN GENERATED LIMITS"
END = "// END GENERATED LIMITS"


def _tenths(degrees: float) -> int:
    return int(round(degrees * 10))


def limits_block(calibration: Calibration, source: Path | None = None) -> str:
    """The C table, markers included: min, max and safe (slack) horn angle per servo, tenths of a degree. Its
    comment names the command and the calibration file (``source``; None: the shipped one) it came from."""
    option = "" if source is None else f" --calibration {source}"
    where = "theta_sim/data/calibration.json" if source is None else str(source)
    lines = [f"{BEGIN}: `theta-sim firmware-limits --device-id {calibration.device_id}{option}` writes this",
             f"// table from {where} (min_deg / max_deg x 10). The safe angle is the end of travel",
             "// away from pulling (min_deg; max_deg for an inverted servo), as Hand.slack() sends.",
             "static const ServoLimits SERVO_LIMITS[NUM_SERVOS] = {"]
    for index, (name, servo) in enumerate(zip(SERVO_NAMES, calibration.ordered())):
        safe = servo.max_deg if servo.inverted else servo.min_deg
        entry = f"{{{_tenths(servo.min_deg)}, {_tenths(servo.max_deg)}, {_tenths(safe)}}},"
        lines.append(f"    {entry:<19}// {index:2d} {name}")
    lines += ["};",
              "// The thumb's rotation servo, not one of the 15, holds this angle (thumb_rotation_hold_deg x 10).",
              f"#define THUMB_ROTATION_HOLD_TENTHS {_tenths(calibration.thumb_rotation_hold_deg)}",
              END]
    return "\n".join(lines) + "\n"


def write_limits(calibration: Calibration, path: Path = HAND_CONFIG_H, source: Path | None = None) -> Path:
    """Replace the generated table in ``path`` (a hand_config.h with the two marker lines); ``source``: the
    calibration file it came from (None: the shipped one)."""
    text = path.read_text()
    pattern = re.compile(re.escape(BEGIN) + r".*?" + re.escape(END) + r"\n", re.DOTALL)
    if not pattern.search(text):
        raise ThetaSimError(f"{path} has no '{BEGIN}' ... '{END}' block to replace")
    return write_atomic(path, pattern.sub(lambda _: limits_block(calibration, source), text).encode())
