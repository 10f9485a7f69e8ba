"""Does each shortcut of clp._lwpr_kernels pay? Times the kernels with and without it.

Each variant is the kernels' source with one shortcut replaced by the generic code it
stands for (the same numbers, bit for bit: this script checks that), compiled into a
temporary directory. All variants then replay the benchmark protocol of
``benchmarks/lwpr/README.md`` in turns, so that they share the machine's load: per
repeat, the update cost (``LWPR.update_many`` over the training order) and the prediction
costs (``LWPR.predict_batch`` of the test set, and ``LWPR.predict`` of single queries).
Medians over the repeats, in µs per sample; the ratio is variant / kernels as they are.

    .venv/bin/python benchmarks/lwpr_fast_paths.py [--repeats 7]

Compiling the variants takes about a minute.
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import sys
import tempfile
import time
from pathlib import Path
from types import ModuleType

import numpy as np

import clp.lwpr
from clp import _lwpr_kernels
from clp.lwpr import LWPR, LWPRConfig

BENCH = Path(__file__).resolve().parent / "lwpr"

# name: [(code in clp/_lwpr_kernels.py, its generic replacement), ...]
VARIANTS = {
    "no skip of far RFs before exp()": [
        (
            """        q = _distance(h, d, k, diag)
        if q > q_far:
            scal[SCAL_W, d, k] = 0.0
            continue
""",
            """        q = _distance(h, d, k, diag)
""",
        ),
        (
            """                if q[m] > q_far:
                    continue
""",
            "",
        ),
    ],
    "predict: no transposed scan of diagonal metrics": [
        (
            """            if diag:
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
""",
            """            for m in range(n_trusted):
                q[m] = _distance(h, d, pc_index[d, m], diag)
""",
        ),
    ],
}


def build(name: str, patches: list[tuple[str, str]], directory: Path) -> ModuleType:
    source = Path(_lwpr_kernels.__file__).read_text()
    for old, new in patches:
        if source.count(old) != 1:
            raise SystemExit(f"{name}: the code to replace is not in clp/_lwpr_kernels.py")
        source = source.replace(old, new)
    module_name = f"_lwpr_variant_{len(list(directory.iterdir()))}"
    path = directory / f"{module_name}.py"
    path.write_text(source)
    spec = importlib.util.spec_from_file_location(module_name, path)
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    sys.modules[module_name] = module
    spec.loader.exec_module(module)
    return module


def replay(kernels: ModuleType, config: LWPRConfig, data: dict[str, np.ndarray]):
    """(update, batch predict, single predict) µs per sample, and the predictions."""
    clp.lwpr._k = kernels  # type: ignore[attr-defined]
    try:
        idx = data["order"].ravel()
        X, Y = data["X_train"][idx], data["Y_train"][idx]
        model = LWPR(config)
        t0 = time.perf_counter()
        model.update_many(X, Y)
        t1 = time.perf_counter()
        pred = model.predict_batch(data["X_test"])
        t2 = time.perf_counter()
        queries = data["X_test"][:200]
        single = [model.predict(x) for x in queries]
        t3 = time.perf_counter()
    finally:
        clp.lwpr._k = _lwpr_kernels  # type: ignore[attr-defined]
    times = np.array([(t1 - t0) / len(X), (t2 - t1) / len(pred), (t3 - t2) / len(queries)])
    return times * 1e6, np.r_[pred.ravel(), np.ravel(single)]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=7)
    parser.add_argument("--configs", nargs="+", default=["cross_matlab", "reach_default"])
    args = parser.parse_args()
    params = json.loads((BENCH / "params.json").read_text())
    with tempfile.TemporaryDirectory() as tmp:
        kernels = {"as they are": _lwpr_kernels}
        for name, patches in VARIANTS.items():
            kernels[name] = build(name, patches, Path(tmp))
        for config_name in args.configs:
            config = LWPRConfig.from_params(params[config_name])
            with np.load(sorted(BENCH.glob(params[config_name]["data"]))[0]) as f:
                data = {k: f[k] for k in ("X_train", "Y_train", "order", "X_test")}
            times: dict[str, list[np.ndarray]] = {name: [] for name in kernels}
            results = {}
            for repeat in range(args.repeats + 1):  # the first round compiles and warms up
                for name, module in kernels.items():
                    t, results[name] = replay(module, config, data)
                    if repeat > 0:
                        times[name].append(t)
            base = np.median(times["as they are"], axis=0)
            print(f"{config_name}: µs per sample, median of {args.repeats} (ratio to as they are)")
            print(f"  {'variant':50s} {'update':>15s} {'predict_batch':>15s} {'predict':>15s}")
            for name in kernels:
                same = np.array_equal(results[name], results["as they are"])
                med = np.median(times[name], axis=0)
                cells = " ".join(f"{m:7.2f} ({m / b:4.2f})" for m, b in zip(med, base, strict=True))
                print(f"  {name:50s} {cells}  {'same numbers' if same else 'NUMBERS DIFFER'}")


if __name__ == "__main__":
    main()
