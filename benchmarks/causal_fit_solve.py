"""Does the unrolled solve of the causal fits pay? Times it against the generic Cholesky.

``clp.preprocess._solve_hankel`` solves the 2×2 and 3×3 normal equations of the causal
line and quadratic fits (two solves per observed sample) with the Cholesky factorisation
written out; ``_cholesky_solve`` is the generic loop it stands for (the same numbers, bit
for bit: ``tests/clp/test_preprocess.py``). Both solve the same 3×3 system a million
times per repeat, in turns; medians over the repeats. For scale, it also times
``causal_fits`` per sample on a 1000-sample trajectory (window 0.1 s at 100 Hz).

    .venv/bin/python benchmarks/causal_fit_solve.py [--repeats 15]
"""

from __future__ import annotations

import argparse
import time

import numpy as np
from numba import njit

from clp.preprocess import _cholesky_solve, _solve_hankel, causal_fits


@njit(cache=False)
def _loop(unrolled, moments, rhs, n, low, out, reps):  # pragma: no cover - compiled
    for _ in range(reps):
        if unrolled:
            _solve_hankel(moments, rhs, n, low, out)
        else:
            _cholesky_solve(moments, rhs, n, low, out)
    return out[0, 0]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=15, help="repeats (default 15)")
    args = parser.parse_args()
    n, reps = 3, 1_000_000
    u = -np.linspace(0.0, 1.0, 12)
    x = np.random.default_rng(0).normal(size=(12, 3))
    moments = np.array([np.sum(u**k) for k in range(2 * n - 1)])
    rhs = np.stack([np.sum(u[:, None] ** k * x, axis=0) for k in range(n)])
    low, out = np.empty((n, n)), np.empty((n, 3))
    for unrolled in (True, False):
        _loop(unrolled, moments, rhs, n, low, out, 10)
    times: dict[bool, list[float]] = {True: [], False: []}
    for _ in range(args.repeats):
        for unrolled in (True, False):
            start = time.perf_counter()
            _loop(unrolled, moments, rhs, n, low, out, reps)
            times[unrolled].append((time.perf_counter() - start) / reps * 1e9)
    fast, generic = np.median(times[True]), np.median(times[False])
    print(
        f"3x3 solve: unrolled {fast:.1f} ns, generic {generic:.1f} ns, ratio {generic / fast:.2f}"
    )
    ts = np.arange(1000) * 0.01
    xs = ts[:, None] + np.random.default_rng(1).normal(size=(1000, 3)) * 1e-3
    causal_fits(ts, xs, 0.1, 2, 1, 4, 0.075)
    per_sample = []
    for _ in range(args.repeats):
        start = time.perf_counter()
        causal_fits(ts, xs, 0.1, 2, 1, 4, 0.075)
        per_sample.append((time.perf_counter() - start) / len(ts) * 1e9)
    print(f"causal_fits: {np.median(per_sample):.0f} ns per sample (a 3x3 and a 2x2 solve each)")


if __name__ == "__main__":
    main()
