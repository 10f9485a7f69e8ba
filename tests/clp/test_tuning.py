"""Choosing the recognizer's defaults on the training split (clp.tuning)."""

from __future__ import annotations

import json
import shutil
from dataclasses import replace

import numpy as np
import pytest

from clp.evaluation import trace
from clp.learning import TrainingConfig
from clp.model_io import load_model_set, save_model_set
from clp.recognition import RecognitionConfig, error_time_constant
from clp.recordings import read_dataset, write_dataset
from clp.tuning import (
    Candidate,
    TuningConfig,
    apply_tuning,
    assign_folds,
    choose,
    scaled,
    start_groups,
    tune,
)
from server.cli import main

#: A grid small enough for tests: two folds, two windows, four τ.
QUICK = TuningConfig(
    folds=2, error_time_constants=(0.002, 0.004, 0.008, 0.016), causal_windows_s=(0.1, 0.15)
)
FAST = TrainingConfig(max_epochs=3, patience=1)


def test_starts_that_coincide_form_one_group(small_dataset):
    recs = small_dataset.train()
    groups = start_groups(recs, 0.05)
    # 2×2×2 start grid: 8 positions, each used by every action, object and repetition.
    assert groups.max() + 1 == 8
    counts = np.bincount(groups)
    assert np.all(counts == len(recs) // 8)
    # A link smaller than the start jitter splits every recording off.
    assert start_groups(recs, 1e-6).max() + 1 == len(recs)


def test_folds_hold_whole_groups():
    groups = np.array([0, 0, 1, 1, 2, 2, 3, 3, 4])
    fold = assign_folds(groups, 2, seed=0)
    for g in range(5):
        assert len(set(fold[groups == g])) == 1
    assert set(fold) == {0, 1}
    assert np.array_equal(fold, assign_folds(groups, 2, seed=0))
    with pytest.raises(ValueError, match="5 start positions cannot make 6 folds"):
        assign_folds(groups, 6, seed=0)


def test_the_rule_prefers_success_among_early_candidates():
    c = [
        Candidate(0.002, 0.1, 0.80, 0, 0.30),
        Candidate(0.004, 0.1, 0.90, 0, 0.45),
        Candidate(0.004, 0.2, 0.90, 0, 0.40),  # as good, earlier
        Candidate(0.008, 0.1, 0.95, 2, 0.60),  # better but too late on average
    ]
    assert choose(c, 0.5) == c[2]
    # Nothing early enough: the earliest.
    assert choose(c, 0.2) == c[0]


def test_tau_only_scales_the_errors(small_model_set, small_dataset):
    rec = small_dataset.test()[0]
    ref = trace(small_model_set, rec, config=RecognitionConfig(error_time_constant=1.0))
    direct = trace(small_model_set, rec, config=RecognitionConfig(error_time_constant=0.004))
    np.testing.assert_allclose(scaled(ref, 1 / 0.004).errors, direct.errors, rtol=1e-9)


@pytest.fixture(scope="module")
def folder(small_dataset, tmp_path_factory):
    root = tmp_path_factory.mktemp("tune") / "data"
    write_dataset(root, small_dataset)
    return root


def test_tuning_never_opens_a_test_recording(folder, small_dataset, tmp_path):
    """The same choice with the test files deleted; and the result names no test file."""
    full = tune(read_dataset(folder), FAST, QUICK)
    blind = tmp_path / "blind"
    shutil.copytree(folder, blind)
    for rec in small_dataset.test():
        (blind / f"{rec.name}.csv").unlink()
    alone = tune(read_dataset(blind, splits=("train",)), FAST, QUICK)
    assert alone.chosen == full.chosen
    assert alone.candidates == full.candidates
    assert set(full.recordings) == {r.name for r in small_dataset.train()}
    assert full.n_recordings == len(small_dataset.train()) and full.n_groups == 8


def test_the_choice_travels_with_the_model_set(small_model_set, small_dataset, tmp_path):
    result = tune(small_dataset, FAST, QUICK)
    tuned = apply_tuning(small_model_set, small_dataset.train(), result)
    assert tuned.error_time_constant == result.chosen.error_time_constant
    assert tuned.smoothing.causal_window_s == result.chosen.causal_window_s
    assert error_time_constant(RecognitionConfig(), tuned) == result.chosen.error_time_constant
    # An explicit τ still wins over the tuned one.
    assert error_time_constant(RecognitionConfig(error_time_constant=0.01), tuned) == 0.01
    back = load_model_set(save_model_set(tuned, tmp_path / "m"))
    assert back.error_time_constant == tuned.error_time_constant
    assert back.smoothing == tuned.smoothing
    assert back.online_onset_speed == tuned.online_onset_speed
    assert back.tuning == json.loads(json.dumps(result.to_dict()))
    assert back.tuning["split"] == "train"


def test_clp_tune_and_train_need_no_test_files(folder, small_dataset, tmp_path, capsys):
    blind = tmp_path / "blind"
    shutil.copytree(folder, blind)
    for rec in small_dataset.test():
        (blind / f"{rec.name}.csv").unlink()
    assert main(["tune", str(blind), "--folds", "2", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["split"] == "train" and out["chosen"] in out["candidates"]
    assert main(["train", str(blind), "--out", str(tmp_path / "m"), "--json"]) == 0
    trained = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert trained["tuning"]["folds"] == 3
    assert trained["error_time_constant"] == trained["tuning"]["chosen"]["error_time_constant"]


def test_bad_tuning_configs_are_refused():
    with pytest.raises(ValueError, match="folds must be >= 2"):
        TuningConfig(folds=1)
    with pytest.raises(ValueError, match="max_decision_fraction must be in"):
        TuningConfig(max_decision_fraction=0)
    with pytest.raises(ValueError, match="error_time_constants"):
        replace(QUICK, error_time_constants=())
