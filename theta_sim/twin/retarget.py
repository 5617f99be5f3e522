"""Pinch retargeting: the operator's 15 angles made into the DexHand's, so that a pinch the operator makes closes.

Why: the gesture table's angles, and the angles perception estimates, are a human hand's. The DexHand's thumb is
longer and hinged elsewhere (its basal rotation held at ``dimensions.THUMB_ROTATION_RAD``), so the same angles
leave its thumb tip 25-56 mm from the fingertip it should meet (assets/dexhand/README.md, step 6).

How: THETA's 15 angles cannot tell whether a human thumb touches a finger (the thumb's basal rotation is not among
them), so the touching gestures of the gesture table (``operator.contacts.PINCH_CONTACTS``) are the examples.

- **Near an example**, the thumb's and the touched fingers' angles are moved to where the twin's thumb tip meets
  the fingertip, and no further than that needs. The move is a damped least-squares fit over the twin's
  kinematics, in which 1 mm of gap weighs as much as ``DEGREES_PER_MM`` degrees of change.
  - "Near" is the RMS difference over all 15 angles (over the moved digits alone, gestures that do not touch
    come within 5 deg of one): the whole move up to ``FULL_WEIGHT_DEG``, which covers the +-5 deg jitter of the
    gesture datasets; fading out (smoothstep) to nothing at ``NO_WEIGHT_DEG``.
  - Away from every example the command passes unchanged.
  - Where two examples overlap their moves are blended, so the output never jumps.
- **Deterministic**: every fit starts from the example's own solution shifted by the command's offset from the
  example, so the same command always gives the same angles (no state between calls).
- **Touching gestures the twin cannot close are left as commanded**, not contorted to come a little closer
  (``unreachable`` lists them). With the rotation held at 37.5 deg that is the little finger: its tip needs more
  than the 50 deg of rotation the DexHand's ``thumb_yaw`` allows (model README step 6).

Kinematics only, no contacts: the fit poses the twin with the cables' PIP/DIP coupling in its taut, linear regime
(the affine map from command to flexions that ``servo_map.reached_flexions`` follows while every cable pulls),
clipped to the joint ranges; about 5 us a pose where the full statics take 30-80 us. In the simulated hand the
contacts then stop the tips where they touch.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from theta_sim.actuation.servo_map import MODEL_JOINTS, cable_pulls_for, joint_limits, reached_flexions
from theta_sim.joints import FINGERS, JOINT_NAMES, LEVELS, MAX_INTERIOR_DEG, MIN_INTERIOR_DEG

FULL_WEIGHT_DEG = 6.0  # RMS distance (all 15 angles) from an example within which its whole move applies
NO_WEIGHT_DEG = 10.0  # ... and beyond which none: the table's gestures that do not touch are 20 deg or more away
DEGREES_PER_MM = 20.0  # the fit's exchange rate: 1 mm of tip gap costs as much as 20 deg of change
REACHABLE_GAP_M = 0.008  # an example whose fit leaves more than this is not retargeted (10 mm "meets", 2 mm margin)
_STEP_DEG = 0.5  # finite-difference step of the fit's Jacobian
_MAX_ITERATIONS = 40
_CONVERGED_DEG = 0.1  # a step smaller than this ends the fit


@dataclass(frozen=True)
class PinchExample:
    """One touching gesture: its operator angles, the digits it moves and the twin angles that close it."""

    name: str
    fingers: tuple[str, ...]  # the fingertip(s) the thumb meets
    operator_deg: np.ndarray  # the gesture table's 15 interior angles
    digit_joints: np.ndarray  # indices into JOINT_NAMES: the thumb's and the touched fingers' MCP, PIP, DIP
    dexhand_deg: np.ndarray  # 15 interior angles at which the twin's tips meet
    gap_m: float  # thumb tip to fingertip at dexhand_deg (kinematics)


def _digit_joints(fingers: tuple[str, ...]) -> np.ndarray:
    return np.array([JOINT_NAMES.index(f"{digit}_{level}") for digit in ("thumb", *fingers) for level in LEVELS])


def _smoothstep(distance_deg: np.ndarray) -> np.ndarray:
    t = np.clip((NO_WEIGHT_DEG - distance_deg) / (NO_WEIGHT_DEG - FULL_WEIGHT_DEG), 0.0, 1.0)
    return t * t * (3.0 - 2.0 * t)


class PinchRetarget:
    """Callable: 15 operator interior angles (deg, JOINT_NAMES order) -> 15 DexHand interior angles.

    Builds its own kinematic copy of the twin (right hand; the left is its mirror, with the same gaps) and fits the
    examples once, in about half a second.
    """

    def __init__(self, gestures=None) -> None:
        from theta_sim.gestures import load_gestures
        from theta_sim.operator.contacts import PINCH_CONTACTS
        from theta_sim.twin import mjcf
        from theta_sim.twin.model import import_mujoco

        mujoco = import_mujoco()
        self._kinematics = mujoco.mj_kinematics

        self._model = mujoco.MjModel.from_xml_string(mjcf.build_hand_xml("right"))
        self._data = mujoco.MjData(self._model)
        self._tip_site = {name: self._model.site(f"{name}_tip").id for name in ("thumb", *FINGERS)}
        self._qpos = np.array([self._model.jnt_qposadr[self._model.joint(name).id] for name in MODEL_JOINTS])
        self._lower, self._upper = joint_limits()
        self._flexion_per_deg, self._flexion_at_zero = _taut_flexion_map()
        examples = []
        for gesture in load_gestures() if gestures is None else gestures:
            fingers = PINCH_CONTACTS.get(gesture.name)
            if fingers is None:
                continue
            operator = np.array(gesture.angles, dtype=float)
            joints = _digit_joints(fingers)
            dexhand, gap = self._fit(operator, joints, fingers, _cold_starts(operator[joints]))
            examples.append(PinchExample(gesture.name, fingers, operator, joints, dexhand, gap))
        self.examples = tuple(e for e in examples if e.gap_m <= REACHABLE_GAP_M)
        self.unreachable = tuple(e for e in examples if e.gap_m > REACHABLE_GAP_M)

    def weights(self, angles) -> np.ndarray:
        """How much of each example's move applies to ``angles`` (0-1, ``examples`` order)."""
        angles = np.asarray(angles, dtype=float)
        distances = np.array([np.sqrt(np.mean((angles - e.operator_deg) ** 2)) for e in self.examples])
        return _smoothstep(distances)

    def __call__(self, angles) -> np.ndarray:
        angles = np.clip(np.asarray(angles, dtype=float), MIN_INTERIOR_DEG, MAX_INTERIOR_DEG)
        weights = self.weights(angles)
        if not weights.any():
            return angles
        move = np.zeros_like(angles)
        for example, weight in zip(self.examples, weights):
            if weight > 0.0:
                joints = example.digit_joints
                start = example.dexhand_deg[joints] + (angles - example.operator_deg)[joints]
                fitted, _ = self._fit(angles, joints, example.fingers, [start])
                move += weight * (fitted - angles)
        return np.clip(angles + move / max(1.0, float(weights.sum())), MIN_INTERIOR_DEG, MAX_INTERIOR_DEG)

    # -- the fit ------------------------------------------------------------------------------------------------
    def _residual(self, command: np.ndarray, joints: np.ndarray, fingers, x: np.ndarray) -> np.ndarray:
        """Tip gap (in mm, 3 components) and the change (in units of DEGREES_PER_MM) as one least-squares vector."""
        posed = command.copy()
        posed[joints] = x
        flexion = self._flexion_per_deg @ posed + self._flexion_at_zero
        self._data.qpos[self._qpos] = np.clip(flexion, self._lower, self._upper)
        self._kinematics(self._model, self._data)
        tips = self._data.site_xpos
        target = tips[self._tip_site[fingers[0]]] if len(fingers) == 1 else \
            np.mean([tips[self._tip_site[finger]] for finger in fingers], axis=0)
        gap_mm = (tips[self._tip_site["thumb"]] - target) * 1000.0
        return np.concatenate([gap_mm, (x - command[joints]) / DEGREES_PER_MM])

    def _fit(self, command, joints, fingers, starts) -> tuple[np.ndarray, float]:
        """Levenberg-Marquardt from each start, within [90, 180]; the best as 15 angles, and its gap (m)."""
        best = None
        for start in starts:
            x = np.clip(np.asarray(start, dtype=float), MIN_INTERIOR_DEG, MAX_INTERIOR_DEG)
            r = self._residual(command, joints, fingers, x)
            damping = 1e-2
            for _ in range(_MAX_ITERATIONS):
                jacobian = np.empty((r.size, x.size))
                for j in range(x.size):  # one-sided steps that stay inside the range
                    h = _STEP_DEG if x[j] + _STEP_DEG <= MAX_INTERIOR_DEG else -_STEP_DEG
                    probe = x.copy()
                    probe[j] += h
                    jacobian[:, j] = (self._residual(command, joints, fingers, probe) - r) / h
                normal, gradient = jacobian.T @ jacobian, jacobian.T @ r
                while damping < 1e6:
                    step = np.linalg.solve(normal + damping * (np.diag(np.diag(normal)) + 1e-9 * np.eye(x.size)),
                                           -gradient)
                    trial = np.clip(x + step, MIN_INTERIOR_DEG, MAX_INTERIOR_DEG)
                    r_trial = self._residual(command, joints, fingers, trial)
                    if r_trial @ r_trial < r @ r:
                        moved = np.abs(trial - x).max()
                        x, r, damping = trial, r_trial, max(damping / 3.0, 1e-6)
                        break
                    damping *= 4.0
                else:
                    break  # no step lowers the cost: a minimum
                if moved < _CONVERGED_DEG:
                    break
            if best is None or r @ r < best[1] @ best[1]:
                best = (x, r)
        out = np.asarray(command, dtype=float).copy()
        out[joints] = best[0]
        return out, float(np.linalg.norm(best[1][:3])) / 1000.0


def _taut_flexion_map() -> tuple[np.ndarray, np.ndarray]:
    """(A, b) with flexion (rad, MODEL_JOINTS order) = A @ command (interior deg) + b while every cable is taut:
    measured on the statics themselves, about a mid-range pose where they are."""
    middle = np.full(len(JOINT_NAMES), 140.0)
    at_middle = reached_flexions(cable_pulls_for(middle))
    per_deg = np.empty((len(MODEL_JOINTS), len(JOINT_NAMES)))
    for j in range(len(JOINT_NAMES)):
        probe = middle.copy()
        probe[j] += 1.0
        per_deg[:, j] = reached_flexions(cable_pulls_for(probe)) - at_middle
    return per_deg, at_middle - per_deg @ middle


def _cold_starts(digits_deg: np.ndarray) -> list[np.ndarray]:
    """The example's own angles, and every digit's angles straightened or bent halfway: the gap has local minima
    (the thumb can pass either side of a fingertip)."""
    return [digits_deg, *(np.full_like(digits_deg, level) for level in (120.0, 150.0, 175.0))]
