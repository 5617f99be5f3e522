"""How close the twin's thumb tip comes to a fingertip: the measurement behind THUMB_ROTATION_RAD.

The gesture table's angles are the operator's (a human hand); the DexHand's thumb is longer and hinged elsewhere,
so the same angles do not bring its tip to the same place. :func:`nearest_thumb_pose` finds, for a gesture's finger
angles, the thumb flexions (MCP, and PIP = DIP as the one tendon bends them) that bring the twin's thumb tip closest
to the fingertip(s) it should meet, with the thumb's roll and the fingers' abduction at neutral, as a 15-angle
command holds them. Pure kinematics (no contacts): it says where the thumb *can* reach, not how it gets there.
"""

from __future__ import annotations

import numpy as np

from theta_sim.actuation.servo_map import MODEL_JOINTS, cable_pulls_for, reached_flexions
from theta_sim.joints import flexion_rad_to_interior_deg
from theta_sim.twin.dimensions import FLEXION_RANGE


def tip_gap(data, fingers: tuple[str, ...]) -> float:
    """Distance (m) from the thumb tip site to the fingertip site (or the middle of the fingertips) it should meet."""
    target = np.mean([data.site(f"{finger}_tip").xpos for finger in fingers], axis=0)
    return float(np.linalg.norm(data.site("thumb_tip").xpos - target))


def pose_kinematically(model, data, command_deg) -> None:
    """Put the twin where the cables settle it for a 15-angle command (PIP/DIP coupled), without simulating."""
    import mujoco

    for name, flexion in zip(MODEL_JOINTS, reached_flexions(cable_pulls_for(np.asarray(command_deg, dtype=float)))):
        data.qpos[model.jnt_qposadr[model.joint(name).id]] = flexion
    mujoco.mj_kinematics(model, data)


def nearest_thumb_pose(model, data, command_deg, fingers: tuple[str, ...]) -> tuple[float, float, float]:
    """Thumb MCP and PIP = DIP interior angles (deg) that bring the thumb tip closest to ``fingers``' tip, with the
    other joints as ``command_deg`` sets them; and that distance (m). A 3-degree grid, then a 0.5-degree one;
    ``data`` is left in the pose found."""
    import mujoco

    pose_kinematically(model, data, command_deg)
    mcp, pip, dip = (model.jnt_qposadr[model.joint(f"thumb_{level}").id] for level in ("mcp", "pip", "dip"))

    def gap(flex_mcp: float, flex_outer: float) -> float:
        data.qpos[mcp], data.qpos[pip], data.qpos[dip] = flex_mcp, flex_outer, flex_outer
        mujoco.mj_kinematics(model, data)
        return tip_gap(data, fingers)

    low, high = FLEXION_RANGE
    coarse = np.arange(low, high + 1e-9, np.radians(3.0))
    best = min(((gap(a, b), a, b) for a in coarse for b in coarse))
    fine = np.radians(np.arange(-3.0, 3.01, 0.5))
    best = min(((gap(a, b), a, b) for a in np.clip(best[1] + fine, low, high)
                for b in np.clip(best[2] + fine, low, high)))
    distance, flex_mcp, flex_outer = best
    gap(flex_mcp, flex_outer)  # leave ``data`` in the pose found
    return float(flexion_rad_to_interior_deg(flex_mcp)), float(flexion_rad_to_interior_deg(flex_outer)), distance
