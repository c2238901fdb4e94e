"""`tsnr audit`: a multiverse analysis of the paper's claims (Steegen et al. 2016).

Each claim is judged, as ``tsnr reproduce`` judges it, on the runs of its figure config
(:data:`~tsnr_cli.analysis.claims.CLAIM_CONFIGS`), here with the audit file's ``set`` and
then one or two axis values applied: a 1-D scan per axis (every other field at the audit's
base point), flip points bisected between neighbouring values with different verdicts,
2-D maps, and from those what each verdict rests on and what it would take for a failing
claim to hold. Every run goes through :func:`~tsnr_cli.experiments.launcher.plan` with
the shared :class:`~tsnr_cli.experiments.cache.RunStore`, so a run that several claims,
scans, audits, ``reproduce`` or sweeps need is computed once.
"""

from __future__ import annotations

import hashlib
import json
import math
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable

from tsnr_cli.errors import ConfigError, TsnrError
from tsnr_cli.config.loading import fields_overlap

DEFAULT_FILE = Path("configs/paper/audit.yaml")
DEFAULT_OUT = Path("results/audit")
DEFAULT_HTML = Path("reports/audit.html")
PROVENANCES = ("paper", "ours", "reconstruction")
#: bisection of a flip stops once its bracket is this fraction of the first one, or after
#: BISECT_RUNS extra points
BISECT_FRACTION, BISECT_RUNS = 0.10, 3
#: what each claim's headline number (Verdict.value) is
METRIC_NAMES = {1: "violating samples", 2: "largest steady-state RMS [m]", 3: "settling time [s]",
                4: "tracking-RMS ratio with / without embedding", 5: "tracking-RMS ratio D=2 / D=0",
                6: "orderings that hold (of 2)", 7: "largest steady-state tracking error [m]",
                8: "largest tracking-RMS ratio dlmpc / other", 9: "centre RMS [m]"}
#: the field of the controller variant: in an audit's set, the proposed method
VARIANT_KEY = "controller.variant"
#: the claims whose metric counts (samples, orderings): whole numbers
COUNTS = frozenset({1, 6})


def metric_threshold(claim: int) -> tuple[str, float] | None:
    """The bound a claim's headline number (Verdict.value) is judged against, as (comparison,
    value), from the thresholds of :mod:`tsnr_cli.analysis.claims` (None for a claim without
    one). Claim 6's number counts the orderings that hold (both must); claim 9 also needs 0
    violating samples."""
    from tsnr_cli.analysis import claims as cl

    return {1: ("=", 0.0), 2: ("<", cl.SMALL_ERROR_M), 3: ("<=", cl.FEW_SECONDS_S), 4: ("<", 1.0),
            5: ("<=", cl.SLIGHT_RATIO), 6: ("=", 2.0), 7: ("<", cl.BOUNDED_ERROR_M), 8: ("<", 1.0),
            9: ("<", cl.SMALL_ERROR_M)}.get(claim)


def stored_threshold(claim: dict) -> tuple[str, float] | None:
    """The threshold an audit document's claim entry was judged against (``threshold``, as
    the audit wrote it); documents written before it was stored take today's
    :func:`metric_threshold`."""
    if "threshold" not in claim:
        return metric_threshold(claim["id"])
    t = claim["threshold"]
    return None if t is None else (t["comparison"], t["value"])


# --------------------------------------------------------------------------- the audit file


@dataclass
class Axis:
    field: str
    values: list
    provenance: str
    where: str             # file:line of its entry
    base: Any = None       # the base point's value when the configs leave the field unset


@dataclass
class Map:
    axes: tuple[str, str]
    claims: list[int] | None   # None: every audited claim
    where: str


@dataclass
class AuditFile:
    path: Path
    claims: list[int]
    set: dict[str, Any]
    axes: dict[str, Axis]
    maps: list[Map]
    set_where: dict[str, str] = field(default_factory=dict)


#: the keys of an axis of an audit file
AXIS_KEYS = ("values", "provenance", "base")


def _empty_yaml(path: Path) -> bool:
    """Whether a file holds no YAML document (blank, or comments only)."""
    import yaml

    try:
        return yaml.safe_load(path.read_bytes()) is None
    except (yaml.YAMLError, OSError, ValueError):
        return False  # load_raw names what is wrong with it


