"""Tests of the paper-protocol generator: protocol counts, kinematics, determinism."""

from __future__ import annotations

import collections
import dataclasses
import json
from pathlib import Path

import numpy as np
import pytest
from scipy.signal import savgol_filter

from clp.recordings import Recording, format_recording, read_dataset, read_recording
from clp.synthetic import (
    ACTIONS,
    APPROACH_SIDES,
    OBJECTS,
    ProtocolConfig,
    generate_dataset,
    generate_recording,
    marker_noise,
    minimum_jerk,
    protocol_entries,
    reach_goal,
    swing_profile,
    synthesize_reach,
    training_starts,
)
from clp.synthetic_actors import (
    MultiActorConfig,
    actor_entries,
    actor_seeds,
    generate_actor_recording,
)

ROOT = Path(__file__).resolve().parents[2]
COMMITTED = {
    "paper-protocol": (ProtocolConfig(), 0),
    "paper-protocol-variant": (ProtocolConfig.variant(), 1),
    "paper-protocol-tempo": (ProtocolConfig.tempo(), 2),
}
#: Decimals of the committed CSVs (server.cli.commands.data.GENERATED_DECIMALS).
COMMITTED_DECIMALS = 3


@pytest.fixture(scope="module")
def dataset():
    return generate_dataset(ProtocolConfig(), seed=0)


@pytest.fixture(scope="module")
def variant_dataset():
    return generate_dataset(ProtocolConfig.variant(), seed=1)


def smoothed_speed(rec: Recording) -> np.ndarray:
    """Speed (m/s) of the wrist from a 25-sample cubic Savitzky–Golay derivative."""
    velocity = savgol_filter(rec.wrist, 25, 3, deriv=1, delta=1.0 / 100.0, axis=0)
    return np.linalg.norm(velocity, axis=1)


def rest_mean(rec: Recording, seconds: float, end: bool) -> np.ndarray:
    k = int(seconds * 100)
    part = rec.wrist[-k:] if end else rec.wrist[:k]
    return part.mean(axis=0)


# ---------------------------------------------------------------- protocol


def test_counts_per_split_action_and_object(dataset):
    counts = collections.Counter(
        (s, r.action, r.object) for r, s in zip(dataset.recordings, dataset.splits, strict=True)
    )
    for action in ACTIONS:
        assert len(dataset.select(split="train", action=action)) == 108
        for obj in OBJECTS:
            assert counts[("train", action, obj)] == 54
            assert counts[("test", action, obj)] == 25
    assert len(dataset.train()) == 432 and len(dataset.test()) == 200
    assert dataset.rate_hz == 100.0 and dataset.dims == 3
    assert dataset.objects == ("LO", "RO") and dataset.actions == ("L", "R", "T", "B")


def test_training_grid_is_3x3x3_over_the_papers_workspace():
    starts = training_starts(ProtocolConfig())
    assert starts.shape == (27, 3)
    for axis, values in enumerate([(0.2, 0.4, 0.6), (-0.3, 0.0, 0.3), (-0.3, 0.0, 0.3)]):
        np.testing.assert_allclose(np.unique(starts[:, axis]), values, atol=1e-12)
    names = [e.name for e in protocol_entries(ProtocolConfig()) if e.split == "train"]
    assert len(set(names)) == 432 and "train/R_LO_p13_r1" in names


def test_each_grid_point_has_two_repetitions_per_object_and_action():
    entries = [e for e in protocol_entries(ProtocolConfig()) if e.split == "train"]
    per_point = collections.Counter((e.action, e.object, e.grid_point) for e in entries)
    assert set(per_point.values()) == {2}
    assert len(per_point) == 4 * 2 * 27


