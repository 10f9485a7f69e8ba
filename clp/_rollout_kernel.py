"""Compiled mental simulation: many CLP hypotheses stepped together (eq. 5–9).

The recognizer advances 8 hypotheses (4 actions × 2 objects) one 10-ms step
per observed sample. This kernel does a step for every hypothesis in one
compiled call. It computes what :func:`clp.primitive.step` does with
:func:`clp.learning.lwpr_forcing` as the forcing term: LWPR's prediction
(:meth:`clp.lwpr.LWPR.predict`: the same operations in the same order, but
for the Gaussian activations' exponential, computed in vector instructions
within 1 ulp of libm's, and multiply-adds fused into one rounding) and the
support, the largest activation of any trustworthy receptive field
(:func:`clp.learning.activation_support`). The tests compare (within 1e-13 of
LWPR's prediction); on the paper-protocol bench requests the rollouts moved by
at most 4e-16 m and no decision changed.

Forcing tables. Every model's trustworthy receptive fields (RFs) are copied
once into one padded set of arrays (:func:`forcing_tables`): centres and
diag(D) laid out field by field over the RFs, so that a scan over all RFs runs
in vector instructions, and each RF's linear model (slope, mean, β0) in one
row. The support needs no table of its own: it is the smallest distance q
found while predicting, as both read the same RFs.

Candidates. A hypothesis moves little in one step, so most RFs stay far from
it. For each hypothesis and output the kernel keeps the RFs with
√q ≤ √q_track + r at an anchor state a (r = :data:`REACH`), where q_track is
the distance beyond which an RF counts neither for the prediction (w ≤ cutoff)
nor for the support (w ≤ support_low). While the state x stays within
‖x − a‖ ≤ r in the bounding metric (Σ_j max_k D_kj (x_j − a_j)², or
λ_max ‖x − a‖² for full metrics), only those candidates are evaluated: by the
triangle inequality in each RF's metric, √q_k(x) ≥ √q_k(a) − r, so no other
RF can come within q_track. Once the state leaves, all RFs are scanned again
and the anchor moves there. Small relative margins (1e-9) cover rounding (for
full metrics as long as ε · cond(D_k) is far below 1e-9; LWPR's metrics are
near-diagonal). A slot's candidates serve only the model that made them. The
result is exactly that of scanning every RF at every step.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any, NamedTuple

import numpy as np
from numba import carray, njit
from numpy.typing import NDArray

from clp import _lwpr_kernels as _k
from clp.lwpr import KERNELS, LWPR

REACH = 0.5
"""r, in units of √q: how far a state may move from its anchor before every RF
is scanned again. Larger keeps more candidates per step, smaller rescans more
often; 0.5 was the fastest of 0.25–2 on the paper-protocol models."""


class ForcingTables(NamedTuple):
    """Every model's trustworthy receptive fields, padded to ``cap`` per output.

    M models, O outputs, N inputs (normalised units, as :class:`clp.lwpr.LocalModels`).
    """

    counts: NDArray[np.int64]
    """Number of RFs, (M, O)."""
    scan: NDArray[np.float64]
    """Centres and diag(D), field by field over the RFs: (M, O, 2, N, cap)."""
    metric: NDArray[np.float64]
    """Full D for models whose metrics are not diagonal, (M, O, cap, N, N); (M, O, 0, N, N)
    when every model is diagonal."""
    linear: NDArray[np.float64]
    """Per RF (slope (N), mean (N), β0): (M, O, cap, 2N + 1)."""
    norm_in: NDArray[np.float64]
    """(M, N)."""
    norm_out: NDArray[np.float64]
    """(M, O)."""
    kernel: NDArray[np.int64]
    """Activation kernel per model (``clp._lwpr_kernels.GAUSSIAN`` / ``BISQUARE``), (M,)."""
    diag: NDArray[np.bool_]
    """Whether a model's metrics are diagonal, (M,)."""
    bound: NDArray[np.float64]
    """The bounding metric of the candidates' test per input, (M, O, N): max_k D_kj for
    diagonal models, the largest eigenvalue of any D_k otherwise."""


