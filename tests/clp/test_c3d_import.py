"""Tests of the C3D import, on small C3D files written by ezc3d in the test."""

from __future__ import annotations

from pathlib import Path

import ezc3d
import numpy as np
import pytest

from clp.c3d_import import axis_matrix, find_label, import_c3d, points_to_recording, read_c3d
from clp.recordings import read_recording

RATE = 100.0
LABELS = ("Actor:RWRIST", "CUP_L", "CUP_R", "HEAD")


def lab_points(n: int = 12) -> np.ndarray:
    """Marker positions in mm, shape (3, 4, n): distinct, non-zero, moving."""
    k = np.arange(n)
    p = np.empty((3, len(LABELS), n))
    for j in range(len(LABELS)):
        p[0, j] = 400.0 - 10.0 * k + j
        p[1, j] = -150.0 + 100.0 * j + k
        p[2, j] = 50.0 + 2.0 * k - j
    return p


def write_c3d(
    path: Path,
    points_mm: np.ndarray,
    residuals: np.ndarray | None = None,
    units: str | None = "mm",
    labels: tuple[str, ...] = LABELS,
) -> Path:
    c3d = ezc3d.c3d()
    c3d["parameters"]["POINT"]["RATE"]["value"] = [RATE]
    c3d["parameters"]["POINT"]["LABELS"]["value"] = list(labels)
    if units is not None:
        c3d["parameters"]["POINT"]["UNITS"]["value"] = [units]
    n = points_mm.shape[2]
    data = np.ones((4, len(labels), n))
    data[:3] = points_mm
    c3d["data"]["points"] = data
    if residuals is not None:
        c3d["data"]["meta_points"] = {
            "residuals": residuals.reshape(1, len(labels), n),
            "camera_masks": np.zeros((7, len(labels), n), dtype=bool),
        }
    c3d.write(str(path))
    return path


def test_import_converts_units_labels_and_time(tmp_path):
    p = lab_points()
    path = write_c3d(tmp_path / "reach.c3d", p)
    rec = read_c3d(path, "RWRIST", {"LO": "CUP_L", "RO": "CUP_R"})
    assert rec.name == "reach" and rec.dims == 3
    np.testing.assert_allclose(rec.t, np.arange(12) / RATE)
    # ezc3d stores points as float32: compare at float32 precision.
    np.testing.assert_allclose(rec.wrist, p[:, 0].T / 1000.0, rtol=1e-6, atol=1e-7)
    np.testing.assert_allclose(rec.objects["LO"], p[:, 1].T / 1000.0, rtol=1e-6, atol=1e-7)
    np.testing.assert_allclose(rec.objects["RO"], p[:, 2].T / 1000.0, rtol=1e-6, atol=1e-7)
    assert list(rec.objects) == ["LO", "RO"]


def test_negative_residual_and_all_zero_points_become_missing(tmp_path):
    p = lab_points()
    p[:, 0, 4] = 0.0  # wrist stored as (0, 0, 0): not seen
    residuals = np.zeros((len(LABELS), 12))
    residuals[0, 7] = -1.0  # wrist invalid
    residuals[1, 2] = -1.0  # LO invalid
    path = write_c3d(tmp_path / "gaps.c3d", p, residuals)
    rec = read_c3d(path, "RWRIST", {"LO": "CUP_L"})
    missing = np.isnan(rec.wrist).all(axis=1)
    assert np.flatnonzero(missing).tolist() == [4, 7]
    assert not np.isnan(rec.wrist[~missing]).any()
    assert np.flatnonzero(np.isnan(rec.objects["LO"]).all(axis=1)).tolist() == [2]


@pytest.mark.parametrize(("units", "scale"), [("mm", 1e-3), ("cm", 1e-2), ("m", 1.0), (None, 1e-3)])
def test_units(tmp_path, units, scale):
    p = lab_points() / 10.0
    path = write_c3d(tmp_path / "u.c3d", p, units=units)
    rec = read_c3d(path, "RWRIST", {})
    np.testing.assert_allclose(rec.wrist, p[:, 0].T * scale, rtol=1e-6)


