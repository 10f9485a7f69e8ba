"""The ``clp`` command line.

Each command family lives in its own module under ``server.commands`` and
exposes ``register(subparsers)``; this file only assembles them. Modules are
imported lazily by the command that needs them, so ``clp --help`` stays fast.
"""

from __future__ import annotations

import argparse
import importlib
import sys
from collections.abc import Sequence

#: Modules under ``server.commands`` that contribute subcommands, in help order.
COMMAND_MODULES: tuple[str, ...] = (
    "core",
    "data",
    "bench",
    "robot",
    "serve",
    "client",
    "report",
    "lasa",
)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="clp",
        description="Closed Loop Primitives: learn, recognize and generate reaching actions.",
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name in COMMAND_MODULES:
        module = importlib.import_module(f"server.commands.{name}")
        module.register(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        parser.print_help()
        return 0
    try:
        result = args.func(args)
    except (ValueError, FileNotFoundError) as exc:
        print(f"clp: error: {exc}", file=sys.stderr)
        return 2
    return int(result or 0)


if __name__ == "__main__":
    sys.exit(main())