def load_audit(path: str | Path) -> AuditFile:
    """Read and check an audit file's structure (each problem: one line with file:line)."""
    from tsnr_cli.config.loading import AUDIT_KEYS, file_kind, load_raw

    path = Path(path)
    if not path.is_file():
        raise ConfigError(f"{path}: no such audit file; run from the repository root or name one (example: tsnr "
                          "audit configs/paper/audit.yaml)")
    if _empty_yaml(path):  # load_raw's advice for an empty config (extends: base.yaml) is no audit's
        raise ConfigError(f"{path}: empty audit file (no claims, set, axes or maps); an audit scans at least one "
                          f"axis (example: configs/paper/audit.yaml)")
    raw = load_raw(path)
    data = raw.data

    def where(*key) -> str:
        for n in range(len(key), 0, -1):
            src = raw.sources.get(tuple(key[:n]))
            if src is not None:
                return f"{src[0]}:{src[1]}"
        return str(path)

    def fail(key: tuple, msg: str) -> ConfigError:
        return ConfigError(f"{where(*key)}: {'.'.join(map(str, key)) or '(top level)'}: {msg}")

    if file_kind(data) == "experiment":
        raise ConfigError(f"{path}: an experiment config, not an audit file; `tsnr run {path}` runs it, and "
                          f"`tsnr audit` takes a file of {', '.join(AUDIT_KEYS)} (example: tsnr audit "
                          "configs/paper/audit.yaml)")
    for key in data:
        if key not in AUDIT_KEYS:
            import difflib

            guess = difflib.get_close_matches(str(key), AUDIT_KEYS, n=1)
            hint = f"did you mean '{guess[0]}'?" if guess else f"valid keys: {', '.join(AUDIT_KEYS)}"
            raise fail((key,), f"unknown key; {hint}")
    claims = data.get("claims", list(range(1, 10)))
    if not (isinstance(claims, list) and claims and all(isinstance(c, int) and 1 <= c <= 9 for c in claims)):
        raise fail(("claims",), f"must be a list of claim numbers 1..9 (got {claims!r}; example: claims: [1, 2, 7])")
    sets = data.get("set") or {}
    if not isinstance(sets, dict):
        raise fail(("set",), "must map dotted config fields to values (example: set: {simulation.plant: discrete})")
    axes_raw = data.get("axes") or {}
    if not isinstance(axes_raw, dict) or not axes_raw:
        raise fail(("axes",), "must map dotted config fields to {values: [...], provenance: paper|ours|reconstruction} "
                   "(example: axes: {net.spacecraft_mass_kg: {values: [10, 20, 60], provenance: ours}})")
    axes = {}
    for name, spec in axes_raw.items():
        key = ("axes", name)
        if isinstance(spec, dict):
            for k in spec:  # a misspelt key is named (vals, bse read as the generic shape message)
                if k not in AXIS_KEYS:
                    import difflib

                    guess = difflib.get_close_matches(str(k), AXIS_KEYS, n=1)
                    raise fail(key + (k,), "unknown key; " + (f"did you mean '{guess[0]}'?" if guess else
                                                             f"an axis takes {', '.join(AXIS_KEYS)}"))
        if not isinstance(spec, dict) or "values" not in spec:
            raise fail(key, "must be {values: [...], provenance: paper|ours|reconstruction} and optionally base "
                       "(example: {values: [10, 20, 60], provenance: ours})")
        values = spec["values"]
        if not isinstance(values, list) or len(values) < 2 or len({json.dumps(v) for v in values}) != len(values):
            raise fail(key + ("values",), f"must list at least two distinct values (got {values!r})")
        if spec.get("provenance") not in PROVENANCES:
            raise fail(key + ("provenance",), f"must be one of {', '.join(PROVENANCES)} (got {spec.get('provenance')!r})")
        if name in sets:
            raise fail(key, "is also in set; an axis moves a field that set would fix")
        axes[name] = Axis(name, list(values), spec["provenance"], where(*key), spec.get("base"))
    maps = []
    for i, m in enumerate(data.get("maps") or []):
        key = ("maps", i)
        names, only = (m.get("axes"), m.get("claims")) if isinstance(m, dict) else (m, None)
        if not (isinstance(names, list) and len(names) == 2 and names[0] != names[1]):
            raise fail(key, "each map is two axes, [a, b] or {axes: [a, b], claims: [1, 2]} (example: "
                       "[net.spacecraft_mass_kg, controller.u_max_mps2])")
        for a in names:
            if a not in axes:
                import difflib

                near = difflib.get_close_matches(a, list(axes), n=1)
                # a misspelt axis is the likelier mistake than an undeclared one: name it
                hint = (f"; axes declares {near[0]} ({axes[near[0]].where}): is one of them misspelt?" if near
                        else "; declare it there first")
                raise fail(key, f"{a} is not declared under axes{hint}")
        if only is not None and not (isinstance(only, list) and set(only) <= set(claims)):
            raise fail(key + ("claims",), f"must list claims of the audit {claims} (got {only!r})")
        maps.append(Map((names[0], names[1]), only, where(*key)))
    return AuditFile(path, list(dict.fromkeys(claims)), dict(sets), axes, maps,
                     {k: where("set", k) for k in sets})


