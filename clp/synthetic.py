"""A synthetic data set following the paper's recording protocol (§III-B).

Two objects, LO and RO, and four actions, L, R, T, B: reach the object from the
actor's left (−y), right (+y), top (+z) or bottom (−z). Training starts lie on
a 3×3×3 grid spanning ±30 cm left/right and up/down and 20–60 cm outward (+x)
from the midpoint of the object centres; two repetitions per start point and
object give 108 training recordings per action. The test split has 25
recordings per action–object pair from uniform random starts in the same
workspace. 100 Hz, metres, scene frame (see ``docs/recordings.md``).

The motion model of one reach (all parameters in :class:`ProtocolConfig`):

* the path is γ(u) = x₀ + (g − x₀) u + A n φ(u) + w ψ(u), u ∈ [0, 1]: the
  straight line to the goal g, a *swing* of amplitude A toward the approach
  side n (orthogonal to the line) whose profile φ(u) = c u^a (1 − u) peaks
  late (u ≈ 0.65–0.75, a ≥ 2), and a small random *wobble* w ψ(u),
  ψ = 16 u²(1 − u)². φ′(0) = 0, so every reach leaves along the line to its
  goal and the curvature develops progressively: R(LO) and L(RO) both start
  toward the space between the objects, and only later swing apart;
  φ′(1) ≠ 0, so the hand arrives moving into the object's side;
* the hand moves along γ with the minimum-jerk profile in arc length,
  σ(t) = L s(τ), s(τ) = 10τ³ − 15τ⁴ + 6τ⁵ (Flash & Hogan 1985), with a mild
  time warp τ = u + β u(1 − u) that puts the speed peak at 40–50 % of the
  movement as in human reaches: a bell-shaped speed with one peak;
* the duration grows with the path length L (T = T₀ + k L, log-normal
  trial-to-trial jitter, clipped), giving peak speeds of 0.5–1.5 m/s;
* the hand rests at the start and at the goal for 0.3–0.6 s each;
* every marker gets Gaussian, slightly autocorrelated (AR(1)) noise of
  about 1 mm.

The goal g is the object centre plus an approach offset of 5.5–7.5 cm toward
the approach side, 2 cm toward the actor (the wrist marker sits behind the
hand) and a few millimetres of scatter.

Everything is deterministic for a seed: every recording draws from its own
``numpy.random.SeedSequence`` child, in the fixed order of
:func:`protocol_entries`.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from clp.recordings import Dataset, Recording

Array = NDArray[np.float64]

#: Actions, named from the actor's side.
ACTIONS: tuple[str, ...] = ("L", "R", "T", "B")
#: Objects: on the actor's left and right.
OBJECTS: tuple[str, ...] = ("LO", "RO")
#: Unit vector from the object centre toward the side each action reaches.
APPROACH_SIDES: Mapping[str, tuple[float, float, float]] = {
    "L": (0.0, -1.0, 0.0),
    "R": (0.0, 1.0, 0.0),
    "T": (0.0, 0.0, 1.0),
    "B": (0.0, 0.0, -1.0),
}

_Range = tuple[float, float]
_Vec = tuple[float, float, float]


def _check_range(name: str, value: _Range, low: float = 0.0, strict: bool = False) -> None:
    if len(value) != 2 or not value[0] <= value[1]:
        raise ValueError(f"{name} must be (low, high) with low <= high, got {value}")
    if (value[0] <= low) if strict else (value[0] < low):
        raise ValueError(f"{name} must be {'>' if strict else '>='} {low}, got {value}")


@dataclass(frozen=True)
class ProtocolConfig:
    """Every parameter of the protocol and of the motion model.

    Positions are in the scene frame (m): z up, x from the robot toward the
    actor, y to the actor's right; the origin is the midpoint of the object
    centres, which sit 30 cm apart on posts between the robot (at −x, about
    0.35 m away) and the actor (at +x, about 0.8 m away), at the height of the
    actor's lower chest. Ranges ``(low, high)`` are sampled uniformly.
    """

    rate_hz: float = 100.0
    """Sampling rate (Hz): the VisualEyez tracker of the paper."""
    lo_position: _Vec = (0.0, -0.15, 0.0)
    """Centre of the left object LO (on the actor's left, −y)."""
    ro_position: _Vec = (0.0, 0.15, 0.0)
    """Centre of the right object RO (+y); 30 cm from LO."""
    workspace_outward: _Range = (0.20, 0.60)
    """Start x relative to the object midpoint (m): 20–60 cm toward the actor."""
    workspace_lateral: _Range = (-0.30, 0.30)
    """Start y relative to the object midpoint (m): ±30 cm left/right."""
    workspace_vertical: _Range = (-0.30, 0.30)
    """Start z relative to the object midpoint (m): ±30 cm up/down."""
    grid_points: int = 3
    """Training start points per workspace axis (3 → 27 points)."""
    repetitions: int = 2
    """Training repetitions per start point, object and action."""
    test_per_pair: int = 25
    """Test recordings per action–object pair, from uniform random starts."""
    start_jitter: float = 0.015
    """Std (m) of where the actor actually puts the hand around a grid point
    (clipped to the workspace)."""
    approach_offset: _Range = (0.055, 0.075)
    """Distance (m) of the final wrist position from the object centre, toward
    the approach side."""
    goal_outward: float = 0.02
    """Final wrist position this far (m) toward the actor (+x) from the
    object centre: the marker sits on the wrist, behind the hand."""
    goal_scatter: float = 0.005
    """Std (m) per axis of the final position around its nominal place."""
    duration_base: float = 0.55
    """T₀ (s) of the movement duration T = T₀ + k·L."""
    duration_per_metre: float = 1.0
    """k (s/m) of the movement duration T = T₀ + k·L, L the path length."""
    duration_jitter: float = 0.10
    """Std of log T across trials (≈ relative std of the duration)."""
    duration_range: _Range = (0.8, 1.6)
    """Movement durations are clipped to this range (s)."""
    speed_skew: _Range = (0.0, 0.3)
    """β of the time warp τ = u + β u(1 − u); β > 0 moves the speed peak
    earlier (β = 0.3 puts it at about 40 % of the movement)."""
    swing_ratio: float = 0.12
    """Mean swing amplitude toward the approach side, as a fraction of the
    start–goal distance (the path's curvature)."""
    swing_ratio_spread: float = 0.04
    """Std of the swing ratio across trials (clipped to [0, 2·swing_ratio])."""
    swing_peak: _Range = (0.65, 0.75)
    """Where along the path (fraction u) the swing is largest."""
    swing_direction_spread: float = 0.25
    """Std (rad, approximately) of the swing direction around the approach side."""
    wobble: float = 0.008
    """Std (m) of a random mid-path deviation orthogonal to the line to the goal."""
    rest_before: _Range = (0.3, 0.6)
    """Still time (s) at the start point before the movement."""
    rest_after: _Range = (0.3, 0.6)
    """Still time (s) at the goal after the movement."""
    marker_noise: float = 0.001
    """Std (m) of the marker noise, per axis, on every marker."""
    marker_noise_correlation: float = 0.4
    """Lag-one autocorrelation of the marker noise (AR(1) coefficient)."""
    dropouts_per_recording: float = 0.0
    """Mean number of wrist-marker gaps per recording (Poisson) during the
    movement; 0 = the marker is always seen."""
    dropout_duration: _Range = (0.03, 0.15)
    """Length (s) of a wrist-marker gap."""

    def __post_init__(self) -> None:
        if not self.rate_hz > 0:
            raise ValueError(f"rate_hz must be > 0, got {self.rate_hz}")
        for name in ("lo_position", "ro_position"):
            if len(getattr(self, name)) != 3:
                raise ValueError(f"{name} must have 3 coordinates, got {getattr(self, name)}")
        if np.allclose(self.lo_position, self.ro_position):
            raise ValueError("lo_position and ro_position must differ")
        _check_range("workspace_outward", self.workspace_outward, strict=True)
        _check_range("workspace_lateral", self.workspace_lateral, low=-np.inf)
        _check_range("workspace_vertical", self.workspace_vertical, low=-np.inf)
        if self.grid_points < 1:
            raise ValueError(f"grid_points must be >= 1, got {self.grid_points}")
        if self.repetitions < 1:
            raise ValueError(f"repetitions must be >= 1, got {self.repetitions}")
        if self.test_per_pair < 0:
            raise ValueError(f"test_per_pair must be >= 0, got {self.test_per_pair}")
        _check_range("approach_offset", self.approach_offset, strict=True)
        _check_range("duration_range", self.duration_range, strict=True)
        _check_range("rest_before", self.rest_before)
        _check_range("rest_after", self.rest_after)
        _check_range("dropout_duration", self.dropout_duration, strict=True)
        _check_range("speed_skew", self.speed_skew, low=-0.9)
        if self.speed_skew[1] > 0.9:
            raise ValueError(f"speed_skew must lie in [-0.9, 0.9], got {self.speed_skew}")
        _check_range("swing_peak", self.swing_peak, low=0.5)
        if self.swing_peak[1] > 0.9:
            raise ValueError(f"swing_peak must lie in [0.5, 0.9], got {self.swing_peak}")
        if not self.duration_per_metre >= 0 or not self.duration_base >= 0:
            raise ValueError("duration_base and duration_per_metre must be >= 0")
        if not 0 <= self.marker_noise_correlation < 1:
            raise ValueError(
                f"marker_noise_correlation must be in [0, 1), got {self.marker_noise_correlation}"
            )
        for name in (
            "start_jitter",
            "goal_outward",
            "goal_scatter",
            "duration_jitter",
            "swing_ratio",
            "swing_ratio_spread",
            "swing_direction_spread",
            "wobble",
            "marker_noise",
            "dropouts_per_recording",
        ):
            if not getattr(self, name) >= 0:
                raise ValueError(f"{name} must be >= 0, got {getattr(self, name)}")

    @classmethod
    def variant(cls) -> ProtocolConfig:
        """A second actor: slower, more curved and noisier reaches.

        Durations about 25 % longer (median peak speed 0.75 instead of 0.95 m/s), 1.5× the swing,
        more spread in where the swing peaks and where the hand ends, and 1.6 mm
        of more strongly correlated marker noise (its speed at rest sometimes
        exceeds the paper's 0.05 m/s onset threshold; the default's does not).
        """
        return cls(
            start_jitter=0.02,
            approach_offset=(0.05, 0.08),
            goal_scatter=0.008,
            duration_base=0.7,
            duration_per_metre=1.25,
            duration_jitter=0.15,
            duration_range=(1.0, 2.0),
            speed_skew=(0.0, 0.35),
            swing_ratio=0.18,
            swing_ratio_spread=0.06,
            swing_peak=(0.6, 0.78),
            swing_direction_spread=0.4,
            wobble=0.012,
            marker_noise=0.0016,
            marker_noise_correlation=0.5,
        )

    @classmethod
    def tempo(cls) -> ProtocolConfig:
        """The default actor with a natural tempo variation: each reach's duration varies
        by ±30 % (log-normal std 0.3, instead of 0.1) around T₀ + k·L, within 0.5–3.0 s,
        so that a recognizer meets slower and faster reaches than most demonstrations."""
        return cls(duration_jitter=0.3, duration_range=(0.5, 3.0))

    def object_positions(self) -> dict[str, Array]:
        """Object centres by name, shape (3,) each."""
        return {
            "LO": np.array(self.lo_position, dtype=float),
            "RO": np.array(self.ro_position, dtype=float),
        }

    def workspace(self) -> tuple[Array, Array]:
        """Lower and upper corners (m, scene frame) of the start workspace."""
        mid = (np.array(self.lo_position) + np.array(self.ro_position)) / 2
        ranges = (self.workspace_outward, self.workspace_lateral, self.workspace_vertical)
        low = mid + np.array([r[0] for r in ranges])
        high = mid + np.array([r[1] for r in ranges])
        return low, high

    def to_dict(self) -> dict[str, Any]:
        """JSON-compatible parameters (tuples become lists)."""
        return {
            k: list(v) if isinstance(v, tuple) else v for k, v in dataclasses.asdict(self).items()
        }

    @classmethod
    def from_dict(cls, values: Mapping[str, Any]) -> ProtocolConfig:
        """Inverse of :meth:`to_dict`; unknown keys are an error."""
        fields = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(values) - fields)
        if unknown:
            raise ValueError(f"unknown ProtocolConfig fields {unknown}")
        kwargs: dict[str, Any] = {
            k: tuple(v) if isinstance(v, list) else v for k, v in values.items()
        }
        return cls(**kwargs)


