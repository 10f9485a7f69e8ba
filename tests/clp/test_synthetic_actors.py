"""Tests of the multi-actor generator: split by actor, submovements, hesitations, layouts."""

from __future__ import annotations

import collections
import dataclasses
import math

import numpy as np
import pytest

from clp.preprocess import SmoothingConfig, movement_segment, smooth_velocity
from clp.synthetic import ACTIONS, OBJECTS, ProtocolConfig, minimum_jerk
from clp.synthetic_actors import (
    ActorStyle,
    MultiActorConfig,
    actor_entries,
    actor_protocol,
    actor_seeds,
    draw_object_layout,
    generate_actor_recording,
    generate_multi_actor_dataset,
    hesitation_clock,
    is_one_movement,
    synthesize_actor_reach,
)

CONFIG = MultiActorConfig()
SEED = 3
#: Every 4th recording of the committed set's plan: 160 reaches of all 8 actors.
STRIDE = 4


@pytest.fixture(scope="module")
def sample():
    """(entry, recording, noise-free reach) for every STRIDE-th recording of seed 3."""
    entries = actor_entries(CONFIG)
    styles, seeds = actor_seeds(CONFIG, SEED)
    return [
        (e, *generate_actor_recording(CONFIG, styles, e, np.random.default_rng(seeds[k])))
        for k, e in enumerate(entries)
        if k % STRIDE == 0
    ]


def style(**changes) -> ActorStyle:
    """A plain actor: tempo 1, no corrections, no hesitations, no gaps."""
    values = dict(
        name="A1",
        split="train",
        tempo=1.0,
        swing_ratio=0.12,
        swing_peak=0.7,
        speed_skew=0.15,
        correction_probability=0.0,
        second_correction_probability=0.0,
        undershoot=0.1,
        hesitation_probability=0.0,
        marker_noise=0.001,
        marker_noise_correlation=0.4,
        dropouts_per_recording=0.0,
    )
    values.update(changes)
    return ActorStyle(**values)


def reaches(actor: ActorStyle, n: int, seed: int = 0):
    """n noise-free reaches of ``actor`` from random starts to the R(LO) goal region."""
    rng = np.random.default_rng(seed)
    protocol = actor_protocol(CONFIG, actor, CONFIG.protocol.object_positions())
    low, high = protocol.workspace()
    goal = np.array([0.02, -0.085, 0.0])
    return [
        synthesize_actor_reach(CONFIG, actor, protocol, rng, rng.uniform(low, high), goal, "R")
        for _ in range(n)
    ]


def speed_maxima(t: np.ndarray, position: np.ndarray) -> int:
    """Local maxima of the noise-free speed above 5 % of its peak."""
    speed = np.linalg.norm(np.gradient(position, t, axis=0), axis=1)
    inner = speed[1:-1]
    return int(((inner > speed[:-2]) & (inner >= speed[2:]) & (inner > 0.05 * speed.max())).sum())


def actor_of(name: str) -> str:
    return name.split("/", 1)[1].split("_", 1)[0]


# ---------------------------------------------------------------- split and counts


def test_the_split_is_by_actor():
    entries = actor_entries(CONFIG)
    assert len(entries) == 8 * 4 * 2 * 10
    splits = collections.defaultdict(set)
    for e in entries:
        splits[actor_of(e.name)].add(e.split)
        assert e.name.startswith(f"{e.split}/A{e.actor + 1}_{e.action}_{e.object}_")
    assert all(len(s) == 1 for s in splits.values())  # each actor in one split only
    train = {a for a, s in splits.items() if s == {"train"}}
    test = {a for a, s in splits.items() if s == {"test"}}
    assert train == {"A1", "A2", "A3", "A4", "A5"} and test == {"A6", "A7", "A8"}
    counts = collections.Counter((e.split, e.action, e.object) for e in entries)
    for action in ACTIONS:
        for obj in OBJECTS:
            assert counts[("train", action, obj)] == 50 and counts[("test", action, obj)] == 30
    styles, _ = actor_seeds(CONFIG, SEED)
    assert [s.split for s in styles] == ["train"] * 5 + ["test"] * 3


def test_actors_differ_and_stay_in_their_ranges():
    styles, _ = actor_seeds(CONFIG, SEED)
    for field in ("tempo", "swing_ratio", "correction_probability", "marker_noise"):
        values = np.array([getattr(s, field) for s in styles])
        low, high = getattr(CONFIG, field)
        assert (values >= low).all() and (values <= high).all(), field
        assert np.ptp(values) > 0.3 * (high - low), field  # a population, not one actor
    other, _ = actor_seeds(CONFIG, SEED + 1)
    assert other[0].tempo != styles[0].tempo