def forcing_tables(models: Sequence[LWPR]) -> ForcingTables:
    """Pack the models' trustworthy receptive fields (:meth:`LWPR.local_models`).

    The models must share their input and output dimensions.
    """
    if not models:
        raise ValueError("no models")
    n, n_out = models[0].config.n_in, models[0].config.n_out
    for model in models:
        if (model.config.n_in, model.config.n_out) != (n, n_out):
            raise ValueError("the models' input and output dimensions differ")
    local = [model.local_models() for model in models]
    cap = max(1, max(len(lm.beta0) for per_model in local for lm in per_model))
    n_models = len(models)
    diag = np.array([model.config.diag_only for model in models], dtype=np.bool_)
    counts = np.zeros((n_models, n_out), dtype=np.int64)
    scan = np.zeros((n_models, n_out, 2, n, cap))
    metric = np.zeros((n_models, n_out, 0 if diag.all() else cap, n, n))
    linear = np.zeros((n_models, n_out, cap, 2 * n + 1))
    bound = np.zeros((n_models, n_out, n))
    for m, per_model in enumerate(local):
        for o, lm in enumerate(per_model):
            c = len(lm.beta0)
            counts[m, o] = c
            scan[m, o, 0, :, :c] = lm.centre.T
            scan[m, o, 1, :, :c] = np.diagonal(lm.metric, axis1=1, axis2=2).T
            linear[m, o, :c] = np.column_stack([lm.slope, lm.mean, lm.beta0])
            if c == 0:
                continue
            if diag[m]:
                bound[m, o] = lm.metric.diagonal(axis1=1, axis2=2).max(axis=0)
            else:
                metric[m, o, :c] = lm.metric
                bound[m, o] = np.linalg.eigvalsh(lm.metric).max() * (1.0 + 1e-6)
    tables = ForcingTables(
        counts=counts,
        scan=scan,
        metric=metric,
        linear=linear,
        norm_in=np.stack([np.asarray(m.config.norm_in, dtype=float) for m in models]),
        norm_out=np.stack([np.asarray(m.config.norm_out, dtype=float) for m in models]),
        kernel=np.array([KERNELS.index(m.config.kernel) for m in models], dtype=np.int64),
        diag=diag,
        bound=bound,
    )
    for a in tables:
        a.setflags(write=False)
    return tables


# The handle (Workspace.handle): sizes, the addresses of the Forcing's arrays, then of the
# workspace's blocks. As in clp._lwpr_kernels, the compiled helpers rebuild views from the
# addresses, so that no reference counting runs in the loops.
H_M, H_O, H_N, H_CAP, H_MCAP, H_NH = range(6)
(
    H_COUNT, H_SCAN, H_METRIC, H_LINEAR, H_NORM_IN, H_NORM_OUT, H_KERNEL, H_DIAG, H_BOUND,
    H_LIMITS,
) = range(6, 16)  # fmt: skip
H_INTS, H_FLOATS, H_VALID = range(16, 19)  # a Workspace's blocks
L_FAR, L_TRACK, L_KEEP, L_MOVE, L_CUTOFF, L_LO, L_HI = range(7)
N_LIMITS = 7

# Multiply-adds are fused (one rounding instead of two): 0.9 of the steps' time, and the
# results move by an ulp or so (the tests hold them to LWPR's within 1e-13).
_FUSED = {"contract"}
_HELPER: dict[str, Any] = dict(
    cache=True,
    error_model="numpy",
    no_cpython_wrapper=True,
    no_cfunc_wrapper=True,
    fastmath=_FUSED,
)
_vp = _k._voidptr


@njit(**_HELPER)
def _count(h):
    return carray(_vp(h[H_COUNT]), (h[H_M], h[H_O]), np.int64)