# ---------------------------------------------------------------- motion model


def minimum_jerk(tau: Array) -> Array:
    """s(τ) = 10τ³ − 15τ⁴ + 6τ⁵ for τ clipped to [0, 1] (Flash & Hogan 1985)."""
    t = np.clip(np.asarray(tau, dtype=float), 0.0, 1.0)
    return t**3 * (10.0 + t * (-15.0 + 6.0 * t))


def swing_profile(u: Array, peak: float) -> Array:
    """φ(u) = c u^a (1 − u), a = peak / (1 − peak), scaled so that max φ = φ(peak) = 1.

    φ(0) = φ′(0) = 0 (for peak ≥ 2/3, φ″(0) finite), φ(1) = 0, φ′(1) < 0.
    """
    a = peak / (1.0 - peak)
    uc = np.clip(np.asarray(u, dtype=float), 0.0, 1.0)
    return uc**a * (1.0 - uc) / (peak**a * (1.0 - peak))


def wobble_profile(u: Array) -> Array:
    """ψ(u) = 16 u²(1 − u)²: 0 with zero slope at both ends, 1 at u = 0.5."""
    uc = np.clip(np.asarray(u, dtype=float), 0.0, 1.0)
    return 16.0 * uc**2 * (1.0 - uc) ** 2


