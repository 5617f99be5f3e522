"""The stock DexHand firmware's frame (``dexhand-v1``): 15 joint angles in, 28 bytes out, through a mapping table.

The stock sketch (TheRobotStudio/V1.0-Dexhand, ``V1.0 DexHand_12/Hand_12b.ino`` at e88ebd7; its behaviour, with
line numbers, is in docs/stock-firmware.md) reads 23 data bytes whose meanings and ranges are its own: per digit a
knuckle flexion byte, a knuckle yaw byte and a tendon byte, each clamped to a narrow band (flexion 150-170,
L457), then the thumb's basal rotation and three wrist bytes. A byte outside its band is clamped, so an encoder
that sent interior degrees straight would saturate everything at or below 150: a half-closed hand would look like a
fist. This encoder spreads THETA's interior range 90-180 over each band instead (``StockMapping``, loaded from
``theta_sim/data/stock_firmware.json``), so every byte it sends is one the sketch applies unchanged.

Frame: ``FE FE``, 23 data bytes, a checksum byte C with ``(sum(data) + C) & 0xFF == 0xFF``, ``FD FD``
(L337-L389). No acknowledgement ever comes back on the USB port.
"""

from __future__ import annotations

import json
import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

from theta_sim.actuation.protocols import ProtocolError, round_half_up
from theta_sim.errors import CalibrationError
from theta_sim.joints import JOINT_NAMES, MAX_INTERIOR_DEG, MIN_INTERIOR_DEG

START, END = b"\xfe\xfe", b"\xfd\xfd"
DATA_LEN, FRAME_LEN = 23, 28
MAPPING_JSON = Path(__file__).resolve().parent.parent / "data" / "stock_firmware.json"
DEFAULT_SKETCH = "Hand_12b-e88ebd7"
# Byte positions (L452-L639): per digit (flex, yaw, tendon) in this order, then the thumb's rotation and the wrist.
DIGIT_ORDER = ("index", "middle", "ring", "pinky", "thumb")  # bytes 0-2, 3-5, 6-8, 9-11, 12-14
THUMB_ROTATION_BYTE, WRIST_BYTES, PADDING_BYTES = 15, (16, 17, 18), (19, 20, 21, 22)
# While the sketch is out of step it takes the first FE it sees for a frame start (docs/stock-firmware.md 1.3): a
# checksum of FE would make that resync slower, so one padding byte (unused by the sketch, L367) steers it away.
_RESYNC_BYTE = 0xFE


@dataclass(frozen=True)
class DigitBytes:
    """One digit's three bytes: flexion and tendon bands (low = fully flexed, high = straight) and the yaw byte."""
    flex_band: tuple[int, int]
    yaw: int
    tendon_band: tuple[int, int]


@dataclass(frozen=True)
class StockMapping:
    """What each of the 23 bytes means to one version of the stock sketch (one entry of stock_firmware.json)."""
    sketch: str
    digits: dict[str, DigitBytes]
    thumb_rotation: int
    wrist: tuple[int, int, int]  # pitch, yaw, rotation

    def __post_init__(self) -> None:
        if sorted(self.digits) != sorted(DIGIT_ORDER):
            raise CalibrationError(f"stock mapping {self.sketch!r}: digits must be {', '.join(DIGIT_ORDER)}, "
                                   f"got {', '.join(sorted(self.digits))}")
        values = [self.thumb_rotation, *self.wrist]
        for name, digit in self.digits.items():
            for band_name, (low, high) in (("flex_band", digit.flex_band), ("tendon_band", digit.tendon_band)):
                if not low < high:
                    raise CalibrationError(f"stock mapping {self.sketch!r}, {name}: {band_name} needs low < high, "
                                           f"got {low}, {high}")
                values += [low, high]
            values.append(digit.yaw)
        for value in values:
            # Bytes up to 180 stay clear of the FD / FE markers, and Servo.write clamps at 180 anyway.
            if isinstance(value, bool) or not isinstance(value, int) or not 0 <= value <= 180:
                raise CalibrationError(f"stock mapping {self.sketch!r}: every byte must be an integer 0..180, "
                                       f"got {value!r}")


def _pair(value, what: str) -> tuple[int, int]:
    if not isinstance(value, list) or len(value) != 2:
        raise CalibrationError(f"{what}: expected [low, high], got {value!r}")
    return value[0], value[1]


