"""Joint angles <-> servo horn angles, through the twin's tendons and springs.

Mechanics (quasi-static, as the hand sits once it has settled): servo ``s`` pulls its cable by ``L_s`` metres; a
fixed tendon's length is ``L = C q`` (C: moment arms, servos x joints; q: joint flexions in rad); the springs ``K``
hold the joints at the pose of least spring energy that the cables allow:

    q = P L,   P = K^-1 C^T (C K^-1 C^T)^-1          (forward: servos -> the pose the hand reaches)

A 15-angle command asks for more than the 15 servos can set independently where one cable bends PIP and DIP
together, so the command is mapped by least squares onto what the hand can reach, ``L = pinv(P) q_cmd`` (inverse).
For every digit, the thumb included, with equal PIP/DIP moment arms and springs, that bends both to the mean of the
two commanded flexions: the *coupling error* is ``|pip - dip| / 2`` on each (see ``coupling_error_deg``). For every
command whose PIP equals its DIP the round trip angles -> servos -> angles is exact. The sideways hinges (finger
abduction, the thumb's roll) are held at neutral.
"""

from __future__ import annotations

import numpy as np

from theta_sim.actuation.calibration import Calibration
from theta_sim.actuation.statics import SpringStatics
from theta_sim.joints import (
    JOINT_NAMES,
    SIDEWAYS_JOINT_NAMES,
    flexion_rad_to_interior_deg,
    interior_deg_to_flexion_rad,
)
from theta_sim.twin.dimensions import (
    JOINT_PHYSICS,
    SERVO_HORN_RADIUS,
    SERVO_NAMES,
    SERVOS,
    joint_class,
    joint_range,
)

MODEL_JOINTS: tuple[str, ...] = JOINT_NAMES + SIDEWAYS_JOINT_NAMES  # every hinge the cables act on


def moment_arm_matrix() -> np.ndarray:
    """C: metres of cable pulled by each servo (rows, SERVO_NAMES) per radian of each joint (columns, MODEL_JOINTS)."""
    matrix = np.zeros((len(SERVOS), len(MODEL_JOINTS)))
    for row, servo in enumerate(SERVOS):
        for joint, arm in servo.pulls:
            matrix[row, MODEL_JOINTS.index(joint)] = arm
    return matrix


def stiffness_vector() -> np.ndarray:
    return np.array([JOINT_PHYSICS[joint_class(joint)].stiffness for joint in MODEL_JOINTS])


def equilibrium_matrix() -> np.ndarray:
    """P: joint flexions (rad) reached for given cable pulls (m), by spring-energy minimisation (module docstring)."""
    arms, compliance = moment_arm_matrix(), np.diag(1.0 / stiffness_vector())
    return compliance @ arms.T @ np.linalg.inv(arms @ compliance @ arms.T)


def joint_limits() -> tuple[np.ndarray, np.ndarray]:
    """Lower and upper flexion limits (rad), MODEL_JOINTS order, as in the MJCF."""
    ranges = [joint_range(joint) for joint in MODEL_JOINTS]
    return np.array([r[0] for r in ranges]), np.array([r[1] for r in ranges])


_INVERSE = np.linalg.pinv(equilibrium_matrix())
_STATICS = SpringStatics(moment_arm_matrix(), stiffness_vector(), *joint_limits())


def cable_pulls_for(interior_deg: np.ndarray) -> np.ndarray:
    """Cable pulls (m, SERVO_NAMES order) that bring the hand closest to a 15-angle command, abduction neutral."""
    flexion = np.zeros(len(MODEL_JOINTS))
    flexion[: len(JOINT_NAMES)] = interior_deg_to_flexion_rad(interior_deg)
    return _INVERSE @ flexion


def reached_flexions(pulls_m: np.ndarray) -> np.ndarray:
    """Flexion (rad, MODEL_JOINTS order) the springs settle at for the given cable pulls.

    Equals ``P L`` while every cable is taut and every joint inside its range; beyond that, slack cables and joint
    stops are taken into account (:mod:`theta_sim.actuation.statics`).
    """
    return _STATICS.settle(pulls_m)


def reachable_deg(interior_deg: np.ndarray) -> np.ndarray:
    """The 15 interior angles (deg) the settled hand reaches for a command: each digit's PIP and DIP coupled."""
    return flexion_rad_to_interior_deg(reached_flexions(cable_pulls_for(interior_deg))[: len(JOINT_NAMES)])


def coupling_error_deg(interior_deg: np.ndarray) -> np.ndarray:
    """Per joint, how far the settled hand must stay from the command because of the PIP/DIP coupling (degrees)."""
    return np.abs(reachable_deg(interior_deg) - np.asarray(interior_deg, dtype=float))


def pull_to_horn_deg(pulls_m: np.ndarray) -> np.ndarray:
    """Cable metres -> degrees of horn rotation (arc length on the horn radius)."""
    return np.rad2deg(np.asarray(pulls_m, dtype=float) / SERVO_HORN_RADIUS)


def horn_deg_to_pull(pull_deg: np.ndarray) -> np.ndarray:
    return np.deg2rad(np.asarray(pull_deg, dtype=float)) * SERVO_HORN_RADIUS


class ServoMap:
    """A calibrated mapping between 15 interior joint angles and 15 servo horn angles (both in name order)."""

    def __init__(self, calibration: Calibration) -> None:
        self.calibration = calibration
        servos = calibration.ordered()
        # Held as arrays: the teleop loop maps every frame, so no per-servo Python loops here.
        self._offset = np.array([s.offset_deg for s in servos], dtype=float)
        self._direction = np.array([s.direction for s in servos])
        self._min = np.array([s.min_deg for s in servos], dtype=float)
        self._max = np.array([s.max_deg for s in servos], dtype=float)

    def unclamped_servo_angles(self, interior_deg: np.ndarray) -> np.ndarray:
        return self._offset + self._direction * pull_to_horn_deg(cable_pulls_for(interior_deg))

    def clamp(self, horn_deg: np.ndarray) -> np.ndarray:
        """Limit every horn angle to its calibrated [min_deg, max_deg]; the last guard before any backend."""
        return np.clip(np.asarray(horn_deg, dtype=float), self._min, self._max)

    def servo_angles(self, interior_deg: np.ndarray) -> np.ndarray:
        return self.clamp(self.unclamped_servo_angles(interior_deg))

    def cable_pulls(self, horn_deg: np.ndarray) -> np.ndarray:
        """Metres of cable each servo pulls at these horn angles; a horn past 'just taut' leaves the cable slack (0)."""
        pull_deg = self._direction * (np.asarray(horn_deg, dtype=float) - self._offset)
        return horn_deg_to_pull(np.maximum(pull_deg, 0.0))

    def joint_angles(self, horn_deg: np.ndarray) -> np.ndarray:
        """The 15 interior angles the hand settles at for these horn angles (spring equilibrium)."""
        flexion = reached_flexions(self.cable_pulls(horn_deg))[: len(JOINT_NAMES)]
        return flexion_rad_to_interior_deg(flexion)


def servo_index(name: str) -> int:
    try:
        return SERVO_NAMES.index(name)
    except ValueError:
        raise KeyError(f"unknown servo {name!r}; valid servos: {', '.join(SERVO_NAMES)}") from None