# --------------------------------------------------------------------------- numbers on an axis


def is_numeric(values) -> bool:
    return all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in values)


def is_integer(values, base) -> bool:
    """An integer field (the base point's value, from the schema, is an int): bisect on integers."""
    return isinstance(base, int) and not isinstance(base, bool) and all(isinstance(v, int) for v in values)


def is_geometric(values) -> bool:
    """An axis of positive numbers spanning a decade or more: bisect and measure in log."""
    return is_numeric(values) and min(values) > 0 and max(values) / min(values) >= 10.0


def distance(value, base, values) -> float:
    """How far a change moves an axis from its base: |log(value / base)| for positive numbers,
    |value - base| over the scanned range for other numbers, 1 for a categorical change."""
    if not is_numeric([value, base]):
        return 0.0 if value == base else 1.0
    if value > 0 and base > 0:
        return abs(math.log(value / base))
    span = max(values) - min(values)
    return abs(value - base) / span if span else 0.0


@dataclass
class Bracket:
    """A flip between ``lo`` and ``hi`` (verdicts ``holds_lo`` != ``holds_hi``), narrowed by
    bisection: the geometric mean for ``geometric`` axes, integers for ``integer`` ones."""

    lo: float
    hi: float
    holds_lo: bool
    holds_hi: bool
    geometric: bool
    integer: bool
    runs: int = 0
    probes: list = field(default_factory=list)   # (value, holds) of every bisection point

    def __post_init__(self):
        self.start = (self.lo, self.hi)   # the scanned neighbours it began from
        self.width0 = self._width()

    def _width(self) -> float:
        return math.log(self.hi / self.lo) if self.geometric else self.hi - self.lo

    def midpoint(self):
        mid = math.sqrt(self.lo * self.hi) if self.geometric else 0.5 * (self.lo + self.hi)
        return round(mid) if self.integer else mid

    @property
    def done(self) -> bool:
        if self.runs >= BISECT_RUNS or self._width() <= BISECT_FRACTION * self.width0:
            return True
        mid = self.midpoint()
        return not (min(self.lo, self.hi) < mid < max(self.lo, self.hi))

    def update(self, value, holds: bool) -> None:
        self.runs += 1
        self.probes.append((value, holds))
        if holds == self.holds_lo:
            self.lo = value
        else:
            self.hi = value

    @property
    def at(self) -> float:
        """The last bracket's midpoint (not rounded: a flip lies between two integers)."""
        return math.sqrt(self.lo * self.hi) if self.geometric else 0.5 * (self.lo + self.hi)


def bisect(lo, hi, holds: Callable[[Any], bool], geometric: bool = False, integer: bool = False) -> Bracket:
    """Narrow the flip between ``lo`` and ``hi`` with ``holds(value)``, one point at a time
    (the audit runs the points of all its flips together, round by round)."""
    b = Bracket(lo, hi, holds(lo), holds(hi), geometric, integer)
    while not b.done:
        v = b.midpoint()
        b.update(v, holds(v))
    return b


# --------------------------------------------------------------------------- what the verdicts say


def what_it_takes(scans: list[dict], maps: list[dict], base: dict) -> list[dict]:
    """For a claim that fails at the base point: every single-axis change that makes it
    hold (scan values and bisection points), nearest first, then the map cells where it holds
    although neither of the cell's two changes does alone, nearest first."""
    singles, holding = [], {}
    for s in scans:
        if s.get("skipped"):
            continue
        pts = list(zip(s["values"], s["holds"])) + [tuple(p) for f in s["flips"] for p in f.get("probes", [])]
        for v, ok in pts:
            holding.setdefault(s["axis"], {})[json.dumps(v)] = ok
            if ok and v != base[s["axis"]]:
                singles.append({"set": {s["axis"]: v}, "distance": distance(v, base[s["axis"]], s["values"])})
    cells = []
    for m in maps:
        if m.get("skipped"):
            continue
        (a, b), (va, vb) = m["axes"], m["values"]
        for i, x in enumerate(va):
            for j, y in enumerate(vb):
                alone = holding.get(a, {}).get(json.dumps(x)) or holding.get(b, {}).get(json.dumps(y))
                if m["holds"][i][j] and not alone and x != base[a] and y != base[b]:
                    cells.append({"set": {a: x, b: y},
                                  "distance": distance(x, base[a], va) + distance(y, base[b], vb)})
    key = lambda e: e["distance"]  # noqa: E731
    return _unique(sorted(singles, key=key)) + _unique(sorted(cells, key=key))


