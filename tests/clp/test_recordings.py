"""Tests of the recording format: round trips, rejections, atomic writes."""

from __future__ import annotations

import dataclasses
import json
import os
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from clp import recordings
from clp.recordings import (
    Dataset,
    Recording,
    format_recording,
    manifest_text,
    read_dataset,
    read_recording,
    write_dataset,
    write_recording,
)

#: Writing rounds to 6 decimals: values read back are within half a unit of it.
ROUND_TRIP_ATOL = 5.1e-7


def assert_recordings_close(a: Recording, b: Recording, atol: float = ROUND_TRIP_ATOL) -> None:
    """Same labels, same markers, same values (NaN where NaN) within ``atol``."""
    assert (a.action, a.object, a.name) == (b.action, b.object, b.name)
    np.testing.assert_allclose(a.t, b.t, rtol=0, atol=atol)
    np.testing.assert_allclose(a.wrist, b.wrist, rtol=0, atol=atol)
    assert list(a.objects) == list(b.objects)
    for key in a.objects:
        np.testing.assert_allclose(a.objects[key], b.objects[key], rtol=0, atol=atol)


def make_recording(
    rng: np.random.Generator,
    n: int = 30,
    dims: int = 3,
    objects: tuple[str, ...] = ("LO", "RO"),
    missing: tuple[int, ...] = (3, 4, 10),
    **labels: str,
) -> Recording:
    t = 0.5 + np.arange(n) / 100.0
    wrist = rng.uniform(-0.6, 0.6, (n, dims))
    wrist[list(missing)] = np.nan
    markers = {
        name: rng.normal(0.0, 0.2, dims) + rng.normal(0, 0.001, (n, dims)) for name in objects
    }
    if objects:
        markers[objects[0]][[0, n - 1]] = np.nan
    return Recording(t, wrist, markers, **labels)


def make_dataset(rng: np.random.Generator, dims: int = 3) -> Dataset:
    recs, splits = [], []
    for i, (action, obj, split) in enumerate(
        [("R", "LO", "train"), ("L", "RO", "train"), ("T", "LO", "test"), ("B", "RO", "test")]
    ):
        recs.append(
            make_recording(
                rng, n=20 + i, dims=dims, action=action, object=obj, name=f"{split}/{action}_{obj}"
            )
        )
        splits.append(split)
    return Dataset(
        name="tiny",
        rate_hz=100.0,
        objects=("LO", "RO"),
        actions=("L", "R", "T", "B"),
        dims=dims,
        recordings=tuple(recs),
        splits=tuple(splits),
        description="four recordings",
        generator={"module": "tests", "seed": 3},
    )


# ---------------------------------------------------------------- in memory


def test_recording_arrays_are_read_only_copies():
    t = np.arange(3) / 100.0
    wrist = np.zeros((3, 3))
    rec = Recording(t, wrist, {"LO": np.ones((3, 3))})
    wrist[0, 0] = 5.0
    assert rec.wrist[0, 0] == 0.0
    with pytest.raises(ValueError):
        rec.wrist[0, 0] = 1.0
    with pytest.raises(TypeError):
        rec.objects["RO"] = np.ones((3, 3))  # type: ignore[index]


def test_object_position_is_the_nan_mean():
    rng = np.random.default_rng(0)
    rec = make_recording(rng, object="LO")
    lo = rec.objects["LO"]
    np.testing.assert_allclose(rec.object_position(), np.nanmean(lo, axis=0))
    np.testing.assert_allclose(rec.object_position("RO"), rec.objects["RO"].mean(axis=0))
    with pytest.raises(ValueError, match="no marker for object 'XO'"):
        rec.object_position("XO")


def test_recording_properties():
    rec = make_recording(np.random.default_rng(1), n=11, missing=(2,), action="R", object="LO")
    assert rec.dims == 3 and rec.n_samples == 11
    assert rec.duration == pytest.approx(0.1)
    assert rec.label == "R(LO)"
    assert rec.wrist_visible.tolist() == [i != 2 for i in range(11)]


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"t": np.array([0.0, 0.0, 0.1])}, "strictly increasing"),
        ({"wrist": np.zeros((3, 4))}, "wrist must have shape"),
        ({"wrist": np.array([[0.0, np.nan, 0.0]] * 3)}, "partly missing"),
        ({"objects": {"LO": np.zeros((2, 3))}}, "marker 'LO' has shape"),
        ({"objects": {"wrist": np.zeros((3, 3))}}, "reserved"),
        ({"objects": {"L O": np.zeros((3, 3))}}, "must start with a letter"),
    ],
)
def test_recording_rejects_inconsistent_arrays(kwargs, message):
    base = {"t": np.arange(3) / 100.0, "wrist": np.zeros((3, 3)), "objects": {}}
    with pytest.raises(ValueError, match=message):
        Recording(**{**base, **kwargs})


