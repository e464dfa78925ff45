"""Errors that the package raises for bad input; the CLI prints them without a traceback."""


class TwinError(Exception):
    """Base class of the package's own errors."""


class ConfigError(TwinError, ValueError):
    """A value given to the package (config, CLI option, command, data file) is not valid.

    The message names the value and the valid range or choices.
    """