def _unique(entries: list[dict]) -> list[dict]:
    seen, out = set(), []
    for e in entries:
        k = json.dumps(e["set"], sort_keys=True)
        if k not in seen:
            seen.add(k)
            out.append(e)
    return out


def rests_on(scans: list[dict], base: dict) -> list[dict]:
    """For a claim that holds at the base point: each axis along which it flips within the
    scanned range, with its flip nearest the base (null for a categorical axis), nearest first."""
    out = []
    for s in scans:
        if s.get("skipped") or not s["flips"]:
            continue
        if all(f["at"] is None for f in s["flips"]):
            out.append({"axis": s["axis"], "nearest_flip": None, "distance": 1.0})
            continue
        d, at = min((distance(f["at"], base[s["axis"]], s["values"]), f["at"]) for f in s["flips"])
        out.append({"axis": s["axis"], "nearest_flip": at, "distance": d})
    out.sort(key=lambda e: e["distance"])
    return [{"axis": e["axis"], "nearest_flip": e["nearest_flip"]} for e in out]


# --------------------------------------------------------------------------- the runs


def _get(dump: dict, dotted: str):
    node = dump
    for part in dotted.split("."):
        if not isinstance(node, dict) or part not in node:
            return None
        node = node[part]
    return node


class Audit:
    """The runs an audit needs, planned and run round by round on one launcher.

    :meth:`ask` asks for a claim's verdict at a point (a dict of dotted fields on top of
    ``set``); :meth:`run_pending` validates and computes every point asked for since the
    last round in one :func:`~tsnr_cli.experiments.launcher.plan`; :meth:`verdict` reads it."""

    def __init__(self, audit: AuditFile, configs_dir: Path, out: Path, quick: bool, launcher, store, log=print):
        from tsnr_cli.analysis.claims import CLAIM_CONFIGS
        from tsnr_cli.config.loading import load_study
        from tsnr_cli.experiments.reproduce import QUICK_DURATION_S

        self.audit, self.configs_dir, self.out, self.quick = audit, Path(configs_dir), Path(out), quick
        self.launcher, self.store, self.log = launcher, store, log
        self.common = ({"simulation.duration_s": QUICK_DURATION_S} if quick else {})
        self.files = {n: self.configs_dir / CLAIM_CONFIGS[n] for n in audit.claims}
        for n, f in self.files.items():
            if not f.exists():
                raise TsnrError(f"{f}: claim {n}'s figure config not found; run from the repository root, or give the "
                                f"directory of the figure configs (example: --configs /path/to/tsnr/configs/paper)")
        # the fields each figure config varies itself tell its runs apart: not an axis of its claim
        self.varied = {n: sorted({k for s in load_study(f, {}) for k in s.overrides}) for n, f in self.files.items()}
        # a variant in set is the proposed method, as `tsnr reproduce --variant` makes it
        # (:func:`~tsnr_cli.experiments.reproduce.as_variant`): fig 8's "embedding on" is the
        # variant's own embedding, fig 13's other variants stay; every other key is applied as given
        self.variant = audit.set.get(VARIANT_KEY)
        self.fields = {k: v for k, v in audit.set.items() if k != VARIANT_KEY}
        if self.variant is not None:   # its value checked by the schema, with the audit file's line
            from tsnr_cli.experiments.reproduce import refuse_compared_variant

            refuse_compared_variant(self.variant, f"{audit.set_where[VARIANT_KEY]}: set.{VARIANT_KEY}: {self.variant}",
                                    "set: {controller.variant: dlmpc-certified}")
            first = self.files[audit.claims[0]]
            load_study(first, {VARIANT_KEY: self.variant}, origin=audit.set_where[VARIANT_KEY], axes_overridable=True)
        for key, w in audit.set_where.items():
            if key == VARIANT_KEY:
                continue
            for n in audit.claims:
                if any(fields_overlap(key, v) for v in self.varied[n]):
                    raise ConfigError(f"{w}: set.{key}: claim {n}'s figure config ({self.files[n].name}) varies "
                                      f"this field to tell its runs apart; leave it out of set or the claim out of claims")
        self._raw = {}                         # figure config -> its file as read once
        self.base_specs = {n: self._specs(n, {}, {}) for n in audit.claims}
        self.base_point = {}
        for name, ax in audit.axes.items():
            # a field the schema does not know is refused here, with the line of its axis
            self._specs(audit.claims[0], {name: ax.values[0]}, {name: ax.where})
            value = _get(self.base_specs[audit.claims[0]][0].config.model_dump(mode="json"), name)
            if ax.base is not None:
                # base stands in for a value the configs leave unset or symbolic (fbar: auto); one
                # against theirs would label as the base point runs that are not (they run theirs)
                if value is not None and not isinstance(value, str) and value != ax.base:
                    raise ConfigError(f"{ax.where}: axes.{name}.base: {ax.base!r}, but the figure configs set "
                                      f"{value!r}, which the base point's runs use; leave base out (it is for "
                                      f"fields the configs leave unset or symbolic, example: fbar_mps2 with "
                                      f"base: 0.01732)")
                value = ax.base
            if value is None:
                raise ConfigError(f"{ax.where}: axes.{name}: the configs leave this field unset, so the audit has "
                                  f"no base value for it; give one (example: base: {ax.values[0]!r})")
            self.base_point[name] = value
        self._verdicts: dict[str, Any] = {}   # point key -> Verdict (or the reason it cannot be judged)
        self._pending: dict[str, tuple[int, dict, dict]] = {}
        self.slots: dict[str, Any] = {}        # result path -> spec, every run the audit asked for
        self.keys: set[str] = set()            # distinct physics of those runs
        self.computed = 0

    def _specs(self, claim: int, point: dict, where: dict):
        from tsnr_cli.config.loading import load_raw, load_study

        file = self.files[claim]
        if file not in self._raw:
            self._raw[file] = load_raw(file)
        raw = self._raw[file]
        try:
            specs = load_study(file, {**self.common, **self.fields, **point}, raw=raw, axes_overridable=True)
        except ConfigError:
            # again key by key, so that the message names the audit file's line of the refused value
            for key, value in self.fields.items():
                load_study(file, {**self.common, key: value}, origin=self.audit.set_where[key], raw=raw,
                           axes_overridable=True)
            for key, value in point.items():
                load_study(file, {**self.common, **self.fields, key: value}, origin=where[key], raw=raw,
                           axes_overridable=True)
            raise
        if self.variant is None:
            return specs
        from tsnr_cli.experiments.reproduce import as_variant

        try:
            return [as_variant(spec, self.variant) for spec in specs]
        except ConfigError as exc:
            at = where[next(iter(point))] if point else self.audit.set_where[VARIANT_KEY]
            raise ConfigError(f"{at}: {exc}") from None

    def skip_reason(self, claim: int, axis: str) -> str | None:
        for v in self.varied[claim]:
            if fields_overlap(axis, v):
                return (f"claim {claim}'s figure config ({self.files[claim].name}) varies {v} to tell its runs "
                        f"apart, so it cannot be scanned for this claim")
        return None

    @staticmethod
    def _key(claim: int, point: dict) -> str:
        return json.dumps([claim, point], sort_keys=True)

    def ask(self, claim: int, point: dict, probe: bool = False) -> None:
        """Ask for the verdict of ``claim`` at ``point`` (validated and run by :meth:`run_pending`);
        ``probe``: a bisection point, which may be refused (the bracket then stops there)."""
        k = self._key(claim, point)
        if k in self._verdicts or k in self._pending:
            return
        where = {key: self.audit.axes[key].where for key in point}
        self._pending[k] = (claim, point, where, probe)

    def verdict(self, claim: int, point: dict):
        return self._verdicts[self._key(claim, point)]

    def run_pending(self, label: str) -> None:
        """Run every point asked for since the last round (one plan, every claim and scan
        together) and judge each claim there."""
        from tsnr_cli.experiments.cache import physics_key
        from tsnr_cli.experiments.launcher import plan
        from tsnr_cli.experiments.sweep import run_path

        points = {}
        for k, (claim, point, where, probe) in self._pending.items():
            try:
                specs = self._specs(claim, point, where)
            except ConfigError as exc:
                refused = [a for a in point if self.audit.axes[a].provenance == "reconstruction"]
                if not (refused or probe):
                    raise
                # the alternative reading of a garbled formula need not give a valid config, nor
                # a point between two valid values (a duration of 17.3205 s at dt 0.1 s failed
                # the whole audit after its first round)
                self._verdicts[k] = f"refused by validation: {exc}"
                continue
            paths = [run_path(s, self.out / "runs" / self.files[claim].stem) for s in specs]
            points[k] = (claim, paths)
            for s, p in zip(specs, paths):
                self.slots.setdefault(str(p), s)
                self.keys.add(physics_key(s))
        self._pending = {}
        todo = sorted({p for _, paths in points.values() for p in paths})
        if todo:
            specs = [self.slots[str(p)] for p in todo]
            pl = plan(specs, todo, reuse=True, store=self.store)
            self.log(f"{label}: {len(points)} verdicts, {len(todo)} result files ({len(pl.computed)} runs to compute, "
                     f"{len(pl.reused)} already here, {len(pl.copied)} copied from stored runs)")
            self.computed += len(pl.computed)
            failed = [oc for oc in pl.run(self.launcher) if oc.error]
            if failed:
                raise TsnrError(f"{len(failed)} runs of the audit failed; first: {failed[0].path}: {failed[0].error}")
        self._judge(points)

    def _judge(self, points: dict) -> None:
        from tsnr_cli.analysis.claims import CLAIMS
        from tsnr_cli.io.results import load_result

        for k, (claim, paths) in points.items():
            v = CLAIMS[claim - 1]([load_result(p) for p in paths])
            v.runs = [str(p) for p in paths]   # the files, for the document's links
            self._verdicts[k] = v


