"""Tests of clp.lwpr: closed forms, brute-force statistics, invariances, the reference's figures."""

from __future__ import annotations

import copy
import json
import pickle
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from clp import _lwpr_reference as ref
from clp.lwpr import LWPR, LWPRConfig

BENCH = Path(__file__).resolve().parents[2] / "benchmarks" / "lwpr"


def assert_close(actual, expected, rtol=1e-9, atol=1e-12):
    """The one tolerance used for 'equal up to rounding' in these tests."""
    np.testing.assert_allclose(actual, expected, rtol=rtol, atol=atol)


def assert_same_state(a: dict, b: dict) -> None:
    assert a.keys() == b.keys()
    for key in a:
        assert a[key].dtype == b[key].dtype, key
        np.testing.assert_array_equal(a[key], b[key], err_msg=key)


def train(model: LWPR, X, Y, epochs: int, seed: int = 0) -> None:
    rng = np.random.default_rng(seed)
    for _ in range(epochs):
        order = rng.permutation(len(X))
        model.update_many(X[order], Y[order])


def replay(name: str) -> tuple[LWPR, np.ndarray, dict]:
    """The benchmark protocol: updates in order.ravel(), nMSE per output on the test set."""
    params = json.loads((BENCH / "params.json").read_text())[name]
    data_file = sorted(BENCH.glob(params["data"]))[0]
    with np.load(data_file) as d:
        data = {k: d[k] for k in ("X_train", "Y_train", "order", "X_test", "Y_test")}
    model = LWPR(LWPRConfig.from_params(params))
    idx = data["order"].ravel()
    model.update_many(data["X_train"][idx], data["Y_train"][idx])
    pred = model.predict_batch(data["X_test"])
    nmse = ((pred - data["Y_test"]) ** 2).mean(0) / data["Y_test"].var(0)
    ref = json.loads((BENCH / "reference.json").read_text())["configs"][name]
    return model, nmse, ref


@pytest.fixture(scope="module")
def trained() -> tuple[LWPR, np.ndarray, np.ndarray]:
    rng = np.random.default_rng(1)
    X = rng.uniform(-1, 1, (400, 3))
    Y = np.c_[np.sin(2 * X[:, 0]) * X[:, 1], X @ [0.5, -1.0, 2.0]]
    model = LWPR(LWPRConfig(n_in=3, n_out=2, init_D=4.0, meta=True))
    train(model, X, Y, 3)
    return model, X, Y


# ---- closed forms --------------------------------------------------------------------------


def test_linear_target_is_learned_to_machine_precision():
    # one input: a single PLS direction, so each local model is exactly linear least squares
    rng = np.random.default_rng(0)
    X = rng.uniform(-1, 1, (300, 1))
    Y = 3.0 * X - 0.5
    model = LWPR(LWPRConfig(n_in=1))
    train(model, X, Y, 10)
    X_test = np.linspace(-0.9, 0.9, 101)[:, None]
    assert np.abs(model.predict_batch(X_test) - (3.0 * X_test - 0.5)).max() < 1e-9


def test_linear_target_in_several_dimensions_converges():
    # with N > 1 the PLS directions drift, so the fit only converges with the data seen
    rng = np.random.default_rng(0)
    X = rng.uniform(-1, 1, (500, 2))
    Y = (X @ [1.0, 2.0] + 0.5)[:, None]
    model = LWPR(LWPRConfig(n_in=2, init_D=4.0))
    errors = []
    for epoch in range(4):
        train(model, X, Y, 10, seed=epoch)
        errors.append(np.abs(model.predict_batch(X) - Y).max())
    assert errors[-1] < 1e-3 * np.abs(Y).max()
    assert errors[-1] < errors[0] / 4


def test_no_receptive_field_predicts_zero_with_huge_confidence_bound():
    model = LWPR(LWPRConfig(n_in=2, n_out=2, norm_out=[1.0, 4.0]))
    y, conf = model.predict_conf([0.1, 0.2])
    np.testing.assert_array_equal(y, [0.0, 0.0])
    np.testing.assert_array_equal(conf, [1e20, 4e20])
    assert model.num_rfs == (0, 0)


# ---- leave-one-out statistics against a brute-force computation ----------------------------


