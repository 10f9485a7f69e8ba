"""The data-support term: distances to the receptive fields, its weight, and how it adds up."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from clp.data_support import DISTANCE_CAP, DataSupport, distances_reference
from clp.learning import support_table
from clp.recognition import RecognitionConfig, recognize
from tests.helpers import assert_close


def objects_of(rec, ms):
    return {o: rec.object_position(o) for o in ms.objects}


def a_centre(model):
    """A trustworthy receptive field's centre in z (input) units."""
    c, _, _, norm_in = support_table(model)
    return c[0] * norm_in


def test_a_state_at_a_centre_is_supported_and_a_far_one_is_capped(small_model_set):
    ms = small_model_set
    model = ms.models[ms.actions[0]].forcing_model
    z = a_centre(model)
    d = ms.dims
    goal = np.array([0.3, -0.2, 0.1])[:d]
    support = DataSupport([model], goal[None], (1.0, 1.0))
    x = np.stack([goal + z[:d], goal + z[:d] + 100.0 * ms.length_scale])
    v = np.stack([z[d:], z[d:]])
    q = support.distances(x, v)
    assert q.shape == (2, 1)
    assert q[0, 0] == pytest.approx(0.0, abs=1e-12)  # the goal-centred state is the centre
    assert q[1, 0] == DISTANCE_CAP
    # s = w · min(q, q_max) / 2
    assert_close(support.increments(x, v, np.array([2.0, 3.0])), [[0.0], [1.5 * DISTANCE_CAP]])


def test_the_best_tempo_brings_the_velocity_to_the_demonstrations(small_model_set):
    ms = small_model_set
    model = ms.models[ms.actions[0]].forcing_model
    z = a_centre(model)
    d = ms.dims
    x, v = z[None, :d], z[None, d:]
    one = DataSupport([model], np.zeros((1, d)), (1.0, 1.0))
    bank = DataSupport([model], np.zeros((1, d)), (0.25, 4.0))
    assert one.distances(x, 2.0 * v)[0, 0] > 0  # twice as fast: off the centre at α = 1
    assert bank.distances(x, 2.0 * v)[0, 0] == pytest.approx(0.0, abs=1e-9)  # α = 2 in range
    assert bank.distances(x, 8.0 * v)[0, 0] > 0  # 8× is beyond the range


def test_the_closed_form_is_the_best_tempo_of_a_fine_bank(small_model_set):
    """The compiled minimum over u = 1/α per field equals brute force over many tempos."""
    ms = small_model_set
    rng = np.random.default_rng(0)
    d = ms.dims
    for action in ms.actions:
        model = ms.models[action].forcing_model
        goal = rng.normal(0, 0.1, d)
        z = a_centre(model)
        x = goal + z[:d] + rng.normal(0, 0.05, (40, d))
        v = z[d:] * rng.uniform(0.2, 5, (40, 1)) + rng.normal(0, 0.05, (40, d))
        fine = np.exp(np.linspace(np.log(0.25), np.log(4.0), 4001))
        closed = DataSupport([model], goal[None], (0.25, 4.0)).distances(x, v)[:, 0]
        brute = distances_reference(model, goal, x, v, fine)
        assert np.all(closed <= brute + 1e-9)  # the continuous minimum is never above
        assert_close(closed, brute, atol=1e-3 * DISTANCE_CAP)


def test_bad_arguments_are_refused(small_model_set):
    model = small_model_set.models[small_model_set.actions[0]].forcing_model
    with pytest.raises(ValueError, match="goals"):
        DataSupport([model], np.zeros((2, 3)), (1.0, 1.0))
    with pytest.raises(ValueError, match="tempo_range"):
        DataSupport([model], np.zeros((1, 3)), (0.0, 1.0))
    with pytest.raises(ValueError, match="support_weight"):
        RecognitionConfig(support_weight=-0.1)


def test_errors_are_the_cumulative_error_plus_mu_times_the_support_term(
    small_dataset, small_model_set
):
    """What the tuning relies on: errors(μ) = (errors(0) + μ · support) / κ."""
    ms = small_model_set
    rec = small_dataset.test()[2]
    objs = objects_of(rec, ms)
    kept = recognize(ms, rec.t, rec.wrist, objs, RecognitionConfig(keep_support=True))
    plain = recognize(ms, rec.t, rec.wrist, objs)
    assert plain.support is None  # μ = 0: not computed
    assert kept.support is not None and kept.support.shape == kept.errors.shape
    assert_close(kept.errors, plain.errors)
    assert np.all(np.diff(kept.support, axis=0) >= 0)  # a sum of non-negative terms
    assert kept.support[-1].max() > 0
    kappa = 0.004
    mixed = recognize(
        ms, rec.t, rec.wrist, objs,
        RecognitionConfig(support_weight=0.3, error_path_constant=kappa),
    )  # fmt: skip
    unit = recognize(ms, rec.t, rec.wrist, objs, RecognitionConfig(error_path_constant=kappa))
    assert_close(mixed.errors, unit.errors + 0.3 * kept.support / kappa, atol=1e-9)


