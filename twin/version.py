"""The installed package's version (the CLI's ``--version``, the served twin's ``/data/imageversion``)."""

from __future__ import annotations


def installed_version() -> str:
    """The version the package metadata gives, or ``0+unknown`` in a source tree never installed."""
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version("twin")
    except PackageNotFoundError:  # run from a source tree that was never installed
        return "0+unknown"