def test_loo_statistics_match_brute_force():
    """One RF in 1-D: the PLS and leave-one-out traces equal their batch definitions.

    λ is held constant (init = final, τ = 1) and α is tiny, so that D (hence w) stays put while
    the distance-metric code still maintains H and r. Every statistic is a λ-discounted sum;
    here each is recomputed from scratch as that sum over the whole history.
    """
    lam, n_steps = 0.995, 300
    cfg = LWPRConfig(
        n_in=1, init_D=1e-6, init_alpha=1e-12, init_lambda=lam, final_lambda=lam, tau_lambda=1.0
    )
    rng = np.random.default_rng(3)
    x = rng.uniform(-1, 1, n_steps + 1)
    y = np.sin(3 * x) + 0.1 * rng.standard_normal(n_steps + 1)
    model = LWPR(cfg)
    model.update([x[0]], [y[0]])  # creates the RF at x[0]
    states = [model.to_state()]
    for t in range(1, n_steps + 1):
        model.update([x[t]], [y[t]])
        states.append(model.to_state())
    assert model.num_rfs == (1,)
    rf = {k[3:]: v[0, 0] for k, v in states[-1].items() if k.startswith("rf.")}

    # batch definitions; update i = 0..m-1 uses sample i + 1, the RF starts with weight 1e-10
    m = n_steps
    w = np.array([s["rf.w"][0, 0] for s in states[1:]])
    xs, ys = x[1:], y[1:]

    def dsum(terms: np.ndarray, upto: int, mask: np.ndarray | None = None) -> float:
        """Σ_{i < upto} λ^(upto − 1 − i) terms[i], over the i in ``mask``."""
        weights = lam ** (upto - 1 - np.arange(upto)) * terms[:upto]
        return float(np.sum(weights if mask is None else weights[mask[:upto]]))

    steps = range(1, m + 1)
    prior = np.array([lam**i * 1e-10 for i in steps])
    sum_w = prior + np.array([dsum(w, i) for i in steps])
    mean_x = np.array([dsum(w * xs, i) for i in steps]) / sum_w
    beta0 = (prior * y[0] + np.array([dsum(w * ys, i) for i in steps])) / sum_w
    xmz = x[1:] - mean_x
    ymz = y[1:] - beta0
    n_data_before = np.array([lam**i * 1e-10 + np.sum(lam ** np.arange(i)) for i in range(m)])
    active = n_data_before * (1 - lam) > 0.1
    trusted = n_data_before > 2.0

    # the RF's regression, refitted from the definitions at every step
    beta = np.zeros(m + 1)
    U = np.ones(m + 1)
    SXY = SSY = SSX = 0.0
    SSs2 = 1e-10
    ss2 = np.zeros(m)
    s_old = np.zeros(m)
    for i in range(m):
        s_old[i] = U[i] * xmz[i]
        SXY = (0.9 + 0.1 * lam) * SXY + w[i] * xmz[i] * ymz[i]
        U[i + 1] = np.sign(SXY)
        SSs2 = lam * SSs2 + w[i] * s_old[i] ** 2
        SSY = lam * SSY + w[i] * ymz[i] * s_old[i]
        SSX = lam * SSX + w[i] * xmz[i] * s_old[i]
        beta[i + 1] = SSY / SSs2
        ss2[i] = SSs2
    s_new = U[1:] * xmz
    e_cv = ymz - beta[:-1] * s_old  # residual of the fit that has not seen sample i
    e = ymz - np.where(trusted, beta[1:] * s_new, 0.0)
    # leave-one-out identity of weighted least squares: e = e_cv (1 − leverage)
    assert_close(e[trusted], (e_cv * (1 - w * s_old**2 / ss2))[trusted])

    sum_e_cv2 = np.array([dsum(w * e_cv**2, i, active) for i in steps])
    sum_e2 = np.array([dsum(w * e**2, i, active) for i in steps])
    e_used = np.where(trusted, e_cv, ymz)
    trans = np.minimum(1.0, (sum_e2 / (sum_e_cv2 + 1e-10)) ** 4)
    hat = w * s_new**2 / ss2
    H = dsum(w / (1 - hat) * s_new * e_used * trans, m, active)
    r = dsum(w**2 * e_used**2 / (1 - hat) * s_new**2 * trans, m, active)

    assert_close(rf["sum_w"][0], sum_w[-1])
    assert_close(rf["mean_x"][0], mean_x[-1])
    assert_close(rf["beta0"], beta0[-1])
    assert_close(rf["n_data"][0], lam**m * 1e-10 + np.sum(lam ** np.arange(m)))
    assert_close(rf["SSs2"][0], SSs2)
    assert_close(rf["SSYres"][0], SSY)
    assert_close(rf["SSXres"][0, 0], SSX)
    assert_close(rf["SXresYres"][0, 0], SXY)
    assert_close(rf["beta"][0], beta[-1])
    assert_close(rf["P"][0, 0], SSX / SSs2)
    assert_close(rf["sum_e_cv2"][0], sum_e_cv2[-1])
    assert_close(rf["sum_e2"], sum_e2[-1])
    assert_close(rf["H"][0], H, rtol=1e-7)
    assert_close(rf["r"][0], r, rtol=1e-7)