def _metric(v) -> dict:
    value = float(v.value)
    return {"name": METRIC_NAMES[v.number], "value": value if math.isfinite(value) else None, "measured": v.measured}


def run_audit(audit: AuditFile, configs_dir: Path, out: Path, quick: bool, launcher, store=None,
              screen: str | None = None, trajectories: int = 4, log=print) -> dict:
    """Every verdict the audit file asks for, as the JSON document of the README."""
    t0 = time.perf_counter()
    a = Audit(audit, configs_dir, out, quick, launcher, store, log)
    claims, axes = audit.claims, audit.axes
    scan_values = {}
    for name, ax in axes.items():
        vals = list(ax.values)
        base = a.base_point[name]
        if base not in vals:
            vals.append(base)
        scan_values[name] = sorted(vals) if is_numeric(vals) else ([base] + [v for v in vals if v != base])
    maps_of = {n: [m for m in audit.maps if m.claims is None or n in m.claims] for n in claims}

    # round 0: the base point, every scan value and every map cell of every claim
    for n in claims:
        a.ask(n, {})
        for name in axes:
            if a.skip_reason(n, name) is None:
                for v in scan_values[name]:
                    a.ask(n, {name: v})
        for m in maps_of[n]:
            if not any(a.skip_reason(n, x) for x in m.axes):
                for x in scan_values[m.axes[0]]:
                    for y in scan_values[m.axes[1]]:
                        a.ask(n, {m.axes[0]: x, m.axes[1]: y})
    a.run_pending("scans and maps")

    def holds_at(n, point):
        v = a.verdict(n, point)
        return None if isinstance(v, str) else v.reproduced

    # bisection rounds: every open bracket of every claim moves one point per round
    brackets = {}   # (claim, axis) -> list of Bracket
    for n in claims:
        for name in axes:
            vals = scan_values[name]
            if a.skip_reason(n, name) is not None or not is_numeric(vals):
                continue
            hs = [holds_at(n, {name: v}) for v in vals]
            brackets[(n, name)] = [Bracket(x, y, hx, hy, is_geometric(vals), is_integer(vals, a.base_point[name]))
                                   for x, y, hx, hy in zip(vals, vals[1:], hs, hs[1:])
                                   if hx is not None and hy is not None and hx != hy]
    for r in range(1, BISECT_RUNS + 1):
        open_ = [(n, name, b) for (n, name), bs in brackets.items() for b in bs if not b.done]
        if not open_:
            break
        for n, name, b in open_:
            a.ask(n, {name: b.midpoint()}, probe=True)
        a.run_pending(f"bisection round {r}")
        for n, name, b in open_:
            ok = holds_at(n, {name: b.midpoint()})
            if ok is None:
                b.runs = BISECT_RUNS
            else:
                b.update(b.midpoint(), ok)

    screening = {}
    if screen == "morris":
        screening = _morris(a, claims, axes, scan_values, trajectories)

    doc_claims = []
    for n in claims:
        base_v = a.verdict(n, {})
        scans = []
        for name, ax in axes.items():
            entry = {"axis": name, "provenance": ax.provenance, "values": scan_values[name], "holds": [],
                     "fragile": [], "metric": [], "flips": [], "files": [], "skipped": a.skip_reason(n, name)}
            if entry["skipped"] is None:
                vs = [a.verdict(n, {name: v}) for v in scan_values[name]]
                entry["values"] = [v for v, x in zip(scan_values[name], vs) if not isinstance(x, str)]
                refused = [f"{v!r}: {x}" for v, x in zip(scan_values[name], vs) if isinstance(x, str)]
                vs = [x for x in vs if not isinstance(x, str)]
                if refused:
                    entry["refused"] = refused
                entry.update(holds=[x.reproduced for x in vs], fragile=[bool(x.fragile) for x in vs],
                             metric=[_metric(x) for x in vs], files=[x.runs for x in vs])
                if (n, name) in brackets:
                    entry["flips"] = [{"between": list(b.start), "at": b.at, "probes": [list(p) for p in b.probes]}
                                      for b in brackets[(n, name)]]
                else:
                    entry["flips"] = [{"between": [x, y], "at": None, "probes": []}
                                      for x, y, hx, hy in zip(entry["values"], entry["values"][1:], entry["holds"],
                                                              entry["holds"][1:]) if hx != hy]
            scans.append(entry)
        maps = []
        for m in maps_of[n]:
            (x, y) = m.axes
            entry = {"axes": [x, y], "values": [scan_values[x], scan_values[y]], "holds": [], "metric": [],
                     "files": [], "skipped": next((r for r in (a.skip_reason(n, x), a.skip_reason(n, y)) if r), None)}
            if entry["skipped"] is None:
                cells = [[a.verdict(n, {x: vx, y: vy}) for vy in scan_values[y]] for vx in scan_values[x]]
                entry["holds"] = [[None if isinstance(c, str) else c.reproduced for c in row] for row in cells]
                entry["metric"] = [[None if isinstance(c, str) else _metric(c) for c in row] for row in cells]
                entry["files"] = [[[] if isinstance(c, str) else c.runs for c in row] for row in cells]
            maps.append(entry)
        threshold = metric_threshold(n)
        c = {"id": n, "text": base_v.claim,
             "threshold": None if threshold is None else {"comparison": threshold[0], "value": threshold[1]},
             "at_paper": {"holds": base_v.reproduced, "fragile": bool(base_v.fragile), "metric": _metric(base_v),
                          "files": base_v.runs},
             "scans": scans, "maps": maps,
             "what_it_takes": [] if base_v.reproduced else what_it_takes(scans, maps, a.base_point),
             "rests_on": rests_on(scans, a.base_point) if base_v.reproduced else []}
        if screen:
            c["screening"] = screening.get(n, [])
        doc_claims.append(c)
    return {"version": 1, "quick": quick, "set": dict(audit.set), "base_point": a.base_point, "claims": doc_claims,
            "runs": len(a.keys), "computed": a.computed, "wall_time_s": round(time.perf_counter() - t0, 1),
            "audit_file": str(audit.path), "code": code_id(),
            "configs_sha256": configs_fingerprint(configs_dir, audit.path)}


