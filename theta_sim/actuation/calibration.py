"""Per-servo calibration held as data: a JSON file keyed by device id.

Every servo has ``min_deg`` / ``max_deg`` (the horn travel it may use, 0..180), ``offset_deg`` (the horn angle at
which its cable is just taut with the joints straight) and ``inverted`` (a mirrored servo pulls by turning down).
A horn angle outside [min_deg, max_deg] is never sent to any backend. Per device, ``thumb_rotation_hold_deg`` is
the angle the firmware holds the thumb's rotation servo at (not one of the 15).
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path

from theta_sim.errors import CalibrationError
from theta_sim.twin.dimensions import SERVO_NAMES

CALIBRATION_JSON = Path(__file__).resolve().parent.parent / "data" / "calibration.json"
DEFAULT_DEVICE_ID = "sim"
SERVO_TRAVEL_DEG = (0.0, 180.0)  # hobby servos: 700-2300 us spans about 180 deg of horn (REFERENCE section 2)


def _finite(value: int | float) -> bool:
    try:
        return math.isfinite(value)
    except OverflowError:  # a JSON integer too large for a float
        return False


@dataclass(frozen=True)
class ServoCalibration:
    min_deg: float
    max_deg: float
    offset_deg: float
    inverted: bool = False

    def __post_init__(self) -> None:
        values = {"min_deg": self.min_deg, "max_deg": self.max_deg, "offset_deg": self.offset_deg}
        for key, value in values.items():
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not _finite(value):
                raise CalibrationError(f"{key} must be a finite number, got {value!r}")
        lo, hi = SERVO_TRAVEL_DEG
        if not lo <= self.min_deg < self.max_deg <= hi:
            raise CalibrationError(f"need {lo:g} <= min_deg < max_deg <= {hi:g}, got {self.min_deg:g}, {self.max_deg:g}")
        if not self.min_deg <= self.offset_deg <= self.max_deg:
            raise CalibrationError(f"offset_deg {self.offset_deg:g} lies outside [{self.min_deg:g}, {self.max_deg:g}]")
        if not isinstance(self.inverted, bool):
            raise CalibrationError(f"inverted must be true or false, got {self.inverted!r}")

    @property
    def direction(self) -> float:
        """+1 if pulling the cable turns the horn up from offset_deg, -1 if inverted (ServoMap applies it)."""
        return -1.0 if self.inverted else 1.0


# The thumb's basal rotation servo is not one of the 15: it holds one horn angle, the one that turns the thumb to
# THUMB_ROTATION_RAD (theta_sim/twin/dimensions.py). 120 deg is what the stock sketch writes to it in its rest pose
# (TRN 120, docs/stock-firmware.md); measure your hand's.
DEFAULT_THUMB_ROTATION_HOLD_DEG = 120.0


@dataclass(frozen=True)
class Calibration:
    device_id: str
    servos: dict[str, ServoCalibration]
    thumb_rotation_hold_deg: float = DEFAULT_THUMB_ROTATION_HOLD_DEG

    def __post_init__(self) -> None:
        hold = self.thumb_rotation_hold_deg
        lo, hi = SERVO_TRAVEL_DEG
        if isinstance(hold, bool) or not isinstance(hold, (int, float)) or not _finite(hold) or not lo <= hold <= hi:
            raise CalibrationError(f"calibration {self.device_id!r}: thumb_rotation_hold_deg must be a number in "
                                   f"{lo:g}..{hi:g}, got {hold!r}")
        missing = [name for name in SERVO_NAMES if name not in self.servos]
        unknown = [name for name in self.servos if name not in SERVO_NAMES]
        if missing or unknown:
            raise CalibrationError(
                f"calibration {self.device_id!r}: missing servos {missing}, unknown servos {unknown}; "
                f"expected exactly: {', '.join(SERVO_NAMES)}"
            )

    def ordered(self) -> tuple[ServoCalibration, ...]:
        """Calibrations in SERVO_NAMES order, matching every 15-servo array."""
        return tuple(self.servos[name] for name in SERVO_NAMES)


def _servo_from_json(device_id: str, name: str, entry: object) -> ServoCalibration:
    if not isinstance(entry, dict):
        raise CalibrationError(f"calibration {device_id!r}, servo {name!r}: expected an object, got {entry!r}")
    keys = {"min_deg", "max_deg", "offset_deg", "inverted"}
    if set(entry) - keys or not {"min_deg", "max_deg", "offset_deg"} <= set(entry):
        raise CalibrationError(f"calibration {device_id!r}, servo {name!r}: keys must be {sorted(keys)}, "
                               f"got {sorted(entry)}")
    try:
        return ServoCalibration(**entry)
    except CalibrationError as error:
        raise CalibrationError(f"calibration {device_id!r}, servo {name!r}: {error}") from None


def load_calibration(device_id: str = DEFAULT_DEVICE_ID, path: str | Path | None = None) -> Calibration:
    """Read one device's calibration from ``path`` (default: the shipped file)."""
    path = Path(path) if path is not None else CALIBRATION_JSON
    try:
        document = json.loads(path.read_text())
    except FileNotFoundError:
        raise CalibrationError(f"calibration file {path} does not exist") from None
    except json.JSONDecodeError as error:
        raise CalibrationError(f"calibration file {path} is not valid JSON: {error}") from None
    except (OSError, UnicodeDecodeError) as error:
        raise CalibrationError(f"calibration file {path} cannot be read: {error}") from None
    devices = document.get("devices") if isinstance(document, dict) else None
    if not isinstance(devices, dict):
        raise CalibrationError(f"calibration file {path}: expected {{\"devices\": {{<device id>: ...}}}}")
    if device_id not in devices:
        raise CalibrationError(f"calibration file {path} has no device {device_id!r}; "
                               f"available: {', '.join(sorted(devices))}")
    entry = devices[device_id] if isinstance(devices[device_id], dict) else {}
    servos = entry.get("servos")
    if not isinstance(servos, dict):
        raise CalibrationError(f"calibration {device_id!r} in {path}: expected an object with \"servos\"")
    hold = entry.get("thumb_rotation_hold_deg", DEFAULT_THUMB_ROTATION_HOLD_DEG)
    return Calibration(device_id, {name: _servo_from_json(device_id, name, e) for name, e in servos.items()}, hold)