def test_starts_inside_the_workspace(dataset):
    low, high = ProtocolConfig().workspace()
    np.testing.assert_allclose(low, [0.2, -0.3, -0.3])
    np.testing.assert_allclose(high, [0.6, 0.3, 0.3])
    starts = np.array([rest_mean(r, 0.25, end=False) for r in dataset.recordings])
    tolerance = 0.003  # noise on a 25-sample mean of the rest
    assert (starts >= low - tolerance).all() and (starts <= high + tolerance).all()
    test_starts = starts[np.array(dataset.splits) == "test"]
    # Uniform random test starts cover the workspace, not just the grid.
    assert np.ptp(test_starts, axis=0).min() > 0.3
    assert not np.isin(np.round(test_starts[:, 0], 2), [0.2, 0.4, 0.6]).all()


def test_training_starts_scatter_around_their_grid_points(dataset):
    grid = training_starts(ProtocolConfig())
    entries = protocol_entries(ProtocolConfig())
    offsets = [
        rest_mean(r, 0.25, end=False) - grid[e.grid_point]
        for r, e in zip(dataset.recordings, entries, strict=True)
        if e.split == "train"
    ]
    distance = np.linalg.norm(offsets, axis=1)
    assert distance.max() < 0.08
    assert 0.005 < np.median(distance) < 0.04


def test_reaches_end_on_the_approach_side_of_the_object(dataset):
    for rec in dataset.recordings:
        end = rest_mean(rec, 0.25, end=True) - rec.object_position()
        side = np.array(APPROACH_SIDES[rec.action])
        along = end @ side
        across = np.linalg.norm(end[1:] - along * side[1:])
        assert 0.035 < along < 0.095, rec.name
        assert across < 0.5 * along, rec.name
        assert 0.0 < end[0] < 0.04, rec.name  # the wrist stays on the actor's side


def test_peak_speeds_are_those_of_a_human_arm(dataset):
    peaks = np.array([smoothed_speed(r).max() for r in dataset.recordings])
    assert peaks.min() > 0.35 and peaks.max() < 1.8
    assert 0.6 < np.median(peaks) < 1.2
    assert np.percentile(peaks, 90) / np.percentile(peaks, 10) > 1.4  # trial-to-trial variety


def test_speed_profile_has_a_single_dominant_peak(dataset):
    for rec in dataset.recordings:
        speed = smoothed_speed(rec)
        fast = np.flatnonzero(speed > 0.6 * speed.max())
        # no dip below 30 % of the peak between the first and last time above 60 %
        assert speed[fast[0] : fast[-1] + 1].min() > 0.3 * speed.max(), rec.name
        assert (fast[-1] - fast[0]) * 0.01 < 0.8, rec.name


def test_noise_free_speed_is_a_skewed_bell():
    cfg = ProtocolConfig()
    for k, entry in enumerate(protocol_entries(cfg)[::37]):
        _, reach = generate_recording(cfg, entry, np.random.default_rng(k))
        speed = np.linalg.norm(np.gradient(reach.position, reach.t, axis=0), axis=1)
        inner = speed[1:-1]
        is_max = (inner > speed[:-2]) & (inner >= speed[2:]) & (inner > 0.01 * speed.max())
        maxima = np.flatnonzero(is_max) + 1
        assert maxima.size == 1, entry.name
        at = (reach.t[maxima[0]] - reach.onset) / reach.movement_duration
        assert 0.35 < at < 0.52


def test_rest_at_both_ends(dataset):
    for rec in dataset.recordings:
        for part in (slice(0, 29), slice(-29, None)):
            position = rec.wrist[part]
            drift = np.linalg.norm(position[:10].mean(axis=0) - position[-10:].mean(axis=0))
            assert drift < 0.005, rec.name
        # Still, but not frozen: the rest carries the marker noise.
        assert rec.wrist[:20].std(axis=0).min() > 2e-4
    cfg = ProtocolConfig()
    entries = protocol_entries(cfg)
    children = np.random.SeedSequence(0).spawn(len(entries))
    for k in range(0, len(entries), 7):
        rec, reach = generate_recording(cfg, entries[k], np.random.default_rng(children[k]))
        np.testing.assert_array_equal(rec.wrist, dataset.recordings[k].wrist)
        rest_after = reach.t[-1] - reach.onset - reach.movement_duration
        assert 0.3 <= reach.onset <= 0.6 and 0.29 <= rest_after <= 0.61
        # The paper's onset threshold: at rest, the smoothed speed stays below 0.05 m/s.
        speed = smoothed_speed(rec)
        half = 12  # half the filter window: samples that see only the rest
        begin = np.searchsorted(rec.t, reach.onset)
        end = np.searchsorted(rec.t, reach.onset + reach.movement_duration)
        assert speed[half : begin - half].max() < 0.05, rec.name
        assert speed[end + half : -half].max() < 0.05, rec.name
        assert speed.max() > 0.3


