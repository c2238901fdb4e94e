"""YAML experiments: line tracking, ``extends``, ``--set`` overrides, multi-run studies, errors.

Every problem ends in one :class:`~tsnr_cli.errors.ConfigError` whose message names the
file, the line where known, the dotted field, the bad value and a valid example.
"""

from __future__ import annotations

import copy
import difflib
import itertools
import re
import shlex
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal, get_args, get_origin

import yaml
from pydantic import BaseModel, ValidationError

from tsnr_cli.config.schema import ExperimentConfig
from tsnr_cli.errors import ConfigError

# keys that belong to the file, not to one experiment
STUDY_KEYS = ("extends", "runs", "zip", "grid", "monte_carlo")
#: the top-level keys of an audit file (tsnr_cli.experiments.audit), named here so that each
#: loader recognises a file of the other kind (:func:`file_kind`)
AUDIT_KEYS = ("claims", "set", "axes", "maps")


def file_kind(data: dict) -> str | None:
    """``"audit"`` or ``"experiment"`` when a file's top-level keys are of that kind only
    (None when it has none, or keys of both): the loaders name a file given to the wrong command."""
    keys = set(data)
    audit = bool(keys & set(AUDIT_KEYS))
    experiment = bool(keys & {*ExperimentConfig.model_fields, *STUDY_KEYS})
    return "audit" if audit and not experiment else "experiment" if experiment and not audit else None

Source = tuple[str, int | None]  # (file or "--set ...", 1-based line)


@dataclass
class RawConfig:
    """A merged, not yet validated config: the data and where each key came from."""

    data: dict
    sources: dict[tuple, Source] = field(default_factory=dict)
    files: list[str] = field(default_factory=list)
    texts: dict[str, str] = field(default_factory=dict)
    typed: dict[tuple, str] = field(default_factory=dict)  # a value's text as typed (file or --set), by key path


@dataclass
class RunSpec:
    """One validated run of a study."""

    name: str
    label: str  # what distinguishes it inside its study ("" for a single run)
    overrides: dict[str, Any]  # the dotted keys this run sets (study + command line)
    config: ExperimentConfig
    config_file: str
    texts: dict[str, str]
    warnings: list[str] = field(default_factory=list)  # sound but doubtful choices: one line each


# --------------------------------------------------------------------------- YAML


def _line_map(node, prefix: tuple, out: dict, file: str) -> None:
    """The line of every key and list item; a key given twice in one mapping is refused (YAML
    keeps the last one without a word: `horizon: 3` then `horizon: 4` ran with 4)."""
    if isinstance(node, yaml.MappingNode):
        first: dict = {}
        for key, value in node.value:
            path = prefix + (key.value,)
            line = key.start_mark.line + 1
            if key.value in first:
                raise ConfigError(f"{file}:{line}: {'.'.join(map(str, path))}: given twice in the same section (first "
                                  f"at line {first[key.value]}); keep one (YAML would silently take the last)")
            first[key.value] = line
            out[path] = (file, line)
            _line_map(value, path, out, file)
    elif isinstance(node, yaml.SequenceNode):
        for i, value in enumerate(node.value):
            path = prefix + (i,)
            out[path] = (file, value.start_mark.line + 1)
            _line_map(value, path, out, file)


def _read_yaml(path: Path) -> tuple[dict, dict, str, dict]:
    label = str(path)
    try:
        raw = path.read_bytes()
    except FileNotFoundError:
        raise ConfigError(f"{label}: no such config file (example: tsnr run configs/f3.yaml)") from None
    except OSError as exc:
        raise ConfigError(f"{label}: cannot read the config file ({exc.strerror})") from None
    text = _config_text(raw, label)
    try:
        data = yaml.safe_load(text)
        node = yaml.compose(text)
    except yaml.YAMLError as exc:
        raise ConfigError(_syntax_error(exc, label, text)) from None
    if data is None:
        raise ConfigError(f"{label}: empty config (no settings); to run the defaults, write `extends: base.yaml`")
    if not isinstance(data, dict):
        raise ConfigError(f"{label}:1: the top level must be a mapping of sections (example: 'simulation: {{duration_s: 10}}')")
    lines: dict = {}
    _line_map(node, (), lines, label)
    return data, lines, text, _node_texts(node, text, ())


def _syntax_error(exc: yaml.YAMLError, label: str, text: str) -> str:
    """One line for a YAML syntax error: where the parser stopped, where the construct it was
    in started (an unclosed ``[`` on line 3 was reported at line 4 alone), a valid example."""
    lines = text.splitlines() or [""]
    pm, cm = getattr(exc, "problem_mark", None), getattr(exc, "context_mark", None)
    context = getattr(exc, "context", None) or ""
    where = f"{label}:{min(pm.line + 1, len(lines))}" if pm else label
    said = getattr(exc, "problem", None) or str(exc).splitlines()[0]
    if cm is not None and context.startswith("while "):
        what = re.sub(r"^while \w+ (an? )?(simple )?", "", context)
        said += f" (in the {what} {'opened' if 'flow' in what or 'quoted' in what else 'that starts'} at line {cm.line + 1})"
    elif cm is not None and context:
        said += f" ({context}, line {cm.line + 1})"
    tab = "'\\t'" in said
    deeper = said.startswith("mapping values are not allowed")
    if deeper and pm is not None:  # `duration_s 10` then `dt_s: 0.1`: YAML reads on into one text
        n, before = _line_before(lines, pm.line)
        bare = re.fullmatch(r"\s*(\w+)\s+([^:#]+?)\s*", before) if before else None
        if bare:
            return (f"{label}:{n + 1}: YAML syntax error: {bare.group(1)!r} has no ': ' after it, so YAML "
                    f"reads on into line {pm.line + 1}; valid example: {bare.group(1)}: {bare.group(2)}")
    if tab:
        said += " (YAML indents with spaces, not tabs)"
    elif deeper:
        said += " (a line indented deeper than the one before it, or a ': ' in a value that needs quotes)"
    # a block (indentation) problem is the line the parser stopped at; other constructs start at the context
    block = "block" in context or deeper
    at = pm if block or tab or cm is None else cm
    line = lines[min(at.line, len(lines) - 1)] if at else ""
    key = re.match(r"\s*(?:-\s+)?([A-Za-z_]\w*)\s*(:|$)", line)  # a key, or a word a ':' should follow
    if tab and line.strip():
        example = f"`{line.replace(chr(9), '  ')}` (spaces)"
    elif block and line.strip():
        before = _line_before(lines, at.line)[1]
        example = f"`{before[:len(before) - len(before.lstrip())]}{line.strip()}` (indented as the line before it)"
    else:
        example = (_field_example(key.group(1)) if key else None) or "`  key: value`"
    return f"{where}: YAML syntax error: {said}; valid example: {example}"


