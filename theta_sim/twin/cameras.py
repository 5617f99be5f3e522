"""The THETA camera rig: three webcams 120 degrees apart, 9 inches from the hand, aimed at it (paper, Sec. III-B),
and the lights of the scenes both hands are rendered in.

The cameras are given by their intrinsics (a 4:3 sensor, focal length in pixels of the 640x480 frame) rather than a
vertical field of view, because then MuJoCo keeps the webcam's 4:3 frustum at any render size: a 224x224 render is
the whole 640x480 frame resized, as the paper fed its networks, not a narrower square crop of it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

RIG_RADIUS = 0.2286  # m: 9 inches from the centre point (paper)


@dataclass(frozen=True)
class CameraSpec:
    name: str
    azimuth_deg: float  # about the vertical, from the palm normal (+x), counter-clockwise seen from above
    width: int = 640  # the paper's 640x480 webcams
    height: int = 480
    # The paper does not name the webcam; a 62 deg vertical field (about 78 deg horizontal, a common webcam's) keeps
    # an operator's hand whole in all three views while it moves a few centimetres (measured: docs/dataset.md).
    fovy_deg: float = 62.0
    # Any 4:3 sensor gives the same picture; 1/4-inch class (3.6 x 2.7 mm), as in most webcams.
    sensor_size_mm: tuple[float, float] = (3.6, 2.7)

    @property
    def resolution(self) -> tuple[int, int]:
        return (self.width, self.height)

    @property
    def focal_px(self) -> float:
        """Focal length in pixels of the full-size frame, from the vertical field of view."""
        return (self.height / 2) / math.tan(math.radians(self.fovy_deg) / 2)


CAMERAS: tuple[CameraSpec, ...] = (
    CameraSpec("front", 0.0),
    CameraSpec("left", 120.0),
    CameraSpec("right", -120.0),
)
CAMERA_NAMES: tuple[str, ...] = tuple(c.name for c in CAMERAS)


def camera_pose(camera: CameraSpec, centre_height: float) -> tuple[np.ndarray, np.ndarray]:
    """World position and MuJoCo ``xyaxes`` of a camera on the rig circle, level with and looking at the centre."""
    azimuth = math.radians(camera.azimuth_deg)
    outward = np.array([math.cos(azimuth), math.sin(azimuth), 0.0])
    pos = RIG_RADIUS * outward + np.array([0.0, 0.0, centre_height])
    up = np.array([0.0, 0.0, 1.0])
    # MuJoCo cameras look along -z; x = image right, y = image up, so z = outward and x = up x outward.
    x_axis = np.cross(up, outward)
    return pos, np.concatenate([x_axis, up])


@dataclass(frozen=True)
class SceneLight:
    name: str
    offset: tuple[float, float, float]  # from the rig centre, m
    direction: tuple[float, float, float]
    diffuse: float
    active: bool = True


# Key, fill and rim, none casting shadows: on llvmpipe a shadow map is the largest cost of a frame, and at the
# 1024 map the scenes could afford the floor showed shadow acne; a hand's own shadow tells a classifier nothing.
# Levels: key + fill + headlight + ambient stay below 1.0 on a surface facing the key, so a light skin or white
# PLA palm facing the front camera is not clipped to white (docs/dataset.md, "Exposure").
SCENE_LIGHTS: tuple[SceneLight, ...] = (
    SceneLight("key", (0.4, 0.3, 0.45), (-0.4, -0.3, -0.5), 0.45),
    SceneLight("fill", (-0.4, -0.4, 0.35), (0.4, 0.4, -0.3), 0.2),
    # rim: off in the nominal scene; dataset renders switch it on to vary the light count
    SceneLight("rim", (-0.3, 0.4, 0.25), (0.3, -0.4, -0.2), 0.25, active=False),
)
HEADLIGHT_AMBIENT, HEADLIGHT_DIFFUSE = 0.25, 0.25
