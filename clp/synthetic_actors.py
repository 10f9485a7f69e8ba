"""A harder synthetic data set: several actors, each with their own way of reaching.

The four actions L, R, T, B on the objects LO and RO of :mod:`clp.synthetic`,
performed by a population of simulated actors. Each actor has a *style* — a
set of habits drawn once from a seeded distribution (:class:`ActorStyle`,
drawn by :func:`draw_actor_styles` from the ranges of :class:`MultiActorConfig`)
— and every reach varies around that style. The split is **by actor**: the
training actors' reaches are the training split, the test actors' reaches the
test split, so a recognizer is tested on people it has never seen.

The model of one human reach (everything uniform within its range unless said
otherwise; ``A`` = actor-level draw, ``T`` = trial-level draw):

* **Objects** (T): the midpoint of LO and RO moves by up to ±4 cm (x, y) and
  ±3 cm (z), the objects are 22–40 cm apart along y, and each object moves by
  another 1 cm (std, per axis) on its own. Starts are uniform in the
  workspace of :mod:`clp.synthetic` around the moved midpoint; the goal is the
  object's approach side as there.
* **Path** (A, T): the curved path of :mod:`clp.synthetic`, γ(u) = x₀ +
  (g − x₀) u + A n φ(u) + w ψ(u): human hand paths are roughly straight but
  systematically curved, by an amount that depends on the person and the
  direction (Morasso 1981). Each actor has a mean swing ratio (A: 6–22 % of
  the start–goal distance; T: ± a third of it) and a place where the swing
  peaks (A: u = 0.60–0.78; T: ± 0.05).
* **Speed profile** (A, T): the primary submovement follows the minimum-jerk
  profile in arc length (Flash & Hogan 1985) through the time warp
  τ = p + β p(1 − p), which moves the speed peak earlier (A: the centre of β in
  0–0.35; T: ± 0.1).
* **Tempo** (A, T): the duration T = T₀ + k·L of :mod:`clp.synthetic` times an
  actor's tempo (A: log-uniform in 0.7–1.4×) times a log-normal trial-to-trial
  factor (T: std 0.2, ≈ ±20 %), clipped to 0.45–3.0 s.
* **Corrective submovements** (A, T): with an actor's probability (A: 0–60 %)
  the primary submovement falls short of the goal — by a fraction of the
  distance (A: mean 6–16 %; T: 0.5–1.5× that mean) — and misses it sideways
  with a scatter proportional to its mean speed D/T (std 0.02 s × D/T), as in
  the optimized-submovement model (Meyer et al. 1988) and under
  signal-dependent motor noise (Harris & Wolpert 1998); it falls short by at
  least 2 cm. One or, with an
  actor's probability (A: 0–40 %), two corrective submovements follow, each a
  minimum-jerk displacement added to the movement so far — the vectorial
  superposition of submovements of Flash & Henis (1991) — that begins before
  the previous one has ended (T: at 65–90 % of its duration; overlapping
  submovements, Milner 1992; Novak, Miller & Houk 2002) and lasts 0.25–0.45 s
  times the actor's tempo. The first of two corrections covers 60–80 % of the
  remaining error, the last one ends on the goal. Large corrections give a
  speed profile with two or three peaks; small ones a shoulder on the
  decelerating flank. The submovements overlap and all head toward the
  goal, so the speed does not fall to rest between them: should the
  noise-free speed, once above some threshold between 0.03 and 0.12 m/s, drop
  below it before its last time above it (:func:`is_one_movement`), the
  correction starts 5 % of the previous duration earlier, down to 30 %; a
  correction that still stands apart is merged into the previous
  submovement. The reach is one movement for an onset/end rule on the speed.
* **Hesitation** (A, T): with an actor's probability (A: 0–30 %) the primary
  submovement's clock slows down once, by a Gaussian dip in its rate (depth
  35–70 %, width w = 0.05–0.10 s, centred at 25–60 % of the primary's duration): a
  dip in the speed, not a stop (made 20 % shallower until the speed passes
  the same test). This is a phenomenological model of a pause of the hand,
  not one taken from a particular study.
* **Rests** (T): 0.3–0.6 s still before and after the movement.
* **Markers** (A): AR(1) marker noise on every marker with an actor's level
  (0.7–1.6 mm) and correlation (0.3–0.6), and gaps of the wrist marker —
  NaN rows, empty cells in the CSV — during the movement at an actor's rate
  (A: a Poisson mean of 0–1.5 gaps per recording; T: 0.03–0.15 s each).

References:
    Flash, T. & Hogan, N. (1985). The coordination of arm movements: an
    experimentally confirmed mathematical model. J. Neurosci. 5, 1688–1703.
    Flash, T. & Henis, E. (1991). Arm trajectory modifications during reaching
    towards visual targets. J. Cogn. Neurosci. 3, 220–230.
    Harris, C. M. & Wolpert, D. M. (1998). Signal-dependent noise determines
    motor planning. Nature 394, 780–784.
    Meyer, D. E., Abrams, R. A., Kornblum, S., Wright, C. E. & Smith, J. E. K.
    (1988). Optimality in human motor performance: ideal control of rapid
    aimed movements. Psychol. Rev. 95, 340–370.
    Milner, T. E. (1992). A model for the generation of movements requiring
    endpoint precision. Neuroscience 49, 487–496.
    Morasso, P. (1981). Spatial control of arm movements. Exp. Brain Res. 42,
    223–227.
    Novak, K. E., Miller, L. E. & Houk, J. C. (2002). The use of overlapping
    submovements in the control of rapid hand movements. Exp. Brain Res. 144,
    351–364.

Everything is deterministic for a seed: the styles draw from the first child
of ``numpy.random.SeedSequence(seed)``, and recording k from the k-th child of
its second child, in the order of :func:`actor_entries`.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray
from scipy.special import erf

from clp.recordings import Dataset, Recording
from clp.synthetic import (
    ACTIONS,
    OBJECTS,
    ProtocolConfig,
    Reach,
    _check_range,
    draw_path,
    minimum_jerk,
    observe_reach,
    reach_goal,
)

Array = NDArray[np.float64]

_Range = tuple[float, float]
_Vec = tuple[float, float, float]

#: The shared reach parameters of the multi-actor set: :class:`ProtocolConfig`'s
#: defaults with ±20 % trial-to-trial tempo and a duration range for slow and fast actors.
ACTOR_PROTOCOL = ProtocolConfig(duration_jitter=0.2, duration_range=(0.45, 3.0))


@dataclass(frozen=True)
class ActorStyle:
    """One actor's habits: what stays the same across all of their reaches."""

    name: str
    """Actor name (``A1``, ``A2``, …): the prefix of their recordings' names."""
    split: str
    """``"train"`` or ``"test"``: the split all of this actor's reaches are in."""
    tempo: float
    """Multiplier of the movement duration T₀ + k·L (1.4: 40 % slower than 1)."""
    swing_ratio: float
    """Mean swing toward the approach side, a fraction of the start–goal distance."""
    swing_peak: float
    """Mean place (fraction u of the path) where the swing is largest."""
    speed_skew: float
    """Mean β of the primary submovement's time warp (> 0: earlier speed peak)."""
    correction_probability: float
    """Probability that a reach's primary submovement falls short and is corrected."""
    second_correction_probability: float
    """Probability that a corrected reach needs a second corrective submovement."""
    undershoot: float
    """Mean fraction of the distance by which a corrected primary falls short."""
    hesitation_probability: float
    """Probability that a reach hesitates once (a dip in the speed)."""
    marker_noise: float
    """Std (m) of this actor's marker noise, per axis."""
    marker_noise_correlation: float
    """Lag-one autocorrelation of this actor's marker noise."""
    dropouts_per_recording: float
    """Mean number of wrist-marker gaps per recording (Poisson)."""

    def __post_init__(self) -> None:
        if not self.name:
            raise ValueError("name must be a non-empty string")
        if self.split not in ("train", "test"):
            raise ValueError(f"split must be 'train' or 'test', got {self.split!r}")
        if not self.tempo > 0:
            raise ValueError(f"tempo must be > 0, got {self.tempo}")
        for name in (
            "correction_probability",
            "second_correction_probability",
            "hesitation_probability",
        ):
            if not 0 <= getattr(self, name) <= 1:
                raise ValueError(f"{name} must lie in [0, 1], got {getattr(self, name)}")
        for name in ("swing_ratio", "undershoot", "marker_noise", "dropouts_per_recording"):
            if not getattr(self, name) >= 0:
                raise ValueError(f"{name} must be >= 0, got {getattr(self, name)}")

    def to_dict(self) -> dict[str, Any]:
        """JSON-compatible fields."""
        return dataclasses.asdict(self)