def _line_before(lines: list[str], n: int) -> tuple[int, str]:
    """(index, text) of the last line before line ``n`` (0-based) that is neither blank nor a
    comment, or (-1, "")."""
    return next(((i, lines[i]) for i in range(n - 1, -1, -1)
                 if lines[i].strip() and not lines[i].lstrip().startswith("#")), (-1, ""))


def _field_example(name: str) -> str | None:
    """The schema's example of the field (no section) of that name, when all fields so named agree."""
    found = set()

    def walk(model, loc: tuple) -> None:
        for key, fld in model.model_fields.items():
            sub = _first_model(fld.annotation)
            if sub is not None:
                walk(sub, loc + (key,))
            elif key == name:
                found.add(_example(loc + (key,)))

    walk(ExperimentConfig, ())
    return found.pop() if len(found) == 1 else None


def _config_text(raw: bytes, label: str) -> str:
    """The text of a config file; binary, non-UTF-8 and empty files are refused (a UTF-8
    byte-order mark is text). An empty file is almost always an editor crash or a failed copy."""
    example = "a config is YAML text, e.g. configs/f3.yaml"
    if raw.startswith(b"\x89HDF\r\n\x1a\n"):  # HDF5's signature: most often a result given where a config belongs
        raise ConfigError(f"{label}: a result file (HDF5), not a config; `tsnr show {label}` and `tsnr report "
                          f"{label}` read it, and its config is stored in it (example config: configs/f3.yaml)")
    nul = raw.find(b"\0")
    if nul >= 0:
        raise ConfigError(f"{label}: not a text file (a NUL byte at byte {nul}); {example}")
    try:
        text = raw.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        raise ConfigError(f"{label}: not UTF-8 text (byte {exc.start} is {raw[exc.start]:#04x}); {example}") from None
    if not text.strip():
        raise ConfigError(f"{label}: empty config (no settings); to run the defaults, write `extends: base.yaml`")
    return text


def _merge(base: dict, over: dict) -> dict:
    out = copy.deepcopy(base)
    for key, value in over.items():
        if isinstance(value, dict) and isinstance(out.get(key), dict):
            out[key] = _merge(out[key], value)
        else:
            out[key] = copy.deepcopy(value)
    return out


def load_raw(path: str | Path, _chain: tuple = ()) -> RawConfig:
    """Read a config file and everything it ``extends`` (relative, chainable, no cycles)."""
    path = Path(path)
    resolved = path.resolve()
    if resolved in _chain:
        cycle = " -> ".join(str(p.name) for p in (*_chain, resolved))
        raise ConfigError(f"{path}: extends forms a cycle ({cycle}); remove one of the extends lines")
    data, lines, text, typed = _read_yaml(path)
    parent_ref = data.pop("extends", None)
    if parent_ref is None:
        return RawConfig(data, lines, [str(path)], {str(path): text}, typed)
    if not isinstance(parent_ref, str):
        line = lines.get(("extends",), (str(path), None))[1]
        raise ConfigError(f"{path}:{line}: extends: must be one relative file name (example: extends: base.yaml)")
    parent_path = path.parent / parent_ref
    if not parent_path.exists():
        line = lines.get(("extends",), (str(path), None))[1]
        raise ConfigError(f"{path}:{line}: extends: {parent_ref!r} not found next to {path.name} (example: extends: base.yaml)")
    parent = load_raw(parent_path, (*_chain, resolved))
    for key in STUDY_KEYS[1:]:  # a study's runs are its own, not inherited
        parent.data.pop(key, None)
    sources = {**parent.sources, **lines}  # the file that set a key last is where it is
    return RawConfig(_merge(parent.data, data), sources, parent.files + [str(path)], {**parent.texts, str(path): text},
                     {**parent.typed, **typed})


# --------------------------------------------------------------------------- overrides


def _parse_path(dotted: str, text: str | None = None) -> tuple:
    """The key path of a dotted key; ``text``: the ``--set`` it came in, which a message names."""
    parts = dotted.split(".")
    if not dotted or any(p == "" for p in parts):
        raise ConfigError(f"--set {_shell(dotted if text is None else text)}: expected dotted.key=value (example: "
                          "--set simulation.duration_s=10)")
    return tuple(int(p) if p.isdigit() else p for p in parts)


def _override_path(dotted: str) -> tuple:
    """The path a ``--set`` key sets; under a study's ``grid``, ``zip`` and
    ``monte_carlo.draws`` the rest of the key is one axis, itself a dotted field name
    (``grid.controller.u_max_mps2`` sets the grid's axis ``controller.u_max_mps2``)."""
    path = _parse_path(dotted)
    parts = dotted.split(".")
    if parts[0] in ("grid", "zip") and len(parts) > 1:
        return (parts[0], ".".join(parts[1:]))
    if parts[:2] == ["monte_carlo", "draws"] and len(parts) > 2:
        return ("monte_carlo", "draws", ".".join(parts[2:]))
    return path


def fields_overlap(a: str, b: str) -> bool:
    """Whether setting dotted field ``a`` changes dotted field ``b`` or the other way round."""
    return a == b or a.startswith(b + ".") or b.startswith(a + ".")


