"""LWPR's compiled kernels against their plain numpy definition (clp._lwpr_reference).

Each update is compared from one shared state: the model's state before the sample goes to
the reference, the model takes the same sample, and the two new states and predictions must
agree. Starting every step from the same state keeps rounding from accumulating, so the
tolerance can be tight.

Tolerance: rtol 1e-10 (atol 1e-14 for values that should be zero). The two sides sum in
different orders (numpy's reductions and matrix products against the kernels' loops), and
the LOO-CV step divides by 1 − hat and by sums that cancel, so agreement is some hundred ulp
rather than one; the largest relative difference seen on these cases is 5e-12. A wrong term
of the algorithm shows up as 1e-3 or more. Confidence bounds are compared squared, within
the rounding of the sum they are the root of, which cancels where RFs have no CV error yet.
"""

from __future__ import annotations

import numpy as np
import pytest

from clp import _lwpr_reference as ref
from clp.lwpr import LWPR, LWPRConfig

RTOL, ATOL = 1e-10, 1e-14

# name: (config, what a stream of 300 samples must exercise besides creating RFs)
ADAPT = {"became trustworthy", "distance metric adapted"}
CASES = {
    # one input: a single PLS direction
    "1d": (LWPRConfig(n_in=1), ADAPT),
    "2d-meta": (
        LWPRConfig(n_in=2, init_D=10.0, meta=True, init_lambda=0.99),
        ADAPT | {"learning rate cut", "new RF from a template"},
    ),
    # full distance metric (the kernels' generic path), two outputs
    "3d-full-meta": (
        LWPRConfig(n_in=3, n_out=2, init_D=4.0, diag_only=False, meta=True, init_lambda=0.99),
        ADAPT | {"learning rate cut", "new RF from a template", "PLS direction added"},
    ),
    "3d-bisquare": (
        LWPRConfig(n_in=3, init_D=4.0, kernel="BiSquare", init_lambda=0.95),
        ADAPT | {"new RF from a template", "PLS direction added"},
    ),
    # the size of a CLP forcing term (z = [x, ẋ] in 3-D), as the rollout kernel uses it
    "6d-two-outputs": (
        LWPRConfig(n_in=6, n_out=2, init_D=2.0, norm_out=[2.0, 0.5], init_lambda=0.95),
        ADAPT | {"learning rate cut", "new RF from a template", "PLS direction added"},
    ),
    "4d-full-fixed-D": (
        LWPRConfig(n_in=4, init_D=3.0, diag_only=False, update_D=False, init_lambda=0.99),
        {"became trustworthy", "PLS direction added"},
    ),
    # wide RFs, created and pruned often
    "2d-pruning": (
        LWPRConfig(n_in=2, init_D=2.0, w_gen=0.4, w_prune=0.5, init_lambda=0.99),
        ADAPT | {"new RF from a template", "pruned"},
    ),
}
CONFIGS = {name: cfg for name, (cfg, _) in CASES.items()}


def assert_agree(actual, expected, what: str) -> None:
    np.testing.assert_allclose(actual, expected, rtol=RTOL, atol=ATOL, err_msg=what)


def assert_same_model(state: dict, expected: dict) -> None:
    """Equal model statistics and RFs (the slots past num_rfs are scratch and not compared)."""
    for key in ("model.num_rfs", "model.n_pruned", "model.n_data"):
        np.testing.assert_array_equal(state[key], expected[key], err_msg=key)
    assert_agree(state["model.mean_x"], expected["model.mean_x"], "model.mean_x")
    assert_agree(state["model.var_x"], expected["model.var_x"], "model.var_x")
    for key in (key for key in expected if key.startswith("rf.")):
        for d, num in enumerate(expected["model.num_rfs"]):
            what = f"output {d}, {key}"
            if expected[key].dtype == np.int64:
                np.testing.assert_array_equal(state[key][d, :num], expected[key][d, :num], what)
            else:
                assert_agree(state[key][d, :num], expected[key][d, :num], what)


