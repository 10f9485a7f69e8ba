"""Subcommands of the ``clp`` command line, one module per family.

Each module exposes ``register(subparsers)`` and imports only the standard
library at module level (handlers import what they need), so that building
the parser, and so ``clp --help``, stays fast.
"""

from __future__ import annotations

import argparse
from collections.abc import Callable, Sequence
from typing import Any

#: Adds a subcommand's options (and its ``func``) to its parser.
Loader = Callable[[argparse.ArgumentParser], None]


class DeferredSubcommands(argparse._SubParsersAction):
    """Subcommands whose options are added only once one is chosen (or its help asked).

    For subcommands whose option definitions live in modules that are slow to
    import (``clp bench server`` imports httpx and uvloop): ``clp bench --help``
    lists them without importing any.
    """

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self._loaders: dict[str, Loader] = {}

    def defer(self, name: str, loader: Loader) -> None:
        """Call ``loader(parser of name)`` before ``name`` parses its arguments."""
        self._loaders[name] = loader

    def load(self, name: str) -> None:
        """Add the options of ``name`` now, if not done yet."""
        loader = self._loaders.pop(name, None)
        if loader is not None:
            loader(self.choices[name])

    def load_all(self) -> None:
        """Add every subcommand's options (to walk the whole parser)."""
        for name in list(self._loaders):
            self.load(name)

    def __call__(
        self,
        parser: argparse.ArgumentParser,
        namespace: argparse.Namespace,
        values: str | Sequence[Any] | None,
        option_string: str | None = None,
    ) -> None:
        if values and isinstance(values, Sequence) and values[0] in self._loaders:
            self.load(str(values[0]))
        super().__call__(parser, namespace, values, option_string)
