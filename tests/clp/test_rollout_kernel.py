"""Tests of clp._rollout_kernel: the compiled forcing term equals LWPR's prediction and the
activation support, bit for bit where the operations are the same, whatever the candidates."""

from __future__ import annotations

import math

import numpy as np
import pytest

from clp._rollout_kernel import REACH, Forcing, forcing_tables, gaussian_activation
from clp.learning import activation_support
from clp.lwpr import LWPR, LWPRConfig

SUPPORT = (0.02, 0.2)


def trained(n_in: int, n_out: int, seed: int, **config) -> LWPR:
    """An LWPR model of a smooth map, trained on a cloud around a curve (as demonstrations)."""
    rng = np.random.default_rng(seed)
    t = rng.uniform(0, 1, 1500)
    X = np.stack([np.cos(3 * t + k) * (1 + 0.3 * k) for k in range(n_in)], axis=1)
    X += 0.05 * rng.standard_normal(X.shape)
    Y = np.stack([np.sin(X @ rng.standard_normal(n_in)) for _ in range(n_out)], axis=1)
    model = LWPR(LWPRConfig(n_in=n_in, n_out=n_out, init_D=config.pop("init_D", 20.0), **config))
    for _ in range(3):
        model.update_many(X, Y)
    return model


def states(model: LWPR, n: int, seed: int, step: float) -> np.ndarray:
    """A random walk through the model's region (small steps with a few jumps)."""
    rng = np.random.default_rng(seed)
    centres = np.concatenate([lm.centre for lm in model.local_models()])
    norm = np.asarray(model.config.norm_in)
    z = centres[0] * norm
    out = []
    for k in range(n):
        z = z + step * rng.standard_normal(z.shape)
        if k % 37 == 0:
            z = centres[rng.integers(len(centres))] * norm + 0.2 * rng.standard_normal(z.shape)
        out.append(z)
    return np.array(out)


