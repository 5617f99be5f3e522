"""build-model --dexhand-description: the twin drawn with a URDF package's own meshes, on a generated package.

The DexHand's URDF and meshes are not ours to ship, so the test writes a small package of the same structure: its
link names, link frames at the twin's hinges (every rpy zero), the thumb's chain with its `thumb_yaw` and
`thumb_roll` joints, and per link a box STL placed the way the DexHand's CAD export places its meshes (vertices in
the package's base frame, the visual origin minus the link's position).
"""

from __future__ import annotations

from pathlib import Path

import mujoco
import numpy as np
import pytest
import trimesh

from theta_sim.cli import main
from theta_sim.errors import ThetaSimError
from theta_sim.joints import FINGERS
from theta_sim.twin import dimensions as dims
from theta_sim.twin.part_meshes import LINK_BODIES, PALM_LINKS, read_part_meshes

PALM_IN_BASE = np.array([-0.012, -0.0217, 0.25])  # where the package puts the palm frame (any offset will do)
BULK_OFFSETS = {"index_bulk_1": (0, 0, 0), "middle_bulk_1": (0, 0.006, 0), "ring_bulk_1": (0, -0.023, 0),
                "pinky_bulk_1": (0, -0.029, 0), "hand-cover_1": (0, 0.018, 0)}


THUMB = dims.THUMB_DIMS
# The thumb's chain as the URDF builds it (zero pose): link -> (parent, joint name, joint axis).
THUMB_CHAIN = {"thumb_cmc_b_1": ("index_bulk_1", "thumb_yaw", THUMB.rotation_axis),
               "thumb_cmc_a_1": ("thumb_cmc_b_1", "thumb_roll", THUMB.chain.abduction_axis),
               "thumb_plp_1": ("thumb_cmc_a_1", "thumb_pitch", THUMB.chain.flexion_axis),
               "thumb_mlp_1": ("thumb_plp_1", "thumb_knuckle", THUMB.chain.flexion_axis),
               "thumb_tip_1": ("thumb_mlp_1", "thumb_tip", THUMB.chain.flexion_axis)}


def _link_positions() -> dict[str, np.ndarray]:
    """Palm-frame origin of every link of the generated package, at its zero pose."""
    positions = {link: np.asarray(offset, float) for link, offset in BULK_OFFSETS.items()}
    for finger in FINGERS:
        table = dims.FINGER_DIMS[finger]
        for part, pos in (("knuckle", table.abduction_pos), ("plp", table.mcp_pos), ("mlp", table.pip_pos),
                          ("tip", table.dip_pos)):
            positions[f"{finger}_{part}_1"] = np.asarray(pos)
    for link, pos in zip(THUMB_CHAIN, (THUMB.rotation_pos, THUMB.chain.abduction_pos, THUMB.chain.mcp_pos,
                                       THUMB.chain.pip_pos, THUMB.chain.dip_pos)):
        positions[link] = np.asarray(pos)
    return positions


def _box_centres() -> dict[str, np.ndarray]:
    """Where each link's box is drawn at the zero pose, in the palm frame: 5 mm along +z from its link origin."""
    return {link: pos + np.array([0.0, 0.0, 0.005]) for link, pos in _link_positions().items()}


def _turned(point, on_line, axis, angle: float) -> np.ndarray:
    quat, turned = np.zeros(4), np.zeros(3)
    mujoco.mju_axisAngle2Quat(quat, np.asarray(axis, float), angle)
    mujoco.mju_rotVecQuat(turned, np.asarray(point, float) - on_line, quat)
    return turned + on_line


def _box_centres_as_held() -> dict[str, np.ndarray]:
    """The box centres with the thumb turned as the twin holds it: thumb_roll to its centre, thumb_yaw to the
    rotation the servo holds (composed here with MuJoCo's quaternions)."""
    centres = _box_centres()
    for link in THUMB_CHAIN:
        point = centres[link]
        if link != "thumb_cmc_b_1":  # every part after the roll hinge turns with it
            point = _turned(point, np.asarray(THUMB.chain.abduction_pos), THUMB.chain.abduction_axis,
                            dims.THUMB_ROLL_CENTRE_RAD)
        centres[link] = _turned(point, np.asarray(THUMB.rotation_pos), THUMB.rotation_axis, dims.THUMB_ROTATION_RAD)
    return centres