@dataclass(frozen=True)
class MultiActorConfig:
    """The population of actors, the object layouts and the size of the multi-actor set.

    Ranges ``(low, high)`` are sampled uniformly (``tempo`` log-uniformly);
    actor-level ranges are drawn once per actor, trial-level ones per reach.
    """

    protocol: ProtocolConfig = ACTOR_PROTOCOL
    """The shared reach parameters (workspace, goals, durations, rests, path
    wobble, gap lengths). Its swing, speed-skew, marker-noise and dropout fields
    are replaced by each actor's style and its object positions by each
    recording's layout."""
    train_actors: int = 5
    """Actors whose reaches form the training split (``A1`` …)."""
    test_actors: int = 3
    """Actors whose reaches form the test split (numbered after the training ones)."""
    reaches_per_pair: int = 10
    """Reaches per actor and action–object pair."""
    tempo: _Range = (0.7, 1.4)
    """Actor tempo: multiplier of the movement duration (log-uniform)."""
    swing_ratio: _Range = (0.06, 0.22)
    """Actor's mean swing ratio; a reach's is normal around it with a third of it as std."""
    swing_peak: _Range = (0.6, 0.78)
    """Actor's mean swing peak (fraction u of the path)."""
    swing_peak_spread: float = 0.05
    """Half-width of a reach's swing peak around the actor's mean."""
    speed_skew: _Range = (0.0, 0.35)
    """Actor's mean β of the time warp τ = p + β p(1 − p)."""
    speed_skew_spread: float = 0.1
    """Half-width of a reach's β around the actor's mean."""
    correction_probability: _Range = (0.0, 0.6)
    """Actor's probability that a reach has corrective submovements."""
    second_correction_probability: _Range = (0.0, 0.4)
    """Actor's probability that a corrected reach has a second correction."""
    undershoot: _Range = (0.06, 0.16)
    """Actor's mean shortfall of a corrected primary, a fraction of the distance;
    a reach's is 0.5–1.5× that mean."""
    primary_miss_per_speed: float = 0.02
    """Std (s) of the corrected primary's sideways miss per unit of its mean
    speed D/T (m/s): signal-dependent end-point scatter."""
    correction_onset: _Range = (0.65, 0.9)
    """When a corrective submovement starts, a fraction of the previous one's duration."""
    correction_duration: _Range = (0.25, 0.45)
    """Duration (s) of a corrective submovement at tempo 1."""
    correction_share: _Range = (0.6, 0.8)
    """Share of the remaining error that the first of two corrections covers."""
    min_correction: float = 0.02
    """Least distance (m) by which a corrected primary falls short."""
    speed_floor: _Range = (0.03, 0.12)
    """Speeds (m/s) that the noise-free speed, once above, stays above until its
    last time above: a correction starts earlier, a hesitation is shallower,
    until it does, so that an onset rule on the speed at any threshold in this
    range finds one movement."""
    hesitation_probability: _Range = (0.0, 0.3)
    """Actor's probability that a reach hesitates once."""
    hesitation_depth: _Range = (0.35, 0.7)
    """Fraction by which the primary's clock rate dips at the hesitation's centre."""
    hesitation_phase: _Range = (0.25, 0.6)
    """Centre of the hesitation, a fraction of the primary's duration."""
    hesitation_width: _Range = (0.05, 0.1)
    """Width w (s) of the dip h exp(−((t − t_h)/w)²) of the clock rate."""
    marker_noise: _Range = (0.0007, 0.0016)
    """Actor's marker noise std (m)."""
    marker_noise_correlation: _Range = (0.3, 0.6)
    """Actor's AR(1) coefficient of the marker noise."""
    dropouts_per_recording: _Range = (0.0, 1.5)
    """Actor's mean number of wrist-marker gaps per recording."""
    object_shift: _Vec = (0.04, 0.04, 0.03)
    """Half-width (m) per axis of the uniform shift of the objects' midpoint per recording."""
    object_separation: _Range = (0.22, 0.40)
    """Distance (m) along y between the object centres, per recording."""
    object_jitter: float = 0.01
    """Std (m) per axis of each object's own displacement per recording."""

    def __post_init__(self) -> None:
        if not isinstance(self.protocol, ProtocolConfig):
            raise ValueError(f"protocol must be a ProtocolConfig, got {type(self.protocol)}")
        if self.train_actors < 1:
            raise ValueError(f"train_actors must be >= 1, got {self.train_actors}")
        if self.test_actors < 0:
            raise ValueError(f"test_actors must be >= 0, got {self.test_actors}")
        if self.reaches_per_pair < 1:
            raise ValueError(f"reaches_per_pair must be >= 1, got {self.reaches_per_pair}")
        _check_range("tempo", self.tempo, strict=True)
        _check_range("correction_duration", self.correction_duration, strict=True)
        _check_range("hesitation_width", self.hesitation_width, strict=True)
        _check_range("object_separation", self.object_separation, strict=True)
        for name in ("swing_ratio", "undershoot", "marker_noise", "dropouts_per_recording"):
            _check_range(name, getattr(self, name))
        for name, high in (
            ("correction_probability", 1.0),
            ("second_correction_probability", 1.0),
            ("hesitation_probability", 1.0),
            ("hesitation_phase", 1.0),
            ("correction_onset", 1.0),
            ("correction_share", 1.0),
        ):
            value = getattr(self, name)
            _check_range(name, value)
            if value[1] > high:
                raise ValueError(f"{name} must lie in [0, 1], got {value}")
        _check_range("hesitation_depth", self.hesitation_depth)
        if self.hesitation_depth[1] >= 1:
            raise ValueError(f"hesitation_depth must lie in [0, 1), got {self.hesitation_depth}")
        _check_range("marker_noise_correlation", self.marker_noise_correlation)
        if self.marker_noise_correlation[1] >= 1:
            raise ValueError(
                f"marker_noise_correlation must lie in [0, 1), got {self.marker_noise_correlation}"
            )
        _check_range("swing_peak", self.swing_peak)
        spread = self.swing_peak_spread
        if not (
            spread >= 0
            and self.swing_peak[0] - spread >= 0.5
            and self.swing_peak[1] + spread <= 0.9
        ):
            raise ValueError(
                "swing_peak ± swing_peak_spread must lie in [0.5, 0.9], "
                f"got {self.swing_peak} ± {spread}"
            )
        _check_range("speed_skew", self.speed_skew, low=-np.inf)
        spread = self.speed_skew_spread
        if not (
            spread >= 0
            and self.speed_skew[0] - spread >= -0.9
            and self.speed_skew[1] + spread <= 0.9
        ):
            raise ValueError(
                "speed_skew ± speed_skew_spread must lie in [-0.9, 0.9], "
                f"got {self.speed_skew} ± {spread}"
            )
        if len(self.object_shift) != 3 or not min(self.object_shift) >= 0:
            raise ValueError(f"object_shift must be 3 values >= 0, got {self.object_shift}")
        _check_range("speed_floor", self.speed_floor, strict=True)
        for name in ("primary_miss_per_speed", "object_jitter", "min_correction"):
            if not getattr(self, name) >= 0:
                raise ValueError(f"{name} must be >= 0, got {getattr(self, name)}")

    @property
    def n_actors(self) -> int:
        """Training plus test actors."""
        return self.train_actors + self.test_actors

    def to_dict(self) -> dict[str, Any]:
        """JSON-compatible parameters (tuples become lists, ``protocol`` a nested object)."""
        values: dict[str, Any] = {"protocol": self.protocol.to_dict()}
        for f in dataclasses.fields(self)[1:]:
            v = getattr(self, f.name)
            values[f.name] = list(v) if isinstance(v, tuple) else v
        return values

    @classmethod
    def from_dict(cls, values: Mapping[str, Any]) -> MultiActorConfig:
        """Inverse of :meth:`to_dict`; unknown keys are an error."""
        fields = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(values) - fields)
        if unknown:
            raise ValueError(f"unknown MultiActorConfig fields {unknown}")
        kwargs: dict[str, Any] = {
            k: tuple(v) if isinstance(v, list) else v for k, v in values.items()
        }
        if "protocol" in kwargs:
            kwargs["protocol"] = ProtocolConfig.from_dict(kwargs["protocol"])
        return cls(**kwargs)