@njit(**_HELPER)
def _scan_table(h):
    return carray(_vp(h[H_SCAN]), (h[H_M], h[H_O], 2, h[H_N], h[H_CAP]), np.float64)


@njit(**_HELPER)
def _metric(h):
    return carray(_vp(h[H_METRIC]), (h[H_M], h[H_O], h[H_MCAP], h[H_N], h[H_N]), np.float64)


@njit(**_HELPER)
def _linear(h):
    return carray(_vp(h[H_LINEAR]), (h[H_M], h[H_O], h[H_CAP], 2 * h[H_N] + 1), np.float64)


@njit(**_HELPER)
def _norm_in(h):
    return carray(_vp(h[H_NORM_IN]), (h[H_M], h[H_N]), np.float64)


@njit(**_HELPER)
def _norm_out(h):
    return carray(_vp(h[H_NORM_OUT]), (h[H_M], h[H_O]), np.float64)


@njit(**_HELPER)
def _kernel_of(h):
    return carray(_vp(h[H_KERNEL]), (h[H_M],), np.int64)


@njit(**_HELPER)
def _diag(h):
    return carray(_vp(h[H_DIAG]), (h[H_M],), np.bool_)


@njit(**_HELPER)
def _bound(h):
    return carray(_vp(h[H_BOUND]), (h[H_M], h[H_O], h[H_N]), np.float64)


@njit(**_HELPER)
def _lim(h):
    return carray(_vp(h[H_LIMITS]), (h[H_M], N_LIMITS), np.float64)


# A Workspace's int64 block: cand (NH, O, CAP), n_cand (NH, O), idx (CAP), bits (CAP);
# its float64 block: anchor (NH, O, N), q, qc, ws, ys (CAP each), xn (N); valid (NH, O) int64.
@njit(**_HELPER)
def _cand(h):
    return carray(_vp(h[H_INTS]), (h[H_NH], h[H_O], h[H_CAP]), np.int64)


@njit(**_HELPER)
def _n_cand(h):
    at = h[H_INTS] + 8 * h[H_NH] * h[H_O] * h[H_CAP]
    return carray(_vp(at), (h[H_NH], h[H_O]), np.int64)


@njit(**_HELPER)
def _idx(h):
    at = h[H_INTS] + 8 * h[H_NH] * h[H_O] * (h[H_CAP] + 1)
    return carray(_vp(at), (h[H_CAP],), np.int64)


@njit(**_HELPER)
def _bits(h):
    at = h[H_INTS] + 8 * (h[H_NH] * h[H_O] * (h[H_CAP] + 1) + h[H_CAP])
    return carray(_vp(at), (h[H_CAP],), np.int64)


@njit(**_HELPER)
def _scale(h):
    """_bits as doubles."""
    at = h[H_INTS] + 8 * (h[H_NH] * h[H_O] * (h[H_CAP] + 1) + h[H_CAP])
    return carray(_vp(at), (h[H_CAP],), np.float64)


@njit(**_HELPER)
def _anchor(h):
    return carray(_vp(h[H_FLOATS]), (h[H_NH], h[H_O], h[H_N]), np.float64)


@njit(**_HELPER)
def _vec(h, which):
    """Scratch vector ``which`` (0: q, 1: qc, 2: ws, 3: ys)."""
    at = h[H_FLOATS] + 8 * (h[H_NH] * h[H_O] * h[H_N] + which * h[H_CAP])
    return carray(_vp(at), (h[H_CAP],), np.float64)


@njit(**_HELPER)
def _xn(h):
    at = h[H_FLOATS] + 8 * (h[H_NH] * h[H_O] * h[H_N] + 4 * h[H_CAP])
    return carray(_vp(at), (h[H_N],), np.float64)


@njit(**_HELPER)
def _valid(h):
    """1 + the model whose candidates a (hypothesis, output) slot holds; 0: none."""
    return carray(_vp(h[H_VALID]), (h[H_NH], h[H_O]), np.int64)


