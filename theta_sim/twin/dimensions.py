"""One table of every dimension and physical parameter of the DexHand twin.

``assets/dexhand/*.xml`` and the URDF export are *generated* from this table (``theta-sim build-model``), so a
change is made here once and regenerated, never edited by hand in the XML. Sources are given beside each number
(REFERENCE = ``shared/REFERENCE.md``; the numbered steps in ``assets/dexhand/README.md`` explain each choice).

Frames: the palm frame has x along the palm normal (towards the palm side, where fingers flex), y across the palm
(towards the thumb and index) and z towards the fingers (REFERENCE section 2).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from theta_sim.joints import FINGERS


# The DexHand URDF the fingers are measured from (CC BY-NC-SA, read, not shipped): its joint origins composed into
# the palm frame, which is exactly the frame of its link `index_bulk_1` (every rpy in the file is zero, so every
# link frame is parallel to the palm's), and the extents of its STL meshes (scale 0.001).
URDF_SOURCE = "iotdesignshop/dexhand_description urdf/dexhand-right.urdf and meshes/right/*.stl, commit 211b0ea"


@dataclass(frozen=True)
class FingerDims:
    """One finger's hinges (URDF joint origins and axes, palm frame, m) and its phalanges' sizes (mesh extents, m).

    The URDF's joint origins sit on one side face of the phalanges (each phalanx spans from 0 to -width along the
    flexion axis), so the finger's centre plane lies half a width inside; the hinge *lines* are what the twin
    shares with the URDF.
    """
    name: str
    abduction_pos: tuple[float, float, float]  # `{finger}_yaw` origin (the thumb's: `thumb_roll`)
    abduction_axis: tuple[float, float, float]  # `{finger}_yaw` axis negated, + tilts the tip towards the pinky
    # (the thumb's: the `thumb_roll` axis as the URDF has it)
    mcp_pos: tuple[float, float, float]  # `{finger}_pitch` origin
    pip_pos: tuple[float, float, float]  # `{finger}_knuckle` origin
    dip_pos: tuple[float, float, float]  # `{finger}_tip` origin
    flexion_axis: tuple[float, float, float]  # shared by pitch, knuckle and tip: + flexes towards the palm (+x)
    widths: tuple[float, float, float]  # proximal (plp), middle (mlp), distal (tip) mesh extents along the axis
    tip_length: float  # DIP origin -> the farthest point of the tip mesh, along the middle phalanx

    @property
    def body_origins(self) -> dict[str, tuple[float, float, float]]:
        """Palm-frame origin of each of the finger's bodies: the URDF joint its hinge is (in chain order)."""
        return {"knuckle": self.abduction_pos, "proximal": self.mcp_pos, "middle": self.pip_pos,
                "distal": self.dip_pos}

    @property
    def proximal(self) -> float:
        """MCP -> PIP hinge, m."""
        return math.dist(self.mcp_pos, self.pip_pos)

    @property
    def middle(self) -> float:
        """PIP -> DIP hinge, m."""
        return math.dist(self.pip_pos, self.dip_pos)


# Joint origins and axes: URDF_SOURCE, joints {finger}_yaw / _pitch / _knuckle / _tip (0.1 mm, 4 decimals).
# Widths and tip lengths: the meshes {finger}_plp_1, _mlp_1, _tip_1 (0.1 mm).
FINGER_DIMS: dict[str, FingerDims] = {
    "index": FingerDims("index", (-0.0039, 0.0098, 0.0849), (0.9961, -0.0870, 0.0174),
                        (0.0047, 0.0174, 0.0885), (0.0000, 0.0186, 0.1334), (-0.0013, 0.0209, 0.1633),
                        (0.0880, 0.9937, -0.0697), (0.0164, 0.0120, 0.0120), 0.0202),
    "middle": FingerDims("middle", (-0.0029, -0.0140, 0.0910), (1.0, 0.0, 0.0),
                         (0.0049, -0.0060, 0.0950), (0.0009, -0.0080, 0.1422), (0.0009, -0.0080, 0.1738),
                         (0.0, 1.0, 0.0), (0.0164, 0.0126, 0.0126), 0.0210),
    "ring": FingerDims("ring", (-0.0020, -0.0386, 0.0871), (0.9962, 0.0867, 0.0010),
                       (0.0051, -0.0305, 0.0920), (0.0017, -0.0383, 0.1364), (0.0020, -0.0418, 0.1662),
                       (-0.0862, 0.9895, 0.1160), (0.0164, 0.0120, 0.0120), 0.0200),
    "pinky": FingerDims("pinky", (-0.0014, -0.0593, 0.0788), (0.9807, 0.1949, 0.0168),
                        (0.0047, -0.0507, 0.0842), (0.0022, -0.0613, 0.1235), (0.0026, -0.0660, 0.1501),
                        (-0.1949, 0.9653, 0.1736), (0.0164, 0.0108, 0.0108), 0.0180),
}
assert tuple(FINGER_DIMS) == FINGERS


