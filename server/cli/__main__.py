"""``python -m server.cli``: the ``clp`` command."""

from server.cli.main import entry_point

entry_point()
