"""`clp train`, `clp recognize`, `clp evaluate` end to end on a small data set."""

from __future__ import annotations

import json

import numpy as np
import pytest

from clp.recordings import write_dataset
from server.cli import main


@pytest.fixture(scope="module")
def trained(small_dataset, tmp_path_factory):
    root = tmp_path_factory.mktemp("cli")
    write_dataset(root / "data", small_dataset)
    assert main(["train", str(root / "data"), "--out", str(root / "models"), "--workers", "2"]) == 0
    return root


def test_evaluate_json_has_the_documented_keys(trained, capsys):
    capsys.readouterr()
    code = main(["evaluate", str(trained / "models"), str(trained / "data"), "--json"])
    assert code == 0
    out = json.loads(capsys.readouterr().out)
    keys = {"n", "success_rate", "late", "undecided", "mean_decision_fraction", "confusion"}
    assert keys <= set(out)
    matrix = out["confusion"]["matrix"]
    assert len(matrix) == len(out["confusion"]["labels"]) == 8
    assert all(len(row) == 10 for row in matrix)  # 8 labels, late, undecided
    assert out["confusion"]["columns"][-2:] == ["late", "undecided"]
    assert out["late"] == 0  # the observation ends with the movement
    assert sum(map(sum, matrix)) == out["n"] == 32
    assert 0.0 <= out["success_rate"] <= 1.0


def test_evaluate_with_occlusion_and_speed(trained, capsys):
    capsys.readouterr()
    args = ["evaluate", str(trained / "models"), str(trained / "data"), "--json"]
    assert main([*args, "--occlusion", "end", "--occluded-fraction", "0.5", "--speed", "1.5"]) == 0
    assert json.loads(capsys.readouterr().out)["n"] == 32


def test_recognize_prints_signals_and_decision(trained, small_dataset, capsys):
    rec = small_dataset.test()[0]
    csv = trained / "data" / f"{rec.name}.csv"
    capsys.readouterr()
    assert main(["recognize", str(trained / "models"), str(csv), "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert len(out["labels"]) == 8
    assert len(out["signals"]) == len(out["t"])
    assert out["decision"] is None or out["decision"]["label"] in out["labels"]


def test_bad_paths_give_a_clear_error(tmp_path, capsys):
    assert main(["evaluate", str(tmp_path / "none"), str(tmp_path / "none")]) == 1
    assert "not a model set" in capsys.readouterr().err


def test_train_takes_lwpr_s_initial_metric_and_reports_it(trained, tmp_path, capsys):
    from clp.model_io import load_model_set

    out = tmp_path / "models"
    args = ["train", str(trained / "data"), "--out", str(out), "--no-tune", "--init-d", "5"]
    capsys.readouterr()
    assert main([*args, "--json"]) == 0
    report = json.loads(capsys.readouterr().out)
    assert report["lwpr"]["init_D"] == 5.0
    model_set = load_model_set(out)
    assert model_set.training.init_D == 5.0
    for name, model in model_set.models.items():
        assert set(np.diagonal(model.forcing_model.config.init_D).tolist()) == {5.0}
        assert report["lwpr"]["input_half_ranges"][name] == list(model.forcing_model.config.norm_in)


def test_train_refuses_a_metric_that_is_not_positive(trained, tmp_path, capsys):
    args = ["train", str(trained / "data"), "--out", str(tmp_path / "m"), "--init-d", "0"]
    assert main(args) == 1
    assert capsys.readouterr().err == "clp: error: init_D must be > 0, got 0.0\n"
    assert not (tmp_path / "m").exists()