def code_id() -> dict:
    """The code an audit ran: tsnr's version and git commit ('-dirty' with local changes)."""
    from tsnr_cli.about import __version__
    from tsnr_cli.io.results import provenance

    return {"tsnr_version": __version__, "git_commit": provenance()["git_commit"]}


def configs_fingerprint(configs_dir: Path, audit_file: Path | None = None) -> str:
    """A hash of the texts of the figure configs (and what they extend) and the audit file:
    whether an audit was made of the configs ``tsnr reproduce`` now runs."""
    h = hashlib.sha256()
    configs_dir = Path(configs_dir)
    files = sorted(configs_dir.glob("*.yaml")) + sorted(configs_dir.parent.glob("*.yaml"))
    if audit_file is not None and Path(audit_file) not in files:
        files.append(Path(audit_file))
    for f in files:
        h.update(f.name.encode() + b"\0" + f.read_bytes() + b"\0")
    return h.hexdigest()


def require_salib() -> None:
    """Refuse ``--screen morris`` without SALib: the command checks it before any run (the
    screening comes after the scans, and it said so only after computing all of them)."""
    import importlib.util

    if importlib.util.find_spec("SALib") is None:
        raise TsnrError("--screen morris needs SALib: pip install '.[audit]' in tsnr's repository (or pip install SALib)")


