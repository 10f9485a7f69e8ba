"""Model sets on disk: round trip, atomic replace, refusal of damaged sets."""

from __future__ import annotations

import json

import numpy as np
import pytest

from clp.model_io import load_model_set, model_set_exists, save_model_set
from clp.recognition import recognize


def test_round_trip_gives_identical_recognition(small_model_set, small_dataset, tmp_path):
    path = save_model_set(small_model_set, tmp_path / "models")
    assert model_set_exists(path)
    loaded = load_model_set(path)
    assert loaded.actions == small_model_set.actions
    assert loaded.primitive == small_model_set.primitive
    assert loaded.training == small_model_set.training
    rec = small_dataset.test()[0]
    objs = {o: rec.object_position(o) for o in loaded.objects}
    a = recognize(small_model_set, rec.t, rec.wrist, objs)
    b = recognize(loaded, rec.t, rec.wrist, objs)
    np.testing.assert_array_equal(a.errors, b.errors)


def test_saving_over_an_existing_set_replaces_it(small_model_set, tmp_path):
    path = tmp_path / "models"
    save_model_set(small_model_set, path)
    (path / "stale.txt").write_text("old")
    save_model_set(small_model_set, path)
    assert not (path / "stale.txt").exists()
    assert not list(tmp_path.glob(".models*"))


@pytest.fixture()
def saved(small_model_set, tmp_path):
    return save_model_set(small_model_set, tmp_path / "models")


def _edit_manifest(path, change):
    manifest = json.loads((path / "model_set.json").read_text())
    change(manifest)
    (path / "model_set.json").write_text(json.dumps(manifest))


def test_refuses_a_tampered_model_file(saved):
    file = saved / "L.lwpr.npz"
    data = bytearray(file.read_bytes())
    data[len(data) // 2] ^= 0xFF
    file.write_bytes(bytes(data))
    with pytest.raises(ValueError, match="checksum does not match"):
        load_model_set(saved)


def test_refuses_a_missing_model_file(saved):
    (saved / "R.lwpr.npz").unlink()
    with pytest.raises(ValueError, match=r"model file 'R\.lwpr\.npz' of action 'R' is missing"):
        load_model_set(saved)


def test_refuses_another_version(saved):
    _edit_manifest(saved, lambda m: m.update(version=99))
    with pytest.raises(ValueError, match="format version 99 is not supported"):
        load_model_set(saved)


def test_refuses_an_invalid_config_value(saved):
    _edit_manifest(saved, lambda m: m["primitive"].update(K=-1.0))
    with pytest.raises(ValueError, match="K must be > 0"):
        load_model_set(saved)


@pytest.mark.parametrize("name", ["velocity_weight", "support_weight"])
def test_refuses_a_negative_recognition_weight(saved, name):
    _edit_manifest(saved, lambda m: m.update({name: -0.5}))
    with pytest.raises(ValueError, match=f"{name} must be >= 0 or null, got -0.5"):
        load_model_set(saved)


def test_refuses_bad_json_and_missing_sets(saved, tmp_path):
    (saved / "model_set.json").write_text("{not json")
    with pytest.raises(ValueError, match="not valid JSON"):
        load_model_set(saved)
    with pytest.raises(ValueError, match="not a model set"):
        load_model_set(tmp_path / "nowhere")


def _rehash(saved, action):
    """Make the manifest agree with the file again, as someone with write access could."""
    import hashlib

    data = (saved / f"{action}.lwpr.npz").read_bytes()
    _edit_manifest(
        saved, lambda m: m["models"][action].update(sha256=hashlib.sha256(data).hexdigest())
    )


class _Trap:
    """Unpickling this creates a file: proof that a loader unpickled."""

    def __init__(self, path):
        self.path = path

    def __reduce__(self):
        import pathlib

        return (pathlib.Path.touch, (pathlib.Path(self.path),))


def test_a_pickle_in_a_model_file_is_refused_never_unpickled(saved, tmp_path):
    import zipfile

    trap = tmp_path / "unpickled"
    file = saved / "L.lwpr.npz"
    with zipfile.ZipFile(file, "a") as z:  # an object array among the real ones
        with z.open("evil.npy", "w") as f:
            np.lib.format.write_array(f, np.array([_Trap(trap)], dtype=object))
    _rehash(saved, "L")
    with pytest.raises(ValueError, match=r"not a readable LWPR file.*allow_pickle"):
        load_model_set(saved)
    assert not trap.exists()


def test_a_truncated_model_file_is_refused(saved):
    file = saved / "R.lwpr.npz"
    file.write_bytes(file.read_bytes()[: file.stat().st_size // 2])
    with pytest.raises(ValueError, match="checksum does not match"):
        load_model_set(saved)
    _rehash(saved, "R")  # even with a matching checksum
    with pytest.raises(ValueError, match="not a readable LWPR file"):
        load_model_set(saved)


def test_model_file_names_cannot_leave_the_folder(saved):
    _edit_manifest(saved, lambda m: m["models"]["L"].update(file="../L.lwpr.npz"))
    with pytest.raises(ValueError, match="is not a file name"):
        load_model_set(saved)
