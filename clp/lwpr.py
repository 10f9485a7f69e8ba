"""Locally weighted projection regression (LWPR), with the reference library's semantics.

LWPR (Vijayakumar, D'Souza & Schaal, Neural Computation 17(12), 2005) learns y = f(x) online
as a blend of local linear models. This implementation follows the reference C library,
LWPR v1.2.6 (Klanke, Vijayakumar & Schaal, JMLR 9, 2008), step by step:

* Inputs and outputs are divided by ``norm_in`` / ``norm_out``; each output dimension has its
  own receptive fields (RFs).
* An RF k has a centre c_k and a distance metric D_k = M_kᵀ M_k (M upper triangular, or
  diagonal with ``diag_only``); its activation is w = exp(−½ (x − c)ᵀ D (x − c)) (or the
  bi-square kernel (1 − q/4)²). Only RFs with w > 0.001 are updated by a sample.
* Inside an RF, λ-discounted weighted means (mean_x, β0) centre the data and incremental partial
  least squares fits the residual: s_r = u_rᵀ x_r, x_{r+1} = x_r − p_r s_r, each direction's
  target being the previous direction's residual; u_r follows SXresYres with λ_slow =
  0.9 + 0.1 λ, β_r = SSYres/SSs2, p_r = SSXres/SSs2. The newest direction joins the
  prediction once its own n_data exceeds 2 n_in. A direction is added when the CV error of
  the last one is below add_threshold times that of the one before (and n_R > 0.99 n_1,
  n_R (1 − λ) > 0.5).
* n_data ← λ n_data + 1 and λ ← τ λ + (1 − τ) λ_final after every update; an RF is
  trustworthy (takes part in predictions) once n_data > 2 n_in.
* M follows stochastic gradient descent on the weighted leave-one-out cross-validation cost
  (memory traces sum_e_cv2, H, r) plus (penalty / n_in) Σ D²; a step element larger than
  0.1 · max|M| is skipped and its rate halved; with ``meta`` the rates adapt by incremental
  delta-bar-delta. D adapts once n_data (1 − λ) > 0.1.
* A new RF centred at x is created when no RF is activated above ``w_gen``; it copies D, M,
  α, β0 (and the number of PLS directions, as the C library does) from the most active RF if
  that one is trustworthy and activated above 0.1 w_gen, else it starts from init_D,
  init_alpha and β0 = y.
* A prediction is Σ w ŷ_k / Σ w over the trustworthy RFs with w > cutoff (0 if none), ŷ_k =
  β0 + Σ_r β_r s_r(x − mean_x); as the reference does for its Jacobians, each RF's PLS fit is
  folded into a slope once after training, so ŷ_k = β0 + slopeᵀ (x − mean_x). The confidence
  bound follows lwpr_aux_predict_conf_one_T.

Two inconsistencies of the reference are resolved as follows:

* ``w_prune`` defaults to 1.0, as in the reference *code* (its documentation says 0.9). With
  the Gaussian kernel w ≤ 1, so nothing is pruned by default, which is what produced the
  reference's published figures; set e.g. ``w_prune=0.9`` to enable pruning.
* When the two most active RFs both exceed ``w_prune``, the *narrower* one (larger trace of D)
  is pruned, as in the papers and the library's own Matlab code (lwpr_x_update_one.m); the C
  code prunes the one with the smaller trace, under a "TODO: ORIGINAL LOGIC WAS REVERSED"
  note. Keeping the wider RF keeps the region covered. On a tie the most active RF goes.

The per-sample work runs in compiled code (``clp._lwpr_kernels``, numba with ``cache=True``;
the first use compiles for about 15 s, later processes load the cache).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, fields
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from clp import _lwpr_kernels as _k

KERNELS = ("Gaussian", "BiSquare")
_INITIAL_CAPACITY = 16
_IGNORED_PARAMS = ("source", "data")


def _as_matrix(name: str, value: Any, n: int, *, spherical: bool) -> tuple[tuple[float, ...], ...]:
    """(n, n) from a matrix, a diagonal (if ``spherical``) or a scalar (s·I, or all s)."""
    a = np.asarray(value, dtype=np.float64)
    if a.ndim == 0:
        a = float(a) * np.eye(n) if spherical else np.full((n, n), float(a))
    elif a.ndim == 1 and a.shape == (n,) and spherical:
        a = np.diag(a)
    if a.shape != (n, n):
        allowed = f"a scalar, ({n},) or ({n}, {n})" if spherical else f"a scalar or ({n}, {n})"
        raise ValueError(f"{name} must be {allowed}, got shape {a.shape}")
    if not np.isfinite(a).all():
        raise ValueError(f"{name} contains NaN or inf")
    return tuple(tuple(float(v) for v in row) for row in a)


def _as_vector(name: str, value: Any, n: int) -> tuple[float, ...]:
    a = np.asarray(value, dtype=np.float64)
    if a.ndim == 0:
        a = np.full(n, float(a))
    if a.shape != (n,):
        raise ValueError(f"{name} must be a scalar or shape ({n},), got {a.shape}")
    if not (np.isfinite(a).all() and (a > 0).all()):
        raise ValueError(f"{name} must be positive and finite")
    return tuple(float(v) for v in a)


@dataclass(frozen=True)
class LWPRConfig:
    """Parameters of an LWPR model; defaults are the reference library's (lwpr_init_model).

    Matrix and vector parameters accept a scalar, a vector (the diagonal of init_D) or a full
    matrix; they are stored as nested tuples of floats, so configs compare and hash by value.
    """

    n_in: int
    """Input dimension N."""
    n_out: int = 1
    """Output dimension; each output has its own receptive fields."""
    init_D: Any = 25.0
    """Distance metric of a new RF (normalised units): s (s·I), diagonal or (N, N) SPD matrix."""
    init_alpha: Any = 50.0
    """Learning rates of a new RF's M: s (every element s) or (N, N), positive."""
    w_gen: float = 0.1
    """Create an RF when no activation exceeds this, in (0, 1)."""
    w_prune: float = 1.0
    """Prune when two RFs are both activated above this; 1.0 (the default) never prunes."""
    meta: bool = False
    """Adapt the learning rates α by incremental delta-bar-delta."""
    meta_rate: float = 250.0
    """Meta learning rate of the IDBD update."""
    penalty: float = 1e-6
    """Weight of the smoothness penalty (penalty / N) Σ D² on the distance metric."""
    diag_only: bool = True
    """Keep D (and M) diagonal."""
    update_D: bool = True
    """Adapt the distance metric by gradient descent."""
    init_lambda: float = 0.999
    """Initial forgetting factor λ, in (0, 1]."""
    final_lambda: float = 0.99999
    """Forgetting factor λ tends to, in (0, 1]."""
    tau_lambda: float = 0.9999
    """Annealing constant τ: λ ← τ λ + (1 − τ) final_lambda, in [0, 1]."""
    init_S2: float = 1e-10
    """Initial SSs2 of a PLS direction (regulariser), positive."""
    add_threshold: float = 0.5
    """Add a PLS direction when mse_R < add_threshold · mse_{R−1}, positive."""
    kernel: str = "Gaussian"
    """Activation kernel: "Gaussian" or "BiSquare"."""
    norm_in: Any = 1.0
    """Input normalisation, x is divided by it: scalar or (N,), positive."""
    norm_out: Any = 1.0
    """Output normalisation, y is divided by it: scalar or (n_out,), positive."""
    predict_cutoff: float = 0.001
    """Default activation cutoff of predictions: RFs with w ≤ cutoff are ignored."""

    def __post_init__(self) -> None:
        def put(name: str, value: Any) -> None:
            object.__setattr__(self, name, value)

        for name in ("n_in", "n_out"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int | np.integer) or v < 1:
                raise ValueError(f"{name} must be a positive integer, got {v!r}")
            put(name, int(v))
        for name in ("meta", "diag_only", "update_D"):
            v = getattr(self, name)
            if not (isinstance(v, bool | np.bool_) or (isinstance(v, int) and v in (0, 1))):
                raise ValueError(f"{name} must be a bool, got {v!r}")
            put(name, bool(v))
        for name in (
            "w_gen", "w_prune", "meta_rate", "penalty", "init_lambda", "final_lambda",
            "tau_lambda", "init_S2", "add_threshold", "predict_cutoff",
        ):  # fmt: skip
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int | float | np.floating | np.integer):
                raise ValueError(f"{name} must be a number, got {v!r}")
            if not math.isfinite(v):
                raise ValueError(f"{name} must be finite, got {v!r}")
            put(name, float(v))
        if not 0.0 < self.w_gen < 1.0:
            raise ValueError(f"w_gen must be in (0, 1), got {self.w_gen}")
        if not self.w_gen < self.w_prune <= 1.0:
            raise ValueError(f"w_prune must be in (w_gen, 1], got {self.w_prune}")
        for name in ("meta_rate", "init_S2", "add_threshold"):
            if getattr(self, name) <= 0.0:
                raise ValueError(f"{name} must be positive, got {getattr(self, name)}")
        if self.penalty < 0.0:
            raise ValueError(f"penalty must be non-negative, got {self.penalty}")
        for name in ("init_lambda", "final_lambda"):
            if not 0.0 < getattr(self, name) <= 1.0:
                raise ValueError(f"{name} must be in (0, 1], got {getattr(self, name)}")
        if not 0.0 <= self.tau_lambda <= 1.0:
            raise ValueError(f"tau_lambda must be in [0, 1], got {self.tau_lambda}")
        if not 0.0 <= self.predict_cutoff < 1.0:
            raise ValueError(f"predict_cutoff must be in [0, 1), got {self.predict_cutoff}")
        if self.kernel not in KERNELS:
            raise ValueError(f"kernel must be 'Gaussian' or 'BiSquare', got {self.kernel!r}")

        n = self.n_in
        init_D = _as_matrix("init_D", self.init_D, n, spherical=True)
        D = np.array(init_D)
        if not np.array_equal(D, D.T):
            raise ValueError("init_D must be symmetric")
        if self.diag_only and np.count_nonzero(D - np.diag(np.diag(D))):
            raise ValueError("init_D must be diagonal when diag_only is True")
        try:
            np.linalg.cholesky(D)
        except np.linalg.LinAlgError:
            raise ValueError("init_D must be positive definite") from None
        put("init_D", init_D)
        init_alpha = _as_matrix("init_alpha", self.init_alpha, n, spherical=False)
        if not (np.array(init_alpha) > 0).all():
            raise ValueError("init_alpha must be positive")
        put("init_alpha", init_alpha)
        put("norm_in", _as_vector("norm_in", self.norm_in, n))
        put("norm_out", _as_vector("norm_out", self.norm_out, self.n_out))

    @classmethod
    def from_params(cls, params: Mapping[str, Any]) -> LWPRConfig:
        """A config from a params.json entry; n_in / n_out default to the array sizes.

        Keys "source" and "data" are ignored; any other unknown key is an error.
        """
        names = {f.name for f in fields(cls)}
        kwargs = {k: v for k, v in params.items() if k not in _IGNORED_PARAMS}
        unknown = sorted(set(kwargs) - names)
        if unknown:
            raise ValueError(f"unknown LWPR parameter(s): {', '.join(unknown)}")
        if "n_in" not in kwargs:
            for key in ("init_D", "norm_in", "init_alpha"):
                a = np.asarray(kwargs.get(key, 0.0))
                if a.ndim >= 1:
                    kwargs["n_in"] = int(a.shape[0])
                    break
            else:
                raise ValueError("n_in is missing and cannot be inferred from init_D or norm_in")
        if "n_out" not in kwargs and np.ndim(kwargs.get("norm_out", 1.0)) == 1:
            kwargs["n_out"] = len(kwargs["norm_out"])
        return cls(**kwargs)

    def to_params(self) -> dict[str, Any]:
        """The config as a JSON-friendly dict (the inverse of :meth:`from_params`)."""
        out: dict[str, Any] = {}
        for f in fields(self):
            v = getattr(self, f.name)
            out[f.name] = [list(row) for row in v] if f.name in ("init_D", "init_alpha") else v
            if f.name in ("norm_in", "norm_out"):
                out[f.name] = list(v)
        return out


