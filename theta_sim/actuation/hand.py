"""The one actuator interface: every backend (the MuJoCo twin, the real hand over serial, test fakes) is a Hand.

A command is 15 interior joint angles in degrees (the paper's convention, JOINT_NAMES order, or a mapping by name).
``send()`` validates it, clamps it to the joint limits, retargets it where the hand has a ``retarget`` (the operator's
angles made into the DexHand's: ``theta_sim.twin.retarget``), maps it through the calibrated ServoMap to 15 horn
angles, clamps those to each servo's calibrated range, hands them to the backend and returns exactly what was sent.
"""

from __future__ import annotations

import dataclasses
import math
from abc import ABC, abstractmethod
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from numbers import Real
from typing import ClassVar

import numpy as np

from theta_sim.actuation.calibration import DEFAULT_DEVICE_ID, Calibration, load_calibration
from theta_sim.actuation.servo_map import ServoMap, servo_index
from theta_sim.errors import BackendError, CommandError
from theta_sim.joints import JOINT_NAMES, MAX_INTERIOR_DEG, MIN_INTERIOR_DEG, joint_index
from theta_sim.twin.dimensions import SERVO_NAMES

Command = Sequence[float] | Mapping[str, float] | np.ndarray


def _as_named_array(values: Command, names: tuple[str, ...], index_of, kind: str) -> np.ndarray:
    """A length-checked float array in ``names`` order from a sequence or a name -> value mapping."""
    if isinstance(values, Mapping):
        unknown = [key for key in values if key not in names]
        missing = [name for name in names if name not in values]
        if unknown or missing:
            raise CommandError(f"{kind} command: unknown {unknown}, missing {missing}; expected: {', '.join(names)}")
        items = [(name, values[name]) for name in names]
    else:
        zero_dim = isinstance(values, np.ndarray) and values.ndim == 0  # has __len__, but len() raises
        if isinstance(values, (str, bytes)) or not hasattr(values, "__len__") or zero_dim:
            raise CommandError(f"{kind} command must be {len(names)} numbers, got {type(values).__name__}")
        if len(values) != len(names):
            raise CommandError(f"{kind} command needs {len(names)} values ({', '.join(names)}), got {len(values)}")
        items = list(zip(names, values))
    out = np.empty(len(names))
    for name, value in items:
        if isinstance(value, bool) or not isinstance(value, (Real, np.number)):
            raise CommandError(f"{kind} {name!r}: {value!r} is not a number")
        try:
            number = float(value)
        except OverflowError:  # an int too large for a float
            number = math.inf
        if not math.isfinite(number):
            raise CommandError(f"{kind} {name!r}: {value!r} is not a finite number")
        out[index_of(name)] = number
    return out


def parse_command(command: Command) -> np.ndarray:
    """15 interior angles as floats in JOINT_NAMES order, from a sequence or a mapping of all 15 names.

    Wrong length, unknown or missing names, non-numbers, NaN and inf raise CommandError; the range is not checked.
    """
    return _as_named_array(command, JOINT_NAMES, joint_index, "joint")


def validate_command(command: Command, *, clamp: bool = True) -> np.ndarray:
    """15 interior angles as floats in JOINT_NAMES order.

    Wrong length, unknown names, non-numbers, NaN and inf raise CommandError. Angles outside the twin's joint
    range [90, 180] are clamped to it when ``clamp`` (the paper's +-5 deg jitter takes a 180 deg label to 185),
    otherwise they raise.
    """
    return _limit_to_joint_range(parse_command(command), clamp)


def _limit_to_joint_range(angles: np.ndarray, clamp: bool) -> np.ndarray:
    outside = [(n, a) for n, a in zip(JOINT_NAMES, angles) if not MIN_INTERIOR_DEG <= a <= MAX_INTERIOR_DEG]
    if outside and not clamp:
        listed = ", ".join(f"{n}={a:g}" for n, a in outside)
        raise CommandError(f"joint angles outside [{MIN_INTERIOR_DEG:g}, {MAX_INTERIOR_DEG:g}] deg: {listed}")
    return np.clip(angles, MIN_INTERIOR_DEG, MAX_INTERIOR_DEG)


@dataclass(frozen=True)
class Sent:
    """What a send() actually delivered: joint angles after the joint-limit clamp and horn angles after calibration."""

    servos: np.ndarray  # 15 horn degrees actually sent, SERVO_NAMES order
    joints: np.ndarray  # the 15 interior angles those horns settle the hand at (PIP/DIP coupling applied)
    requested: np.ndarray | None = None  # the 15-angle command after the joint-limit clamp (None for send_servos)
    retargeted: np.ndarray | None = None  # what the hand's retarget made of ``requested`` (None: no retarget)
    clamped_joints: tuple[str, ...] = ()
    clamped_servos: tuple[str, ...] = ()

    def as_dict(self) -> dict:
        named = lambda values: None if values is None else dict(zip(JOINT_NAMES, map(float, values)))  # noqa: E731
        return {
            "requested": named(self.requested),
            "retargeted": named(self.retargeted),
            "joints": named(self.joints),
            "servos": dict(zip(SERVO_NAMES, map(float, self.servos))),
            "clamped_joints": list(self.clamped_joints),
            "clamped_servos": list(self.clamped_servos),
        }


