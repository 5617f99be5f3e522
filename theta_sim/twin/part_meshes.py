"""The twin drawn with the DexHand's real part meshes, from a local copy of its URDF package the user has.

Every DexHand builder has the CAD; it is CC BY-NC-SA and not ours to ship, so nothing of it is in this repository.
Given a local ``dexhand_description`` folder (its ``urdf/dexhand-right.urdf`` and STL meshes), this writes a twin
whose palm, fingers and thumb are drawn with those meshes as visual geoms, on the same bodies, joints and
tendons; collision keeps the simple capsules and box. It works because the twin's bodies sit on the URDF's link
frames (theta_sim/twin/dimensions.py: the same joint origins): the URDF is posed as the twin holds its thumb
(`thumb_yaw` at THUMB_ROTATION_RAD, `thumb_roll` at its centre), and each link's mesh is placed in its twin body by
the link's pose relative to that body. Only the right hand is built (the URDF's left hand is not an exact mirror of
its right).
"""

from __future__ import annotations

import shutil
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from theta_sim.errors import ThetaSimError
from theta_sim.files import write_atomic
from theta_sim.joints import FINGERS
from theta_sim.twin import dimensions as dims
from theta_sim.twin.mjcf import HAND_FILES, SCENE_FILES, build_hand_xml, build_scene_xml, mat_to_quat

URDF_FILE = Path("urdf") / "dexhand-right.urdf"
PALM_LINK = "index_bulk_1"  # its frame is the twin's palm frame
PALM_LINKS = ("index_bulk_1", "middle_bulk_1", "ring_bulk_1", "pinky_bulk_1", "hand-cover_1")
# URDF link -> the twin body that carries its mesh. The thumb's first part turns with `thumb_yaw`, which the twin
# holds still, so it rides on the palm; the second turns with `thumb_roll`, the twin's thumb_knuckle body.
THUMB_LINKS: dict[str, str] = {"thumb_cmc_b_1": "palm", "thumb_cmc_a_1": "thumb_knuckle", "thumb_plp_1": "thumb_proximal",
                               "thumb_mlp_1": "thumb_middle", "thumb_tip_1": "thumb_distal"}
LINK_BODIES: dict[str, str] = {
    **{link: "palm" for link in PALM_LINKS},
    **{f"{finger}_{part}_1": f"{finger}_{segment}" for finger in FINGERS
       for part, segment in (("knuckle", "knuckle"), ("plp", "proximal"), ("mlp", "middle"), ("tip", "distal"))},
    **THUMB_LINKS,
}
THUMB_JOINTS = ("thumb_yaw", "thumb_roll")  # the URDF joints posed as the twin holds them
FRAME_TOLERANCE_M = 0.001  # a link frame further than this from its twin body: a different hand, not this URDF


@dataclass(frozen=True)
class PartMesh:
    link: str
    body: str
    file: Path  # the STL on the user's disk
    pos: tuple[float, float, float]  # in the body frame, m
    quat: tuple[float, float, float, float]  # w, x, y, z
    scale: tuple[float, float, float]


def _mesh_file(description: Path, filename: str) -> Path:
    # package://dexhand_description/meshes/right/x.stl -> DIR/meshes/right/x.stl
    relative = filename.split("://", 1)[1].split("/", 1)[1] if "://" in filename else filename
    return description / relative


