"""Cumulative errors between the mental simulations and the observation (eq. 11), at many tempos.

The paper compares the simulated and the observed position at equal time
stamps (eq. 11), so an actor faster or slower than the demonstrations puts
the two out of step (§VI). Here each hypothesis' single simulation x̂(k dt)
(k steps after the onset) is compared with the observation under a bank of
time scalings α (*tempos*): the observation at time t after the onset is set
against x̂(α t) — the same CLP replayed α times faster, so generation is
untouched. Each (hypothesis, α) pair accumulates its own error; a
hypothesis' error is the smallest over its tempos, at every sample (each
α is one consistent replay; the minimum picks the best so far).

Per sample a, with the causal estimates x_a, ẋ_a of the observation:

    e_a(α) = ‖x̂(α t_a) − x_a‖ / ℓ  +  c · ‖α x̂'(α t_a) − ẋ_a‖ / max(‖ẋ_a‖, v_floor)

— the position error in units of the length scale ℓ, plus (weight c) the
velocity error relative to the observed speed (x̂' is the simulated velocity;
α x̂' is its value in the observer's clock). Both terms are unit-free and do
not change when the observation is replayed faster or slower at the right α.
The samples are weighted by

* ``time``: the sample interval dt_a (the paper's eq. 11 as an integral over
  time; the error scale σ is then a time constant τ in seconds), or
* ``path``: the observed path length ‖ẋ_a‖ dt_a / ℓ (an integral along the
  path: the same reach at any speed adds the same error, and the rest at the
  goal adds almost nothing; σ is unit-free),

and err_i = min_α Σ_a w_a e_a(α) / σ. With one tempo α = 1, time weighting
and c = 0 this is eq. 11 with linear interpolation between simulation steps.

:func:`accumulate` is the compiled form; :func:`accumulate_reference` is the
same computation in numpy, kept callable for the tests.
"""

from __future__ import annotations

import numpy as np
from numba import njit
from numpy.typing import NDArray

Array = NDArray[np.float64]


def tempo_bank(low: float, high: float, count: int) -> Array:
    """``count`` tempos α spaced evenly in log between ``low`` and ``high`` (both included)."""
    if count == 1:
        return np.array([np.sqrt(low * high)])
    return np.exp(np.linspace(np.log(low), np.log(high), count))


def accumulate(
    rollout: Array,
    steps: Array,
    tempos: Array,
    x_obs: Array,
    v_obs: Array,
    weights: Array,
    dt: float,
    length_scale: float,
    speed_floor: float,
    velocity_weight: float,
    path: bool,
    running: Array,
) -> Array:
    """Add samples to the running sums and return each hypothesis' error after each one.

    Args:
        rollout: simulated positions from the onset, shape (n_steps, n_hypotheses, d);
            a step beyond the last one compares with the last (the simulation's end).
        steps: time of each sample since the onset in simulation steps, t / dt, shape (m,).
        tempos: the bank α, shape (n_tempos,).
        x_obs, v_obs: causal position and velocity of each sample, shape (m, d).
        weights: each sample's interval (s), shape (m,).
        dt: the simulation step (s).
        length_scale: ℓ.
        speed_floor: v_floor of the relative velocity error.
        velocity_weight: c.
        path: weight by the observed path length instead of time.
        running: unnormalised sums Σ w e per (hypothesis, tempo), shape (n_hypotheses,
            n_tempos); updated in place.

    Returns:
        min over tempos of ``running`` after each sample, shape (m, n_hypotheses)
        (not yet divided by σ).
    """
    return _accumulate(
        np.ascontiguousarray(rollout, dtype=float),
        np.ascontiguousarray(steps, dtype=float),
        np.ascontiguousarray(tempos, dtype=float),
        np.ascontiguousarray(x_obs, dtype=float),
        np.ascontiguousarray(v_obs, dtype=float),
        np.ascontiguousarray(weights, dtype=float),
        float(dt),
        float(length_scale),
        float(speed_floor),
        float(velocity_weight),
        bool(path),
        running,
    )


@njit(cache=True)
def _accumulate(
    roll, steps, tempos, x_obs, v_obs, weights, dt, ell, floor, cv, path, running
):  # pragma: no cover - compiled
    m = len(steps)
    last = roll.shape[0] - 1
    n_hyp, d = roll.shape[1], roll.shape[2]
    n_tempo = len(tempos)
    out = np.empty((m, n_hyp))
    for a in range(m):
        speed = 0.0
        for j in range(d):
            speed += v_obs[a, j] * v_obs[a, j]
        speed = np.sqrt(speed)
        w = weights[a] * speed / ell if path else weights[a]
        relative = 1.0 / max(speed, floor)
        for i in range(n_hyp):
            best = np.inf
            for q in range(n_tempo):
                alpha = tempos[q]
                kf = alpha * steps[a]
                if kf < 0.0:
                    kf = 0.0
                k0 = int(np.floor(kf))
                if k0 >= last:
                    k0, frac, moving = last, 0.0, 0.0
                else:
                    frac, moving = kf - k0, 1.0
                k1 = min(k0 + 1, last)
                sq, vq = 0.0, 0.0
                for j in range(d):
                    p0, p1 = roll[k0, i, j], roll[k1, i, j]
                    e = p0 + frac * (p1 - p0) - x_obs[a, j]
                    sq += e * e
                    ve = moving * alpha * (p1 - p0) / dt - v_obs[a, j]
                    vq += ve * ve
                running[i, q] += w * (np.sqrt(sq) / ell + cv * np.sqrt(vq) * relative)
                r = running[i, q]
                if r < best or np.isnan(r):  # NaN propagates, as np.min does
                    best = r
            out[a, i] = best
    return out


def accumulate_reference(
    rollout: Array,
    steps: Array,
    tempos: Array,
    x_obs: Array,
    v_obs: Array,
    weights: Array,
    dt: float,
    length_scale: float,
    speed_floor: float,
    velocity_weight: float,
    path: bool,
    running: Array,
) -> Array:
    """:func:`accumulate` in numpy (the definition the compiled kernel is tested against)."""
    last = rollout.shape[0] - 1
    out = np.empty((len(steps), rollout.shape[1]))
    for a in range(len(steps)):
        kf = np.maximum(tempos * steps[a], 0.0)  # (n_tempos,)
        beyond = np.floor(kf) >= last
        k0 = np.where(beyond, last, np.floor(kf)).astype(int)
        frac = np.where(beyond, 0.0, kf - k0)
        k1 = np.minimum(k0 + 1, last)
        p0, p1 = rollout[k0], rollout[k1]  # (n_tempos, n_hypotheses, d)
        pos = p0 + frac[:, None, None] * (p1 - p0)
        vel = np.where(beyond, 0.0, tempos)[:, None, None] * (p1 - p0) / dt
        speed = float(np.linalg.norm(v_obs[a]))
        e = np.linalg.norm(
            pos - x_obs[a], axis=2
        ) / length_scale + velocity_weight * np.linalg.norm(vel - v_obs[a], axis=2) / max(
            speed, speed_floor
        )
        w = weights[a] * speed / length_scale if path else weights[a]
        running += w * e.T
        out[a] = running.min(axis=1)
    return out