def write_package(root: Path, *, drop_link: str | None = None, drop_mesh: str | None = None,
                  rename_joint: str | None = None) -> Path:
    positions, centres = _link_positions(), _box_centres()
    (root / "urdf").mkdir(parents=True)
    (root / "meshes" / "right").mkdir(parents=True)
    links, joints = ['<link name="base_link"/>'], []
    for link in LINK_BODIES:
        if link == drop_link:
            continue
        in_base = PALM_IN_BASE + positions[link]
        box = trimesh.creation.box(extents=(0.004, 0.004, 0.004))
        box.apply_translation((PALM_IN_BASE + centres[link]) * 1000)  # mm, in the base frame, as a CAD export
        if link != drop_mesh:
            box.export(root / "meshes" / "right" / f"{link}.stl")
        xyz = " ".join(f"{v:.9g}" for v in -in_base)
        links.append(f'<link name="{link}"><visual><origin rpy="0 0 0" xyz="{xyz}"/><geometry><mesh '
                     f'filename="package://dexhand_description/meshes/right/{link}.stl" scale="0.001 0.001 0.001"/>'
                     f'</geometry></visual></link>')
    parents = {link: "base_link" for link in PALM_LINKS}
    for finger in FINGERS:
        chain = [f"{finger}_{part}_1" for part in ("knuckle", "plp", "mlp", "tip")]
        parents |= {chain[0]: "index_bulk_1", chain[1]: chain[0], chain[2]: chain[1], chain[3]: chain[2]}
    parents |= {link: parent for link, (parent, _, _) in THUMB_CHAIN.items()}
    for link, parent in parents.items():
        if drop_link in (link, parent):
            continue
        origin = (PALM_IN_BASE + positions[link]) - (PALM_IN_BASE + positions[parent] if parent != "base_link"
                                                      else np.zeros(3))
        kind = "fixed" if parent == "base_link" else "revolute"
        name, axis = THUMB_CHAIN[link][1:] if link in THUMB_CHAIN else (f"{link}_joint", (0, 1, 0))
        name = f"{name}_renamed" if name == rename_joint else name
        limit = (f'<axis xyz="{" ".join(f"{v:.9g}" for v in axis)}"/><limit lower="0" upper="1" effort="1" '
                 'velocity="1"/>') if kind == "revolute" else ""
        joints.append(f'<joint name="{name}" type="{kind}"><origin rpy="0 0 0" '
                      f'xyz="{" ".join(f"{v:.9g}" for v in origin)}"/><parent link="{parent}"/><child link="{link}"/>'
                      f'{limit}</joint>')
    (root / "urdf" / "dexhand-right.urdf").write_text(f'<robot name="dexhand">{"".join(links + joints)}</robot>')
    return root


def test_the_meshes_are_drawn_where_the_package_puts_them(tmp_path):
    package = write_package(tmp_path / "dexhand_description")
    assert main(["build-model", "--dexhand-description", str(package), "--out", str(tmp_path / "model")]) == 0
    assert not (Path(__file__).parents[1] / "assets" / "dexhand" / "meshes").exists()  # nothing of it lands in the repo
    model = mujoco.MjModel.from_xml_path(str(tmp_path / "model" / "scene.xml"))
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    palm = data.body("palm").xpos
    for link, centre in _box_centres_as_held().items():
        mesh = model.mesh(link).id
        geom = next(g for g in range(model.ngeom) if model.geom_dataid[g] == mesh)
        assert model.body(model.geom_bodyid[geom]).name == LINK_BODIES[link]
        assert data.geom_xpos[geom] - palm == pytest.approx(centre, abs=1e-5), link  # MuJoCo centres meshes
    # the capsules still collide; the palm's and fingers' drawn capsules gave way to the meshes
    assert sum(model.geom_group[g] == 3 for g in range(model.ngeom)) == \
        sum(mujoco.MjModel.from_xml_path(str(Path(__file__).parents[1] / "assets" / "dexhand" / "scene.xml")).geom_group == 3)


def test_the_right_links_are_found(tmp_path):
    parts = read_part_meshes(write_package(tmp_path / "pkg"))
    assert {part.link for part in parts} == set(LINK_BODIES)


@pytest.mark.parametrize("damage, message", [
    ({"drop_link": "ring_mlp_1"}, "lacks the DexHand links ring_mlp_1"),
    ({"drop_mesh": "index_tip_1"}, "the mesh of index_tip_1"),
    ({"drop_mesh": "thumb_plp_1"}, "the mesh of thumb_plp_1"),
    ({"rename_joint": "thumb_roll"}, "lacks the DexHand joints thumb_roll"),
])
def test_a_package_that_is_not_the_dexhands_is_one_clear_error(tmp_path, damage, message):
    package = write_package(tmp_path / "pkg", **damage)
    with pytest.raises(ThetaSimError, match=message):
        read_part_meshes(package)


def test_a_folder_without_the_urdf_is_refused(tmp_path, capsys):
    assert main(["build-model", "--dexhand-description", str(tmp_path), "--out", str(tmp_path / "m")]) == 2
    assert "not a dexhand_description package" in capsys.readouterr().err
