"""Recordings uploaded through the page or ``POST /api/recordings``, kept on disk.

An :class:`UploadStore` is one folder of recording CSVs (``settings.uploads_dir``)
that survive a restart. Every upload is checked before anything is written:
its size, its name, its CSV (``clp.recordings.parse_recording``), its number of
rows and its duration; what is stored is the canonical CSV of the parsed
recording (``format_recording``), so every stored file reads back.

Writes are atomic (:func:`write_atomic`): a crash or a kill in the middle of a
write leaves the stored files as they were and at most a hidden temporary
file, which listings ignore and the next start-up deletes.
"""

from __future__ import annotations

import logging
import os
import re
import threading
from pathlib import Path

import numpy as np

from clp.recordings import Recording, atomic_write_bytes, format_recording, fsync_folder
from server.game.catalogue import UPLOADS, CatalogueEntry, label_from_name, parse_uploaded

logger = logging.getLogger(__name__)

#: Split of every uploaded recording in the catalogue (``GET /api/recordings?split=upload``).
UPLOAD_SPLIT = "upload"
#: Suffix of the temporary files of :func:`write_atomic` (their names also start with '.').
#: Must match :func:`clp.recordings.atomic_write_bytes`.
TEMP_SUFFIX = ".tmp"

_NAME = re.compile(r"[A-Za-z0-9_-]{1,64}")
_WINDOWS_DEVICES = frozenset(
    {
        "CON",
        "PRN",
        "AUX",
        "NUL",
        *(f"COM{i}" for i in range(1, 10)),
        *(f"LPT{i}" for i in range(1, 10)),
    }
)


class UploadTooLarge(ValueError):
    """The upload is larger than the store's byte limit (HTTP 413)."""


class UploadConflict(ValueError):
    """A recording of that name is already stored (HTTP 409)."""


class UploadsFull(ValueError):
    """The store already holds its maximum number of recordings (HTTP 507)."""


def upload_name(filename: str) -> str:
    """The name an uploaded file is stored under: ``filename`` without ``.csv``.

    Names are rejected, never rewritten: the name (after removing one ``.csv``
    suffix, any case) must be 1 to 64 letters, digits, ``_`` or ``-``. That
    excludes every path (``../x``, ``/etc/passwd``, ``a/b``, ``a\\b``, ``..``,
    ``C:x``), NUL and other control characters, dots (so no hidden or temporary
    file) and, for good measure, Windows device names (``CON``, ``NUL``, ...).

    Raises:
        ValueError: the name breaks the rule; the message states it.
    """
    stem = filename[:-4] if filename.lower().endswith(".csv") else filename
    if not _NAME.fullmatch(stem) or stem.upper() in _WINDOWS_DEVICES:
        shown = filename if len(filename) <= 80 else filename[:77] + "..."
        raise ValueError(
            f"name {shown!r} must be 1 to 64 letters, digits, '_' or '-' "
            "(optionally followed by '.csv'), and not a Windows device name"
        )
    return stem


class UploadReader:
    """The limits of one upload checked as its bytes arrive, so that reading stops at the
    first violation: more than ``max_bytes`` bytes (:class:`UploadTooLarge`) or more than
    ``max_rows`` data rows (ValueError; a row is counted when its line ends). Nothing is
    parsed here: counting line ends costs a pass over the bytes, parsing 40 times that.
    """

    def __init__(self, filename: str, max_bytes: int, max_rows: int) -> None:
        self.name = upload_name(filename)
        self.max_bytes = max_bytes
        self.max_rows = max_rows
        self.size = 0
        self._line_ends = 0
        self._chunks: list[bytes] = []

    def feed(self, chunk: bytes) -> None:
        """Take the next chunk of the body; raise at the first limit it passes."""
        self.size += len(chunk)
        if self.size > self.max_bytes:
            raise UploadTooLarge(
                f"the recording has more than the limit of {self.max_bytes} bytes "
                f"(reading stopped at {self.size} bytes)"
            )
        self._line_ends += chunk.count(b"\n")
        rows = self._line_ends - 1  # the first line is the header
        if rows > self.max_rows:
            raise ValueError(
                f"{self.name}.csv: {rows} rows, more than the limit of {self.max_rows} "
                "(reading stopped there)"
            )
        self._chunks.append(chunk)

    def content(self) -> bytes:
        """The bytes read, once the body is complete."""
        return b"".join(self._chunks)


