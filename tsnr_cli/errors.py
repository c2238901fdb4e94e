"""Exceptions that the CLI turns into one-line messages, never a traceback.

Exit statuses: 2 for bad input (the default, :attr:`TsnrError.exit_status`), 3 when a
result file cannot be written (:class:`ResultWriteError`: full disk, I/O error, permission
denied, read-only file system, the file removed mid-run, another writer holding it; and any
other file the system refuses to write, a report's too), 1
when some runs of several failed, 130 after an interrupt.
"""


class TsnrError(Exception):
    """Base class of every error tsnr reports to a user without a traceback."""

    exit_status = 2


class ConfigError(TsnrError, ValueError):
    """A configuration file or override is invalid; ``field``: the dotted config field at
    fault, when the code that found it knows (the loader then names its file and line)."""

    def __init__(self, message: str, field: str | None = None):
        super().__init__(message)
        self.field = field


class ConfigWarning(UserWarning):
    """A valid but doubtful config choice (the run goes on): what ``tsnr`` prints after
    ``tsnr: warning:``, which the Python API emits through :func:`warnings.warn` (shown once
    per calling line by Python's default filter; ``warnings.simplefilter("ignore",
    ConfigWarning)`` silences them)."""


class ResultFileError(TsnrError, ValueError):
    """A result file is missing, damaged or not written by tsnr."""


class AnalysisError(TsnrError, ValueError):
    """A metric asked of stored runs in a way that defines none (a window outside (0, 1])."""


class SimulationError(TsnrError, RuntimeError):
    """A run could not continue (for example the state became non-finite)."""


class ResultWriteError(TsnrError):
    """A result file cannot be written; what was flushed before stays readable."""

    exit_status = 3