# ---------------------------------------------------------------- actors


def draw_actor_styles(config: MultiActorConfig, rng: np.random.Generator) -> tuple[ActorStyle, ...]:
    """The actors' styles: ``A1`` … for training, then the test actors."""

    def draw(values: _Range) -> float:
        return float(rng.uniform(*values))

    styles = []
    for k in range(config.n_actors):
        low, high = config.tempo
        styles.append(
            ActorStyle(
                name=f"A{k + 1}",
                split="train" if k < config.train_actors else "test",
                tempo=float(np.exp(rng.uniform(math.log(low), math.log(high)))),
                swing_ratio=draw(config.swing_ratio),
                swing_peak=draw(config.swing_peak),
                speed_skew=draw(config.speed_skew),
                correction_probability=draw(config.correction_probability),
                second_correction_probability=draw(config.second_correction_probability),
                undershoot=draw(config.undershoot),
                hesitation_probability=draw(config.hesitation_probability),
                marker_noise=draw(config.marker_noise),
                marker_noise_correlation=draw(config.marker_noise_correlation),
                dropouts_per_recording=draw(config.dropouts_per_recording),
            )
        )
    return tuple(styles)


def draw_object_layout(config: MultiActorConfig, rng: np.random.Generator) -> dict[str, Array]:
    """Object centres of one recording, by name, shape (3,) each."""
    base = config.protocol
    middle = (np.array(base.lo_position) + np.array(base.ro_position)) / 2
    middle = middle + rng.uniform(-1.0, 1.0, 3) * np.array(config.object_shift)
    half = rng.uniform(*config.object_separation) / 2
    jitter = rng.normal(0.0, config.object_jitter, (2, 3))
    return {
        "LO": middle + np.array([0.0, -half, 0.0]) + jitter[0],
        "RO": middle + np.array([0.0, half, 0.0]) + jitter[1],
    }