def stream(cfg: LWPRConfig, n: int, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    X = rng.uniform(-1.0, 1.0, (n, cfg.n_in))
    Y = np.stack(
        [np.sin((2 + d) * X[:, 0]) * X[:, -1] + 0.5 * X.sum(1) for d in range(cfg.n_out)], axis=1
    )
    return X, Y + 0.05 * rng.normal(size=Y.shape)


def step_both(model: LWPR, x: np.ndarray, y: np.ndarray) -> tuple[dict, dict]:
    """One update by the kernels (model, in place) and by the reference; the states before/after."""
    before = model.to_state()
    expected, y_expected = ref.update(before, x, y)
    assert_agree(model.update(x, y), y_expected, "prediction made by the update")
    after = model.to_state()
    assert_same_model(after, expected)
    return before, after


def events(before: dict, after: dict) -> set[str]:
    """What happened in one update, to check that a stream exercises the kernels' branches."""
    out = set()
    num_before, num_after = before["model.num_rfs"], after["model.num_rfs"]
    for d in range(len(num_before)):
        old, new = (ref.receptive_fields(s)[d] for s in (before, after))
        if num_after[d] > num_before[d]:
            # a template's β0 is copied (after its own update), a fresh β0 is y
            copied = any(rf["beta0"] == new[-1]["beta0"] for rf in new[:-1])
            out.add("new RF from a template" if copied else "new RF from the initial values")
        if after["model.n_pruned"][d] > before["model.n_pruned"][d]:
            out.add("pruned")
        for rf_old, rf_new in zip(old, new, strict=False):
            if rf_new["n_reg"] > rf_old["n_reg"]:
                out.add("PLS direction added")
            if rf_new["trustworthy"] and not rf_old["trustworthy"]:
                out.add("became trustworthy")
            if not np.array_equal(rf_new["M"], rf_old["M"]):
                out.add("distance metric adapted")
            if np.any(rf_new["alpha"] < rf_old["alpha"]):
                out.add("learning rate cut")
    return out


@pytest.mark.parametrize("name", CASES)
def test_updates_equal_the_reference(name):
    cfg, expected = CASES[name]
    X, Y = stream(cfg, 300)
    model = LWPR(cfg)
    seen: set[str] = set()
    for i in range(len(X)):
        seen |= events(*step_both(model, X[i], Y[i]))
    assert expected | {"new RF from the initial values"} <= seen, seen


@pytest.mark.parametrize("x0", [0.0, 0.015])  # the narrow RF is the most / second most active
def test_pruning_the_narrower_of_two_rfs_equals_the_reference(x0):
    model = LWPR(LWPRConfig(n_in=2, init_D=25.0, w_prune=0.5))
    model.update([-0.5, 0.0], [1.0])
    model.update([0.5, 0.0], [2.0])
    state = model.to_state()
    state["rf.c"][0, :2] = [[0.0, 0.0], [0.02, 0.0]]
    state["rf.D"][0, 0] *= 2.0
    model = LWPR.from_state(state)
    before, after = step_both(model, np.array([x0, 0.0]), np.array([1.5]))
    assert events(before, after) == {"pruned"}


@pytest.fixture(scope="module", params=list(CONFIGS))
def trained(request) -> tuple[LWPR, np.ndarray]:
    cfg = CONFIGS[request.param]
    X, Y = stream(cfg, 400, seed=1)
    model = LWPR(cfg)
    model.update_many(X, Y)
    queries = np.random.default_rng(2).uniform(-1.5, 1.5, (60, cfg.n_in))
    return model, np.r_[queries, np.full((1, cfg.n_in), 40.0)]  # the last one far from all


@pytest.mark.parametrize("cutoff", [0.0, 0.001, 0.3])
def test_predictions_and_confidence_equal_the_reference(trained, cutoff):
    model, queries = trained
    state = model.to_state()
    y, conf = model.predict_batch_conf(queries, cutoff=cutoff)
    norm_out = np.array(model.config.norm_out)
    for i, x in enumerate(queries):
        y_expected, conf_expected = ref.predict(state, x, cutoff)
        assert_agree(y[i], y_expected, f"prediction at query {i}")
        # conf² = |Σwσ² + Σwŷ² − (Σwŷ) ŷ| / (Σw)² cancels to rounding noise where the
        # spread Σwσ² is 0 (RFs too young for CV errors): compare conf² within that noise
        noise = np.array(
            [w @ (y_k * y_k) / w.sum() ** 2 if len(w) else 0.0
             for w, y_k, _ in ref.local_predictions(state, x, cutoff)]
        )  # fmt: skip
        atol = 1e-13 * noise * norm_out**2
        error = np.abs(conf[i] ** 2 - conf_expected**2)
        assert np.all(error <= atol + RTOL * conf_expected**2), (i, conf[i], conf_expected)
    np.testing.assert_array_equal(y[-1], 0.0)
    np.testing.assert_array_equal(conf[-1], 1e20 * np.array(model.config.norm_out))


def test_local_slopes_equal_the_forward_pls_fold(trained):
    model, _ = trained
    for local, slope in zip(model.local_models(), ref.local_slopes(model.to_state()), strict=True):
        assert len(local.slope) > 0
        assert_agree(local.slope, slope, "slope")


@pytest.mark.parametrize("update_D", [True, False])
def test_diagonal_path_equals_the_generic_path(update_D):
    # a diag_only model whose state is marked full runs the kernels' generic (full-matrix)
    # distance; with D fixed both must train and predict alike, up to rounding
    cfg = LWPRConfig(n_in=6, n_out=2, init_D=2.0, update_D=update_D)
    X, Y = stream(cfg, 400, seed=3)
    diagonal = LWPR(cfg)
    diagonal.update_many(X[:200], Y[:200])
    state = diagonal.to_state()
    state["config.flags"][3] = 0  # diag_only
    generic = LWPR.from_state(state)
    assert not generic.config.diag_only
    queries = np.random.default_rng(4).uniform(-1.2, 1.2, (100, cfg.n_in))
    pairs = zip(
        generic.predict_batch_conf(queries), diagonal.predict_batch_conf(queries), strict=True
    )
    for a, b in pairs:
        assert_agree(a, b, "prediction or confidence")
    if not update_D:
        assert_agree(
            generic.update_many(X[200:], Y[200:]), diagonal.update_many(X[200:], Y[200:]), "ŷ"
        )
        expected = diagonal.to_state()
        expected["config.flags"][3] = 0
        assert_same_model(generic.to_state(), expected)