@dataclass(frozen=True, eq=False)
class Reach:
    """One noise-free synthetic reach, rest included."""

    t: Array
    """Time stamps (s) from 0, shape (n,)."""
    position: Array
    """Noise-free wrist positions (m), shape (n, 3)."""
    start: Array
    """Start point x₀ (m), shape (3,)."""
    goal: Array
    """Final point g (m), shape (3,)."""
    onset: float
    """Time (s) the movement starts (end of the first rest)."""
    movement_duration: float
    """Duration T (s) of the movement, rests excluded."""
    swing: Array
    """Swing vector A·n (m), shape (3,): where the path bulges to."""


@dataclass(frozen=True, eq=False)
class ReachPath:
    """The path γ(u) = x₀ + (g − x₀) u + A n φ(u) + w ψ(u) of one reach, u ∈ [0, 1]."""

    start: Array
    """x₀ (m), shape (3,)."""
    goal: Array
    """g (m), shape (3,)."""
    swing: Array
    """Swing vector A·n (m), shape (3,)."""
    peak: float
    """Where along the path (u) the swing is largest."""
    wobble: Array
    """Wobble vector w (m), shape (3,), orthogonal to the line."""
    grid: Array
    """Dense u grid, shape (2049,), for the arc length."""
    arc: Array
    """Arc length (m) at each ``grid`` point, shape (2049,)."""

    @property
    def length(self) -> float:
        """Path length L (m)."""
        return float(self.arc[-1])

    def __call__(self, u: Array) -> Array:
        """γ(u), shape (len(u), 3)."""
        return (
            self.start
            + np.outer(u, self.goal - self.start)
            + np.outer(swing_profile(u, self.peak), self.swing)
            + np.outer(wobble_profile(u), self.wobble)
        )

    def at_arc_length(self, sigma: Array) -> Array:
        """The point at arc length σ (m) from the start, shape (len(σ), 3)."""
        return self(np.interp(sigma, self.arc, self.grid))