def check_values(rec: Recording, where: str, max_coordinate: float, max_time: float) -> None:
    """The rules the JSON routes apply to a trajectory, for an uploaded recording: 3-D,
    the wrist seen at least once, time stamps within ±``max_time`` s and every seen
    coordinate finite and within ±``max_coordinate`` m. ValueError naming the line."""
    if rec.wrist.shape[1] != 3:
        raise ValueError(
            f"{where}: a {rec.wrist.shape[1]}-D recording; the game needs x, y and z "
            "of every marker"
        )
    if np.isnan(rec.wrist).all():
        raise ValueError(f"{where}: the wrist is never seen (every wrist cell is empty)")
    if not np.all(np.abs(rec.t) <= max_time):
        k = int(np.argmax(~(np.abs(rec.t) <= max_time)))
        raise ValueError(f"{where} line {k + 2}: time {rec.t[k]:g} is not within ±{max_time:g} s")
    for marker, a in {"wrist": rec.wrist, **rec.objects}.items():
        bad = ~np.isnan(a) & ~(np.abs(a) <= max_coordinate)
        if bad.any():
            k = int(np.argmax(bad.any(axis=1)))
            value = a[k][bad[k]][0]
            raise ValueError(
                f"{where} line {k + 2}: {marker} coordinate {value:g} is not a finite "
                f"number within ±{max_coordinate:g} m"
            )


#: The store's writer: temporary file, fsync, rename, fsync of the folder.
write_atomic = atomic_write_bytes


