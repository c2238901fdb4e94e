"""What tells stored runs apart: config diffs, labels, the baseline run, provenance.

A comparison labels each run by the resolved-config values that differ between the runs
("variant=dmpc, delay=2"), found by flattening the stored ``config_resolved`` YAML into
dotted keys and keeping the keys whose values are not all equal.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Sequence

from tsnr_cli.errors import TsnrError
from tsnr_cli.io.results import Result


class ReportError(TsnrError, ValueError):
    """A report was asked for something the stored runs cannot give (bad baseline, no runs)."""

#: Keys that never distinguish runs (free text and where the output went).
IGNORED_KEYS = ("name", "description")
IGNORED_PREFIXES = ("output.",)

#: Short names of the keys a study usually varies, in the order labels list them.
SHORT_NAMES = {
    "controller.variant": "variant",
    "disturbance.kind": "disturbance",
    "simulation.plant": "plant",
    "communication.delay_steps": "delay",
    "observer.a_psi": "a_psi",
    "communication.drop_probability": "drop",
    "simulation.seed": "seed",
    "reference.name": "reference",
    "controller.contraction": "contraction",
    "controller.embedding": "embedding",
    "safety.tightening": "tightening",
}


def flatten_config(cfg: dict, prefix: str = "") -> dict[str, Any]:
    """Flatten nested mappings to ``{"a.b.c": value}``; lists stay values.

    Parameters
    ----------
    cfg : dict
        A resolved config (``Result.config_dict``).
    prefix : str
        Prefix of the keys (used by the recursion).

    Returns
    -------
    dict
        Dotted key to leaf value.
    """
    out: dict[str, Any] = {}
    for key, value in cfg.items():
        dotted = f"{prefix}{key}"
        if isinstance(value, dict) and value:
            out.update(flatten_config(value, dotted + "."))
        else:
            out[dotted] = value
    return out


def _ignored(key: str) -> bool:
    return key in IGNORED_KEYS or key.startswith(IGNORED_PREFIXES)


_MISSING = object()


def config_differences(configs: Sequence[dict]) -> list[str]:
    """Dotted keys whose values differ between ``configs`` (well-known keys first).

    Parameters
    ----------
    configs : sequence of dict
        Resolved configs of the runs.

    Returns
    -------
    list of str
        The differing keys: those of :data:`SHORT_NAMES` in its order, then the others in
        the order they first appear. Free-text keys (``name``, ``description``) and
        ``output.*`` are ignored.
    """
    flats = [flatten_config(c) for c in configs]
    keys: list[str] = []
    for flat in flats:
        keys.extend(k for k in flat if k not in keys)
    differing = []
    for key in keys:
        if _ignored(key):
            continue
        values = [json.dumps(f.get(key, "<absent>"), sort_keys=True, default=str) for f in flats]
        if len(set(values)) > 1:
            differing.append(key)
    known = [k for k in SHORT_NAMES if k in differing]
    return known + [k for k in differing if k not in SHORT_NAMES]


def short_name(key: str, keys: Sequence[str]) -> str:
    """Name of ``key`` in a label: its short name, its last part if unique, else the key."""
    if key in SHORT_NAMES:
        return SHORT_NAMES[key]
    leaf = key.rsplit(".", 1)[-1]
    leaves = [k.rsplit(".", 1)[-1] for k in keys]
    return leaf if leaves.count(leaf) == 1 and leaf not in SHORT_NAMES.values() else key


def format_value(value: Any) -> str:
    """Compact text of a config value for a label."""
    if value is _MISSING:
        return "-"
    if isinstance(value, bool) or value is None:
        return str(value).lower() if value is not None else "null"
    if isinstance(value, float):
        return f"{value:g}"
    if isinstance(value, (list, tuple)):
        return json.dumps(value, separators=(",", ":"), default=str)
    return str(value)


def run_name(res: Result) -> str:
    """The stored run name, or the file stem when there is none."""
    return str(res.attrs.get("name") or Path(res.path).stem)


def run_labels(results: Sequence[Result], max_keys: int = 3) -> list[str]:
    """Labels of runs from what differs between their stored configs.

    Parameters
    ----------
    results : sequence of Result
        The runs.
    max_keys : int
        At most this many differing keys are spelt out in a label; the number of the
        others is appended as ``(+n)``.

    Returns
    -------
    list of str
        One label per run, e.g. ``"variant=dmpc, delay=2"``. A single run, or runs whose
        configs are identical, are labelled by run name (the file stem when names repeat).
        Labels are made unique by appending the file stem.
    """
    results = list(results)
    if len(results) <= 1:
        return [run_name(r) for r in results]
    keys = config_differences([r.config_dict for r in results])
    if not keys:
        names = [run_name(r) for r in results]
        labels = names if len(set(names)) == len(names) else [Path(r.path).stem for r in results]
    else:
        flats = [flatten_config(r.config_dict) for r in results]
        shown = keys[:max_keys]
        # a list field that differs in a few items is labelled by those items (a Monte Carlo
        # draw of one initial coordinate spelt out all twelve, crowding every legend)
        items = {k: _differing_items([f.get(k, _MISSING) for f in flats]) for k in shown}
        labels = []
        for flat in flats:
            parts = []
            for k in shown:
                if items[k]:
                    parts += [f"{short_name(k, keys)}.{'.'.join(map(str, at))}={format_value(_item(flat[k], at))}"
                              for at in items[k]]
                else:
                    parts.append(f"{short_name(k, keys)}={format_value(flat.get(k, _MISSING))}")
            label = ", ".join(parts)
            if len(keys) > max_keys:
                label += f" (+{len(keys) - max_keys})"
            labels.append(label)
    seen: dict[str, int] = {}
    for lab in labels:
        seen[lab] = seen.get(lab, 0) + 1
    # a repeated label gets its file's stem, or its folder and stem when stems repeat too
    stems = [Path(r.path).stem for r in results]
    tags = stems if len(set(stems)) == len(stems) else [f"{Path(r.path).parent.name}/{Path(r.path).stem}" for r in results]
    return [f"{lab} [{tag}]" if seen[lab] > 1 else lab for lab, tag in zip(labels, tags)]


def _item(value, at: tuple):
    for i in at:
        value = value[i]
    return value


def _differing_items(values: list, most: int = 2) -> list[tuple]:
    """The index paths at which lists of one nested shape differ, when there are at most
    ``most`` of them (else [], and the whole value labels the run)."""
    def leaves(v, at=()):
        if isinstance(v, (list, tuple)):
            return [leaf for i, x in enumerate(v) for leaf in leaves(x, at + (i,))]
        return [(at, v)]

    if not all(isinstance(v, (list, tuple)) for v in values):
        return []
    flat = [leaves(v) for v in values]
    if len({tuple(at for at, _ in f) for f in flat}) != 1:   # shapes differ
        return []
    differ = [at for n, (at, _) in enumerate(flat[0]) if len({json.dumps(f[n][1], default=str) for f in flat}) > 1]
    return differ if 0 < len(differ) <= most else []


def difference_rows(results: Sequence[Result]) -> tuple[list[str], list[list[str]]]:
    """Every differing config key and each run's value of it.

    Returns
    -------
    keys : list of str
        The dotted keys of :func:`config_differences`.
    rows : list of list of str
        Per run, the formatted value of each key.
    """
    keys = config_differences([r.config_dict for r in results])
    flats = [flatten_config(r.config_dict) for r in results]
    return keys, [[format_value(f.get(k, _MISSING)) for k in keys] for f in flats]


def resolve_baseline(baseline: str | None, results: Sequence[Result], labels: Sequence[str]) -> int:
    """Index of the baseline run: a label, a run name, a file name, stem or path; default 0.

    Raises
    ------
    ReportError
        When ``baseline`` names none of the runs (the message lists the valid names).
    """
    if baseline is None:
        return 0
    choices = "; ".join(f"{lab!r} ({Path(r.path).name})" for r, lab in zip(results, labels))
    # a path names one file; otherwise every run a name fits (a run name shared by several
    # picked the first of them without a word)
    found = [i for i, res in enumerate(results) if Path(baseline).resolve() == Path(res.path).resolve()]
    found = found or [i for i, (res, lab) in enumerate(zip(results, labels))
                      if baseline in (lab, run_name(res), Path(res.path).name, Path(res.path).stem, str(res.path))]
    if len(found) > 1:
        raise ReportError(f"baseline {baseline!r} names {len(found)} of the runs; give a label or file name that "
                          f"names one: {choices}")
    if found:
        return found[0]
    raise ReportError(f"baseline {baseline!r} is none of the runs; give a label or file name: {choices}")


def stopped_after(res: Result) -> str:
    """How a run that did not complete ended, as the report's tables say it: its status and
    the steps it stored (``killed while running after 276 steps``)."""
    return f"{res.attrs.get('status', 'unknown')} after {res.n_steps} steps"


@dataclass(frozen=True)
class Provenance:
    """What the HTML and PDF print about where a run came from."""

    path: str
    label: str
    name: str
    status: str
    complete: bool
    steps: int
    started: str
    wall_time_s: float | None
    seed: str
    git_commit: str
    versions: dict
    config_yaml: str


def provenance(res: Result, label: str) -> Provenance:
    """Provenance of one run from its file attributes."""
    a = res.attrs
    try:
        versions = json.loads(a.get("versions", "{}") or "{}")
    except (TypeError, ValueError):
        versions = {"versions": str(a.get("versions"))}
    wall = a.get("wall_time_s")
    return Provenance(
        path=str(res.path), label=label, name=run_name(res), status=str(a.get("status", "unknown")),
        complete=res.complete, steps=res.n_steps, started=str(a.get("started", "")),
        wall_time_s=float(wall) if wall is not None else None, seed=str(a.get("seed", "")),
        git_commit=str(a.get("git_commit") or "-"), versions=versions,
        config_yaml=str(a.get("config_resolved", "")),
    )
