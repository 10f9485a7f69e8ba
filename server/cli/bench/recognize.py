"""``clp bench recognize``: the recognizer's cost, the default (tempo bank) against the
paper's in the same run: per fed sample (the game loop) and per whole recording (a REST
request), alternating rounds."""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np

from server.cli.bench import add_data_arguments


def add_arguments(parser: argparse.ArgumentParser) -> None:
    add_data_arguments(parser)
    parser.add_argument("--recordings", type=int, default=40, help="test recordings to replay")
    parser.add_argument("--rounds", type=int, default=3, help="alternating rounds (default 3)")


def _feed_times(model_set, recs, config) -> list[float]:
    from clp.recognition import OnlineRecognizer

    out = []
    for rec in recs:
        objects = {o: rec.object_position(o) for o in model_set.objects}
        recognizer = OnlineRecognizer(model_set, objects, config)
        for t, x in zip(rec.t, rec.wrist, strict=True):
            t0 = time.perf_counter()
            recognizer.feed(t, x)
            out.append(time.perf_counter() - t0)
    return out


def _batch_times(model_set, recs, config) -> list[float]:
    from clp.recognition import recognize

    out = []
    for rec in recs:
        objects = {o: rec.object_position(o) for o in model_set.objects}
        t0 = time.perf_counter()
        recognize(model_set, rec.t, rec.wrist, objects, config)
        out.append(time.perf_counter() - t0)
    return out


def run(args: argparse.Namespace) -> int:
    from clp.model_io import load_model_set, model_set_exists
    from clp.recognition import OnlineRecognizer, RecognitionConfig
    from clp.recordings import read_dataset
    from server.cli.commands.core import train_with_progress

    if not model_set_exists(args.models):
        train_with_progress(str(Path(args.dataset)), args.models)
    model_set = load_model_set(args.models)
    recs = read_dataset(args.dataset).test()[: args.recordings]
    configs = {"default": RecognitionConfig(), "paper": RecognitionConfig.paper()}
    # Warm-up (numba caches load on first use), not timed.
    for config in configs.values():
        _feed_times(model_set, recs[:1], config)
        _batch_times(model_set, recs[:1], config)
    feed: dict[str, list[float]] = {k: [] for k in configs}
    batch: dict[str, list[float]] = {k: [] for k in configs}
    for _ in range(args.rounds):  # alternating, so that both see the same machine
        for name, config in configs.items():
            feed[name] += _feed_times(model_set, recs, config)
            batch[name] += _batch_times(model_set, recs, config)
    out: dict = {
        "hypotheses": len(
            OnlineRecognizer(
                model_set, {o: recs[0].object_position(o) for o in model_set.objects}
            ).hypotheses
        )
    }
    for name in configs:
        us = np.asarray(feed[name]) * 1e6
        ms = np.asarray(batch[name]) * 1e3
        out[name] = {
            "samples": int(us.size),
            "median_us": round(float(np.median(us)), 1),
            "p99_us": round(float(np.percentile(us, 99)), 1),
            "max_us": round(float(us.max()), 1),
            "mean_us": round(float(us.mean()), 1),
            "batch_median_ms": round(float(np.median(ms)), 3),
            "batch_mean_ms": round(float(np.mean(ms)), 3),
        }
    out["ratio_feed_mean"] = round(out["default"]["mean_us"] / out["paper"]["mean_us"], 3)
    out["ratio_batch_median"] = round(
        out["default"]["batch_median_ms"] / out["paper"]["batch_median_ms"], 3
    )
    if args.json:
        print(json.dumps(out))
    else:
        for name in configs:
            o = out[name]
            print(
                f"{name}: {out['hypotheses']} hypotheses, {o['samples']} samples fed: median "
                f"{o['median_us']} µs, p99 {o['p99_us']} µs, max {o['max_us']} µs per sample "
                f"(budget 1000 µs per 10-ms sample); a whole recording {o['batch_median_ms']} ms "
                "(median)"
            )
        print(
            f"default / paper: {out['ratio_feed_mean']}× per fed sample (mean), "
            f"{out['ratio_batch_median']}× per recording (median)"
        )
    return 0