def test_unknown_units_and_labels_are_value_errors_naming_the_file(tmp_path):
    path = write_c3d(tmp_path / "odd.c3d", lab_points(), units="furlong")
    with pytest.raises(ValueError, match=r"odd\.c3d: unsupported POINT:UNITS 'furlong'"):
        read_c3d(path, "RWRIST", {})
    path = write_c3d(tmp_path / "lab.c3d", lab_points())
    with pytest.raises(ValueError, match=r"lab\.c3d: no point labelled 'CUP_X'"):
        read_c3d(path, "RWRIST", {"LO": "CUP_X"})
    with pytest.raises(ValueError, match=r"nothing\.c3d: no such file"):
        read_c3d(tmp_path / "nothing.c3d", "RWRIST", {})
    garbage = tmp_path / "garbage.c3d"
    garbage.write_bytes(b"not a c3d file at all" * 10)
    with pytest.raises(ValueError, match=r"garbage\.c3d"):
        read_c3d(garbage, "RWRIST", {})


def test_axis_mapping_and_offset(tmp_path):
    p = lab_points()
    path = write_c3d(tmp_path / "axes.c3d", p)
    rec = read_c3d(path, "RWRIST", {}, axes=("-y", "x", "z"), offset=(0.0, 0.0, -0.05))
    lab = p[:, 0].T / 1000.0
    expected = np.column_stack([-lab[:, 1], lab[:, 0], lab[:, 2] - 0.05])
    np.testing.assert_allclose(rec.wrist, expected, rtol=1e-6, atol=1e-7)


def test_axis_matrix():
    np.testing.assert_array_equal(axis_matrix(("x", "y", "z")), np.eye(3))
    np.testing.assert_array_equal(axis_matrix(("-y", "+x", "z")) @ [1, 2, 3], [-2, 1, 3])
    with pytest.raises(ValueError, match="each lab axis once"):
        axis_matrix(("x", "x", "z"))
    with pytest.raises(ValueError, match="must be x, y or z"):
        axis_matrix(("x", "w", "z"))


def test_find_label_prefers_exact_then_unique_suffix():
    assert find_label(["A:WR", " WR "], "WR") == 1
    assert find_label(["Subj:WR", "CUP"], "WR") == 0
    with pytest.raises(ValueError, match="ambiguous"):
        find_label(["a:WR", "b:WR"], "WR")


def test_two_dimensional_import(tmp_path):
    p = lab_points()
    path = write_c3d(tmp_path / "flat.c3d", p)
    rec = read_c3d(path, "RWRIST", {"LO": "CUP_L"}, dims=2)
    assert rec.dims == 2
    np.testing.assert_allclose(rec.objects["LO"], p[:2, 1].T / 1000.0, rtol=1e-6)


def test_import_writes_a_readable_csv_with_empty_cells(tmp_path):
    p = lab_points()
    residuals = np.zeros((len(LABELS), 12))
    residuals[0, 3] = -1.0
    path = write_c3d(tmp_path / "trial.c3d", p, residuals)
    out = tmp_path / "out" / "trial.csv"
    rec = import_c3d(path, out, "RWRIST", {"LO": "CUP_L", "RO": "CUP_R"})
    lines = out.read_text().splitlines()
    assert lines[0] == "t,wrist_x,wrist_y,wrist_z,LO_x,LO_y,LO_z,RO_x,RO_y,RO_z"
    assert lines[4].startswith("0.03,,,,")
    back = read_recording(out, ["LO", "RO"])
    np.testing.assert_allclose(back.wrist, rec.wrist, atol=5.1e-7)
    np.testing.assert_allclose(back.objects["RO"], rec.objects["RO"], atol=5.1e-7)


def test_points_to_recording_is_pure_and_validates():
    p = lab_points(5) / 1000.0
    rec = points_to_recording(p, LABELS, 50.0, "HEAD", {"LO": "CUP_L"}, units="m")
    np.testing.assert_allclose(rec.t, np.arange(5) / 50.0)
    np.testing.assert_allclose(rec.wrist, p[:, 3].T)
    with pytest.raises(ValueError, match="POINT:RATE must be > 0"):
        points_to_recording(p, LABELS, 0.0, "HEAD", {})
    with pytest.raises(ValueError, match="4 points but 3 labels"):
        points_to_recording(p, LABELS[:3], 50.0, "HEAD", {})
    with pytest.raises(ValueError, match="no frames"):
        points_to_recording(p[:, :, :0], LABELS, 50.0, "HEAD", {})