def actor_protocol(
    config: MultiActorConfig, style: ActorStyle, objects: Mapping[str, Array]
) -> ProtocolConfig:
    """The :class:`ProtocolConfig` of one of ``style``'s reaches among ``objects``."""
    peak, skew = style.swing_peak, style.speed_skew
    base = config.protocol
    return dataclasses.replace(
        base,
        lo_position=_vec(objects["LO"]),
        ro_position=_vec(objects["RO"]),
        duration_base=base.duration_base * style.tempo,
        duration_per_metre=base.duration_per_metre * style.tempo,
        swing_ratio=style.swing_ratio,
        swing_ratio_spread=style.swing_ratio / 3,
        swing_peak=(peak - config.swing_peak_spread, peak + config.swing_peak_spread),
        speed_skew=(skew - config.speed_skew_spread, skew + config.speed_skew_spread),
        marker_noise=style.marker_noise,
        marker_noise_correlation=style.marker_noise_correlation,
        dropouts_per_recording=style.dropouts_per_recording,
    )


def _vec(a: Array) -> _Vec:
    return float(a[0]), float(a[1]), float(a[2])


# ---------------------------------------------------------------- one reach


@dataclass(frozen=True, eq=False)
class ActorReach:
    """One noise-free reach of an actor and how it was composed."""

    reach: Reach
    """The reach, rests included (``reach.swing`` is the primary's swing)."""
    submovement_onsets: Array
    """Start times (s) of the primary and of each corrective submovement, shape (k,)."""
    submovement_ends: Array
    """End times (s) of the submovements, shape (k,)."""
    hesitation_time: float | None
    """Centre (s) of the hesitation, or None if the reach did not hesitate."""


