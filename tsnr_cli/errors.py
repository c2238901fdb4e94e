"""Exceptions that the CLI turns into one-line messages with exit status 2."""


class TsnrError(Exception):
    """Base class of every error tsnr reports to a user without a traceback."""


class ConfigError(TsnrError, ValueError):
    """A configuration file or override is invalid; ``field``: the dotted config field at
    fault, when the code that found it knows (the loader then names its file and line)."""

    def __init__(self, message: str, field: str | None = None):
        super().__init__(message)
        self.field = field


class ResultFileError(TsnrError, ValueError):
    """A result file is missing, damaged or not written by tsnr."""


class SimulationError(TsnrError, RuntimeError):
    """A run could not continue (for example the state became non-finite)."""
