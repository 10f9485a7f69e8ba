"""Subcommands of the ``clp`` command line, one module per family."""