def set_dotted(data: dict, path: tuple, value: Any, origin: str, sources: dict | None = None) -> None:
    """Set ``data[path]``, creating mappings on the way; list items by integer index.
    ``sources``: where each value was set, so that a value in the way (``simulation: 5`` of a
    file under ``--set simulation.duration_s=5``) is blamed on its own line, not on ``origin``."""
    def not_a_section(n: int) -> ConfigError:
        at = path[:n]
        src = (sources or {}).get(at)
        # a file's value where the schema has a section is the file's error; inside a field
        # that is no section (simulation.duration_s.x) the key is
        if src is not None and src[1] and _model_fields_at(at) is not None:
            return ConfigError(f"{src[0]}:{src[1]}: {'.'.join(map(str, at))}: {node!r} is not a section, so "
                               f"{origin} cannot set anything inside it")
        return ConfigError(f"{origin}: {'.'.join(map(str, at))} is not a section")

    def no_item(n: int, lst) -> ConfigError:
        at = ".".join(map(str, path[:n]))
        if not isinstance(lst, list):  # a value where the --set reaches for an item: set the value
            whole = None
            if origin.startswith("--set ") and n == len(path) - 1:  # the same value, typed, for the field
                whole = set_where("--set", at, value, shlex.split(origin)[1].split("=", 1)[1])
            return ConfigError(f"{origin}: {at}: no list item {path[n]} to set: {at} is {_short(lst)}, not a list"
                               + (f" (valid example: {whole})" if whole else ""))
        if not lst:
            return ConfigError(f"{origin}: {at}: no list item {path[n]} to set: the list is empty")
        rest = "." + ".".join(map(str, path[n + 1:])) if path[n + 1:] else ""
        return ConfigError(f"{origin}: {at}: no list item {path[n]} to set; the list has {len(lst)} item"
                           f"{'s' * (len(lst) != 1)}, 0-{len(lst) - 1} (valid example: {at}.{len(lst) - 1}{rest})")

    node = data
    for i, part in enumerate(path[:-1]):
        nxt = path[i + 1]
        if isinstance(part, int):
            if not isinstance(node, list) or part >= len(node):
                raise no_item(i, node)
            node = node[part]
            continue
        if not isinstance(node, dict):
            raise not_a_section(i)
        if part not in node or node[part] is None:
            node[part] = [] if isinstance(nxt, int) else {}
        node = node[part]
    last = path[-1]
    if isinstance(last, int):
        if not isinstance(node, list) or last >= len(node):
            raise no_item(len(path) - 1, node)
        node[last] = value
    elif isinstance(node, dict):
        node[last] = value
    else:
        raise not_a_section(len(path) - 1)


def parse_override(text: str) -> tuple[str, Any]:
    """``"a.b=value"`` -> (``"a.b"``, YAML-parsed value)."""
    if "=" not in text:
        raise ConfigError(f"--set {_shell(text)}: expected dotted.key=value (example: --set simulation.duration_s=10)")
    key, _, raw = text.partition("=")
    key = key.strip()
    try:
        value = yaml.safe_load(raw) if raw.strip() else None
    except yaml.YAMLError:
        raise ConfigError(f"--set {_shell(text)}: the value is not valid YAML (example: --set "
                          "'controller.Q=[5,5,5,1,1,1]')") from None
    _parse_path(key, text)
    return key, value


def _shell(text: str) -> str:
    """A ``--set`` text as it is typed in a shell: bare when it can be, else quoted."""
    if "'" in text and not set('"$`\\') & set(text):
        return f'"{text}"'
    return shlex.quote(text)


def _typed_texts(text: str, prefix: tuple) -> dict[tuple, str]:
    """The text of a ``--set`` value, and of each entry and item in it, as typed, by key path
    from ``prefix``: messages echo what the user typed (``yes``, ``1e1``), not what YAML made
    of it (True, '1e1')."""
    node = yaml.compose(text)
    if node is None:  # nothing typed (YAML reads it as null)
        return {prefix: text}
    return _node_texts(node, text, prefix)


def _node_texts(node, text: str, prefix: tuple) -> dict[tuple, str]:
    """The source text of ``node`` and of every entry and item in it (those on one line), by
    key path from ``prefix``."""
    out: dict[tuple, str] = {}

    def walk(node, path: tuple) -> None:
        typed = text[node.start_mark.index:node.end_mark.index]
        if "\n" not in typed:
            out[path] = typed
        if isinstance(node, yaml.MappingNode):
            for key, value in node.value:
                walk(value, path + (int(key.value) if key.value.isdigit() else key.value,))
        elif isinstance(node, yaml.SequenceNode):
            for i, value in enumerate(node.value):
                walk(value, path + (i,))

    walk(node, prefix)
    return out


def _leaves(key: str, value: Any) -> list[tuple[str, Any]]:
    """A mapping given for a config section as the dotted keys of its entries: ``--set
    'simulation={duration_s: 2}'`` sets duration_s and keeps the section's other fields, as
    ``extends`` does (it replaced the section: f3.yaml's net plant became the default discrete
    one). A study's own entries (a draw ``{uniform: [0, 1]}``) stay whole."""
    if not isinstance(value, dict) or not value or key.split(".")[0] in STUDY_KEYS:
        return [(key, value)]
    return [leaf for k, v in value.items() for leaf in _leaves(f"{key}.{k}", v)]


#: how messages name a value the caller set, by ``origin``: the command line's ``--set``, or
#: the argument of the Python API it came in (``with_changes(cfg, changes)``); any other
#: origin (a ``file:line`` that asked for the value) is named as it is
CALLER_ORIGINS = ("--set", "overrides", "changes")


def set_where(origin: str, key: str, value: Any, typed: str | None = None) -> str:
    """Where messages say a value came from: ``--set key=value`` on the command line (the
    value as typed, when ``typed`` gives it, quoted as a shell would need it), ``overrides
    {'key': value}`` in Python, else ``origin`` itself."""
    if origin == "--set":
        return f"--set {_shell(f'{key}={value!r}' if typed is None else f'{key}={typed}')}"
    return f"{origin} {{{key!r}: {value!r}}}" if origin in CALLER_ORIGINS else origin


def origin_of(origin: str | dict[str, str], key: str) -> str:
    """The origin of override ``key`` when ``origin`` gives one per key (``with_changes``: its
    own changes, and the overrides the config was loaded with), else ``origin`` itself."""
    return origin.get(key, "--set") if isinstance(origin, dict) else origin


