"""Saving and loading LWPR models without pickle (format "clp-lwpr", version 1).

A model is a set of named numpy arrays under a key prefix (see ``docs/lwpr-format.md``):

* ``<prefix>header``: UTF-8 JSON as a uint8 array: ``{"format": "clp-lwpr", "version": 1,
  "config": {...}, "arrays": {name: [dtype, shape], ...}}``, the config in params.json form;
* ``<prefix>state.<name>``: the arrays of :meth:`clp.lwpr.LWPR.to_state`, plain float64 /
  int64;
* ``<prefix>sha256``: the hex SHA-256 (as uint8) of the header bytes and every listed array
  (name, dtype, shape and bytes, in name order).

A file holds one model with the empty prefix, written by :func:`save_lwpr` as an ``.npz``
archive (numpy, read back with ``allow_pickle=False``); :func:`lwpr_to_arrays` and
:func:`lwpr_from_arrays` embed models under other prefixes, so that one archive can hold a
set of models. Loading refuses, with a ValueError naming the problem, anything that is not
such an archive, is truncated, has another format or version, or fails the checksum.
"""

from __future__ import annotations

import hashlib
import json
import os
import tempfile
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from clp.lwpr import LWPR, LWPRConfig

FORMAT = "clp-lwpr"
VERSION = 1
_HEADER = "header"
_STATE = "state."
_CHECKSUM = "sha256"


def _digest(header: bytes, arrays: Mapping[str, NDArray]) -> str:
    h = hashlib.sha256()
    h.update(len(header).to_bytes(8, "little"))
    h.update(header)
    for name in sorted(arrays):
        a = np.ascontiguousarray(arrays[name])
        meta = json.dumps([name, a.dtype.str, list(a.shape)]).encode()
        h.update(len(meta).to_bytes(8, "little"))
        h.update(meta)
        h.update(a.tobytes())
    return h.hexdigest()


def _text(s: str) -> NDArray[np.uint8]:
    return np.frombuffer(s.encode(), dtype=np.uint8).copy()


def lwpr_to_arrays(model: LWPR, prefix: str = "") -> dict[str, NDArray]:
    """The model as named arrays under ``prefix`` (header, state arrays, checksum)."""
    state = model.to_state()
    header = {
        "format": FORMAT,
        "version": VERSION,
        "config": model.config.to_params(),
        "arrays": {name: [a.dtype.str, list(a.shape)] for name, a in sorted(state.items())},
    }
    header_bytes = json.dumps(header, sort_keys=True).encode()
    out: dict[str, NDArray] = {prefix + _HEADER: np.frombuffer(header_bytes, np.uint8).copy()}
    for name, a in state.items():
        out[prefix + _STATE + name] = a
    out[prefix + _CHECKSUM] = _text(_digest(header_bytes, state))
    return out


def lwpr_from_arrays(arrays: Mapping[str, NDArray], prefix: str = "") -> LWPR:
    """The model stored under ``prefix`` by :func:`lwpr_to_arrays`; ValueError if it is bad."""
    key = prefix + _HEADER
    if key not in arrays:
        raise ValueError(f"no LWPR model with prefix {prefix!r}: {key!r} is missing")
    raw = np.asarray(arrays[key])
    if raw.dtype != np.uint8 or raw.ndim != 1:
        raise ValueError(f"LWPR header {key!r} is {raw.dtype} {raw.shape}, expected uint8 text")
    header_bytes = raw.tobytes()
    try:
        header = json.loads(header_bytes.decode())
    except (UnicodeDecodeError, json.JSONDecodeError):
        raise ValueError(f"LWPR header {key!r} is not valid JSON") from None
    if not isinstance(header, dict) or header.get("format") != FORMAT:
        found = header.get("format") if isinstance(header, dict) else None
        raise ValueError(f"not an LWPR model: format is {found!r}, expected {FORMAT!r}")
    if header.get("version") != VERSION:
        raise ValueError(
            f"unsupported LWPR format version {header.get('version')!r} "
            f"(this code reads version {VERSION})"
        )
    listed = header.get("arrays")
    if not isinstance(listed, dict) or not isinstance(header.get("config"), dict):
        raise ValueError("LWPR header lacks its 'arrays' or 'config' entry")
    missing = [name for name in listed if prefix + _STATE + name not in arrays]
    if missing:
        raise ValueError(f"LWPR arrays missing (truncated?): {', '.join(sorted(missing))}")
    state = {name: np.asarray(arrays[prefix + _STATE + name]) for name in listed}
    checksum_key = prefix + _CHECKSUM
    if checksum_key not in arrays:
        raise ValueError(f"LWPR checksum {checksum_key!r} is missing")
    stored = np.asarray(arrays[checksum_key])
    if stored.dtype != np.uint8 or stored.tobytes().decode(errors="replace") != _digest(
        header_bytes, state
    ):
        raise ValueError("LWPR checksum mismatch: the model data was modified or corrupted")
    model = LWPR.from_state(state)
    if model.config != LWPRConfig.from_params(header["config"]):
        raise ValueError("LWPR header config does not match the stored state")
    return model


def save_lwpr(model: LWPR, path: str | os.PathLike[str]) -> None:
    """Write the model to ``path`` as an .npz archive, atomically (temp file, then rename)."""
    path = Path(path)
    arrays: dict[str, Any] = lwpr_to_arrays(model)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as f:
            np.savez(f, **arrays)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def load_lwpr(path: str | os.PathLike[str]) -> LWPR:
    """Read a model written by :func:`save_lwpr`; ValueError if the file is not a valid one."""
    name = repr(os.fspath(path))
    try:
        archive = np.load(path, allow_pickle=False)
        if not isinstance(archive, np.lib.npyio.NpzFile):
            raise ValueError("it holds a single array, not an .npz archive")
        with archive:
            arrays = {key: archive[key] for key in archive.files}
    except (FileNotFoundError, IsADirectoryError, PermissionError):
        raise
    except Exception as exc:  # zipfile, zlib, numpy and struct errors of a damaged file
        raise ValueError(f"{name} is not a readable LWPR file: {exc}") from None
    return lwpr_from_arrays(arrays)
