"""Recordings and data sets: the in-memory types and the on-disk format.

A *recording* is one demonstration: the wrist marker and one marker per object,
sampled at the data set's rate, in the scene frame (z up, x from the robot
toward the actor, y to the actor's right; metres, seconds). A *data set* is a
folder holding ``manifest.json`` and one CSV per recording; the format is
specified in ``docs/recordings.md``, which other tools rely on.

Missing markers (occlusion, tracking loss) are NaN rows in memory and empty
cells on disk. A marker is either seen in a frame or not: a row may not be
partly missing.

This is one of the two modules of ``clp`` that touch files (with the model
I/O); everything else is math on the arrays held here. Reading is
all-or-nothing: any defect raises ``ValueError`` naming the file and the line,
and nothing is returned. Writing is atomic per file (temporary file, then
rename) and a data set's manifest is written last.
"""

from __future__ import annotations

import io
import json
import os
import re
import tempfile
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path, PurePosixPath
from types import MappingProxyType
from typing import Any

import numpy as np
from numpy.typing import NDArray

Array = NDArray[np.float64]

#: Axis suffixes of the CSV columns, in order.
AXES: tuple[str, ...] = ("x", "y", "z")
#: Name of the end-effector marker (the actor's right wrist).
WRIST = "wrist"
#: Splits a recording of a data set can belong to.
SPLITS: tuple[str, ...] = ("train", "test")
#: Name of the manifest file inside a data-set folder.
MANIFEST = "manifest.json"

_MARKER_NAME = re.compile(r"^[A-Za-z][A-Za-z0-9_\-]*$")
_MANIFEST_KEYS = frozenset(
    {"name", "rate_hz", "objects", "actions", "recordings", "dims", "description", "generator"}
)
_ENTRY_KEYS = frozenset({"file", "action", "object", "split"})


def _check_marker_name(name: object, what: str) -> str:
    if not isinstance(name, str) or not _MARKER_NAME.match(name):
        raise ValueError(
            f"{what} name {name!r} must start with a letter and contain only letters, "
            "digits, '_' and '-'"
        )
    if name in (WRIST, "t"):
        raise ValueError(f"{what} name {name!r} is reserved")
    return name


def _frozen_array(a: Array) -> Array:
    a = np.array(a, dtype=np.float64, copy=True)
    a.flags.writeable = False
    return a


def _check_marker_rows(name: str, a: Array, n: int, dims: int) -> None:
    if a.shape != (n, dims):
        raise ValueError(f"marker {name!r} has shape {a.shape}, expected ({n}, {dims})")
    missing = np.isnan(a)
    partial = missing.any(axis=1) & ~missing.all(axis=1)
    if partial.any():
        raise ValueError(f"marker {name!r} is partly missing in row {int(np.argmax(partial))}")
    if np.isinf(a).any():
        raise ValueError(f"marker {name!r} has infinite values")


def format_label(action: str, object: str) -> str:
    """The paper's notation of a hypothesis, e.g. ``L(LO)``: parsed back by :func:`parse_label`."""
    return f"{action}({object})"


def parse_label(label: str) -> tuple[str, str]:
    """(action, object) of a label written by :func:`format_label`.

    Raises:
        ValueError: if ``label`` is not ``ACTION(OBJECT)``.
    """
    action, sep, rest = label.partition("(")
    if not (action and sep and rest.endswith(")") and len(rest) > 1 and "(" not in rest):
        raise ValueError(f"not a hypothesis label ACTION(OBJECT): {label!r}")
    return action, rest[:-1]