class Hand(ABC):
    """A DexHand, simulated or real. Use as a context manager, or call connect() / disconnect().

    What a backend can do is part of the interface, never probed: ``clock`` says whether ``time`` and ``settle()``
    are simulated (the twin) or wall-clock (hardware); ``reports_pose`` whether ``read()`` knows the pose;
    ``simulation()`` gives the MuJoCo model and data where there are any (for cameras). Every backend honours the
    slew limit ``slew_deg_per_s``, measured on its own clock.
    """

    backend: ClassVar[str] = ""  # the registry name ("sim", "serial")
    default_device_id: ClassVar[str] = DEFAULT_DEVICE_ID  # calibration entry used when none is given
    clock: ClassVar[str] = "wall"  # "simulated": time passes only in settle(); "wall": it passes anyway

    def __init__(self, calibration: Calibration | None = None, *, slew_deg_per_s: float | None = None) -> None:
        if slew_deg_per_s is not None and not (isinstance(slew_deg_per_s, Real) and slew_deg_per_s > 0
                                               and math.isfinite(slew_deg_per_s)):
            raise BackendError(f"slew limit must be a finite number > 0 deg/s, got {slew_deg_per_s!r}")
        self.calibration = calibration or load_calibration(self.default_device_id)
        self.servo_map = ServoMap(self.calibration)
        self.slew_deg_per_s = slew_deg_per_s
        # Operator angles -> the angles this hand should take (e.g. twin.retarget.PinchRetarget); None: as given.
        self.retarget: Callable[[np.ndarray], np.ndarray] | None = None
        self._slew_from: tuple[float, np.ndarray] | None = None  # (time, horns) the hand is known to hold
        self._connected = False

    # -- lifecycle ---------------------------------------------------------------------------------------------
    @property
    def is_connected(self) -> bool:
        return self._connected

    def connect(self) -> None:
        if not self._connected:
            self._connect()
            self._connected = True

    def disconnect(self) -> None:
        if self._connected:
            self._disconnect()
            self._connected = False

    def __enter__(self) -> Hand:
        self.connect()
        return self

    def __exit__(self, *exc_info) -> None:
        self.disconnect()

    # -- commands ----------------------------------------------------------------------------------------------
    def send(self, command: Command, *, clamp: bool = True) -> Sent:
        """Drive the hand towards 15 interior joint angles; returns what was sent (see module docstring)."""
        requested = parse_command(command)
        joints = _limit_to_joint_range(requested, clamp)
        clamped_joints = tuple(name for name, a, b in zip(JOINT_NAMES, requested, joints) if a != b)
        retargeted = None
        if self.retarget is not None:
            retargeted = _limit_to_joint_range(parse_command(self.retarget(joints)), True)
        sent = self._send_horns(self.servo_map.unclamped_servo_angles(joints if retargeted is None else retargeted))
        return dataclasses.replace(sent, requested=joints, retargeted=retargeted, clamped_joints=clamped_joints)

    def send_servos(self, horn_deg: Command) -> Sent:
        """Set the 15 horn angles directly (SERVO_NAMES order or by name), clamped to the calibration."""
        return self._send_horns(_as_named_array(horn_deg, SERVO_NAMES, servo_index, "servo"))

    def _send_horns(self, horn_deg: np.ndarray) -> Sent:
        self._require_connected()
        servos = self.servo_map.clamp(horn_deg)
        changed = ~np.isclose(horn_deg, servos, rtol=0.0, atol=1e-9)
        clamped = tuple(name for name, moved in zip(SERVO_NAMES, changed) if moved)
        servos = self.servo_map.clamp(self._slew(servos))  # whatever the limit shapes, the range holds
        self._write_servos(servos)
        self._holding(servos)
        return Sent(servos, self.servo_map.joint_angles(servos), clamped_servos=clamped)

    def slack(self) -> Sent:
        """Release every cable (each horn to the end of its travel away from pulling): the springs open the hand."""
        return self.send_servos(np.array([c.min_deg if not c.inverted else c.max_deg
                                          for c in self.calibration.ordered()]))

    def _require_connected(self) -> None:
        if not self._connected:
            raise BackendError(f"{type(self).__name__} is not connected; call connect() or use 'with'")

    def _slew(self, horn_deg: np.ndarray) -> np.ndarray:
        """No servo moves faster than slew_deg_per_s (on the hand's clock) from the pose the hand is known to hold.

        That pose is the last one sent, or what the hardware last confirmed holding (``_holding``); with none known
        (a twin just connected) the first command goes out as it is.
        """
        if self.slew_deg_per_s is None or self._slew_from is None:
            return horn_deg
        then, previous = self._slew_from
        step = self.slew_deg_per_s * max(0.0, self.time - then)
        return previous + np.clip(horn_deg - previous, -step, step)  # between two in-range targets

    def _holding(self, horn_deg: np.ndarray) -> None:
        """The hand holds these horn angles now: where the next command's slew starts."""
        self._slew_from = (self.time, np.array(horn_deg, dtype=float))

    # -- capabilities -------------------------------------------------------------------------------------------
    @property
    def reports_pose(self) -> bool:
        """Whether read() knows the pose (a protocol without acknowledgements cannot)."""
        return True

    def simulation(self):
        """(MuJoCo model, data) of a simulated hand, for cameras; None for hardware."""
        return None

    @property
    @abstractmethod
    def time(self) -> float:
        """Seconds on the hand's clock (simulated for the twin, monotonic wall time for hardware)."""

    @abstractmethod
    def settle(self, seconds: float) -> None:
        """Hold the pose for ``seconds`` on the hand's clock: the twin steps its physics, hardware waits (and keeps
        its watchdog fed)."""

    # -- what a backend implements ------------------------------------------------------------------------------
    @abstractmethod
    def _connect(self) -> None: ...

    @abstractmethod
    def _disconnect(self) -> None: ...

    @abstractmethod
    def _write_servos(self, horn_deg: np.ndarray) -> None:
        """Deliver 15 horn angles (already validated and clamped, SERVO_NAMES order)."""

    @abstractmethod
    def read(self) -> np.ndarray:
        """The 15 interior joint angles the backend reports (measured for the twin, acknowledged for hardware)."""

