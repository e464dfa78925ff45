"""Subcommands of the ``twin`` CLI, one module each (see twin/cli.py)."""