def test_dataset_selectors():
    ds = make_dataset(np.random.default_rng(2))
    assert [r.name for r in ds.train()] == ["train/R_LO", "train/L_RO"]
    assert [r.name for r in ds.test()] == ["test/T_LO", "test/B_RO"]
    assert [r.name for r in ds.select(object="RO")] == ["train/L_RO", "test/B_RO"]
    assert [r.name for r in ds.select(split="test", action="T")] == ["test/T_LO"]
    assert len(ds) == 4


@pytest.mark.parametrize(
    ("change", "message"),
    [
        ({"splits": ("train", "train", "test", "validation")}, "split must be one of"),
        ({"dims": 2}, "has 3 dims, data set has 2"),
        ({"actions": ("L", "R", "T")}, "unknown action 'B'"),
        ({"objects": ("LO", "RO", "MO")}, "markers"),
        ({"rate_hz": 0.0}, "rate_hz must be > 0"),
    ],
)
def test_dataset_rejects_inconsistent_contents(change, message):
    ds = make_dataset(np.random.default_rng(3))
    with pytest.raises(ValueError, match=message):
        dataclasses.replace(ds, **change)


def test_dataset_rejects_names_leaving_the_folder():
    ds = make_dataset(np.random.default_rng(4))
    bad = dataclasses.replace(ds.recordings[0], name="../outside")
    with pytest.raises(ValueError, match="relative path inside the folder"):
        dataclasses.replace(ds, recordings=(bad, *ds.recordings[1:]))


# ---------------------------------------------------------------- round trips


@pytest.mark.parametrize("dims", [2, 3])
def test_recording_round_trip_with_missing_cells(tmp_path, dims):
    rec = make_recording(np.random.default_rng(5), dims=dims, name="demo")
    path = tmp_path / "demo.csv"
    write_recording(path, rec)
    back = read_recording(path)
    assert back.dims == dims
    assert_recordings_close(rec, back)
    assert np.isnan(back.wrist[[3, 4, 10]]).all()
    assert np.isnan(back.objects["LO"][[0, -1]]).all()
    header = path.read_text().splitlines()[0]
    assert header == ",".join(recordings.csv_header(("LO", "RO"), dims))
    assert ",,," in path.read_text() if dims == 3 else ",," in path.read_text()


@pytest.mark.parametrize("dims", [2, 3])
def test_dataset_round_trip(tmp_path, dims):
    ds = make_dataset(np.random.default_rng(6), dims=dims)
    write_dataset(tmp_path / "set", ds)
    back = read_dataset(tmp_path / "set")
    assert (back.name, back.rate_hz, back.objects, back.actions, back.dims) == (
        "tiny",
        100.0,
        ("LO", "RO"),
        ("L", "R", "T", "B"),
        dims,
    )
    assert back.splits == ds.splits
    assert back.description == ds.description
    assert back.generator == {"module": "tests", "seed": 3}
    for a, b in zip(ds.recordings, back.recordings, strict=True):
        assert_recordings_close(a, b)
    assert sorted(p.name for p in (tmp_path / "set").rglob("*")) == sorted(
        ["manifest.json", "train", "test", "R_LO.csv", "L_RO.csv", "T_LO.csv", "B_RO.csv"]
    )


def test_format_drops_trailing_zeros_and_negative_zero():
    rec = Recording(
        np.array([0.0, 0.01]), np.array([[1.0, -0.0, 0.25], [np.nan, np.nan, np.nan]]), {}
    )
    assert format_recording(rec, 3) == "t,wrist_x,wrist_y,wrist_z\n0,1,0,0.25\n0.01,,,\n"
    assert format_recording(rec, 6).splitlines()[1] == "0,1,0,0.25"


@settings(max_examples=25, deadline=None)
@given(
    st.integers(min_value=1, max_value=8),
    st.sampled_from([2, 3]),
    st.integers(min_value=0, max_value=2**32 - 1),
)
def test_text_round_trip_property(n, dims, seed):
    rng = np.random.default_rng(seed)
    t = np.cumsum(rng.uniform(0.001, 0.1, n))
    wrist = rng.uniform(-2.0, 2.0, (n, dims))
    wrist[rng.random(n) < 0.3] = np.nan
    rec = Recording(t, wrist, {"LO": rng.uniform(-2.0, 2.0, (n, dims))})
    back = recordings.parse_recording(format_recording(rec), "x.csv")
    assert_recordings_close(rec, back)