def load_stock_mapping(sketch: str = DEFAULT_SKETCH, path: str | Path | None = None) -> StockMapping:
    """One sketch's entry of ``path`` (default: the shipped stock_firmware.json); CalibrationError if it is bad."""
    path = Path(path) if path is not None else MAPPING_JSON
    try:
        sketches = json.loads(path.read_text())["sketches"]
        entry = sketches[sketch]
    except FileNotFoundError:
        raise CalibrationError(f"stock-firmware mapping {path} does not exist") from None
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as error:
        raise CalibrationError(f"stock-firmware mapping {path} cannot be read: {error}") from None
    except (KeyError, TypeError):
        raise CalibrationError(f"stock-firmware mapping {path} has no sketch {sketch!r}") from None
    what = f"stock mapping {sketch!r} in {path}"
    try:
        digits = {name: DigitBytes(_pair(d["flex_band"], f"{what}, {name}"), d["yaw"],
                                   _pair(d["tendon_band"], f"{what}, {name}"))
                  for name, d in entry["digits"].items()}
        wrist = entry["wrist"]
        if not isinstance(wrist, list) or len(wrist) != 3:
            raise CalibrationError(f"{what}: wrist must be [pitch, yaw, rotation], got {wrist!r}")
        return StockMapping(sketch, digits, entry["thumb_rotation"], tuple(wrist))
    except (KeyError, TypeError, AttributeError) as error:
        raise CalibrationError(f"{what}: missing or malformed field ({error})") from None


def _band_byte(interior_deg: float, band: tuple[int, int]) -> int:
    """Interior 90 (fully flexed) -> the band's low end, 180 (straight) -> its high end, linearly."""
    low, high = band
    fraction = (interior_deg - MIN_INTERIOR_DEG) / (MAX_INTERIOR_DEG - MIN_INTERIOR_DEG)
    return round_half_up(low + fraction * (high - low))


def _checked_angles(interior_deg: Sequence[float]) -> dict[str, float]:
    try:
        values = [float(v) for v in interior_deg]
    except (TypeError, ValueError) as error:
        raise ProtocolError(f"dexhand-v1: every joint angle must be a number ({error})") from None
    if len(values) != len(JOINT_NAMES):
        raise ProtocolError(f"dexhand-v1: expected {len(JOINT_NAMES)} joint angles, got {len(values)}")
    for name, value in zip(JOINT_NAMES, values, strict=True):
        if not math.isfinite(value):
            raise ProtocolError(f"dexhand-v1: {name} is {value}, not finite")
    # The hand's joints cover 90-180: beyond it a byte would leave its band, and the sketch would clamp it anyway.
    return {name: min(max(v, MIN_INTERIOR_DEG), MAX_INTERIOR_DEG) for name, v in zip(JOINT_NAMES, values, strict=True)}


def data_bytes(interior_deg: Sequence[float], mapping: StockMapping) -> list[int]:
    """The 23 data bytes for 15 interior angles (JOINT_NAMES order), padding included."""
    angle = _checked_angles(interior_deg)
    data: list[int] = []
    for digit in DIGIT_ORDER:
        entry = mapping.digits[digit]
        tendon = (angle[f"{digit}_pip"] + angle[f"{digit}_dip"]) / 2.0  # one tendon pulls both outer joints
        data += [_band_byte(angle[f"{digit}_mcp"], entry.flex_band), entry.yaw,
                 _band_byte(tendon, entry.tendon_band)]
    data.append(mapping.thumb_rotation)
    data += list(mapping.wrist)
    data += [0] * len(PADDING_BYTES)
    if _checksum(data) == _RESYNC_BYTE:
        data[PADDING_BYTES[-1]] = 1
    return data


def _checksum(data: Sequence[int]) -> int:
    return 0xFF - (sum(data) & 0xFF)


def frame(data: Sequence[int]) -> bytes:
    """The 28-byte frame around 23 data bytes."""
    if len(data) != DATA_LEN or not all(0 <= b <= 0xFF for b in data):
        raise ProtocolError(f"dexhand-v1 needs {DATA_LEN} data bytes 0..255, got {list(data)!r}")
    return START + bytes(data) + bytes((_checksum(data),)) + END


def encode(interior_deg: Sequence[float], mapping: StockMapping) -> bytes:
    """The stock frame for a 15-angle command."""
    return frame(data_bytes(interior_deg, mapping))


def decode(raw: bytes) -> tuple[int, ...]:
    """The 23 data bytes of a stock frame; ProtocolError for a wrong length, marker or checksum."""
    if len(raw) != FRAME_LEN:
        raise ProtocolError(f"dexhand-v1 frame must be {FRAME_LEN} bytes, got {len(raw)}")
    if raw[:2] != START or raw[-2:] != END:
        raise ProtocolError(f"dexhand-v1 frame markers wrong: {raw[:2].hex()} ... {raw[-2:].hex()}")
    data = bytes(raw[2 : 2 + DATA_LEN])
    if (sum(data) + raw[2 + DATA_LEN]) & 0xFF != 0xFF:
        raise ProtocolError("dexhand-v1 checksum mismatch")
    return tuple(data)