@njit(**_HELPER)
def _gaussian(w, bits, scale, n, q_far):  # pragma: no cover - compiled
    """w[:n] ← exp(−w/2), the Gaussian activation of the distances in w[:n], in vector
    instructions (libm's exp is one call per value, and was a third of the simulation).

    exp(x) = 2^k e^r with k = round(x / ln 2), r = x − k ln 2 (ln 2 in two parts, the first
    exact in k ln 2), e^r by its Taylor polynomial of degree 13 (|r| ≤ ln 2 / 2, so the
    truncation is below 1e-17), and 2^k made from its exponent bits in ``bits``, which
    ``scale`` views as doubles. Within 1 ulp of libm's exp (tested). The distances are at
    most q_far; if that allows values below e^−708, where 2^k would be subnormal (a
    cutoff below e^−708), libm's exp does them all.
    """
    if not q_far <= 1416.0:
        for a in range(n):
            w[a] = math.exp(-0.5 * w[a])
        return
    for a in range(n):
        x = -0.5 * w[a]
        kf = np.floor(x * 1.4426950408889634 + 0.5)
        r = (x - kf * 6.93147180369123816490e-01) - kf * 1.90821492927058770002e-10
        p = 1.0 / 6227020800.0
        p = p * r + 1.0 / 479001600.0
        p = p * r + 1.0 / 39916800.0
        p = p * r + 1.0 / 3628800.0
        p = p * r + 1.0 / 362880.0
        p = p * r + 1.0 / 40320.0
        p = p * r + 1.0 / 5040.0
        p = p * r + 1.0 / 720.0
        p = p * r + 1.0 / 120.0
        p = p * r + 1.0 / 24.0
        p = p * r + 1.0 / 6.0
        p = p * r + 0.5
        w[a] = 1.0 + (r + r * r * p)
        bits[a] = (np.int64(kf) + 1023) << 52
    for a in range(n):
        w[a] *= scale[a]


@njit(cache=True, error_model="numpy")
def gaussian_activation(q):  # pragma: no cover - compiled
    """exp(−q/2) for each q >= 0 as the step kernel computes it (for tests)."""
    w = q.copy()
    bits = np.empty(len(q), dtype=np.int64)
    _gaussian(w, bits, bits.view(np.float64), len(q), q.max() if len(q) else 0.0)
    return w


@njit(**_HELPER)
def _q6(h, m, o, k, x0, x1, x2, x3, x4, x5):  # pragma: no cover - compiled
    """q of RF k of a diagonal 6-input model at (x0, …, x5), unrolled (the order of
    ``clp._lwpr_kernels._distance``), so that loops over RFs run in vector instructions."""
    scan = _scan_table(h)
    e0 = x0 - scan[m, o, 0, 0, k]
    e1 = x1 - scan[m, o, 0, 1, k]
    e2 = x2 - scan[m, o, 0, 2, k]
    e3 = x3 - scan[m, o, 0, 3, k]
    e4 = x4 - scan[m, o, 0, 4, k]
    e5 = x5 - scan[m, o, 0, 5, k]
    q = 0.0 + scan[m, o, 1, 0, k] * e0 * e0
    q = q + scan[m, o, 1, 1, k] * e1 * e1
    q = q + scan[m, o, 1, 2, k] * e2 * e2
    q = q + scan[m, o, 1, 3, k] * e3 * e3
    q = q + scan[m, o, 1, 4, k] * e4 * e4
    return q + scan[m, o, 1, 5, k] * e5 * e5


@njit(**_HELPER)
def _distance(h, m, o, k):  # pragma: no cover - compiled
    """q of RF k at xn, in the operation order of ``clp._lwpr_kernels._distance``."""
    scan, xn = _scan_table(h), _xn(h)
    nz = h[H_N]
    q = 0.0
    if _diag(h)[m]:
        if nz == 6:
            q = _q6(h, m, o, k, xn[0], xn[1], xn[2], xn[3], xn[4], xn[5])
        else:
            for j in range(nz):
                e = xn[j] - scan[m, o, 0, j, k]
                q += scan[m, o, 1, j, k] * e * e
    else:
        D = _metric(h)
        for j in range(nz):
            row = 0.0
            for i in range(nz):
                row += D[m, o, k, j, i] * (xn[i] - scan[m, o, 0, i, k])
            q += (xn[j] - scan[m, o, 0, j, k]) * row
    return q