def _par_arrays(config: LWPRConfig) -> tuple[NDArray[np.float64], NDArray[np.int64]]:
    par = np.empty(_k.N_PAR)
    par[_k.P_W_GEN] = config.w_gen
    par[_k.P_W_PRUNE] = config.w_prune
    par[_k.P_META_RATE] = config.meta_rate
    par[_k.P_PENALTY] = config.penalty
    par[_k.P_INIT_LAMBDA] = config.init_lambda
    par[_k.P_FINAL_LAMBDA] = config.final_lambda
    par[_k.P_TAU_LAMBDA] = config.tau_lambda
    par[_k.P_INIT_S2] = config.init_S2
    par[_k.P_ADD_THRESHOLD] = config.add_threshold
    flags = np.zeros(_k.N_FLAGS, dtype=np.int64)
    flags[_k.F_META] = config.meta
    flags[_k.F_DIAG] = config.diag_only
    flags[_k.F_UPDATE_D] = config.update_D
    flags[_k.F_KERNEL] = KERNELS.index(config.kernel)
    return par, flags


# Config in to_state(): float fields in this order, then integer ones.
_STATE_SCALARS = (
    "w_gen", "w_prune", "meta_rate", "penalty", "init_lambda", "final_lambda", "tau_lambda",
    "init_S2", "add_threshold", "predict_cutoff",
)  # fmt: skip
_STATE_FLAGS = ("n_in", "n_out", "meta", "diag_only", "update_D")
# Per-RF blocks: (name in the kernels, field names, dtype)
_RF_BLOCKS = (
    ("mat", _k.MAT_FIELDS, np.float64),
    ("vec", _k.VEC_FIELDS, np.float64),
    ("scal", _k.SCAL_FIELDS, np.float64),
    ("ints", _k.INT_FIELDS, np.int64),
)
_RF_SHAPES = {name: shape for name, _, shape in _k.HANDLE_ARRAYS}