def _morris(a: Audit, claims, axes, scan_values, trajectories: int) -> dict:
    """SALib's Morris screening of every claim's metric over the numeric axes it can be
    scanned on, within their scanned ranges (log-scaled for axes spanning a decade)."""
    require_salib()
    from SALib.analyze import morris as analyze
    from SALib.sample import morris as sample
    import numpy as np

    problems = {}
    for n in claims:
        names = [x for x in axes if a.skip_reason(n, x) is None and is_numeric(scan_values[x])]
        if len(names) < 2:
            continue
        geo = [is_geometric(scan_values[x]) for x in names]
        bounds = [[math.log10(min(scan_values[x])), math.log10(max(scan_values[x]))] if g
                  else [min(scan_values[x]), max(scan_values[x])] for x, g in zip(names, geo)]
        problem = {"num_vars": len(names), "names": names, "bounds": bounds}
        X = sample.sample(problem, trajectories, num_levels=4, seed=n)
        points = []
        for row in X:
            pt = {}
            for x, g, u in zip(names, geo, row):
                val = 10.0 ** u if g else float(u)
                pt[x] = int(round(val)) if is_integer(scan_values[x], a.base_point[x]) else float(val)
            points.append(pt)
            a.ask(n, pt)
        problems[n] = (problem, X, points)
    a.run_pending("Morris screening")
    out = {}
    for n, (problem, X, points) in problems.items():
        y = []
        for pt in points:
            v = a.verdict(n, pt)
            y.append(np.nan if isinstance(v, str) else float(v.value))
        si = analyze.analyze(problem, X, np.asarray(y), num_levels=4, seed=n)
        rows = [{"axis": x, "mu_star": _num(si["mu_star"][i]), "sigma": _num(si["sigma"][i])}
                for i, x in enumerate(problem["names"])]
        out[n] = sorted(rows, key=lambda r: -(r["mu_star"] if r["mu_star"] is not None else -1.0))
    return out


