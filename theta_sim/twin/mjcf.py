"""Generate ``dexhand_right.xml`` and ``scene.xml`` from the dimension table.

The XML is written with comments carrying each number's reason, so the generated files read like a hand-written
Menagerie model. Run ``theta-sim build-model`` after editing :mod:`theta_sim.twin.dimensions`.
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np

from theta_sim.files import write_atomic
from theta_sim.joints import DIGITS, FINGERS, LEVELS
from theta_sim.twin import dimensions as dims
from theta_sim.twin.cameras import CAMERAS, HEADLIGHT_AMBIENT, HEADLIGHT_DIFFUSE, SCENE_LIGHTS, camera_pose

SIDES = ("right", "left")
FOREARM_GEOM = "forearm"  # the mount under the palm: drawn, but not part of the hand's mask
HAND_FILES = {"right": "dexhand_right.xml", "left": "dexhand_left.xml"}
SCENE_FILES = {"right": "scene.xml", "left": "scene_left.xml"}


def _fmt(values) -> str:
    return " ".join(f"{v:.9g}" for v in np.atleast_1d(values))


def _sub(parent: ET.Element, tag: str, **attrs) -> ET.Element:
    return ET.SubElement(parent, tag, {k.rstrip("_"): (v if isinstance(v, str) else _fmt(v)) for k, v in attrs.items()})


def _comment(parent: ET.Element, text: str) -> None:
    parent.append(ET.Comment(f" {text} "))


def mat_to_quat(mat: np.ndarray) -> np.ndarray:
    import mujoco

    quat = np.zeros(4)
    mujoco.mju_mat2Quat(quat, np.ascontiguousarray(mat, dtype=float).ravel())
    return quat


def _finger(palm: ET.Element, finger: dims.FingerDims, sideways: str = "abduction") -> None:
    """The sideways (abduction, or the thumb's roll), MCP, PIP and DIP hinges on the URDF's joint origins and axes
    (every frame parallel to the palm's, as in the URDF), each phalanx a capsule on the digit's centre plane, half
    its width from the face the joint origins lie on."""
    axis = np.asarray(finger.flexion_axis) / np.linalg.norm(finger.flexion_axis)
    hinges = [np.asarray(pos) for pos in finger.body_origins.values()]  # sideways, MCP, PIP, DIP
    knuckle = _sub(palm, "body", name=f"{finger.name}_knuckle", pos=hinges[0])
    _sub(knuckle, "joint", name=f"{finger.name}_{sideways}", class_=sideways, axis=finger.abduction_axis)
    proximal_width = finger.widths[0]
    _sub(knuckle, "geom", class_="visual", type="sphere", size=proximal_width / 2)
    _sub(knuckle, "geom", class_="collision", size=proximal_width / 2,
         fromto=(0, 0, 0, *(hinges[1] - hinges[0] - axis * proximal_width / 2)))
    parent, parent_pos = knuckle, hinges[0]
    along = hinges[3] - hinges[2]
    along /= np.linalg.norm(along)  # the distal phalanx continues the middle one
    ends = [hinges[2], hinges[3], hinges[3] + along * finger.tip_length]
    for level, start, end, width in zip(LEVELS, hinges[1:], ends, finger.widths):
        segment = {"mcp": "proximal", "pip": "middle", "dip": "distal"}[level]
        body = _sub(parent, "body", name=f"{finger.name}_{segment}", pos=start - parent_pos)
        _sub(body, "joint", name=f"{finger.name}_{level}", class_=level, axis=axis)
        radius = width / 2
        centre = -axis * radius  # on the finger's centre plane
        tip = end - start + centre - (along * radius if level == "dip" else 0.0)  # the cap ends where the mesh does
        for cls in ("visual", "collision"):
            _sub(body, "geom", class_=cls, fromto=(*centre, *tip), size=radius)
        if level == "dip":
            _sub(body, "site", name=f"{finger.name}_tip", pos=end - start + centre, class_="fingertip")
        parent, parent_pos = body, start


def _thumb(palm: ET.Element) -> None:
    thumb, chain = dims.THUMB_DIMS, dims.thumb_chain_at_rest()
    _comment(palm, f"thumb: the URDF's chain with its basal rotation thumb_yaw held at "
             f"{np.degrees(dims.THUMB_ROTATION_RAD):g} deg by the rotation servo (a fixed frame here) and thumb_roll "
             "resting mid-range; README step 6")
    # The rotation joint's base parts (thumb_cmc_a/b) as one drawn capsule from the rotation axis to the roll hinge.
    _sub(palm, "geom", class_="visual", fromto=(*thumb.rotation_pos, *chain.abduction_pos), size=chain.widths[0] / 2)
    _finger(palm, chain, sideways="roll")


def _defaults(root: ET.Element) -> None:
    default = _sub(root, "default")
    hand = _sub(default, "default", class_="dexhand")
    _comment(hand, f"printed PLA at {dims.PRINTED_DENSITY:g} kg/m^3 effective (1.24 g/cm^3 solid, ~50 % fill)")
    _sub(hand, "geom", density=dims.PRINTED_DENSITY)
    for cls, physics in dims.JOINT_PHYSICS.items():
        joint_default = _sub(hand, "default", class_=cls)
        limits = dims.JOINT_RANGES[cls]
        axis = (0, 1, 0) if cls in LEVELS else (1, 0, 0)  # every hinge is given its own axis; this is a default
        _comment(joint_default, f"{cls}: spring to straight, stiffness/damping/armature reasons in twin/dimensions.py")
        _sub(joint_default, "joint", type="hinge", axis=axis, range=limits, springref="0",
             stiffness=physics.stiffness, damping=physics.damping, armature=physics.armature,
             solreflimit=dims.HARD_SOLREF)
    visual = _sub(hand, "default", class_="visual")
    _comment(visual, "visual geoms: drawn (group 2), massless, never collide")
    _sub(visual, "geom", type="capsule", group="2", contype="0", conaffinity="0", density="0", material="printed_pla")
    collision = _sub(hand, "default", class_="collision")
    _comment(collision, "collision geoms: hidden (group 3), carry the mass, collide with the world and with each "
             "other, stiffly enough that fingers never sink more than 1 mm into each other (step 8 of the README)")
    _sub(collision, "geom", type="capsule", group="3", contype="1", conaffinity="1", condim="3",
         friction="0.8 0.01 0.001", solref=dims.HARD_SOLREF, solimp=dims.HARD_SOLIMP)
    site = _sub(hand, "default", class_="fingertip")
    _sub(site, "site", size="0.003", group="4", rgba="0 0.6 1 1")
    servo = _sub(hand, "default", class_="servo")
    _comment(servo, f"cable servo: kp {dims.SERVO_KP:g} N/m, kv {dims.SERVO_KV:g} N s/m, pull-only up to "
             f"{dims.SERVO_FORCE_LIMIT:g} N, lag {dims.SERVO_TIME_CONSTANT:g} s (reasons in twin/dimensions.py)")
    _sub(servo, "position", kp=dims.SERVO_KP, kv=dims.SERVO_KV, timeconst=dims.SERVO_TIME_CONSTANT,
         forcerange=(0, dims.SERVO_FORCE_LIMIT), ctrlrange=(0, max_cable_pull()))


def max_cable_pull() -> float:
    """Longest cable pull any servo needs (m): every joint it crosses at its flexion limit (a sideways hinge,
    abduction or the thumb's roll, at its extreme)."""
    def pull(servo: dims.ServoSpec) -> float:
        return sum(abs(arm) * max(map(abs, dims.joint_range(joint))) for joint, arm in servo.pulls)
    return max(pull(servo) for servo in dims.SERVOS)


def _contact_excludes(root: ET.Element) -> None:
    contact = _sub(root, "contact")
    _comment(contact, "a knuckle's capsule sits in the palm, and a knuckle meets its proximal phalanx at the MCP "
             "hinge: those pairs touch by construction (MuJoCo filters only parent-child pairs, and the palm is "
             "welded to the world)")
    for digit in DIGITS:
        _sub(contact, "exclude", body1="palm", body2=f"{digit}_knuckle")
        _sub(contact, "exclude", body1=f"{digit}_knuckle", body2=f"{digit}_proximal")


def _tendons_and_actuators(root: ET.Element) -> None:
    tendon = _sub(root, "tendon")
    _comment(tendon, "one fixed tendon per servo: length = sum(moment arm x joint flexion), metres of cable pulled")
    for servo in dims.SERVOS:
        fixed = _sub(tendon, "fixed", name=servo.name)
        for joint, arm in servo.pulls:
            _sub(fixed, "joint", joint=joint, coef=arm)
    actuator = _sub(root, "actuator")
    _comment(actuator, "15 servos, each named after the servo and pulling its own tendon; ctrl = cable pull in m")
    for servo in dims.SERVOS:
        _sub(actuator, "position", name=servo.name, tendon=servo.name, class_="servo")


def _check_side(side: str) -> None:
    if side not in SIDES:
        raise ValueError(f"side must be one of {SIDES}, got {side!r}")


def _mirror_to_left(root: ET.Element) -> None:
    """Reflect a right hand through its palm's x-z plane (y -> -y) in place, keeping every frame right-handed.

    Points flip y. A rotation R becomes M R M (M = diag(1, -1, 1)): quaternion (w, x, y, z) -> (w, -x, y, -z), and a
    hinge axis a -> -M a, so flexion still bends towards +x and positive abduction still tilts towards the pinky.
    Tendon coefficients and joint ranges stay as they are.
    """
    for element in root.iter():
        for key, flip in (("pos", (1, -1, 1)), ("fromto", (1, -1, 1, 1, -1, 1)), ("quat", (1, -1, 1, -1)),
                          ("axis", (-1, 1, -1))):
            if key in element.attrib:
                values = np.array(element.attrib[key].split(), dtype=float) * np.array(flip)
                element.set(key, _fmt(values + 0.0))  # + 0.0 turns -0 into 0


def build_hand_xml(side: str = "right") -> str:
    """MJCF of one DexHand alone (no floor, lights or cameras); the left hand is the mirrored right."""
    _check_side(side)
    root = ET.Element("mujoco", model=f"dexhand_{side}")
    _comment(root, "GENERATED by `theta-sim build-model` from theta_sim/twin/dimensions.py - edit that, not this")
    _sub(root, "compiler", angle="radian", autolimits="true")
    _comment(root, "2 ms step with implicitfast: the servo loops' damping is integrated implicitly (stable, fast)")
    _sub(root, "option", timestep="0.002", integrator="implicitfast")
    asset = _sub(root, "asset")
    _sub(asset, "material", name="printed_pla", rgba="0.93 0.93 0.9 1", specular="0.15", shininess="0.4")
    _sub(asset, "material", name="printed_pla_dark", rgba="0.25 0.25 0.28 1", specular="0.2")
    _defaults(root)
    world = _sub(root, "worldbody")
    palm = _sub(world, "body", name="palm", childclass="dexhand", pos=(0, 0, dims.WRIST_HEIGHT))
    _comment(palm, "palm frame: x palm normal (fingers flex towards +x), y towards the thumb, z towards the fingers")
    _sub(palm, "geom", name="palm", class_="visual", type="box", size=dims.PALM_HALF_SIZE, pos=dims.PALM_CENTRE)
    _sub(palm, "geom", name="palm_collision", class_="collision", type="box", size=dims.PALM_HALF_SIZE,
         pos=dims.PALM_CENTRE)
    _sub(palm, "geom", name=FOREARM_GEOM, class_="visual", type="cylinder", material="printed_pla_dark",
         fromto=(0, dims.PALM_CENTRE[1], 0, 0, dims.PALM_CENTRE[1], -dims.WRIST_HEIGHT), size=0.025)
    _thumb(palm)
    for finger in FINGERS:
        _finger(palm, dims.FINGER_DIMS[finger])
    _contact_excludes(root)
    _tendons_and_actuators(root)
    if side == "left":
        _mirror_to_left(root)
    return _to_string(root)


def build_scene_xml(side: str = "right") -> str:
    """The scene: includes one hand, adds a floor, lights and the three THETA cameras."""
    _check_side(side)
    root = ET.Element("mujoco", model=f"dexhand_{side} scene")
    _comment(root, "GENERATED by `theta-sim build-model`; the cameras follow the paper's rig (README step 14)")
    _sub(root, "include", file=HAND_FILES[side])
    _sub(root, "statistic", center=(0, 0, hand_centre_height()), extent="0.25")
    visual = _sub(root, "visual")
    _comment(visual, "software GL (llvmpipe) friendly: 4x multisampling, no shadows (REFERENCE section 5, cameras.py)")
    _sub(visual, "quality", shadowsize="1024", offsamples="4")
    _sub(visual, "global", offwidth="1920", offheight="1080")  # room for three 640x480 views side by side, or 1080p
    _sub(visual, "headlight", ambient=[HEADLIGHT_AMBIENT] * 3, diffuse=[HEADLIGHT_DIFFUSE] * 3, specular="0 0 0")
    asset = _sub(root, "asset")
    _sub(asset, "texture", name="sky", type="skybox", builtin="gradient", rgb1="0.75 0.8 0.86", rgb2="0.35 0.4 0.47",
         width="512", height="512")
    _sub(asset, "texture", name="floor", type="2d", builtin="checker", rgb1="0.55 0.57 0.6", rgb2="0.45 0.47 0.5",
         width="256", height="256")
    _sub(asset, "material", name="floor", texture="floor", texrepeat="8 8", reflectance="0")
    world = _sub(root, "worldbody")
    centre = np.array([0.0, 0.0, hand_centre_height()])
    for light in SCENE_LIGHTS:
        _sub(world, "light", name=light.name, pos=centre + light.offset, dir=light.direction,
             diffuse=[light.diffuse] * 3, castshadow="false", **({} if light.active else {"active": "false"}))
    _sub(world, "geom", name="floor", type="plane", size="1 1 0.05", material="floor", contype="0", conaffinity="1")
    _comment(world, "webcams by their intrinsics, so any render size shows the whole 4:3 frame (cameras.py)")
    for camera in CAMERAS:
        pos, xyaxes = camera_pose(camera, hand_centre_height())
        _sub(world, "camera", name=camera.name, pos=pos, xyaxes=xyaxes, sensorsize=camera.sensor_size_mm,
             focalpixel=[camera.focal_px] * 2, resolution=camera.resolution)
    return _to_string(root)


def hand_centre_height() -> float:
    """World height of the point the cameras aim at: halfway up the open hand."""
    top = max(f.dip_pos[2] + f.tip_length for f in dims.FINGER_DIMS.values())
    return dims.WRIST_HEIGHT + top / 2


def _to_string(root: ET.Element) -> str:
    ET.indent(root, space="  ")
    return ET.tostring(root, encoding="unicode") + "\n"


def write_model(directory: Path) -> list[Path]:
    """Write the hand and scene XML of both sides into ``directory``; returns their paths."""
    paths = []
    for side in SIDES:
        for name, text in ((HAND_FILES[side], build_hand_xml(side)), (SCENE_FILES[side], build_scene_xml(side))):
            write_atomic(directory / name, text.encode())
            paths.append(directory / name)
    return paths