def test_durations_scale_with_distance():
    cfg = ProtocolConfig()
    rng = np.random.default_rng(0)
    goal = np.array([0.02, -0.085, 0.0])
    near = [synthesize_reach(cfg, rng, [0.22, -0.1, 0.0], goal, "R") for _ in range(20)]
    far = [synthesize_reach(cfg, rng, [0.6, 0.3, 0.3], goal, "R") for _ in range(20)]
    near_d = np.array([r.movement_duration for r in near])
    far_d = np.array([r.movement_duration for r in far])
    assert far_d.mean() > near_d.mean() + 0.3
    assert near_d.min() >= 0.8 and far_d.max() <= 1.6
    assert np.std(far_d) > 0.03  # durations vary from trial to trial


def test_marker_noise_level_and_correlation(dataset):
    residual = np.concatenate(
        [r.objects[o] - r.object_position(o) for r in dataset.recordings[:100] for o in OBJECTS]
    )
    assert residual.std() == pytest.approx(0.001, rel=0.1)
    noise = marker_noise(np.random.default_rng(0), 20000, 0.0015, 0.6)
    assert noise.std() == pytest.approx(0.0015, rel=0.05)
    lag1 = np.corrcoef(noise[:-1, 0], noise[1:, 0])[0, 1]
    assert lag1 == pytest.approx(0.6, abs=0.03)


def test_objects_are_where_the_config_puts_them(dataset):
    positions = np.array([r.object_position("LO") for r in dataset.recordings])
    np.testing.assert_allclose(positions.mean(axis=0), [0.0, -0.15, 0.0], atol=5e-4)
    positions = np.array([r.object_position("RO") for r in dataset.recordings])
    np.testing.assert_allclose(positions.mean(axis=0), [0.0, 0.15, 0.0], atol=5e-4)


# ---------------------------------------------------------------- difficulty


def test_r_lo_and_l_ro_begin_alike_and_end_apart():
    """Both head to the space between the objects; they part only late."""
    cfg = ProtocolConfig()
    centres = cfg.object_positions()
    start = np.array([0.45, 0.0, 0.05])
    gaps_early, gaps_end = [], []
    for seed in range(20):
        rng = np.random.default_rng(seed)
        a = synthesize_reach(cfg, rng, start, reach_goal(cfg, rng, "R", centres["LO"]), "R")
        b = synthesize_reach(cfg, rng, start, reach_goal(cfg, rng, "L", centres["RO"]), "L")

        def at(reach, fraction):
            t = reach.onset + fraction * reach.movement_duration
            return np.array([np.interp(t, reach.t, reach.position[:, k]) for k in range(3)])

        gaps_early.append(np.linalg.norm(at(a, 0.3) - at(b, 0.3)))
        gaps_end.append(np.linalg.norm(a.goal - b.goal))
    assert np.mean(gaps_early) < 0.25 * np.mean(gaps_end)


def test_curvature_develops_progressively():
    """The path leaves along the line to the goal; the swing is largest late."""
    u = np.linspace(0.0, 1.0, 1001)
    for peak in (0.65, 0.7, 0.75):
        phi = swing_profile(u, peak)
        assert phi.max() == pytest.approx(1.0, abs=1e-6)
        assert u[np.argmax(phi)] == pytest.approx(peak, abs=2e-3)
        assert phi[100] < 0.1  # 10 % along the path: hardly any swing yet
        assert np.gradient(phi, u)[-1] < -1.0  # arrives moving into the object's side
    np.testing.assert_allclose(
        minimum_jerk(np.array([-1.0, 0.0, 0.5, 1.0, 2.0])), [0, 0, 0.5, 1, 1]
    )