@njit(**_HELPER)
def _scan(h, m, o):  # pragma: no cover - compiled
    """q of every RF of output o at xn into the q scratch vector."""
    c = _count(h)[m, o]
    q = _vec(h, 0)
    if _diag(h)[m]:
        scan, xn = _scan_table(h), _xn(h)
        if h[H_N] == 6:
            x0, x1, x2, x3, x4, x5 = xn[0], xn[1], xn[2], xn[3], xn[4], xn[5]
            for k in range(c):
                q[k] = _q6(h, m, o, k, x0, x1, x2, x3, x4, x5)
        else:
            for k in range(c):
                q[k] = 0.0
            for j in range(h[H_N]):
                xj = xn[j]
                for k in range(c):
                    e = xj - scan[m, o, 0, j, k]
                    q[k] += scan[m, o, 1, j, k] * e * e
    else:
        for k in range(c):
            q[k] = _distance(h, m, o, k)


@njit(inline="always", **_HELPER)
def _output(h, i, m, o):  # pragma: no cover - compiled
    """LWPR's prediction of output o for hypothesis i at xn, the smallest q of any RF of that
    output if it is within q_track (else inf: the support is 0 there), and whether every RF
    was scanned (rather than the slot's candidates)."""
    cand, n_cand, anchor, valid = _cand(h), _n_cand(h), _anchor(h), _valid(h)
    lim, bound, xn = _lim(h), _bound(h), _xn(h)
    q, qc, ws, ys, idx = _vec(h, 0), _vec(h, 1), _vec(h, 2), _vec(h, 3), _idx(h)
    nz = h[H_N]
    moved = 0.0
    for j in range(nz):
        e = xn[j] - anchor[i, o, j]
        moved += bound[m, o, j] * e * e
    scanned = not (valid[i, o] == m + 1 and moved <= lim[m, L_MOVE])
    if not scanned:
        nc = n_cand[i, o]
        if nz == 6 and _diag(h)[m]:
            x0, x1, x2, x3, x4, x5 = xn[0], xn[1], xn[2], xn[3], xn[4], xn[5]
            for a in range(nc):
                qc[a] = _q6(h, m, o, cand[i, o, a], x0, x1, x2, x3, x4, x5)
        else:
            for a in range(nc):
                qc[a] = _distance(h, m, o, cand[i, o, a])
    else:
        _scan(h, m, o)
        keep = lim[m, L_KEEP]
        nc = 0
        for k in range(_count(h)[m, o]):
            cand[i, o, nc] = k
            nc += q[k] <= keep
        n_cand[i, o] = nc
        for j in range(nz):
            anchor[i, o, j] = xn[j]
        valid[i, o] = m + 1
        for a in range(nc):
            qc[a] = q[cand[i, o, a]]
    # the candidates within q_far, in the RFs' order (the prediction's order of summation)
    q_far, q_track = lim[m, L_FAR], lim[m, L_TRACK]
    q_min = np.inf
    na = 0
    for a in range(nc):
        qa = qc[a]
        q_min = min(q_min, qa)
        idx[na] = cand[i, o, a]
        ws[na] = qa
        na += qa <= q_far
    kernel = _kernel_of(h)[m]
    if kernel == _k.GAUSSIAN:
        _gaussian(ws, _bits(h), _scale(h), na, q_far)
    else:
        for a in range(na):
            ws[a] = _k._kernel(ws[a], kernel)[0]
    lin = _linear(h)
    if nz == 6:
        x0, x1, x2, x3, x4, x5 = xn[0], xn[1], xn[2], xn[3], xn[4], xn[5]
        for a in range(na):
            k = idx[a]
            y = lin[m, o, k, 12] + lin[m, o, k, 0] * (x0 - lin[m, o, k, 6])
            y = y + lin[m, o, k, 1] * (x1 - lin[m, o, k, 7])
            y = y + lin[m, o, k, 2] * (x2 - lin[m, o, k, 8])
            y = y + lin[m, o, k, 3] * (x3 - lin[m, o, k, 9])
            y = y + lin[m, o, k, 4] * (x4 - lin[m, o, k, 10])
            ys[a] = y + lin[m, o, k, 5] * (x5 - lin[m, o, k, 11])
    else:
        for a in range(na):
            k = idx[a]
            y = lin[m, o, k, 2 * nz]
            for j in range(nz):
                y += lin[m, o, k, j] * (xn[j] - lin[m, o, k, nz + j])
            ys[a] = y
    cutoff = lim[m, L_CUTOFF]
    yp = 0.0
    sum_w = 0.0
    for a in range(na):
        w = ws[a]
        if w > cutoff:
            yp += w * ys[a]
            sum_w += w
    f = (yp / sum_w) * _norm_out(h)[m, o] if sum_w > 0.0 else 0.0
    return f, q_min if q_min <= q_track else np.inf, scanned