@dataclass(frozen=True)
class ThumbDims:
    """The thumb as the URDF builds it, at the URDF's zero pose (palm frame, m).

    First the basal rotation `thumb_yaw`, which swings the thumb out of the palm plane towards the fingers
    (opposition); THETA's 15 servos leave it out, and its servo holds it at ``THUMB_ROTATION_RAD``. After it the
    thumb is a chain like a finger's: `thumb_roll` (a turn about the thumb's own long axis) is its sideways hinge,
    moved differentially by the knuckle pair as a finger's abduction is, then `thumb_pitch` (MCP), `thumb_knuckle`
    (PIP) and `thumb_tip` (DIP) about one flexion axis.
    """
    rotation_pos: tuple[float, float, float]  # `thumb_yaw` origin
    rotation_axis: tuple[float, float, float]  # `thumb_yaw` axis: + swings the tip out of the palm plane
    rotation_range: tuple[float, float]  # `thumb_yaw` limits, rad
    roll_range: tuple[float, float]  # `thumb_roll` limits, rad
    chain: FingerDims  # abduction_pos/axis: `thumb_roll`; then `thumb_pitch`, `thumb_knuckle`, `thumb_tip`


# URDF_SOURCE, joints thumb_yaw, thumb_roll, thumb_pitch, thumb_knuckle, thumb_tip (0.1 mm, 4 decimals); widths from
# the meshes thumb_plp_1, thumb_mlp_1, thumb_tip_1 (each spans 0 to -width along the flexion axis, as a finger's);
# tip length: thumb_tip origin -> the farthest point of thumb_tip_1 along the middle phalanx.
THUMB_DIMS = ThumbDims(
    rotation_pos=(0.0269, -0.0015, 0.0127),
    rotation_axis=(0.3536, 0.6124, -0.7071),
    rotation_range=(0.0, 0.8727),
    roll_range=(0.0, 0.3491),
    chain=FingerDims("thumb", (0.0297, 0.0034, 0.0035), (-0.3561, -0.6109, -0.7071),
                     (0.0407, 0.0060, 0.0113), (0.0615, 0.0463, 0.0509), (0.0763, 0.0718, 0.0780),
                     (0.8650, -0.5018, -0.0021), (0.0164, 0.0120, 0.0120), 0.0301),
)

# The angle the rotation servo holds (`thumb_yaw`, rad): turned this far out of the palm plane, the thumb can meet
# the index and middle fingertips and the pair of them, more of the pinch gestures than at any other single angle
# (README step 6; scripts/fit_thumb_rotation.py measures it). On a hand, the firmware holds the servo at the
# calibration entry's thumb_rotation_hold_deg, which must be set to give this angle.
THUMB_ROTATION_RAD = math.radians(37.5)
# `thumb_roll` rests in the middle of the URDF's range, so the knuckle pair rolls the thumb either way from there,
# as a finger's pair abducts it either way from straight (the stock sketch's thumb yaw byte centres at 45 in 30-60).
THUMB_ROLL_CENTRE_RAD = sum(THUMB_DIMS.roll_range) / 2
THUMB_ROLL_RANGE = (-THUMB_ROLL_CENTRE_RAD, THUMB_ROLL_CENTRE_RAD)  # rad, about that rest


def _turned(point, on_line, axis, angle: float) -> tuple[float, float, float]:
    """``point`` turned by ``angle`` rad about the line through ``on_line`` along ``axis`` (Rodrigues)."""
    k = np.asarray(axis, dtype=float) / np.linalg.norm(axis)
    v = np.asarray(point, dtype=float) - np.asarray(on_line, dtype=float)
    turned = v * math.cos(angle) + np.cross(k, v) * math.sin(angle) + k * k.dot(v) * (1 - math.cos(angle))
    return tuple(float(x) for x in turned + np.asarray(on_line, dtype=float))


def _turned_axis(axis, about, angle: float) -> tuple[float, float, float]:
    return _turned(axis, (0.0, 0.0, 0.0), about, angle)


def thumb_chain_at_rest() -> FingerDims:
    """The thumb's chain (palm frame) with `thumb_yaw` at THUMB_ROTATION_RAD and `thumb_roll` at its centre: where
    the twin's thumb hinges sit with every joint at zero."""
    thumb, chain = THUMB_DIMS, THUMB_DIMS.chain

    def posed(point, with_roll=True):
        if with_roll:
            point = _turned(point, chain.abduction_pos, chain.abduction_axis, THUMB_ROLL_CENTRE_RAD)
        return _turned(point, thumb.rotation_pos, thumb.rotation_axis, THUMB_ROTATION_RAD)

    def posed_axis(axis, with_roll=True):
        if with_roll:
            axis = _turned_axis(axis, chain.abduction_axis, THUMB_ROLL_CENTRE_RAD)
        return _turned_axis(axis, thumb.rotation_axis, THUMB_ROTATION_RAD)

    return FingerDims(chain.name, posed(chain.abduction_pos, False), posed_axis(chain.abduction_axis, False),
                      posed(chain.mcp_pos), posed(chain.pip_pos), posed(chain.dip_pos), posed_axis(chain.flexion_axis),
                      chain.widths, chain.tip_length)


