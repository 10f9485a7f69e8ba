"""The recordings the game can replay: every data set under ``recordings/``, and uploads.

Only the manifests are read up front (names and labels, documented in
``docs/recordings.md``); a recording's CSV is read when it is played, with
:func:`clp.recordings.read_recording`. Uploaded recordings live in a
:class:`server.game.uploads.UploadStore`, listed under the data set ``uploads``.
The catalogue sees the store only as :class:`UploadedRecordings`, so the
dependency runs one way: ``uploads`` → ``catalogue``.
"""

from __future__ import annotations

import json
import logging
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Protocol

from clp.recordings import MANIFEST, Recording, format_label, parse_recording, read_recording

logger = logging.getLogger(__name__)

#: The data set name of uploaded recordings (keys ``uploads/<name>``).
UPLOADS = "uploads"


@dataclass(frozen=True)
class CatalogueEntry:
    """A labelled recording of a data set."""

    dataset: str
    """The data set's manifest name."""
    name: str
    """The CSV's path in its data set without ``.csv`` (e.g. ``test/R_LO_03``)."""
    split: str
    """``train`` or ``test``; ``upload`` for an uploaded recording."""
    action: str | None
    """None for an unlabelled upload."""
    object: str | None
    path: Path
    objects: tuple[str, ...] | None
    """The data set's objects (the CSV's object columns); None: the CSV's own."""

    @property
    def key(self) -> str:
        """``<dataset>/<name>``: unique across data sets."""
        return f"{self.dataset}/{self.name}"

    @property
    def label(self) -> str | None:
        """E.g. ``R(LO)``; None if unlabelled."""
        if self.action is None or self.object is None:
            return None
        return format_label(self.action, self.object)

    def read(self) -> Recording:
        """Read the CSV, labelled."""
        return read_recording(
            self.path, self.objects, action=self.action, object=self.object, name=self.name
        )


class UploadedRecordings(Protocol):
    """What the catalogue reads of an upload store (:class:`server.game.uploads.UploadStore`)."""

    def list(self) -> list[CatalogueEntry]:
        """Every stored recording, in name order."""
        ...

    def get(self, name: str) -> CatalogueEntry:
        """The recording ``name`` (without ``uploads/``); ValueError if unknown."""
        ...

    def __len__(self) -> int: ...


class Catalogue:
    """Every data set found under a folder (one level of nesting or the folder itself).

    With an upload store, its recordings are listed too, after the data sets',
    under the keys ``uploads/<name>``; they are read from the store on every
    call, so an upload is replayable at once.
    """

    def __init__(self, root: Path, uploads: UploadedRecordings | None = None) -> None:
        self.root = Path(root)
        self.uploads = uploads
        self.entries: dict[str, CatalogueEntry] = {}
        manifests = [self.root / MANIFEST] if (self.root / MANIFEST).is_file() else []
        if self.root.is_dir():
            manifests += sorted(self.root.glob(f"*/{MANIFEST}"))
        for manifest in manifests:
            try:
                self._add(manifest)
            except (OSError, ValueError, KeyError, TypeError) as exc:
                logger.warning("skipping data set %s: %s", manifest.parent, exc)

    def _add(self, manifest: Path) -> None:
        doc = json.loads(manifest.read_text(encoding="utf-8"))
        objects = tuple(doc["objects"])
        for entry in doc["recordings"]:
            file = entry["file"]
            e = CatalogueEntry(
                dataset=str(doc["name"]),
                name=file[: -len(".csv")] if file.endswith(".csv") else file,
                split=entry["split"],
                action=entry["action"],
                object=entry["object"],
                path=manifest.parent / file,
                objects=objects,
            )
            self.entries[e.key] = e

    def ordered(self) -> list[CatalogueEntry]:
        """Test recordings first, then training ones, each in manifest order; then uploads."""
        es = list(self.entries.values())
        uploaded = [] if self.uploads is None else self.uploads.list()
        return (
            [e for e in es if e.split == "test"] + [e for e in es if e.split != "test"] + uploaded
        )

    def get(self, key: str) -> CatalogueEntry:
        """The entry ``<dataset>/<name>``; ValueError if unknown."""
        if self.uploads is not None and key.startswith(f"{UPLOADS}/"):
            return self.uploads.get(key[len(UPLOADS) + 1 :])
        try:
            return self.entries[key]
        except KeyError:
            raise ValueError(f"unknown recording {key!r}") from None

    def __len__(self) -> int:
        return len(self.entries) + (0 if self.uploads is None else len(self.uploads))


def parse_uploaded(content: bytes, filename: str) -> Recording:
    """A recording uploaded in the recording format (CSV text); labels from its name.

    A file named like the protocol's (``R_LO_03.csv``) is labelled R(LO);
    otherwise it is unlabelled and the game scores it by where the hand stops.
    """
    try:
        text = content.decode("utf-8")
    except UnicodeDecodeError:
        raise ValueError(f"{filename}: not UTF-8 text") from None
    rec = parse_recording(text, filename, name=Path(filename).stem or "upload")
    action, obj = label_from_name(Path(filename).stem)
    if action is not None:
        rec = replace(rec, action=action, object=obj)
    return rec


def label_from_name(stem: str) -> tuple[str | None, str | None]:
    """(action, object) from a protocol-style file name ``<A>_<OBJ>_...``, else (None, None)."""
    match stem.split("_"):
        case [("L" | "R" | "T" | "B") as action, ("LO" | "RO") as obj, *_]:
            return action, obj
    return None, None
