"""Data support: whether the observed state is one an action's demonstrations went through.

The cumulative error (:mod:`clp.cumulative_error`) asks whether the mental
simulation of a hypothesis stays close to the observation. A learned forcing
term only knows the states its demonstrations visited: started from a state
far from them, it fades to the spring–damper (:func:`clp.learning.lwpr_forcing`)
and simulates a plain reach to the goal, which can look like the observation
as well as the action that was really performed. This term asks the model
itself: how far is the observed state from every receptive field of the
action's LWPR?

Per observed sample a and hypothesis i (action a_i, goal g_i):

    q_ai = min_k min over α ∈ [α_lo, α_hi] of (z − c_k)ᵀ D_k (z − c_k),  z = [x_a − g_i, ẋ_a / α]

(the smallest Mahalanobis distance to a trustworthy receptive field, in LWPR's
normalised inputs, with the observed velocity brought to the demonstrations'
tempo by the best tempo of the recognizer's range: for each field the
distance is a quadratic in u = 1/α, minimised in closed form), and

    s_ai = w_a · min(q_ai, q_max) / 2,

the sample's weight w_a being the one of the cumulative error (the path the
hand moved in ℓ, or the interval). ½ q is −log of the receptive field's
activation: an observed state at a centre adds nothing, one far from every
field adds at most q_max / 2 per unit of path. The recognizer adds μ Σ s to
each hypothesis' error (μ, ``support_weight``, chosen on the training split;
0 leaves the paper's comparison of simulations alone). Everything here reads
only the observation so far: the term is causal and skips occluded samples.
"""

from __future__ import annotations

import functools
from collections.abc import Sequence

import numpy as np
from numba import njit
from numpy.typing import NDArray

from clp.learning import support_table
from clp.lwpr import LWPR

Array = NDArray[np.float64]

#: Largest q counted per sample: a state this far from every receptive field
#: (exp(−q/2) ≈ 5e-5 of a centre's activation) is simply "unsupported".
DISTANCE_CAP = 20.0


class DataSupport:
    """The support term of every hypothesis, for the forcing models of their actions.

    Args:
        models: each hypothesis' action's LWPR (forcing model), in hypothesis order.
        goals: each hypothesis' goal, shape (n_hypotheses, d).
        tempo_range: (α_lo, α_hi), the slowest and fastest tempo of the observation
            against the demonstrations.
        cap: q_max.
    """

    def __init__(
        self,
        models: Sequence[LWPR],
        goals: Array,
        tempo_range: tuple[float, float],
        cap: float = DISTANCE_CAP,
    ) -> None:
        goals = np.asarray(goals, dtype=float)
        if goals.ndim != 2 or goals.shape[0] != len(models):
            raise ValueError(f"goals has shape {goals.shape}, expected ({len(models)}, d)")
        low, high = (float(a) for a in tempo_range)
        if not 0 < low <= high < np.inf:
            raise ValueError(f"tempo_range must be 0 < low <= high, got {tempo_range}")
        if not cap > 0:
            raise ValueError(f"cap must be > 0, got {cap}")
        self._fields = _fields(tuple(models), tuple(m.n_data for m in models), goals.shape[1])
        self._goals = np.ascontiguousarray(goals)
        self._u = (1.0 / high, 1.0 / low)
        self._cap = float(cap)
        self._last = np.zeros(len(models), dtype=np.int64)  # each one's nearest field so far

    def distances(self, x: Array, v: Array) -> Array:
        """q of every sample and hypothesis, capped; x, v shape (m, d), out (m, n_hypotheses)."""
        f = self._fields
        return _distances(
            np.ascontiguousarray(x, dtype=float), np.ascontiguousarray(v, dtype=float),
            self._goals, f.norm_in, f.c, f.d, f.diag, f.diagonal, f.leaf_start, f.leaf_rows,
            f.box, f.schur, *self._u, self._cap, self._last,
        )  # fmt: skip

    def increments(self, x: Array, v: Array, weights: Array) -> Array:
        """s of every sample and hypothesis: weights (m,) times half the capped distance."""
        return np.asarray(weights, dtype=float)[:, None] * 0.5 * self.distances(x, v)