def test_the_support_term_skips_occluded_samples_and_is_causal(small_dataset, small_model_set):
    ms = dataclasses.replace(small_model_set, support_weight=0.1)
    rec = small_dataset.test()[4]
    objs = objects_of(rec, ms)
    n = len(rec.t)
    whole = recognize(ms, rec.t, rec.wrist, objs)
    head = recognize(ms, rec.t[: n // 2], rec.wrist[: n // 2], objs)
    assert_close(head.support, whole.support[: n // 2])
    wrist = rec.wrist.copy()
    wrist[n // 3 : n // 2] = np.nan
    hidden = recognize(ms, rec.t, wrist, objs)
    assert hidden.support is not None
    # Nothing is added while the hand is hidden.
    assert_close(
        hidden.support[n // 3 : n // 2],
        np.repeat(hidden.support[n // 3 - 1][None], n // 2 - n // 3, 0),
    )


def test_the_model_set_carries_its_support_weight(tmp_path, small_model_set):
    from clp.model_io import load_model_set, save_model_set

    ms = dataclasses.replace(small_model_set, support_weight=0.03)
    save_model_set(ms, tmp_path / "m")
    assert load_model_set(tmp_path / "m").support_weight == 0.03
    ms = dataclasses.replace(small_model_set, support_weight=None)
    save_model_set(ms, tmp_path / "n")
    assert load_model_set(tmp_path / "n").support_weight is None


def test_an_observation_that_ends_at_its_onset_adds_nothing(small_dataset, small_model_set):
    """No sample after the onset's: the support term is empty, not an error."""
    ms = dataclasses.replace(small_model_set, support_weight=0.1)
    rec = small_dataset.test()[0]
    objs = objects_of(rec, ms)
    config = RecognitionConfig(onset_backdate=0.0)
    whole = recognize(ms, rec.t, rec.wrist, objs, config)
    j = int(np.searchsorted(rec.t, whole.onset_time))
    cut = recognize(ms, rec.t[: j + 1], rec.wrist[: j + 1], objs, config)
    assert cut.onset_time == whole.onset_time
    assert_close(cut.support, np.zeros_like(cut.support))


def test_a_model_that_learns_more_is_measured_against_its_new_fields(small_model_set):
    """The tables are shared between recognizers, but never stale: a model trained on a
    state far from its fields supports that state afterwards."""
    ms = small_model_set
    model = ms.models[ms.actions[0]].forcing_model.copy()
    d = ms.dims
    z = a_centre(model)
    far = z + 50.0 * np.asarray(model.config.norm_in)  # far from every field
    goal = np.zeros((1, d))
    before = DataSupport([model], goal, (1.0, 1.0)).distances(far[None, :d], far[None, d:])
    assert before[0, 0] == DISTANCE_CAP
    again = DataSupport([model], goal, (1.0, 1.0)).distances(far[None, :d], far[None, d:])
    assert again[0, 0] == DISTANCE_CAP
    for _ in range(20):
        model.update(far, np.zeros(len(model.predict(far))))
    after = DataSupport([model], goal, (1.0, 1.0)).distances(far[None, :d], far[None, d:])
    assert after[0, 0] < 1.0


def test_the_pruned_search_finds_the_minimum_over_every_field(small_model_set):
    """Skipping leaves and fields by their bounds loses nothing: the same q as the closed
    form over every field, exhaustively, along a path that wanders far and back."""
    ms = small_model_set
    rng = np.random.default_rng(1)
    d = ms.dims
    u_lo, u_hi = 1 / 4.0, 1 / 0.25
    for action in ms.actions:
        model = ms.models[action].forcing_model
        c, dm, _, norm_in = support_table(model)
        goal = rng.normal(0, 0.1, d)
        near = c[rng.integers(0, len(c), 100)] * norm_in  # at fields' centres, in z
        near = near + rng.normal(0, 0.05, near.shape) * norm_in
        walk = near[-1] + np.cumsum(rng.normal(0, 0.5, (100, 2 * d)) * norm_in, axis=0)
        path = np.vstack([near, walk, near[::-1]])  # near the fields, far away, and back
        x, v = goal + path[:, :d], path[:, d:]
        pruned = DataSupport([model], goal[None], (0.25, 4.0)).distances(x, v)[:, 0]
        w0 = np.hstack([(x - goal) / norm_in[:d], np.zeros_like(v)])[:, None] - c[None]
        w0[..., d:] = -c[None, :, d:]
        w1 = np.hstack([np.zeros_like(x), v / norm_in[d:]])[:, None, :]
        a = np.einsum("mki,kij,mkj->mk", w0, dm, w0)
        b = np.einsum("mki,kij,mkj->mk", np.broadcast_to(w1, w0.shape), dm, w0)
        g = np.einsum(
            "mki,kij,mkj->mk", np.broadcast_to(w1, w0.shape), dm, np.broadcast_to(w1, w0.shape)
        )
        u = np.clip(np.divide(-b, g, out=np.full_like(b, u_lo), where=g > 0), u_lo, u_hi)
        exhaustive = np.minimum((a + 2 * b * u + g * u * u).min(axis=1), DISTANCE_CAP)
        assert (pruned == DISTANCE_CAP).any() and (pruned < 1).any()  # both regimes visited
        assert_close(pruned, np.maximum(exhaustive, 0.0), atol=1e-9)