def set_by_caller(where: str) -> bool:
    """Whether a source names a value the caller set (see :data:`CALLER_ORIGINS`)."""
    return where.startswith(tuple(f"{o} " for o in CALLER_ORIGINS))


def apply_overrides(raw: RawConfig, overrides: dict[str, Any], origin: str | dict[str, str] = "--set",
                    typed: dict[str, str] | None = None) -> RawConfig:
    """``raw`` with ``overrides`` set; ``typed``: the value of each override as the user typed
    it (``--set`` texts), which messages echo."""
    data = copy.deepcopy(raw.data)
    sources, given = dict(raw.sources), dict(raw.typed)
    for k, top in overrides.items():
        texts = _typed_texts(typed[k], _override_path(k)) if typed and k in typed else {}
        for key, value in _leaves(k, top):
            path = _override_path(key)
            where = set_where(origin_of(origin, k), key, value, texts.get(path))
            set_dotted(data, path, value, where, sources)
            for d in (sources, given):
                for old in [old for old in d if old[: len(path)] == path]:
                    del d[old]
            sources[path] = (where, None)
            given.update((p, t) for p, t in texts.items() if p[: len(path)] == path)
    return RawConfig(data, sources, raw.files, raw.texts, given)


# --------------------------------------------------------------------------- validation errors


def _model_fields_at(loc: tuple):
    """The field names and model class of the schema section at ``loc`` (None when unknown)."""
    model = ExperimentConfig
    for part in loc:
        if isinstance(part, int):
            continue
        fld = model.model_fields.get(part)
        if fld is None:
            return None
        ann = fld.annotation
        model = _first_model(ann)
        if model is None:
            return None
    return model


def _first_model(ann):
    if isinstance(ann, type) and issubclass(ann, BaseModel):
        return ann
    for arg in get_args(ann):
        found = _first_model(arg)
        if found is not None:
            return found
    if get_origin(ann) is list:
        return _first_model(get_args(ann)[0])
    return None


def _example(loc: tuple) -> str:
    keys = [p for p in loc if not isinstance(p, int)]
    model = _model_fields_at(tuple(keys[:-1]))
    if model is None or not keys:
        return "see `tsnr schema`"
    fld = model.model_fields.get(keys[-1])
    if fld is None:
        return "see `tsnr schema`"
    default = fld.examples[0] if fld.examples else fld.get_default(call_default_factory=True)
    if isinstance(default, BaseModel):
        default = default.model_dump(mode="json")
    if default is None or fld.is_required():  # null means "the preset", or no default: a value it accepts
        default = _first_literal(fld.annotation)
    if default is None:
        args = [a for a in get_args(fld.annotation) if a is not type(None)]
        return f"{keys[-1]}: <{fld.description or args}>"
    shown = yaml.safe_dump(default, default_flow_style=True, width=10_000).strip()
    if shown.endswith("..."):
        shown = shown[:-3].strip()
    if len(shown) > 120:
        shown = shown[:117] + "..."
    return f"{keys[-1]}: {shown}"


def _first_literal(ann):
    """The first value of the first ``Literal`` in ``ann`` (through Optional, Union,
    Annotated), or None."""
    if get_origin(ann) is Literal:
        return get_args(ann)[0]
    for arg in get_args(ann):
        found = _first_literal(arg)
        if found is not None:
            return found
    return None


def _set_under(sources: dict, loc: tuple) -> list[tuple]:
    """The keys set inside the section at ``loc``, in the order they were set."""
    return [k for k in sources if len(k) > len(loc) and tuple(k[:len(loc)]) == tuple(loc)]


def _where(sources: dict, loc: tuple, fallback: str) -> str:
    """Where the value at ``loc`` was set: its own source or its nearest section's; a section
    no file has (``controler`` of ``--set controler.horizon=5``) is where its entries came from."""
    inside = _set_under(sources, loc) if loc else []
    # a --set inside it (topology.adjacency.1.1 of a row found wrong) changed it last, not
    # the file line the row is on
    by_caller = [k for k in inside if set_by_caller(sources[k][0])]
    for key in by_caller[:1] + [tuple(loc[:n]) for n in range(len(loc), 0, -1)] + inside[:1]:
        src = sources.get(key)
        if src is not None:
            file, line = src
            return f"{file}:{line}" if line else file
    return fallback


def _warning(sources: dict, fields: list[str], config_file: str, msg: str) -> str:
    """``FILE:LINE: field: msg`` at the field of ``fields`` set nearest the user: a --set,
    then the config file itself, then a file it extends (a warning about u_max set in the
    user's file pointed at the disturbance's line in base.yaml)."""
    def rank(where: str) -> int:
        return 0 if set_by_caller(where) else 1 if where.split(":")[0] == config_file else 2 if where else 3

    # each field, and every key set under it (a section's own line is not where its values were set)
    candidates = []
    for n, dotted in enumerate(fields):
        loc = tuple(dotted.split("."))
        keys = [loc] + _set_under(sources, loc)
        candidates += [(rank(_where(sources, k, "")), n, -len(k), k) for k in keys]
    # the nearest, then the field listed first (a resolved config sets every field in one
    # file: the warning about u_max pointed at the unused disturbance.constant), then the
    # deepest key (the first of equals)
    *_, loc = min(candidates, key=lambda c: c[:3])
    return f"{_where(sources, loc, config_file)}: {'.'.join(map(str, loc))}: {msg}"


def _short(value: Any, typed: str | None = None) -> str:
    """The value as messages show it: as typed when ``typed`` gives it, else its repr; cut at 60."""
    text = repr(value) if typed is None else typed or "nothing"
    return text if len(text) <= 60 else text[:57] + "..."


