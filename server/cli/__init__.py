"""The ``clp`` command line: the parser and its conventions (:mod:`server.cli.command_line`),
one module per command family (:mod:`server.cli.commands`) and the benchmarks of
``clp bench`` (:mod:`server.cli.bench`).

Nothing else in ``server`` imports this package: it is the outermost layer.
"""

from server.cli.command_line import EXTRAS, build_parser, entry_point, main, walk

__all__ = ["EXTRAS", "build_parser", "entry_point", "main", "walk"]
