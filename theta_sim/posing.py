"""Drive a hand to a pose and report what was asked, what was sent and what the hand reached."""

from __future__ import annotations

import math
from dataclasses import dataclass
from numbers import Real

import numpy as np

from theta_sim.actuation.hand import Command, Hand, Sent, parse_command
from theta_sim.errors import CommandError
from theta_sim.joints import JOINT_NAMES
from theta_sim.twin.dimensions import SERVO_NAMES

DEFAULT_SETTLE_S = 1.0


def _rounded(values) -> list[float]:
    return [round(float(v), 3) for v in values]


@dataclass(frozen=True)
class PoseReport:
    command: np.ndarray  # the 15 interior degrees as asked for, before any clamping
    sent: Sent
    reached: np.ndarray | None  # 15 interior degrees measured (twin) or acknowledged (hardware); None: unknown
    settled_s: float  # seconds held on the hand's clock (simulated: whole physics steps; or wall time)
    touching: tuple[tuple[str, str], ...] | None = None  # the twin's parts in contact at the end; None: not a twin
    tip_gap_m: float | None = None  # touching gestures on the twin: thumb tip to the fingertip it should meet

    def as_dict(self) -> dict:
        """The JSON of ``theta-sim pose --json``: joint names, then angle lists in that order, and the servos."""
        return {
            "joints": list(JOINT_NAMES),
            "command": _rounded(self.command),
            "sent": _rounded(self.sent.requested),  # the command after the joint-limit clamp
            # what the hand's retarget made of it (the angles the hand was driven to); None: no retarget
            "retargeted": None if self.sent.retargeted is None else _rounded(self.sent.retargeted),
            "reached": None if self.reached is None else _rounded(self.reached),
            "servos": dict(zip(SERVO_NAMES, _rounded(self.sent.servos))),
            "clamped_joints": list(self.sent.clamped_joints),
            "clamped_servos": list(self.sent.clamped_servos),
            "settled_s": round(self.settled_s, 6),
            "touching": None if self.touching is None else [list(pair) for pair in self.touching],
            "tip_gap_m": None if self.tip_gap_m is None else round(self.tip_gap_m, 5),
        }


def drive_to(hand: Hand, command: Command, settle_s: float = DEFAULT_SETTLE_S,
             pinch: tuple[str, ...] = ()) -> PoseReport:
    """Send the command, hold it for ``settle_s`` on the hand's clock, then read it back. On the twin, also which
    of its parts touch, and with ``pinch`` (the fingers a touching gesture's thumb should meet) how far apart the
    tips are."""
    if isinstance(settle_s, bool) or not isinstance(settle_s, Real) or not math.isfinite(settle_s) or settle_s < 0:
        raise CommandError(f"settle time must be a finite number of seconds >= 0, got {settle_s!r}")
    command = parse_command(command)
    sent = hand.send(command)
    started = hand.time
    hand.settle(settle_s)  # simulated time on the twin; wall time, heartbeats sent, on hardware
    # A hand whose protocol has no acknowledgements (the stock firmware) cannot say where it is.
    reached = hand.read() if hand.reports_pose else None
    simulation = hand.simulation()
    if simulation is None:
        return PoseReport(command, sent, reached, hand.time - started)
    from theta_sim.twin.contacts import touching_parts
    from theta_sim.twin.pinch import tip_gap

    return PoseReport(command, sent, reached, hand.time - started, touching_parts(*simulation),
                      tip_gap(simulation[1], pinch) if pinch else None)
