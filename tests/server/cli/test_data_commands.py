"""Tests of ``clp generate-recordings`` and ``clp import-c3d``."""

from __future__ import annotations

import argparse
import json

import ezc3d
import numpy as np
import pytest

from clp.recordings import read_dataset, read_recording
from server.cli import command_line as cli
from server.cli.commands import data


def run(*argv: str) -> int:
    """Parse ``argv`` with only this module's commands (others may be mid-change) and run it."""
    parser = argparse.ArgumentParser(prog="clp")
    data.register(parser.add_subparsers(dest="command"))
    args = parser.parse_args(list(argv))
    return args.func(args)


def test_the_command_line_registers_the_module():
    assert "data" in cli.COMMAND_MODULES


@pytest.fixture(scope="module")
def generated(tmp_path_factory):
    out = tmp_path_factory.mktemp("gen") / "paper-protocol"
    assert run("generate-recordings", str(out), "--seed", "3") == 0
    return out


def test_generate_recordings_writes_the_protocol(generated):
    ds = read_dataset(generated)
    assert ds.name == "paper-protocol"
    assert len(ds.train()) == 432 and len(ds.test()) == 200
    for action in ds.actions:
        assert len(ds.select(split="train", action=action)) == 108
    manifest = json.loads((generated / "manifest.json").read_text())
    assert manifest["generator"]["seed"] == 3
    assert manifest["generator"]["preset"] == "default"
    assert manifest["generator"]["command"] == "clp generate-recordings OUT_DIR --seed 3"
    size = sum(p.stat().st_size for p in generated.rglob("*") if p.is_file())
    assert size < 10e6


def test_generate_recordings_variant(generated, tmp_path):
    variant = tmp_path / "variant"
    run("generate-recordings", str(variant), "--seed", "3", "--variant", "--name", "v")
    ds = read_dataset(variant)
    assert ds.name == "v" and ds.generator["preset"] == "variant"
    assert ds.generator["config"]["marker_noise"] == 0.0016
    different = (variant / "test/B_RO_24.csv").read_bytes()
    assert different != (generated / "test/B_RO_24.csv").read_bytes()


def test_generate_recordings_actors(tmp_path, monkeypatch):
    from clp import synthetic_actors

    config = synthetic_actors.MultiActorConfig
    small = config(train_actors=2, test_actors=1, reaches_per_pair=1)
    monkeypatch.setattr(synthetic_actors, "MultiActorConfig", lambda: small)
    out = tmp_path / "multi-actor"
    assert run("generate-recordings", str(out), "--seed", "4", "--actors") == 0
    ds = read_dataset(out)
    assert len(ds.train()) == 16 and len(ds.test()) == 8
    assert {r.name.split("/")[1][:2] for r in ds.test()} == {"A3"}
    assert ds.generator["preset"] == "actors" and ds.generator["module"] == "clp.synthetic_actors"
    assert ds.generator["command"] == "clp generate-recordings OUT_DIR --seed 4 --actors"
    assert config.from_dict(ds.generator["config"]) == small
    assert [a["split"] for a in ds.generator["actors"]] == ["train", "train", "test"]


def test_generate_recordings_refuses_a_file_as_folder(tmp_path):
    target = tmp_path / "file"
    target.write_text("x")
    with pytest.raises(ValueError, match="is not a folder"):
        run("generate-recordings", str(target))


def write_c3d(path, n=10):
    c3d = ezc3d.c3d()
    c3d["parameters"]["POINT"]["RATE"]["value"] = [100.0]
    c3d["parameters"]["POINT"]["LABELS"]["value"] = ["RWRIST", "CUP1", "CUP2"]
    c3d["parameters"]["POINT"]["UNITS"]["value"] = ["mm"]
    points = np.ones((4, 3, n))
    points[:3] = np.arange(3 * 3 * n, dtype=float).reshape(3, 3, n) + 100.0
    points[:3, 0, 2] = 0.0  # wrist not seen in frame 2
    c3d["data"]["points"] = points
    c3d.write(str(path))
    return points


def test_import_c3d_writes_a_recording(tmp_path):
    points = write_c3d(tmp_path / "trial.c3d")
    out = tmp_path / "trial.csv"
    code = run(
        "import-c3d",
        str(tmp_path / "trial.c3d"),
        "--wrist",
        "RWRIST",
        "--object",
        "LO=CUP1",
        "--object",
        "RO=CUP2",
        "--out",
        str(out),
    )
    assert code == 0
    rec = read_recording(out, ["LO", "RO"])
    assert np.isnan(rec.wrist[2]).all() and not np.isnan(np.delete(rec.wrist, 2, 0)).any()
    np.testing.assert_allclose(rec.objects["RO"], points[:3, 2].T / 1000.0, atol=1e-6)
    np.testing.assert_allclose(rec.t, np.arange(10) / 100.0)


def test_import_c3d_axes_offset_and_2d(tmp_path):
    points = write_c3d(tmp_path / "trial.c3d")
    out = tmp_path / "flat.csv"
    run(
        "import-c3d",
        str(tmp_path / "trial.c3d"),
        "--wrist",
        "RWRIST",
        "--object",
        "LO=CUP1",
        "--out",
        str(out),
        "--axes",
        "y,-x,z",
        "--offset",
        "0.5,0,0",
        "--2d",
    )
    rec = read_recording(out)
    lab = points[:3, 1].T / 1000.0
    np.testing.assert_allclose(rec.objects["LO"], np.column_stack([lab[:, 1] + 0.5, -lab[:, 0]]))


@pytest.mark.parametrize(
    ("extra", "message"),
    [
        (["--object", "LO"], "NAME=LABEL"),
        (["--object", "LO=CUP1", "--object", "LO=CUP2"], "given twice"),
        (["--object", "LO=NOPE"], "no point labelled 'NOPE'"),
        (["--offset", "1,2"], "X,Y,Z"),
        (["--axes", "x,x,z"], "each lab axis once"),
    ],
)
def test_import_c3d_errors_are_value_errors(tmp_path, extra, message):
    write_c3d(tmp_path / "trial.c3d")
    argv = ["import-c3d", str(tmp_path / "trial.c3d"), "--wrist", "RWRIST"]
    with pytest.raises(ValueError, match=message):
        run(*argv, *extra, "--out", str(tmp_path / "o.csv"))
    assert not (tmp_path / "o.csv").exists()


def test_clp_import_c3d_says_what_it_wrote_and_a_bad_label_exits_1(tmp_path, capsys):
    write_c3d(tmp_path / "trial.c3d")
    out = tmp_path / "trial.csv"
    argv = ["import-c3d", str(tmp_path / "trial.c3d"), "--wrist", "RWRIST", "--out", str(out)]
    assert cli.main([*argv, "--object", "LO=CUP1"]) == 0
    assert capsys.readouterr().err == f"wrote {out}: 10 frames, 1 objects\n"
    assert cli.main(["-q", *argv, "--object", "LO=CUP1"]) == 0
    assert capsys.readouterr().err == ""
    assert cli.main([*argv, "--object", "LO=NOPE"]) == 1
    err = capsys.readouterr().err
    assert err.startswith("clp: error: ") and "'NOPE'" in err and err.count("\n") == 1
