"""Tests of clp.lwpr_file: round trips, model sets, and refusal of damaged or foreign files."""

from __future__ import annotations

import json

import numpy as np
import pytest

from clp import lwpr_file
from clp.lwpr import LWPR, LWPRConfig
from clp.lwpr_file import load_lwpr, lwpr_from_arrays, lwpr_to_arrays, save_lwpr


@pytest.fixture(scope="module")
def data() -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(0)
    X = rng.uniform(-1, 1, (300, 3))
    return X, np.c_[np.sin(2 * X[:, 0]) + X[:, 1], X[:, 2] * X[:, 0]]


@pytest.fixture(scope="module")
def model(data) -> LWPR:
    X, Y = data
    m = LWPR(LWPRConfig(n_in=3, n_out=2, init_D=4.0, meta=True, norm_in=[1.0, 2.0, 0.5]))
    m.update_many(X, Y)
    return m


@pytest.fixture
def saved(model, tmp_path):
    path = tmp_path / "model.npz"
    save_lwpr(model, path)
    return path


def test_save_load_predicts_and_trains_bit_identically(model, data, saved):
    X, Y = data
    loaded = load_lwpr(saved)
    assert loaded.config == model.config and loaded.num_rfs == model.num_rfs
    for a, b in zip(loaded.predict_batch_conf(X), model.predict_batch_conf(X), strict=True):
        np.testing.assert_array_equal(a, b)
    reference = model.copy()
    np.testing.assert_array_equal(
        loaded.update_many(X[::-1], Y[::-1]), reference.update_many(X[::-1], Y[::-1])
    )
    np.testing.assert_array_equal(loaded.predict_batch(X), reference.predict_batch(X))


def test_several_models_share_one_set_of_arrays(model, data, tmp_path):
    X, Y = data
    other = LWPR(LWPRConfig(n_in=3, n_out=2, kernel="BiSquare"))
    other.update_many(X, -Y)
    arrays = lwpr_to_arrays(model, "reach/left/") | lwpr_to_arrays(other, "reach/right/")
    np.savez(tmp_path / "set.npz", **arrays)
    with np.load(tmp_path / "set.npz", allow_pickle=False) as archive:
        back = {k: archive[k] for k in archive.files}
    left, right = lwpr_from_arrays(back, "reach/left/"), lwpr_from_arrays(back, "reach/right/")
    np.testing.assert_array_equal(left.predict_batch(X), model.predict_batch(X))
    np.testing.assert_array_equal(right.predict_batch(X), other.predict_batch(X))
    with pytest.raises(ValueError, match="no LWPR model with prefix 'reach/'"):
        lwpr_from_arrays(back, "reach/")


def test_truncated_files_are_refused(saved, tmp_path):
    content = saved.read_bytes()
    for size in (0, 10, len(content) // 3, len(content) // 2, len(content) - 30, len(content) - 1):
        cut = tmp_path / f"cut{size}.npz"
        cut.write_bytes(content[:size])
        with pytest.raises(ValueError, match="not a readable LWPR file"):
            load_lwpr(cut)


def test_a_flipped_byte_is_refused_or_harmless(model, saved, tmp_path):
    content = bytearray(saved.read_bytes())
    expected = model.to_state()
    refused = 0
    for position in np.linspace(0, len(content) - 1, 60).astype(int):
        damaged = bytearray(content)
        damaged[position] ^= 0x10
        path = tmp_path / "flipped.npz"
        path.write_bytes(bytes(damaged))
        try:
            loaded = load_lwpr(path)
        except ValueError:
            refused += 1
            continue
        # only bytes outside the data (e.g. zip timestamps) may be flipped unnoticed
        state = loaded.to_state()
        assert all(np.array_equal(state[k], expected[k]) for k in expected)
    assert refused >= 50


def test_tampered_arrays_fail_the_checksum(model):
    arrays = lwpr_to_arrays(model)
    arrays["state.rf.beta"] = arrays["state.rf.beta"].copy()
    arrays["state.rf.beta"][0, 0, 0] += 1e-12
    with pytest.raises(ValueError, match="checksum mismatch"):
        lwpr_from_arrays(arrays)
    arrays = lwpr_to_arrays(model)
    del arrays["state.rf.U"]
    with pytest.raises(ValueError, match=r"arrays missing \(truncated\?\): rf.U"):
        lwpr_from_arrays(arrays)


def _rewrite_header(arrays: dict, **changes) -> dict:
    header = json.loads(arrays["header"].tobytes()) | changes
    raw = json.dumps(header, sort_keys=True).encode()
    state = {k[len("state.") :]: v for k, v in arrays.items() if k.startswith("state.")}
    checksum = lwpr_file._digest(raw, state).encode()
    return arrays | {
        "header": np.frombuffer(raw, np.uint8).copy(),
        "sha256": np.frombuffer(checksum, np.uint8).copy(),
    }


def test_other_versions_and_formats_are_refused(model, tmp_path):
    arrays = lwpr_to_arrays(model)
    with pytest.raises(
        ValueError, match=r"unsupported LWPR format version 2 \(this code reads version 1\)"
    ):
        lwpr_from_arrays(_rewrite_header(arrays, version=2))
    with pytest.raises(ValueError, match="not an LWPR model: format is 'gmr'"):
        lwpr_from_arrays(_rewrite_header(arrays, format="gmr"))
    config = model.config.to_params() | {"w_gen": 0.3}
    with pytest.raises(ValueError, match="header config does not match"):
        lwpr_from_arrays(_rewrite_header(arrays, config=config))
    path = tmp_path / "v2.npz"
    np.savez(path, **_rewrite_header(arrays, version=2))
    with pytest.raises(ValueError, match="unsupported LWPR format version 2"):
        load_lwpr(path)


def test_files_that_are_not_lwpr_archives_are_refused(tmp_path):
    text = tmp_path / "notes.npz"
    text.write_text("just some text, not a zip archive\n")
    with pytest.raises(ValueError, match="not a readable LWPR file"):
        load_lwpr(text)
    single = tmp_path / "array.npy"
    np.save(single, np.arange(5))
    with pytest.raises(ValueError, match=r"not an \.npz archive"):
        load_lwpr(single)
    other = tmp_path / "other.npz"
    np.savez(other, weights=np.ones(3))
    with pytest.raises(ValueError, match="no LWPR model with prefix ''"):
        load_lwpr(other)
    with pytest.raises(FileNotFoundError):
        load_lwpr(tmp_path / "missing.npz")


def test_a_failed_save_leaves_the_existing_file_intact(model, saved, monkeypatch):
    before = saved.read_bytes()

    def broken_savez(file, **arrays):
        file.write(b"partial")
        raise OSError("disk full")

    monkeypatch.setattr(np, "savez", broken_savez)
    with pytest.raises(OSError, match="disk full"):
        save_lwpr(model, saved)
    assert saved.read_bytes() == before
    assert [p.name for p in saved.parent.iterdir()] == [saved.name]
