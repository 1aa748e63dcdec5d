"""Subcommands of the ``alpha5`` command: one module each, with ``add_arguments`` and ``run``."""
