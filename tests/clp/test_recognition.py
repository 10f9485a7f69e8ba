"""Online recognition: signals, decisions, causality, occlusion, invariances (eq. 11–12)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from clp.recognition import (
    OnlineRecognizer,
    RecognitionConfig,
    decide,
    decision_margin,
    first_decision,
    recognition_signals,
    recognize,
)
from tests.helpers import assert_close


def objects_of(rec, ms):
    return {o: rec.object_position(o) for o in ms.objects}


def test_signals_are_a_softmax_and_the_rule_compares_errors():
    err = np.array([1.0, 2.0, 4.0])
    rs = recognition_signals(err)
    assert_close(rs, np.exp(-err) / np.exp(-err).sum())
    assert decide(err, 2.0) == 0  # rs0/rs1 = e ≈ 2.72 > 2
    assert decide(err, 3.0) is None
    assert_close(recognition_signals(err + 1000.0), rs)


def test_recognizes_most_small_test_recordings(small_dataset, small_model_set):
    ms = small_model_set
    right = 0
    for rec in small_dataset.test():
        res = recognize(ms, rec.t, rec.wrist, objects_of(rec, ms))
        right += res.decision is not None and res.decision.label == f"{rec.action}({rec.object})"
    assert right / len(small_dataset.test()) >= 0.6


def test_incremental_equals_batch_and_decision_is_sticky(small_dataset, small_model_set):
    ms = small_model_set
    rec = small_dataset.test()[5]
    res = recognize(ms, rec.t, rec.wrist, objects_of(rec, ms))
    online = OnlineRecognizer(ms, objects_of(rec, ms))
    first = None
    for i, (t, x) in enumerate(zip(rec.t, rec.wrist, strict=True)):
        out = online.feed(t, x)
        assert_close(out.signals, res.signals[i])
        if out.decision is not None and first is None:
            first = out.decision
        if first is not None:
            assert out.decision is first


def test_causal_the_future_does_not_change_the_past(small_dataset, small_model_set):
    ms = small_model_set
    rec = small_dataset.test()[3]
    n = len(rec.t)
    wrist = rec.wrist.copy()
    wrist[n // 2 :] += 0.3
    a = recognize(ms, rec.t, rec.wrist, objects_of(rec, ms))
    b = recognize(ms, rec.t, wrist, objects_of(rec, ms))
    assert_close(a.errors[: n // 2], b.errors[: n // 2])


def test_missing_samples_leave_errors_unchanged(small_dataset, small_model_set):
    ms = small_model_set
    rec = small_dataset.test()[2]
    wrist = rec.wrist.copy()
    n = len(rec.t)
    wrist[n // 2 : n // 2 + 20] = np.nan
    res = recognize(ms, rec.t, wrist, objects_of(rec, ms))
    hidden = res.errors[n // 2 : n // 2 + 20]
    assert_close(hidden, np.broadcast_to(res.errors[n // 2 - 1], hidden.shape))


def test_shifting_the_objects_shifts_rollouts_and_keeps_the_decision(
    small_dataset, small_model_set
):
    ms = small_model_set
    shift = np.array([0.05, -0.1, 0.07])
    for rec in small_dataset.test()[::7]:
        objs = objects_of(rec, ms)
        a = recognize(ms, rec.t, rec.wrist, objs)
        b = recognize(ms, rec.t, rec.wrist + shift, {k: v + shift for k, v in objs.items()})
        assert_close(b.rollouts, a.rollouts + shift, atol=1e-9)
        assert (a.decision is None) == (b.decision is None)
        if a.decision is not None:
            assert a.decision.label == b.decision.label
            assert a.decision.t == b.decision.t


def test_decisions_do_not_depend_on_the_sampling_rate(small_dataset, small_model_set):
    ms = small_model_set
    same = 0
    recs = small_dataset.test()[::4]
    for rec in recs:
        t2 = np.arange(rec.t[0], rec.t[-1], 0.005)
        w2 = np.stack([np.interp(t2, rec.t, rec.wrist[:, j]) for j in range(3)], axis=1)
        a = recognize(ms, rec.t, rec.wrist, objects_of(rec, ms)).decision
        b = recognize(ms, t2, w2, objects_of(rec, ms)).decision
        if a is None or b is None:
            same += a is None and b is None
        else:
            same += a.label == b.label and abs(a.t - b.t) < 0.06
    assert same >= len(recs) - 1


@pytest.mark.parametrize("mu", [None, 0.1])
def test_decisions_do_not_depend_on_the_length_unit(small_dataset, small_training_config, mu):
    """The same data in mm: a model set trained on it decides the same (with the default
    recognizer, and with the data-support term weighted by μ = 0.1)."""
    from dataclasses import replace

    from clp.learning import train_model_set
    from clp.recordings import Dataset, Recording

    def scaled(rec: Recording, k: float) -> Recording:
        return replace(rec, wrist=rec.wrist * k, objects={o: p * k for o, p in rec.objects.items()})

    sub = Dataset(
        "sub", small_dataset.rate_hz, small_dataset.objects, small_dataset.actions, 3,
        small_dataset.recordings, small_dataset.splits,
    )  # fmt: skip
    mm = replace(sub, recordings=tuple(scaled(r, 1000.0) for r in sub.recordings))
    ms_m = train_model_set(sub, small_training_config)
    ms_mm = train_model_set(mm, small_training_config)  # the same configuration: no unit in it
    assert ms_mm.length_scale == pytest.approx(1000 * ms_m.length_scale)
    assert ms_mm.onset_speed == pytest.approx(1000 * ms_m.onset_speed)
    assert ms_mm.time_scale == pytest.approx(ms_m.time_scale)
    agree = 0
    tests = sub.test()[::3]
    config = RecognitionConfig(support_weight=mu)
    for rec in tests:
        a = recognize(ms_m, rec.t, rec.wrist, objects_of(rec, ms_m), config).decision
        r2 = scaled(rec, 1000.0)
        b = recognize(ms_mm, r2.t, r2.wrist, objects_of(r2, ms_mm), config).decision
        agree += (a is None and b is None) or (
            a is not None and b is not None and a.label == b.label and abs(a.t - b.t) < 0.03
        )
    assert agree >= len(tests) - 1


def test_bad_input_is_refused(small_model_set):
    ms = small_model_set
    with pytest.raises(ValueError, match="object 'LO' has shape"):
        OnlineRecognizer(ms, {"LO": np.zeros(2), "RO": np.zeros(3)})
    rec = OnlineRecognizer(ms, {"LO": np.zeros(3), "RO": np.ones(3)})
    rec.feed(0.0, np.zeros(3))
    with pytest.raises(ValueError, match="time stamps must increase"):
        rec.feed(0.0, np.zeros(3))
    with pytest.raises(ValueError, match="x has shape"):
        rec.feed(0.01, np.zeros(2))
    with pytest.raises(ValueError, match="threshold must be >= 1"):
        RecognitionConfig(threshold=0.5)


def test_compiled_rollouts_equal_the_reference_step(small_dataset, small_model_set):
    """The recognizer's compiled step is clp.primitive.step with each action's lwpr_forcing."""
    from clp.primitive import PrimitiveState, step
    from clp.recognition import hypotheses

    ms = small_model_set
    rec = small_dataset.test()[1]
    objs = objects_of(rec, ms)
    res = recognize(ms, rec.t, rec.wrist, objs, RecognitionConfig.paper())  # one tempo, α = 1
    hyps = hypotheses(ms, objs)
    goals = np.stack([h.goal for h in hyps])
    x0 = res.rollouts[0]
    online = OnlineRecognizer(ms, objs)
    for t, x in zip(rec.t, rec.wrist, strict=True):
        online.feed(t, x)
        if online.onset_time is not None:
            break
    _, v0 = online.onset_state
    state = PrimitiveState(x0, np.tile(v0, (len(hyps), 1)), goals)
    forcings = {a: ms.forcing(a) for a in ms.actions}

    def forcing(z):
        f = np.empty((len(z), 3))
        s = np.empty(len(z))
        for a in ms.actions:
            idx = [i for i, h in enumerate(hyps) if h.action == a]
            f[idx], s[idx] = forcings[a](z[idx])
        return f, s

    for k in range(1, min(60, len(res.rollouts))):
        step(state, forcing, ms.primitive)
        assert_close(state.x, res.rollouts[k], atol=1e-10)


@pytest.mark.parametrize("gap", [False, True])
@pytest.mark.parametrize("mu", [None, 0.1])
def test_batch_path_equals_feeding_sample_by_sample(small_dataset, small_model_set, gap, mu):
    ms = dataclasses.replace(small_model_set, support_weight=mu)
    for rec in small_dataset.test()[::5]:
        wrist = rec.wrist.copy()
        if gap:
            n = len(rec.t)
            wrist[n // 3 : n // 3 + 25] = np.nan
        objs = objects_of(rec, ms)
        batch = recognize(ms, rec.t, wrist, objs)
        online = OnlineRecognizer(ms, objs)
        rows = [online.feed(t, x) for t, x in zip(rec.t, wrist, strict=True)]
        assert_close(batch.errors, np.stack([r.errors for r in rows]), atol=1e-9)
        assert (batch.decision is None) == (online.decision is None)
        if batch.decision is not None:
            assert batch.decision.label == online.decision.label
            assert batch.decision.t == online.decision.t
        assert batch.onset_time == online.onset_time
        assert_close(batch.rollouts, online.simulate_until(float(rec.t[-1])))


def test_a_single_hypothesis_is_decided_at_once_in_both_paths(small_dataset, small_model_set):
    ms = dataclasses.replace(
        small_model_set,
        actions=small_model_set.actions[:1],
        models={a: small_model_set.models[a] for a in small_model_set.actions[:1]},
    )
    rec = small_dataset.test()[0]
    objs = dict(list(objects_of(rec, ms).items())[:1])
    batch = recognize(ms, rec.t, rec.wrist, objs)
    online = OnlineRecognizer(ms, objs)
    for t, x in zip(rec.t, rec.wrist, strict=True):
        online.feed(t, x)
    assert batch.decision is not None and online.decision is not None
    assert batch.decision.t == online.decision.t
    assert batch.decision.t == pytest.approx(batch.onset_time, abs=0.2)


def test_decisions_do_not_depend_on_the_time_unit(small_dataset, small_training_config):
    """Every recording twice as slow (time stamps × 2): the derived time scale doubles, K
    and D scale with it, and the model set decides the same, twice as late."""
    from dataclasses import replace

    from clp.learning import train_model_set

    slow = replace(
        small_dataset, recordings=tuple(replace(r, t=2 * r.t) for r in small_dataset.recordings)
    )
    ms_1 = train_model_set(small_dataset, small_training_config)
    ms_2 = train_model_set(slow, small_training_config)
    assert ms_2.time_scale == pytest.approx(2 * ms_1.time_scale, rel=0.02)
    assert ms_2.primitive.K == pytest.approx(ms_1.primitive.K / 4, rel=0.05)
    assert ms_2.onset_speed == pytest.approx(ms_1.onset_speed / 2, rel=0.05)
    agree = 0
    tests = small_dataset.test()
    for rec in tests:
        a = recognize(ms_1, rec.t, rec.wrist, objects_of(rec, ms_1)).decision
        b = recognize(ms_2, 2 * rec.t, rec.wrist, objects_of(rec, ms_2)).decision
        agree += (a is None and b is None) or (
            a is not None and b is not None and a.label == b.label and abs(b.t - 2 * a.t) < 0.1
        )
    assert agree >= 0.85 * len(tests)


@pytest.mark.parametrize("threshold", [1.05, 1.5, 4.0])
def test_batch_and_fed_decisions_agree_at_any_threshold(small_dataset, small_model_set, threshold):
    """The rule is tested once per row in both paths (replayed onset samples included)."""
    ms = small_model_set
    config = RecognitionConfig(threshold=threshold, error_path_constant=0.0005)
    for rec in small_dataset.test()[::3]:
        objs = objects_of(rec, ms)
        batch = recognize(ms, rec.t, rec.wrist, objs, config)
        online = OnlineRecognizer(ms, objs, config)
        for t, x in zip(rec.t, rec.wrist, strict=True):
            online.feed(t, x)
        assert (batch.decision is None) == (online.decision is None)
        if batch.decision is not None:
            assert (batch.decision.label, batch.decision.t) == (
                online.decision.label,
                online.decision.t,
            )


def test_stopping_at_the_decision_reports_what_was_known_then(small_dataset, small_model_set):
    ms = small_model_set
    rec = small_dataset.test()[0]
    objs = objects_of(rec, ms)
    stopped = recognize(ms, rec.t, rec.wrist, objs, stop_at_decision=True)
    assert stopped.decision is not None
    online = OnlineRecognizer(ms, objs)
    for t, x in zip(rec.t, rec.wrist, strict=True):
        online.feed(t, x)
        if online.decision is not None:
            break
    assert stopped.t[-1] == online.decision.t
    assert_close(stopped.tempos, online.tempos)
    assert_close(stopped.rollouts, online.rollouts)


def test_infinite_settings_are_refused():
    with pytest.raises(ValueError, match="tempo_range"):
        RecognitionConfig(tempo_range=(0.25, np.inf))
    with pytest.raises(ValueError, match="error_path_constant must be > 0 and finite"):
        RecognitionConfig(error_path_constant=np.inf)


def test_a_model_set_trained_at_twice_the_rate_decides_the_same(
    small_dataset, small_training_config
):
    """Every recording resampled at 200 Hz (from 100 Hz): the same configuration learns a
    model set that decides as the 100-Hz one does, within a tolerance: the small 6-epoch
    models are far from converged, and the derivatives of the resampled data differ
    slightly (26 of 32 agree when measured)."""
    from dataclasses import replace

    from clp.learning import train_model_set

    def resampled(rec):
        t2 = np.arange(rec.t[0], rec.t[-1] + 1e-9, 0.005)

        def at(a):
            return np.stack([np.interp(t2, rec.t, a[:, j]) for j in range(a.shape[1])], axis=1)

        return replace(
            rec, t=t2, wrist=at(rec.wrist), objects={o: at(p) for o, p in rec.objects.items()}
        )

    fast = replace(small_dataset, recordings=tuple(resampled(r) for r in small_dataset.recordings))
    ms_1 = train_model_set(small_dataset, small_training_config)
    ms_2 = train_model_set(fast, small_training_config)
    assert ms_2.time_scale == pytest.approx(ms_1.time_scale, rel=0.02)
    agree = 0
    tests = small_dataset.test()
    for rec, rec2 in zip(tests, fast.test(), strict=True):
        a = recognize(ms_1, rec.t, rec.wrist, objects_of(rec, ms_1)).decision
        b = recognize(ms_2, rec2.t, rec2.wrist, objects_of(rec2, ms_2)).decision
        agree += (a is None and b is None) or (
            a is not None and b is not None and a.label == b.label and abs(b.t - a.t) < 0.1
        )
    assert agree >= 0.75 * len(tests)


def test_labels_are_formatted_and_parsed_in_one_place():
    from clp.recordings import format_label, parse_label

    assert format_label("L", "LO") == "L(LO)"
    for action, obj in (("L", "LO"), ("Multi_Models_1", "O"), ("reach", "cup 2")):
        assert parse_label(format_label(action, obj)) == (action, obj)
    for bad in ("L", "L(LO", "(LO)", "L()", "L(L(O))", "LLO)"):
        with pytest.raises(ValueError, match="not a hypothesis label"):
            parse_label(bad)


def test_the_threshold_rule_compares_the_two_smallest_errors():
    errors = np.array([[0.0, 0.5, 9.0], [3.0, 0.2, 1.0], [np.nan, 1.0, 2.0], [5.0, 0.0, 1.5]])
    np.testing.assert_allclose(decision_margin(errors)[[0, 1, 3]], [0.5, 0.8, 1.5])
    # rs_top1 / rs_top2 = exp(margin) > Υ: the first row over log Υ, NaN never decides.
    assert first_decision(errors, 2.0) == 1  # exp(0.8) = 2.23 > 2
    assert first_decision(errors, 4.0) == 3  # exp(1.5) = 4.48 > 4
    assert first_decision(errors, 5.0) is None
    assert first_decision(errors, np.array([1.5, 9.0, 1.0, 9.0])) == 0  # one Υ per row
    assert decide(errors[1], 2.0) == 1 and decide(errors[1], 4.0) is None
    assert decision_margin(np.zeros((3, 1))).tolist() == [np.inf] * 3  # nothing to compare
    assert decide(np.array([7.0]), 4.0) == 0
