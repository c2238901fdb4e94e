"""The Python API: what ``tsnr run`` and ``tsnr show`` do, for scripts and notebooks.

    from tsnr_cli import load_config, with_changes, run, open_result
    cfg = load_config("configs/f3.yaml", {"simulation.duration_s": 20})
    res = open_result(run(cfg, "results/f3-20s.h5"))
    heavy = with_changes(cfg, {"net.spacecraft_mass_kg": 60})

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

from tsnr_cli.errors import ConfigError, ConfigWarning, TsnrError

if TYPE_CHECKING:
    from tsnr_cli.config.loading import RawConfig, RunSpec
    from tsnr_cli.config.schema import ExperimentConfig
    from tsnr_cli.io.results import Result

#: where a config that is no file's comes from, in the result's ``config_file``
PYTHON = "<python>"


@dataclasses.dataclass
class _Origin:
    """What the API knows of a config it made: run() records ``spec`` (the file, its texts and
    the overrides asked for) while the config's data are still ``data``."""

    ref: weakref.ref
    spec: RunSpec  # with config=None
    data: dict  # the config's data when it was made (config_data): a change in place shows
    raw: RawConfig | None  # its file as read (None: made in Python), which with_changes loads again
    asked: dict  # the overrides it was loaded with (dotted key -> value), which with_changes extends


#: id of a config load_config, load_study or with_changes made -> its origin; the entry goes
#: with the config
_ORIGIN: dict[int, _Origin] = {}


def _register(spec: RunSpec, raw: RawConfig | None, asked: dict) -> None:
    from tsnr_cli.config.loading import config_data

    cfg = spec.config
    _ORIGIN[id(cfg)] = _Origin(weakref.ref(cfg), dataclasses.replace(spec, config=None), config_data(cfg), raw,
                               dict(asked))
    weakref.finalize(cfg, _ORIGIN.pop, id(cfg), None)


def _origin(cfg) -> _Origin | None:
    origin = _ORIGIN.get(id(cfg))
    return origin if origin is not None and origin.ref() is cfg else None


def load_study(path: str | Path, overrides: dict[str, Any] | None = None) -> list[RunSpec]:
    """Every validated run a config file declares (``runs`` / ``zip`` / ``grid`` /
    ``monte_carlo``), ``overrides`` (dotted key -> value, like ``--set``) applied to each.
    A run's config is ``spec.config``; ``run(spec, path)`` runs it. Doubtful choices warn a
    :class:`ConfigWarning` each, as ``tsnr`` prints them."""
    specs, raw = _load_specs(path, overrides)
    _warn(specs)
    for spec in specs:
        _register(spec, raw, overrides or {})
    return specs


def load_config(path: str | Path, overrides: dict[str, Any] | None = None) -> ExperimentConfig:
    """The validated config of a single-run config file, ``overrides`` (dotted key ->
    value, like ``--set``) applied; raises ConfigError as the command line would report it,
    and warns a :class:`ConfigWarning` for each of its warnings.
    A file declaring several runs is refused: :func:`load_study` returns them all."""
    specs, raw = _load_specs(path, overrides)
    if len(specs) != 1:
        raise ConfigError(f"{path}: declares {len(specs)} runs; load_study() returns each of them")
    _warn(specs)
    _register(specs[0], raw, overrides or {})
    return specs[0].config


def _load_specs(path: str | Path, overrides: dict[str, Any] | None) -> tuple[list[RunSpec], RawConfig]:
    from tsnr_cli.config.loading import load_raw, load_study as _load

    if overrides is not None:  # a list of --set texts ran into a ValueError of dict()
        _require_changes(overrides, "overrides", "load_config('configs/f3.yaml', {'simulation.duration_s': 20})")
    raw = load_raw(path)
    return _load(path, overrides or {}, origin="overrides", raw=raw), raw


def _require_changes(value: Any, what: str, example: str) -> None:
    """Refuse anything but a mapping of dotted keys (``what``: the argument as messages name it)."""
    if not isinstance(value, dict) or not all(isinstance(k, str) for k in value):
        raise ConfigError(f"{what} must map dotted keys to values, got {value!r}; valid example: {example}")


