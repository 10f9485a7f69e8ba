"""``clp report``: the paper's experiments (§IV–VI) against the baselines, as one report.

``clp report MODEL_DIR DATASET_DIR --out DIR [--workers 2] [--quick]`` writes
``REPORT.md``, ``report.json`` and the figures of :mod:`clp.report` to DIR.
"""

from __future__ import annotations

import argparse
import logging
import os
import shlex
import sys
import time

logger = logging.getLogger(__name__)


def register(sub: argparse._SubParsersAction) -> None:
    """Add ``report`` to the ``clp`` command line."""
    p = sub.add_parser(
        "report",
        help="reproduce the paper's figures 3–8 with the DMP and DTW baselines",
        description=(
            "Recognition, occlusion, threshold and speed sweeps on a data set's test split "
            "for CLPs and the DMP/DTW baselines; writes REPORT.md, report.json and PNGs."
        ),
    )
    p.add_argument("models", metavar="MODEL_DIR", help="a model set written by clp train")
    p.add_argument("dataset", metavar="DATASET_DIR", help="data set whose test split is used")
    p.add_argument("--out", required=True, metavar="DIR", help="folder to write the report to")
    p.add_argument(
        "--workers", type=int, default=min(2, os.cpu_count() or 1), help="processes to use"
    )
    p.add_argument(
        "--quick", action="store_true", help="coarse grids on a quarter of the test split"
    )
    p.add_argument(
        "--baseline-stride",
        type=int,
        metavar="N",
        help="run the baselines on every N-th test recording (default 2; --quick: 1)",
    )
    p.add_argument("--no-baselines", action="store_true", help="CLP only")
    p.add_argument(
        "--observe-rest",
        action="store_true",
        help="observe the rest after each movement too (a decision after its end is late); "
        "by default every observation ends where its movement ends, as in the paper",
    )
    p.set_defaults(func=cmd_report)


def cmd_report(args: argparse.Namespace) -> int:
    from dataclasses import replace

    import matplotlib  # noqa: F401  (the figures need it: fail now, not after the sweeps)
    from tqdm import tqdm

    from clp.model_io import load_model_set
    from clp.recordings import read_dataset
    from clp.report import ReportConfig, write_report

    t0 = time.perf_counter()
    model_set = load_model_set(args.models)
    dataset = read_dataset(args.dataset)
    config = ReportConfig.quick() if args.quick else ReportConfig()
    if args.baseline_stride is not None:
        config = replace(config, baseline_stride=args.baseline_stride)
    if args.no_baselines:
        config = replace(config, baselines=False)
    if args.observe_rest:
        config = replace(config, observe_rest=True)
    bar = tqdm(
        desc="report",
        unit="trace",
        file=sys.stderr,
        mininterval=1.0,
        disable=not logger.isEnabledFor(logging.INFO),
    )

    def progress(n: int, total: int) -> None:
        bar.total = total
        bar.update(n)

    command = " ".join(
        ["clp", "report", shlex.quote(args.models), shlex.quote(args.dataset), "--out"]
        + [shlex.quote(args.out)]
        + (["--quick"] if args.quick else [])
        + ([f"--baseline-stride {args.baseline_stride}"] if args.baseline_stride else [])
        + (["--no-baselines"] if args.no_baselines else [])
        + (["--observe-rest"] if args.observe_rest else [])
    )
    try:
        rep = write_report(
            model_set, dataset, args.out, config, args.workers, progress, command=command
        )
    finally:
        bar.close()
    clp = rep["clp"]
    print(
        f"CLP: success {clp['success_rate']:.3f}, late {clp['late']}, undecided "
        f"{clp['undecided']}, mean decision "
        f"fraction {clp['mean_decision_fraction']:.3f} (n = {rep['n_test']})"
    )
    logger.info("wrote %s/REPORT.md in %.0f s", args.out, time.perf_counter() - t0)
    return 0