def draw_path(
    config: ProtocolConfig, rng: np.random.Generator, start: Array, goal: Array, action: str
) -> ReachPath:
    """Draw one reach's path: the swing toward ``action``'s side and the wobble.

    Raises:
        ValueError: if start and goal coincide.
    """
    x0 = np.asarray(start, dtype=float)
    g = np.asarray(goal, dtype=float)
    line = g - x0
    distance = float(np.linalg.norm(line))
    if distance < 1e-6:
        raise ValueError("start and goal coincide")
    along = line / distance

    side = np.array(APPROACH_SIDES[action]) + rng.normal(0.0, config.swing_direction_spread, 3)
    lateral = side - (side @ along) * along
    ratio = np.clip(
        rng.normal(config.swing_ratio, config.swing_ratio_spread), 0.0, 2.0 * config.swing_ratio
    )
    # The swing shrinks with the approach side's component orthogonal to the line:
    # a side the hand already heads toward needs no detour.
    swing = ratio * distance * lateral / np.linalg.norm(side)
    peak = rng.uniform(*config.swing_peak)
    wobble = rng.normal(0.0, config.wobble, 3)
    wobble -= (wobble @ along) * along
    grid = np.linspace(0.0, 1.0, 2049)
    path = ReachPath(x0, g, swing, float(peak), wobble, grid, np.zeros_like(grid))
    dense = path(grid)
    arc = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(dense, axis=0), axis=1))])
    return dataclasses.replace(path, arc=arc)


