"""``clp bench train``: wall time to learn every action of a data set's training split."""

from __future__ import annotations

import argparse
import json
import os
import time

from server.cli.bench import add_data_arguments


def add_arguments(parser: argparse.ArgumentParser) -> None:
    add_data_arguments(parser, models=False)
    parser.add_argument(
        "--workers", type=int, default=min(2, os.cpu_count() or 1), help="processes to use"
    )
    parser.add_argument("--seed", type=int, default=0, help="random seed of the training")


def run(args: argparse.Namespace) -> int:
    from clp.learning import TrainingConfig, train_model_set
    from clp.recordings import read_dataset

    dataset = read_dataset(args.dataset)
    # Warm the numba cache so compile time is not counted as training time.
    import numpy as np

    from clp.lwpr import LWPR, LWPRConfig

    warm = LWPR(LWPRConfig(n_in=2 * dataset.dims, n_out=dataset.dims))
    warm.update_many(np.zeros((2, 2 * dataset.dims)), np.zeros((2, dataset.dims)))
    t0 = time.perf_counter()
    model_set = train_model_set(dataset, TrainingConfig(), seed=args.seed, workers=args.workers)
    wall = time.perf_counter() - t0
    out = {
        "dataset": dataset.name,
        "train_recordings": len(dataset.train()),
        "workers": args.workers,
        "wall_s": round(wall, 2),
        "epochs": {a: model_set.models[a].epochs for a in model_set.actions},
        "receptive_fields": {
            a: list(model_set.models[a].forcing_model.num_rfs) for a in model_set.actions
        },
        "validation_nmse": {
            a: round(model_set.models[a].validation_nmse, 5) for a in model_set.actions
        },
    }
    if args.json:
        print(json.dumps(out))
    else:
        print(
            f"trained {len(model_set.actions)} actions on {out['train_recordings']} recordings "
            f"in {wall:.1f} s wall ({args.workers} workers)"
        )
        for a in model_set.actions:
            print(
                f"  {a}: {out['epochs'][a]} epochs, RFs {out['receptive_fields'][a]}, "
                f"val nMSE {out['validation_nmse'][a]}"
            )
    return 0
