"""Choose the thumb rotation servo's held angle (THUMB_ROTATION_RAD) and print the pinch table of the model README.

THETA's 15 servos leave the DexHand's basal thumb rotation (`thumb_yaw`, 0-50 deg) out: its servo holds one angle.
For each candidate angle this builds the twin, and for each touching gesture (theta_sim.operator.contacts) measures
(a) the thumb-tip gap with the gesture's own angles and (b) the smallest gap any thumb flexion reaches
(theta_sim.twin.pinch). It picks the angle at which most of those gestures can close to 8 mm or less (10 mm is what
"meets" means; 2 mm of margin), the smallest summed gap breaking ties. Kinematics only, about 20 s. Run:
``.venv/bin/python scripts/fit_thumb_rotation.py``.
"""

from __future__ import annotations

import math

import numpy as np

import theta_sim  # noqa: F401  (MUJOCO_GL default before mujoco)
from theta_sim.gestures import load_gestures
from theta_sim.operator.contacts import PINCH_CONTACTS
from theta_sim.twin import dimensions as dims
from theta_sim.twin import mjcf
from theta_sim.twin.pinch import nearest_thumb_pose, pose_kinematically, tip_gap

MEETS_WITH_MARGIN_M = 0.008


def measure(rotation: float, gestures) -> list[tuple[float, tuple[float, float, float]]]:
    import mujoco

    dims.THUMB_ROTATION_RAD = rotation  # the generator reads it when it builds the thumb
    model = mujoco.MjModel.from_xml_string(mjcf.build_hand_xml("right"))
    data = mujoco.MjData(model)
    rows = []
    for gesture in gestures:
        fingers = PINCH_CONTACTS[gesture.name]
        pose_kinematically(model, data, gesture.angles)
        rows.append((tip_gap(data, fingers), nearest_thumb_pose(model, data, gesture.angles, fingers)))
    return rows


def main() -> None:
    shipped = dims.THUMB_ROTATION_RAD
    gestures = [g for g in load_gestures() if g.name in PINCH_CONTACTS]
    low, high = dims.THUMB_DIMS.rotation_range
    results = {}
    print("rotation (deg) | " + " | ".join(g.name for g in gestures) + "   [nearest gap, mm; gap with the table's "
          "thumb angles in brackets]")
    for rotation in np.arange(low, high + 1e-9, math.radians(2.5)):
        rows = measure(float(rotation), gestures)
        results[float(rotation)] = rows
        print(f"{math.degrees(rotation):5.1f} | " + " | ".join(f"{near[2] * 1000:5.1f} [{table * 1000:4.0f}]"
                                                            for table, near in rows), flush=True)
    best = max(results, key=lambda r: (sum(near[2] <= MEETS_WITH_MARGIN_M for _, near in results[r]),
                                       -sum(near[2] for _, near in results[r])))
    print(f"\nchosen: {best:.3f} rad ({math.degrees(best):.1f} deg); dimensions.py has {shipped:.3f} rad\n")
    print("| gesture | gap with the table's angles (mm) | nearest gap (mm) | at thumb MCP / PIP = DIP (deg) |")
    print("|---|---:|---:|---|")
    for gesture, (table, (mcp, outer, gap)) in zip(gestures, measure(shipped, gestures)):
        print(f"| {gesture.name} | {table * 1000:.0f} | {gap * 1000:.1f} | {mcp:.0f} / {outer:.0f} |")


if __name__ == "__main__":
    main()
