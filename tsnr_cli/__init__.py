"""tsnr: observer-embedded distributed Lyapunov MPC for tethered space net robots.

The Python API (see :mod:`tsnr_cli.api`): ``load_config``, ``load_study``, ``with_changes``,
``run`` and ``open_result``, ``TsnrError`` (what they raise, one line as ``tsnr`` prints it),
``ConfigError`` (the ``TsnrError`` of a bad config) and ``ConfigWarning`` (what they warn of
a doubtful one), imported on first use so that ``tsnr --help`` stays fast.
"""

from tsnr_cli.about import __version__

_API = ("load_config", "load_study", "with_changes", "run", "open_result", "TsnrError", "ConfigError",
        "ConfigWarning")
__all__ = ["__version__", *_API]


def __getattr__(name):
    if name in _API:
        from tsnr_cli import api

        return getattr(api, name)
    raise AttributeError(f"module 'tsnr_cli' has no attribute {name!r}")


def __dir__():
    """The public API among the module's names (``dir(tsnr_cli)``, tab completion), without importing it."""
    return sorted({*globals(), *__all__})