def hesitation_clock(t: Array, onset: float, centre: float, depth: float, width: float) -> Array:
    """c(t) = ∫ from onset to t of (1 − h exp(−((s − t_h)/w)²)) ds, 0 before the onset.

    Closed form: (t − t₀) − h w √π / 2 · [erf((t − t_h)/w) − erf((t₀ − t_h)/w)].
    Its rate never falls below 1 − h, so the hand slows down but never stops.
    """
    tt = np.maximum(np.asarray(t, dtype=float), onset)
    lost = depth * width * math.sqrt(math.pi) / 2
    return (tt - onset) - lost * (erf((tt - centre) / width) - erf((onset - centre) / width))


def is_one_movement(t: Array, position: Array, thresholds: _Range) -> bool:
    """Whether, for every speed threshold in ``thresholds`` (low, high), the samples
    where the speed of ``position`` (shape (n, d)) exceeds it form one run.

    A dip to v between higher speeds splits the run for the thresholds in
    [v, min(highest speed before, highest speed after)).
    """
    speed = np.linalg.norm(np.gradient(position, t, axis=0), axis=1)
    cap = np.minimum(np.maximum.accumulate(speed), np.maximum.accumulate(speed[::-1])[::-1])
    low, high = thresholds
    return not ((speed < cap) & (speed <= high) & (cap > low)).any()