def with_changes(cfg: ExperimentConfig, changes: dict[str, Any]) -> ExperimentConfig:
    """A new config: ``cfg`` with ``changes`` applied (dotted key -> value, as load_config's
    overrides and ``--set``: ``{"net.spacecraft_mass_kg": 60}``; list items by index), validated
    as load_config validates its overrides, with the same ConfigError messages and
    ConfigWarnings; ``cfg`` itself is left as it is. Of a config as load_config or load_study
    made it, the result is that file loaded with its overrides and these, and its run records
    them (as ``tsnr run FILE --set ...`` would); of any other, these changes of its fields,
    recorded as made in Python (``config_file`` ``<python>``)."""
    from tsnr_cli.config.loading import (
        STUDY_KEYS, RawConfig as _Raw, apply_overrides, config_data, set_where, validate,
    )
    from tsnr_cli.config.loading import load_study as _load

    from tsnr_cli.config.loading import RunSpec as _RunSpec

    if isinstance(cfg, _RunSpec):  # a run of load_study: its config (run() takes either)
        cfg = cfg.config
    call = "with_changes(cfg, {'simulation.duration_s': 20})"
    example = f"valid example: {call}"
    _require_changes(changes, "with_changes: changes", call)
    for key, value in changes.items():
        if key.split(".")[0] in STUDY_KEYS:
            raise ConfigError(f"{set_where('changes', key, value)}: {key.split('.')[0]} declares several runs, and with_changes "
                              f"changes the fields of one; {example} (a study belongs in a config file: load_study)")
    data = config_data(cfg)
    origin = _origin(cfg)
    if origin is not None and origin.raw is not None and data == origin.data:
        # the file loaded again, later keys after earlier ones (a key given again moves to the end)
        asked = {**{k: v for k, v in origin.asked.items() if k not in changes}, **changes}
        # each value named by the argument it came in: load_config's overrides, or these changes
        origins = {k: "changes" if k in changes else "overrides" for k in asked}
        spec, = _load(origin.spec.config_file, asked, origin=origins, raw=origin.raw, label=origin.spec.label)
        raw = origin.raw
    else:
        changed = apply_overrides(_Raw(data), changes, origin="changes")
        checked = validate(changed, PYTHON, name=cfg.name or "run")
        spec = _python_spec(checked, origin, changed.sources)
        raw, asked = None, {}
    _warn([spec])
    _register(spec, raw, asked)
    return spec.config


def _python_spec(checked: ExperimentConfig, origin: _Origin | None, sources: dict) -> RunSpec:
    """The spec of a config made in Python: ``<python>`` its file, no overrides, the texts of
    the files it was loaded from (if any) and its warnings at ``sources``."""
    from tsnr_cli.config.loading import RunSpec as _Spec, config_warnings

    return _Spec(checked.name, "", {}, checked, PYTHON, origin.spec.texts if origin else {},
                 config_warnings(checked, sources, PYTHON))


def _warn(specs: list[RunSpec], stacklevel: int = 3) -> None:
    """The warnings ``tsnr`` prints for ``specs`` (each distinct one once), as ConfigWarnings
    attributed to the line that called the API (``stacklevel``: 3 from load_config and load_study)."""
    from tsnr_cli.config.loading import distinct_warnings

    for note in distinct_warnings(specs):
        warnings.warn(note, ConfigWarning, stacklevel=stacklevel)


def run(cfg: ExperimentConfig | RunSpec, out_path: str | Path, force: bool = False) -> Path:
    """Run one experiment into the HDF5 file ``out_path`` (refused if it exists, unless
    ``force``) and return its path. ``out_path`` follows the rule of ``tsnr run -o``: a
    directory (existing, or a path without a suffix) gets the run's default file name
    ``NAME.h5``; a file must end in .h5 or .hdf5, and not lie under a file (refused with a
    ConfigError). ``cfg``: a config from :func:`load_config` or a spec from
    :func:`load_study`, as loaded or changed in Python (:func:`with_changes` is the validated
    way). It is validated as a file is, before any file is written (a change in place or by
    ``model_copy`` is checked by nothing else): a name that is no field, or a plain mapping
    where a section belongs, is refused as well.

    What the file records of where the config came from: its file, the file's texts and the
    overrides asked for while the config is as load_config, load_study or with_changes made
    it; once it was changed in Python otherwise, ``config_file`` ``<python>`` and no
    overrides (``config_sources`` keeps the texts of the files it was loaded from).
    ``config_resolved`` is always the config run."""
    from tsnr_cli.config.loading import RunSpec as _Spec
    from tsnr_cli.experiments.run import execute, output_path, refuse_existing

    spec = _checked_spec(cfg.config if isinstance(cfg, _Spec) else cfg)
    try:  # the rule of `tsnr run -o`, in the words of this function's arguments
        path = output_path(spec, out_path, option="out_path")
    except TsnrError as exc:
        raise ConfigError(str(exc), field="out_path") from None
    refuse_existing(path, force, python=True)
    _say_if_compiling()
    return execute(spec, path, force, python=True)


def _checked_spec(cfg: ExperimentConfig) -> RunSpec:
    """``cfg`` validated as a file is (the schema, then the scenario's checks; its warnings
    warned), as the spec its run records: the one it was loaded as while unchanged since."""
    from tsnr_cli.config.loading import RawConfig, config_data, validate

    data = config_data(cfg)
    checked = validate(RawConfig(data), PYTHON, name=cfg.name or "run")
    origin = _origin(cfg)
    if origin is not None and data == origin.data:  # as loaded: already validated, and warned of
        return dataclasses.replace(origin.spec, config=checked)
    spec = _python_spec(checked, origin, {})
    _warn([spec], stacklevel=4)  # _warn, _checked_spec, run, its caller
    return spec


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
