"""Compiled mental simulation: many CLP hypotheses stepped together (eq. 5–9).

The recognizer advances 8 hypotheses (4 actions × 2 objects) one 10-ms step
per observed sample. In numpy that is a few dozen small-array operations and
4 LWPR calls per step, dominated by interpreter overhead; this kernel does a
step for every hypothesis in one compiled call, calling LWPR's compiled
prediction directly. It computes exactly what :func:`clp.primitive.step` does
with :func:`clp.learning.lwpr_forcing` as the forcing term (the tests compare
the two).
"""

from __future__ import annotations

import numpy as np
from numba import njit

from clp._lwpr_kernels import predict_rows


@njit(cache=True, error_model="numpy")
def clp_steps(
    n_steps,
    x,
    v,
    g,
    pen,
    model_of,
    handles,
    cutoff,
    sup_c,
    sup_d,
    sup_diag,
    sup_start,
    sup_norm,
    sup_lo,
    sup_hi,
    prim,
    out,
):  # pragma: no cover - compiled
    """Advance hypotheses ``n_steps`` steps of semi-implicit Euler, in place.

    Args:
        x, v, g: positions, velocities, goals, shape (n, d); x, v updated.
        pen: ∫h dt per hypothesis, shape (n,); updated.
        model_of: index of each hypothesis' forcing model, shape (n,).
        handles: tuple of LWPR kernel handles, one per model.
        cutoff: LWPR prediction cutoff.
        sup_c, sup_d: centres (K, 2d) and metrics (K, 2d, 2d) of every model's
            trustworthy receptive fields, concatenated; model m owns rows
            sup_start[m]:sup_start[m + 1]; sup_diag[m] marks diagonal metrics.
        sup_norm: input normalisation per model, shape (n_models, 2d).
        sup_lo, sup_hi: support ramp (activation where f starts / is fully on).
        prim: (K, D, p0, p1, p2, length_scale, goal_radius · length_scale, dt).
        out: positions after each step, shape (n_steps, n, d).
    """
    n, d = x.shape
    k_spring, damping, p0, p1, p2, ell, eps, dt = (
        prim[0], prim[1], prim[2], prim[3], prim[4], prim[5], prim[6], prim[7]
    )  # fmt: skip
    n_models = len(handles)
    z = np.empty((n, 2 * d))
    f = np.empty((n, d))
    support = np.empty(n)
    zm = np.empty((n, 2 * d))
    fm = np.empty((n, d))
    conf = np.empty((n, d))
    xn = np.empty(2 * d)
    rows = np.empty(n, dtype=np.int64)
    # The support saturates: once some RF has w >= sup_hi it is 1 whatever the
    # nearest RF is, so the scan stops there (q_full is -2 ln sup_hi, a hair
    # smaller so that exp(-q/2) >= sup_hi holds despite rounding). The RF that
    # was nearest at the previous step is tried first.
    q_full = -2.0 * np.log(sup_hi) * (1.0 - 1e-12) - 1e-12
    near = np.full(n, -1, dtype=np.int64)
    for step in range(n_steps):
        for i in range(n):
            for j in range(d):
                z[i, j] = x[i, j] - g[i, j]
                z[i, d + j] = v[i, j]
        for m in range(n_models):
            count = 0
            for i in range(n):
                if model_of[i] == m:
                    rows[count] = i
                    zm[count] = z[i]
                    count += 1
            if count == 0:
                continue
            predict_rows(zm[:count], cutoff, False, fm[:count], conf[:count], handles[m])
            lo_k, hi_k = sup_start[m], sup_start[m + 1]
            for r in range(count):
                i = rows[r]
                f[i] = fm[r]
                for j in range(2 * d):
                    xn[j] = z[i, j] / sup_norm[m, j]
                best = np.inf
                first = near[i] if lo_k <= near[i] < hi_k else lo_k
                for t in range(hi_k - lo_k):
                    k = first + t
                    if k >= hi_k:
                        k -= hi_k - lo_k
                    q = 0.0
                    if sup_diag[m]:
                        for j in range(2 * d):
                            dx = xn[j] - sup_c[k, j]
                            q += sup_d[k, j, j] * dx * dx
                            if q >= best:
                                break
                    else:
                        for a in range(2 * d):
                            dxa = xn[a] - sup_c[k, a]
                            for b in range(2 * d):
                                q += dxa * sup_d[k, a, b] * (xn[b] - sup_c[k, b])
                    if q < best:
                        best = q
                        near[i] = k
                        if best <= q_full:
                            break
                w = np.exp(-0.5 * best) if best < np.inf else 0.0
                s = (w - sup_lo) / (sup_hi - sup_lo)
                support[i] = min(max(s, 0.0), 1.0)
        for i in range(n):
            dist2 = 0.0
            radial = 0.0
            for j in range(d):
                e = x[i, j] - g[i, j]
                dist2 += e * e
                radial += v[i, j] * e
            rdot = radial / np.sqrt(dist2 + eps * eps)
            inner = np.exp(min(p2 * rdot / ell, 50.0))
            h = p0 * np.exp(p1 * inner)
            gain = np.exp(-pen[i]) * support[i]
            for j in range(d):
                acc = k_spring * (g[i, j] - x[i, j]) - damping * v[i, j]
                acc += gain * k_spring * f[i, j]
                v[i, j] += acc * dt
                x[i, j] += v[i, j] * dt
                out[step, i, j] = x[i, j]
            pen[i] += h * dt