# ---- the reference library's figures --------------------------------------------------------


@pytest.mark.parametrize("name", ["cross_matlab", "reach_default"])
def test_benchmark_accuracy_is_no_worse_than_the_reference(name):
    model, nmse, ref = replay(name)
    # reference.json gives 4 decimals; a model that does not learn is far above (nMSE ~ 1)
    assert round(float(nmse.mean()), 4) <= ref["nmse"]
    np.testing.assert_array_less(np.round(nmse, 4), np.array(ref["nmse_per_output"]) + 1e-4)
    rfs, ref_rfs = np.array(model.num_rfs), np.array(ref["receptive_fields_per_output"])
    assert np.all(np.abs(rfs - ref_rfs) <= 0.25 * ref_rfs)


# ---- determinism, state, copies ---------------------------------------------------------------


def test_training_is_deterministic_and_update_equals_update_many():
    rng = np.random.default_rng(2)
    X = rng.uniform(-1, 1, (300, 2))
    Y = np.c_[np.exp(-5 * (X**2).sum(1)), X[:, 0] * X[:, 1]]
    cfg = LWPRConfig(n_in=2, n_out=2, init_D=10.0, diag_only=False, meta=True)
    a, b, c = LWPR(cfg), LWPR(cfg), LWPR(cfg)
    pred_a = a.update_many(X, Y)
    pred_b = b.update_many(X, Y)
    pred_c = np.array([c.update(x, y) for x, y in zip(X, Y, strict=True)])
    np.testing.assert_array_equal(pred_a, pred_b)
    np.testing.assert_array_equal(pred_a, pred_c)
    assert_same_state(a.to_state(), b.to_state())
    assert_same_state(a.to_state(), c.to_state())


def test_state_round_trip_predicts_and_trains_bit_identically(trained):
    model, X, Y = trained
    state = model.to_state()
    assert all(v.dtype in (np.float64, np.int64) for v in state.values())
    clone = LWPR.from_state(state)
    assert clone.config == model.config
    assert_same_state(clone.to_state(), state)
    np.testing.assert_array_equal(clone.predict_batch_conf(X)[0], model.predict_batch_conf(X)[0])
    np.testing.assert_array_equal(clone.predict_batch_conf(X)[1], model.predict_batch_conf(X)[1])
    original = model.copy()
    np.testing.assert_array_equal(clone.update_many(X, Y), original.update_many(X, Y))
    assert_same_state(clone.to_state(), original.to_state())


def test_copy_is_independent(trained):
    model, X, Y = trained
    before = model.to_state()
    duplicate = model.copy()
    duplicate.update_many(X, -Y)
    assert_same_state(model.to_state(), before)


def test_copy_module_and_pickle_give_working_independent_models(trained):
    model, X, Y = trained
    expected = model.predict_batch(X)
    before = model.to_state()
    for clone in (copy.copy(model), copy.deepcopy(model), pickle.loads(pickle.dumps(model))):
        np.testing.assert_array_equal(clone.predict_batch(X), expected)
        clone.update_many(X, -Y)
        assert not np.array_equal(clone.predict_batch(X), expected)
    assert_same_state(model.to_state(), before)


