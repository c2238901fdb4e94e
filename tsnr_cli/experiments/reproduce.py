"""`tsnr reproduce`: run every figure's config, evaluate the nine claims, compare with the baseline.

The figure configs live in ``configs/paper``; ``--quick`` shortens every run to
:data:`QUICK_DURATION_S` (same physics) so that CI can afford the whole study. The recorded
verdicts (``configs/paper/baseline.json``, one set per mode) say which claims reproduced
when the baseline was last updated; a change of verdict either way fails the command,
because it means the model changed, unless the verdict is fragile (now or when recorded:
see :class:`tsnr_cli.analysis.claims.Verdict`), which is reported as a note.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

from tsnr_cli.errors import ConfigError, TsnrError

# figure config -> the figures its document draws (keys of tsnr_cli.report.document.FIGURES):
# what the paper's figure shows and what its claim is judged on. None: every figure, for the
# proposed method's own document (figs 3-7 and the diagnostics of why its claims fail);
# `tsnr report` of any document's files draws them all.
DOCUMENT_FIGURES = {
    "fig03-07_proposed.yaml": None,
    "fig08_embedding.yaml": ("centre-error", "tracking-error"),
    "fig09_delay.yaml": ("centre-error", "tracking-error", "safety"),
    "fig10_gamma.yaml": ("gamma-sensitivity", "estimation-error"),
    "fig11-12_disturbances.yaml": ("centre-error", "tracking-error", "estimation-error", "safety"),
    "fig13_variants.yaml": ("centre-error", "tracking-error", "safety", "inputs", "solver"),
    "fig14_trajectory2.yaml": ("trajectories", "net-snapshots", "centre-error", "safety"),
}
FIGURE_CONFIGS = tuple(DOCUMENT_FIGURES)
SENSITIVITY_CONFIGS = (
    "sensitivity_horizon.yaml",
    "sensitivity_umax.yaml",
    "sensitivity_amplitude.yaml",
    "sensitivity_plant.yaml",
)
QUICK_DURATION_S = 20.0
BASELINE_FILE = "baseline.json"


@dataclass
class Study:
    """The runs of one config file and where their results go."""

    config: Path
    specs: list
    paths: list[Path]


def load_studies(configs_dir: Path, names, out_dir: Path, quick: bool) -> list[Study]:
    from tsnr_cli.config.loading import load_study

    studies = []
    for name in names:
        path = configs_dir / name
        if not path.exists():
            raise TsnrError(f"{path}: figure config not found; run from the repository root or pass --configs DIR")
        specs = load_study(path, [f"simulation.duration_s={QUICK_DURATION_S}"] if quick else [])
        studies.append(Study(path, specs, [out_dir / f"{s.name}.h5" for s in specs]))
    return studies


def with_variant(studies: list[Study], variant: str) -> list[Study]:
    """The studies with ``variant`` as the proposed method (``tsnr reproduce --variant``):
    each run as :func:`as_variant` makes it."""
    out = []
    for st in studies:
        try:
            specs = [as_variant(spec, variant) for spec in st.specs]
        except ConfigError as exc:
            raise TsnrError(f"{st.config}: {exc}") from None
        out.append(Study(st.config, specs, st.paths))
    return out


def refuse_compared_variant(variant: str, where: str, example: str) -> None:
    """A variant fig 13 (claim 8) compares the proposed method with cannot take its place:
    ``tsnr reproduce --variant`` and an audit's ``set: {controller.variant: ...}`` refuse it
    alike (``where``: how the message names the value; ``example``: a valid one)."""
    from tsnr_cli.analysis.claims import COMPARED_VARIANTS

    if variant in COMPARED_VARIANTS:
        raise ConfigError(f"{where}: one of the methods fig 13 compares the proposed one with "
                          f"({', '.join(COMPARED_VARIANTS)}), so it cannot take its place; valid example: {example}")


def as_variant(spec, variant: str):
    """A run with ``variant`` as the proposed method: a run of ``dlmpc`` becomes a run of
    ``variant`` with everything else its config says, and an explicit ``controller.embedding:
    true`` (fig 8's "embedding on") becomes the variant's own embedding; the other variants'
    runs (fig 13, embedding off) stay as they are. The run's overrides record both changes,
    so that its file's config file and overrides run it again. ``tsnr reproduce --variant``
    and an audit's ``set: {controller.variant: ...}`` make their runs with it."""
    import dataclasses

    from tsnr_cli.config.checks import check_scenario
    from tsnr_cli.config.schema import VARIANT_PRESETS, ExperimentConfig

    if spec.config.controller.variant != "dlmpc":
        return spec
    data = spec.config.model_dump(exclude_unset=True)
    data["name"] = spec.config.name
    ctl = data.setdefault("controller", {})
    ctl["variant"] = variant
    changed = {"controller.variant": variant}
    if ctl.get("embedding") is True:
        ctl["embedding"] = changed["controller.embedding"] = VARIANT_PRESETS[variant][0]
    cfg = ExperimentConfig.model_validate(data)
    problem = check_scenario(cfg)
    if problem is not None:
        raise ConfigError(f"{spec.name} with {variant} as the proposed method: {problem[0]}: {problem[1]}")
    return dataclasses.replace(spec, config=cfg, overrides={**spec.overrides, **changed})


def format_side_by_side(paper, variant, name: str) -> str:
    """The nine claims judged with the paper's method and with ``name`` as the proposed method."""
    lines = [f"claim  paper's dlmpc     {name}"]
    for p, v in zip(paper, variant):
        def word(x):
            return ("holds" if x.reproduced else "fails") + (" (fragile)" if x.fragile else "")
        lines.append(f"{p.number:>5}  {word(p):<16}  {word(v):<16}  {p.claim}")
        lines.append(f"       paper:   {p.measured}")
        lines.append(f"       variant: {v.measured}")
    return "\n".join(lines)


def run_studies(studies: list[Study], launcher, force: bool, log=print,
                on_study_done=None, store=None) -> list:
    """Run every study's runs that are not already stored with the same config.

    ``on_study_done(study)`` is called as soon as all of a study's runs are stored (at once
    for a study with nothing to run), so that its document can be drawn while other runs
    go on. ``store``: a :class:`~tsnr_cli.experiments.cache.RunStore` shared with other
    commands. Returns the :class:`~tsnr_cli.experiments.launcher.Outcome` of every run.
    """
    from tsnr_cli.experiments.launcher import plan

    specs = [s for st in studies for s in st.specs]
    paths = [p for st in studies for p in st.paths]
    todo = plan(specs, paths, reuse=not force, store=store)
    if todo.reused:
        log(f"{len(todo.reused)} run{'s' if len(todo.reused) != 1 else ''} already stored with the same config: reused")
    # a missing run whose twin is stored (an interrupted study) is a copy, not a new run
    if todo.copied:
        log(f"{len(todo.copied)} run{'s' if len(todo.copied) != 1 else ''} stored as copies of stored runs with the "
            "same physics")
    computing = {str(paths[n]) for n in todo.computed} | {str(paths[c]) for t in todo.twins.values() for c in t}
    # a study is finished once each of its runs is computed or copied (copies come first)
    pending = computing | {str(paths[n]) for n in todo.copied}
    waiting = {id(st): {str(p) for p in st.paths if str(p) in pending} for st in studies}
    failed = set()

    def study_finished(st):
        if on_study_done is not None and id(st) not in failed:
            on_study_done(st)

    for st in studies:
        if not waiting[id(st)]:
            study_finished(st)
    for p in pending:
        Path(p).parent.mkdir(parents=True, exist_ok=True)
    if computing:
        log(f"running {len(computing)} runs ({len(todo.computed)} distinct, the others are copies) with "
            f"{launcher.jobs} job(s)")

    def done(oc):
        if str(oc.path) in computing:
            log(f"  {'FAILED: ' + oc.error if oc.error else 'done'}  {oc.path}")
        for st in studies:
            left = waiting[id(st)]
            if str(oc.path) in left:
                left.discard(str(oc.path))
                if oc.error:
                    failed.add(id(st))
                if not left:
                    study_finished(st)

    return todo.run(launcher, done)


def load_runs(studies: list[Study]) -> list:
    from tsnr_cli.io.results import load_result

    return [load_result(p) for st in studies for p in st.paths]


def read_baseline(configs_dir: Path) -> dict:
    path = configs_dir / BASELINE_FILE
    if not path.exists():
        return {}
    try:
        return json.loads(path.read_text())
    except json.JSONDecodeError as exc:
        raise TsnrError(f"{path}:{exc.lineno}: not valid JSON ({exc.msg})") from None


def compare_with_baseline(verdicts, baseline: dict, mode: str) -> tuple[list[str], list[str]]:
    """Messages for every claim whose verdict differs from the recorded one: ``(changes,
    notes)``. A change of a verdict that is fragile now or was fragile when recorded is a
    note, not a change: it cannot tell a changed model from chance."""
    recorded = baseline.get(mode, {})
    changes, notes = [], []
    for v in verdicts:
        old = recorded.get(str(v.number))
        if old is None:
            changes.append(f"claim {v.number}: no recorded verdict for mode {mode!r}")
        elif bool(old["reproduced"]) != v.reproduced:
            was = "reproduced" if old["reproduced"] else "did not reproduce"
            now = "reproduces" if v.reproduced else "does not reproduce"
            text = f"claim {v.number} {was} in the baseline and now {now} ({v.measured})"
            if v.fragile or old.get("fragile"):
                notes.append(f"{text}; the verdict is fragile, so this is not counted as a change")
            else:
                changes.append(text)
    return changes, notes


def baseline_entry(verdicts) -> dict:
    return {str(v.number): {"reproduced": v.reproduced, "value": v.value, "measured": v.measured,
                            "fragile": bool(v.fragile)} for v in verdicts}


def format_table(verdicts) -> str:
    """Claim, measured value, threshold and verdict, one block per claim (nothing truncated)."""
    lines = []
    for v in verdicts:
        lines.append(f"{v.number}  {'reproduced    ' if v.reproduced else 'NOT reproduced'}  {v.claim}")
        lines.append(f"   measured:  {v.measured}")
        lines.append(f"   threshold: {v.threshold}")
        if v.fragile:
            lines.append(f"   fragile:   {v.fragile}; read it as undecided")
    from tsnr_cli.analysis.claims import tally

    return "\n".join(lines + [tally(verdicts)])
