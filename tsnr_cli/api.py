"""The Python API: what ``tsnr run`` and ``tsnr show`` do, for scripts and notebooks.

    from tsnr_cli import load_config, run, open_result
    cfg = load_config("configs/f3.yaml", {"simulation.duration_s": 20})
    res = open_result(run(cfg, "results/f3-20s.h5"))

The same validation, messages and result files as the command line: a bad config raises
:class:`~tsnr_cli.errors.ConfigError` with the message ``tsnr`` would print, a doubtful one
warns a :class:`~tsnr_cli.errors.ConfigWarning` with the text ``tsnr`` prints after
``tsnr: warning:``.
"""

from __future__ import annotations

import dataclasses
import sys
import warnings
import weakref
from pathlib import Path
from typing import TYPE_CHECKING, Any

from tsnr_cli.errors import ConfigError, ConfigWarning

if TYPE_CHECKING:
    from tsnr_cli.config.loading import RunSpec
    from tsnr_cli.config.schema import ExperimentConfig
    from tsnr_cli.io.results import Result

#: id of a loaded config -> (a weak reference to it, the spec it was loaded as), so that
#: run() records the file, its text and the overrides asked for; the entry goes with the config
_ORIGIN: dict[int, tuple] = {}


def load_study(path: str | Path, overrides: dict[str, Any] | None = None) -> list[RunSpec]:
    """Every validated run a config file declares (``runs`` / ``zip`` / ``grid`` /
    ``monte_carlo``), ``overrides`` (dotted key -> value, like ``--set``) applied to each.
    A run's config is ``spec.config``; ``run(spec, path)`` runs it. Doubtful choices warn a
    :class:`ConfigWarning` each, as ``tsnr`` prints them."""
    specs = _load_specs(path, overrides)
    _warn(specs)
    return specs


def load_config(path: str | Path, overrides: dict[str, Any] | None = None) -> ExperimentConfig:
    """The validated config of a single-run config file, ``overrides`` (dotted key ->
    value, like ``--set``) applied; raises ConfigError as the command line would report it,
    and warns a :class:`ConfigWarning` for each of its warnings.
    A file declaring several runs is refused: :func:`load_study` returns them all."""
    specs = _load_specs(path, overrides)
    if len(specs) != 1:
        raise ConfigError(f"{path}: declares {len(specs)} runs; load_study() returns each of them")
    _warn(specs)
    spec = specs[0]
    _ORIGIN[id(spec.config)] = (weakref.ref(spec.config), dataclasses.replace(spec, config=None))
    weakref.finalize(spec.config, _ORIGIN.pop, id(spec.config), None)
    return spec.config


def _load_specs(path: str | Path, overrides: dict[str, Any] | None) -> list[RunSpec]:
    from tsnr_cli.config.loading import load_study as _load

    return _load(path, overrides or {})


def _warn(specs: list[RunSpec]) -> None:
    """The warnings ``tsnr`` prints for ``specs`` (each distinct one once), as ConfigWarnings
    attributed to the line that called load_config or load_study."""
    from tsnr_cli.config.loading import distinct_warnings

    for note in distinct_warnings(specs):
        warnings.warn(note, ConfigWarning, stacklevel=3)  # _warn, load_*, its caller


def run(cfg: ExperimentConfig | RunSpec, out_path: str | Path, force: bool = False) -> Path:
    """Run one experiment into the HDF5 file ``out_path`` (refused if it exists, unless
    ``force``) and return its path. ``cfg``: a config from :func:`load_config`, one changed
    with ``cfg.model_copy(update=...)``, or a spec from :func:`load_study`."""
    from tsnr_cli.config.loading import RawConfig, validate
    from tsnr_cli.config.loading import RunSpec as _Spec
    from tsnr_cli.experiments.run import execute

    ref, meta = _ORIGIN.get(id(cfg), (lambda: None, None))
    if isinstance(cfg, _Spec):
        spec = cfg
    elif ref() is cfg:
        spec = dataclasses.replace(meta, config=cfg)
    else:  # built or changed in Python: model_copy does not validate, so check it as a file
        cfg = validate(RawConfig(cfg.model_dump(mode="json")), "<python>", name=cfg.name or "run")
        spec = _Spec(cfg.name, "", {}, cfg, "<python>", {})
    _say_if_compiling()
    return execute(spec, Path(out_path), force)


def _say_if_compiling() -> None:
    """Say on stderr that the run is about to compile the numba kernels, as ``tsnr run``'s
    progress bar does; otherwise a notebook waits 20-80 s without a word (an editable
    install, or a script started in the repository root, which imports the checkout)."""
    from tsnr_cli.kernel_compile import cache_status, first_compile_hint

    if cache_status()[0]:
        print(f"tsnr: {first_compile_hint()}", file=sys.stderr, flush=True)


def open_result(path: str | Path) -> Result:
    """A stored run: ``.config`` (the ExperimentConfig it used), ``.complete``, ``.attrs``
    (provenance) and every dataset as a numpy array by its name (``res["state"]``)."""
    from tsnr_cli.io.results import load_result

    return load_result(path)