def synthesize_actor_reach(
    config: MultiActorConfig,
    style: ActorStyle,
    protocol: ProtocolConfig,
    rng: np.random.Generator,
    start: Array,
    goal: Array,
    action: str,
) -> ActorReach:
    """One noise-free reach of ``style`` from ``start`` to ``goal`` on ``action``'s side.

    The primary submovement follows the curved path of :func:`clp.synthetic.draw_path`
    toward its aim (the goal, or a point short of it) with a skewed minimum-jerk
    speed and maybe a hesitation; corrective submovements, minimum-jerk
    displacements, are added on top until the hand is at ``goal``.

    Args:
        config: the population's parameters (corrections, hesitations).
        style: the actor.
        protocol: the reach parameters of this actor (:func:`actor_protocol`).
        rng: source of the trial-to-trial variability.
        start: start point x₀ (m), shape (3,).
        goal: final point g (m), shape (3,).
        action: one of :data:`clp.synthetic.ACTIONS`.
    """
    x0 = np.asarray(start, dtype=float)
    g = np.asarray(goal, dtype=float)
    line = g - x0
    distance = float(np.linalg.norm(line))
    corrections = 0
    if rng.uniform() < style.correction_probability:
        corrections = 1 + int(rng.uniform() < style.second_correction_probability)
    hesitates = bool(rng.uniform() < style.hesitation_probability)
    shortfall = 0.0
    if corrections:
        shortfall = max(style.undershoot * rng.uniform(0.5, 1.5), config.min_correction / distance)
    path = draw_path(protocol, rng, x0, x0 + (1.0 - shortfall) * line, action)
    skew = rng.uniform(*protocol.speed_skew)
    rest_before = float(rng.uniform(*protocol.rest_before))
    rest_after = float(rng.uniform(*protocol.rest_after))
    jitter = rng.normal(0.0, protocol.duration_jitter)
    duration = (protocol.duration_base + protocol.duration_per_metre * path.length) * np.exp(jitter)
    duration = float(np.clip(duration, *protocol.duration_range))

    miss = np.zeros(3)
    if corrections:
        miss = rng.normal(0.0, config.primary_miss_per_speed * distance / duration, 3)
        miss -= (miss @ line) / (distance * distance) * line
    hesitation = (rest_before, 0.0, 1.0)
    if hesitates:
        depth = rng.uniform(*config.hesitation_depth)
        width = rng.uniform(*config.hesitation_width)
        hesitation = (rest_before + rng.uniform(*config.hesitation_phase) * duration, depth, width)
    dt = 1.0 / protocol.rate_hz

    def primary(t: Array, centre: float, depth: float, width: float) -> Array:
        clock = hesitation_clock(t, rest_before, centre, depth, width)
        phase = np.clip(clock / duration, 0.0, 1.0)
        s = minimum_jerk(phase + skew * phase * (1.0 - phase))
        return path.at_arc_length(path.length * s) + np.outer(s, miss)

    def primary_end(centre: float, depth: float, width: float) -> float:
        end = rest_before + duration
        # The real time at which the slowed clock reaches the duration (a contraction).
        for _ in range(4):
            end += duration - float(
                hesitation_clock(np.array([end]), rest_before, centre, depth, width)[0]
            )
        return end

    def submovements(
        t: Array, onsets: list[float], ends: list[float], shifts: list[Array]
    ) -> Array:
        position = primary(t, *hesitation)
        for begin, end, shift in zip(onsets[1:], ends[1:], shifts, strict=True):
            position += np.outer(minimum_jerk((t - begin) / (end - begin)), shift)
        return position

    def one_movement(onsets: list[float], ends: list[float], shifts: list[Array]) -> bool:
        t = np.arange(round(max(ends) / dt) + 2, dtype=np.float64) * dt
        return is_one_movement(t, submovements(t, onsets, ends, shifts), config.speed_floor)

    ends = [primary_end(*hesitation)]
    while hesitates and not one_movement([rest_before], ends, []) and hesitation[1] > 0.05:
        hesitation = (hesitation[0], 0.8 * hesitation[1], hesitation[2])
        ends = [primary_end(*hesitation)]
    onsets = [rest_before]
    shifts: list[Array] = []
    reached = path.goal + miss
    for k in range(corrections):
        fraction = rng.uniform(*config.correction_onset)
        length = rng.uniform(*config.correction_duration) * style.tempo
        share = rng.uniform(*config.correction_share) if k < corrections - 1 else 1.0
        shift = share * (g - reached)
        reached = reached + shift
        previous = ends[-1] - onsets[-1]
        while True:
            begin = onsets[-1] + fraction * previous
            trial = ([*onsets, begin], [*ends, begin + length], [*shifts, shift])
            if one_movement(*trial):
                onsets, ends, shifts = trial
                break
            if fraction <= 0.3:
                # Too small to stand apart: the previous submovement goes the whole way.
                if shifts:
                    shifts[-1] = shifts[-1] + shift
                else:
                    miss = miss + shift
                break
            # Triggered before the hand slows to rest: the submovements overlap.
            fraction -= 0.05
    movement_end = max(ends)

    n = round((movement_end + rest_after) * protocol.rate_hz) + 1
    t = np.arange(n, dtype=np.float64) * dt
    position = submovements(t, onsets, ends, shifts)
    reach = Reach(
        t=t,
        position=position,
        start=x0,
        goal=g,
        onset=rest_before,
        movement_duration=movement_end - rest_before,
        swing=path.swing,
    )
    return ActorReach(
        reach=reach,
        submovement_onsets=np.array(onsets),
        submovement_ends=np.array(ends),
        hesitation_time=hesitation[0] if hesitates else None,
    )