def test_small_population_dataset():
    small = dataclasses.replace(CONFIG, train_actors=2, test_actors=1, reaches_per_pair=1)
    ds = generate_multi_actor_dataset(small, seed=1)
    assert len(ds.train()) == 16 and len(ds.test()) == 8
    assert {actor_of(r.name) for r in ds.test()} == {"A3"}
    assert [a["name"] for a in ds.generator["actors"]] == ["A1", "A2", "A3"]
    assert MultiActorConfig.from_dict(ds.generator["config"]) == small


# ---------------------------------------------------------------- one reach


def test_plain_reaches_have_one_speed_peak_and_end_on_the_goal():
    for r in reaches(style(), 20):
        assert r.submovement_onsets.size == 1 and r.hesitation_time is None
        assert speed_maxima(r.reach.t, r.reach.position) == 1
        np.testing.assert_allclose(r.reach.position[-1], r.reach.goal, atol=1e-12)
        np.testing.assert_allclose(r.reach.position[0], r.reach.start, atol=1e-12)


def test_corrective_submovements_overlap_and_give_several_speed_peaks():
    corrected = reaches(style(correction_probability=1.0, undershoot=0.15), 40, seed=1)
    peaks = []
    for r in corrected:
        onsets, ends = r.submovement_onsets, r.submovement_ends
        np.testing.assert_allclose(r.reach.position[-1], r.reach.goal, atol=1e-12)
        # each correction begins before the previous submovement has ended
        assert (onsets[1:] < ends[:-1]).all() and (np.diff(onsets) > 0).all()
        assert is_one_movement(r.reach.t, r.reach.position, CONFIG.speed_floor)
        peaks.append(speed_maxima(r.reach.t, r.reach.position))
    assert all(r.submovement_onsets.size >= 2 for r in corrected)
    assert np.mean(np.array(peaks) > 1) > 0.5
    twice = reaches(
        style(correction_probability=1.0, second_correction_probability=1.0), 10, seed=2
    )
    assert max(r.submovement_onsets.size for r in twice) == 3


def test_a_hesitation_is_a_dip_in_the_speed_not_a_stop():
    dips = []
    for r in reaches(style(hesitation_probability=1.0), 20, seed=3):
        t, position = r.reach.t, r.reach.position
        speed = np.linalg.norm(np.gradient(position, t, axis=0), axis=1)
        assert r.hesitation_time is not None
        assert is_one_movement(t, position, CONFIG.speed_floor)
        assert np.interp(r.hesitation_time, t, speed) > CONFIG.speed_floor[1]
        dips.append(speed_maxima(t, position) >= 2)
    assert np.mean(dips) > 0.5


def test_hesitation_clock_rate_is_one_minus_a_gaussian_dip():
    t = np.linspace(0.0, 2.0, 20001)
    clock = hesitation_clock(t, 0.3, 0.9, 0.6, 0.07)
    rate = np.gradient(clock, t)
    expected = np.where(t >= 0.3, 1.0 - 0.6 * np.exp(-(((t - 0.9) / 0.07) ** 2)), 0.0)
    inside = np.abs(t - 0.3) > 1e-3
    np.testing.assert_allclose(rate[inside], expected[inside], atol=1e-6)
    assert clock[t <= 0.3].max() == 0.0
    lost = (t[-1] - 0.3) - clock[-1]
    assert lost == pytest.approx(0.6 * 0.07 * math.sqrt(math.pi), rel=1e-6)


def test_is_one_movement_closed_forms():
    t = np.linspace(0.0, 3.0, 301)
    one = np.outer(minimum_jerk(t - 1.0), [0.5, 0.0, 0.0])
    assert is_one_movement(t, one, (0.01, 0.5))
    # Two separate bells: the speed falls to zero between them.
    two = one + np.outer(minimum_jerk(t - 2.0), [0.1, 0.0, 0.0])
    assert not is_one_movement(t, two, (0.01, 0.05))
    assert is_one_movement(t, two, (0.2, 0.5))  # only the first bell exceeds these


def test_tempo_scales_the_durations():
    slow = [r.reach.movement_duration for r in reaches(style(tempo=1.4), 40, seed=4)]
    fast = [r.reach.movement_duration for r in reaches(style(tempo=0.7), 40, seed=4)]
    assert np.median(slow) / np.median(fast) == pytest.approx(2.0, rel=0.15)
    # ±20 % from trial to trial (the start distances vary too)
    assert 0.15 < np.std(np.log(slow)) < 0.45


# ---------------------------------------------------------------- the committed set's plan


def test_every_reach_is_one_movement_for_the_onset_rule(sample):
    config = SmoothingConfig()
    for entry, rec, reach in sample:
        r = reach.reach
        assert is_one_movement(r.t, r.position, CONFIG.speed_floor), entry.name
        speed = np.linalg.norm(smooth_velocity(rec.t, rec.wrist, config), axis=1)
        onset, end = movement_segment(speed, 0.05)
        # The rule finds the movement: it starts on the slow rise of the first
        # submovement and ends in the slow tail of the last, within 1.5 cm of the goal.
        assert -0.05 < rec.t[onset] - r.onset < 0.25, entry.name
        assert np.linalg.norm(r.position[end] - r.goal) < 0.015, entry.name
        assert np.linalg.norm(r.position[onset] - r.start) < 0.015, entry.name
        movement_end = r.onset + r.movement_duration
        assert 0.3 <= r.onset <= 0.6 and 0.29 <= r.t[-1] - movement_end <= 0.61


