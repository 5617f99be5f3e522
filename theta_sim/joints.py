"""The 15 commanded joints, their order, and the paper's angle convention.

THETA labels every joint with its *interior* angle in degrees: 180 = straight, 90 = bent at a right angle
(paper, Table I). MuJoCo and URDF use *flexion* in radians: 0 = straight, positive = bent towards the palm.
Every array of 15 angles in theta-sim is in the order of ``JOINT_NAMES``; convert by name at boundaries.
"""

from __future__ import annotations

import numpy as np

DIGITS: tuple[str, ...] = ("thumb", "index", "middle", "ring", "pinky")
FINGERS: tuple[str, ...] = DIGITS[1:]  # the four digits with an abduction hinge and a coupled PIP/DIP tendon
LEVELS: tuple[str, ...] = ("mcp", "pip", "dip")

JOINT_NAMES: tuple[str, ...] = tuple(f"{digit}_{level}" for digit in DIGITS for level in LEVELS)
NUM_JOINTS = len(JOINT_NAMES)  # 15

# Abduction (sideways) hinges of the four fingers: moved by the two knuckle servos differentially,
# not part of THETA's 15-angle label, held at neutral by a 15-angle command.
ABDUCTION_JOINT_NAMES: tuple[str, ...] = tuple(f"{finger}_abduction" for finger in FINGERS)
# The thumb's knuckle pair moves its roll about its own long axis the same way (the DexHand URDF's `thumb_roll`).
THUMB_ROLL_JOINT = "thumb_roll"
# Every hinge a knuckle pair moves differentially, digit order: the thumb's roll, then the fingers' abduction.
SIDEWAYS_JOINT_NAMES: tuple[str, ...] = (THUMB_ROLL_JOINT,) + ABDUCTION_JOINT_NAMES

STRAIGHT_DEG = 180.0
# The paper's gestures span a fist (90 deg interior) to an open palm (180 deg); the twin's hinges cover the same.
MIN_INTERIOR_DEG = 90.0
MAX_INTERIOR_DEG = 180.0

# THETA's classifier splits every joint's range into 10 bins (paper, Sec. III-C).
NUM_BINS = 10


def joint_index(name: str) -> int:
    """Position of a joint in every 15-angle array; the error lists the valid names."""
    try:
        return JOINT_NAMES.index(name)
    except ValueError:
        raise KeyError(f"unknown joint {name!r}; valid joints: {', '.join(JOINT_NAMES)}") from None


def interior_deg_to_flexion_rad(interior_deg):
    """180 deg interior (straight) -> 0 rad flexion; 90 deg -> pi/2."""
    return np.deg2rad(STRAIGHT_DEG - np.asarray(interior_deg, dtype=float))


def flexion_rad_to_interior_deg(flexion_rad):
    """Inverse of :func:`interior_deg_to_flexion_rad`."""
    return STRAIGHT_DEG - np.rad2deg(np.asarray(flexion_rad, dtype=float))


def bin_edges_deg() -> np.ndarray:
    """The 11 edges of the 10 equal angle bins over [90, 180] interior degrees."""
    return np.linspace(MIN_INTERIOR_DEG, MAX_INTERIOR_DEG, NUM_BINS + 1)


def bin_centres_deg() -> np.ndarray:
    """The 10 bin centres, 94.5 to 175.5 deg: midpoints of bin_edges_deg()."""
    edges = bin_edges_deg()
    return (edges[:-1] + edges[1:]) / 2


def angle_to_bin(angles) -> np.ndarray:
    """The bin (0..9) of each interior angle, any array shape.

    A value on an inner edge goes to the upper bin and 180 to the last. Labels may pass [90, 180] by the small margin
    the labels reader allows (theta_sim.dataset.labels.LABEL_RANGE_DEG); those go to the end bins. NaN has no bin
    and raises ValueError.
    """
    values = np.asarray(angles, dtype=float)
    if np.isnan(values).any():
        raise ValueError("angle_to_bin: NaN angles have no bin")
    return np.searchsorted(bin_edges_deg()[1:-1], values, side="right")