# Palm: a box over the four bulk meshes' extents (URDF_SOURCE: x -15.0..20.5 mm, the middle bulk's thumb mount
# left out; y -69.9..20.8 mm), from the wrist up to 73 mm, clear of the proximal phalanges (the pinky's, lowest,
# reaches down to 75.6 mm): 35.5 mm thick, 90.7 mm wide. The hand cover's thin shell adds up to 4.6 mm around it.
PALM_HALF_SIZE = (0.01775, 0.04535, 0.0365)  # m, half extents along x, y, z
PALM_CENTRE = (0.00275, -0.02455, 0.0365)  # m, palm frame
WRIST_HEIGHT = 0.05  # m: the palm frame origin (upper wrist) above the floor in scene.xml; a forearm stub fills it

# 3D-printed PLA: 1.24 g/cm^3 solid (PLA datasheets); printed parts at ~20-30 % infill plus walls weigh about half of
# solid, so 600 kg/m^3 effective. Gives ~80 g palm and ~15 g per finger (the URDF's 4.4 kg are placeholders).
PRINTED_DENSITY = 600.0  # kg/m^3

# ---- Joints: springs, damping, limits ---------------------------------------------------------------------------
# The URDF allows less flexion (0.785 rad at every finger joint and the thumb's outer two, 1.047 at `thumb_pitch`);
# the twin keeps the paper's full right angle so a fist (90 deg interior) is reachable (README step 7).
FLEXION_RANGE = (0.0, math.pi / 2)  # rad: straight to a right angle, the span of the paper's gestures (90..180 deg)
ABDUCTION_RANGE = (-0.349, 0.349)  # rad: the URDF's {finger}_yaw limits (REFERENCE section 2)


# The twin's limits (rad) of each class of hinge: flexion, finger abduction, the thumb's roll.
JOINT_RANGES: dict[str, tuple[float, float]] = {"mcp": FLEXION_RANGE, "pip": FLEXION_RANGE, "dip": FLEXION_RANGE,
                                                "abduction": ABDUCTION_RANGE, "roll": THUMB_ROLL_RANGE}


def joint_range(joint_name: str) -> tuple[float, float]:
    """'index_abduction' -> ABDUCTION_RANGE: the limits (rad) of any hinge the cables act on."""
    return JOINT_RANGES[joint_class(joint_name)]


# Joint limits and contacts between the hand's own parts as stiff as a 2 ms step allows: a constraint time constant
# of 2 steps (MuJoCo's minimum) and an impedance near 1 from 0.5 mm in. Two knuckle cables at the 25 N force limit
# press an MCP into its stop with 0.4 N m; measured over 200 random servo commands inside the calibration, 0.4 s
# each: 0.12 deg past a joint limit (1.9 deg with MuJoCo's default 0.02 s) and 0.11 mm of one part sunk into
# another (1.5 mm with the default).
HARD_SOLREF = (0.004, 1.0)  # s, damping ratio
HARD_SOLIMP = (0.95, 0.99, 0.0005)  # impedance at zero and full width, width in m


@dataclass(frozen=True)
class JointPhysics:
    stiffness: float  # N m / rad, return spring towards straight (springref 0)
    damping: float  # N m s / rad
    armature: float  # kg m^2


# Springs: strong enough that gravity on the distal segments (~7 g at ~20 mm, 1.4e-3 N m) moves a joint ~1-2 deg,
# weak enough that the tendon force for a full fist stays under the servo limit below (see SERVO_FORCE_LIMIT).
# Damping: near critical for the spring and the armature below (which outweighs the ~2e-5 kg m^2 finger), so slack
# fingers return in well under 1 s.
# Armature: stands in for the cable and horn inertia felt through the tendon; it keeps the stiff servo loop stable
# at a 2 ms step (MuJoCo Menagerie uses armature the same way).
JOINT_PHYSICS: dict[str, JointPhysics] = {
    "mcp": JointPhysics(stiffness=0.10, damping=0.010, armature=2e-4),
    "pip": JointPhysics(stiffness=0.06, damping=0.006, armature=1e-4),
    "dip": JointPhysics(stiffness=0.06, damping=0.006, armature=1e-4),
    "abduction": JointPhysics(stiffness=0.10, damping=0.010, armature=2e-4),
    "roll": JointPhysics(stiffness=0.10, damping=0.010, armature=2e-4),  # the thumb's sideways hinge, as abduction
}