def test_reading_accepts_crlf_and_reordered_columns(tmp_path):
    path = tmp_path / "r.csv"
    path.write_bytes(b"t,LO_y,LO_x,wrist_y,wrist_x\r\n0,1,2,3,4\r\n0.5,,,7,8\r\n")
    rec = read_recording(path, ["LO"])
    np.testing.assert_array_equal(rec.wrist, [[4, 3], [8, 7]])
    np.testing.assert_array_equal(rec.objects["LO"][0], [2, 1])
    assert np.isnan(rec.objects["LO"][1]).all()


# ---------------------------------------------------------------- CSV rejections

HEADER = "t,wrist_x,wrist_y,wrist_z,LO_x,LO_y,LO_z"
GOOD_ROWS = ["0,0.1,0.2,0.3,0,-0.15,0", "0.01,0.1,0.2,0.3,0,-0.15,0", "0.02,0.1,0.2,0.3,0,-0.15,0"]


def write_csv(tmp_path: Path, lines: list[str], name: str = "bad_rec.csv") -> Path:
    path = tmp_path / name
    path.write_text("\n".join(lines) + "\n")
    return path


@pytest.mark.parametrize(
    ("lines", "line", "message"),
    [
        (["t,wrist_x,wrist_y,wrist_z", *(r[: r.rindex(",0,")] for r in GOOD_ROWS)], 1, "LO_x"),
        (["t,wrist_x,wrist_y,wrist_z,LO_x,LO_y", "0,1,2,3,4,5"], 1, "missing columns LO_z"),
        (["time," + HEADER[2:], *GOOD_ROWS], 1, "first column must be 't'"),
        ([HEADER + ",LO_x", *GOOD_ROWS], 1, "duplicate column"),
        ([HEADER + ",XO_x,XO_y,XO_z", *(r + ",0,0,0" for r in GOOD_ROWS)], 1, "unknown markers"),
        ([HEADER + ",speed", *(r + ",0" for r in GOOD_ROWS)], 1, "not <marker>_x"),
        ([HEADER], 2, "no data rows"),
        ([HEADER, GOOD_ROWS[0], GOOD_ROWS[2], GOOD_ROWS[1]], 4, "does not increase"),
        ([HEADER, GOOD_ROWS[0], GOOD_ROWS[0]], 3, "does not increase"),
        ([HEADER, GOOD_ROWS[0], "0.01,0.1,abc,0.3,0,-0.15,0"], 3, "non-numeric cell 'abc'"),
        ([HEADER, GOOD_ROWS[0], "0.01,0.1,0.2,0.3,0,-0.15,nan"], 3, "non-finite cell 'nan'"),
        ([HEADER, GOOD_ROWS[0], GOOD_ROWS[1], "0.02,0.1,0.2"], 4, "3 cells, expected 7"),
        ([HEADER, GOOD_ROWS[0], "", GOOD_ROWS[2]], 3, "1 cells, expected 7"),
        ([HEADER, GOOD_ROWS[0], ",0.1,0.2,0.3,0,-0.15,0"], 3, "empty time cell"),
        ([HEADER, GOOD_ROWS[0], "0.01,0.1,,0.3,0,-0.15,0"], 3, "partly missing"),
    ],
)
def test_csv_rejections_name_file_and_line(tmp_path, lines, line, message):
    path = write_csv(tmp_path, lines)
    with pytest.raises(ValueError, match=message) as info:
        read_recording(path, ["LO"])
    assert f"bad_rec.csv line {line}:" in str(info.value)


def test_csv_with_z_only_on_an_object_is_rejected(tmp_path):
    path = write_csv(tmp_path, ["t,wrist_x,wrist_y,LO_x,LO_y,LO_z", "0,1,2,3,4,5"])
    with pytest.raises(ValueError, match=r"bad_rec\.csv line 1: marker 'LO' has a z column"):
        read_recording(path)


def test_missing_file_is_a_value_error(tmp_path):
    with pytest.raises(ValueError, match=r"nope\.csv: no such file"):
        read_recording(tmp_path / "nope.csv")


# ---------------------------------------------------------------- manifest rejections


def written_dataset(tmp_path: Path, dims: int = 3) -> Path:
    folder = tmp_path / "set"
    write_dataset(folder, make_dataset(np.random.default_rng(7), dims=dims))
    return folder


