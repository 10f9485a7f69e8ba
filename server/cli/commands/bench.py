"""``clp bench ...``: benchmarks whose figures go in BENCHMARKS.md.

Each benchmark is a module ``server.cli.bench.<name>`` with
``add_arguments(parser)`` and ``run(args) -> int``; a module is imported only
when its benchmark is chosen (``sim``, ``server`` and ``soak`` need the
``[game]`` extra).
"""

from __future__ import annotations

import argparse
import functools
import importlib
from typing import cast

from server.cli.commands import DeferredSubcommands

#: Benchmarks and their one-line help.
BENCHMARKS: dict[str, str] = {
    "train": "wall time to learn every action of the paper-protocol training split",
    "recognize": "per-sample cost of the incremental recognizer with 8 hypotheses",
    "lwpr": "LWPR accuracy and speed on the reference library's benchmark data",
    "sim": "real-time factor of the simulated iCub (MuJoCo + Pinocchio IK + CLP control)",
    "server": "game server: POST /api/recognize under 20 clients, 100-Hz loop late ticks",
    "soak": "game server: memory, threads and descriptors while clients come and go for minutes",
    "uploads": "game server: /api/health and memory while 8 clients post 1-MiB CSVs",
    "stalled": "game server: memory while a WebSocket client never reads, and after it leaves",
}


def register(sub: argparse._SubParsersAction) -> None:
    parser = sub.add_parser(
        "bench",
        help="run a benchmark (figures for BENCHMARKS.md)",
        description="Run one benchmark and print its figures (BENCHMARKS.md has the results).",
    )
    bench_sub = cast(
        DeferredSubcommands,
        parser.add_subparsers(
            dest="bench", metavar="BENCHMARK", required=True, action=DeferredSubcommands
        ),
    )
    for name, help_text in BENCHMARKS.items():
        bench_sub.add_parser(name, help=help_text, description=help_text)
        bench_sub.defer(name, functools.partial(_add_arguments, name))


def _add_arguments(name: str, parser: argparse.ArgumentParser) -> None:
    module = importlib.import_module(f"server.cli.bench.{name}")
    module.add_arguments(parser)
    parser.set_defaults(func=module.run)
