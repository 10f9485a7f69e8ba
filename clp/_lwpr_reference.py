"""Plain numpy definition of LWPR's compiled kernels, for tests (``clp._lwpr_kernels``).

The same algorithm as the kernels (the reference library's, see ``clp.lwpr``), written once
more as readable, vectorised numpy on the model state of :meth:`clp.lwpr.LWPR.to_state`,
with none of the kernels' shortcuts:

* every activation is computed (no skip of far receptive fields before exp());
* distances and derivatives use the full-matrix formulas, q = dxᵀ D dx, ∂q/∂M = 2 (M dx) dxᵀ,
  ∂J2/∂M = 4 (penalty / N) M D, restricted to the diagonal when ``diag_only`` (the kernels
  have a diagonal path of their own);
* a prediction projects onto the PLS directions, ŷ = β0 + Σ_r β_r s_r, where the kernels
  use each RF's slope, folded once after an update (:func:`local_slopes` folds forwards, the
  kernels by reverse accumulation).

:func:`update` and :func:`predict` return new states and arrays; nothing is mutated. Slow
(a Python loop over receptive fields), for tests only.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from clp import _lwpr_kernels as _k

State = dict[str, NDArray[Any]]
RF = dict[str, Any]

W_UPDATE = 0.001
"""Only RFs activated above this are updated by a sample."""

_SCALARS = (
    "w_gen", "w_prune", "meta_rate", "penalty", "init_lambda", "final_lambda", "tau_lambda",
    "init_S2", "add_threshold", "predict_cutoff",
)  # fmt: skip
_RF_FIELDS = _k.MAT_FIELDS + _k.VEC_FIELDS + _k.SCAL_FIELDS + _k.INT_FIELDS


@dataclass(frozen=True)
class _Config:
    n: int
    n_out: int
    meta: bool
    diag: bool
    update_D: bool
    bisquare: bool
    par: dict[str, float]
    init_D: NDArray[np.float64]
    init_M: NDArray[np.float64]
    init_alpha: NDArray[np.float64]
    norm_in: NDArray[np.float64]
    norm_out: NDArray[np.float64]


def _config(state: State) -> _Config:
    flags = state["config.flags"]
    init_D = state["config.init_D"]
    diag = bool(flags[3])
    init_M = np.diag(np.sqrt(np.diag(init_D))) if diag else np.linalg.cholesky(init_D).T
    return _Config(
        n=int(flags[0]),
        n_out=int(flags[1]),
        meta=bool(flags[2]),
        diag=diag,
        update_D=bool(flags[4]),
        bisquare=int(state["config.kernel"][0]) == _k.BISQUARE,
        par=dict(zip(_SCALARS, (float(v) for v in state["config.scalars"]), strict=True)),
        init_D=init_D,
        init_M=init_M,
        init_alpha=state["config.init_alpha"],
        norm_in=state["config.norm_in"],
        norm_out=state["config.norm_out"],
    )


def receptive_fields(state: State) -> list[list[RF]]:
    """The RFs of each output as dicts of field → copy (the names of ``rf.*`` in the state)."""
    num = state["model.num_rfs"]
    return [
        [{f: np.copy(state[f"rf.{f}"][d, k]) for f in _RF_FIELDS} for k in range(num[d])]
        for d in range(len(num))
    ]


def with_receptive_fields(state: State, rfs: list[list[RF]]) -> State:
    """``state`` with its RFs replaced by ``rfs``, laid out as :meth:`LWPR.to_state` does."""
    out = {key: np.copy(v) for key, v in state.items() if not key.startswith("rf.")}
    slots = max(1, *(len(r) for r in rfs))
    out["model.num_rfs"] = np.array([len(r) for r in rfs], dtype=np.int64)
    for f in _RF_FIELDS:
        first = state[f"rf.{f}"]
        block = np.zeros((len(rfs), slots, *first.shape[2:]), dtype=first.dtype)
        for d, fields in enumerate(rfs):
            for k, rf in enumerate(fields):
                block[d, k] = rf[f]
        out[f"rf.{f}"] = block
    return out


def activation(
    q: NDArray[np.float64], bisquare: bool
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """w(q) and its derivatives dw/dq, d²w/dq² (Gaussian exp(−q/2), or bi-square (1 − q/4)²)."""
    if not bisquare:
        w = np.exp(-0.5 * q)
        return w, -0.5 * w, 0.25 * w
    t = 1.0 - 0.25 * q
    inside = t >= 0.0
    return (
        np.where(inside, t * t, 0.0),
        np.where(inside, -0.5 * t, 0.0),
        np.where(inside, 0.125, 0.0),
    )


def distance(rf: RF, xn: NDArray[np.float64]) -> float:
    """q = (x − c)ᵀ D (x − c)."""
    dx = xn - rf["c"]
    return float(dx @ rf["D"] @ dx)


def pls_projections(rf: RF, xc: NDArray[np.float64], n_reg: int) -> NDArray[np.float64]:
    """s_r = u_rᵀ x_r with x_0 = xc, x_{r+1} = x_r − p_r s_r, r < n_reg."""
    s = np.zeros(n_reg)
    x = xc
    for r in range(n_reg):
        s[r] = rf["U"][r] @ x
        x = x - rf["P"][r] * s[r]
    return s


def _n_used(rf: RF, n: int) -> int:
    """Directions in use: the newest joins once its n_data exceeds 2N."""
    n_reg = int(rf["n_reg"])
    return n_reg if rf["n_data"][n_reg - 1] > 2.0 * n else n_reg - 1


def new_rf(cfg: _Config, xn: NDArray, yn: float, template: RF | None) -> RF:
    """A fresh RF at xn; D, M, α, β0 and n_reg from ``template`` (or the initial values)."""
    n = cfg.n
    rf: RF = {f: np.zeros((n, n)) for f in _k.MAT_FIELDS}
    rf |= {f: np.zeros(n) for f in _k.VEC_FIELDS}
    rf |= {"beta0": yn, "sum_e2": 0.0, "SSp": 0.0, "w": 0.0, "trustworthy": 0}
    if template is None:
        rf |= {"D": cfg.init_D.copy(), "M": cfg.init_M.copy(), "alpha": cfg.init_alpha.copy()}
        n_reg = 2 if n > 1 else 1
    else:
        rf |= {f: template[f].copy() for f in ("D", "M", "alpha")}
        rf["beta0"] = template["beta0"]
        n_reg = int(template["n_reg"])
    rf["n_reg"] = n_reg
    rf["c"] = xn.copy()
    rf["b"] = np.triu(np.log(rf["alpha"] + 1e-10))
    rf["SSs2"][:n_reg] = cfg.par["init_S2"]
    rf["U"][:n_reg, :n_reg] = np.eye(n_reg)
    rf["P"][:n_reg, :n_reg] = np.eye(n_reg)
    rf["sum_w"][:n_reg] = 1e-10
    rf["n_data"][:n_reg] = 1e-10
    rf["lambda"][:n_reg] = cfg.par["init_lambda"]
    return rf


def _update_regression(cfg: _Config, rf: RF, xmz: NDArray, ymz: float, w: float):
    """Incremental PLS step; returns (ŷ − β0, e_cv of the directions in use, e)."""
    n, R = cfg.n, int(rf["n_reg"])
    lam = rf["lambda"][:R]
    xres = np.zeros((R, n))
    s_old = np.zeros(R)
    x = xmz
    for r in range(R):  # projections and residuals with the old U, P
        xres[r] = x
        s_old[r] = rf["U"][r] @ x
        x = x - rf["P"][r] * s_old[r]
    e_cv = ymz - np.cumsum(rf["beta"][:R] * s_old)
    rf["sum_w"][:R] = rf["sum_w"][:R] * lam + w
    ytarget = np.concatenate(([ymz], e_cv[:-1]))

    SXY = rf["SXresYres"][:R] * (0.9 + 0.1 * lam)[:, None] + (w * ytarget)[:, None] * xres
    rf["SXresYres"][:R] = SXY
    norm2 = (SXY * SXY).sum(axis=1)
    renorm = norm2 > 1e-24
    rf["U"][:R][renorm] = SXY[renorm] / np.sqrt(norm2[renorm])[:, None]
    ws = w * s_old
    rf["SSs2"][:R] = lam * rf["SSs2"][:R] + s_old * ws
    rf["SSYres"][:R] = lam * rf["SSYres"][:R] + ytarget * ws
    rf["SSXres"][:R] = lam[:, None] * rf["SSXres"][:R] + ws[:, None] * xres
    rf["P"][:R] = rf["SSXres"][:R] / rf["SSs2"][:R, None]
    rf["beta"][:R] = rf["SSYres"][:R] / rf["SSs2"][:R]
    rf["SSp"] = lam[-1] * rf["SSp"] + np.sum(ws * ws / rf["SSs2"][:R])

    s = pls_projections(rf, xmz, R)  # with the new U, P
    rf["s"][:R] = s
    n_used = _n_used(rf, n)
    y_fit = float(rf["beta"][:n_used] @ s[:n_used])
    e_cv_used = e_cv[n_used - 1] if n_used > 0 else ymz
    e = ymz - y_fit
    if rf["n_data"][0] * (1.0 - lam[0]) > 0.1:
        rf["sum_e2"] = rf["sum_e2"] * lam[-1] + w * e * e
        rf["sum_e_cv2"][:R] = rf["sum_e_cv2"][:R] * lam + w * e_cv * e_cv
    if rf["n_data"][0] > 2.0 * n:
        rf["trustworthy"] = 1
    return y_fit, float(e_cv_used), e


def _metric_derivatives(cfg: _Config, rf: RF, dx: NDArray, dwdq: float, ddwdqdq: float):
    """∂w/∂M, ∂J2/∂M and their second derivatives (full-matrix formulas, J2 = p/N Σ D²)."""
    M, D = rf["M"], rf["D"]
    pen = cfg.par["penalty"] / cfg.n
    dqdM = 2.0 * np.outer(M @ dx, dx)
    dwdM = dqdM * dwdq
    dJ2dM = 4.0 * pen * (M @ D)
    ddwdMdM = ddwdqdq * dqdM * dqdM + 2.0 * dwdq * dx[None, :] ** 2
    ddJ2dMdM = 4.0 * pen * (np.diag(D)[None, :] + (M * M).sum(axis=1)[:, None] + M * M)
    return dwdM, dJ2dM, ddwdMdM, ddJ2dMdM


def _update_distance_metric(cfg: _Config, rf: RF, xn, w, dwdq, ddwdqdq, e_cv, e) -> None:
    """Gradient step on M for the weighted LOO-CV cost plus penalty (IDBD rates with meta)."""
    n, R = cfg.n, int(rf["n_reg"])
    lam, n_data = rf["lambda"][:R], rf["n_data"][:R]
    s, SSs2, H, r = rf["s"][:R], rf["SSs2"][:R], rf["H"][:R], rf["r"][:R]
    ok = n_data * (1.0 - lam[0]) > 0.1
    if not ok[0]:
        return
    sum_e_cv2 = rf["sum_e_cv2"]
    hat = w * np.sum(np.where(ok, s * s / SSs2, 0.0))
    W = rf["sum_w"][0]
    E = sum_e_cv2[0] if R == 1 else sum_e_cv2[R - 1 if n_data[R - 1] > 2.0 * n else R - 2]
    trans = min(1.0, (rf["sum_e2"] / (E + 1e-10)) ** 4)
    Ps = np.where(ok, s / SSs2, 0.0)
    Pse = e * Ps
    dJ1dw = (-E / W + e_cv * e_cv - np.sum(2.0 * Pse * H + 2.0 * Ps * Ps * r)) / W
    dwdM, dJ2dM, ddwdMdM, ddJ2dMdM = _metric_derivatives(cfg, rf, xn - rf["c"], dwdq, ddwdqdq)

    free = np.eye(n, dtype=bool) if cfg.diag else np.triu(np.ones((n, n), dtype=bool))
    M, alpha, b, h = rf["M"], rf["alpha"], rf["b"], rf["h"]
    max_m = np.abs(M[free]).max()
    dJdM = w / W * dJ2dM + dwdM * dJ1dw
    if cfg.meta:
        ddJ1dwdw = 2.0 * (e * e * hat / w - e_cv * e_cv / W) + E / (W * W)
        ddJ1dwdw = (ddJ1dwdw + np.sum(4.0 * (Pse / W + Ps * np.sum(s * Pse)) * H)) / W
        ddJdMdM = w / W * ddJ2dMdM + ddwdMdM * dJ1dw + dwdM * dwdM * ddJ1dwdw
        step = np.clip(cfg.par["meta_rate"] * trans * dJdM * h, -0.1, 0.1)
        b_new = np.clip(b - step, -10.0, 10.0)
        alpha_new = np.exp(b_new)
        decay = np.maximum(0.0, 1.0 - alpha_new * ddJdMdM * trans)
        b[free] = b_new[free]
        alpha[free] = alpha_new[free]
        h[free] = (h * decay - alpha_new * trans * dJdM)[free]
    delta = alpha * trans * dJdM
    too_large = free & (delta > 0.1 * max_m)
    alpha[too_large] *= 0.5
    step_M = free & ~too_large
    M[step_M] -= delta[step_M]
    rf["D"] = M.T @ M

    scale = trans / (1.0 - hat)
    H[ok] = (lam * H + w * s * e_cv * scale)[ok]
    r[ok] = (lam * r + w * w * e_cv * e_cv * s * s * scale)[ok]


def _maybe_add_direction(cfg: _Config, rf: RF) -> None:
    """Add a PLS direction while the last one still cuts the CV error (the reference's rule)."""
    R = int(rf["n_reg"])
    if R >= cfg.n:
        return
    mse = rf["sum_e_cv2"][R - 2 : R] / rf["sum_w"][R - 2 : R] + 1e-10
    n_last, lam_last = rf["n_data"][R - 1], rf["lambda"][R - 1]
    if (
        mse[1] < cfg.par["add_threshold"] * mse[0]
        and n_last > 0.99 * rf["n_data"][0]
        and n_last * (1.0 - lam_last) > 0.5
    ):
        rf["SSs2"][R] = cfg.par["init_S2"]
        rf["U"][R, R] = 1.0
        rf["P"][R, R] = 1.0
        rf["sum_w"][R] = 1e-10
        rf["lambda"][R] = cfg.par["init_lambda"]
        rf["n_reg"] = R + 1
        rf["SSp"] = 0.0


def update_rf(cfg: _Config, rf: RF, xn: NDArray, yn: float, w: float, dwdq, ddwdqdq) -> float:
    """Means, PLS, distance metric, a new direction and forgetting of one RF; returns ŷ_k."""
    swl = rf["sum_w"][0] * rf["lambda"][0]
    # x − mean_x cancels catastrophically in a fresh RF (swl ≈ 1e-10): round as the kernels do
    inv = 1.0 / (swl + w)
    rf["mean_x"] = (swl * rf["mean_x"] + w * xn) * inv
    xmz = xn - rf["mean_x"]
    rf["var_x"] = (swl * rf["var_x"] + w * xmz * xmz) * inv
    rf["beta0"] = (swl * rf["beta0"] + w * yn) * inv
    y_fit, e_cv, e = _update_regression(cfg, rf, xmz, yn - rf["beta0"], w)
    if cfg.update_D:
        _update_distance_metric(cfg, rf, xn, w, dwdq, ddwdqdq, e_cv, e)
    _maybe_add_direction(cfg, rf)
    R = int(rf["n_reg"])
    lam = rf["lambda"][:R]
    rf["n_data"][:R] = rf["n_data"][:R] * lam + 1.0
    tau = cfg.par["tau_lambda"]
    rf["lambda"][:R] = tau * lam + cfg.par["final_lambda"] * (1.0 - tau)
    return y_fit + float(rf["beta0"])


def _update_output(cfg: _Config, rfs: list[RF], xn: NDArray, yn: float) -> float:
    """Update every RF of one output, then add or prune an RF; returns ŷ (normalised)."""
    q = np.array([distance(rf, xn) for rf in rfs])
    w, dwdq, ddwdqdq = activation(q, cfg.bisquare)
    order = np.argsort(-w, kind="stable")  # the first of equals is the most active
    y_sum = w_sum = 0.0
    for k, rf in enumerate(rfs):
        rf["w"] = w[k] if w[k] > W_UPDATE else 0.0
        if w[k] > W_UPDATE:
            y_k = update_rf(cfg, rf, xn, yn, w[k], dwdq[k], ddwdqdq[k])
            if rf["trustworthy"]:
                y_sum, w_sum = y_sum + w[k] * y_k, w_sum + w[k]
    w_gen, w_max = cfg.par["w_gen"], w[order[0]] if len(rfs) else 0.0
    if w_max <= w_gen:
        best = rfs[order[0]] if len(rfs) else None
        usable = best is not None and w_max > 0.1 * w_gen and best["trustworthy"]
        rfs.append(new_rf(cfg, xn, yn, best if usable else None))
    elif len(rfs) > 1 and w[order[1]] > cfg.par["w_prune"]:
        i_max, i_sec = order[0], order[1]
        tr = [np.trace(rfs[i]["D"]) for i in (i_max, i_sec)]
        prune = i_sec if tr[1] > tr[0] else i_max  # the narrower one
        last = rfs.pop()
        if prune < len(rfs):
            rfs[prune] = last
    return y_sum / w_sum if w_sum > 0.0 else 0.0


def update(state: State, x: NDArray, y: NDArray) -> tuple[State, NDArray[np.float64]]:
    """One training sample (x, y) in user units: the new state and the prediction made then."""
    cfg = _config(state)
    out = {key: np.copy(v) for key, v in state.items()}
    n_old = float(state["model.n_data"][0])
    n_new = n_old + 1.0
    mean = (state["model.mean_x"] * n_old + x) / n_new
    out["model.mean_x"] = mean
    out["model.var_x"] = (state["model.var_x"] * n_old + (x - mean) ** 2) / n_new
    out["model.n_data"] = state["model.n_data"] + 1
    rfs = receptive_fields(state)
    n_before = np.array([len(r) for r in rfs])
    xn = x / cfg.norm_in
    yn = y / cfg.norm_out
    y_pred = np.array([_update_output(cfg, rfs[d], xn, yn[d]) for d in range(cfg.n_out)])
    out["model.n_pruned"] = state["model.n_pruned"] + (n_before > [len(r) for r in rfs])
    return with_receptive_fields(out, rfs), y_pred * cfg.norm_out


def local_predictions(
    state: State, x: NDArray, cutoff: float
) -> list[tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]]:
    """Per output (w_k, ŷ_k, σ²_k) of the trustworthy RFs with w_k > cutoff, normalised units.

    ŷ_k = β0 + Σ_r β_r s_r(x − mean_x) over the directions in use; σ²_k = sum_e_cv2 /
    (sum_w − SSp) · (1 + w_k Σ_r s_r²/SSs2_r), at the last direction in use.
    """
    cfg = _config(state)
    xn = x / cfg.norm_in
    out = []
    for rfs in receptive_fields(state):
        trusted = [rf for rf in rfs if rf["trustworthy"]]
        q = np.array([distance(rf, xn) for rf in trusted])
        w = activation(q, cfg.bisquare)[0]
        used = [(w_k, rf) for w_k, rf in zip(w, trusted, strict=True) if w_k > cutoff]
        y_k = np.zeros(len(used))
        var_k = np.zeros(len(used))
        for i, (w_k, rf) in enumerate(used):
            n_used = _n_used(rf, cfg.n)
            s = pls_projections(rf, xn - rf["mean_x"], n_used)
            y_k[i] = rf["beta0"] + rf["beta"][:n_used] @ s
            last = max(n_used, 1) - 1
            spread = rf["sum_e_cv2"][last] / (rf["sum_w"][last] - rf["SSp"])
            var_k[i] = spread * (1.0 + w_k * np.sum(s * s / rf["SSs2"][:n_used]))
        out.append((np.array([w_k for w_k, _ in used]), y_k, var_k))
    return out


