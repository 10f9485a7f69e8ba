"""The scene's geometry from MuJoCo: every visual geom merged per body and colour.

Meshes are decimated by vertex clustering (:func:`decimate`); primitives
(spheres, boxes, capsules, ...) are tessellated with trimesh. Vertices are in
the body's frame, so a body's parts move with one pose (``server.viewer.nodes``).
No viser here.
"""

from __future__ import annotations

import logging
import threading
import time
from dataclasses import dataclass

import mujoco
import numpy as np
import trimesh
from numpy.typing import NDArray

Array = NDArray[np.float64]

logger = logging.getLogger(__name__)


@dataclass(frozen=True)
class MeshPart:
    """A coloured triangle mesh fixed to a MuJoCo body (vertices in the body frame)."""

    body: str
    """Body name; ``world`` for static parts (vertices then in the scene frame)."""
    vertices: NDArray[np.float32]
    faces: NDArray[np.uint32]
    colour: tuple[int, int, int]


def decimate(vertices: Array, faces: NDArray, cell: float) -> tuple[Array, NDArray]:
    """Vertex-clustering decimation: merge the vertices of every ``cell``-sized voxel.

    Returns:
        (vertices (k, 3), faces (m, 3)) with degenerate and repeated faces dropped.
    """
    keys = np.floor(vertices / cell).astype(np.int64)
    _, inverse, counts = np.unique(keys, axis=0, return_inverse=True, return_counts=True)
    inverse = inverse.reshape(-1)
    merged = np.zeros((counts.size, 3))
    np.add.at(merged, inverse, vertices)
    merged /= counts[:, None]
    f = inverse[faces]
    keep = (f[:, 0] != f[:, 1]) & (f[:, 1] != f[:, 2]) & (f[:, 0] != f[:, 2])
    f = f[keep]
    _, first = np.unique(np.sort(f, axis=1), axis=0, return_index=True)
    return merged, f[np.sort(first)]


def _primitive(kind: int, size: Array) -> trimesh.Trimesh | None:
    g = mujoco.mjtGeom
    if kind == g.mjGEOM_SPHERE:
        return trimesh.creation.icosphere(subdivisions=2, radius=size[0])
    if kind == g.mjGEOM_ELLIPSOID:
        mesh = trimesh.creation.icosphere(subdivisions=2, radius=1.0)
        mesh.apply_scale(size[:3])
        return mesh
    if kind == g.mjGEOM_BOX:
        return trimesh.creation.box(extents=2 * size[:3])
    if kind == g.mjGEOM_CYLINDER:
        return trimesh.creation.cylinder(radius=size[0], height=2 * size[1], sections=24)
    if kind == g.mjGEOM_CAPSULE:
        return trimesh.creation.capsule(radius=size[0], height=2 * size[1], count=(12, 12))
    return None


def scene_geometry(model: mujoco.MjModel, cell: float = 0.004) -> list[MeshPart]:
    """Visual geometry of a compiled scene, merged per body and colour.

    Geoms of groups 1 and 2 are drawn (group 0 are the robot's collision meshes),
    except planes and invisible geoms; meshes are decimated to ``cell`` (m).
    """
    parts: dict[tuple[str, tuple[int, int, int]], tuple[list[Array], list[NDArray]]] = {}
    for g in range(model.ngeom):
        if model.geom_group[g] not in (1, 2) or model.geom_rgba[g, 3] < 0.05:
            continue
        kind = int(model.geom_type[g])
        if kind == mujoco.mjtGeom.mjGEOM_MESH:
            m = model.geom_dataid[g]
            va, nv = model.mesh_vertadr[m], model.mesh_vertnum[m]
            fa, nf = model.mesh_faceadr[m], model.mesh_facenum[m]
            v = model.mesh_vert[va : va + nv].astype(float)
            f = model.mesh_face[fa : fa + nf].astype(np.int64)
            v, f = decimate(v, f, cell)
        else:
            prim = _primitive(kind, model.geom_size[g])
            if prim is None:
                continue
            v, f = np.asarray(prim.vertices, float), np.asarray(prim.faces, np.int64)
        rot = np.zeros(9)
        mujoco.mju_quat2Mat(rot, model.geom_quat[g])
        v = v @ rot.reshape(3, 3).T + model.geom_pos[g]
        body = model.body(int(model.geom_bodyid[g])).name
        colour = tuple(int(round(255 * c)) for c in model.geom_rgba[g, :3])
        vs, fs = parts.setdefault((body, colour), ([], []))  # type: ignore[arg-type]
        offset = sum(len(a) for a in vs)
        vs.append(v)
        fs.append(f + offset)
    return [
        MeshPart(
            body,
            np.concatenate(vs).astype(np.float32),
            np.concatenate(fs).astype(np.uint32),
            colour,
        )
        for (body, colour), (vs, fs) in parts.items()
    ]


_GEOMETRY_CACHE: dict[int, list[MeshPart]] = {}
_GEOMETRY_LOCK = threading.Lock()


def cached_geometry(model: mujoco.MjModel) -> list[MeshPart]:
    """:func:`scene_geometry`, computed once per compiled model."""
    with _GEOMETRY_LOCK:
        key = id(model)
        if key not in _GEOMETRY_CACHE:
            t0 = time.perf_counter()
            _GEOMETRY_CACHE[key] = scene_geometry(model)
            faces = sum(len(p.faces) for p in _GEOMETRY_CACHE[key])
            logger.info(
                "scene geometry: %d parts, %d faces in %.2f s",
                len(_GEOMETRY_CACHE[key]),
                faces,
                time.perf_counter() - t0,
            )
        return _GEOMETRY_CACHE[key]
