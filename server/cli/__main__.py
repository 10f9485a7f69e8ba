"""``python -m server.cli``: the ``clp`` command."""

from server.cli.command_line import entry_point

entry_point()