def test_speed_profiles_vary_within_and_across_actors(sample):
    peaks = collections.defaultdict(list)
    for entry, _, reach in sample:
        peaks[entry.actor].append(speed_maxima(reach.reach.t, reach.reach.position))
    multi = np.mean([p > 1 for p in np.concatenate(list(peaks.values()))])
    assert 0.15 < multi < 0.7
    per_actor = [np.mean(np.array(p) > 1) for p in peaks.values()]
    assert max(per_actor) - min(per_actor) > 0.15


def test_marker_gaps_are_nan_rows_during_the_movement(sample):
    gapped = 0
    for _, rec, reach in sample:
        missing = np.isnan(rec.wrist).any(axis=1)
        assert np.isnan(rec.wrist[missing]).all(), rec.name  # whole rows
        if missing.any():
            gapped += 1
            times = rec.t[missing]
            assert times.min() >= reach.reach.onset - 1e-9, rec.name
            assert times.max() < reach.reach.onset + reach.reach.movement_duration, rec.name
        for o in OBJECTS:
            assert not np.isnan(rec.objects[o]).any()
    assert 0.2 * len(sample) < gapped < 0.9 * len(sample)


def test_object_positions_vary_per_recording(sample):
    lo = np.array([rec.object_position("LO") for _, rec, _ in sample])
    ro = np.array([rec.object_position("RO") for _, rec, _ in sample])
    separation = ro[:, 1] - lo[:, 1]
    assert separation.min() > 0.18 and separation.max() < 0.44  # 22–40 cm, plus 1-cm jitter
    assert np.ptp(separation) > 0.12
    assert (lo.std(axis=0) > 0.012).all() and (ro.std(axis=0) > 0.012).all()
    middle = (lo + ro) / 2
    assert np.abs(middle[:, 0]).max() < 0.04 + 0.03  # shift + jitter + noise
    # The goal is where the layout puts the object acted on.
    for _, rec, reach in sample:
        assert np.linalg.norm(reach.reach.goal - rec.object_position()) < 0.1


def test_layout_draws_are_centred_on_the_protocol_objects():
    rng = np.random.default_rng(0)
    layouts = [draw_object_layout(CONFIG, rng) for _ in range(400)]
    lo = np.array([lay["LO"] for lay in layouts])
    np.testing.assert_allclose(lo.mean(axis=0), CONFIG.protocol.lo_position, atol=0.006)


# ---------------------------------------------------------------- determinism, config


def test_same_seed_same_recordings_other_seed_other():
    entries = actor_entries(CONFIG)
    first = [actor_seeds(CONFIG, 5), actor_seeds(CONFIG, 5), actor_seeds(CONFIG, 6)]
    recs = [
        generate_actor_recording(CONFIG, styles, entries[9], np.random.default_rng(seeds[9]))[0]
        for styles, seeds in first
    ]
    np.testing.assert_array_equal(recs[0].wrist, recs[1].wrist)
    np.testing.assert_array_equal(recs[0].objects["LO"], recs[1].objects["LO"])
    assert recs[0].n_samples != recs[2].n_samples or not np.allclose(
        recs[0].wrist[:5], recs[2].wrist[:5]
    )


def test_config_round_trip_and_validation():
    assert MultiActorConfig.from_dict(CONFIG.to_dict()) == CONFIG
    assert CONFIG.protocol == ProtocolConfig(duration_jitter=0.2, duration_range=(0.45, 3.0))
    with pytest.raises(ValueError, match=r"unknown MultiActorConfig fields \['actors'\]"):
        MultiActorConfig.from_dict({"actors": 3})
    with pytest.raises(ValueError, match="train_actors must be >= 1, got 0"):
        MultiActorConfig(train_actors=0)
    with pytest.raises(ValueError, match=r"correction_probability must lie in \[0, 1\]"):
        MultiActorConfig(correction_probability=(0.2, 1.2))
    with pytest.raises(ValueError, match=r"hesitation_depth must lie in \[0, 1\)"):
        MultiActorConfig(hesitation_depth=(0.5, 1.0))
    with pytest.raises(ValueError, match="swing_peak ± swing_peak_spread must lie in"):
        MultiActorConfig(swing_peak=(0.6, 0.88))
    with pytest.raises(ValueError, match="tempo must be > 0"):
        MultiActorConfig(tempo=(0.0, 1.0))
    with pytest.raises(ValueError, match="split must be 'train' or 'test'"):
        style(split="validation")
    with pytest.raises(ValueError, match=r"hesitation_probability must lie in \[0, 1\]"):
        style(hesitation_probability=1.5)