@dataclass(frozen=True, eq=False, repr=False)
class Recording:
    """One demonstration: the wrist and the object markers over time.

    Arrays are stored as read-only copies; use ``dataclasses.replace`` to derive
    a modified recording.
    """

    t: Array
    """Time stamps (s), shape (n,), finite and strictly increasing."""
    wrist: Array
    """Wrist marker positions (m, scene frame), shape (n, d); a NaN row where the
    marker was not seen."""
    objects: Mapping[str, Array]
    """Object marker positions by object name, each shape (n, d), NaN rows where
    not seen. May be empty for a recording read without its data set."""
    action: str | None = None
    """The demonstrated action (e.g. ``"R"``), or None if unlabelled."""
    object: str | None = None
    """The acted-on object (e.g. ``"LO"``), or None if unlabelled."""
    name: str = "recording"
    """Identifier; inside a data set, the CSV's path relative to the folder
    without the ``.csv`` suffix (e.g. ``"train/R_LO_p00_r0"``)."""

    def __post_init__(self) -> None:
        t = _frozen_array(self.t)
        if t.ndim != 1 or t.size == 0:
            raise ValueError(f"t must have shape (n,) with n >= 1, got {t.shape}")
        if not np.isfinite(t).all():
            raise ValueError("t must be finite")
        if t.size > 1 and not (np.diff(t) > 0).all():
            raise ValueError("t must be strictly increasing")
        wrist = _frozen_array(self.wrist)
        if wrist.ndim != 2 or wrist.shape[1] not in (2, 3):
            raise ValueError(f"wrist must have shape (n, 2) or (n, 3), got {wrist.shape}")
        _check_marker_rows(WRIST, wrist, t.size, wrist.shape[1])
        objects: dict[str, Array] = {}
        for key, value in self.objects.items():
            _check_marker_name(key, "object")
            a = _frozen_array(value)
            _check_marker_rows(key, a, t.size, wrist.shape[1])
            objects[key] = a
        if not isinstance(self.name, str) or not self.name:
            raise ValueError(f"name must be a non-empty string, got {self.name!r}")
        object.__setattr__(self, "t", t)
        object.__setattr__(self, "wrist", wrist)
        object.__setattr__(self, "objects", MappingProxyType(objects))

    def __reduce__(self) -> tuple[type[Recording], tuple[Any, ...]]:
        # Picklable (to hand to another process) although ``objects`` is read-only.
        fields = (self.t, self.wrist, dict(self.objects), self.action, self.object, self.name)
        return (type(self), fields)

    def __repr__(self) -> str:
        return (
            f"Recording(name={self.name!r}, action={self.action!r}, object={self.object!r}, "
            f"n={self.n_samples}, dims={self.dims}, objects={list(self.objects)})"
        )

    @property
    def dims(self) -> int:
        """Number of spatial dimensions d (2 or 3)."""
        return int(self.wrist.shape[1])

    @property
    def n_samples(self) -> int:
        """Number of frames n."""
        return int(self.t.size)

    @property
    def duration(self) -> float:
        """t[-1] − t[0] (s)."""
        return float(self.t[-1] - self.t[0])

    @property
    def wrist_visible(self) -> NDArray[np.bool_]:
        """Frames where the wrist marker was seen, shape (n,)."""
        return ~np.isnan(self.wrist[:, 0])

    @property
    def label(self) -> str:
        """The hypothesis this recording demonstrates, written ``R(LO)``."""
        return format_label(str(self.action), str(self.object))

    def object_position(self, name: str | None = None) -> Array:
        """Position of an object's marker, the nan-mean over the recording.

        Args:
            name: object name; defaults to the acted-on object.

        Returns:
            Position (m), shape (d,).

        Raises:
            ValueError: the object is unknown or its marker was never seen.
        """
        key = self.object if name is None else name
        if key is None or key not in self.objects:
            raise ValueError(f"{self.name}: no marker for object {key!r}")
        a = self.objects[key]
        seen = ~np.isnan(a[:, 0])
        if not seen.any():
            raise ValueError(f"{self.name}: marker of object {key!r} is never seen")
        return a[seen].mean(axis=0)


