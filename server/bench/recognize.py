"""``clp bench recognize``: per-sample cost of the incremental recognizer (8 hypotheses)."""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np

from server.bench import add_data_arguments


def add_arguments(parser: argparse.ArgumentParser) -> None:
    add_data_arguments(parser)
    parser.add_argument("--recordings", type=int, default=40, help="test recordings to replay")


def run(args: argparse.Namespace) -> int:
    from clp.model_io import load_model_set, model_set_exists
    from clp.recognition import OnlineRecognizer
    from clp.recordings import read_dataset
    from server.commands.core import train_with_progress

    if not model_set_exists(args.models):
        train_with_progress(str(Path(args.dataset)), args.models)
    model_set = load_model_set(args.models)
    recs = read_dataset(args.dataset).test()[: args.recordings]
    # Warm-up (numba caches load on first use), not timed.
    warm = recs[0]
    recognizer = OnlineRecognizer(
        model_set, {o: warm.object_position(o) for o in model_set.objects}
    )
    for t, x in zip(warm.t, warm.wrist, strict=True):
        recognizer.feed(t, x)
    per_sample = []
    for rec in recs:
        objects = {o: rec.object_position(o) for o in model_set.objects}
        recognizer = OnlineRecognizer(model_set, objects)
        for t, x in zip(rec.t, rec.wrist, strict=True):
            t0 = time.perf_counter()
            recognizer.feed(t, x)
            per_sample.append(time.perf_counter() - t0)
    us = np.asarray(per_sample) * 1e6
    out = {
        "hypotheses": len(recognizer.hypotheses),
        "samples": int(us.size),
        "median_us": round(float(np.median(us)), 1),
        "p99_us": round(float(np.percentile(us, 99)), 1),
        "max_us": round(float(us.max()), 1),
        "mean_us": round(float(us.mean()), 1),
    }
    if args.json:
        print(json.dumps(out))
    else:
        print(
            f"{out['hypotheses']} hypotheses, {out['samples']} samples: median "
            f"{out['median_us']} µs, p99 {out['p99_us']} µs, max {out['max_us']} µs per sample "
            "(budget 1000 µs per 10-ms sample)"
        )
    return 0
