"""Off-screen images of the twin from the three THETA cameras."""

from __future__ import annotations

import os
import warnings

import numpy as np

from theta_sim.errors import RenderError
from theta_sim.twin.cameras import CAMERA_NAMES
from theta_sim.twin.model import import_mujoco

_INSTALL_HINT = {
    "egl": "install Mesa's EGL (Debian: apt install libegl1 libegl-mesa0 libgl1-mesa-dri)",
    "osmesa": "install OSMesa (Debian: apt install libosmesa6)",
    "glfw": "GLFW needs a display; on a headless machine set MUJOCO_GL=egl",
}


def make_renderer(model, width: int, height: int):
    """A ``mujoco.Renderer``, or one RenderError line saying which GL backend failed and what to install."""
    mujoco = import_mujoco()
    if width > model.vis.global_.offwidth or height > model.vis.global_.offheight:
        raise RenderError(f"image {width}x{height} exceeds the scene's off-screen buffer "
                          f"{model.vis.global_.offwidth}x{model.vis.global_.offheight} (visual/global in scene.xml)")
    backend = os.environ.get("MUJOCO_GL", "")
    with warnings.catch_warnings(record=True) as caught:  # GL libraries warn on their way to failing: keep 1 line
        warnings.simplefilter("always")
        try:
            return mujoco.Renderer(model, height=height, width=width)
        except Exception as error:  # mujoco raises a mix of RuntimeError, AttributeError and ImportError here
            hint = _INSTALL_HINT.get(backend, "set MUJOCO_GL to egl or osmesa")
            cause = f"{type(error).__name__}: {error}"
            if caught:  # the GL library's own complaint usually says more, e.g. "DISPLAY ... is missing"
                cause += f"; {caught[0].message}"
            raise RenderError(f"off-screen rendering with MUJOCO_GL={backend or '(unset)'} failed "
                              f"({cause}); {hint}") from None


class ThreeViewRenderer:
    """Renders the front, left and right cameras of a scene at one image size."""

    def __init__(self, model, width: int = 640, height: int = 480) -> None:
        self.model = model
        self.renderer = make_renderer(model, width, height)
        present = {model.camera(i).name for i in range(model.ncam)}
        missing = [name for name in CAMERA_NAMES if name not in present]
        if missing:
            raise RenderError(f"scene lacks cameras {missing}; expected {', '.join(CAMERA_NAMES)}")

    def render(self, data) -> dict[str, np.ndarray]:
        """RGB uint8 images keyed by camera name, in CAMERA_NAMES order."""
        return {name: self.render_camera(data, name) for name in CAMERA_NAMES}

    def render_camera(self, data, name: str) -> np.ndarray:
        """One camera's RGB uint8 image."""
        self.renderer.update_scene(data, camera=name)
        return self.renderer.render().copy()

    def close(self) -> None:
        self.renderer.close()

    def __enter__(self) -> ThreeViewRenderer:
        return self

    def __exit__(self, *exc_info) -> None:
        self.close()