@dataclass(frozen=True, eq=False, repr=False)
class Dataset:
    """A named set of labelled recordings with a train/test split."""

    name: str
    """Data-set name (the manifest's ``name``)."""
    rate_hz: float
    """Nominal sampling rate (Hz); the paper's tracker runs at 100 Hz."""
    objects: tuple[str, ...]
    """Object names, in column order (e.g. ``("LO", "RO")``)."""
    actions: tuple[str, ...]
    """Action names (e.g. ``("L", "R", "T", "B")``)."""
    dims: int
    """Spatial dimensions d of every recording (2 or 3)."""
    recordings: tuple[Recording, ...]
    """The recordings; each is labelled and has a marker for every object."""
    splits: tuple[str, ...]
    """Split of each recording (``"train"`` or ``"test"``), same length."""
    description: str = ""
    """Free text: what the data set is and where it comes from."""
    generator: Mapping[str, Any] | None = None
    """How the data set was produced (program, seed, parameters), JSON-compatible."""

    def __post_init__(self) -> None:
        object.__setattr__(self, "objects", tuple(self.objects))
        object.__setattr__(self, "actions", tuple(self.actions))
        object.__setattr__(self, "recordings", tuple(self.recordings))
        object.__setattr__(self, "splits", tuple(self.splits))
        if not isinstance(self.name, str) or not self.name:
            raise ValueError(f"name must be a non-empty string, got {self.name!r}")
        if not self.rate_hz > 0:
            raise ValueError(f"rate_hz must be > 0, got {self.rate_hz}")
        if self.dims not in (2, 3):
            raise ValueError(f"dims must be 2 or 3, got {self.dims}")
        _unique_names(self.objects, "object", marker=True)
        _unique_names(self.actions, "action", marker=False)
        if len(self.splits) != len(self.recordings):
            raise ValueError(f"{len(self.splits)} splits for {len(self.recordings)} recordings")
        names: set[str] = set()
        for rec, split in zip(self.recordings, self.splits, strict=True):
            where = f"recording {rec.name!r}"
            if split not in SPLITS:
                raise ValueError(f"{where}: split must be one of {SPLITS}, got {split!r}")
            if rec.name in names:
                raise ValueError(f"{where}: duplicate name")
            names.add(rec.name)
            _check_relative_name(rec.name)
            if rec.action not in self.actions:
                raise ValueError(f"{where}: unknown action {rec.action!r}")
            if rec.object not in self.objects:
                raise ValueError(f"{where}: unknown object {rec.object!r}")
            if rec.dims != self.dims:
                raise ValueError(f"{where}: has {rec.dims} dims, data set has {self.dims}")
            if set(rec.objects) != set(self.objects):
                raise ValueError(
                    f"{where}: markers {sorted(rec.objects)} != objects {sorted(self.objects)}"
                )

    def __len__(self) -> int:
        return len(self.recordings)

    def __repr__(self) -> str:
        return (
            f"Dataset(name={self.name!r}, rate_hz={self.rate_hz}, objects={self.objects}, "
            f"actions={self.actions}, dims={self.dims}, train={len(self.train())}, "
            f"test={len(self.test())})"
        )

    def select(
        self, split: str | None = None, action: str | None = None, object: str | None = None
    ) -> tuple[Recording, ...]:
        """Recordings matching every given criterion, in data-set order."""
        return tuple(
            rec
            for rec, s in zip(self.recordings, self.splits, strict=True)
            if (split is None or s == split)
            and (action is None or rec.action == action)
            and (object is None or rec.object == object)
        )

    def train(self) -> tuple[Recording, ...]:
        """The training recordings."""
        return self.select(split="train")

    def test(self) -> tuple[Recording, ...]:
        """The test recordings."""
        return self.select(split="test")


def _unique_names(names: Sequence[str], what: str, *, marker: bool) -> None:
    if not names:
        raise ValueError(f"at least one {what} is needed")
    for n in names:
        if marker:
            _check_marker_name(n, what)
        elif not isinstance(n, str) or not n or "," in n:
            raise ValueError(f"{what} name {n!r} must be a non-empty string without ','")
    if len(set(names)) != len(names):
        raise ValueError(f"duplicate {what} names in {list(names)}")


def _check_relative_name(name: str) -> None:
    p = PurePosixPath(name)
    if p.is_absolute() or ".." in p.parts or "\\" in name or not p.parts:
        raise ValueError(f"recording name {name!r} must be a relative path inside the folder")


# ---------------------------------------------------------------- CSV


def csv_header(objects: Iterable[str], dims: int) -> list[str]:
    """Column names of a recording CSV: ``t``, the wrist, then each object."""
    axes = AXES[:dims]
    return ["t", *(f"{m}_{a}" for m in (WRIST, *objects) for a in axes)]


