"""Import of C3D motion-capture files into the recording format.

A C3D file holds labelled 3-D points (markers) over frames at ``POINT:RATE``
Hz, in ``POINT:UNITS`` (usually ``mm``). The import picks the wrist marker and
one marker per object by label and produces a :class:`~clp.recordings.Recording`:

* units are converted to metres (``mm``, ``cm``, ``m``; no ``UNITS`` parameter
  means ``mm``, the C3D default);
* a point is missing (a NaN row, an empty CSV cell) when its residual is
  negative (the C3D convention for an invalid point), when it is exactly
  (0, 0, 0) (how many systems store an unseen marker) or non-finite;
* time is ``frame / POINT:RATE``, starting at 0 for the first frame in the file;
* axes: by default the C3D lab frame *is* the scene frame (z up, x from the
  robot toward the actor, y to the actor's right). Otherwise ``axes`` says, for
  each scene axis, which signed lab axis it is (``("-y", "x", "z")``: scene x
  is lab −y, scene y is lab x), and ``offset`` (m) is added afterwards, e.g. to
  put the origin at the midpoint of the object centres.

A label matches a C3D point label equal to it after stripping blanks, or,
failing that, the one label whose part after the last ``:`` equals it (Vicon
writes ``Subject:Marker``).

This module reads files (through ``ezc3d``); the conversion itself is the pure
function :func:`points_to_recording`.
"""

from __future__ import annotations

import os
from collections.abc import Mapping, Sequence
from pathlib import Path

import ezc3d
import numpy as np
from numpy.typing import NDArray

from clp.recordings import Recording, write_recording

Array = NDArray[np.float64]

#: Metres per unit of the C3D ``POINT:UNITS`` values understood.
UNIT_SCALE: Mapping[str, float] = {"mm": 1e-3, "cm": 1e-2, "m": 1.0}
#: Default axis mapping: the lab frame is the scene frame.
IDENTITY_AXES: tuple[str, str, str] = ("x", "y", "z")


def axis_matrix(axes: Sequence[str]) -> Array:
    """The 3×3 signed permutation R with p_scene = R p_lab.

    Args:
        axes: for scene x, y, z, the lab axis it equals, optionally signed
            (``"x"``, ``"+x"``, ``"-y"``, ...).

    Raises:
        ValueError: not a signed permutation of x, y, z.
    """
    if len(axes) != 3:
        raise ValueError(f"axes must name 3 lab axes, got {list(axes)}")
    r = np.zeros((3, 3))
    for i, spec in enumerate(axes):
        s = spec.strip().lower()
        sign = -1.0 if s.startswith("-") else 1.0
        letter = s.lstrip("+-")
        if letter not in ("x", "y", "z") or len(s) - len(letter) > 1:
            raise ValueError(f"axis {spec!r} must be x, y or z with an optional sign")
        r[i, "xyz".index(letter)] = sign
    if not np.allclose(np.abs(r).sum(axis=0), 1.0):
        raise ValueError(f"axes {list(axes)} must use each lab axis once")
    return r


def find_label(labels: Sequence[str], wanted: str) -> int:
    """Index of the point labelled ``wanted`` (see the module docstring).

    Raises:
        ValueError: no such label, or an ambiguous ``Subject:Marker`` match.
    """
    clean = [lab.strip() for lab in labels]
    key = wanted.strip()
    if key in clean:
        return clean.index(key)
    suffix = [i for i, lab in enumerate(clean) if lab.rsplit(":", 1)[-1] == key]
    if len(suffix) == 1:
        return suffix[0]
    if len(suffix) > 1:
        raise ValueError(f"label {wanted!r} is ambiguous: {[clean[i] for i in suffix]}")
    raise ValueError(f"no point labelled {wanted!r} (labels: {clean})")


def unit_scale(units: str | None) -> float:
    """Metres per C3D length unit; None or empty means ``mm``."""
    key = (units or "mm").strip().lower()
    if key not in UNIT_SCALE:
        raise ValueError(f"unsupported POINT:UNITS {units!r} (known: {sorted(UNIT_SCALE)})")
    return UNIT_SCALE[key]


