"""Baselines: phase DMP and DTW nearest neighbour (clp.baselines)."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from clp.baselines.dmp import DMPConfig, dmp_rollout, dmp_trace, fit_phase_dmp, train_dmp
from clp.baselines.dtw import DTWConfig, dtw_trace, open_end_costs, train_dtw
from clp.evaluation import Condition, apply_condition, movement_bounds, outcomes_from_traces, trace
from clp.learning import TrainingConfig, demonstration, train_model_set
from clp.primitive import PrimitiveConfig
from clp.recognition import OnlineRecognizer, hypothesis_labels
from clp.recordings import Dataset, Recording
from clp.synthetic import minimum_jerk
from tests.helpers import assert_close

#: Object positions (m) and each action's end point relative to its object.
OBJECTS = {"A": np.array([-0.4, 0.0]), "B": np.array([0.4, 0.0])}
OFFSETS = {"near": np.array([0.0, 0.0]), "over": np.array([0.0, 0.4])}
#: Where every reach starts (± 2 cm): the four goals lie ≥ 50° apart as seen from it.
START = np.array([0.0, 0.2])


def reach(start, goal, duration, rest=0.3, rate=100.0) -> tuple[np.ndarray, np.ndarray]:
    """Rest, a minimum-jerk straight reach, rest; shape (n,), (n, 2)."""
    t = np.arange(0.0, 2 * rest + duration, 1.0 / rate)
    tau = np.clip((t - rest) / duration, 0.0, 1.0)
    s = minimum_jerk(tau)[:, None]
    return t, start + (goal - start) * s


def separable_dataset(seed: int = 0) -> Dataset:
    """Two actions × two objects 80 cm apart: four goals in distinct directions."""
    rng = np.random.default_rng(seed)
    recs, splits = [], []
    for split, n in (("train", 6), ("test", 3)):
        for a, off in OFFSETS.items():
            for o, pos in OBJECTS.items():
                for k in range(n):
                    start = START + rng.uniform(-0.02, 0.02, 2)
                    t, x = reach(start, pos + off, rng.uniform(0.8, 1.2))
                    x = x + rng.normal(0.0, 3e-4, x.shape)
                    objects = {name: np.tile(p, (len(t), 1)) for name, p in OBJECTS.items()}
                    recs.append(Recording(t, x, objects, a, o, f"{split}/{a}_{o}_{k}"))
                    splits.append(split)
    return Dataset("separable", 100.0, ("A", "B"), tuple(OFFSETS), 2, tuple(recs), tuple(splits))


@pytest.fixture(scope="module")
def separable():
    ds = separable_dataset()
    ms = train_model_set(ds, TrainingConfig(max_epochs=3, patience=1), seed=0)
    return ds, ms


def test_baselines_recognize_a_trivially_separable_set_perfectly(separable):
    ds, ms = separable
    labels = hypothesis_labels(ms.actions, ms.objects)
    dmps = train_dmp(ms, ds.train())
    dtw = train_dtw(ms, ds.train())
    for traces in (
        [dmp_trace(dmps, r) for r in ds.test()],
        [dtw_trace(dtw, r) for r in ds.test()],
    ):
        res = outcomes_from_traces(traces, labels, 4.0)
        assert res.success_rate == 1.0
        assert res.mean_decision_fraction is not None and res.mean_decision_fraction < 1.0
        assert res.confusion[:, -1].sum() == 0


def test_zero_occlusion_is_no_occlusion_for_the_baselines(separable):
    ds, ms = separable
    dmps, dtw = train_dmp(ms, ds.train()), train_dtw(ms, ds.train())
    rec = ds.test()[4]
    for run in (lambda c: dmp_trace(dmps, rec, c), lambda c: dtw_trace(dtw, rec, c)):
        plain = run(Condition())
        for scen in ("begin", "middle", "end"):
            assert_close(run(Condition(scen, 0.0)).errors, plain.errors)


def test_dmp_learned_from_one_demonstration_reproduces_it(separable):
    ds, ms = separable
    rec = ds.train()[0]
    demo = demonstration(rec, ms.onset_speed, ms.smoothing)
    prim = PrimitiveConfig(K=ms.primitive.K, D=ms.primitive.D, dt=float(np.median(np.diff(demo.t))))
    model = fit_phase_dmp([demo], np.zeros(2), prim.K, prim.D, DMPConfig(n_basis=50))
    x = dmp_rollout([model], np.zeros((1, 2)), demo.x[0], demo.v[0], 0.0, len(demo.t) - 1, prim)
    # Semi-implicit Euler at the data's step: within 1 mm of a ~45-cm reach.
    assert np.abs(x[:, 0] - demo.x).max() < 1e-3


def _detection_row(ms, rec, condition) -> int:
    """The sample at which the CLP recognizer, fed one sample at a time, starts."""
    t, x, _ = apply_condition(rec.t, rec.wrist, movement_bounds(rec.t, rec.wrist, ms), condition)
    online = OnlineRecognizer(ms, {o: rec.object_position(o) for o in ms.objects})
    for i, (ti, xi) in enumerate(zip(t, x, strict=True)):
        if online.feed(ti, xi).started:
            return i
    raise AssertionError(f"{rec.name}: the CLP recognizer never started")


def _first_error_row(errors) -> int:
    return int(np.flatnonzero(np.any(errors != 0, axis=1))[0])


@pytest.mark.parametrize("condition", [Condition(), Condition("begin", 0.3), Condition(speed=2.0)])
def test_baselines_stamp_no_error_before_the_causal_onset_detection(separable, condition):
    """The DTW onset test, for both baselines.

    Every row before the sample j at which the CLP recognizer detects the
    onset has zero errors; the backdated samples' errors appear at j itself,
    in the same row as the CLP's (the next one when nothing was seen to
    backdate, after an occlusion at the beginning); so no decision, whatever
    Υ, comes before t_j. (Before the fix DTW stamped them at the backdated
    rows, up to half a causal window before t_j, and the DMP from the true
    onset on.)
    """
    ds, ms = separable
    dmps, dtw = train_dmp(ms, ds.train()), train_dtw(ms, ds.train())
    for rec in ds.test()[::3]:
        j = _detection_row(ms, rec, condition)
        first = _first_error_row(trace(ms, rec, condition).errors)
        assert first == (j + 1 if condition.occlusion == "begin" else j)
        for tr in (dtw_trace(dtw, rec, condition), dmp_trace(dmps, rec, condition)):
            assert tr.onset < tr.t[j]  # the DMP is given a true onset before j
            assert np.all(tr.errors[:j] == 0)
            assert _first_error_row(tr.errors) == first
            for threshold in (1.0 + 1e-9, 1.5, 4.0):
                _, t_decision = tr.decision(threshold)
                assert t_decision is None or t_decision >= tr.t[j]
            # The smallest margin decides at the first row with any.
            assert tr.decision(1.0 + 1e-9)[1] == tr.t[first]


def _reference_costs(obs, weights, templates, lengths, open_begin):
    """Brute-force open-end DTW over every template (the definition)."""
    best = np.full(len(obs), np.inf)
    for k, tmpl in enumerate(templates):
        n = lengths[k]
        cost = np.full((len(obs), n), np.inf)
        for i in range(len(obs)):
            for j in range(n):
                c = weights[i] * np.linalg.norm(obs[i] - tmpl[j])
                if i == 0:
                    cost[i, j] = c if (open_begin or j == 0) else np.inf
                else:
                    cost[i, j] = c + cost[i - 1, max(j - 2, 0) : j + 1].min()
            best[i] = min(best[i], cost[i].min())
    return best


@settings(max_examples=25, deadline=None)
@given(
    seed=st.integers(0, 10_000),
    m=st.integers(1, 7),
    n_templates=st.integers(1, 3),
    open_begin=st.booleans(),
)
def test_open_end_dtw_equals_its_definition(seed, m, n_templates, open_begin):
    rng = np.random.default_rng(seed)
    lengths = rng.integers(1, 6, n_templates)
    templates = np.full((n_templates, lengths.max(), 2), np.nan)
    for k, n in enumerate(lengths):
        templates[k, :n] = rng.normal(size=(n, 2))
    obs = rng.normal(size=(m, 2))
    weights = rng.uniform(0, 2, m)
    got = open_end_costs(obs, weights, templates, lengths.astype(np.int64), open_begin)
    assert_close(got, _reference_costs(obs, weights, templates, lengths, open_begin), atol=1e-12)


def test_open_end_dtw_of_a_template_against_itself_is_zero():
    tmpl = np.cumsum(np.ones((10, 2)), axis=0)
    got = open_end_costs(tmpl, np.ones(10), tmpl[None], np.array([10]), False)
    assert_close(got, np.zeros(10))
    # Twice as fast (every second sample): still aligned exactly by steps of 2.
    got = open_end_costs(tmpl[::2], np.ones(5), tmpl[None], np.array([10]), False)
    assert_close(got, np.zeros(5))


def test_configs_refuse_bad_values():
    with pytest.raises(ValueError, match="n_basis"):
        DMPConfig(n_basis=1)
    with pytest.raises(ValueError, match="final_phase"):
        DMPConfig(final_phase=1.0)
    with pytest.raises(ValueError, match="max_templates"):
        DTWConfig(max_templates=0)
    with pytest.raises(ValueError, match="template_stride"):
        DTWConfig(template_stride=0)
