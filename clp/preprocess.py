"""Preprocessing of observed trajectories: smoothing, derivatives, movement onset and end.

Two variants with the same meaning:

* offline (training): zero-phase Savitzky–Golay smoothing and derivatives, so
  that nothing is shifted in time (§III.B);
* causal (online recognition): a local polynomial fitted to the samples up to
  now and evaluated at the newest one, using the real time stamps, so missing
  samples and irregular rates need no special case.

The onset and end of a movement are where the speed crosses a threshold: by
default a fraction of the data set's typical peak speed (5 %: 0.047 m/s for
reaches peaking at 0.95 m/s, the paper's 0.05 m/s), which does not depend on
the length or the time unit; an absolute threshold can be given instead
(see :func:`speed_threshold`).
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass, replace
from typing import Any

import numpy as np
from numba import njit
from numpy.typing import NDArray
from scipy.signal import savgol_coeffs

Array = NDArray[np.float64]


@dataclass(frozen=True)
class SmoothingConfig:
    """Smoothing and onset parameters shared by training and recognition."""

    window_s: float = 0.25
    """Length (s) of the offline Savitzky–Golay window (25 samples at 100 Hz).
    Eq. 10 needs ẍ: with 1–2 mm marker noise an 11-sample window leaves
    acceleration noise of ~0.7 m/s², this one ~0.05 m/s², while a cubic over
    0.25 s still follows the bell-shaped speed of a ~1-s reach."""
    order: int = 3
    """Polynomial order of the offline filter (keeps the bell-shaped speed peak)."""
    causal_window_s: float = 0.15
    """Length (s) of the causal window: the default of a model set whose
    recognition defaults were not tuned. (It was first picked on the
    paper-protocol *test* set, where a line over 0.15 s kept the speed at rest
    below 0.05 m/s; ``clp train`` now chooses it by cross-validation on the
    training split — 0.1 s on paper-protocol — and raises the onset speed above
    the rest speed it measures with that window, see docs/results.md.)"""
    causal_order: int = 2
    """Polynomial order of the causal fit that gives the state (x, ẋ): a
    quadratic has no lag on an accelerating hand, which matters for the
    initial state of the mental simulation."""
    onset_order: int = 1
    """Order of the causal fit whose speed decides the onset. A line: a
    quadratic's slope at the end of its window is several times noisier and
    crosses 0.05 m/s at rest; the line's lag only delays the onset."""
    onset_speed: float | None = None
    """An absolute speed threshold (data units per second) for the start and end
    of a movement, e.g. the paper's 0.05 m/s; the smaller of it and the relative
    one applies. None (the default): the relative threshold alone."""
    relative_onset: float = 0.05
    """Threshold as a fraction of the data set's median peak speed (5 % of a
    human reach's ~1 m/s is the paper's 0.05 m/s)."""

    def __post_init__(self) -> None:
        if not self.window_s > 0:
            raise ValueError(f"window_s must be > 0, got {self.window_s}")
        if not self.causal_window_s > 0:
            raise ValueError(f"causal_window_s must be > 0, got {self.causal_window_s}")
        if self.order < 1 or self.causal_order < 1 or self.onset_order < 1:
            raise ValueError("order, causal_order and onset_order must be >= 1")
        if self.onset_speed is not None and not self.onset_speed > 0:
            raise ValueError(f"onset_speed must be > 0, got {self.onset_speed}")
        if not 0 < self.relative_onset < 1:
            raise ValueError(f"relative_onset must be in (0, 1), got {self.relative_onset}")

    def time_scaled(self, scale: float) -> SmoothingConfig:
        """The windows for movements ``scale`` times as long (the defaults are written
        for a 1-s reach)."""
        return replace(
            self, window_s=self.window_s * scale, causal_window_s=self.causal_window_s * scale
        )


def speed_threshold(peak_speeds: Array, config: SmoothingConfig) -> float:
    """Onset/end threshold for a data set whose movements have these peak speeds."""
    peak = float(np.median(np.asarray(peak_speeds, dtype=float)))
    relative = config.relative_onset * peak
    return relative if config.onset_speed is None else min(config.onset_speed, relative)


def fill_gaps(t: Array, x: Array) -> Array:
    """Linearly interpolate missing rows (NaN) of x; leading/trailing gaps take the edge value.

    Args:
        t: time stamps, shape (n,).
        x: positions with NaN rows for missing samples, shape (n, d).

    Raises:
        ValueError: if no sample is present.
    """
    seen = ~np.isnan(x).any(axis=1)
    if seen.all():  # what np.interp gives at its own knots: the samples themselves
        return np.array(x, dtype=float)
    if not seen.any():
        raise ValueError("the trajectory has no observed sample")
    out = np.empty_like(x, dtype=float)
    for j in range(x.shape[1]):
        out[:, j] = np.interp(t, t[seen], x[seen, j])
    return out