@dataclass(frozen=True)
class LocalModels:
    """The trustworthy receptive fields of one output dimension (normalised units).

    With q_k = (x − c_k)ᵀ D_k (x − c_k) and w_k the kernel of q_k, the prediction
    is Σ w_k ŷ_k / Σ w_k over the fields with w_k > cutoff (0 if none), where
    ŷ_k = β0_k + slope_kᵀ (x − mean_k) (:meth:`LWPR.local_models`).
    """

    centre: NDArray[np.float64]
    """c_k, shape (K, n_in)."""
    metric: NDArray[np.float64]
    """D_k, shape (K, n_in, n_in)."""
    slope: NDArray[np.float64]
    """The local linear models' slopes, shape (K, n_in)."""
    mean: NDArray[np.float64]
    """The points they are expanded about (the RFs' weighted input means), shape (K, n_in)."""
    beta0: NDArray[np.float64]
    """Their values there, shape (K,)."""


class LWPR:
    """An LWPR model: ``update`` one sample at a time, ``predict`` one or a batch of queries.

    Shapes: x (n_in,), y (n_out,), X (n, n_in), Y (n, n_out); values in user units (the
    normalisation by norm_in / norm_out is internal). Calls hold the GIL; copies and pickles
    carry the full state.
    """

    def __init__(self, config: LWPRConfig) -> None:
        self._config = config
        n, n_out = config.n_in, config.n_out
        init_D = np.array(config.init_D)
        init_M = np.linalg.cholesky(init_D).T  # upper triangular, MᵀM = D
        if config.diag_only:
            init_M = np.diag(np.sqrt(np.diag(init_D)))
        cap = _INITIAL_CAPACITY
        self._a: dict[str, NDArray] = {
            name: np.zeros(shape(n, n_out, cap), dtype=dtype)
            for name, dtype, shape in _k.HANDLE_ARRAYS
        }
        self._a["par"][:], self._a["flags"][:] = _par_arrays(config)
        self._a["init"][:] = [init_D, init_M, np.array(config.init_alpha)]
        self._a["norm_in"][:] = config.norm_in
        self._a["norm_out"][:] = config.norm_out
        self._x_shape = (n,)
        self._y_shape = (n_out,)
        self._bind(cap)

    def _bind(self, capacity: int) -> None:
        self._capacity = capacity
        self._handle = _k.make_handle(*self._x_shape, *self._y_shape, capacity, self._a)

    def _grow(self, capacity: int) -> None:
        keep = min(self._capacity, capacity)
        for name, dtype, shape in _k.HANDLE_ARRAYS:
            new_shape = shape(*self._x_shape, *self._y_shape, capacity)
            if new_shape == self._a[name].shape:
                continue
            grown = np.zeros(new_shape, dtype=dtype)
            if name not in _k.CACHE_ARRAYS:  # RF blocks: (field, output, RF, ...)
                grown[:, :, :keep] = self._a[name][:, :, :keep]
            self._a[name] = grown
        self._a["pc_count"][0] = 0
        self._bind(capacity)

    @property
    def config(self) -> LWPRConfig:
        """The model's parameters."""
        return self._config

    @property
    def num_rfs(self) -> tuple[int, ...]:
        """Number of receptive fields per output dimension."""
        return tuple(int(v) for v in self._a["counts"][_k.COUNT_NUM])

    @property
    def n_pruned(self) -> tuple[int, ...]:
        """Number of pruned receptive fields per output dimension."""
        return tuple(int(v) for v in self._a["counts"][_k.COUNT_PRUNED])

    @property
    def n_data(self) -> int:
        """Number of training samples seen."""
        return int(self._a["n_seen"][0])

    # ---- training -------------------------------------------------------------------------

    def update(self, x: ArrayLike, y: ArrayLike) -> NDArray[np.float64]:
        """Train on one sample (x, y); returns the prediction for x made during the update."""
        x = _as_float(x, "x")
        y = _as_float(y, "y")
        if x.shape != self._x_shape:
            raise ValueError(f"x has shape {x.shape}, expected {self._x_shape}")
        if y.shape != self._y_shape:
            raise ValueError(f"y has shape {y.shape}, expected {self._y_shape}")
        out = np.empty((1, self._y_shape[0]))
        self._run_update(x.reshape(1, -1), y.reshape(1, -1), out, "x", "y")
        return out[0]

    def update_many(self, X: ArrayLike, Y: ArrayLike) -> NDArray[np.float64]:
        """Train on the rows of (X, Y) in order (one compiled loop); returns the predictions.

        Identical to calling :meth:`update` row by row. Shapes (n, n_in), (n, n_out) →
        (n, n_out).
        """
        X = np.ascontiguousarray(_as_float(X, "X"))
        Y = np.ascontiguousarray(_as_float(Y, "Y"))
        if X.ndim != 2 or X.shape[1] != self._x_shape[0]:
            raise ValueError(f"X has shape {X.shape}, expected (n, {self._x_shape[0]})")
        if Y.shape != (X.shape[0], self._y_shape[0]):
            raise ValueError(f"Y has shape {Y.shape}, expected {(X.shape[0], self._y_shape[0])}")
        out = np.empty(Y.shape)
        self._run_update(X, Y, out, "X", "Y")
        return out

    def _run_update(self, X: NDArray, Y: NDArray, out: NDArray, x_name: str, y_name: str) -> None:
        done = _k.update_rows(X, Y, 0, out, self._handle)
        while done < X.shape[0]:
            if done == _k.ERR_X:
                raise ValueError(f"{x_name} contains NaN or inf")
            if done == _k.ERR_Y:
                raise ValueError(f"{y_name} contains NaN or inf")
            self._grow(2 * self._capacity)
            done = _k.update_rows(X, Y, done, out, self._handle)

    # ---- prediction -----------------------------------------------------------------------

    def predict(self, x: ArrayLike, cutoff: float | None = None) -> NDArray[np.float64]:
        """Prediction for one input x, shape (n_in,) → (n_out,)."""
        return self._predict(self._one_row(x), cutoff, False)[0][0]

    def predict_conf(
        self, x: ArrayLike, cutoff: float | None = None
    ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Prediction and its confidence bound for one input, each shape (n_out,)."""
        y, conf = self._predict(self._one_row(x), cutoff, True)
        return y[0], conf[0]

    def predict_batch(self, X: ArrayLike, cutoff: float | None = None) -> NDArray[np.float64]:
        """Predictions for the rows of X in one compiled call, (n, n_in) → (n, n_out)."""
        return self._predict(self._rows(X), cutoff, False)[0]

    def predict_batch_conf(
        self, X: ArrayLike, cutoff: float | None = None
    ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Predictions and confidence bounds for the rows of X, each (n, n_out)."""
        return self._predict(self._rows(X), cutoff, True)

    def _one_row(self, x: ArrayLike) -> NDArray[np.float64]:
        x = _as_float(x, "x")
        if x.shape != self._x_shape:
            raise ValueError(f"x has shape {x.shape}, expected {self._x_shape}")
        return x.reshape(1, -1)

    def _rows(self, X: ArrayLike) -> NDArray[np.float64]:
        X = np.ascontiguousarray(_as_float(X, "X"))
        if X.ndim != 2 or X.shape[1] != self._x_shape[0]:
            raise ValueError(f"X has shape {X.shape}, expected (n, {self._x_shape[0]})")
        return X

    def _predict(
        self, X: NDArray[np.float64], cutoff: float | None, with_conf: bool
    ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        if cutoff is None:
            cutoff = self._config.predict_cutoff
        elif not 0.0 <= cutoff < 1.0:
            raise ValueError(f"cutoff must be in [0, 1), got {cutoff}")
        y = np.empty((X.shape[0], self._y_shape[0]))
        conf = np.empty_like(y) if with_conf else y
        if not _k.predict_rows(X, float(cutoff), with_conf, y, conf, self._handle):
            raise ValueError(f"{'x' if X.shape[0] == 1 else 'X'} contains NaN or inf")
        return y, conf

    def local_models(self) -> tuple[LocalModels, ...]:
        """The trustworthy receptive fields of each output, as :meth:`predict` uses them.

        Copies, in normalised units, in the order the prediction sums them; one
        :class:`LocalModels` per output dimension.
        """
        _k.refresh_predict_cache(self._handle)
        a = self._a
        n = self._x_shape[0]
        out = []
        for d in range(self._y_shape[0]):
            count = int(a["pc_count"][1 + d])
            index = a["pc_index"][d, :count]
            linear = a["pc_linear"][d, :count]
            out.append(
                LocalModels(
                    centre=a["pc_scan"][0, d, :, :count].T.copy(),
                    metric=a["mat"][_k.MAT_D, d, index].copy(),
                    slope=linear[:, :n].copy(),
                    mean=linear[:, n : 2 * n].copy(),
                    beta0=linear[:, 2 * n].copy(),
                )
            )
        return tuple(out)

    # ---- state ----------------------------------------------------------------------------

    def to_state(self) -> dict[str, NDArray]:
        """All state as plain float64 / int64 arrays (config included), trimmed to the RFs used.

        Per-RF arrays ``rf.<field>`` have shape (n_out, max(num_rfs, 1), ...);
        :meth:`from_state` rebuilds a model that predicts and trains on bit-identically.
        """
        cfg, a = self._config, self._a
        n = max(1, *self.num_rfs)
        state: dict[str, NDArray] = {
            "config.scalars": np.array([getattr(cfg, f) for f in _STATE_SCALARS]),
            "config.flags": np.array([int(getattr(cfg, f)) for f in _STATE_FLAGS], dtype=np.int64),
            "config.kernel": np.array([KERNELS.index(cfg.kernel)], dtype=np.int64),
            "config.init_D": a["init"][0].copy(),
            "config.init_alpha": a["init"][2].copy(),
            "config.norm_in": a["norm_in"].copy(),
            "config.norm_out": a["norm_out"].copy(),
            "model.mean_x": a["stats"][0].copy(),
            "model.var_x": a["stats"][1].copy(),
            "model.n_data": a["n_seen"].copy(),
            "model.num_rfs": a["counts"][_k.COUNT_NUM].copy(),
            "model.n_pruned": a["counts"][_k.COUNT_PRUNED].copy(),
        }
        for block, names, _ in _RF_BLOCKS:
            for i, name in enumerate(names):
                state[f"rf.{name}"] = a[block][i, :, :n].copy()
        return state

    @classmethod
    def from_state(cls, state: Mapping[str, ArrayLike]) -> LWPR:
        """Rebuild a model from :meth:`to_state`; raises ValueError on missing or bad arrays."""

        def get(key: str, dtype: type, shape: tuple[int, ...]) -> NDArray:
            if key not in state:
                raise ValueError(f"LWPR state is missing {key!r}")
            a = np.asarray(state[key])
            if a.dtype != dtype or a.shape != shape:
                want = f"{np.dtype(dtype).name} {shape}"
                raise ValueError(f"LWPR state {key!r} is {a.dtype} {a.shape}, expected {want}")
            return a

        flags = get("config.flags", np.int64, (len(_STATE_FLAGS),))
        n, n_out = int(flags[0]), int(flags[1])
        if n < 1 or n_out < 1:
            raise ValueError(f"LWPR state has n_in={n}, n_out={n_out}")
        kernel = int(get("config.kernel", np.int64, (1,))[0])
        if not 0 <= kernel < len(KERNELS):
            raise ValueError(f"LWPR state has unknown kernel code {kernel}")
        scalars = get("config.scalars", np.float64, (len(_STATE_SCALARS),))
        fields: dict[str, Any] = {
            **{f: bool(v) for f, v in zip(_STATE_FLAGS[2:], flags[2:], strict=True)},
            **{f: float(v) for f, v in zip(_STATE_SCALARS, scalars, strict=True)},
        }
        config = LWPRConfig(
            n_in=n,
            n_out=n_out,
            **fields,
            kernel=KERNELS[kernel],
            init_D=get("config.init_D", np.float64, (n, n)),
            init_alpha=get("config.init_alpha", np.float64, (n, n)),
            norm_in=get("config.norm_in", np.float64, (n,)),
            norm_out=get("config.norm_out", np.float64, (n_out,)),
        )
        model = cls(config)
        a = model._a
        a["stats"][0] = get("model.mean_x", np.float64, (n,))
        a["stats"][1] = get("model.var_x", np.float64, (n,))
        a["n_seen"][:] = get("model.n_data", np.int64, (1,))
        num = get("model.num_rfs", np.int64, (n_out,))
        if "rf.D" not in state:
            raise ValueError("LWPR state is missing 'rf.D'")
        shape_D = np.shape(state["rf.D"])
        stored = int(shape_D[1]) if len(shape_D) == 4 else 0
        if stored < 1 or (num < 0).any() or num.max() > stored:
            raise ValueError(f"LWPR state has num_rfs {num.tolist()} but {stored} RF slots")
        a["counts"][_k.COUNT_NUM] = num
        a["counts"][_k.COUNT_PRUNED] = get("model.n_pruned", np.int64, (n_out,))
        model._grow(max(_INITIAL_CAPACITY, stored))
        for block, names, dtype in _RF_BLOCKS:
            shape = _RF_SHAPES[block](n, n_out, stored)[1:]
            for i, name in enumerate(names):
                a[block][i, :, :stored] = get(f"rf.{name}", dtype, shape)
        # the kernels do not check indices: refuse states they could not run on
        used = np.arange(stored)[None, :] < num[:, None]
        n_reg = a["ints"][_k.INT_N_REG, :, :stored][used]
        trust = a["ints"][_k.INT_TRUST, :, :stored][used]
        if ((n_reg < 1) | (n_reg > n)).any() or ((trust != 0) & (trust != 1)).any():
            raise ValueError(f"LWPR state has n_reg outside [1, {n}] or trustworthy not 0/1")
        return model

    def copy(self) -> LWPR:
        """An independent deep copy."""
        return LWPR.from_state(self.to_state())

    # The kernels address the arrays through self._handle (raw addresses): copies and pickles
    # must go through the state, never duplicate the handle.
    def __copy__(self) -> LWPR:
        return self.copy()

    def __deepcopy__(self, memo: dict) -> LWPR:
        return self.copy()

    def __getstate__(self) -> dict[str, NDArray]:
        return self.to_state()

    def __setstate__(self, state: dict[str, NDArray]) -> None:
        self.__dict__.update(LWPR.from_state(state).__dict__)


def _as_float(a: ArrayLike, name: str) -> NDArray[np.float64]:
    try:
        return np.asarray(a, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{name} is not a numeric array: {exc}") from None
