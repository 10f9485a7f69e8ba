"""Compiled inner loops of LWPR (numba, ``cache=True``).

State layout. The model state lives in preallocated blocks, struct-of-arrays style; a block's
first axis selects the field, the next two the output dimension ``d`` and the receptive field
``k``, so that one field of all RFs of an output is contiguous:

========  ==========================  ======================================================
block     shape                       contents (index constants below)
========  ==========================  ======================================================
par       (N_PAR,)                    float parameters (P_*)
flags     (N_FLAGS,) int64            integer parameters (F_*)
init      (3, N, N)                   init_D, init_M, init_alpha
norm_in   (N,); norm_out (n_out,)     normalisation of inputs and outputs
stats     (2, N); n_seen (1,) int64   mean and variance of the raw inputs; updates seen
counts    (2, n_out) int64            num_rfs, n_pruned
mat       (9, n_out, cap, N, N)       D, M, alpha, b, h (N × N) and SXresYres, SSXres, U, P
                                      (row r = PLS direction r)
vec       (13, n_out, cap, N)         c, mean_x, var_x and, per direction, beta, SSs2,
                                      SSYres, H, r, sum_w, sum_e_cv2, n_data, lambda, s
scal      (4, n_out, cap)             beta0, sum_e2, SSp, w
ints      (2, n_out, cap) int64       n_reg, trustworthy
ws_vec    (N_WS_VEC, N)               scratch vectors
ws_mat    (N_WS_MAT, N, N)            scratch matrices
pc_*      see _refresh_predict_cache  prediction cache, derived from the above: compacted
                                      trustworthy RFs with their slopes; rebuilt by the
                                      first prediction after an update
========  ==========================  ======================================================

Handle. The kernels do not take these arrays as arguments but a *handle*: the tuple
``(N, n_out, cap, address of par, ..., address of ws_mat)`` made by :func:`make_handle`.
Each helper rebuilds the arrays it needs from the addresses (``_mat(h)`` ...), as views
without reference counting. Passing numba arrays between functions (or slicing them in a
function with branches) costs a reference-count call per array and per view, which here
costs more than the arithmetic; with the handle those calls vanish and LLVM inlines the
accessors. The caller must keep the arrays alive and unmoved while it uses the handle
(``clp.lwpr.LWPR`` rebuilds it whenever it reallocates).

Shortcuts and their reference. ``clp._lwpr_reference`` defines every kernel again in plain
numpy, without shortcuts, and ``tests/clp/test_lwpr_reference.py`` compares the two (rtol
1e-10). Two shortcuts change no number and stay because they pay (measured by
``benchmarks/lwpr_fast_paths.py``, see docs/perf-history.md): the skip of far RFs before
exp() (``_q_beyond``; without it batched prediction takes 1.4–5× as long, an update 1.1×)
and the transposed scan of diagonal metrics in :func:`predict_rows` (without it 1.2× on 2
inputs, 2.6–7× on 6). The diagonal branches of ``_distance`` and ``_dist_derivatives`` are
tested against the full-matrix formulas; they round differently, so they are behaviour.

Names and equations follow the reference library (Klanke, Vijayakumar & Schaal, JMLR 9, 2008,
and its C sources, lwpr_aux.c); ``clp.lwpr`` documents the behaviour. Helpers work in
normalised units (x / norm_in, y / norm_out); the entry points :func:`update_rows` and
:func:`predict_rows` normalise on the way in and out. Compiling both takes about 15 s on the
project's 2-core machine; later processes load the cache.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numba import carray, njit, types
from numba.core import cgutils
from numba.extending import intrinsic

MAT_FIELDS = ("D", "M", "alpha", "b", "h", "SXresYres", "SSXres", "U", "P")
VEC_FIELDS = (
    "c", "mean_x", "var_x", "beta", "SSs2", "SSYres", "H", "r", "sum_w", "sum_e_cv2",
    "n_data", "lambda", "s",
)  # fmt: skip
SCAL_FIELDS = ("beta0", "sum_e2", "SSp", "w")
INT_FIELDS = ("n_reg", "trustworthy")

MAT_D, MAT_M, MAT_ALPHA, MAT_B, MAT_H, MAT_SXY, MAT_SSX, MAT_U, MAT_P = range(9)
VEC_C, VEC_MEAN_X, VEC_VAR_X, VEC_BETA, VEC_SSS2, VEC_SSY, VEC_H, VEC_R = range(8)
VEC_SUM_W, VEC_SUM_ECV2, VEC_N_DATA, VEC_LAMBDA, VEC_S = range(8, 13)
SCAL_BETA0, SCAL_SUM_E2, SCAL_SSP, SCAL_W = range(4)
INT_N_REG, INT_TRUST = range(2)
COUNT_NUM, COUNT_PRUNED = range(2)

P_W_GEN, P_W_PRUNE, P_META_RATE, P_PENALTY, P_INIT_LAMBDA = range(5)
P_FINAL_LAMBDA, P_TAU_LAMBDA, P_INIT_S2, P_ADD_THRESHOLD = range(5, 9)
N_PAR = 9
F_META, F_DIAG, F_UPDATE_D, F_KERNEL = range(4)
N_FLAGS = 4
GAUSSIAN, BISQUARE = 0, 1

WS_XN, WS_E_CV, WS_YTARGET, WS_XU, WS_PS, WS_PSE, WS_DX, WS_OK, WS_XMZ, WS_PROJ = range(10)
N_WS_VEC = 10
WS_XRES, WS_DWDM, WS_DJDM, WS_DDWDMDM, WS_DDJ2DMDM = range(5)
N_WS_MAT = 5

#: Arrays of a handle, in order: name, dtype, shape as a function of (N, n_out, cap).
HANDLE_ARRAYS = (
    ("par", np.float64, lambda n, n_out, cap: (N_PAR,)),
    ("flags", np.int64, lambda n, n_out, cap: (N_FLAGS,)),
    ("init", np.float64, lambda n, n_out, cap: (3, n, n)),
    ("norm_in", np.float64, lambda n, n_out, cap: (n,)),
    ("norm_out", np.float64, lambda n, n_out, cap: (n_out,)),
    ("stats", np.float64, lambda n, n_out, cap: (2, n)),
    ("n_seen", np.int64, lambda n, n_out, cap: (1,)),
    ("counts", np.int64, lambda n, n_out, cap: (2, n_out)),
    ("mat", np.float64, lambda n, n_out, cap: (len(MAT_FIELDS), n_out, cap, n, n)),
    ("vec", np.float64, lambda n, n_out, cap: (len(VEC_FIELDS), n_out, cap, n)),
    ("scal", np.float64, lambda n, n_out, cap: (len(SCAL_FIELDS), n_out, cap)),
    ("ints", np.int64, lambda n, n_out, cap: (len(INT_FIELDS), n_out, cap)),
    ("ws_vec", np.float64, lambda n, n_out, cap: (N_WS_VEC, n)),
    ("ws_mat", np.float64, lambda n, n_out, cap: (N_WS_MAT, n, n)),
    ("pc_count", np.int64, lambda n, n_out, cap: (1 + n_out,)),
    ("pc_index", np.int64, lambda n, n_out, cap: (n_out, cap)),
    ("pc_scan", np.float64, lambda n, n_out, cap: (2, n_out, n, cap)),
    ("pc_linear", np.float64, lambda n, n_out, cap: (n_out, cap, 2 * n + 1)),
    ("pc_q", np.float64, lambda n, n_out, cap: (cap,)),
)
#: Arrays derived from the others, rebuilt when stale (see _refresh_predict_cache).
CACHE_ARRAYS = ("pc_count", "pc_index", "pc_scan", "pc_linear", "pc_q")
H_N, H_N_OUT, H_CAP = 0, 1, 2
(H_PAR, H_FLAGS, H_INIT, H_NORM_IN, H_NORM_OUT, H_STATS, H_N_SEEN, H_COUNTS) = range(3, 11)
(H_MAT, H_VEC, H_SCAL, H_INTS, H_WS_VEC, H_WS_MAT) = range(11, 17)
(H_PC_COUNT, H_PC_INDEX, H_PC_SCAN, H_PC_LINEAR, H_PC_Q) = range(17, 22)

W_UPDATE = 0.001  # only RFs activated above this are updated
ERR_X, ERR_Y = -1, -2  # returned by update_rows for non-finite input


def make_handle(n: int, n_out: int, capacity: int, arrays: dict[str, np.ndarray]) -> tuple:
    """The handle of ``arrays`` (names of HANDLE_ARRAYS), after checking dtype and shape."""
    addresses = []
    for name, dtype, shape in HANDLE_ARRAYS:
        a = arrays[name]
        expected = shape(n, n_out, capacity)
        if a.dtype != dtype or a.shape != expected or not a.flags.c_contiguous:
            raise ValueError(f"{name} is {a.dtype} {a.shape}, expected C-contiguous {expected}")
        addresses.append(a.ctypes.data)
    return (n, n_out, capacity, *addresses)


_HELPER: dict[str, Any] = dict(
    cache=True, error_model="numpy", no_cpython_wrapper=True, no_cfunc_wrapper=True
)


@intrinsic
def _voidptr(typingctx, address):
    def codegen(context, builder, signature, args):
        return builder.inttoptr(args[0], cgutils.voidptr_t)

    return types.voidptr(address), codegen


@njit(**_HELPER)
def _par(h):
    return carray(_voidptr(h[H_PAR]), (N_PAR,), np.float64)


@njit(**_HELPER)
def _flags(h):
    return carray(_voidptr(h[H_FLAGS]), (N_FLAGS,), np.int64)


@njit(**_HELPER)
def _init(h):
    return carray(_voidptr(h[H_INIT]), (3, h[H_N], h[H_N]), np.float64)


@njit(**_HELPER)
def _norm_in(h):
    return carray(_voidptr(h[H_NORM_IN]), (h[H_N],), np.float64)


@njit(**_HELPER)
def _norm_out(h):
    return carray(_voidptr(h[H_NORM_OUT]), (h[H_N_OUT],), np.float64)


@njit(**_HELPER)
def _stats(h):
    return carray(_voidptr(h[H_STATS]), (2, h[H_N]), np.float64)


@njit(**_HELPER)
def _n_seen(h):
    return carray(_voidptr(h[H_N_SEEN]), (1,), np.int64)


@njit(**_HELPER)
def _counts(h):
    return carray(_voidptr(h[H_COUNTS]), (2, h[H_N_OUT]), np.int64)


@njit(**_HELPER)
def _mat(h):
    shape = (len(MAT_FIELDS), h[H_N_OUT], h[H_CAP], h[H_N], h[H_N])
    return carray(_voidptr(h[H_MAT]), shape, np.float64)


@njit(**_HELPER)
def _vec(h):
    return carray(_voidptr(h[H_VEC]), (len(VEC_FIELDS), h[H_N_OUT], h[H_CAP], h[H_N]), np.float64)


@njit(**_HELPER)
def _scal(h):
    return carray(_voidptr(h[H_SCAL]), (len(SCAL_FIELDS), h[H_N_OUT], h[H_CAP]), np.float64)


@njit(**_HELPER)
def _ints(h):
    return carray(_voidptr(h[H_INTS]), (len(INT_FIELDS), h[H_N_OUT], h[H_CAP]), np.int64)


@njit(**_HELPER)
def _ws_vec(h):
    return carray(_voidptr(h[H_WS_VEC]), (N_WS_VEC, h[H_N]), np.float64)


@njit(**_HELPER)
def _ws_mat(h):
    return carray(_voidptr(h[H_WS_MAT]), (N_WS_MAT, h[H_N], h[H_N]), np.float64)


@njit(**_HELPER)
def _pc_count(h):
    return carray(_voidptr(h[H_PC_COUNT]), (1 + h[H_N_OUT],), np.int64)


@njit(**_HELPER)
def _pc_index(h):
    return carray(_voidptr(h[H_PC_INDEX]), (h[H_N_OUT], h[H_CAP]), np.int64)


@njit(**_HELPER)
def _pc_scan(h):
    return carray(_voidptr(h[H_PC_SCAN]), (2, h[H_N_OUT], h[H_N], h[H_CAP]), np.float64)


@njit(**_HELPER)
def _pc_linear(h):
    shape = (h[H_N_OUT], h[H_CAP], 2 * h[H_N] + 1)
    return carray(_voidptr(h[H_PC_LINEAR]), shape, np.float64)


@njit(**_HELPER)
def _pc_q(h):
    return carray(_voidptr(h[H_PC_Q]), (h[H_CAP],), np.float64)


@njit(**_HELPER)
def _kernel(q, kernel):
    """Activation w(q) and its first two derivatives in q = dxᵀ D dx."""
    if kernel == GAUSSIAN:
        w = math.exp(-0.5 * q)
        return w, -0.5 * w, 0.25 * w
    t = 1.0 - 0.25 * q
    if t < 0.0:
        return 0.0, 0.0, 0.0
    return t * t, -0.5 * t, 0.125


@njit(**_HELPER)
def _q_beyond(w_min, kernel):
    """A distance q beyond which w(q) ≤ w_min for sure, to skip exp() for far RFs."""
    if w_min <= 0.0:
        return 4.0 * (1.0 + 1e-9) if kernel == BISQUARE else math.inf
    if kernel == GAUSSIAN:
        return -2.0 * math.log(w_min) * (1.0 + 1e-9)
    return 4.0 * (1.0 - math.sqrt(w_min)) * (1.0 + 1e-9)


@njit(**_HELPER)
def _distance(h, d, k, diag):
    """q = (x − c)ᵀ D (x − c) of RF k for x = ws_vec[XN]; only diag(D) is read if ``diag``."""
    x = _ws_vec(h)[WS_XN]
    c = _vec(h)[VEC_C, d, k]
    D = _mat(h)[MAT_D, d, k]
    n = x.shape[0]
    q = 0.0
    if diag:
        for j in range(n):
            dx = x[j] - c[j]
            q += D[j, j] * dx * dx
    else:
        for j in range(n):
            row = 0.0
            for i in range(n):
                row += D[j, i] * (x[i] - c[i])
            q += (x[j] - c[j]) * row
    return q


@njit(**_HELPER)
def _project(h, d, k, n_reg, src):
    """PLS projections of ws_vec[src] into ws_vec[PROJ]: s_r = u_rᵀ x_r, x_{r+1} = x_r − p_r s_r."""
    ws = _ws_vec(h)
    U, P = _mat(h)[MAT_U, d, k], _mat(h)[MAT_P, d, k]
    x, xu, s = ws[src], ws[WS_XU], ws[WS_PROJ]
    n = x.shape[0]
    for i in range(n):
        xu[i] = x[i]
    for j in range(n_reg):
        sj = 0.0
        for i in range(n):
            sj += U[j, i] * xu[i]
        s[j] = sj
        if j < n_reg - 1:
            for i in range(n):
                xu[i] -= P[j, i] * sj


@njit(**_HELPER)
def _init_rf(h, d, k, template, yn):
    """Fill slot k with a fresh RF centred at x; D, M, α, β0, n_reg come from ``template``."""
    mat, vec, scal, ints, par = _mat(h), _vec(h), _scal(h), _ints(h), _par(h)
    xn = _ws_vec(h)[WS_XN]
    n = xn.shape[0]
    for f in range(mat.shape[0]):
        for i in range(n):
            for j in range(n):
                mat[f, d, k, i, j] = 0.0
    for f in range(vec.shape[0]):
        for i in range(n):
            vec[f, d, k, i] = 0.0
    for f in range(scal.shape[0]):
        scal[f, d, k] = 0.0
    for f in range(ints.shape[0]):
        ints[f, d, k] = 0
    if template < 0:
        init = _init(h)
        n_reg = 2 if n > 1 else 1
        D, M, alpha = init[0], init[1], init[2]
        scal[SCAL_BETA0, d, k] = yn
    else:
        n_reg = ints[INT_N_REG, d, template]
        D, M, alpha = mat[MAT_D, d, template], mat[MAT_M, d, template], mat[MAT_ALPHA, d, template]
        scal[SCAL_BETA0, d, k] = scal[SCAL_BETA0, d, template]
    ints[INT_N_REG, d, k] = n_reg
    b = mat[MAT_B, d, k]
    for i in range(n):
        vec[VEC_C, d, k, i] = xn[i]
        for j in range(n):
            mat[MAT_D, d, k, i, j] = D[i, j]
            mat[MAT_M, d, k, i, j] = M[i, j]
            mat[MAT_ALPHA, d, k, i, j] = alpha[i, j]
        for j in range(i, n):
            b[i, j] = math.log(alpha[i, j] + 1e-10)
    for r in range(n_reg):
        vec[VEC_SSS2, d, k, r] = par[P_INIT_S2]
        mat[MAT_U, d, k, r, r] = 1.0
        mat[MAT_P, d, k, r, r] = 1.0
        vec[VEC_SUM_W, d, k, r] = 1e-10
        vec[VEC_N_DATA, d, k, r] = 1e-10
        vec[VEC_LAMBDA, d, k, r] = par[P_INIT_LAMBDA]


@njit(**_HELPER)
def _update_regression(h, d, k, ymz, w):
    """Incremental PLS on (ws_vec[XMZ], ymz); returns (ŷ − β0, e_cv of the used depth, e)."""
    mat, vec, scal, ints, ws = _mat(h), _vec(h), _scal(h), _ints(h), _ws_vec(h)
    n = ws.shape[1]
    n_reg = ints[INT_N_REG, d, k]
    U, P = mat[MAT_U, d, k], mat[MAT_P, d, k]
    SXresYres, SSXres = mat[MAT_SXY, d, k], mat[MAT_SSX, d, k]
    beta, SSs2, SSYres = vec[VEC_BETA, d, k], vec[VEC_SSS2, d, k], vec[VEC_SSY, d, k]
    sum_w, sum_e_cv2 = vec[VEC_SUM_W, d, k], vec[VEC_SUM_ECV2, d, k]
    n_data, lam, s = vec[VEC_N_DATA, d, k], vec[VEC_LAMBDA, d, k], vec[VEC_S, d, k]
    xmz, e_cv, ytarget = ws[WS_XMZ], ws[WS_E_CV], ws[WS_YTARGET]
    xres = _ws_mat(h)[WS_XRES]

    # projections and residual inputs with the old U, P
    for i in range(n):
        xres[0, i] = xmz[i]
    for j in range(n_reg):
        sj = 0.0
        for i in range(n):
            sj += U[j, i] * xres[j, i]
        s[j] = sj
        if j < n_reg - 1:
            for i in range(n):
                xres[j + 1, i] = xres[j, i] - P[j, i] * sj
    yres = 0.0
    for j in range(n_reg):
        yres += beta[j] * s[j]
        sum_w[j] = sum_w[j] * lam[j] + w
        e_cv[j] = ymz - yres
    # direction r regresses what directions < r left unexplained
    ytarget[0] = ymz
    for j in range(n_reg - 1):
        ytarget[j + 1] = e_cv[j]

    ws2_SSs2 = 0.0
    for j in range(n_reg):
        lambda_slow = 0.9 + 0.1 * lam[j]
        wyt = w * ytarget[j]
        u_norm = 0.0
        for i in range(n):
            v = SXresYres[j, i] * lambda_slow + wyt * xres[j, i]
            SXresYres[j, i] = v
            u_norm += v * v
        if u_norm > 1e-24:
            inv = 1.0 / math.sqrt(u_norm)
            for i in range(n):
                U[j, i] = inv * SXresYres[j, i]
        wsj = w * s[j]
        SSs2[j] = lam[j] * SSs2[j] + s[j] * wsj
        SSYres[j] = lam[j] * SSYres[j] + ytarget[j] * wsj
        inv_ss2 = 1.0 / SSs2[j]
        for i in range(n):
            SSXres[j, i] = lam[j] * SSXres[j, i] + wsj * xres[j, i]
            P[j, i] = SSXres[j, i] * inv_ss2
        beta[j] = SSYres[j] * inv_ss2
        ws2_SSs2 += wsj * wsj * inv_ss2
    scal[SCAL_SSP, d, k] = lam[n_reg - 1] * scal[SCAL_SSP, d, k] + ws2_SSs2

    # projections with the new U, P; the newest direction counts once it is trustworthy
    _project(h, d, k, n_reg, WS_XMZ)
    for j in range(n_reg):
        s[j] = ws[WS_PROJ, j]
    n_used = n_reg if n_data[n_reg - 1] > 2.0 * n else n_reg - 1
    ypred = 0.0
    for j in range(n_used):
        ypred += beta[j] * s[j]
    e_cv_used = e_cv[n_used - 1] if n_used > 0 else ymz
    e = ymz - ypred

    if n_data[0] * (1.0 - lam[0]) > 0.1:
        scal[SCAL_SUM_E2, d, k] = scal[SCAL_SUM_E2, d, k] * lam[n_reg - 1] + w * e * e
        for j in range(n_reg):
            sum_e_cv2[j] = sum_e_cv2[j] * lam[j] + w * e_cv[j] * e_cv[j]
    if n_data[0] > 2.0 * n:
        ints[INT_TRUST, d, k] = 1
    return ypred, e_cv_used, e


@njit(**_HELPER)
def _dist_derivatives(h, d, k, dwdq, ddwdqdq, diag, meta, penalty):
    """∂w/∂M and ∂J2/∂M (J2 = penalty Σ D²), and second derivatives when ``meta``."""
    mat, wm = _mat(h), _ws_mat(h)
    D, M = mat[MAT_D, d, k], mat[MAT_M, d, k]
    dx = _ws_vec(h)[WS_DX]
    dwdM, dJ2dM, ddwdMdM, ddJ2dMdM = wm[WS_DWDM], wm[WS_DJDM], wm[WS_DDWDMDM], wm[WS_DDJ2DMDM]
    n = dx.shape[0]
    pen2 = penalty + penalty
    if diag:
        for j in range(n):
            aux = 2.0 * M[j, j]
            dqdM = dx[j] * dx[j] * aux
            dwdM[j, j] = dqdM * dwdq
            dJ2dM[j, j] = pen2 * D[j, j] * aux
            if meta:
                ddwdMdM[j, j] = ddwdqdq * dqdM * dqdM + 2.0 * dwdq * dx[j] * dx[j]
                ddJ2dMdM[j, j] = pen2 * (2.0 * D[j, j] + aux * aux)
    else:
        for a in range(n):
            for m in range(a, n):
                sum_aux = 0.0
                sum_aux1 = 0.0
                dqdM = 0.0
                for i in range(a, n):
                    M_ai = M[a, i]
                    dqdM += dx[i] * M_ai
                    sum_aux += D[i, m] * M_ai
                    sum_aux1 += (2.0 if i == m else 1.0) * M_ai * M_ai
                dqdM *= 2.0 * dx[m]
                dwdM[a, m] = dqdM * dwdq
                dJ2dM[a, m] = 2.0 * pen2 * sum_aux
                if meta:
                    ddwdMdM[a, m] = ddwdqdq * dqdM * dqdM + 2.0 * dwdq * dx[m] * dx[m]
                    ddJ2dMdM[a, m] = 2.0 * pen2 * (D[m, m] + sum_aux1)


@njit(**_HELPER)
def _update_distance_metric(h, d, k, w, dwdq, ddwdqdq, e_cv, e):
    """One gradient step on M for the weighted LOO-CV cost plus penalty (IDBD rates if meta)."""
    mat, vec, scal, ints, ws, wm = _mat(h), _vec(h), _scal(h), _ints(h), _ws_vec(h), _ws_mat(h)
    par, flags = _par(h), _flags(h)
    n = ws.shape[1]
    n_reg = ints[INT_N_REG, d, k]
    diag = flags[F_DIAG] != 0
    meta = flags[F_META] != 0
    D, M, alpha = mat[MAT_D, d, k], mat[MAT_M, d, k], mat[MAT_ALPHA, d, k]
    b, h_meta = mat[MAT_B, d, k], mat[MAT_H, d, k]
    c, SSs2, H, r = vec[VEC_C, d, k], vec[VEC_SSS2, d, k], vec[VEC_H, d, k], vec[VEC_R, d, k]
    sum_w, sum_e_cv2 = vec[VEC_SUM_W, d, k], vec[VEC_SUM_ECV2, d, k]
    n_data, lam, s = vec[VEC_N_DATA, d, k], vec[VEC_LAMBDA, d, k], vec[VEC_S, d, k]
    xn, Ps, Pse, dx, ok = ws[WS_XN], ws[WS_PS], ws[WS_PSE], ws[WS_DX], ws[WS_OK]
    dwdM, dJdM, ddwdMdM, ddJ2dMdM = wm[WS_DWDM], wm[WS_DJDM], wm[WS_DDWDMDM], wm[WS_DDJ2DMDM]

    for j in range(n_reg):
        ok[j] = 1.0 if n_data[j] * (1.0 - lam[0]) > 0.1 else 0.0
    if ok[0] == 0.0:
        return
    e_cv2 = e_cv * e_cv
    hat = 0.0
    for j in range(n_reg):
        if ok[j] != 0.0:
            hat += s[j] * s[j] / SSs2[j]
    hat *= w
    W = sum_w[0]
    if n_reg == 1:
        E = sum_e_cv2[0]
    elif n_data[n_reg - 1] > 2.0 * n:
        E = sum_e_cv2[n_reg - 1]
    else:
        E = sum_e_cv2[n_reg - 2]
    # transient multiplier: damps the step while the CV error is much larger than the error
    trans = scal[SCAL_SUM_E2, d, k] / (E + 1e-10)
    trans *= trans
    trans = min(1.0, trans * trans)

    dJ1dw = -E / W + e_cv2
    for j in range(n_reg):
        if ok[j] != 0.0:
            Ps[j] = s[j] / SSs2[j]
            Pse[j] = e * Ps[j]
            dJ1dw -= 2.0 * Pse[j] * H[j] + 2.0 * Ps[j] * Ps[j] * r[j]
        else:
            Ps[j] = 0.0
            Pse[j] = 0.0
    dJ1dw /= W
    wW = w / W

    for i in range(n):
        dx[i] = xn[i] - c[i]
    _dist_derivatives(h, d, k, dwdq, ddwdqdq, diag, meta, par[P_PENALTY] / n)

    ddJ1dwdw = 0.0
    if meta:
        sPse = 0.0
        for j in range(n_reg):
            sPse += s[j] * Pse[j]
        ddJ1dwdw = 2.0 * (e * e * hat / w - e_cv2 / W) + E / (W * W)
        for j in range(n_reg):
            ddJ1dwdw += 4.0 * (Pse[j] / W + Ps[j] * sPse) * H[j]
        ddJ1dwdw /= W

    max_m = 0.0
    for i in range(n):
        for j in range(i, i + 1 if diag else n):
            max_m = max(max_m, abs(M[i, j]))
    meta_rate = par[P_META_RATE]
    for i in range(n):
        for j in range(i, i + 1 if diag else n):
            dJdM[i, j] = wW * dJdM[i, j] + dwdM[i, j] * dJ1dw
            if meta:
                # incremental delta-bar-delta (Sutton 1992) with the reference's safety limits
                ddJdMdM = wW * ddJ2dMdM[i, j] + ddwdMdM[i, j] * dJ1dw
                ddJdMdM += dwdM[i, j] * dwdM[i, j] * ddJ1dwdw
                step = min(0.1, max(-0.1, meta_rate * trans * dJdM[i, j] * h_meta[i, j]))
                b[i, j] = min(10.0, max(-10.0, b[i, j] - step))
                alpha[i, j] = math.exp(b[i, j])
                decay = max(0.0, 1.0 - alpha[i, j] * ddJdMdM * trans)
                h_meta[i, j] = h_meta[i, j] * decay - alpha[i, j] * trans * dJdM[i, j]
            delta = alpha[i, j] * trans * dJdM[i, j]
            if delta > 0.1 * max_m:
                alpha[i, j] *= 0.5
            else:
                M[i, j] -= delta
    if diag:
        for j in range(n):
            D[j, j] = M[j, j] * M[j, j]
    else:
        for i in range(n):
            for j in range(i, n):
                v = 0.0
                for q in range(i + 1):
                    v += M[q, i] * M[q, j]
                D[i, j] = v
                D[j, i] = v

    for j in range(n_reg):
        if ok[j] != 0.0:
            H[j] = lam[j] * H[j] + (w / (1.0 - hat)) * s[j] * e_cv * trans
            r[j] = lam[j] * r[j] + (w * w * e_cv2 / (1.0 - hat)) * s[j] * s[j] * trans


@njit(**_HELPER)
def _check_add_projection(h, d, k):
    """Add a PLS direction when the last one still cuts the CV error (reference rule)."""
    mat, vec, scal, ints, par = _mat(h), _vec(h), _scal(h), _ints(h), _par(h)
    n_reg = ints[INT_N_REG, d, k]
    if n_reg >= h[H_N]:
        return
    sum_w, sum_e_cv2 = vec[VEC_SUM_W, d, k], vec[VEC_SUM_ECV2, d, k]
    n_data, lam = vec[VEC_N_DATA, d, k], vec[VEC_LAMBDA, d, k]
    mse_last = sum_e_cv2[n_reg - 1] / sum_w[n_reg - 1] + 1e-10
    mse_prev = sum_e_cv2[n_reg - 2] / sum_w[n_reg - 2] + 1e-10
    if (
        mse_last < par[P_ADD_THRESHOLD] * mse_prev
        and n_data[n_reg - 1] > 0.99 * n_data[0]
        and n_data[n_reg - 1] * (1.0 - lam[n_reg - 1]) > 0.5
    ):
        vec[VEC_SSS2, d, k, n_reg] = par[P_INIT_S2]
        mat[MAT_U, d, k, n_reg, n_reg] = 1.0
        mat[MAT_P, d, k, n_reg, n_reg] = 1.0
        sum_w[n_reg] = 1e-10
        lam[n_reg] = par[P_INIT_LAMBDA]
        ints[INT_N_REG, d, k] = n_reg + 1
        scal[SCAL_SSP, d, k] = 0.0


# _update_rf and _update_output are inlined into their only callers at the numba level: numba
# re-optimises every callee inside each caller, so a shallower chain compiles much faster.
@njit(inline="always", **_HELPER)
def _update_rf(h, d, k, yn, w, dwdq, ddwdqdq):
    """Means, PLS, distance metric, directions and forgetting of one active RF; returns ŷ_k."""
    vec, scal, ints, ws, par = _vec(h), _scal(h), _ints(h), _ws_vec(h), _par(h)
    n = ws.shape[1]
    sum_w, lam = vec[VEC_SUM_W, d, k], vec[VEC_LAMBDA, d, k]
    mean_x, var_x = vec[VEC_MEAN_X, d, k], vec[VEC_VAR_X, d, k]
    xn, xmz = ws[WS_XN], ws[WS_XMZ]
    swl = sum_w[0] * lam[0]
    inv = 1.0 / (swl + w)
    for i in range(n):
        mean_x[i] = (swl * mean_x[i] + w * xn[i]) * inv
        xmz[i] = xn[i] - mean_x[i]
        var_x[i] = (swl * var_x[i] + w * xmz[i] * xmz[i]) * inv
    beta0 = (swl * scal[SCAL_BETA0, d, k] + w * yn) * inv
    scal[SCAL_BETA0, d, k] = beta0

    ypred, e_cv, e = _update_regression(h, d, k, yn - beta0, w)
    if _flags(h)[F_UPDATE_D] != 0:
        _update_distance_metric(h, d, k, w, dwdq, ddwdqdq, e_cv, e)
    _check_add_projection(h, d, k)
    n_data = vec[VEC_N_DATA, d, k]
    tau = par[P_TAU_LAMBDA]
    for j in range(ints[INT_N_REG, d, k]):
        n_data[j] = n_data[j] * lam[j] + 1.0
        lam[j] = tau * lam[j] + par[P_FINAL_LAMBDA] * (1.0 - tau)
    return ypred + beta0


@njit(**_HELPER)
def _remove_rf(h, d, k):
    """Drop RF k of output d; the last RF moves into the gap (as the reference does)."""
    mat, vec, scal, ints, counts = _mat(h), _vec(h), _scal(h), _ints(h), _counts(h)
    last = counts[COUNT_NUM, d] - 1
    n = h[H_N]
    if k < last:
        for f in range(mat.shape[0]):
            for i in range(n):
                for j in range(n):
                    mat[f, d, k, i, j] = mat[f, d, last, i, j]
        for f in range(vec.shape[0]):
            for i in range(n):
                vec[f, d, k, i] = vec[f, d, last, i]
        for f in range(scal.shape[0]):
            scal[f, d, k] = scal[f, d, last]
        for f in range(ints.shape[0]):
            ints[f, d, k] = ints[f, d, last]
    counts[COUNT_NUM, d] = last
    counts[COUNT_PRUNED, d] += 1


@njit(inline="always", **_HELPER)
def _update_output(h, d, yn):
    """Update every RF of output d with (ws_vec[XN], yn), then add or prune an RF; returns ŷ."""
    mat, scal, ints, counts = _mat(h), _scal(h), _ints(h), _counts(h)
    par, flags = _par(h), _flags(h)
    diag = flags[F_DIAG] != 0
    kernel = flags[F_KERNEL]
    w_gen = par[P_W_GEN]
    # RFs activated below this are neither updated nor the template of a new RF
    q_far = _q_beyond(min(W_UPDATE, 0.1 * w_gen), kernel)
    w_max = 0.0
    w_sec = 0.0
    i_max = -1
    i_sec = -1
    yp = 0.0
    sum_w = 0.0
    for k in range(counts[COUNT_NUM, d]):
        q = _distance(h, d, k, diag)
        if q > q_far:
            scal[SCAL_W, d, k] = 0.0
            continue
        w, dwdq, ddwdqdq = _kernel(q, kernel)
        if w > w_sec:
            if w > w_max:
                i_sec, w_sec = i_max, w_max
                i_max, w_max = k, w
            else:
                i_sec, w_sec = k, w
        if w > W_UPDATE:
            scal[SCAL_W, d, k] = w
            yp_k = _update_rf(h, d, k, yn, w, dwdq, ddwdqdq)
            if ints[INT_TRUST, d, k] != 0:
                yp += w * yp_k
                sum_w += w
        else:
            scal[SCAL_W, d, k] = 0.0

    if w_max <= w_gen:
        template = -1
        if w_max > 0.1 * w_gen and ints[INT_TRUST, d, i_max] != 0:
            template = i_max
        _init_rf(h, d, counts[COUNT_NUM, d], template, yn)
        counts[COUNT_NUM, d] += 1
    elif w_sec > par[P_W_PRUNE]:
        tr_max = 0.0
        tr_sec = 0.0
        for i in range(h[H_N]):
            tr_max += mat[MAT_D, d, i_max, i, i]
            tr_sec += mat[MAT_D, d, i_sec, i, i]
        # prune the narrower RF (larger trace of D), as the papers and lwpr_x_update_one.m do
        prune = i_sec if tr_sec > tr_max else i_max
        _remove_rf(h, d, prune)
    return yp / sum_w if sum_w > 0.0 else 0.0


@njit(**_HELPER)
def _refresh_predict_cache(h):
    """Compact the trustworthy RFs of each output for prediction.

    pc_index[d, m] is the m-th trustworthy RF of output d; pc_scan holds their centres and
    diag(D) transposed, (2, n_out, N, cap), so that the distance scan runs over RFs in the
    innermost loop; pc_linear[d, m] = (slope, mean_x, β0) with the RF's prediction
    β0 + slopeᵀ (x − mean_x), the slope of its PLS fit over the directions in use (the
    reference caches slopes too). pc_count = (valid, number per output).
    """
    mat, vec, scal, ints, counts = _mat(h), _vec(h), _scal(h), _ints(h), _counts(h)
    pc_count, pc_index, pc_scan, pc_linear = _pc_count(h), _pc_index(h), _pc_scan(h), _pc_linear(h)
    g = _ws_vec(h)[WS_XU]
    n = h[H_N]
    for d in range(h[H_N_OUT]):
        m = 0
        for k in range(counts[COUNT_NUM, d]):
            if ints[INT_TRUST, d, k] == 0:
                continue
            pc_index[d, m] = k
            for j in range(n):
                pc_scan[0, d, j, m] = vec[VEC_C, d, k, j]
                pc_scan[1, d, j, m] = mat[MAT_D, d, k, j, j]
            n_reg = ints[INT_N_REG, d, k]
            if vec[VEC_N_DATA, d, k, n_reg - 1] <= 2.0 * n:
                n_reg -= 1
            # ∂(Σ β_r s_r)/∂x by reverse accumulation through x_{r+1} = x_r − p_r s_r
            for i in range(n):
                g[i] = 0.0
            for r in range(n_reg - 1, -1, -1):
                ds = vec[VEC_BETA, d, k, r]
                for i in range(n):
                    ds -= mat[MAT_P, d, k, r, i] * g[i]
                for i in range(n):
                    g[i] += mat[MAT_U, d, k, r, i] * ds
            for i in range(n):
                pc_linear[d, m, i] = g[i]
                pc_linear[d, m, n + i] = vec[VEC_MEAN_X, d, k, i]
            pc_linear[d, m, 2 * n] = scal[SCAL_BETA0, d, k]
            m += 1
        pc_count[1 + d] = m
    pc_count[0] = 1


@njit(cache=True, error_model="numpy")
def refresh_predict_cache(h):
    """Rebuild the prediction cache of handle h if an update invalidated it."""
    if _pc_count(h)[0] == 0:
        _refresh_predict_cache(h)


@njit(cache=True, error_model="numpy")
def _rows_finite(A, start):
    for i in range(start, A.shape[0]):
        for j in range(A.shape[1]):
            if not math.isfinite(A[i, j]):
                return False
    return True


@njit(cache=True, error_model="numpy")
def update_rows(X, Y, start, Y_pred, h):
    """Update the model of handle h with rows start.. of (X, Y), in order; ŷ into Y_pred.

    Returns the number of rows processed: less than len(X) when an output ran out of RF
    capacity (grow the blocks, make a new handle and call again from there), or ERR_X / ERR_Y,
    without touching the model, when X / Y holds NaN or inf.
    """
    n_rows, n = X.shape
    n_out = Y.shape[1]
    if not _rows_finite(X, start):
        return ERR_X
    if not _rows_finite(Y, start):
        return ERR_Y
    if start < n_rows:
        _pc_count(h)[0] = 0
    counts, stats, n_seen = _counts(h), _stats(h), _n_seen(h)
    norm_in, norm_out = _norm_in(h), _norm_out(h)
    xn = _ws_vec(h)[WS_XN]
    for row in range(start, n_rows):
        for d in range(n_out):
            if counts[COUNT_NUM, d] >= h[H_CAP]:
                return row
        n_old = float(n_seen[0])
        n_seen[0] += 1
        inv_n = 1.0 / float(n_seen[0])
        for i in range(n):
            x = X[row, i]
            mean = (stats[0, i] * n_old + x) * inv_n
            stats[0, i] = mean
            stats[1, i] = (stats[1, i] * n_old + (x - mean) * (x - mean)) * inv_n
            xn[i] = x / norm_in[i]
        for d in range(n_out):
            Y_pred[row, d] = _update_output(h, d, Y[row, d] / norm_out[d]) * norm_out[d]
    return n_rows


@njit(cache=True, error_model="numpy")
def predict_rows(X, cutoff, with_conf, Y_out, conf_out, h):
    """Predict every row of X: Σ w ŷ_k / Σ w over trustworthy RFs with w > cutoff.

    With ``with_conf`` also the confidence √|Σwσ² + Σwŷ² − (Σwŷ) ŷ| / Σw, where
    σ²_k = sum_e_cv2 / (sum_w − SSp) · (1 + w Σ s²/SSs2); 1e20 · norm_out without any RF.
    Returns False, writing nothing, when X holds NaN or inf.
    """
    if not _rows_finite(X, 0):
        return False
    pc_count = _pc_count(h)
    if pc_count[0] == 0:
        _refresh_predict_cache(h)
    vec, scal, ints, ws = _vec(h), _scal(h), _ints(h), _ws_vec(h)
    pc_index, pc_scan, pc_linear, q = _pc_index(h), _pc_scan(h), _pc_linear(h), _pc_q(h)
    norm_in, norm_out, flags = _norm_in(h), _norm_out(h), _flags(h)
    n_rows, n = X.shape
    n_out = norm_out.shape[0]
    diag = flags[F_DIAG] != 0
    kernel = flags[F_KERNEL]
    q_far = _q_beyond(cutoff, kernel)
    xn, xc, s = ws[WS_XN], ws[WS_XMZ], ws[WS_PROJ]
    for row in range(n_rows):
        for i in range(n):
            xn[i] = X[row, i] / norm_in[i]
        for d in range(n_out):
            n_trusted = pc_count[1 + d]
            if diag:
                for m in range(n_trusted):
                    q[m] = 0.0
                for j in range(n):
                    xj = xn[j]
                    for m in range(n_trusted):
                        dx = xj - pc_scan[0, d, j, m]
                        q[m] += pc_scan[1, d, j, m] * dx * dx
            else:
                for m in range(n_trusted):
                    q[m] = _distance(h, d, pc_index[d, m], False)
            yp = 0.0
            sum_w = 0.0
            sum_wyy = 0.0
            sum_conf = 0.0
            for m in range(n_trusted):
                if q[m] > q_far:
                    continue
                w = _kernel(q[m], kernel)[0]
                if w <= cutoff:
                    continue
                yk = pc_linear[d, m, 2 * n]
                for i in range(n):
                    yk += pc_linear[d, m, i] * (xn[i] - pc_linear[d, m, n + i])
                yp += w * yk
                sum_w += w
                if with_conf:
                    k = pc_index[d, m]
                    n_reg = ints[INT_N_REG, d, k]
                    if vec[VEC_N_DATA, d, k, n_reg - 1] <= 2.0 * n:
                        n_reg -= 1
                    for i in range(n):
                        xc[i] = xn[i] - vec[VEC_MEAN_X, d, k, i]
                    _project(h, d, k, n_reg, WS_XMZ)
                    s2 = 0.0
                    for j in range(n_reg):
                        s2 += s[j] * s[j] / vec[VEC_SSS2, d, k, j]
                    last = max(n_reg, 1) - 1
                    sw = vec[VEC_SUM_W, d, k, last] - scal[SCAL_SSP, d, k]
                    sum_conf += w * vec[VEC_SUM_ECV2, d, k, last] / sw * (1.0 + w * s2)
                    sum_wyy += w * yk * yk
            if sum_w > 0.0:
                y = yp / sum_w
                Y_out[row, d] = y * norm_out[d]
                if with_conf:
                    conf = math.sqrt(abs(sum_conf + sum_wyy - yp * y)) / sum_w
                    conf_out[row, d] = conf * norm_out[d]
            else:
                Y_out[row, d] = 0.0
                if with_conf:
                    conf_out[row, d] = 1e20 * norm_out[d]
    return True
