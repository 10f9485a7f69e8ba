"""Offscreen rendering of the scene to images (EGL, OSMesa as fallback).

The OpenGL platform is chosen here, not through ``mujoco.Renderer`` (which
fixes it from ``MUJOCO_GL`` when mujoco is first imported): ``MUJOCO_GL`` if
it names ``egl`` or ``osmesa``, otherwise EGL and, if that fails, OSMesa. A
renderer belongs to the thread that made it; close it when done (or use it as
a context manager).
"""

from __future__ import annotations

import logging
import os
import threading
from pathlib import Path
from typing import Any

import mujoco
import numpy as np
from numpy.typing import NDArray

logger = logging.getLogger(__name__)

#: Geom groups drawn: robot visual meshes and eyes (1), scene props (2); the
#: robot's collision meshes (group 0) are hidden.
VISIBLE_GROUPS = (0, 1, 1, 0, 0, 0)


def _gl_context(width: int, height: int) -> Any:
    """An offscreen OpenGL context of the first backend that works."""
    requested = os.environ.get("MUJOCO_GL", "").strip().lower()
    backends = [requested] if requested in ("egl", "osmesa") else ["egl", "osmesa"]
    errors = []
    for backend in backends:
        platform = os.environ.get("PYOPENGL_PLATFORM")
        if platform and platform.lower() != backend:
            errors.append(f"{backend}: PYOPENGL_PLATFORM is already {platform!r}")
            continue
        try:
            if backend == "egl":
                from mujoco.egl import GLContext
            else:
                from mujoco.osmesa import GLContext
            context = GLContext(width, height)
            context.make_current()
            return context
        except Exception as exc:  # the next backend may work
            errors.append(f"{backend}: {exc}")
            logger.info("offscreen backend %s unavailable: %s", backend, exc)
    raise RuntimeError(
        "no offscreen OpenGL backend works (" + "; ".join(errors) + "); install Mesa's "
        "libegl1 or libosmesa6 and set MUJOCO_GL=egl or MUJOCO_GL=osmesa"
    )


class SceneRenderer:
    """Renders a model's state from one of its cameras to RGB arrays.

    Args:
        model: the compiled scene.
        width, height: image size in pixels (at most the model's offscreen
            buffer, 1600 × 1200 for the game scene).
        shadows: draw shadows (about 4× slower on a software renderer).
    """

    def __init__(
        self, model: mujoco.MjModel, width: int = 640, height: int = 480, *, shadows: bool = True
    ) -> None:
        offwidth, offheight = model.vis.global_.offwidth, model.vis.global_.offheight
        if not (0 < width <= offwidth and 0 < height <= offheight):
            raise ValueError(
                f"image size must be within 1..{offwidth} × 1..{offheight}, got {width} × {height}"
            )
        self.model = model
        self.width, self.height = width, height
        self._thread = threading.get_ident()
        self._gl = _gl_context(width, height)
        self._context = mujoco.MjrContext(model, mujoco.mjtFontScale.mjFONTSCALE_100)
        mujoco.mjr_setBuffer(mujoco.mjtFramebuffer.mjFB_OFFSCREEN, self._context)
        self._scene = mujoco.MjvScene(model, maxgeom=2000)
        self._scene.flags[mujoco.mjtRndFlag.mjRND_SHADOW] = shadows
        self._scene.flags[mujoco.mjtRndFlag.mjRND_REFLECTION] = False
        self._option = mujoco.MjvOption()
        self._option.geomgroup[:] = VISIBLE_GROUPS
        self._option.sitegroup[:] = 0
        self._camera = mujoco.MjvCamera()
        self._rect = mujoco.MjrRect(0, 0, width, height)
        self._pixels = np.empty((height, width, 3), dtype=np.uint8)

    def render(self, data: mujoco.MjData, camera: str = "overview") -> NDArray[np.uint8]:
        """The image seen by ``camera``, shape (height, width, 3), uint8 RGB."""
        if threading.get_ident() != self._thread:
            raise RuntimeError("a SceneRenderer must be used by the thread that created it")
        cam_id = mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_CAMERA, camera)
        if cam_id < 0:
            names = [self.model.camera(i).name for i in range(self.model.ncam)]
            raise ValueError(f"camera must be one of {names}, got {camera!r}")
        self._camera.type = mujoco.mjtCamera.mjCAMERA_FIXED
        self._camera.fixedcamid = cam_id
        self._gl.make_current()
        mujoco.mjv_updateScene(
            self.model,
            data,
            self._option,
            None,
            self._camera,
            mujoco.mjtCatBit.mjCAT_ALL,
            self._scene,
        )
        mujoco.mjr_render(self._rect, self._scene, self._context)
        mujoco.mjr_readPixels(self._pixels, None, self._rect, self._context)
        return np.flipud(self._pixels).copy()

    def close(self) -> None:
        """Free the OpenGL resources (idempotent)."""
        if self._gl is not None:
            self._context.free()
            self._gl.free()
            self._gl = None

    def __enter__(self) -> SceneRenderer:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def save_png(image: NDArray[np.uint8], path: str | Path) -> Path:
    """Write an RGB image as an optimised PNG; returns the path."""
    from PIL import Image

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    Image.fromarray(image).save(path, optimize=True)
    return path