def format_validation_error(exc: ValidationError, raw: RawConfig, fallback: str) -> str:
    errors = exc.errors()
    by_loc: dict[tuple, list] = {}
    for e in errors:  # a union reports one error per branch at the same place
        by_loc.setdefault(_clean_loc(e["loc"]), []).append(e)
    loc, errs = next(iter(by_loc.items()))
    err = errs[0]
    inner = _first_bool(err.get("input")) if isinstance(err.get("input"), (list, tuple)) else None
    if err["type"] == "value_error" and inner is not None:  # a yes/no among numbers: that entry, at its line
        path, value = inner
        loc, err = loc + path, {**err, "input": value}
    dotted = ".".join(map(str, loc)) or "(top level)"
    where = _where(raw.sources, loc, fallback)
    n_more = len(by_loc) - 1
    more = f" (and {n_more} more problem{'s' if n_more > 1 else ''})" if n_more else ""
    if err["type"] == "extra_forbidden":
        model = _model_fields_at(tuple(p for p in loc[:-1]))
        known = list(model.model_fields) if model else []
        if len(loc) == 1:
            known += list(STUDY_KEYS)
        guess = difflib.get_close_matches(str(loc[-1]), known, n=1, cutoff=0.6)
        hint = f"did you mean '{guess[0]}'?" if guess else f"valid keys here: {', '.join(known)}"
        return f"{where}: {dotted}: unknown key; {hint}{more}"
    value = err.get("input")
    section = _model_fields_at(loc) if err["type"] == "model_type" and isinstance(value, str) else None
    written = re.fullmatch(r"(\w+)\s+(\S.*)", value.strip()) if section else None
    if written and written.group(1) in section.model_fields:  # `duration_s 10` under simulation:
        return (f"{where}: {dotted}: {value.strip()!r} is a key without its colon; valid example: "
                f"{written.group(1)}: {written.group(2)}{more}")
    if any(e["type"] == "finite_number" for e in errs):  # .nan / .inf: the other branches do not matter
        errs = [e for e in errs if e["type"] == "finite_number"]
        err = errs[0]
    msgs = list(dict.fromkeys(_strip(e["msg"]) for e in errs))
    msg = msgs[0] if len(msgs) == 1 else "; or ".join(msgs)
    typed = raw.typed.get(loc)
    # 1e1 is a number to the user, text to YAML (a value given in Python is what it was given as)
    if err["type"] == "int_parsing" and _reads_as_float(err.get("input")) and not where.startswith(
            ("overrides ", "changes ", "<python>")):
        msg = f"a whole number is expected (YAML reads {typed or err['input']} as text, not as a number)"
    shown = "" if err["type"] == "missing" else f" (got {_short(err.get('input'), typed)})"
    return f"{where}: {dotted}: {msg}{shown}; valid example: {_example(loc)}{more}"


def _first_bool(value: Any, path: tuple = ()) -> tuple[tuple, bool] | None:
    """(index path, value) of the first boolean in nested lists, or None."""
    if isinstance(value, bool):
        return path, value
    if isinstance(value, (list, tuple)):
        for i, item in enumerate(value):
            found = _first_bool(item, path + (i,))
            if found is not None:
                return found
    return None


def _reads_as_float(value: Any) -> bool:
    try:
        float(value)
    except (TypeError, ValueError):
        return False
    return isinstance(value, str)


def _strip(msg: str) -> str:
    return msg[len("Value error, "):] if msg.startswith("Value error, ") else msg


def _clean_loc(loc) -> tuple:
    """Drop pydantic's union-branch tags such as 'float' or 'literal[...]' from a location."""
    out = []
    model = ExperimentConfig
    for part in loc:
        if isinstance(part, int):
            out.append(part)
            continue
        if model is not None and part in model.model_fields:
            out.append(part)
            model = _first_model(model.model_fields[part].annotation)
        elif model is None or not out:
            if model is None:
                continue
            out.append(part)
        else:
            # not a field of the current model: an extra key, or a union tag
            if _is_union_tag(part):
                continue
            out.append(part)
            model = None
    return tuple(out)


_TAG = re.compile(r"^(float|int|str|bool|list|dict|literal\[.*\]|function-.*|union\[.*\]|.*\[.*\])$")


def _is_union_tag(part: str) -> bool:
    return bool(_TAG.match(part))


# --------------------------------------------------------------------------- public


def validate(raw: RawConfig, config_file: str, name: str | None = None) -> ExperimentConfig:
    """Validate a merged raw config with the schema and the scenario checks."""
    from tsnr_cli.config.checks import check_scenario

    data = {k: v for k, v in raw.data.items() if k not in STUDY_KEYS}
    try:
        cfg = ExperimentConfig.model_validate(data)
    except ValidationError as exc:
        raise ConfigError(format_validation_error(exc, raw, config_file)) from None
    problem = check_scenario(cfg)
    if problem is not None:
        loc, msg = problem
        path = tuple(int(p) if p.isdigit() else p for p in loc.split("."))
        raise ConfigError(f"{_where(raw.sources, path, config_file)}: {loc}: {msg}")
    if cfg.name is None:
        cfg = cfg.model_copy(update={"name": name or Path(config_file).stem})
    return cfg


def _label_value(value: Any) -> str:
    text = yaml.safe_dump(value, default_flow_style=True, width=10_000).strip()
    text = text[:-3].strip() if text.endswith("...") else text
    return re.sub(r"[^A-Za-z0-9.+-]+", "_", text).strip("_")


def _axis_label(key: str, value: Any) -> str:
    return f"{key.split('.')[-1]}-{_label_value(value)}"


def _study_error(raw: RawConfig, config_file: str, key: tuple, message: str) -> ConfigError:
    return ConfigError(f"{_where(raw.sources, key, config_file)}: {'.'.join(map(str, key))}: {message}")


def _combine(base: list[tuple[str, dict, dict]], extra: list[tuple[str, dict, dict]]) -> list[tuple[str, dict, dict]]:
    return [("_".join(p for p in (l0, l1) if p), {**s0, **s1}, {**a0, **a1})
            for l0, s0, a0 in base for l1, s1, a1 in extra]


def _draw(rng, spec, where) -> Any:
    if not isinstance(spec, dict) or len(spec) != 1:
        raise where("each draw is one of {uniform: [lo, hi]}, {normal: [mean, std]}, {integers: [lo, hi]}, {choice: [...]}")
    (kind, args), = spec.items()
    if kind == "choice" and isinstance(args, list) and args:
        return args[int(rng.integers(len(args)))]
    if not (isinstance(args, list) and len(args) == 2 and all(_is_number(a) for a in args)):
        raise where(f"{kind} takes two numbers (example: {{{kind}: [0.0, 1.0]}})")
    if kind == "uniform":
        return float(rng.uniform(args[0], args[1]))
    if kind == "normal":
        return float(rng.normal(args[0], args[1]))
    if kind == "integers":
        return int(rng.integers(int(args[0]), int(args[1]) + 1))
    raise where(f"unknown draw {kind!r}; use uniform, normal, integers or choice")


