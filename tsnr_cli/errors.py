"""Exceptions that the CLI turns into one-line messages with exit status 2."""


class TsnrError(Exception):
    """Base class of every error tsnr reports to a user without a traceback."""


class ConfigError(TsnrError, ValueError):
    """A configuration file or override is invalid."""


class ResultFileError(TsnrError, ValueError):
    """A result file is missing, damaged or not written by tsnr."""


class SimulationError(TsnrError, RuntimeError):
    """A run could not continue (for example the state became non-finite)."""