class UploadStore:
    """A folder of uploaded recordings, with the limits every upload must meet.

    A name is stored once: saving a second recording under a stored name is
    refused (:class:`UploadConflict`) rather than overwriting it or inventing
    another name, so a key ``uploads/<name>`` always means the same recording.
    Uploads are labelled from their name, as the data sets' files are
    (``R_LO_01.csv`` is R(LO)); other names are unlabelled.

    Args:
        folder: where the CSVs are kept; created by the first save.
        max_bytes: largest upload (bytes, before parsing).
        max_rows: most samples (data rows) of a recording.
        max_duration_s: longest time span t[-1] − t[0] of a recording (s).
        max_files: most recordings stored; a save beyond it is refused.
        max_coordinate: largest |coordinate| of a marker (m), as the JSON routes allow.
        max_time: largest |time stamp| (s), as the JSON routes allow.
    """

    def __init__(
        self,
        folder: str | os.PathLike[str],
        max_bytes: int = 1024 * 1024,
        max_rows: int = 6_000,
        max_duration_s: float = 60.0,
        max_files: int = 200,
        max_coordinate: float = 100.0,
        max_time: float = 1e10,
    ) -> None:
        self.folder = Path(folder)
        self.max_bytes = max_bytes
        self.max_rows = max_rows
        self.max_duration_s = max_duration_s
        self.max_files = max_files
        self.max_coordinate = max_coordinate
        self.max_time = max_time
        self._lock = threading.Lock()  # one check-then-write at a time: name clash and count
        self._remove_stale_temp_files()

    def _remove_stale_temp_files(self) -> None:
        """Delete the temporary files a killed writer left (nothing else is a ``.*.tmp``)."""
        if not self.folder.is_dir():
            return
        for p in sorted(self.folder.iterdir()):
            if p.name.startswith(".") and p.name.endswith(TEMP_SUFFIX) and p.is_file():
                logger.warning("removing %s, left by an interrupted upload", p)
                p.unlink(missing_ok=True)

    def _paths(self) -> list[Path]:
        try:
            files = sorted(self.folder.iterdir())
        except FileNotFoundError:
            return []
        return [p for p in files if p.suffix == ".csv" and _NAME.fullmatch(p.stem) and p.is_file()]

    def _entry(self, path: Path) -> CatalogueEntry:
        action, obj = label_from_name(path.stem)
        return CatalogueEntry(
            dataset=UPLOADS,
            name=path.stem,
            split=UPLOAD_SPLIT,
            action=action,
            object=obj,
            path=path,
            objects=None,
        )

    def save(self, filename: str, content: bytes) -> CatalogueEntry:
        """Check an uploaded file and store it; nothing is written unless every check passes.

        Args:
            filename: the uploaded file's name (see :func:`upload_name`).
            content: the file's bytes, a recording CSV (``docs/recordings.md``).

        Returns:
            The stored recording's catalogue entry (key ``uploads/<name>``).

        Raises:
            UploadTooLarge: more than ``max_bytes``.
            ValueError: a bad name, not UTF-8, a malformed CSV (the message
                names the line), more than ``max_rows`` rows, longer than
                ``max_duration_s``, or values the JSON routes refuse
                (:func:`check_values`).
            UploadConflict: a recording of that name is stored.
            UploadsFull: ``max_files`` recordings are stored.
        """
        if len(content) > self.max_bytes:
            raise UploadTooLarge(
                f"the recording has {len(content)} bytes, more than the limit of "
                f"{self.max_bytes} bytes"
            )
        name = upload_name(filename)
        UploadReader(filename, self.max_bytes, self.max_rows).feed(content)  # before parsing
        rec = parse_uploaded(content, f"{name}.csv")
        if rec.n_samples > self.max_rows:
            raise ValueError(
                f"{name}.csv: {rec.n_samples} rows, more than the limit of {self.max_rows}"
            )
        if rec.duration > self.max_duration_s:
            raise ValueError(
                f"{name}.csv: lasts {rec.duration:g} s, longer than the limit of "
                f"{self.max_duration_s:g} s"
            )
        check_values(rec, f"{name}.csv", self.max_coordinate, self.max_time)
        data = format_recording(rec).encode("utf-8")
        path = self.folder / f"{name}.csv"
        with self._lock:
            if path.exists():
                raise UploadConflict(
                    f"a recording named {name!r} is already stored; upload it under another name"
                )
            if len(self._paths()) >= self.max_files:
                raise UploadsFull(
                    f"the server already stores {self.max_files} uploaded recordings, its limit"
                )
            self.folder.mkdir(parents=True, exist_ok=True)
            write_atomic(path, data)
        logger.info("stored upload %s (%d samples)", path, rec.n_samples)
        return self._entry(path)

    def list(self) -> list[CatalogueEntry]:
        """The stored recordings, by name (complete ``*.csv`` files only)."""
        return [self._entry(p) for p in self._paths()]

    def get(self, name: str) -> CatalogueEntry:
        """The stored recording ``name``; ValueError if there is none."""
        path = self.folder / f"{name}.csv"
        if not _NAME.fullmatch(name) or not path.is_file():
            raise ValueError(f"unknown recording {f'{UPLOADS}/{name}'!r}")
        return self._entry(path)

    def delete(self, name: str) -> None:
        """Remove the stored recording ``name`` (its name is free again); ValueError if
        there is none. A replay already playing it keeps its copy in memory.

        The folder is fsynced after the unlink, so that a crash right after does not
        bring the file back.
        """
        with self._lock:
            path = self.get(name).path
            path.unlink()
            fsync_folder(self.folder)
        logger.info("deleted upload %s", path)

    def read(self, name: str) -> Recording:
        """The stored recording ``name``, labelled from its name."""
        return self.get(name).read()

    def __len__(self) -> int:
        return len(self._paths())