def predict(state: State, x: NDArray, cutoff: float) -> tuple[NDArray, NDArray]:
    """Prediction and confidence bound for one input in user units, each shape (n_out,).

    ŷ = Σ w ŷ_k / Σ w over :func:`local_predictions` (0, bound 1e20, if there are none);
    bound √|Σ w σ²_k + Σ w ŷ_k² − (Σ w ŷ_k) ŷ| / Σ w.
    """
    cfg = _config(state)
    y = np.zeros(cfg.n_out)
    conf = np.full(cfg.n_out, 1e20)
    for d, (w, y_k, var_k) in enumerate(local_predictions(state, x, cutoff)):
        if len(w) == 0:
            continue
        y[d] = w @ y_k / w.sum()
        conf[d] = math.sqrt(abs(w @ var_k + w @ (y_k * y_k) - (w @ y_k) * y[d])) / w.sum()
    return y * cfg.norm_out, conf * cfg.norm_out


def local_slopes(state: State) -> list[NDArray[np.float64]]:
    """Per output, the slope of each trustworthy RF's PLS fit: ∂(Σ_r β_r s_r)/∂x, (K, N).

    Forward: s_r = u_rᵀ T_r x with T_0 = I, T_{r+1} = (I − p_r u_rᵀ) T_r, so the slope is
    Σ_r β_r T_rᵀ u_r.
    """
    n = int(state["config.flags"][0])
    out = []
    for rfs in receptive_fields(state):
        slopes = []
        for rf in (rf for rf in rfs if rf["trustworthy"]):
            T, slope = np.eye(n), np.zeros(n)
            for r in range(_n_used(rf, n)):
                slope = slope + rf["beta"][r] * (T.T @ rf["U"][r])
                T = (np.eye(n) - np.outer(rf["P"][r], rf["U"][r])) @ T
            slopes.append(slope)
        out.append(np.array(slopes).reshape(-1, n))
    return out