def reach_goal(
    config: ProtocolConfig, rng: np.random.Generator, action: str, object_centre: Array
) -> Array:
    """Final wrist position of one reach: object centre + approach offset + scatter."""
    side = np.array(APPROACH_SIDES[action])
    offset = rng.uniform(*config.approach_offset)
    return (
        np.asarray(object_centre, dtype=float)
        + offset * side
        + np.array([config.goal_outward, 0.0, 0.0])
        + rng.normal(0.0, config.goal_scatter, 3)
    )


def synthesize_reach(
    config: ProtocolConfig,
    rng: np.random.Generator,
    start: Array,
    goal: Array,
    action: str,
) -> Reach:
    """One noise-free reach from ``start`` to ``goal`` approaching on ``action``'s side.

    Args:
        config: the motion parameters.
        rng: source of the trial-to-trial variability.
        start: start point x₀ (m), shape (3,).
        goal: final point g (m), shape (3,).
        action: one of :data:`ACTIONS`; sets the swing side.

    Returns:
        The reach, sampled at ``config.rate_hz`` from t = 0.
    """
    x0 = np.asarray(start, dtype=float)
    g = np.asarray(goal, dtype=float)
    path = draw_path(config, rng, x0, g, action)
    skew = rng.uniform(*config.speed_skew)
    rest_before = rng.uniform(*config.rest_before)
    rest_after = rng.uniform(*config.rest_after)
    jitter = rng.normal(0.0, config.duration_jitter)
    duration = (config.duration_base + config.duration_per_metre * path.length) * np.exp(jitter)
    duration = float(np.clip(duration, *config.duration_range))

    dt = 1.0 / config.rate_hz
    n = round((rest_before + duration + rest_after) * config.rate_hz) + 1
    t = np.arange(n, dtype=np.float64) * dt
    phase = np.clip((t - rest_before) / duration, 0.0, 1.0)
    tau = phase + skew * phase * (1.0 - phase)
    position = path.at_arc_length(path.length * minimum_jerk(tau))
    return Reach(
        t=t,
        position=position,
        start=x0,
        goal=g,
        onset=float(rest_before),
        movement_duration=duration,
        swing=path.swing,
    )


def marker_noise(
    rng: np.random.Generator, n: int, sigma: float, correlation: float, dims: int = 3
) -> Array:
    """Stationary AR(1) noise e_k = ρ e_{k−1} + √(1 − ρ²) σ ε_k, shape (n, dims)."""
    eps = rng.normal(0.0, sigma, (n, dims))
    out = np.empty_like(eps)
    out[0] = eps[0]
    scale = np.sqrt(1.0 - correlation**2)
    for k in range(1, n):
        out[k] = correlation * out[k - 1] + scale * eps[k]
    return out


def _dropout_mask(rng: np.random.Generator, config: ProtocolConfig, reach: Reach) -> NDArray:
    mask = np.zeros(reach.t.size, dtype=bool)
    if config.dropouts_per_recording <= 0:
        return mask
    for _ in range(rng.poisson(config.dropouts_per_recording)):
        length = rng.uniform(*config.dropout_duration)
        begin = reach.onset + rng.uniform(0.0, max(reach.movement_duration - length, 0.0))
        mask |= (reach.t >= begin) & (reach.t < begin + length)
    return mask


# ---------------------------------------------------------------- the protocol


def training_starts(config: ProtocolConfig) -> Array:
    """Nominal training start points: the grid over the workspace, shape (k³, 3).

    Ordered with x (outward) slowest, then y, then z.
    """
    low, high = config.workspace()
    axes = [np.linspace(lo, hi, config.grid_points) for lo, hi in zip(low, high, strict=True)]
    if config.grid_points == 1:
        axes = [np.array([(lo + hi) / 2]) for lo, hi in zip(low, high, strict=True)]
    grid = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1)
    return grid.reshape(-1, 3)


@dataclass(frozen=True)
class ProtocolEntry:
    """One planned recording of the protocol."""

    name: str
    """Recording name, e.g. ``"train/R_LO_p13_r1"``."""
    split: str
    """``"train"`` or ``"test"``."""
    action: str
    """Action performed."""
    object: str
    """Object acted on."""
    grid_point: int | None
    """Index into :func:`training_starts` (training only), else None."""