def _is_number(value: Any, kinds: tuple = (int, float)) -> bool:
    """An int (or float) that is no yes/no: YAML's booleans are ints to Python, and int() and
    truth would take them as 1 and 0."""
    return isinstance(value, kinds) and not isinstance(value, bool)


def _bad_axis(section: str, axes: Any) -> tuple:
    """Where a grid's or zip's error is: the first axis that is no non-empty list (so that a
    --set of it is named), else the section."""
    bad = [k for k, v in axes.items() if not (isinstance(v, list) and v)] if isinstance(axes, dict) else []
    return (section, bad[0]) if bad else (section,)


def _study_runs(raw: RawConfig, config_file: str) -> list[tuple[str, dict, dict]]:
    """(label, dotted overrides, where) of each run a file declares; one unlabelled run when
    none. ``where`` gives each override's place in the file (its ``runs`` entry, grid or zip
    list item, draw), the key path of :func:`_where`.

    ``runs`` (named override sets), ``zip`` (paired lists), ``grid`` (cartesian product)
    and ``monte_carlo`` (seeded draws) multiply in that order.
    """
    data = raw.data
    out: list[tuple[str, dict, dict]] = [("", {}, {})]
    runs = data.get("runs")
    if runs is not None:
        if not isinstance(runs, list) or not runs:
            raise _study_error(raw, config_file, ("runs",), "must be a non-empty list "
                               "(example: runs: [{name: proposed, set: {controller.variant: dlmpc}}])")
        named = []
        for i, item in enumerate(runs):
            if not isinstance(item, dict) or set(item) - {"name", "set"} or not isinstance(item.get("set", {}), dict):
                raise _study_error(raw, config_file, ("runs", i), "each run is {name: ..., set: {dotted.key: value}} "
                                   "(example: {name: dmpc, set: {controller.variant: dmpc}})")
            sets = item.get("set", {}) or {}
            label = str(item.get("name") or "_".join(_axis_label(k, v) for k, v in sets.items()) or f"run{i}")
            named.append((label, dict(sets), {k: ("runs", i, "set", k) for k in sets}))
        out = named
    zipped = data.get("zip")
    if zipped is not None:
        if not isinstance(zipped, dict) or not zipped or not all(isinstance(v, list) and v for v in zipped.values()):
            raise _study_error(raw, config_file, _bad_axis("zip", zipped), "must map dotted keys to non-empty lists of equal length "
                               "(example: zip: {disturbance.kind: [f1, f2], simulation.seed: [1, 2]})")
        lengths = {len(v) for v in zipped.values()}
        if len(lengths) != 1:
            raise _study_error(raw, config_file, ("zip",), f"lists have different lengths {sorted(lengths)}; zip pairs them one to one")
        keys = list(zipped)
        rows = [("_".join(_axis_label(k, zipped[k][i]) for k in keys), {k: zipped[k][i] for k in keys},
                 {k: ("zip", k, i) for k in keys}) for i in range(lengths.pop())]
        out = _combine(out, rows)
    grid = data.get("grid")
    if grid is not None:
        if not isinstance(grid, dict) or not grid or not all(isinstance(v, list) and v for v in grid.values()):
            raise _study_error(raw, config_file, _bad_axis("grid", grid), "must map dotted keys to non-empty lists "
                               "(example: grid: {communication.delay_steps: [0, 2]})")
        for k, values in grid.items():
            twice = [v for i, v in enumerate(values) if v in values[:i]]
            if twice:  # it surfaced as two runs sharing a name the user never gave
                once = [v for i, v in enumerate(values) if v not in values[:i]]
                raise _study_error(raw, config_file, ("grid", k), f"lists {twice[0]!r} twice; each value of a grid "
                                   f"axis is one run (example: grid: {{{k}: {once}}})")
        keys = list(grid)
        # one run per combination of item indices (the index is the item's place in the file)
        combos = [("_".join(_axis_label(k, grid[k][i]) for k, i in zip(keys, idx)), {k: grid[k][i] for k, i in zip(keys, idx)},
                   {k: ("grid", k, i) for k, i in zip(keys, idx)})
                  for idx in itertools.product(*(range(len(grid[k])) for k in keys))]
        out = _combine(out, combos)
    mc = data.get("monte_carlo")
    if mc is not None:
        out = _combine(out, _monte_carlo(raw, config_file, mc))
    _refuse_a_field_varied_twice(raw, config_file)
    labels = [label for label, _, _ in out]
    dupes = {x for x in labels if labels.count(x) > 1}
    if dupes:
        raise ConfigError(f"{config_file}: runs: two runs share the name {sorted(dupes)[0]!r}; give each a distinct name")
    return out


def _refuse_a_field_varied_twice(raw: RawConfig, config_file: str) -> None:
    """A field two sections vary (``grid`` and ``monte_carlo.draws``, ``zip`` and
    ``vary_seed`` ...): the later one's value silently replaced the earlier's, so every run
    was named after a value it did not use (validate said nothing)."""
    data = raw.data
    places = []  # (section, key path of the setting, field)
    for i, item in enumerate(data.get("runs") or []):
        places += [("runs", ("runs", i, "set", k), k) for k in item.get("set") or {}]
    for section in ("zip", "grid"):
        places += [(section, (section, k), k) for k in data.get(section) or {}]
    mc = data.get("monte_carlo") or {}
    if mc.get("vary_seed"):
        places.append(("vary_seed", ("monte_carlo", "vary_seed"), "simulation.seed"))
    places += [("draws", ("monte_carlo", "draws", k), k) for k in mc.get("draws") or {}]
    for n, (section, at, varied) in enumerate(places):
        for section0, at0, varied0 in places[:n]:
            if section0 != section and fields_overlap(varied, varied0):
                first = ".".join(map(str, at0))
                there, here = _where(raw.sources, at0, config_file), _where(raw.sources, at, config_file)
                if there.rpartition(":")[0] == here.rpartition(":")[0]:  # the same file: its line
                    there = f"line {there.rpartition(':')[2]}"
                raise _study_error(raw, config_file, at, f"{first} ({there}) varies "
                                   f"{varied0} already: each run would use one value under a name saying the other; "
                                   f"vary a field in one place (valid example: keep {first} and remove this one)")