@njit(**_HELPER)
def _support(h, m, q_min):
    """The support ramp (lwpr_forcing's) at the largest activation exp(−q_min / 2)."""
    lim = _lim(h)
    lo, hi = lim[m, L_LO], lim[m, L_HI]
    w = np.exp(-0.5 * q_min) if q_min < np.inf else 0.0
    s = (w - lo) / (hi - lo)
    return min(max(s, 0.0), 1.0)


@njit(cache=True, error_model="numpy")
def limits(kernel, cutoff, sup_lo, sup_hi, reach):  # pragma: no cover - compiled
    """Per model (M, 7): q_far, q_track, the candidates' bound, the anchor's, the cutoff, and
    the support ramp (support_low, support_high)."""
    out = np.empty((kernel.shape[0], N_LIMITS))
    q_sup = -2.0 * np.log(sup_lo) * (1.0 + 1e-9) if sup_lo > 0.0 else np.inf
    for m in range(kernel.shape[0]):
        q_far = _k._q_beyond(cutoff, kernel[m])
        q_track = max(q_far, q_sup)
        out[m, L_FAR] = q_far
        out[m, L_TRACK] = q_track
        out[m, L_KEEP] = ((np.sqrt(q_track) + reach) * (1.0 + 1e-9)) ** 2
        out[m, L_MOVE] = reach * reach * (1.0 - 1e-9)
        out[m, L_CUTOFF] = cutoff
        out[m, L_LO] = sup_lo
        out[m, L_HI] = sup_hi
    return out


def _check_tables(tables: ForcingTables) -> None:
    """The dtypes and shapes the compiled kernels assume (they read raw addresses)."""
    n_models, n_out, _, n, cap = tables.scan.shape
    expected = {
        "counts": (np.int64, (n_models, n_out)),
        "scan": (np.float64, (n_models, n_out, 2, n, cap)),
        "metric": (np.float64, (n_models, n_out, tables.metric.shape[2], n, n)),
        "linear": (np.float64, (n_models, n_out, cap, 2 * n + 1)),
        "norm_in": (np.float64, (n_models, n)),
        "norm_out": (np.float64, (n_models, n_out)),
        "kernel": (np.int64, (n_models,)),
        "diag": (np.bool_, (n_models,)),
        "bound": (np.float64, (n_models, n_out, n)),
    }
    for name, (dtype, shape) in expected.items():
        a = getattr(tables, name)
        if a.dtype != dtype or a.shape != shape or not a.flags.c_contiguous:
            raise ValueError(
                f"tables.{name} is {a.dtype} {a.shape}, expected C-contiguous "
                f"{np.dtype(dtype)} {shape}"
            )
    if tables.metric.shape[2] not in (0, cap) or (
        tables.metric.shape[2] == 0 and not tables.diag.all()
    ):
        raise ValueError("tables.metric must hold every RF's D when a model is not diagonal")
    if np.any(tables.counts > cap) or np.any(tables.counts < 0):
        raise ValueError("tables.counts exceeds the tables' capacity")