def _num(x) -> float | None:
    x = float(x)
    return x if math.isfinite(x) else None


def _fmt(v) -> str:
    return f"{v:.4g}" if isinstance(v, float) else str(v)


#: how many "rests on" / "would hold with" entries the overviews (terminal, PDF, HTML table)
#: list before "... and N more"; each claim's section of the HTML lists them all
SUMMARY_TOP = 4


def verdict_words(at_paper: dict) -> str:
    """'holds' or 'fails', with ' (fragile)' when the verdict hangs on the metric's choices:
    the one wording of the terminal summary, the PDF and the HTML."""
    return ("holds" if at_paper["holds"] else "fails") + (" (fragile)" if at_paper["fragile"] else "")


def more_text(n_more: int, where: str = "see the HTML") -> str:
    """What the overviews say of the entries they leave out ('' when none are)."""
    return f"... and {n_more} more ({where})" if n_more > 0 else ""


def outlook(c: dict, top: int = SUMMARY_TOP) -> tuple[str, str]:
    """What a claim's verdict at the base point rests on (when it holds) or what it would take
    (when it fails): (``"rests on"`` or ``"would hold with"``, the first ``top`` entries and
    how many more the HTML lists), the one wording of the terminal summary and the PDF."""
    if c["at_paper"]["holds"]:
        head, none = "rests on", "no scanned axis flips it"
        entries = [f"{r['axis']}" + ("" if r["nearest_flip"] is None else f" (flips at {_fmt(r['nearest_flip'])})")
                   for r in c["rests_on"]]
    else:
        head, none = "would hold with", "no scanned change"
        entries = [", ".join(f"{k} = {_fmt(v)}" for k, v in t["set"].items()) for t in c["what_it_takes"]]
    if not entries:
        return head, none
    # entries left out unsaid read as the whole list (controller.P of claims 3 and 4 was missing)
    more = more_text(len(entries) - top)
    return head, "; ".join(entries[:top] + ([more] if more else []))


def set_text(doc: dict) -> str:
    """What every run of the audit changed ('' when nothing): its runs are not the figure configs' own."""
    return ", ".join(f"{k}={v!r}" for k, v in (doc.get("set") or {}).items())


def format_summary(doc: dict, top: int = SUMMARY_TOP) -> str:
    """Per claim: the verdict at the base point and what it rests on or what it would take
    (the first ``top`` entries, and how many more the HTML lists)."""
    lines = []
    if doc.get("set"):
        lines.append("every run with set: " + set_text(doc))
    for c in doc["claims"]:
        lines.append(f"{c['id']}  {verdict_words(c['at_paper'])} at the base point  {c['text']}")
        head, entries = outlook(c, top)
        lines.append(f"   {head}: {entries}")
    lines.append(f"{doc['runs']} distinct runs ({doc['computed']} computed now), {doc['wall_time_s']:.0f} s")
    return "\n".join(lines)


def audit_link(configs_dir: Path, document_dir: Path, quick: bool, claims, audit_json: Path = DEFAULT_OUT / "audit.json"
               ) -> str | None:
    """The link from a document in ``document_dir`` to the audit's HTML, when the audit
    stored at ``audit_json`` is one of these runs: this code and these configs, the same
    mode (``quick``), every claim of ``claims``, and no ``set`` changing the figure configs'
    runs (a 2-s audit of two claims was linked as 'the audit of this code and these
    configs'); else None."""
    import os

    try:
        doc = json.loads(Path(audit_json).read_text())
        html, audit_file = Path(doc["html"]), Path(doc["audit_file"])
        same = (doc.get("code") == code_id() and audit_file.is_file()
                and doc.get("configs_sha256") == configs_fingerprint(configs_dir, audit_file)
                and doc.get("quick") == quick and doc.get("set") == {}
                and set(claims) <= {c["id"] for c in doc["claims"]})
    except (OSError, ValueError, KeyError, TypeError):
        return None
    return os.path.relpath(html.resolve(), Path(document_dir).resolve()) if same and html.is_file() else None