def _format_number(value: float, decimals: int) -> str:
    if value != value:
        return ""
    text = f"{value:.{decimals}f}"
    if "." in text:
        text = text.rstrip("0").rstrip(".")
    return "0" if text == "-0" else text


def format_recording(
    rec: Recording, decimals: int = 6, objects: Sequence[str] | None = None
) -> str:
    """The CSV text of a recording (see ``docs/recordings.md``).

    Args:
        rec: the recording.
        decimals: digits after the point; trailing zeros are dropped.
        objects: object columns in order; defaults to all of the recording's.

    Returns:
        The CSV text, ``\\n`` line endings, ending with a newline.
    """
    if not 0 <= decimals <= 9:
        raise ValueError(f"decimals must be in [0, 9], got {decimals}")
    names = list(rec.objects) if objects is None else list(objects)
    for n in names:
        if n not in rec.objects:
            raise ValueError(f"{rec.name}: no marker for object {n!r}")
    table = np.column_stack([rec.t, rec.wrist, *(rec.objects[n] for n in names)])
    lines = [",".join(csv_header(names, rec.dims))]
    for row in table.tolist():
        lines.append(",".join(_format_number(v, decimals) for v in row))
    return "\n".join(lines) + "\n"


def atomic_write_bytes(path: Path, data: bytes) -> None:
    """Write ``data`` to ``path`` so that a reader, or a crash, sees the old file or the new one.

    The bytes go to a temporary file in the same folder (``.<name>.<random>.tmp``:
    hidden, and not ``*.csv``), flushed and fsynced, then renamed over ``path``
    (``os.replace``, atomic on POSIX); the folder is fsynced last, so that the
    rename itself survives a power cut.
    """
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        os.chmod(tmp, 0o644)  # mkstemp creates 0600; a data file is for everyone to read
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    fsync_folder(path.parent)


