"""``clp bench lwpr``: LWPR accuracy and speed on the reference library's benchmark data.

Replays a data file exactly per the protocol of ``benchmarks/lwpr/README.md``: a model with
the configuration's parameters gets ``update(X_train[i], Y_train[i])`` for i in
``order.ravel()``, then predicts ``X_test``; nMSE = mean squared error / population variance
per output, averaged over outputs. Reported next to the reference C library's figures:

* update µs: total time of the replay / number of updates (``LWPR.update_many``, one
  compiled loop, as the reference's C loop), median over ``--repeats`` replays, after a
  warm-up that compiles (or loads) the numba kernels; the text output also gives the cost
  of the per-sample Python call ``LWPR.update``;
* predict µs: ``LWPR.predict`` of one test input, per query;
* batch µs: ``LWPR.predict_batch`` of 8 consecutive test inputs, per query;
  both medians over ``--repeats`` passes over the test set.
"""

from __future__ import annotations

import argparse
import fnmatch
import json
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

from clp.lwpr import LWPR, LWPRConfig
from server.paths import SOURCE_ROOT

BENCH_DIR = SOURCE_ROOT / "benchmarks" / "lwpr"
BATCH = 8


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--data", type=Path, help="data file (.npz); runs the configurations made for it"
    )
    parser.add_argument(
        "--params",
        type=Path,
        default=BENCH_DIR / "params.json",
        help="configurations to run (a source checkout's benchmarks/lwpr)",
    )
    parser.add_argument("--config", help="run only this configuration of the params file")
    parser.add_argument("--json", action="store_true", help="one JSON object per configuration")
    parser.add_argument(
        "--reference",
        type=Path,
        default=BENCH_DIR / "reference.json",
        help="the reference library's figures to compare with",
    )
    parser.add_argument("--repeats", type=int, default=5, help="timing repeats (median)")


def _data_file(params_dir: Path, pattern: str) -> Path:
    matches = sorted(params_dir.glob(pattern))
    if not matches:
        raise FileNotFoundError(f"no data file {pattern!r} in {params_dir}")
    return matches[0]


def _median_us(fn: Any, n_items: int, repeats: int) -> float:
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append((time.perf_counter() - t0) / n_items * 1e6)
    return float(np.median(times))


def _nmse(pred: np.ndarray, target: np.ndarray) -> np.ndarray:
    return ((pred - target) ** 2).mean(axis=0) / target.var(axis=0)


def measure(config: LWPRConfig, data: dict[str, np.ndarray], repeats: int) -> dict[str, Any]:
    """nMSE, receptive fields and timings of one configuration on one data file."""
    order = data["order"].ravel()
    X = np.ascontiguousarray(data["X_train"][order])
    Y = np.ascontiguousarray(data["Y_train"][order])
    X_test = np.ascontiguousarray(data["X_test"])
    Y_test = data["Y_test"]

    warm = LWPR(config)  # compiles or loads the kernels; not timed
    warm.update_many(X[:10], Y[:10])
    warm.update(X[0], Y[0])
    warm.predict(X_test[0])
    warm.predict_batch(X_test[:BATCH])

    models: list[LWPR] = []

    def replay() -> None:
        models.append(LWPR(config))
        models[-1].update_many(X, Y)

    update_us = _median_us(replay, len(order), repeats)
    model = models[0]

    def replay_calls() -> None:
        m = LWPR(config)
        for x, y in zip(X, Y, strict=True):
            m.update(x, y)
        models.append(m)

    call_us = _median_us(replay_calls, len(order), 1)
    if not np.array_equal(models[-1].predict_batch(X_test), model.predict_batch(X_test)):
        raise RuntimeError("update() and update_many() gave different models")

    nmse = _nmse(model.predict_batch(X_test), Y_test)

    def predict_each() -> None:
        for x in X_test:
            model.predict(x)

    n_batched = len(X_test) // BATCH * BATCH
    batches = [X_test[i : i + BATCH] for i in range(0, n_batched, BATCH)]

    def predict_batches() -> None:
        for batch in batches:
            model.predict_batch(batch)

    return {
        "nmse": float(nmse.mean()),
        "nmse_per_output": [float(v) for v in nmse],
        "receptive_fields": list(model.num_rfs),
        "update_us": update_us,
        "update_call_us": call_us,
        "predict_us": _median_us(predict_each, len(X_test), repeats),
        "predict_batch_us": _median_us(predict_batches, n_batched, repeats),
    }


def _fmt(value: float | None, digits: int) -> str:
    return "-" if value is None else f"{value:.{digits}f}"


def run(args: argparse.Namespace) -> int:
    params = json.loads(Path(args.params).read_text())
    reference = json.loads(Path(args.reference).read_text()).get("configs", {})
    names = list(params)
    if args.config is not None:
        if args.config not in params:
            raise ValueError(f"unknown configuration {args.config!r}; choose from {names}")
        names = [args.config]
    if args.data is not None:
        names = [n for n in names if fnmatch.fnmatch(args.data.name, params[n]["data"])]
        if not names:
            raise ValueError(f"no configuration in {args.params} is made for {args.data.name}")
    if args.repeats < 1:
        raise ValueError("--repeats must be at least 1")

    out = sys.stdout
    if not args.json:
        out.write(
            f"{'config':16} {'data':16} {'nMSE (ref)':15} {'per output':22} {'RFs (ref)':22} "
            f"{'update µs (ref)':15} {'update() µs':>11} {'predict µs (ref)':16} "
            f"{'batch8 µs/q':>11}\n"
        )
    for name in names:
        path = args.data or _data_file(Path(args.params).parent, params[name]["data"])
        with np.load(path, allow_pickle=False) as archive:
            data = {k: archive[k] for k in ("X_train", "Y_train", "order", "X_test", "Y_test")}
        result = measure(LWPRConfig.from_params(params[name]), data, args.repeats)
        ref = reference.get(name, {})
        if args.json:
            record = {"config": name} | {k: v for k, v in result.items() if k != "update_call_us"}
            record["reference"] = ref
            out.write(json.dumps(record) + "\n")
            continue
        ref_rfs = "/".join(str(v) for v in ref.get("receptive_fields_per_output", [])) or "-"
        rfs = "/".join(str(v) for v in result["receptive_fields"])
        per_output = " ".join(f"{v:.4f}" for v in result["nmse_per_output"])
        nmse = f"{result['nmse']:.4f} ({_fmt(ref.get('nmse'), 4)})"
        update = f"{result['update_us']:.2f} ({_fmt(ref.get('update_us'), 2)})"
        predict = f"{result['predict_us']:.2f} ({_fmt(ref.get('predict_us'), 2)})"
        out.write(
            f"{name:16} {path.name:16} {nmse:15} {per_output:22} {f'{rfs} ({ref_rfs})':22} "
            f"{update:15} {result['update_call_us']:11.2f} {predict:16} "
            f"{result['predict_batch_us']:11.2f}\n"
        )
        out.flush()
    return 0