def protocol_entries(config: ProtocolConfig) -> tuple[ProtocolEntry, ...]:
    """The recordings of the protocol, in generation (and manifest) order."""
    entries: list[ProtocolEntry] = []
    n_points = config.grid_points**3
    for action in ACTIONS:
        for p in range(n_points):
            for obj in OBJECTS:
                for r in range(config.repetitions):
                    name = f"train/{action}_{obj}_p{p:02d}_r{r}"
                    entries.append(ProtocolEntry(name, "train", action, obj, p))
    for action in ACTIONS:
        for obj in OBJECTS:
            for k in range(config.test_per_pair):
                entries.append(
                    ProtocolEntry(f"test/{action}_{obj}_{k:02d}", "test", action, obj, None)
                )
    return tuple(entries)


def generate_recording(
    config: ProtocolConfig, entry: ProtocolEntry, rng: np.random.Generator
) -> tuple[Recording, Reach]:
    """One recording of the protocol: the reach plus marker noise (and gaps).

    Returns:
        The recording (noisy, what a tracker would give) and the noise-free reach.
    """
    centres = config.object_positions()
    low, high = config.workspace()
    if entry.grid_point is None:
        start = rng.uniform(low, high)
    else:
        nominal = training_starts(config)[entry.grid_point]
        start = np.clip(nominal + rng.normal(0.0, config.start_jitter, 3), low, high)
    goal = reach_goal(config, rng, entry.action, centres[entry.object])
    reach = synthesize_reach(config, rng, start, goal, entry.action)
    return observe_reach(config, rng, reach, entry.action, entry.object, entry.name), reach


def observe_reach(
    config: ProtocolConfig,
    rng: np.random.Generator,
    reach: Reach,
    action: str,
    object: str,
    name: str,
) -> Recording:
    """What a tracker records of ``reach``: marker noise on the wrist and the objects, and gaps.

    The objects sit at ``config.object_positions()``; the wrist's gaps are NaN rows.
    """
    centres = config.object_positions()
    n = reach.t.size

    def noise() -> Array:
        return marker_noise(rng, n, config.marker_noise, config.marker_noise_correlation)

    wrist = reach.position + noise()
    wrist[_dropout_mask(rng, config, reach)] = np.nan
    objects = {o: centres[o] + noise() for o in OBJECTS}
    return Recording(
        t=reach.t, wrist=wrist, objects=objects, action=action, object=object, name=name
    )


def generate_dataset(
    config: ProtocolConfig | None = None,
    seed: int = 0,
    name: str = "paper-protocol",
    description: str | None = None,
) -> Dataset:
    """The paper-protocol data set, deterministic for ``seed``.

    Args:
        config: protocol and motion parameters; defaults to ``ProtocolConfig()``.
        seed: seed of the ``numpy.random.SeedSequence``; recording k uses its
            k-th spawned child, so recordings are independent of each other.
        name: data-set name.
        description: manifest description; a default one says what it is.

    Returns:
        The data set: grid_points³ × 2 objects × repetitions training
        recordings per action (108 with the defaults) and ``test_per_pair``
        test recordings per action–object pair, in :func:`protocol_entries`
        order.
    """
    cfg = ProtocolConfig() if config is None else config
    entries = protocol_entries(cfg)
    children = np.random.SeedSequence(seed).spawn(len(entries))
    recordings = [
        generate_recording(cfg, e, np.random.default_rng(c))[0]
        for e, c in zip(entries, children, strict=True)
    ]
    text = description or (
        "Synthetic reaches following the paper's protocol (§III-B): "
        f"{len(ACTIONS)} actions × {len(OBJECTS)} objects, {cfg.grid_points}³ training "
        f"start points × {cfg.repetitions} repetitions, {cfg.test_per_pair} test "
        "reaches per action–object pair; generated by clp.synthetic."
    )
    return Dataset(
        name=name,
        rate_hz=cfg.rate_hz,
        objects=OBJECTS,
        actions=ACTIONS,
        dims=3,
        recordings=tuple(recordings),
        splits=tuple(e.split for e in entries),
        description=text,
        generator={"module": "clp.synthetic", "seed": seed, "config": cfg.to_dict()},
    )