# ---------------------------------------------------------------- the data set


@dataclass(frozen=True)
class ActorEntry:
    """One planned recording of the multi-actor set."""

    name: str
    """Recording name, e.g. ``"train/A3_R_LO_07"``."""
    split: str
    """The actor's split, ``"train"`` or ``"test"``."""
    actor: int
    """Index of the actor in :func:`draw_actor_styles`' tuple."""
    action: str
    """Action performed."""
    object: str
    """Object acted on."""


def actor_entries(config: MultiActorConfig) -> tuple[ActorEntry, ...]:
    """The recordings, in generation (and manifest) order: by actor, action, object, repetition."""
    entries = []
    for a in range(config.n_actors):
        split = "train" if a < config.train_actors else "test"
        for action in ACTIONS:
            for obj in OBJECTS:
                for k in range(config.reaches_per_pair):
                    name = f"{split}/A{a + 1}_{action}_{obj}_{k:02d}"
                    entries.append(ActorEntry(name, split, a, action, obj))
    return tuple(entries)


def generate_actor_recording(
    config: MultiActorConfig,
    styles: Sequence[ActorStyle],
    entry: ActorEntry,
    rng: np.random.Generator,
) -> tuple[Recording, ActorReach]:
    """One recording: the object layout, the actor's reach, marker noise and gaps.

    Returns:
        The recording (noisy, what a tracker would give) and the noise-free reach.
    """
    style = styles[entry.actor]
    objects = draw_object_layout(config, rng)
    protocol = actor_protocol(config, style, objects)
    low, high = protocol.workspace()
    start = rng.uniform(low, high)
    goal = reach_goal(protocol, rng, entry.action, objects[entry.object])
    reach = synthesize_actor_reach(config, style, protocol, rng, start, goal, entry.action)
    rec = observe_reach(protocol, rng, reach.reach, entry.action, entry.object, entry.name)
    return rec, reach