def test_from_state_refuses_inconsistent_states(trained):
    model, _, _ = trained
    state = model.to_state()
    with pytest.raises(ValueError, match=r"missing 'rf\.U'"):
        LWPR.from_state({k: v for k, v in state.items() if k != "rf.U"})
    with pytest.raises(ValueError, match=r"'rf\.beta' is float32"):
        LWPR.from_state(state | {"rf.beta": state["rf.beta"].astype(np.float32)})
    bad = state | {"rf.n_reg": state["rf.n_reg"] + 10}
    with pytest.raises(ValueError, match="n_reg outside"):
        LWPR.from_state(bad)
    with pytest.raises(ValueError, match="num_rfs"):
        LWPR.from_state(state | {"model.num_rfs": state["model.num_rfs"] + 1000})


# ---- predictions --------------------------------------------------------------------------------


def test_predict_forms_agree(trained):
    model, X, _ = trained
    batch = model.predict_batch(X[:20])
    batch_y, batch_conf = model.predict_batch_conf(X[:20])
    np.testing.assert_array_equal(batch, batch_y)
    for i in range(20):
        np.testing.assert_array_equal(model.predict(X[i]), batch[i])
        y, conf = model.predict_conf(X[i])
        np.testing.assert_array_equal(y, batch[i])
        np.testing.assert_array_equal(conf, batch_conf[i])
    assert np.all(np.isfinite(batch_conf)) and np.all(batch_conf > 0)


@pytest.mark.parametrize("diag_only", [True, False])
def test_predictions_are_the_blend_of_the_local_pls_models(trained, diag_only):
    _, X, Y = trained
    model = LWPR(LWPRConfig(n_in=3, n_out=2, init_D=4.0, diag_only=diag_only, norm_out=[2.0, 1.0]))
    train(model, X, Y, 3)
    state = model.to_state()
    assert (state["rf.n_reg"] > 2).any()  # some RFs use a third direction
    for x in X[:25]:
        assert_close(model.predict(x), ref.predict(state, x, 0.001)[0], rtol=1e-12)


def test_predictions_follow_updates(trained):
    model, X, Y = trained
    model = model.copy()
    before = model.predict_batch(X)
    model.update_many(X[:50], Y[:50] + 1.0)
    after = model.predict_batch(X)
    assert not np.array_equal(after, before)
    np.testing.assert_array_equal(after, LWPR.from_state(model.to_state()).predict_batch(X))


def test_cutoff_selects_receptive_fields(trained):
    model, X, _ = trained
    default = model.predict_batch(X[:50])
    np.testing.assert_array_equal(model.predict_batch(X[:50], cutoff=0.001), default)
    assert not np.array_equal(model.predict_batch(X[:50], cutoff=0.5), default)


def test_outputs_are_independent_models():
    rng = np.random.default_rng(4)
    X = rng.uniform(-1, 1, (300, 2))
    Y = np.c_[np.sin(3 * X[:, 0]), np.cos(2 * X[:, 1]) * X[:, 0], X.sum(1)]
    multi = LWPR(LWPRConfig(n_in=2, n_out=3, norm_out=[1.0, 2.0, 0.5]))
    multi.update_many(X, Y)
    for d, norm in enumerate([1.0, 2.0, 0.5]):
        single = LWPR(LWPRConfig(n_in=2, n_out=1, norm_out=norm))
        single.update_many(X, Y[:, d : d + 1])
        assert single.num_rfs[0] == multi.num_rfs[d]
        np.testing.assert_array_equal(single.predict_batch(X)[:, 0], multi.predict_batch(X)[:, d])


@settings(max_examples=10, deadline=None)
@given(st.integers(-3, 3), st.integers(-3, 3), st.integers(-3, 3))
def test_normalisation_makes_units_irrelevant(e0, e1, e_out):
    # scaling by powers of two is exact, so the scaled model must agree bit for bit
    rng = np.random.default_rng(5)
    X = rng.uniform(-1, 1, (150, 2))
    Y = np.sin(2 * X[:, :1]) + X[:, 1:]
    scale_in, scale_out = np.array([2.0**e0, 2.0**e1]), 2.0**e_out
    base = LWPR(LWPRConfig(n_in=2, diag_only=False))
    scaled = LWPR(LWPRConfig(n_in=2, diag_only=False, norm_in=scale_in, norm_out=scale_out))
    base.update_many(X, Y)
    scaled.update_many(X * scale_in, Y * scale_out)
    np.testing.assert_array_equal(
        scaled.predict_batch(X * scale_in), base.predict_batch(X) * scale_out
    )