def fsync_folder(folder: Path) -> None:
    """fsync a folder, so that a rename or an unlink in it survives a power cut."""
    fd = os.open(folder, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def _atomic_write_text(path: Path, text: str) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    atomic_write_bytes(path, text.encode("utf-8"))


def write_recording(
    path: str | os.PathLike[str],
    rec: Recording,
    decimals: int = 6,
    objects: Sequence[str] | None = None,
) -> None:
    """Write a recording as CSV, atomically (temporary file, then rename).

    Args:
        path: destination file; parent folders are created.
        rec: the recording.
        decimals: digits after the point (6 = 1 µm; trailing zeros dropped).
        objects: object columns in order; defaults to all of the recording's.
    """
    _atomic_write_text(Path(path), format_recording(rec, decimals, objects))


def _parse_header(where: str, header: str, objects: Sequence[str] | None) -> tuple[int, list[str]]:
    cols = header.split(",")
    at = f"{where} line 1"
    if cols[0] != "t":
        raise ValueError(f"{at}: first column must be 't', got {cols[0]!r}")
    if len(set(cols)) != len(cols):
        raise ValueError(f"{at}: duplicate column names")
    markers: dict[str, list[str]] = {}
    for c in cols[1:]:
        marker, _, axis = c.rpartition("_")
        if not marker or axis not in AXES:
            raise ValueError(f"{at}: column {c!r} is not <marker>_x|y|z")
        markers.setdefault(marker, []).append(axis)
    if WRIST not in markers:
        raise ValueError(f"{at}: missing columns wrist_x, wrist_y")
    wrist_axes = set(markers[WRIST])
    dims = 3 if "z" in wrist_axes else 2
    expected = set(AXES[:dims])
    for marker, axes in markers.items():
        if set(axes) != expected:
            missing = sorted(expected - set(axes))
            if missing:
                raise ValueError(
                    f"{at}: missing columns {', '.join(f'{marker}_{a}' for a in missing)} "
                    f"(the wrist has {dims} dims)"
                )
            raise ValueError(
                f"{at}: marker {marker!r} has a z column but the wrist has {dims} dims"
            )
    found = [m for m in markers if m != WRIST]
    if objects is None:
        names = found
        for n in names:
            try:
                _check_marker_name(n, "object")
            except ValueError as exc:
                raise ValueError(f"{at}: {exc}") from None
    else:
        names = list(objects)
        absent = [n for n in names if n not in markers]
        if absent:
            cols_needed = ", ".join(f"{n}_{a}" for n in absent for a in AXES[:dims])
            raise ValueError(f"{at}: missing columns {cols_needed}")
        extra = [m for m in found if m not in names]
        if extra:
            raise ValueError(f"{at}: columns for unknown markers {extra}")
    return dims, cols


_NON_NUMERIC = re.compile(r"[^0-9eE+\-.,\n]")
_EMPTY_CELL = re.compile(r"(?m)(?:^|(?<=,))(?=,|$)")


def _fast_rows(lines: list[str], width: int) -> Array | None:
    """The table of a well-formed body in one C-speed pass, or None to check cell by cell."""
    if not all(lines):
        return None
    body = "\n".join(lines)
    if _NON_NUMERIC.search(body):
        return None
    try:
        table = np.loadtxt(
            io.StringIO(_EMPTY_CELL.sub("nan", body)),
            delimiter=",",
            comments=None,
            ndmin=2,
            dtype=np.float64,
        )
    except ValueError:
        return None
    if table.shape != (len(lines), width):
        return None
    return table


def _checked_rows(where: str, lines: list[str], cols: list[str]) -> Array:
    """The table, cell by cell; raises at the first defect with its line number."""
    width = len(cols)
    table = np.empty((len(lines), width))
    for i, line in enumerate(lines):
        lineno = i + 2
        cells = line.split(",")
        if len(cells) != width:
            raise ValueError(f"{where} line {lineno}: {len(cells)} cells, expected {width}")
        row = table[i]
        for j, cell in enumerate(cells):
            cell = cell.strip()
            if cell == "":
                row[j] = np.nan
                continue
            try:
                value = float(cell)
            except ValueError:
                raise ValueError(
                    f"{where} line {lineno}: non-numeric cell {cell!r} in column {cols[j]!r}"
                ) from None
            if not np.isfinite(value):
                raise ValueError(
                    f"{where} line {lineno}: non-finite cell {cell!r} in column {cols[j]!r} "
                    "(leave the cell empty for a missing marker)"
                )
            row[j] = value
    return table


def parse_recording(
    text: str,
    where: str,
    objects: Sequence[str] | None = None,
    *,
    action: str | None = None,
    object: str | None = None,
    name: str = "recording",
) -> Recording:
    """Parse the CSV text of a recording (see ``docs/recordings.md``).

    Args:
        text: the CSV text.
        where: the file name used in error messages.
        objects: objects whose columns are required (and the only ones allowed);
            None takes whatever object columns the header has.
        action: label to attach.
        object: label to attach.
        name: identifier to attach.

    Returns:
        The recording.

    Raises:
        ValueError: ``"<where> line <k>: ..."`` for any defect.
    """
    lines = text.split("\n")
    if lines and lines[-1] == "":
        lines.pop()
    lines = [ln[:-1] if ln.endswith("\r") else ln for ln in lines]
    if not lines:
        raise ValueError(f"{where} line 1: empty file, expected a header")
    dims, cols = _parse_header(where, lines[0], objects)
    if len(lines) < 2:
        raise ValueError(f"{where} line 2: no data rows")
    table = _fast_rows(lines[1:], len(cols))
    if table is None:
        table = _checked_rows(where, lines[1:], cols)
    time = table[:, 0]
    if np.isnan(time).any():
        raise ValueError(f"{where} line {int(np.argmax(np.isnan(time))) + 2}: empty time cell")
    increasing = np.diff(time) > 0
    if not increasing.all():
        k = int(np.argmin(increasing)) + 1
        raise ValueError(
            f"{where} line {k + 2}: time {time[k]:g} does not increase (previous {time[k - 1]:g})"
        )
    index = {c: j for j, c in enumerate(cols)}

    def marker(m: str) -> Array:
        a = table[:, [index[f"{m}_{ax}"] for ax in AXES[:dims]]]
        missing = np.isnan(a)
        partial = missing.any(axis=1) & ~missing.all(axis=1)
        if partial.any():
            k = int(np.argmax(partial))
            raise ValueError(
                f"{where} line {k + 2}: marker {m!r} is partly missing (all of its cells "
                "must be empty or none)"
            )
        return a

    wrist = marker(WRIST)
    names = [c[:-2] for c in cols[1:] if c.endswith("_x") and c[:-2] != WRIST]
    if objects is not None:
        names = list(objects)
    markers = {n: marker(n) for n in names}
    try:
        return Recording(table[:, 0], wrist, markers, action=action, object=object, name=name)
    except ValueError as exc:
        raise ValueError(f"{where}: {exc}") from None


def read_recording(
    path: str | os.PathLike[str],
    objects: Sequence[str] | None = None,
    *,
    action: str | None = None,
    object: str | None = None,
    name: str | None = None,
) -> Recording:
    """Read a recording CSV.

    Args:
        path: the CSV file.
        objects: objects whose columns are required (and the only ones
            allowed); None takes the object columns the header has.
        action: label to attach.
        object: label to attach.
        name: identifier; defaults to the file's stem.

    Returns:
        The recording.

    Raises:
        ValueError: the file is missing or malformed; the message names the
            file and the line.
    """
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise ValueError(f"{p}: no such file") from None
    except UnicodeDecodeError as exc:
        line = p.read_bytes()[: exc.start].count(b"\n") + 1
        raise ValueError(f"{p} line {line}: not UTF-8 text") from None
    return parse_recording(text, str(p), objects, action=action, object=object, name=name or p.stem)


# ---------------------------------------------------------------- manifest


_WS = re.compile(r"[ \t\n\r]*")


def _json_value_lines(text: str) -> dict[tuple[str | int, ...], int]:
    """Line number (1-based) of every value of a valid JSON document, by path."""
    decoder = json.JSONDecoder()
    newlines = [m.start() for m in re.finditer("\n", text)]
    lines: dict[tuple[str | int, ...], int] = {}

    def line_of(idx: int) -> int:
        return int(np.searchsorted(newlines, idx, side="left")) + 1

    def skip(idx: int) -> int:
        m = _WS.match(text, idx)
        return m.end() if m else idx

    def walk(idx: int, path: tuple[str | int, ...]) -> int:
        idx = skip(idx)
        lines[path] = line_of(idx)
        ch = text[idx]
        if ch == "{":
            idx = skip(idx + 1)
            if text[idx] == "}":
                return idx + 1
            while True:
                key, idx = json.decoder.scanstring(text, skip(idx) + 1)  # type: ignore[attr-defined]
                idx = skip(idx) + 1  # the ':'
                idx = skip(walk(idx, (*path, key)))
                if text[idx] == "}":
                    return idx + 1
                idx += 1  # the ','
        if ch == "[":
            idx = skip(idx + 1)
            if text[idx] == "]":
                return idx + 1
            k = 0
            while True:
                idx = skip(walk(idx, (*path, k)))
                k += 1
                if text[idx] == "]":
                    return idx + 1
                idx += 1
        _, end = decoder.raw_decode(text, idx)
        return end

    walk(0, ())
    return lines


@dataclass(frozen=True)
class _ManifestEntry:
    file: str
    action: str
    object: str
    split: str
    line: int


@dataclass(frozen=True)
class _Manifest:
    name: str
    rate_hz: float
    objects: tuple[str, ...]
    actions: tuple[str, ...]
    dims: int | None
    description: str
    generator: dict[str, Any] | None
    entries: tuple[_ManifestEntry, ...] = field(default=())


def _parse_manifest(text: str, where: str) -> _Manifest:
    try:
        doc = json.loads(text)
    except json.JSONDecodeError as exc:
        raise ValueError(f"{where} line {exc.lineno}: invalid JSON: {exc.msg}") from None
    lines = _json_value_lines(text)

    def fail(path: tuple[str | int, ...], message: str) -> ValueError:
        while path not in lines:
            path = path[:-1]
        return ValueError(f"{where} line {lines[path]}: {message}")

    if not isinstance(doc, dict):
        raise fail((), "the manifest must be a JSON object")
    unknown = sorted(set(doc) - _MANIFEST_KEYS)
    if unknown:
        raise fail((unknown[0],), f"unknown field {unknown[0]!r}")
    for key in ("name", "rate_hz", "objects", "actions", "recordings"):
        if key not in doc:
            raise fail((), f"missing field {key!r}")
    name = doc["name"]
    if not isinstance(name, str) or not name:
        raise fail(("name",), "'name' must be a non-empty string")
    rate = doc["rate_hz"]
    if isinstance(rate, bool) or not isinstance(rate, int | float) or not rate > 0:
        raise fail(("rate_hz",), f"'rate_hz' must be a positive number, got {rate!r}")
    names: dict[str, tuple[str, ...]] = {}
    for key, marker in (("objects", True), ("actions", False)):
        value = doc[key]
        if not isinstance(value, list) or not all(isinstance(v, str) for v in value):
            raise fail((key,), f"{key!r} must be a list of strings")
        try:
            _unique_names(value, key[:-1], marker=marker)
        except ValueError as exc:
            raise fail((key,), str(exc)) from None
        names[key] = tuple(value)
    dims = doc.get("dims")
    if dims is not None and (type(dims) is not int or dims not in (2, 3)):
        raise fail(("dims",), f"'dims' must be 2 or 3, got {dims!r}")
    description = doc.get("description", "")
    if not isinstance(description, str):
        raise fail(("description",), "'description' must be a string")
    generator = doc.get("generator")
    if generator is not None and not isinstance(generator, dict):
        raise fail(("generator",), "'generator' must be an object")
    recordings = doc["recordings"]
    if not isinstance(recordings, list):
        raise fail(("recordings",), "'recordings' must be a list")
    entries: list[_ManifestEntry] = []
    seen: set[str] = set()
    for i, entry in enumerate(recordings):
        path: tuple[str | int, ...] = ("recordings", i)
        if not isinstance(entry, dict):
            raise fail(path, f"recording {i} must be an object")
        extra = sorted(set(entry) - _ENTRY_KEYS)
        if extra:
            raise fail((*path, extra[0]), f"recording {i}: unknown field {extra[0]!r}")
        for key in ("file", "action", "object", "split"):
            if key not in entry:
                raise fail(path, f"recording {i}: missing field {key!r}")
            if not isinstance(entry[key], str):
                raise fail((*path, key), f"recording {i}: {key!r} must be a string")
        file = entry["file"]
        try:
            if not file.endswith(".csv"):
                raise ValueError(f"file {file!r} must end with '.csv'")
            _check_relative_name(file)
        except ValueError as exc:
            raise fail((*path, "file"), f"recording {i}: {exc}") from None
        if file in seen:
            raise fail((*path, "file"), f"recording {i}: file {file!r} is listed twice")
        seen.add(file)
        if entry["action"] not in names["actions"]:
            raise fail(
                (*path, "action"),
                f"recording {i}: unknown action {entry['action']!r} "
                f"(actions: {list(names['actions'])})",
            )
        if entry["object"] not in names["objects"]:
            raise fail(
                (*path, "object"),
                f"recording {i}: unknown object {entry['object']!r} "
                f"(objects: {list(names['objects'])})",
            )
        if entry["split"] not in SPLITS:
            raise fail(
                (*path, "split"),
                f"recording {i}: split must be one of {list(SPLITS)}, got {entry['split']!r}",
            )
        entries.append(
            _ManifestEntry(file, entry["action"], entry["object"], entry["split"], lines[path])
        )
    return _Manifest(
        name=name,
        rate_hz=float(rate),
        objects=names["objects"],
        actions=names["actions"],
        dims=dims,
        description=description,
        generator=generator,
        entries=tuple(entries),
    )


def read_dataset(folder: str | os.PathLike[str], splits: Sequence[str] | None = None) -> Dataset:
    """Read a data set folder (``manifest.json`` and the CSVs it lists).

    Args:
        folder: the data-set folder.
        splits: read only the recordings of these splits (e.g. ``("train",)``:
            the other files are not opened, nor need they exist); None reads all.

    Returns:
        The data set, recordings in manifest order.

    Raises:
        ValueError: anything is missing or malformed; the message names the
            file and the line. Nothing is returned in that case.
    """
    root = Path(folder)
    manifest_path = root / MANIFEST
    try:
        text = manifest_path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise ValueError(f"{manifest_path}: no such file") from None
    except UnicodeDecodeError:
        raise ValueError(f"{manifest_path} line 1: not UTF-8 text") from None
    m = _parse_manifest(text, str(manifest_path))
    if splits is not None:
        unknown = sorted(set(splits) - set(SPLITS))
        if unknown:
            raise ValueError(f"unknown split(s) {unknown}; splits are {list(SPLITS)}")
        m = replace(m, entries=tuple(e for e in m.entries if e.split in splits))
    for e in m.entries:
        if not (root / e.file).is_file():
            raise ValueError(
                f"{manifest_path} line {e.line}: recording file {e.file!r} does not exist"
            )
    dims = m.dims
    recordings: list[Recording] = []
    for e in m.entries:
        csv_path = root / e.file
        rec = read_recording(
            csv_path, m.objects, action=e.action, object=e.object, name=e.file[: -len(".csv")]
        )
        if dims is None:
            dims = rec.dims
        elif rec.dims != dims:
            source = "the manifest's 'dims'" if m.dims is not None else "the first recording"
            raise ValueError(
                f"{csv_path} line 1: {rec.dims}-D columns, but {source} says {dims}-D "
                f"(listed at {manifest_path} line {e.line})"
            )
        recordings.append(rec)
    if dims is None:
        dims = 3
    return Dataset(
        name=m.name,
        rate_hz=m.rate_hz,
        objects=m.objects,
        actions=m.actions,
        dims=dims,
        recordings=tuple(recordings),
        splits=tuple(e.split for e in m.entries),
        description=m.description,
        generator=m.generator,
    )


def _json_pretty(value: Any, indent: str = "") -> str:
    """JSON with objects indented and lists of scalars (or short objects) on one line."""
    inner = indent + "  "
    if isinstance(value, Mapping) and value:
        items = [f"{inner}{json.dumps(str(k))}: {_json_pretty(v, inner)}" for k, v in value.items()]
        return "{\n" + ",\n".join(items) + "\n" + indent + "}"
    if isinstance(value, list | tuple) and any(
        isinstance(v, Mapping | list | tuple) for v in value
    ):
        items = [inner + json.dumps(v, ensure_ascii=False) for v in value]
        return "[\n" + ",\n".join(items) + "\n" + indent + "]"
    return json.dumps(value, ensure_ascii=False)


def manifest_text(dataset: Dataset) -> str:
    """The ``manifest.json`` of a data set: fields indented, one recording a line."""
    doc: dict[str, Any] = {
        "name": dataset.name,
        "description": dataset.description,
        "rate_hz": dataset.rate_hz,
        "dims": dataset.dims,
        "objects": list(dataset.objects),
        "actions": list(dataset.actions),
    }
    if dataset.generator is not None:
        doc["generator"] = dataset.generator
    doc["recordings"] = [
        {"file": f"{rec.name}.csv", "action": rec.action, "object": rec.object, "split": s}
        for rec, s in zip(dataset.recordings, dataset.splits, strict=True)
    ]
    return _json_pretty(doc) + "\n"


def write_dataset(folder: str | os.PathLike[str], dataset: Dataset, decimals: int = 6) -> None:
    """Write a data set: every CSV (atomically), then ``manifest.json`` last.

    A reader therefore never sees a manifest listing a file that is not yet
    complete. Files in the folder that the manifest does not list are left alone.

    Args:
        folder: destination folder, created if needed.
        dataset: the data set.
        decimals: digits after the point in the CSVs.
    """
    root = Path(folder)
    for rec in dataset.recordings:
        write_recording(root / f"{rec.name}.csv", rec, decimals, dataset.objects)
    _atomic_write_text(root / MANIFEST, manifest_text(dataset))