def actor_seeds(
    config: MultiActorConfig, seed: int
) -> tuple[tuple[ActorStyle, ...], list[np.random.SeedSequence]]:
    """The actors' styles and one ``SeedSequence`` per entry of :func:`actor_entries`."""
    styles_seed, recordings_seed = np.random.SeedSequence(seed).spawn(2)
    styles = draw_actor_styles(config, np.random.default_rng(styles_seed))
    return styles, recordings_seed.spawn(len(actor_entries(config)))


def generate_multi_actor_dataset(
    config: MultiActorConfig | None = None,
    seed: int = 0,
    name: str = "multi-actor",
    description: str | None = None,
) -> Dataset:
    """The multi-actor data set, deterministic for ``seed``, split by actor.

    Args:
        config: population and layout parameters; defaults to ``MultiActorConfig()``.
        seed: seed of the ``numpy.random.SeedSequence`` (see the module docstring).
        name: data-set name.
        description: manifest description; a default one says what it is.

    Returns:
        The data set in :func:`actor_entries` order; its ``generator`` holds the
        module, seed, config and every actor's drawn style.
    """
    cfg = MultiActorConfig() if config is None else config
    entries = actor_entries(cfg)
    styles, seeds = actor_seeds(cfg, seed)
    recordings = [
        generate_actor_recording(cfg, styles, e, np.random.default_rng(s))[0]
        for e, s in zip(entries, seeds, strict=True)
    ]
    train = ", ".join(s.name for s in styles if s.split == "train")
    test = ", ".join(s.name for s in styles if s.split == "test") or "none"
    text = description or (
        f"Synthetic reaches of {cfg.n_actors} simulated actors with their own styles "
        f"(curvature, speed profile, corrective submovements, hesitations, tempo, marker "
        f"noise and gaps), {len(ACTIONS)} actions × {len(OBJECTS)} objects whose positions "
        f"vary per recording, {cfg.reaches_per_pair} reaches per actor and action–object "
        f"pair; split by actor (train: {train}; test: {test}); generated by "
        "clp.synthetic_actors."
    )
    return Dataset(
        name=name,
        rate_hz=cfg.protocol.rate_hz,
        objects=OBJECTS,
        actions=ACTIONS,
        dims=3,
        recordings=tuple(recordings),
        splits=tuple(e.split for e in entries),
        description=text,
        generator={
            "module": "clp.synthetic_actors",
            "seed": seed,
            "config": cfg.to_dict(),
            "actors": [s.to_dict() for s in styles],
        },
    )