def test_paths_swing_to_the_approach_side(dataset):
    cfg = ProtocolConfig()
    for k, entry in enumerate(protocol_entries(cfg)[::11]):
        _, reach = generate_recording(cfg, entry, np.random.default_rng(k))
        line = reach.goal - reach.start
        side = np.array(APPROACH_SIDES[entry.action])
        lateral = side - (side @ line) / (line @ line) * line
        if np.linalg.norm(lateral) < 0.5:
            continue  # the line already heads to that side: little detour needed
        rel = reach.position - reach.start
        along = rel @ line / (line @ line)
        deviation = rel - np.outer(along, line)
        assert (deviation @ lateral).max() > 0.01 * np.linalg.norm(line), entry.name


# ---------------------------------------------------------------- variant, config


def test_variant_is_slower_more_curved_and_noisier(dataset, variant_dataset):
    default, variant = ProtocolConfig(), ProtocolConfig.variant()
    assert variant.swing_ratio > default.swing_ratio
    assert variant.marker_noise > default.marker_noise
    peaks = [
        np.median([smoothed_speed(r).max() for r in d.recordings[::5]])
        for d in (dataset, variant_dataset)
    ]
    assert peaks[1] < 0.9 * peaks[0]
    noise = [
        np.concatenate([r.objects["LO"] - r.object_position("LO") for r in d.recordings[:50]]).std()
        for d in (dataset, variant_dataset)
    ]
    assert noise[1] > 1.4 * noise[0]
    assert len(variant_dataset.train()) == 432 and len(variant_dataset.test()) == 200


def test_config_validation_and_round_trip():
    cfg = ProtocolConfig.variant()
    assert ProtocolConfig.from_dict(cfg.to_dict()) == cfg
    with pytest.raises(ValueError, match="unknown ProtocolConfig fields"):
        ProtocolConfig.from_dict({"speed": 2})
    with pytest.raises(ValueError, match="duration_range must be"):
        ProtocolConfig(duration_range=(1.6, 0.8))
    with pytest.raises(ValueError, match="marker_noise must be >= 0"):
        ProtocolConfig(marker_noise=-0.001)
    with pytest.raises(ValueError, match="swing_peak must lie in"):
        ProtocolConfig(swing_peak=(0.6, 0.95))
    with pytest.raises(ValueError, match="marker_noise_correlation"):
        ProtocolConfig(marker_noise_correlation=1.0)


def test_smaller_protocols_and_dropouts():
    cfg = dataclasses.replace(
        ProtocolConfig(), grid_points=2, repetitions=1, test_per_pair=1, dropouts_per_recording=3.0
    )
    ds = generate_dataset(cfg, seed=5)
    assert len(ds.train()) == 4 * 8 * 2 * 1 and len(ds.test()) == 8
    assert any(np.isnan(r.wrist).any() for r in ds.recordings)
    assert all(not np.isnan(r.wrist[:10]).any() for r in ds.recordings)  # gaps during motion


# ---------------------------------------------------------------- determinism


def test_same_seed_same_data_other_seed_other_data():
    small = dataclasses.replace(ProtocolConfig(), grid_points=2, repetitions=1, test_per_pair=2)
    first, again = generate_dataset(small, seed=7), generate_dataset(small, seed=7)
    other = generate_dataset(small, seed=8)
    for a, b in zip(first.recordings, again.recordings, strict=True):
        np.testing.assert_array_equal(a.t, b.t)
        np.testing.assert_array_equal(a.wrist, b.wrist)
        np.testing.assert_array_equal(a.objects["RO"], b.objects["RO"])
    assert not np.allclose(first.recordings[0].wrist[:5], other.recordings[0].wrist[:5])