# ---- Tendons and servos -----------------------------------------------------------------------------------------
# Moment arms: tendon length change per radian of joint flexion = the distance of the cable from the hinge axis.
# 8 mm at the MCP and 6 mm at PIP/DIP fit inside 16 mm wide printed phalanges; 6 mm sideways for abduction.
MCP_MOMENT_ARM = 0.008  # m
PIP_MOMENT_ARM = 0.006  # m
DIP_MOMENT_ARM = 0.006  # m (equal to PIP with equal springs: one pull bends PIP and DIP equally)
ABDUCTION_MOMENT_ARM = 0.006  # m

SERVO_HORN_RADIUS = 0.010  # m: cable anchor on a micro-servo horn; 1 deg of horn = 0.175 mm of cable
# Micro servos of the ES3352 class (REFERENCE section 2) stall near 2.5 kg cm (assumed; no datasheet in the
# reference): 0.245 N m over the 10 mm horn is ~25 N of cable tension, and a cable can only pull.
SERVO_FORCE_LIMIT = 25.0  # N
# Servo loop: a position servo holding a near-inextensible braid (80 lb, REFERENCE) acts as a stiff cable spring.
# 150 kN/m puts the MCP loop at 2 x 150e3 x 0.008^2 = 19 N m/rad and a PIP at 150e3 x 0.006^2 = 5.4 N m/rad,
# against 0.1 and 0.06 N m/rad springs: about 1 % static error (under 1 deg at a right angle).
SERVO_KP = 150000.0  # N/m
SERVO_KV = 100.0  # N s/m: damps the loop to settle in ~0.1 s without overshoot
SERVO_TIME_CONSTANT = 0.05  # s: first-order lag of the servo's own position loop (micro servo, ~0.1 s / 60 deg)


@dataclass(frozen=True)
class ServoSpec:
    """One servo and the tendon it pulls: ``pulls`` maps joint name -> moment arm (m per rad of flexion)."""

    name: str
    digit: str
    pulls: tuple[tuple[str, float], ...]

    @property
    def joints(self) -> tuple[str, ...]:
        return tuple(joint for joint, _ in self.pulls)


def _finger_servos(finger: str) -> tuple[ServoSpec, ...]:
    # Two knuckle cables run either side of the finger: together they flex the MCP, differentially they abduct it.
    # Positive abduction tilts the tip towards the pinky (ulnar), so the ulnar cable pulls it positive.
    mcp, abd = f"{finger}_mcp", f"{finger}_abduction"
    return (
        ServoSpec(f"{finger}_knuckle_radial", finger, ((mcp, MCP_MOMENT_ARM), (abd, -ABDUCTION_MOMENT_ARM))),
        ServoSpec(f"{finger}_knuckle_ulnar", finger, ((mcp, MCP_MOMENT_ARM), (abd, ABDUCTION_MOMENT_ARM))),
        # One long cable over PIP and DIP: the paper's modified DexHand bends them together with one servo.
        ServoSpec(f"{finger}_tendon", finger, ((f"{finger}_pip", PIP_MOMENT_ARM), (f"{finger}_dip", DIP_MOMENT_ARM))),
    )


# The thumb is built like a finger (README step 6): a knuckle pair flexes its MCP (`thumb_pitch`) together and rolls
# it (`thumb_roll`) differentially, and one tendon bends PIP and DIP together. The pair takes the stock sketch's
# names, TO and TI ("thumb outward / inward"); which way each rolls the thumb is a choice, as for the fingers'.
THUMB_SERVOS: tuple[ServoSpec, ...] = (
    ServoSpec("thumb_knuckle_outward", "thumb", (("thumb_mcp", MCP_MOMENT_ARM), ("thumb_roll", ABDUCTION_MOMENT_ARM))),
    ServoSpec("thumb_knuckle_inward", "thumb", (("thumb_mcp", MCP_MOMENT_ARM), ("thumb_roll", -ABDUCTION_MOMENT_ARM))),
    ServoSpec("thumb_tendon", "thumb", (("thumb_pip", PIP_MOMENT_ARM), ("thumb_dip", DIP_MOMENT_ARM))),
)

SERVOS: tuple[ServoSpec, ...] = THUMB_SERVOS + tuple(s for finger in FINGERS for s in _finger_servos(finger))
SERVO_NAMES: tuple[str, ...] = tuple(s.name for s in SERVOS)
NUM_SERVOS = len(SERVOS)  # 15
assert NUM_SERVOS == 15


def joint_class(joint_name: str) -> str:
    """'index_pip' -> 'pip'; the key into JOINT_PHYSICS."""
    return joint_name.rsplit("_", 1)[1]