def reference(model: LWPR, Z: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    lo, hi = SUPPORT
    return model.predict_batch(Z), np.clip((activation_support(model)(Z) - lo) / (hi - lo), 0, 1)


CASES = {
    "6-D diagonal": dict(n_in=6, n_out=3),
    "4-D diagonal": dict(n_in=4, n_out=2),
    "6-D full metric": dict(n_in=6, n_out=3, diag_only=False),
    "bi-square": dict(n_in=6, n_out=3, kernel="BiSquare"),
}


@pytest.mark.parametrize("case", CASES)
def test_forcing_is_lwprs_prediction_and_the_activation_support(case):
    model = trained(**CASES[case], seed=1)
    forcing = Forcing(forcing_tables([model]), model.config.predict_cutoff, SUPPORT)
    Z = states(model, 400, seed=2, step=0.02)
    f, s = forcing(0, Z)
    f_ref, s_ref = reference(model, Z)
    # LWPR.predict's operations in its order, but for the exponential (within 1 ulp of
    # libm's): a weighted mean of the same values, equal to a few ulp
    np.testing.assert_allclose(f, f_ref, rtol=1e-13, atol=1e-15)
    assert 0 < np.count_nonzero(f) and 0 < np.count_nonzero(s)
    # the support's exponential is numpy's there (and its distance a different order for full
    # metrics), hence a rounding tolerance
    np.testing.assert_allclose(s, s_ref, rtol=1e-12, atol=1e-12)
    assert np.any((s > 0) & (s < 1)), "the walk should cross the support's ramp"


@pytest.mark.parametrize("case", CASES)
@pytest.mark.parametrize("reach", [REACH, 0.05, 3.0])
def test_candidates_change_nothing(case, reach):
    """Keeping candidates along a path gives exactly the full scan's results."""
    model = trained(**CASES[case], seed=3)
    tables = forcing_tables([model])
    forcing = Forcing(tables, model.config.predict_cutoff, SUPPORT, reach=reach)
    n_out = model.config.n_out
    for step in (0.003, 0.03, 0.3):
        Z = states(model, 300, seed=4, step=step)
        f_path, s_path = forcing(0, Z, path=True)
        path_scans = forcing.scans
        f_scan, s_scan = forcing(0, Z)
        np.testing.assert_array_equal(f_path, f_scan)
        np.testing.assert_array_equal(s_path, s_scan)
        assert forcing.scans == 300 * n_out
        if step == 0.003 and reach >= REACH:
            # the candidates were used, not rescanned (only after the walk's jumps and drifts)
            assert path_scans < 0.2 * 300 * n_out, path_scans


def test_a_slot_serves_only_the_model_that_made_its_candidates():
    a, b = trained(6, 3, seed=9), trained(6, 3, seed=10, init_D=40.0)
    forcing = Forcing(forcing_tables([a, b]), 0.001, SUPPORT)
    work = forcing.workspace(1)
    Z = states(a, 40, seed=11, step=0.003)
    forcing(0, Z, path=True, workspace=work)
    f, s = forcing(1, Z, path=True, workspace=work)  # the same slot, near the same anchor
    np.testing.assert_allclose(f, b.predict_batch(Z), rtol=1e-13, atol=1e-15)
    np.testing.assert_array_equal(f, forcing(1, Z)[0])


def test_mixed_metrics_and_no_cutoffs():
    diagonal, full = trained(6, 3, seed=12), trained(6, 3, seed=13, diag_only=False)
    tables = forcing_tables([diagonal, full])
    assert tables.metric.shape[2] == tables.scan.shape[4]
    for cutoff, support in ((0.001, SUPPORT), (0.0, (0.0, 0.2))):
        forcing = Forcing(tables, cutoff, support)
        for m, model in enumerate((diagonal, full)):
            Z = states(model, 200, seed=14, step=0.02)
            f, s = forcing(m, Z, path=True)
            np.testing.assert_allclose(f, model.predict_batch(Z, cutoff), rtol=1e-12, atol=1e-14)
            lo, hi = support
            s_ref = np.clip((activation_support(model)(Z) - lo) / (hi - lo), 0, 1)
            np.testing.assert_allclose(s, s_ref, rtol=1e-12, atol=1e-12)


def test_tables_hold_every_model_and_validate():
    a, b = trained(6, 3, seed=5), trained(6, 3, seed=6, init_D=40.0)
    tables = forcing_tables([a, b])
    assert [list(c) for c in tables.counts] == [list(a.num_rfs), list(b.num_rfs)]
    forcing = Forcing(tables, 0.001, SUPPORT)
    Z = states(b, 50, seed=7, step=0.05)
    np.testing.assert_allclose(forcing(1, Z)[0], b.predict_batch(Z), rtol=1e-13, atol=1e-15)
    with pytest.raises(ValueError, match="dimensions differ"):
        forcing_tables([a, trained(4, 2, seed=8)])
    with pytest.raises(ValueError, match="no models"):
        forcing_tables([])
    with pytest.raises(ValueError, match="model 2 does not exist"):
        forcing(2, Z)
    with pytest.raises(ValueError, match=r"Z has shape \(50, 5\)"):
        forcing(0, Z[:, :5])
    with pytest.raises(ValueError, match="cutoff"):
        Forcing(tables, 1.0, SUPPORT)
    with pytest.raises(ValueError, match="support_low"):
        Forcing(tables, 0.001, (0.3, 0.2))
    assert not tables.scan.flags.writeable


def test_the_vectorised_exponential_is_within_one_ulp_of_libms():
    q = np.concatenate(
        [
            np.linspace(0.0, 30.0, 200_001),  # the range used with the default cutoff
            np.linspace(30.0, 1416.0, 100_001),
            [0.0, 1e-300, 5e-324, 1415.999, 1416.0],
        ]
    )
    w = gaussian_activation(q)
    exact = np.array([math.exp(-0.5 * v) for v in q])
    ulp = np.abs(w - exact) / np.spacing(exact)
    assert ulp.max() <= 1.0
    assert w[200_001 + 100_001] == 1.0  # exp(0)
    # distances past 1416 (a cutoff below e^-708): libm's exp for every value, as a
    # polynomial with a subnormal 2^k would be wrong there
    tail = np.array([1416.0, 1417.0, 1480.0, 1489.0, 1600.0, np.inf, 0.5])
    np.testing.assert_array_equal(gaussian_activation(tail), [math.exp(-0.5 * v) for v in tail])


def test_tables_are_checked_before_their_addresses_are_used():
    tables = forcing_tables([trained(6, 3, seed=15)])
    with pytest.raises(ValueError, match=r"tables.kernel is int32"):
        Forcing(tables._replace(kernel=tables.kernel.astype(np.int32)), 0.001, SUPPORT)
    with pytest.raises(ValueError, match="capacity"):
        Forcing(tables._replace(counts=tables.counts + 10_000), 0.001, SUPPORT)
