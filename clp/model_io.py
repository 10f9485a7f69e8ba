"""Model sets on disk: a folder with ``model_set.json`` and one LWPR file per action.

Layout (format ``clp-model-set``, version 1; documented in docs/models.md)::

    MODEL_DIR/
      model_set.json     configs, actions, objects, goal offsets, training facts,
                         and the SHA-256 of every LWPR file
      <ACTION>.lwpr.npz  the action's forcing term (see docs/lwpr-format.md)

No pickle anywhere. Loading checks the format name, the version, every field
and every checksum, and refuses a damaged set with a ValueError naming the
problem. Saving writes into a temporary folder next to the target and swaps
it in, so an existing model set is never left half-written.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import os
import shutil
import tempfile
from pathlib import Path
from typing import Any

import numpy as np

from clp.learning import ActionModel, ModelSet, TrainingConfig
from clp.lwpr_file import load_lwpr, save_lwpr
from clp.preprocess import SmoothingConfig
from clp.primitive import PrimitiveConfig

FORMAT = "clp-model-set"
VERSION = 1
MANIFEST = "model_set.json"


def _sha256(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def _config_from_dict(cls: type, data: Any, where: str) -> Any:
    if not isinstance(data, dict):
        raise ValueError(f"{where}: expected an object, got {type(data).__name__}")
    names = {f.name for f in dataclasses.fields(cls)}
    unknown = set(data) - names
    if unknown:
        raise ValueError(f"{where}: unknown fields {sorted(unknown)}")
    kwargs = dict(data)
    if cls is TrainingConfig:
        kwargs["primitive"] = _config_from_dict(
            PrimitiveConfig, data.get("primitive", {}), f"{where}.primitive"
        )
        kwargs["smoothing"] = _config_from_dict(
            SmoothingConfig, data.get("smoothing", {}), f"{where}.smoothing"
        )
    try:
        return cls(**kwargs)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{where}: {exc}") from None


def save_model_set(model_set: ModelSet, folder: str | os.PathLike) -> Path:
    """Write a model set to ``folder`` (replaced atomically if it exists).

    Returns:
        The folder's path.
    """
    folder = Path(folder)
    folder.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{folder.name}.", dir=folder.parent))
    try:
        actions = {}
        for name in model_set.actions:
            model = model_set.models[name]
            file = f"{name}.lwpr.npz"
            save_lwpr(model.forcing_model, tmp / file)
            actions[name] = {
                "file": file,
                "sha256": _sha256(tmp / file),
                "goal_offset": [float(v) for v in model.goal_offset],
                "n_demonstrations": model.n_demonstrations,
                "mean_duration": model.mean_duration,
                "epochs": model.epochs,
                "validation_nmse": model.validation_nmse,
            }
        manifest = {
            "format": FORMAT,
            "version": VERSION,
            "dataset": model_set.dataset_name,
            "dims": model_set.dims,
            "actions": list(model_set.actions),
            "objects": list(model_set.objects),
            "onset_speed": model_set.onset_speed,
            "online_onset_speed": model_set.online_onset_speed,
            "error_time_constant": model_set.error_time_constant,
            "error_path_constant": model_set.error_path_constant,
            "velocity_weight": model_set.velocity_weight,
            "support_weight": model_set.support_weight,
            "time_scale": model_set.time_scale,
            "tuning": model_set.tuning,
            "primitive": dataclasses.asdict(model_set.primitive),
            "smoothing": dataclasses.asdict(model_set.smoothing),
            "training": dataclasses.asdict(model_set.training),
            "models": actions,
        }
        (tmp / MANIFEST).write_text(json.dumps(manifest, indent=2) + "\n")
        backup = None
        if folder.exists():
            backup = folder.with_name(f".{folder.name}.old")
            if backup.exists():
                shutil.rmtree(backup)
            folder.rename(backup)
        tmp.rename(folder)
        if backup is not None:
            shutil.rmtree(backup)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return folder


def model_set_exists(folder: str | os.PathLike) -> bool:
    """True if ``folder`` holds a model set manifest (not checked further)."""
    return (Path(folder) / MANIFEST).is_file()


def load_model_set(folder: str | os.PathLike) -> ModelSet:
    """Read and verify a model set written by :func:`save_model_set`.

    Raises:
        ValueError: on a missing, damaged, tampered or wrong-version model set.
    """
    folder = Path(folder)
    path = folder / MANIFEST
    if not path.is_file():
        raise ValueError(f"{folder}: no {MANIFEST} (not a model set; run `clp train` first)")
    try:
        manifest = json.loads(path.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise ValueError(f"{path}: not valid JSON ({exc})") from None
    if not isinstance(manifest, dict) or manifest.get("format") != FORMAT:
        raise ValueError(f"{path}: not a {FORMAT} manifest")
    if manifest.get("version") != VERSION:
        raise ValueError(
            f"{path}: format version {manifest.get('version')!r} is not supported "
            f"(this program reads version {VERSION})"
        )
    try:
        actions = tuple(str(a) for a in manifest["actions"])
        objects = tuple(str(o) for o in manifest["objects"])
        dims = int(manifest["dims"])
        onset_speed = float(manifest["onset_speed"])
        entries = manifest["models"]
        # Absent, null or (in files written before they were optional) 0: not chosen.
        constants = {
            name: None if not manifest.get(name) else float(manifest[name])
            for name in ("error_time_constant", "error_path_constant", "online_onset_speed")
        }
        time_scale = float(manifest.get("time_scale", 1.0))
        weights = {
            name: None if manifest.get(name) is None else float(manifest[name])
            for name in ("velocity_weight", "support_weight")
        }
    except (KeyError, TypeError, ValueError) as exc:
        raise ValueError(f"{path}: missing or bad field ({exc})") from None
    if not (np.isfinite(time_scale) and time_scale > 0):
        raise ValueError(f"{path}: time_scale must be > 0, got {time_scale}")
    for name, value in constants.items():
        if value is not None and not (np.isfinite(value) and value > 0):
            raise ValueError(f"{path}: {name} must be > 0 or null, got {value}")
    for name, value in weights.items():
        if value is not None and not (np.isfinite(value) and value >= 0):
            raise ValueError(f"{path}: {name} must be >= 0 or null, got {value}")
    tuning = manifest.get("tuning")
    if tuning is not None and not isinstance(tuning, dict):
        raise ValueError(f"{path}: tuning must be an object or null")
    primitive = _config_from_dict(PrimitiveConfig, manifest.get("primitive"), f"{path}: primitive")
    smoothing = _config_from_dict(SmoothingConfig, manifest.get("smoothing"), f"{path}: smoothing")
    training = _config_from_dict(TrainingConfig, manifest.get("training"), f"{path}: training")
    models = {}
    for name in actions:
        entry = entries.get(name) if isinstance(entries, dict) else None
        if not isinstance(entry, dict):
            raise ValueError(f"{path}: no model entry for action {name!r}")
        file_name = str(entry.get("file", ""))
        if Path(file_name).name != file_name or file_name in ("", ".", ".."):
            raise ValueError(f"{path}: model file {file_name!r} of {name!r} is not a file name")
        file = folder / file_name
        if not file.is_file():
            raise ValueError(f"{path}: model file {file.name!r} of action {name!r} is missing")
        if _sha256(file) != entry.get("sha256"):
            raise ValueError(f"{file}: checksum does not match {MANIFEST} (file changed)")
        lwpr = load_lwpr(file)
        offset = np.asarray(entry.get("goal_offset"), dtype=float)
        if offset.shape != (dims,):
            raise ValueError(f"{path}: goal_offset of {name!r} has shape {offset.shape}")
        if lwpr.config.n_in != 2 * dims or lwpr.config.n_out != dims:
            raise ValueError(f"{file}: model dimensions do not match dims={dims}")
        models[name] = ActionModel(
            name=name,
            forcing_model=lwpr,
            goal_offset=offset,
            n_demonstrations=int(entry["n_demonstrations"]),
            mean_duration=float(entry["mean_duration"]),
            epochs=int(entry["epochs"]),
            validation_nmse=float(entry["validation_nmse"]),
        )
    return ModelSet(
        actions=actions,
        objects=objects,
        dims=dims,
        models=models,
        primitive=primitive,
        smoothing=smoothing,
        onset_speed=onset_speed,
        training=training,
        dataset_name=str(manifest.get("dataset", "")),
        online_onset_speed=constants["online_onset_speed"],
        error_time_constant=constants["error_time_constant"],
        error_path_constant=constants["error_path_constant"],
        velocity_weight=weights["velocity_weight"],
        support_weight=weights["support_weight"],
        time_scale=time_scale,
        tuning=tuning,
    )