@functools.lru_cache(maxsize=32)
def _fields(models: tuple[LWPR, ...], n_data: tuple[int, ...], dim: int) -> _Fields:
    """The hypotheses' tables, cached per models and their sample counts (a model that
    learns more gets new ones): recognizers over the same model set share them."""
    return _Fields([support_table(m) for m in models], dim)


class _Fields:
    """Every hypothesis' trustworthy receptive fields, one after another (hypothesis i owns
    rows start[i]:start[i + 1]), grouped into leaves of nearby centres (hypothesis i owns
    leaves leaf_start[i]:leaf_start[i + 1], leaf l rows leaf_rows[l]:leaf_rows[l + 1]), in
    the layouts the compiled search reads."""

    def __init__(self, tables: Sequence[tuple[Array, Array, bool, Array]], dim: int) -> None:
        n_in = 2 * dim
        self.diagonal = np.array([t[2] for t in tables], dtype=np.bool_)
        self.norm_in = np.ascontiguousarray([t[3] for t in tables], dtype=float).reshape(-1, n_in)
        cs: list[Array] = []
        ds: list[Array] = []
        rows, leaf_start = [0], [0]
        for c, d, _, _ in tables:
            c, d = c.reshape(-1, n_in), d.reshape(-1, n_in, n_in)
            leaves = _leaves(c[:, :dim], np.arange(len(c)))
            cs += [c[group] for group in leaves]
            ds += [d[group] for group in leaves]
            for group in leaves:
                rows.append(rows[-1] + len(group))
            leaf_start.append(leaf_start[-1] + len(leaves))
        self.c = np.ascontiguousarray(np.concatenate(cs)) if cs else np.zeros((0, n_in))
        self.d = np.ascontiguousarray(np.concatenate(ds)) if ds else np.zeros((0, n_in, n_in))
        self.leaf_rows = np.asarray(rows, dtype=np.int64)
        self.leaf_start = np.asarray(leaf_start, dtype=np.int64)
        self.start = self.leaf_rows[self.leaf_start]
        self.diag = np.ascontiguousarray(np.diagonal(self.d, axis1=1, axis2=2))
        # A leaf's box of centre positions and its smallest metric weights: for diagonal
        # metrics Σ_i min D_ii · (distance to the box along i)² bounds every field's q.
        n_leaves = len(rows) - 1
        self.box = np.zeros((n_leaves, 3, dim))  # low, high, smallest weight
        for leaf in range(n_leaves):
            r = slice(rows[leaf], rows[leaf + 1])
            self.box[leaf, 0] = self.c[r, :dim].min(axis=0)
            self.box[leaf, 1] = self.c[r, :dim].max(axis=0)
            self.box[leaf, 2] = self.diag[r, :dim].min(axis=0)
        for h, diagonal in enumerate(self.diagonal):
            if not diagonal:  # the box bound holds for diagonal metrics only
                self.box[leaf_start[h] : leaf_start[h + 1], 2] = 0.0
        pp, pv, vv = self.d[:, :dim, :dim], self.d[:, :dim, dim:], self.d[:, dim:, dim:]
        # dpᵀ S_k dp, S_k the Schur complement of D_k's velocity block, is the smallest q over
        # every velocity: a lower bound that lets a far field be skipped (full metrics).
        self.schur = np.zeros_like(pp)
        full = ~np.repeat(self.diagonal, np.diff(self.start))
        if full.any():
            self.schur[full] = pp[full] - pv[full] @ np.linalg.solve(
                vv[full], np.swapaxes(pv[full], 1, 2)
            )
        self.schur = np.ascontiguousarray(self.schur)


#: Fields per leaf at most: a leaf is split at the median of its widest axis until then.
LEAF_SIZE = 12


def _leaves(positions: Array, rows: NDArray[np.int64]) -> list[NDArray[np.int64]]:
    """``rows`` split into groups of nearby centres (a k-d split), at most LEAF_SIZE each."""
    if len(rows) <= LEAF_SIZE:
        return [rows] if len(rows) else []
    p = positions[rows]
    axis = int(np.argmax(p.max(axis=0) - p.min(axis=0)))
    order = rows[np.argsort(p[:, axis], kind="stable")]
    half = len(order) // 2
    return _leaves(positions, order[:half]) + _leaves(positions, order[half:])