@pytest.mark.parametrize("name", sorted(COMMITTED))
def test_committed_datasets_regenerate_byte_identical(name, dataset, variant_dataset):
    folder = ROOT / "recordings" / name
    config, seed = COMMITTED[name]
    fixtures = {"paper-protocol": dataset, "paper-protocol-variant": variant_dataset}
    regenerated = fixtures[name] if name in fixtures else generate_dataset(config, seed=seed)
    committed = read_dataset(folder)
    assert committed.generator["seed"] == seed
    assert ProtocolConfig.from_dict(committed.generator["config"]) == config
    assert [r.name for r in committed.recordings] == [r.name for r in regenerated.recordings]
    for index in (0, 1, 217, 431, 432, 555, 631):
        rec = regenerated.recordings[index]
        expected = (folder / f"{rec.name}.csv").read_bytes()
        assert format_recording(rec, COMMITTED_DECIMALS, regenerated.objects).encode() == expected


def test_committed_multi_actor_set_regenerates_byte_identical():
    folder = ROOT / "recordings" / "multi-actor"
    manifest = json.loads((folder / "manifest.json").read_text(encoding="utf-8"))
    generator = manifest["generator"]
    config, seed = MultiActorConfig(), 3
    assert generator["seed"] == seed and generator["preset"] == "actors"
    assert MultiActorConfig.from_dict(generator["config"]) == config
    entries = actor_entries(config)
    listed = [(r["file"], r["split"], r["action"], r["object"]) for r in manifest["recordings"]]
    assert listed == [(f"{e.name}.csv", e.split, e.action, e.object) for e in entries]
    styles, seeds = actor_seeds(config, seed)
    assert generator["actors"] == [s.to_dict() for s in styles]
    for index in (0, 1, 217, 399, 400, 555, 639):
        rng = np.random.default_rng(seeds[index])
        rec, _ = generate_actor_recording(config, styles, entries[index], rng)
        expected = (folder / f"{rec.name}.csv").read_bytes()
        assert format_recording(rec, COMMITTED_DECIMALS, OBJECTS).encode() == expected


def test_committed_multi_actor_gaps_read_back_as_nan():
    folder = ROOT / "recordings" / "multi-actor"
    config = MultiActorConfig()
    entries = actor_entries(config)
    styles, seeds = actor_seeds(config, 3)
    for k in range(0, len(entries), 7):
        rec, _ = generate_actor_recording(
            config, styles, entries[k], np.random.default_rng(seeds[k])
        )
        if np.isnan(rec.wrist).any():
            committed = read_recording(folder / f"{rec.name}.csv", objects=OBJECTS)
            np.testing.assert_array_equal(
                np.isnan(committed.wrist[:, 0]), np.isnan(rec.wrist[:, 0])
            )
            return
    pytest.fail("no recording with a gap among those looked at")


def test_golden_recording_is_a_committed_test_recording():
    golden = (ROOT / "tests" / "data" / "golden_R_LO.csv").read_bytes()
    committed = (ROOT / "recordings" / "paper-protocol" / "test" / "R_LO_00.csv").read_bytes()
    assert golden == committed


def test_the_tempo_preset_varies_each_reachs_duration_by_about_30_percent():
    config = ProtocolConfig.tempo()
    default = dataclasses.replace(config, duration_jitter=0.1, duration_range=(0.8, 1.6))
    assert default == ProtocolConfig()
    rng = np.random.default_rng(5)
    low, high = config.workspace()
    goal = np.array(config.lo_position)
    durations = {}
    for name, cfg in (("tempo", config), ("default", default)):
        durations[name] = [
            synthesize_reach(cfg, rng, rng.uniform(low, high), goal, "L").movement_duration
            for _ in range(80)
        ]
    assert 0.2 < np.std(np.log(durations["tempo"])) < 0.45
    assert np.std(np.log(durations["tempo"])) > 1.5 * np.std(np.log(durations["default"]))