def _monte_carlo(raw: RawConfig, config_file: str, mc: Any) -> list[tuple[str, dict, dict]]:
    """Seeded draws: sample j uses numpy default_rng([seed, j]) and draws the keys in file order."""
    import numpy as np

    key = ("monte_carlo",)
    allowed = {"samples", "seed", "vary_seed", "draws"}
    if not isinstance(mc, dict) or set(mc) - allowed or "samples" not in mc:
        raise _study_error(raw, config_file, key, "needs samples (a positive integer) and optionally seed, vary_seed, draws "
                           "(example: monte_carlo: {samples: 20, seed: 1, vary_seed: true, "
                           "draws: {disturbance.f3.scale: {uniform: [0.5, 1.5]}}})")
    if not (_is_number(mc["samples"], (int,)) and mc["samples"] >= 1):
        raise _study_error(raw, config_file, key + ("samples",), "must be a positive integer (example: samples: 20)")
    draws = mc.get("draws") or {}
    if not isinstance(draws, dict):
        raise _study_error(raw, config_file, key + ("draws",), "must map dotted keys to draws (example: {simulation.seed: {integers: [0, 99]}})")
    if not _is_number(mc.get("seed", 0), (int,)):
        raise _study_error(raw, config_file, key + ("seed",), "must be an integer (example: seed: 2026)")
    if not isinstance(mc.get("vary_seed", False), bool):
        raise _study_error(raw, config_file, key + ("vary_seed",), "must be true or false (example: vary_seed: true)")
    if mc["samples"] > 1 and not draws and not mc.get("vary_seed", False):
        # every sample would be the same run under another name
        raise _study_error(raw, config_file, key + ("samples",), f"{mc['samples']} samples with neither draws nor "
                           "vary_seed are the same run each time (valid example: monte_carlo: {samples: "
                           f"{mc['samples']}, vary_seed: true}})")
    seed = int(mc.get("seed", 0))
    width = len(str(mc["samples"] - 1))
    rows = []
    for j in range(mc["samples"]):
        rng = np.random.default_rng([seed, j])
        sets: dict[str, Any] = {"simulation.seed": j} if mc.get("vary_seed", False) else {}
        for dotted, spec in draws.items():
            def where(msg, dotted=dotted):
                return _study_error(raw, config_file, key + ("draws", dotted), msg)
            sets[dotted] = _draw(rng, spec, where)
        at = {k: key + (("vary_seed",) if k == "simulation.seed" and k not in draws else ("draws", k)) for k in sets}
        rows.append((f"mc{j:0{width}d}", sets, at))
    return rows


def load_study(path: str | Path, overrides: list[str] | dict[str, Any] | None = None,
               origin: str | dict[str, str] = "--set", raw: RawConfig | None = None, axes_overridable: bool = False,
               label: str | None = None) -> list[RunSpec]:
    """Every validated run a config file declares, command-line ``--set`` applied last.

    ``overrides``: ``--set`` texts (``"a.b=value"``, the value read as YAML) or a mapping
    from dotted keys to values; ``origin``: where error messages say they came from
    (``--set key=value``, the Python API's argument, or a ``file:line`` of the file that asked
    for them), or a mapping of it per key (:func:`origin_of`); ``raw``: the
    file as :func:`load_raw` read it, for a caller that expands it many times;
    ``axes_overridable``: let ``overrides`` set a field the study varies between its runs
    (refused otherwise: every run would get that value under a name saying another; the
    audit, which keeps such fields out of a claim's scans itself, validates with it);
    ``label``: validate only the run of that label (none when the file declares no such run)."""
    path = Path(path)
    raw = load_raw(path) if raw is None else raw
    if file_kind(raw.data) == "audit":
        raise ConfigError(f"{path}: an audit file, not an experiment config; `tsnr audit {path}` runs it, and "
                          f"this command takes an experiment config (example: configs/f3.yaml)")
    cli = dict(overrides) if isinstance(overrides, dict) else dict(parse_override(o) for o in overrides or [])
    # the values as typed (``yes``, not True), for messages
    typed = {} if isinstance(overrides, dict) else {o.partition("=")[0].strip(): o.partition("=")[2].strip()
                                                    for o in overrides or []}
    # overrides of the study itself (grid.*, monte_carlo.samples ...) change the expansion
    study_sets = {k: v for k, v in cli.items() if k.split(".")[0] in STUDY_KEYS}
    cli = {k: v for k, v in cli.items() if k not in study_sets}
    if study_sets:
        raw = apply_overrides(raw, study_sets, origin, typed)
    runs = _study_runs(raw, str(path))
    if not axes_overridable:
        _refuse_study_axes(runs, raw, cli, path, origin, typed)
    specs = []
    only = label
    for label, sets, at in runs:
        if only is not None and label != only:
            continue
        origins = {k: f"{_where(raw.sources, at[k], str(path))}: runs[{label}]" for k in sets}
        # a study axis a --set gave (--set 'grid.controller.horizon=[3, yes]'): its items as typed
        typed_sets = {k: raw.typed[at[k]] for k in sets if at[k] in raw.typed}
        r = apply_overrides(raw, sets, origin=origins, typed=typed_sets) if sets else raw
        r = apply_overrides(r, cli, origin=origin, typed=typed) if cli else r
        stem = raw.data.get("name") or path.stem
        name = f"{stem}-{label}" if label else None
        cfg = validate(r, str(path), name=name)
        if name is not None:
            cfg = cfg.model_copy(update={"name": name})
        specs.append(RunSpec(cfg.name, label, {**sets, **cli}, cfg, str(path), raw.texts,
                             config_warnings(cfg, r.sources, str(path))))
    return specs