class Forcing:
    """The compiled forcing term of M models: their tables and the limits of the
    candidates' test. :meth:`workspace` gives the state of n hypotheses to step.

    The object must outlive every handle made from it.
    """

    def __init__(
        self,
        tables: ForcingTables,
        cutoff: float,
        support: tuple[float, float],
        reach: float = REACH,
    ) -> None:
        if not 0.0 <= cutoff < 1.0:
            raise ValueError(f"cutoff must be in [0, 1), got {cutoff}")
        if not 0.0 <= support[0] < support[1] <= 1.0:
            raise ValueError(f"need 0 <= support_low < support_high <= 1, got {support}")
        if not reach >= 0.0:
            raise ValueError(f"reach must be >= 0, got {reach}")
        _check_tables(tables)
        self.tables = tables
        self.support = (float(support[0]), float(support[1]))
        self.scans = 0
        """After a call: how many (row, output) pairs scanned every RF."""
        self._arrays = (
            *tables,
            limits(tables.kernel, float(cutoff), *self.support, float(reach)),
        )
        n_models, n_out, _, n, cap = tables.scan.shape
        self._sizes = (n_models, n_out, n, cap, tables.metric.shape[2])
        self._addresses = tuple(a.ctypes.data for a in self._arrays)

    def workspace(self, n_hypotheses: int) -> Workspace:
        """Candidates and scratch vectors for stepping ``n_hypotheses`` hypotheses."""
        return Workspace(self, n_hypotheses)

    def __call__(
        self, m: int, Z: NDArray, path: bool = False, workspace: Workspace | None = None
    ) -> tuple[NDArray, NDArray]:
        """(f (n, d), support (n,)) of model m at the goal-centred states Z, (n, 2d).

        With ``path`` the rows are successive states of one hypothesis (slot 0 of
        ``workspace``, a new one by default), evaluated with its candidates as
        :func:`clp_steps` does; otherwise every RF is scanned at every row. The results are
        the same. :attr:`scans` is then the number of (row, output) pairs that scanned
        every RF.
        """
        Z = np.ascontiguousarray(Z, dtype=float)
        n_models, n_out, _, n, _ = self.tables.scan.shape
        if Z.ndim != 2 or Z.shape[1] != n:
            raise ValueError(f"Z has shape {Z.shape}, expected (n, {n})")
        if not 0 <= m < n_models:
            raise ValueError(f"model {m} does not exist (there are {n_models})")
        F = np.empty((Z.shape[0], n_out))
        S = np.empty(Z.shape[0])
        work = self.workspace(1) if workspace is None else workspace
        self.scans = forcing_rows(work.handle, m, Z, path, F, S)
        return F, S


class Workspace:
    """Each hypothesis' candidates and the kernels' scratch vectors, in three blocks, and
    the :attr:`handle` :func:`clp_steps` reads them and the :class:`Forcing` through.

    Any state of the candidates is correct: a slot's list is used only for the model that
    made it and near its anchor, otherwise every RF is scanned. The object must outlive
    every use of its handle.
    """

    def __init__(self, forcing: Forcing, n_hypotheses: int) -> None:
        n_models, n_out, n, cap, _ = forcing._sizes
        nh = max(1, n_hypotheses)
        self._forcing = forcing  # keeps the tables alive
        self._ints = np.empty(nh * n_out * (cap + 1) + 2 * cap, dtype=np.int64)
        self._floats = np.empty(nh * n_out * n + 4 * cap + n)
        self._valid = np.zeros(nh * n_out, dtype=np.int64)
        self.handle = (
            *forcing._sizes, nh, *forcing._addresses,
            self._ints.ctypes.data, self._floats.ctypes.data, self._valid.ctypes.data,
        )  # fmt: skip

    def reset(self) -> None:
        """Forget every candidate list (not needed for correctness)."""
        self._valid[:] = 0