def read_part_meshes(description: Path) -> list[PartMesh]:
    """The palm, finger and thumb meshes of a local dexhand_description package, placed in the twin's bodies."""
    import yourdfpy

    description = Path(description)
    urdf_path = description / URDF_FILE
    if not urdf_path.is_file():
        raise ThetaSimError(f"{description} is not a dexhand_description package: no {URDF_FILE} in it")
    try:
        urdf = yourdfpy.URDF.load(str(urdf_path), load_meshes=False, build_scene_graph=True)
    except Exception as error:  # yourdfpy raises lxml's and its own errors for a file it cannot read
        raise ThetaSimError(f"cannot read {urdf_path}: {type(error).__name__}: {error}") from None
    missing = [link for link in LINK_BODIES if link not in urdf.link_map]
    if missing:
        raise ThetaSimError(f"{urdf_path} lacks the DexHand links {', '.join(missing)}: is it the DexHand's URDF?")
    missing = [joint for joint in THUMB_JOINTS if joint not in urdf.joint_map]
    if missing:
        raise ThetaSimError(f"{urdf_path} lacks the DexHand joints {', '.join(missing)}: is it the DexHand's URDF?")
    urdf.update_cfg({"thumb_yaw": dims.THUMB_ROTATION_RAD, "thumb_roll": dims.THUMB_ROLL_CENTRE_RAD})
    palm = np.linalg.inv(urdf.get_transform(PALM_LINK))
    chains = {finger: dims.FINGER_DIMS[finger] for finger in FINGERS} | {"thumb": dims.thumb_chain_at_rest()}
    body_origins = {"palm": np.zeros(3)} | {f"{digit}_{segment}": np.asarray(pos) for digit, chain in chains.items()
                                            for segment, pos in chain.body_origins.items()}
    parts = []
    for link, body in LINK_BODIES.items():
        in_palm = palm @ urdf.get_transform(link)
        if link not in THUMB_LINKS and not np.allclose(in_palm[:3, :3], np.eye(3), atol=1e-6):
            raise ThetaSimError(f"{urdf_path}: link {link} is rotated at zero joint angles; the twin's frames are not")
        off_by = 0.0 if body == "palm" else float(np.linalg.norm(in_palm[:3, 3] - body_origins[body]))
        if off_by > FRAME_TOLERANCE_M:
            raise ThetaSimError(f"{urdf_path}: link {link} sits {1000 * off_by:.1f} mm from the twin's {body}; the twin "
                                f"is built from {dims.URDF_SOURCE}, so this package is another hand's")
        in_body = in_palm.copy()
        in_body[:3, 3] -= body_origins[body]  # twin bodies are not rotated: only their origin differs from the palm's
        for visual in urdf.link_map[link].visuals:
            mesh = visual.geometry.mesh if visual.geometry is not None else None
            if mesh is None:
                continue
            path = _mesh_file(description, mesh.filename)
            if not path.is_file():
                raise ThetaSimError(f"{urdf_path}: the mesh of {link}, {path}, does not exist")
            placed = in_body @ (visual.origin if visual.origin is not None else np.eye(4))
            scale = mesh.scale if mesh.scale is not None else 1.0
            parts.append(PartMesh(link, body, path, tuple(placed[:3, 3]), tuple(mat_to_quat(placed[:3, :3])),
                                  tuple(np.broadcast_to(np.asarray(scale, float), 3))))
    return parts


def write_model_with_meshes(description: Path, out: Path) -> list[Path]:
    """The right-hand twin and its scene into ``out``, drawn with the package's meshes (copied to out/meshes)."""
    parts = read_part_meshes(description)
    root = ET.fromstring(build_hand_xml("right"))
    bodies = {body.get("name"): body for body in root.iter("body")}
    asset = root.find("asset")
    for body_name in {part.body for part in parts}:
        body = bodies[body_name]
        for geom in list(body.findall("geom")):
            if geom.get("class") == "visual" and geom.get("name") != "forearm":  # the mesh replaces the capsule
                body.remove(geom)
    written = []
    for part in parts:
        target = out / "meshes" / part.file.name
        target.parent.mkdir(parents=True, exist_ok=True)
        shutil.copyfile(part.file, target)
        written.append(target)
        # inertia "shell": the meshes only draw (massless visual geoms), and CAD exports are not always watertight
        ET.SubElement(asset, "mesh", name=part.link, file=f"meshes/{part.file.name}", inertia="shell",
                      scale=" ".join(f"{v:.9g}" for v in part.scale))
        ET.SubElement(bodies[part.body], "geom", {"class": "visual", "type": "mesh", "mesh": part.link,
                                                  "pos": " ".join(f"{v:.9g}" for v in part.pos),
                                                  "quat": " ".join(f"{v:.9g}" for v in part.quat)})
    root.insert(0, ET.Comment(f" the DexHand's own part meshes from {description} (not part of theta-sim) "))
    ET.indent(root, space="  ")
    for name, text in ((HAND_FILES["right"], ET.tostring(root, encoding="unicode") + "\n"),
                       (SCENE_FILES["right"], build_scene_xml("right"))):
        written.append(write_atomic(out / name, text.encode()))
    return written
