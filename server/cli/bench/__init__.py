"""The benchmarks of ``clp bench``, one module each (figures in BENCHMARKS.md)."""

from __future__ import annotations

import argparse

from server.paths import data_home, default_dataset


def add_data_arguments(parser: argparse.ArgumentParser, models: bool = True) -> None:
    """``--models`` and ``--dataset``, defaulting to those of ``clp serve``; ``--json``."""
    if models:
        parser.add_argument(
            "--models",
            default=str(data_home() / "models" / "paper-protocol"),
            metavar="MODEL_DIR",
            help="model set (trained from --dataset first if missing)",
        )
    parser.add_argument(
        "--dataset",
        default=str(default_dataset()),
        metavar="DATASET_DIR",
        help="data set (default: the packaged paper-protocol set)",
    )
    parser.add_argument("--json", action="store_true", help="print one JSON object")