def edit_manifest(folder: Path, edit) -> None:
    path = folder / "manifest.json"
    doc = json.loads(path.read_text())
    edit(doc)
    ds_text = json.dumps(doc, indent=2)
    path.write_text(ds_text)


def line_of(folder: Path, needle: str, occurrence: int = 0) -> int:
    lines = (folder / "manifest.json").read_text().splitlines()
    hits = [k for k, line in enumerate(lines, start=1) if needle in line]
    return hits[occurrence]


def test_manifest_lists_one_recording_per_line(tmp_path):
    folder = written_dataset(tmp_path)
    text = (folder / "manifest.json").read_text()
    assert text == manifest_text(read_dataset(folder))
    assert '    {"file": "train/R_LO.csv", "action": "R", "object": "LO", "split": "train"}' in text


def test_bad_json_names_file_and_line(tmp_path):
    folder = written_dataset(tmp_path)
    path = folder / "manifest.json"
    lines = path.read_text().splitlines()
    lines[3] = lines[3].rstrip(",")  # drop a separating comma
    path.write_text("\n".join(lines))
    with pytest.raises(ValueError, match=r"manifest\.json line \d+: invalid JSON") as info:
        read_dataset(folder)
    assert "line 5:" in str(info.value)


def _set(key, value):
    def edit(doc):
        doc[key] = value

    return edit


def _set_entry(i, key, value):
    def edit(doc):
        doc["recordings"][i][key] = value

    return edit


def _del(key):
    def edit(doc):
        del doc[key]

    return edit


@pytest.mark.parametrize(
    ("edit", "needle", "message"),
    [
        (_set_entry(2, "action", "X"), '"X"', "recording 2: unknown action 'X'"),
        (_set_entry(1, "object", "MO"), '"MO"', "recording 1: unknown object 'MO'"),
        (_set_entry(3, "split", "dev"), '"dev"', "split must be one of"),
        (_set_entry(0, "file", "../x.csv"), '"../x.csv"', "inside the folder"),
        (_set_entry(0, "file", "train/R_LO.txt"), "R_LO.txt", "must end with '.csv'"),
        (_set_entry(1, "file", "train/R_LO.csv"), ("R_LO.csv", 1), "listed twice"),
        (_set_entry(0, "extra", 1), '"extra"', "recording 0: unknown field 'extra'"),
        (_set_entry(0, "action", 3), '"action": 3', "'action' must be a string"),
        (_set("rate_hz", -100), '"rate_hz"', "'rate_hz' must be a positive number"),
        (_set("rate_hz", "100"), '"rate_hz"', "'rate_hz' must be a positive number"),
        (_set("dims", 4), '"dims"', "'dims' must be 2 or 3"),
        (_set("objects", ["LO", "LO"]), '"objects"', "duplicate object names"),
        (_set("actions", []), '"actions"', "at least one action"),
        (_set("name", ""), '"name"', "'name' must be a non-empty string"),
        (_set("colour", "red"), '"colour"', "unknown field 'colour'"),
        (_set("recordings", {}), '"recordings"', "'recordings' must be a list"),
        (_del("rate_hz"), "{", "missing field 'rate_hz'"),
    ],
)
def test_manifest_rejections_name_file_and_line(tmp_path, edit, needle, message):
    folder = written_dataset(tmp_path)
    edit_manifest(folder, edit)
    with pytest.raises(ValueError, match=message) as info:
        read_dataset(folder)
    needle, occurrence = needle if isinstance(needle, tuple) else (needle, 0)
    assert f"manifest.json line {line_of(folder, needle, occurrence)}:" in str(info.value)


def test_entry_missing_a_field_points_at_the_entry(tmp_path):
    folder = written_dataset(tmp_path)

    def edit(doc):
        del doc["recordings"][2]["split"]

    edit_manifest(folder, edit)
    with pytest.raises(ValueError, match="recording 2: missing field 'split'") as info:
        read_dataset(folder)
    # json.dumps(indent=2) puts the entry's "{" on its own line, just before "file".
    assert f"line {line_of(folder, 'T_LO.csv') - 1}:" in str(info.value)


def test_listed_but_absent_recording(tmp_path):
    folder = written_dataset(tmp_path)
    (folder / "test" / "T_LO.csv").unlink()
    with pytest.raises(ValueError, match=r"'test/T_LO\.csv' does not exist") as info:
        read_dataset(folder)
    assert f"manifest.json line {line_of(folder, 'T_LO.csv')}:" in str(info.value)