@njit(cache=True, error_model="numpy")
def forcing_rows(h, m, Z, path, F, S):  # pragma: no cover - compiled
    """f and the support of model m for each row of Z into F and S (as hypothesis 0, its
    candidates kept from row to row with ``path``); returns how many (row, output) pairs
    scanned every RF."""
    xn, norm_in, valid = _xn(h), _norm_in(h), _valid(h)
    scans = 0
    for r in range(Z.shape[0]):
        for j in range(h[H_N]):
            xn[j] = Z[r, j] / norm_in[m, j]
        q_min = np.inf
        for o in range(h[H_O]):
            if not path:
                valid[0, o] = 0
            F[r, o], q_o, scanned = _output(h, 0, m, o)
            q_min = min(q_min, q_o)
            scans += scanned
        S[r] = _support(h, m, q_min)
    return scans


@njit(cache=True, error_model="numpy", fastmath=_FUSED)
def clp_steps(n_steps, x, v, g, pen, model_of, h, prim, out):  # pragma: no cover - compiled
    """Advance hypotheses ``n_steps`` steps of semi-implicit Euler, in place.

    Args:
        x, v, g: positions, velocities, goals, shape (n, d); x, v updated.
        pen: ∫h dt per hypothesis, shape (n,); updated.
        model_of: index of each hypothesis' forcing model, shape (n,).
        h: :attr:`Workspace.handle` for at least n hypotheses of d-dimensional models (2d
            inputs, d outputs); its candidates are updated.
        prim: (K, D, p0, p1, p2, length_scale, goal_radius · length_scale, dt).
        out: positions after each step, shape (n_steps, n, d).
    """
    n, d = x.shape
    k_spring, damping, p0, p1, p2, ell, eps, dt = (
        prim[0], prim[1], prim[2], prim[3], prim[4], prim[5], prim[6], prim[7]
    )  # fmt: skip
    if n > h[H_NH] or h[H_N] != 2 * d or h[H_O] != d or out.shape[0] < n_steps:
        raise ValueError("the states do not fit the workspace (hypotheses or dimensions)")
    for i in range(n):
        if not 0 <= model_of[i] < h[H_M]:
            raise ValueError("model_of names a model the workspace does not have")
    xn, norm_in = _xn(h), _norm_in(h)
    f = np.empty((n, d))
    support = np.empty(n)
    for step in range(n_steps):
        for i in range(n):
            m = model_of[i]
            for j in range(d):
                xn[j] = (x[i, j] - g[i, j]) / norm_in[m, j]
                xn[d + j] = v[i, j] / norm_in[m, d + j]
            q_min = np.inf
            for o in range(h[H_O]):
                f[i, o], q_o, _ = _output(h, i, m, o)
                q_min = min(q_min, q_o)
            support[i] = _support(h, m, q_min)
        for i in range(n):
            dist2 = 0.0
            radial = 0.0
            for j in range(d):
                e = x[i, j] - g[i, j]
                dist2 += e * e
                radial += v[i, j] * e
            rdot = radial / np.sqrt(dist2 + eps * eps)
            inner = np.exp(min(p2 * rdot / ell, 50.0))
            h_i = p0 * np.exp(p1 * inner)
            gain = np.exp(-pen[i]) * support[i]
            for j in range(d):
                acc = k_spring * (g[i, j] - x[i, j]) - damping * v[i, j]
                acc += gain * k_spring * f[i, j]
                v[i, j] += acc * dt
                x[i, j] += v[i, j] * dt
                out[step, i, j] = x[i, j]
            pen[i] += h_i * dt
