"""The scene's camera poses: the default view and the presets a player can pick.

Scene frame (``docs/server.md``): z up, x from the robot toward the actor,
metres; iCub stands at x ≈ −0.3 facing +x, its eyes at about (−0.21, ±0.03,
0.26), the objects at (0, ±0.15, 0), the actor's hand starts near x = 0.45.
No viser here: :class:`~server.viewer.view.ClientView` applies a pose to its
client's camera, and moves the dragged marker where :func:`drag_target` says.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray


@dataclass(frozen=True)
class CameraPose:
    """Where the camera is and what it looks at (scene frame, m)."""

    position: tuple[float, float, float]
    look_at: tuple[float, float, float]
    fov_deg: float = 50.0
    """Vertical field of view (degrees)."""

    def __post_init__(self) -> None:
        if not 5.0 <= self.fov_deg <= 120.0:
            raise ValueError(f"fov_deg must be within 5…120, got {self.fov_deg}")
        if self.position == self.look_at:
            raise ValueError("position and look_at must differ")


#: Frames iCub, both objects and the actor's workspace from the actor's front left.
OVERVIEW = CameraPose(position=(0.78, -0.72, 0.5), look_at=(-0.06, 0.0, 0.02), fov_deg=45.0)
#: iCub's face, close: the blink.
FACE = CameraPose(position=(0.10, -0.05, 0.31), look_at=(-0.21, 0.0, 0.25), fov_deg=40.0)

#: The presets of the camera dropdown, in its order.
PRESETS: dict[str, CameraPose] = {
    "Overview": OVERVIEW,
    "Actor's view": CameraPose(position=(0.85, 0.0, 0.36), look_at=(-0.15, 0.0, 0.06)),
    "Side view": CameraPose(position=(0.0, -1.3, 0.18), look_at=(0.0, 0.0, 0.0)),
    "Top view": CameraPose(position=(0.12, -0.01, 1.3), look_at=(0.08, 0.0, 0.0)),
    "iCub's face": FACE,
}

#: How long the view cuts to iCub's face at a decision (s): the blink takes ~0.3 s.
FACE_CUT_S = 0.8

#: Width / height of the canvas the presets were framed for: 1280×720 with the panel
#: docked on the right leaves an 892×720 canvas.
FRAMED_ASPECT = 1.2
#: On an upright canvas (a phone's), where the framed point is put: this share of the
#: height from the top. Viser's panel is then a sheet over the lower part (up to 60 %).
PORTRAIT_TARGET_FROM_TOP = 0.2


def fit_to_aspect(pose: CameraPose, aspect: float) -> CameraPose:
    """``pose`` for a canvas of width / height ``aspect``.

    As it is on a canvas at least as wide as :data:`FRAMED_ASPECT`. On a narrower one,
    moved back along its line of sight until what it framed across fits across again:
    the field of view is vertical, so a narrow canvas sees less across at the same
    distance, and ``FRAMED_ASPECT / aspect`` times the distance sees as much. On an
    upright canvas (``aspect < 1``) also lowered, camera and target together, until the
    framed point shows :data:`PORTRAIT_TARGET_FROM_TOP` of the height from the top,
    above the panel's sheet.
    """
    if not aspect > 0:
        raise ValueError(f"aspect must be positive, got {aspect}")
    if aspect >= FRAMED_ASPECT:
        return pose
    look_at = np.asarray(pose.look_at, dtype=float)
    sight = look_at - np.asarray(pose.position, dtype=float)
    sight *= FRAMED_ASPECT / aspect
    position = look_at - sight
    if aspect < 1.0:
        forward = sight / np.linalg.norm(sight)
        right = np.cross(forward, [0.0, 0.0, 1.0])
        if np.linalg.norm(right) > 1e-6:  # (looking straight down: no "up" to lower along)
            up = np.cross(right / np.linalg.norm(right), forward)
            ndc = 1.0 - 2.0 * PORTRAIT_TARGET_FROM_TOP
            lower = ndc * np.linalg.norm(sight) * np.tan(np.radians(pose.fov_deg) / 2)
            position, look_at = position - lower * up, look_at - lower * up
    return CameraPose(
        tuple(float(v) for v in position),  # type: ignore[arg-type]
        tuple(float(v) for v in look_at),  # type: ignore[arg-type]
        pose.fov_deg,
    )


Vector = Sequence[float] | NDArray[np.float64]

#: Where the dragged marker may go (scene frame, m): the actor's side of the table.
DRAG_BOUNDS = ((-0.15, 0.8), (-0.6, 0.6), (-0.45, 0.55))


def drag_target(
    camera_position: Vector,
    pointer: Vector,
    grab_offset: Vector,
    keep_height: float | None = None,
) -> NDArray[np.float64] | None:
    """Where a dragged marker goes for a pointer position.

    Args:
        camera_position: the camera's position, shape (3,).
        pointer: a point under the pointer (on its ray from the camera), shape (3,):
            viser's drag plane, the plane through the grabbed point facing the camera.
        grab_offset: marker centre − grabbed point at the start of the drag, shape (3,).
        keep_height: None: the marker follows the pointer on the plane facing the
            camera; a height z (m): on the horizontal plane at that height instead (the
            table's plane), where the pointer's ray meets it.

    Returns:
        the marker's position within :data:`DRAG_BOUNDS`, shape (3,), or None when the
        pointer's ray does not meet the horizontal plane in front of the camera.
    """
    c = np.asarray(camera_position, dtype=float)
    p = np.asarray(pointer, dtype=float)
    offset = np.asarray(grab_offset, dtype=float)
    if keep_height is None:
        target = p + offset
    else:
        ray = p - c
        plane_z = keep_height - offset[2]  # the grabbed point's height
        if abs(ray[2]) < 1e-9:
            return None
        s = (plane_z - c[2]) / ray[2]
        if s <= 0:
            return None
        target = c + s * ray + offset
        target[2] = keep_height
    lo, hi = np.array(DRAG_BOUNDS).T
    return np.clip(target, lo, hi)