def test_missing_manifest(tmp_path):
    with pytest.raises(ValueError, match=r"manifest\.json: no such file"):
        read_dataset(tmp_path)


def test_csv_defect_inside_a_dataset_names_the_csv(tmp_path):
    folder = written_dataset(tmp_path)
    path = folder / "train" / "L_RO.csv"
    lines = path.read_text().splitlines()
    cells = lines[5].split(",")
    cells[1] = "x1"
    lines[5] = ",".join(cells)
    path.write_text("\n".join(lines) + "\n")
    with pytest.raises(ValueError, match=r"L_RO\.csv line 6: non-numeric cell 'x1'"):
        read_dataset(folder)


def test_csv_missing_an_object_of_the_manifest(tmp_path):
    folder = written_dataset(tmp_path)
    rec = read_recording(folder / "train" / "R_LO.csv")
    only_lo = dataclasses.replace(rec, objects={"LO": rec.objects["LO"]})
    write_recording(folder / "train" / "R_LO.csv", only_lo)
    with pytest.raises(ValueError, match=r"R_LO\.csv line 1: missing columns RO_x, RO_y, RO_z"):
        read_dataset(folder)


def test_inconsistent_dims_against_the_manifest(tmp_path):
    folder = written_dataset(tmp_path, dims=3)
    flat = make_recording(np.random.default_rng(8), dims=2, name="x")
    write_recording(folder / "test" / "B_RO.csv", flat)
    with pytest.raises(ValueError, match="2-D columns, but the manifest's 'dims' says 3-D") as info:
        read_dataset(folder)
    assert "B_RO.csv line 1:" in str(info.value)


def test_inconsistent_dims_between_recordings_without_manifest_dims(tmp_path):
    folder = written_dataset(tmp_path, dims=2)
    edit_manifest(folder, _del("dims"))
    assert read_dataset(folder).dims == 2
    deep = make_recording(np.random.default_rng(9), dims=3, name="x")
    write_recording(folder / "test" / "T_LO.csv", deep)
    with pytest.raises(ValueError, match="3-D columns, but the first recording says 2-D") as info:
        read_dataset(folder)
    assert "T_LO.csv line 1:" in str(info.value)


# ---------------------------------------------------------------- atomic writes


def test_failed_write_leaves_the_old_file_and_no_temporary(tmp_path, monkeypatch):
    rng = np.random.default_rng(10)
    path = tmp_path / "r.csv"
    write_recording(path, make_recording(rng))
    before = path.read_bytes()

    def broken_replace(src, dst):
        raise OSError("disk full")

    monkeypatch.setattr(os, "replace", broken_replace)
    with pytest.raises(OSError, match="disk full"):
        write_recording(path, make_recording(rng))
    assert path.read_bytes() == before
    assert [p.name for p in tmp_path.iterdir()] == ["r.csv"]


def test_dataset_manifest_is_written_last(tmp_path, monkeypatch):
    ds = make_dataset(np.random.default_rng(11))
    written: list[str] = []
    real = recordings._atomic_write_text

    def spy(path, text):
        written.append(Path(path).name)
        if len(written) == 3:
            raise OSError("interrupted")
        real(path, text)

    monkeypatch.setattr(recordings, "_atomic_write_text", spy)
    with pytest.raises(OSError):
        write_dataset(tmp_path / "set", ds)
    assert not (tmp_path / "set" / "manifest.json").exists()
    monkeypatch.setattr(recordings, "_atomic_write_text", lambda p, t: written.append(p.name))
    written.clear()
    write_dataset(tmp_path / "set", ds)
    assert written[-1] == "manifest.json" and len(written) == len(ds) + 1


def test_reading_one_split_opens_no_other_file(tmp_path):
    from clp.recordings import read_dataset, write_dataset
    from clp.synthetic import ProtocolConfig, generate_dataset

    config = dataclasses.replace(ProtocolConfig(), grid_points=2, test_per_pair=1)
    data = generate_dataset(config, seed=1, name="tiny")
    write_dataset(tmp_path / "d", data)
    for rec in data.test():
        (tmp_path / "d" / f"{rec.name}.csv").unlink()
    train = read_dataset(tmp_path / "d", splits=("train",))
    assert [r.name for r in train.recordings] == [r.name for r in data.train()]
    assert train.test() == ()
    with pytest.raises(ValueError, match="does not exist"):
        read_dataset(tmp_path / "d")
    with pytest.raises(ValueError, match=r"unknown split\(s\) \['validation'\]"):
        read_dataset(tmp_path / "d", splits=("validation",))