def test_bisquare_kernel_learns():
    rng = np.random.default_rng(6)
    X = rng.uniform(-1, 1, (400, 1))
    Y = np.sin(3 * X)
    X_test = np.linspace(-0.95, 0.95, 200)[:, None]
    predictions = {}
    for kernel in ("Gaussian", "BiSquare"):
        model = LWPR(LWPRConfig(n_in=1, kernel=kernel, init_D=10.0))
        train(model, X, Y, 10)
        predictions[kernel] = model.predict_batch(X_test)
        nmse = ((predictions[kernel] - np.sin(3 * X_test)) ** 2).mean() / np.sin(3 * X_test).var()
        assert nmse < 0.01, kernel
    assert not np.allclose(predictions["Gaussian"], predictions["BiSquare"], atol=1e-3)


# ---- pruning: the documented resolution of the reference's inconsistencies ------------------


def test_default_w_prune_never_prunes_a_gaussian_model():
    assert LWPRConfig(n_in=2).w_prune == 1.0
    model, _, _ = replay("cross_matlab")
    assert model.n_pruned == (0,)


@pytest.mark.parametrize("x0", [0.0, 0.015])  # the narrow RF is the most / second most active
def test_of_two_overlapping_rfs_the_narrower_is_pruned(x0):
    cfg = LWPRConfig(n_in=2, init_D=25.0, w_prune=0.5)
    model = LWPR(cfg)
    model.update([-0.5, 0.0], [1.0])
    model.update([0.5, 0.0], [2.0])
    assert model.num_rfs == (2,)
    state = model.to_state()
    # move the RFs together; make the first one twice as narrow
    state["rf.c"][0, :2] = [[0.0, 0.0], [0.02, 0.0]]
    state["rf.D"][0, 0] *= 2.0
    narrow_beta0 = state["rf.beta0"][0, 0]
    model = LWPR.from_state(state)
    model.update([x0, 0.0], [1.5])
    assert model.num_rfs == (1,) and model.n_pruned == (1,)
    kept = model.to_state()
    np.testing.assert_array_equal(kept["rf.c"][0, 0], [0.02, 0.0])
    assert kept["rf.beta0"][0, 0] != narrow_beta0


# ---- bad input is refused and leaves the model unchanged ---------------------------------------


@pytest.mark.parametrize(
    ("call", "message"),
    [
        (lambda m: m.update([0.1, 0.2], [1.0, 2.0]), r"x has shape \(2,\), expected \(3,\)"),
        (lambda m: m.update([0.1, 0.2, 0.3], [1.0]), r"y has shape \(1,\), expected \(2,\)"),
        (lambda m: m.update([0.1, np.nan, 0.3], [1.0, 2.0]), "x contains NaN or inf"),
        (lambda m: m.update([0.1, 0.2, 0.3], [np.inf, 2.0]), "y contains NaN or inf"),
        (lambda m: m.update("abc", [1.0, 2.0]), "x is not a numeric array"),
        (lambda m: m.update_many(np.zeros((4, 2)), np.zeros((4, 2))), r"X has shape \(4, 2\)"),
        (lambda m: m.update_many(np.zeros((4, 3)), np.zeros((3, 2))), r"Y has shape \(3, 2\)"),
        (
            lambda m: m.update_many(np.r_[np.zeros((3, 3)), [[0, 0, np.nan]]], np.zeros((4, 2))),
            "X contains NaN or inf",
        ),
        (
            lambda m: m.update_many(np.zeros((4, 3)), np.r_[np.zeros((3, 2)), [[-np.inf, 0]]]),
            "Y contains NaN or inf",
        ),
        (lambda m: m.predict([0.1, 0.2]), r"x has shape \(2,\), expected \(3,\)"),
        (lambda m: m.predict([np.nan, 0.2, 0.3]), "x contains NaN or inf"),
        (lambda m: m.predict_conf([[0.1, 0.2, 0.3]]), r"x has shape \(1, 3\)"),
        (lambda m: m.predict_batch(np.zeros(3)), r"X has shape \(3,\), expected \(n, 3\)"),
        (lambda m: m.predict_batch([[0, 0, 0], [0, np.inf, 0]]), "X contains NaN or inf"),
        (lambda m: m.predict_batch_conf(np.zeros((2, 4))), r"X has shape \(2, 4\)"),
        (lambda m: m.predict(np.zeros(3), cutoff=1.5), r"cutoff must be in \[0, 1\)"),
    ],
)
def test_bad_input_is_refused_and_changes_nothing(trained, call, message):
    model, _, _ = trained
    before = model.to_state()
    with pytest.raises(ValueError, match=message):
        call(model)
    assert_same_state(model.to_state(), before)


