"""The gesture contact sheet: every gesture of a table, posed on the twin, seen from the three THETA cameras."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np
from tqdm import tqdm

from theta_sim.actuation.sim import SimHand
from theta_sim.posing import DEFAULT_SETTLE_S, drive_to
from theta_sim.render.sheets import grid, shrink, side_by_side, write_png
from theta_sim.render.views import ThreeViewRenderer

TILE_RENDER_SIZE = (320, 240)  # rendered at half the cameras' 640x480, then halved again: smooth edges, small sheet
COLUMNS = 5
FULL_SIZE_UP_TO = 6  # sheets of this many gestures or fewer keep the 320x240 tiles


def pose_views(hand: SimHand, renderer: ThreeViewRenderer, angles, settle_s: float) -> dict[str, np.ndarray]:
    """Reset the twin, drive it to ``angles``, let it settle and render the three views."""
    hand.reset()
    drive_to(hand, angles, settle_s)
    return renderer.render(hand.data)


def render_gesture_sheet(gestures: Sequence, path: str | Path, settle_s: float = DEFAULT_SETTLE_S,
                         progress: bool = True, hand: str = "dexhand", columns: int = COLUMNS) -> Path:
    """Write a PNG with one captioned three-view tile per gesture, of the DexHand twin or the operator's hand.

    The twin performs the gestures as ``theta-sim pose`` does, pinches retargeted for its thumb."""
    if hand == "operator":
        return _operator_sheet(gestures, path, progress, columns)
    from theta_sim.twin.retarget import PinchRetarget

    tiles = []
    with SimHand() as hand, ThreeViewRenderer(hand.model, *TILE_RENDER_SIZE) as renderer:
        hand.retarget = PinchRetarget()
        for gesture in tqdm(gestures, desc="posing and rendering gestures", unit="gesture", disable=not progress):
            views = {name: shrink(image, 0.5) for name, image in pose_views(hand, renderer, gesture.angles,
                                                                            settle_s).items()}
            tiles.append(side_by_side(views, f"{gesture.gesture_id}. {gesture.name}"))
    return write_png(path, grid(tiles, columns))


def _operator_sheet(gestures: Sequence, path: str | Path, progress: bool, columns: int) -> Path:
    from theta_sim.operator.hand import OperatorHand
    from theta_sim.operator.posing import pose_operator

    tiles = []
    with OperatorHand() as operator, ThreeViewRenderer(operator.model, *TILE_RENDER_SIZE) as renderer:
        for gesture in tqdm(gestures, desc="posing and rendering gestures", unit="gesture", disable=not progress):
            pose_operator(operator, gesture.angles, gesture.name)
            factor = 1.0 if len(gestures) <= FULL_SIZE_UP_TO else 0.5  # a few gestures: pictures worth reading
            views = {name: shrink(image, factor) for name, image in renderer.render(operator.data).items()}
            tiles.append(side_by_side(views, f"{gesture.gesture_id}. {gesture.name}"))
    return write_png(path, grid(tiles, min(columns, len(tiles))))