def config_warnings(cfg: ExperimentConfig, sources: dict, config_file: str) -> list[str]:
    """The lines ``tsnr`` warns of a valid config (:func:`~tsnr_cli.config.checks.scenario_warnings`),
    each at the place where the user set its field (``sources``; ``config_file`` otherwise)."""
    from tsnr_cli.config.checks import scenario_warnings

    return [_warning(sources, fields.split(","), config_file, msg) for fields, msg in scenario_warnings(cfg)]


def config_data(cfg: ExperimentConfig, origin: str = "<python>") -> dict:
    """The data of a config object as a file would hold them (every field; sections as
    mappings), to validate it as a file: a config changed in Python (in place, or by
    ``model_copy``, neither of which validates) is checked by nothing else.

    A name ``model_copy(update=...)`` set that is no field of its section is kept, so that
    validation names it (``model_dump`` leaves it out: the run went on without the change);
    a section that is not its model (a plain mapping given to ``model_copy``, which validated
    would reset the fields it leaves out to their defaults) is refused here, ``origin``
    (where the message says the config is) naming it."""
    if not isinstance(cfg, ExperimentConfig):
        raise ConfigError(f"{origin}: a {type(cfg).__name__} where a config is expected; valid example: "
                          "load_config('configs/f3.yaml') (an ExperimentConfig), or a spec of load_study()")
    return _section_data(cfg, (), origin)


def _section_data(obj: BaseModel, loc: tuple, origin: str) -> dict:
    fields = type(obj).model_fields
    out = {}
    for key, value in {**obj.__dict__, **(obj.__pydantic_extra__ or {})}.items():
        fld = fields.get(key)
        model = _first_model(fld.annotation) if fld is not None else None
        out[key] = _field_data(value, model, loc + (key,), origin)
    return out


def _field_data(value: Any, model, loc: tuple, origin: str) -> Any:
    """``value`` as a file would hold it; ``model``: the section a field holds (or a list of)."""
    if isinstance(value, BaseModel) and (model is None or isinstance(value, model)):
        return _section_data(value, loc, origin)
    if isinstance(value, (list, tuple)):
        return [_field_data(v, model, loc + (i,), origin) for i, v in enumerate(value)]
    if model is not None and value is not None:
        raise ConfigError(_not_a_section(value, model, loc, origin))
    if isinstance(value, dict):
        return {k: _field_data(v, None, loc + (k,), origin) for k, v in value.items()}
    return value


def _not_a_section(value: Any, model, loc: tuple, origin: str) -> str:
    dotted = ".".join(map(str, loc))
    given = [(k, v) for k, v in value.items() if k in model.model_fields] if isinstance(value, dict) else []
    if given:
        key, example = given[0]
    else:
        key, fld = next(iter(model.model_fields.items()))
        example = fld.examples[0] if fld.examples else fld.get_default(call_default_factory=True)
        example = example.model_dump(mode="json") if isinstance(example, BaseModel) else example
    why = " (as a section it would reset the fields it leaves out to their defaults)" if isinstance(value, dict) else ""
    return (f"{origin}: {dotted}: a {type(value).__name__} where the section {model.__name__} is expected{why}; "
            f"valid example: with_changes(cfg, {{{f'{dotted}.{key}'!r}: {example!r}}})")


def _refuse_study_axes(runs: list[tuple[str, dict, dict]], raw: RawConfig, cli: dict, path: Path,
                       origins: str | dict[str, str], typed: dict[str, str]) -> None:
    """A ``--set`` of a field the study varies between its runs would give every run that
    one value under names that say otherwise: refused, pointing at the study's own axis
    (``origins``: how the message names each value, see :func:`origin_of` and :func:`set_where`)."""
    axes: dict[str, tuple] = {}  # each varied field, and where the study sets it
    for _, sets, at in runs:
        for k in sets:
            axes.setdefault(k, at[k])
    for key, value in cli.items():
        origin = origin_of(origins, key)
        for axis, at in axes.items():
            if not fields_overlap(key, axis):
                continue
            # (section, key, the value as YAML, and as Python)
            if at[0] in ("grid", "zip"):
                where, ex_key, ex_yaml, ex_py = at[0], f"{at[0]}.{axis}", "[...]", "[...]"
            elif at[:2] == ("monte_carlo", "vary_seed"):
                # vary_seed gives sample j the seed j; without it a --set seed reaches every run
                where, ex_key, ex_yaml, ex_py = "monte_carlo, vary_seed", "monte_carlo.vary_seed", "false", "False"
            elif at[0] == "monte_carlo":
                where, ex_key, ex_yaml, ex_py = ("monte_carlo", f"monte_carlo.draws.{axis}", "{uniform: [0, 1]}",
                                                 "{'uniform': [0, 1]}")
            else:
                where, ex_key, ex_yaml, ex_py = "runs", "runs", "[{name: mine, set: {...}}]", "[{'name': 'mine', 'set': {...}}]"
            example = f"--set '{ex_key}={ex_yaml}'" if origin == "--set" else f"{origin} {{{ex_key!r}: {ex_py}}}"
            raise ConfigError(f"{set_where(origin, key, value, typed.get(key))}: {path} varies {axis} between its runs ({where}), so one "
                              f"value for all of them would leave each run named after a value it does not use; change "
                              f"the study's own axis instead (valid example: {example}), or run a config without it")


def distinct_warnings(specs: list[RunSpec]) -> list[str]:
    """Each distinct warning of ``specs`` once, in order: the lines ``tsnr`` prints after
    ``tsnr: warning:`` and the texts of the Python API's ConfigWarning."""
    return list(dict.fromkeys(n for spec in specs for n in spec.warnings))


def load_experiment(path: str | Path, overrides: list[str] | None = None) -> ExperimentConfig:
    """The single experiment of a config file (the first run when it declares several)."""
    return load_study(path, overrides)[0].config


def dump_config(cfg: ExperimentConfig) -> str:
    """The resolved config as YAML (every field, defaults included).

    libyaml's emitter when PyYAML has it: the same text (the scalars are represented in
    Python either way; checked on every config in configs/) in a twentieth of the time,
    30 ms of each run's start otherwise."""
    dumper = getattr(yaml, "CSafeDumper", yaml.SafeDumper)
    return yaml.dump(cfg.model_dump(mode="json"), Dumper=dumper, sort_keys=False, width=120)
