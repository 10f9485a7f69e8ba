"""Choosing the recognizer's defaults on the training split (clp.tuning)."""

from __future__ import annotations

import json
import shutil
from dataclasses import replace

import numpy as np
import pytest

from clp.evaluation import Condition, trace
from clp.learning import TrainingConfig
from clp.model_io import load_model_set, save_model_set
from clp.recognition import (
    RecognitionConfig,
    error_scale,
    error_time_constant,
    support_weight,
)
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
    folds=2,
    error_path_constants=(0.001, 0.002, 0.004),
    velocity_weights=(0.0, 0.15),
    conditions=(Condition(), Condition(speed=2.0)),
    error_time_constants=(0.002, 0.004, 0.008, 0.016),
    causal_windows_s=(0.1, 0.15),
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
        Candidate("default", 0.1, 0.0, 0.0, 0.002, 0.80, 0, 0.30, 0.80),
        Candidate("default", 0.1, 0.0, 0.0, 0.004, 0.90, 0, 0.45, 0.90),
        Candidate("default", 0.2, 0.0, 0.0, 0.004, 0.90, 0, 0.40, 0.90),  # as good, earlier
        Candidate("default", 0.1, 0.0, 0.0, 0.008, 0.95, 2, 0.60, 0.95),  # better but too late
    ]
    assert choose(c, 0.5) == c[2]
    # Nothing early enough: the earliest.
    assert choose(c, 0.2) == c[0]


@pytest.mark.parametrize(
    ("unit", "config"),
    [
        (RecognitionConfig(error_path_constant=1.0), RecognitionConfig(error_path_constant=0.002)),
        (
            RecognitionConfig.paper(error_time_constant=1.0),
            RecognitionConfig.paper(error_time_constant=0.004),
        ),
    ],
)
def test_the_error_scale_only_scales_the_errors(small_model_set, small_dataset, unit, config):
    rec = small_dataset.test()[0]
    ref = trace(small_model_set, rec, config=unit)
    direct = trace(small_model_set, rec, config=config)
    sigma = config.error_path_constant or config.error_time_constant
    np.testing.assert_allclose(scaled(ref, 1 / sigma).errors, direct.errors, rtol=1e-9)


def test_the_support_weight_is_read_off_the_same_trace(small_model_set, small_dataset):
    """A candidate's μ: the kept support term, weighted and scaled, is recognition with μ."""
    rec = small_dataset.test()[1]
    ref = trace(
        small_model_set, rec,
        config=RecognitionConfig(error_path_constant=1.0, support_weight=0.0, keep_support=True),
    )  # fmt: skip
    direct = trace(
        small_model_set, rec,
        config=RecognitionConfig(error_path_constant=0.003, support_weight=0.1),
    )  # fmt: skip
    np.testing.assert_allclose(scaled(ref, 1 / 0.003, 0.1).errors, direct.errors, rtol=1e-9)
    without = replace(ref, support=None)
    assert scaled(without, 2.0).errors == pytest.approx(2.0 * ref.errors)
    with pytest.raises(ValueError, match="no support term"):
        scaled(without, 1.0, 0.1)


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
    chosen, paper = result.chosen, result.chosen_paper
    assert chosen.recognizer == "default" and paper.recognizer == "paper"
    assert paper.causal_window_s == chosen.causal_window_s
    assert tuned.smoothing.causal_window_s == chosen.causal_window_s
    assert error_scale(RecognitionConfig(), tuned) == (chosen.error_scale, chosen.velocity_weight)
    assert error_scale(RecognitionConfig.paper(), tuned) == (paper.error_scale, 0.0)
    assert error_time_constant(RecognitionConfig(), tuned) == paper.error_scale
    # An explicit value still wins over the tuned one.
    assert error_scale(RecognitionConfig(error_path_constant=0.01), tuned)[0] == 0.01
    assert error_scale(RecognitionConfig(velocity_weight=0.5), tuned)[1] == 0.5
    assert support_weight(RecognitionConfig(), tuned) == chosen.support_weight
    assert support_weight(RecognitionConfig.paper(), tuned) == 0.0
    back = load_model_set(save_model_set(tuned, tmp_path / "m"))
    assert back.error_time_constant == tuned.error_time_constant
    assert back.error_path_constant == tuned.error_path_constant
    assert back.velocity_weight == tuned.velocity_weight
    assert back.support_weight == tuned.support_weight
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
    assert trained["time_scale"] > 0 and trained["K"] > 0  # derived from the data
    chosen = trained["tuning"]["chosen"]
    assert trained["error_path_constant"] == chosen["error_scale"]
    assert trained["velocity_weight"] == chosen["velocity_weight"]
    assert trained["error_time_constant"] == trained["tuning"]["chosen_paper"]["error_scale"]


def test_bad_tuning_configs_are_refused():
    with pytest.raises(ValueError, match="folds must be >= 2"):
        TuningConfig(folds=1)
    with pytest.raises(ValueError, match="max_decision_fraction must be in"):
        TuningConfig(max_decision_fraction=0)
    with pytest.raises(ValueError, match="error_time_constants"):
        replace(QUICK, error_time_constants=())
    with pytest.raises(ValueError, match="velocity_weights"):
        replace(QUICK, velocity_weights=(-1.0,))


def test_clp_train_flags_override_the_defaults(folder, tmp_path, capsys):
    out = tmp_path / "m"
    args = ["train", str(folder), "--out", str(out), "--no-tune", "--json"]
    flags = ["--causal-window", "0.12", "--error-path-constant", "0.003", "--velocity-weight", "0"]
    assert main([*args, *flags]) == 0
    trained = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert trained["causal_window_s"] == 0.12
    assert trained["error_path_constant"] == 0.003 and trained["velocity_weight"] == 0.0
    assert trained["tuning"] == {
        "overrides": {"causal_window_s": 0.12, "error_path_constant": 0.003, "velocity_weight": 0.0}
    }
    back = load_model_set(out)
    assert error_scale(RecognitionConfig(), back) == (0.003, 0.0)
    assert main([*args, "--error-path-constant", "0"]) == 1
    assert "error_path_constant must be > 0, got 0.0" in capsys.readouterr().err


def test_folds_fall_back_to_each_actions_recordings_when_starts_go_with_the_action():
    from clp.tuning import _every_action_trains, stratified_folds

    actions = ["A"] * 5 + ["B"] * 5
    groups = np.array([0] * 5 + [1] * 5)  # every A starts in one place, every B in another
    assert not _every_action_trains(actions, assign_folds(groups, 2, seed=0), 2)
    fold = stratified_folds(actions, 3, seed=0)
    assert _every_action_trains(actions, fold, 3)
    for a in ("A", "B"):
        assert sorted(np.bincount(fold[[x == a for x in actions]])) == [1, 2, 2]