def distances_reference(
    model: LWPR, goal: Array, x: Array, v: Array, tempos: Array, cap: float = DISTANCE_CAP
) -> Array:
    """q at the best of the given tempos, by brute force over every receptive field (the
    definition the compiled closed form is tested against), shape (m,)."""
    c, d, _, norm_in = support_table(model)
    best = np.full(len(x), cap)
    for alpha in tempos:
        z = np.hstack([x - goal, v / alpha]) / norm_in
        dz = z[:, None, :] - c[None]
        q = np.einsum("mki,kij,mkj->mk", dz, d, dz)
        best = np.minimum(best, q.min(axis=1))
    return best


@njit(cache=True)
def _distances(
    x,
    v,
    goals,
    norm_in,
    c,
    d,
    dd,
    diagonal,
    leaf_start,
    leaf_rows,
    box,
    schur,
    u_lo,
    u_hi,
    cap,
    last,
):  # pragma: no cover - compiled
    """For every sample s and hypothesis h: min over h's fields k and u ∈ [u_lo, u_hi] of
    |w0 + u w1|²_{D_k}, w0 = [(x − g_h)/n − c_p, −c_v], w1 = [0, v/n] — a quadratic
    a + 2bu + gu² per field, minimised at u = −b/g (clipped).

    The field nearest to the hypothesis' previous sample (``last``, updated) is measured
    first; then a leaf whose box bound is not below the best so far is skipped whole, and
    a field whose position-only bound is not below it is skipped: the same minimum,
    found sooner. Diagonal metrics (LWPR's default) take O(N) per field, full ones O(N²)."""
    m, dim = x.shape
    n_in = 2 * dim
    n_hyp = goals.shape[0]
    out = np.empty((m, n_hyp))
    w0 = np.empty(n_in)
    w1 = np.zeros(n_in)
    xn = np.empty(dim)
    for h in range(n_hyp):  # each hypothesis' fields stay in cache over the samples
        lo, hi = leaf_rows[leaf_start[h]], leaf_rows[leaf_start[h + 1]]
        diag = diagonal[h]
        for s in range(m):
            best = cap
            if hi == lo:
                out[s, h] = best
                continue
            for i in range(dim):
                xn[i] = (x[s, i] - goals[h, i]) / norm_in[h, i]
                w1[dim + i] = v[s, i] / norm_in[h, dim + i]
            first = min(max(last[h], lo), hi - 1)
            nearest = first
            for leaf in range(leaf_start[h] - 1, leaf_start[h + 1]):
                if leaf < leaf_start[h]:  # the previous nearest field alone, first
                    k_lo, k_hi = first, first + 1
                else:
                    bound = 0.0
                    for i in range(dim):
                        gap = max(box[leaf, 0, i] - xn[i], xn[i] - box[leaf, 1, i], 0.0)
                        bound += box[leaf, 2, i] * gap * gap
                    if bound >= best:
                        continue
                    k_lo, k_hi = leaf_rows[leaf], leaf_rows[leaf + 1]
                for k in range(k_lo, k_hi):
                    for i in range(dim):
                        w0[i] = xn[i] - c[k, i]
                    bound = 0.0
                    if diag:
                        for i in range(dim):
                            bound += dd[k, i] * w0[i] * w0[i]
                    else:
                        for i in range(dim):
                            for j in range(dim):
                                bound += w0[i] * schur[k, i, j] * w0[j]
                    if bound >= best:
                        continue
                    for i in range(dim):
                        w0[dim + i] = -c[k, dim + i]
                    a, b, g = 0.0, 0.0, 0.0
                    if diag:
                        a = bound
                        for i in range(dim, n_in):
                            a += dd[k, i] * w0[i] * w0[i]
                            b += dd[k, i] * w0[i] * w1[i]
                            g += dd[k, i] * w1[i] * w1[i]
                    else:
                        for i in range(n_in):
                            d0, d1 = 0.0, 0.0
                            for j in range(n_in):
                                d0 += d[k, i, j] * w0[j]
                                d1 += d[k, i, j] * w1[j]
                            a += w0[i] * d0
                            b += w1[i] * d0
                            g += w1[i] * d1
                    u = u_lo
                    if g > 0.0:
                        u = min(max(-b / g, u_lo), u_hi)
                    elif b < 0.0:
                        u = u_hi
                    q = a + 2.0 * b * u + g * u * u
                    if q < best:
                        best, nearest = q, k
            last[h] = nearest
            out[s, h] = max(best, 0.0)
    return out