# ---- configuration -----------------------------------------------------------------------------


def test_defaults_are_the_reference_library_defaults():
    cfg = LWPRConfig(n_in=2)
    assert cfg.init_D == ((25.0, 0.0), (0.0, 25.0))
    assert cfg.init_alpha == ((50.0, 50.0), (50.0, 50.0))
    assert (cfg.w_gen, cfg.w_prune, cfg.meta, cfg.meta_rate, cfg.penalty) == (
        0.1, 1.0, False, 250.0, 1e-6,
    )  # fmt: skip
    assert (cfg.diag_only, cfg.update_D, cfg.kernel) == (True, True, "Gaussian")
    assert (cfg.init_lambda, cfg.final_lambda, cfg.tau_lambda) == (0.999, 0.99999, 0.9999)
    assert (cfg.init_S2, cfg.add_threshold, cfg.predict_cutoff) == (1e-10, 0.5, 0.001)
    assert cfg.norm_in == (1.0, 1.0) and cfg.norm_out == (1.0,)


def test_from_params_reads_every_params_json_entry():
    params = json.loads((BENCH / "params.json").read_text())
    for entry in params.values():
        cfg = LWPRConfig.from_params(entry)
        assert cfg.n_in == len(entry["norm_in"]) and cfg.n_out == len(entry["norm_out"])
        assert cfg.meta == bool(entry["meta"]) and cfg.init_D == tuple(map(tuple, entry["init_D"]))
        assert LWPRConfig.from_params(cfg.to_params()) == cfg
    with pytest.raises(ValueError, match="unknown LWPR parameter"):
        LWPRConfig.from_params({"n_in": 2, "w_gen_typo": 0.2})


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"n_in": 0}, "n_in must be a positive integer, got 0"),
        ({"n_in": 2, "n_out": 1.5}, "n_out must be a positive integer, got 1.5"),
        ({"n_in": 2, "w_gen": 1.2}, r"w_gen must be in \(0, 1\), got 1.2"),
        ({"n_in": 2, "w_prune": 0.05}, r"w_prune must be in \(w_gen, 1\], got 0.05"),
        ({"n_in": 2, "init_lambda": 1.5}, r"init_lambda must be in \(0, 1\], got 1.5"),
        ({"n_in": 2, "tau_lambda": -0.1}, r"tau_lambda must be in \[0, 1\], got -0.1"),
        ({"n_in": 2, "penalty": -1.0}, "penalty must be non-negative, got -1.0"),
        ({"n_in": 2, "meta_rate": 0.0}, "meta_rate must be positive, got 0.0"),
        ({"n_in": 2, "kernel": "Cauchy"}, "kernel must be 'Gaussian' or 'BiSquare', got 'Cauchy'"),
        ({"n_in": 2, "meta": 2}, "meta must be a bool, got 2"),
        (
            {"n_in": 2, "init_D": [[1.0, 2.0], [2.0, 1.0]], "diag_only": False},
            "init_D must be positive definite",
        ),
        ({"n_in": 2, "init_D": [[1.0, 0.1], [0.1, 1.0]]}, "init_D must be diagonal"),
        ({"n_in": 2, "init_D": [1.0, 2.0, 3.0]}, r"init_D must be a scalar, \(2,\) or \(2, 2\)"),
        ({"n_in": 2, "init_alpha": -1.0}, "init_alpha must be positive"),
        ({"n_in": 2, "norm_in": [1.0, 0.0]}, "norm_in must be positive and finite"),
        ({"n_in": 2, "w_gen": float("nan")}, "w_gen must be finite, got nan"),
    ],
)
def test_config_validation_messages(kwargs, message):
    with pytest.raises(ValueError, match=message):
        LWPRConfig(**kwargs)