def smooth_derivatives(t: Array, x: Array, config: SmoothingConfig) -> tuple[Array, Array, Array]:
    """Zero-phase smoothed position, velocity and acceleration (offline).

    Savitzky–Golay with the sampling interval taken as the median of ``diff(t)``;
    edges use the same polynomial fitted to the nearest full window.

    Args:
        t: time stamps, shape (n,), roughly uniform.
        x: positions, shape (n, d); NaN rows are interpolated first.

    Returns:
        (x, ẋ, ẍ), each shape (n, d).
    """
    t = np.asarray(t, dtype=float)
    x = fill_gaps(t, np.asarray(x, dtype=float))
    n = len(t)
    dt = float(np.median(np.diff(t)))
    half = max(round(config.window_s / dt / 2), (config.order + 2) // 2)
    window = 2 * half + 1
    if n < window:
        raise ValueError(f"trajectory of {n} samples is shorter than the {window}-sample window")
    # np.correlate-style sliding dot product via stride tricks, all columns at once.
    windows = np.lib.stride_tricks.sliding_window_view(x, window, axis=0)  # (n-w+1, d, w)
    # Edges: fit the polynomial to the first/last full window, evaluate inside it.
    edges = []
    for lo, idx in ((0, np.arange(half)), (n - window, np.arange(n - half, n))):
        seg_t = t[lo : lo + window] - t[lo + half]
        coef = np.polynomial.polynomial.polyfit(seg_t, x[lo : lo + window], config.order)
        edges.append((idx, t[idx] - t[lo + half], coef))
    outputs = []
    for deriv in range(3):
        out = np.empty_like(x)
        out[half : n - half] = windows @ _savgol_coeffs(window, config.order, deriv, dt)
        for idx, taus, coef in edges:
            out[idx] = _poly_derivative_at(coef, taus, deriv).T
        outputs.append(out)
    return outputs[0], outputs[1], outputs[2]


def smooth_velocity(t: Array, x: Array, config: SmoothingConfig) -> Array:
    """ẋ of :func:`smooth_derivatives` alone, compiled: the same filter and edge fits,
    equal to it up to rounding (about 1e-15 m/s), at a tenth of the cost.

    For the movement's bounds of a request or an evaluation; training keeps
    :func:`smooth_derivatives`.
    """
    t = np.asarray(t, dtype=float)
    x = fill_gaps(t, np.asarray(x, dtype=float))
    n = len(t)
    if n < 2:
        raise ValueError(f"a trajectory of {n} samples has no velocity")
    dt = _median_interval(t)
    half = max(round(config.window_s / dt / 2), (config.order + 2) // 2)
    if n < 2 * half + 1:
        raise ValueError(
            f"trajectory of {n} samples is shorter than the {2 * half + 1}-sample window"
        )
    coeffs = _savgol_coeffs(2 * half + 1, config.order, 1, dt)
    return _sg_velocity(t, x, half, config.order, coeffs)


@njit(cache=True)
def _median_interval(t):  # pragma: no cover - compiled
    return np.median(t[1:] - t[:-1])


@njit(cache=True)
def _sg_velocity(t, x, half, order, coeffs):  # pragma: no cover - compiled
    """Savitzky–Golay ẋ inside, the derivative of an edge window's polynomial at the edges."""
    n, d = x.shape
    width = 2 * half + 1
    out = np.empty((n, d))
    for i in range(half, n - half):
        for j in range(d):
            s = 0.0
            for k in range(width):
                s += coeffs[k] * x[i - half + k, j]
            out[i, j] = s
    p = order + 1
    for edge in range(2):
        lo = 0 if edge == 0 else n - width
        first, last = (0, half) if edge == 0 else (n - half, n)
        centre = t[lo + half]
        scale = max(abs(t[lo] - centre), abs(t[lo + width - 1] - centre))
        # Least squares in u = (t − centre) / scale by the normal equations
        # (well conditioned: u spans [−1, 1]).
        moments, rhs = np.empty(2 * p - 1), np.empty((p, d))
        coef, low = np.empty((p, d)), np.empty((p, p))
        _moments(t, x, lo, lo + width, centre, scale, p, moments, rhs)
        _solve_hankel(moments, rhs, p, low, coef)
        for i in range(first, last):
            u = (t[i] - centre) / scale
            for j in range(d):
                s = 0.0
                power = 1.0
                for e in range(1, p):
                    s += e * coef[e, j] * power
                    power *= u
                out[i, j] = s / scale
    return out


@functools.lru_cache(maxsize=256)
def _savgol_coeffs(window: int, order: int, deriv: int, dt: float) -> Array:
    coeffs = savgol_coeffs(window, order, deriv=deriv, delta=dt, use="dot")
    coeffs.setflags(write=False)
    return coeffs


def _poly_derivative_at(coef: Array, tau: Array, deriv: int) -> Array:
    """The ``deriv``-th derivative at tau of polynomials with coefficients coef (p+1, d)."""
    c: NDArray[Any] = coef
    for _ in range(deriv):
        c = np.polynomial.polynomial.polyder(c)
    return np.asarray(np.polynomial.polynomial.polyval(tau, c), dtype=np.float64)


def movement_segment(speed: Array, threshold: float) -> tuple[int, int]:
    """The movement: the run of samples above the threshold around the peak speed.

    Taking the run that contains the peak (rather than the first and last
    samples above the threshold) keeps a noisy sample in the rest before or
    after the reach from being taken for its start or end.

    Returns:
        (onset, end), inclusive indices with onset <= end.

    Raises:
        ValueError: if the speed never exceeds the threshold.
    """
    speed = np.asarray(speed, dtype=float)
    if speed.ndim != 1 or not speed.size:
        raise ValueError(f"speed must be a non-empty 1-D array, got shape {speed.shape}")
    onset, end, _ = _segment(np.ascontiguousarray(speed), float(threshold))
    if onset < 0:
        raise ValueError(f"the speed never exceeds the threshold of {threshold:.4g}")
    return onset, end


@njit(cache=True)
def _segment(speed, threshold):  # pragma: no cover - compiled
    """(onset, end, peak) of :func:`movement_segment`, or (-1, -1, peak) if the peak speed
    is not above the threshold. The peak is np.nanargmax's (the first largest of the
    numbers that are not NaN), or 0 if no speed is finite; NaN counts as below."""
    n = len(speed)
    peak = 0
    finite = False
    for i in range(n):
        if math.isfinite(speed[i]):
            finite = True
            break
    if finite:
        peak = -1
        for i in range(n):
            if not math.isnan(speed[i]) and (peak < 0 or speed[i] > speed[peak]):
                peak = i
    if not speed[peak] > threshold:
        return -1, -1, peak
    onset = 0
    for i in range(peak - 1, -1, -1):
        if not speed[i] > threshold:
            onset = i + 1
            break
    end = n - 1
    for i in range(peak + 1, n):
        if not speed[i] > threshold:
            end = i - 1
            break
    return onset, end, peak


class CausalEstimator:
    """Position and velocity at the newest sample from the samples up to now.

    A polynomial of ``config.causal_order`` is least-squares fitted to the
    samples of the last ``config.causal_window_s`` seconds (real time stamps)
    and evaluated at the newest one. Missing samples are simply absent. No
    estimate is given until the samples span 3/4 of the window (at the start,
    and again after a gap): a fit to a few noisy samples would report speeds
    far above the onset threshold while the hand is at rest.
    """

    def __init__(self, config: SmoothingConfig) -> None:
        self.config = config
        self.onset_speed = 0.0
        self._t = np.empty(0)
        self._x: Array = np.empty((0, 0))
        self._lo = 0
        self._n = 0

    def reset(self) -> None:
        """Forget every sample."""
        self._lo = self._n = 0

    def add(self, t: float, x: Array) -> tuple[Array, Array] | None:
        """Add an observed sample; return (x̂, v̂) at t, or None while too few samples.

        After a call that returned an estimate, :attr:`onset_speed` holds the
        speed of the (smoother) onset fit.

        Args:
            t: time stamp (s), larger than the previous one.
            x: observed position, shape (d,).
        """
        x = np.asarray(x, dtype=float)
        if self._x.shape[1:] != x.shape or self._n == len(self._t):
            self._grow(x.shape)
        self._t[self._n] = t
        self._x[self._n] = x
        self._n += 1
        cut = t - self.config.causal_window_s - 1e-9
        while self._t[self._lo] < cut:
            self._lo += 1
        count = self._n - self._lo
        span = t - self._t[self._lo]
        if count < self.config.causal_order + 2 or span < 0.75 * self.config.causal_window_s:
            return None
        value, slope, onset_slope = _fit_at_end(
            self._t[self._lo : self._n],
            self._x[self._lo : self._n],
            self.config.causal_order,
            self.config.onset_order,
        )
        self.onset_speed = float(np.sqrt(np.dot(onset_slope, onset_slope)))
        return value, slope

    def _grow(self, shape: tuple[int, ...]) -> None:
        keep = self._n - self._lo if self._x.shape[1:] == shape else 0
        cap = max(64, 2 * keep)
        t_new, x_new = np.empty(cap), np.empty((cap, *shape))
        if keep:
            t_new[:keep] = self._t[self._lo : self._n]
            x_new[:keep] = self._x[self._lo : self._n]
        self._t, self._x, self._lo, self._n = t_new, x_new, 0, keep


@njit(cache=True, inline="always")
def _moments(ts, xs, lo, hi, origin, scale, p, moments, rhs):  # pragma: no cover - compiled
    """The normal equations of a degree p − 1 polynomial in u = (t − origin) / scale over
    rows lo:hi, into moments[:2p − 1] (Σ u^k: the Gram matrix is their Hankel matrix) and
    rhs[:p] (Σ u^k x), in one pass."""
    d = xs.shape[1]
    if p == 3 and d == 3:  # the defaults, in registers: the same operations in the same order
        m0 = m1 = m2 = m3 = m4 = 0.0
        r00 = r01 = r02 = r10 = r11 = r12 = r20 = r21 = r22 = 0.0
        for i in range(lo, hi):
            u = (ts[i] - origin) / scale
            x0, x1, x2 = xs[i, 0], xs[i, 1], xs[i, 2]
            m0 += 1.0
            r00 += 1.0 * x0
            r01 += 1.0 * x1
            r02 += 1.0 * x2
            power = 1.0 * u
            m1 += power
            r10 += power * x0
            r11 += power * x1
            r12 += power * x2
            power *= u
            m2 += power
            r20 += power * x0
            r21 += power * x1
            r22 += power * x2
            power *= u
            m3 += power
            power *= u
            m4 += power
        moments[0], moments[1], moments[2], moments[3], moments[4] = m0, m1, m2, m3, m4
        rhs[0, 0], rhs[0, 1], rhs[0, 2] = r00, r01, r02
        rhs[1, 0], rhs[1, 1], rhs[1, 2] = r10, r11, r12
        rhs[2, 0], rhs[2, 1], rhs[2, 2] = r20, r21, r22
        return
    for k in range(2 * p - 1):
        moments[k] = 0.0
    for k in range(p):
        for j in range(d):
            rhs[k, j] = 0.0
    for i in range(lo, hi):
        u = (ts[i] - origin) / scale
        power = 1.0
        for k in range(p):
            moments[k] += power
            for j in range(d):
                rhs[k, j] += power * xs[i, j]
            power *= u
        for k in range(p, 2 * p - 1):
            moments[k] += power
            power *= u


@njit(cache=True, inline="always")
def _cholesky_solve(moments, b, n, low, out):  # pragma: no cover - compiled
    """:func:`_solve_hankel` for any n: the generic Cholesky factorisation and solves (the
    unrolled sizes are tested against it)."""
    d = b.shape[1]
    for i in range(n):
        for j in range(i + 1):
            s = moments[i + j]
            for k in range(j):
                s -= low[i, k] * low[j, k]
            low[i, j] = np.sqrt(s) if i == j else s / low[j, j]
    for c in range(d):
        for i in range(n):
            s = b[i, c]
            for k in range(i):
                s -= low[i, k] * out[k, c]
            out[i, c] = s / low[i, i]
        for i in range(n - 1, -1, -1):
            s = out[i, c]
            for k in range(i + 1, n):
                s -= low[k, i] * out[k, c]
            out[i, c] = s / low[i, i]


@njit(cache=True, inline="always")
def _solve_hankel(moments, b, n, low, out):  # pragma: no cover - compiled
    """Solve G x = b[:n] into out[:n] for the n × n SPD G[i, j] = moments[i + j] (Cholesky;
    ``low`` is scratch of at least n × n)."""
    d = b.shape[1]
    # The defaults' sizes, unrolled: the operations of _cholesky_solve in its order (bit for
    # bit, tested). A 3×3 solve takes 41 ns against the loop's 130 ns, and a causal fit does
    # a 3×3 and a 2×2 per sample in ~150 ns (benchmarks/causal_fit_solve.py).
    if n == 2 or n == 3:
        l00 = np.sqrt(moments[0])
        l10 = moments[1] / l00
        l11 = np.sqrt(moments[2] - l10 * l10)
        if n == 2:
            for c in range(d):
                y0 = b[0, c] / l00
                y1 = (b[1, c] - l10 * y0) / l11
                x1 = y1 / l11
                out[1, c] = x1
                out[0, c] = (y0 - l10 * x1) / l00
            return
        l20 = moments[2] / l00
        l21 = (moments[3] - l20 * l10) / l11
        l22 = np.sqrt(moments[4] - l20 * l20 - l21 * l21)
        for c in range(d):
            y0 = b[0, c] / l00
            y1 = (b[1, c] - l10 * y0) / l11
            y2 = (b[2, c] - l20 * y0 - l21 * y1) / l22
            x2 = y2 / l22
            x1 = (y1 - l21 * x2) / l11
            out[2, c] = x2
            out[1, c] = x1
            out[0, c] = (y0 - l10 * x1 - l20 * x2) / l00
        return
    _cholesky_solve(moments, b, n, low, out)


@njit(cache=True)
def _fit_scratch(order, onset_order, d):  # pragma: no cover - compiled
    """(moments, rhs, low, coef, line) for :func:`_fit_rows`."""
    p = max(order, onset_order) + 1
    return (
        np.empty(2 * p - 1), np.empty((p, d)), np.empty((p, p)), np.empty((p, d)),
        np.empty((p, d)),
    )  # fmt: skip


@njit(cache=True, inline="always")
def _fit_rows(ts, xs, lo, hi, order, onset_order, scratch):  # pragma: no cover - compiled
    """Least-squares polynomials in (t − t_end) over rows lo:hi: coef (value, slope, …) and,
    if onset_order differs, the onset fit ``line``, both in the scratch; allocates nothing."""
    moments, rhs, low, coef, line = scratch
    p = max(order, onset_order) + 1
    _moments(ts, xs, lo, hi, ts[hi - 1], 1.0, p, moments, rhs)
    _solve_hankel(moments, rhs, order + 1, low, coef)
    if onset_order != order:
        _solve_hankel(moments, rhs, onset_order + 1, low, line)


@njit(cache=True)
def _fit_at_end(ts, xs, order, onset_order):  # pragma: no cover - compiled
    """(value, slope) of the least-squares polynomial in (t − t_end), and the onset fit's slope."""
    scratch = _fit_scratch(order, onset_order, xs.shape[1])
    _fit_rows(ts, xs, 0, len(ts), order, onset_order, scratch)
    coef, line = scratch[3], scratch[4]
    if onset_order == order:
        return coef[0].copy(), coef[1].copy(), coef[1].copy()
    return coef[0].copy(), coef[1].copy(), line[1].copy()


@njit(cache=True)
def causal_fits(ts, xs, window, order, onset_order, min_count, min_span):  # pragma: no cover
    """:meth:`CausalEstimator.add` for every sample of a trajectory (all observed).

    Returns:
        (valid, x̂, v̂, onset speed) per sample; the same numbers the estimator
        gives sample by sample.
    """
    n, d = xs.shape
    valid = np.zeros(n, dtype=np.bool_)
    xh = np.full((n, d), np.nan)
    vh = np.full((n, d), np.nan)
    speed = np.zeros(n)
    scratch = _fit_scratch(order, onset_order, d)
    coef, line = scratch[3], scratch[4]
    lo = 0
    for i in range(n):
        cut = ts[i] - window - 1e-9
        while ts[lo] < cut:
            lo += 1
        if i + 1 - lo < min_count or ts[i] - ts[lo] < min_span:
            continue
        _fit_rows(ts, xs, lo, i + 1, order, onset_order, scratch)
        valid[i] = True
        onset = line if onset_order != order else coef
        speed2 = 0.0
        for j in range(d):
            xh[i, j] = coef[0, j]
            vh[i, j] = coef[1, j]
            speed2 += onset[1, j] * onset[1, j]
        speed[i] = np.sqrt(speed2)
    return valid, xh, vh, speed


def causal_states(t: Array, x: Array, config: SmoothingConfig) -> tuple[Array, Array]:
    """Run :class:`CausalEstimator` over a whole trajectory (NaN rows are missing).

    Returns:
        (x̂, v̂), each shape (n, d), NaN where no estimate is available.
    """
    est = CausalEstimator(config)
    xs = np.full_like(np.asarray(x, dtype=float), np.nan)
    vs = np.full_like(xs, np.nan)
    for i, (ti, xi) in enumerate(zip(t, x, strict=True)):
        if np.isnan(xi).any():
            continue
        out = est.add(ti, xi)
        if out is not None:
            xs[i], vs[i] = out
    return xs, vs