def points_to_recording(
    points: Array,
    labels: Sequence[str],
    rate_hz: float,
    wrist: str,
    objects: Mapping[str, str],
    *,
    units: str | None = "mm",
    residuals: Array | None = None,
    axes: Sequence[str] = IDENTITY_AXES,
    offset: Sequence[float] = (0.0, 0.0, 0.0),
    dims: int = 3,
    action: str | None = None,
    object: str | None = None,
    name: str = "recording",
) -> Recording:
    """Convert C3D point data to a recording (pure; see the module docstring).

    Args:
        points: positions, shape (3 or 4, n_points, n_frames) as ``ezc3d`` gives
            them (a 4th homogeneous row is ignored), in ``units``.
        labels: point labels, length n_points.
        rate_hz: ``POINT:RATE``.
        wrist: label of the wrist marker.
        objects: object name → label of its marker.
        units: ``POINT:UNITS``.
        residuals: shape (n_points, n_frames) or (1, n_points, n_frames);
            negative means invalid.
        axes: scene axis → signed lab axis (default: identity).
        offset: added to scene positions after mapping (m), shape (3,).
        dims: 3, or 2 to keep only scene x and y.
        action: label to attach.
        object: label to attach.
        name: identifier to attach.

    Returns:
        The recording, positions in metres in the scene frame.
    """
    p = np.asarray(points, dtype=float)
    if p.ndim != 3 or p.shape[0] not in (3, 4):
        raise ValueError(f"points must have shape (3|4, n_points, n_frames), got {p.shape}")
    if p.shape[1] != len(labels):
        raise ValueError(f"{p.shape[1]} points but {len(labels)} labels")
    if p.shape[2] == 0:
        raise ValueError("the file has no frames")
    if not rate_hz > 0:
        raise ValueError(f"POINT:RATE must be > 0, got {rate_hz}")
    if dims not in (2, 3):
        raise ValueError(f"dims must be 2 or 3, got {dims}")
    scale = unit_scale(units)
    rotation = axis_matrix(axes)
    shift = np.asarray(offset, dtype=float)
    if shift.shape != (3,):
        raise ValueError(f"offset must have 3 coordinates, got {list(offset)}")
    res = None if residuals is None else np.asarray(residuals, dtype=float).reshape(p.shape[1:])

    def marker(label: str) -> Array:
        k = find_label(labels, label)
        xyz = p[:3, k, :].T
        bad = ~np.isfinite(xyz).all(axis=1) | (xyz == 0.0).all(axis=1)
        if res is not None:
            bad |= res[k] < 0
        scene = (xyz * scale) @ rotation.T + shift
        scene[bad] = np.nan
        return scene[:, :dims]

    for obj in objects:
        if obj == "wrist":
            raise ValueError("'wrist' is not an object name")
    n = p.shape[2]
    return Recording(
        t=np.arange(n) / float(rate_hz),
        wrist=marker(wrist),
        objects={obj: marker(label) for obj, label in objects.items()},
        action=action,
        object=object,
        name=name,
    )


def read_c3d(
    path: str | os.PathLike[str],
    wrist: str,
    objects: Mapping[str, str],
    *,
    axes: Sequence[str] = IDENTITY_AXES,
    offset: Sequence[float] = (0.0, 0.0, 0.0),
    dims: int = 3,
    action: str | None = None,
    object: str | None = None,
    name: str | None = None,
) -> Recording:
    """Read a C3D file and convert the chosen markers to a recording.

    Args:
        path: the ``.c3d`` file.
        wrist: label of the wrist marker.
        objects: object name → label of its marker.
        axes: scene axis → signed lab axis (default: the lab frame is the scene frame).
        offset: added to scene positions after mapping (m).
        dims: 3, or 2 to keep only scene x and y.
        action: label to attach.
        object: label to attach.
        name: identifier; defaults to the file's stem.

    Raises:
        ValueError: unreadable file, unknown label or unit; the message names the file.
    """
    p = Path(path)
    if not p.is_file():
        raise ValueError(f"{p}: no such file")
    try:
        c3d = ezc3d.c3d(str(p), extract_forceplat_data=False)
    except Exception as exc:  # ezc3d raises plain RuntimeError/IOError
        raise ValueError(f"{p}: not a readable C3D file ({exc})") from None
    point = c3d["parameters"]["POINT"]
    labels = list(point["LABELS"]["value"]) if "LABELS" in point else []
    units_value = point["UNITS"]["value"] if "UNITS" in point else []
    units = units_value[0] if len(units_value) else None
    rate_value = point["RATE"]["value"] if "RATE" in point else []
    rate = float(rate_value[0]) if len(rate_value) else float(c3d["header"]["points"]["frame_rate"])
    residuals = (
        c3d["data"]["meta_points"].get("residuals") if "meta_points" in c3d["data"] else None
    )
    try:
        return points_to_recording(
            c3d["data"]["points"],
            labels,
            rate,
            wrist,
            objects,
            units=units,
            residuals=residuals,
            axes=axes,
            offset=offset,
            dims=dims,
            action=action,
            object=object,
            name=name or p.stem,
        )
    except ValueError as exc:
        raise ValueError(f"{p}: {exc}") from None


def import_c3d(
    path: str | os.PathLike[str],
    out: str | os.PathLike[str],
    wrist: str,
    objects: Mapping[str, str],
    *,
    axes: Sequence[str] = IDENTITY_AXES,
    offset: Sequence[float] = (0.0, 0.0, 0.0),
    dims: int = 3,
    decimals: int = 6,
) -> Recording:
    """Read a C3D file (see :func:`read_c3d`) and write it as a recording CSV.

    Returns:
        The recording written.
    """
    rec = read_c3d(path, wrist, objects, axes=axes, offset=offset, dims=dims, name=Path(out).stem)
    write_recording(out, rec, decimals)
    return rec
