"""The paper's nine claims (its section 4) as small functions of stored runs with stated thresholds.

Each claim takes the loaded results of the figure config it is judged on
(:data:`CLAIM_CONFIGS`) and returns a :class:`Verdict`; inside a figure's study it tells
the runs apart by the overrides each one stored (``controller.variant``,
``communication.delay_steps``, ...), never by run names. The thresholds are ours (the
paper gives none) and are stated with every verdict.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

from tsnr_cli.analysis.metrics import estimation_errors, steady_window, summary, tracking_errors, tracking_rms
from tsnr_cli.io.results import Result

#: "small neighbourhood" of claims 2 and 9: steady-state RMS below this [m]
SMALL_ERROR_M = 0.1
#: "bounded" of claim 7: steady-state max tracking error below this [m]
BOUNDED_ERROR_M = 1.0
#: "within a few seconds" of claim 3
FEW_SECONDS_S = 5.0
#: "only slightly" of claim 5: delayed / undelayed steady-state tracking RMS at most this
SLIGHT_RATIO = 1.25
#: settling metric of claims 3 and 6: the error has settled once it no longer exceeds
#: SETTLE_FACTOR x its peak over the last SETTLE_WINDOW of the run
SETTLE_FACTOR, SETTLE_WINDOW = 2.0, 0.3
#: the other choices of (factor, window) a settling verdict is re-judged with: when they
#: disagree, the verdict hangs on the metric rather than on the runs (on the net, on when a
#: cable snaps taut) and is marked fragile
SETTLE_ALTERNATIVES = tuple((f, w) for f in (1.5, 2.0, 3.0) for w in (0.2, 0.3, 0.4))
#: ratio claims (4, 5, 8): a verdict that moving its ratios by this fraction either way
#: reverses is marked fragile. Replacing the net integrator by another second-order one
#: with a longer stable sub-step moved these ratios by up to 0.7 % and flipped claim 4
#: (1.004 -> 0.997): closer to the threshold than that, the runs cannot decide
RATIO_MARGIN = 0.01
SETTLE_FRAGILE = ("another choice of the settling metric's factor (1.5, 2, 3) or window (0.2, 0.3, 0.4) "
                  "gives the other verdict")
UNTIMED_FRAGILE = ("the estimation error never exceeds its settling level (the observer starts on the true "
                   "state), so there is no convergence to time and 0.0 s tests nothing")
RATIO_FRAGILE = (f"a ratio within {RATIO_MARGIN:.0%} of its threshold decides it; a change of the net "
                 "integrator moves the ratios that much")


@dataclass
class Verdict:
    number: int
    claim: str
    measured: str
    threshold: str
    reproduced: bool
    value: float  # the headline number (for golden comparisons)
    runs: list[str]
    #: why the verdict is undecided (empty when it is not): it changes under another
    #: reasonable choice of the metric's parameters (SETTLE_ALTERNATIVES) or it hangs on a
    #: ratio within RATIO_MARGIN of the threshold
    fragile: str = ""

    def to_dict(self) -> dict:
        return asdict(self)


def tally(verdicts) -> str:
    """'2 of 9 claims reproduce, 3 undecided (fragile), 4 not reproduced': a fragile verdict is
    read as undecided whichever way it went, so it is not counted as reproduced (the
    summary's '5 of 9 reproduce' counted three such)."""
    sure = [v for v in verdicts if not v.fragile]
    ok = sum(v.reproduced for v in sure)
    return (f"{ok} of {len(verdicts)} claims reproduce, {len(verdicts) - len(sure)} undecided (fragile), "
            f"{len(sure) - ok} not reproduced")


def estimation_error_norm(res: Result) -> np.ndarray:
    """Largest position estimation error over the spacecraft, ||p - p_o||, per sample [m]."""
    return np.linalg.norm(estimation_errors(res)[..., :3], axis=-1).max(axis=1)


def convergence_time(res: Result, window: float = SETTLE_WINDOW, factor: float = SETTLE_FACTOR) -> float:
    """First time after which the estimation error stays below ``factor`` x its steady-state peak.

    The steady level is the largest error in the last ``window`` of the run; the error has
    converged once it no longer leaves ``factor x`` that level (plus 1 um to ignore round-off).
    """
    err = estimation_error_norm(res)
    level = factor * float(err[steady_window(res, window)].max()) + 1e-6
    above = np.nonzero(err > level)[0]
    t = res["time"]
    return float(t[0]) if above.size == 0 else float(t[min(above[-1] + 1, t.size - 1)])


def oscillation(res: Result, window: float = SETTLE_WINDOW) -> float:
    """Steady-state RMS of the estimation error's step-to-step change [m] (how much it rings)."""
    err = estimation_errors(res)[steady_window(res, window), :, :3]
    return float(np.sqrt(np.mean(np.sum(np.diff(err, axis=0) ** 2, axis=-1))))


#: the figure config (configs/paper/) whose runs each claim is judged on
CLAIM_CONFIGS = {1: "fig03-07_proposed.yaml", 2: "fig03-07_proposed.yaml", 3: "fig03-07_proposed.yaml",
                 4: "fig08_embedding.yaml", 5: "fig09_delay.yaml", 6: "fig10_gamma.yaml",
                 7: "fig11-12_disturbances.yaml", 8: "fig13_variants.yaml", 9: "fig14_trajectory2.yaml"}


def _only(results: list[Result]) -> Result:
    if len(results) != 1:
        raise ValueError(f"expected the one run of a single-run figure config, got {len(results)}")
    return results[0]


def _by(results: list[Result], key: str) -> dict:
    """The runs of one study keyed by the value each stored for the override ``key``."""
    out = {}
    for res in results:
        if key not in res.overrides:
            raise ValueError(f"{res.path}: the run does not set {key}, which tells the runs of its figure apart")
        out[res.overrides[key]] = res
    return out


def _name(res: Result) -> str:
    return str(res.attrs.get("name", res.path))


def claim1(runs):
    res = _only(runs)
    s = summary(res)
    ok = s["violation_samples"] == 0
    return Verdict(1, "under f3 with the net, all neighbour distances stay inside [R_min, R_max] (figs 3-6)",
                   f"distance in [{s['min_distance_m']:.3f}, {s['max_distance_m']:.3f}] m, {s['violation_samples']} "
                   f"violating samples (largest {s['violation_max_m']:.3f} m)",
                   "0 violating samples", ok, float(s["violation_samples"]), [_name(res)])


def claim2(runs):
    res = _only(runs)
    s = summary(res)
    worst = max(s["centre_rms_m"], s["formation_rms_m"])
    return Verdict(2, "centre and formation errors converge to a small neighbourhood (figs 5-6)",
                   f"steady-state RMS: centre {s['centre_rms_m']:.4f} m, formation {s['formation_rms_m']:.4f} m",
                   f"both < {SMALL_ERROR_M} m", worst < SMALL_ERROR_M, worst, [_name(res)])


def _fragile(judge) -> str:
    """SETTLE_FRAGILE when ``judge(factor, window)`` gives more than one verdict over
    SETTLE_ALTERNATIVES, else ''."""
    return SETTLE_FRAGILE if len({bool(judge(f, w)) for f, w in SETTLE_ALTERNATIVES}) > 1 else ""


def ratio_fragile(judge, ratios) -> str:
    """RATIO_FRAGILE when ``judge`` (all ratios below a threshold) decides differently with
    every ratio RATIO_MARGIN lower and with every ratio RATIO_MARGIN higher, else ''."""
    low = judge([r * (1.0 - RATIO_MARGIN) for r in ratios])
    high = judge([r * (1.0 + RATIO_MARGIN) for r in ratios])
    return RATIO_FRAGILE if bool(low) != bool(high) else ""


def decisive(value: float, threshold: float | None, digits: int = 3, style: str = "f") -> str:
    """``value`` with ``digits`` decimals (``style`` "g": significant digits), or more where
    fewer would print the threshold itself (a ratio of 0.99999994 against '< 1' read 'ratio
    1.000' in a claim that holds); ``threshold`` None: ``digits`` as they are."""
    for d in range(digits, 18):
        text = f"{value:.{d}{style}}"
        if threshold is None or float(text) != threshold or value == threshold:
            return text
    return repr(value)


def _untimed(res: Result, t: float) -> bool:
    """Whether a settling time is the run's start because the error never left its level."""
    return t == float(res["time"][0])


def _settles(res: Result, t: float) -> str:
    return f"settles after {t:.1f} s" + (" (never above its settling level)" if _untimed(res, t) else "")


def claim3(runs):
    res = _only(runs)
    t = convergence_time(res)
    # an error that never left its level (20-s runs: the observer starts on the true state
    # and the transients come later) gives 0.0 s, which holds without testing anything
    fragile = UNTIMED_FRAGILE if _untimed(res, t) else _fragile(
        lambda f, w: convergence_time(res, w, f) <= FEW_SECONDS_S)
    return Verdict(3, "the observer estimation error converges within a few seconds (fig 7)",
                   f"estimation error {_settles(res, t)}", f"<= {FEW_SECONDS_S:g} s", t <= FEW_SECONDS_S, t,
                   [_name(res)], fragile)


def claim4(runs):
    by = _by(runs, "controller.embedding")
    # "on" is true, or the mode a variant's preset embeds with ("horizon" under --variant
    # dlmpc-certified, whose fig 8 run records it), against the run with it off
    off = by[False]
    on = next(res for value, res in by.items() if value is not False)
    r_on, r_off = tracking_rms(on), tracking_rms(off)
    ratio = r_on / r_off

    def judge(rs):
        return rs[0] < 1.0

    return Verdict(4, "with observer embedding the steady-state tracking error is smaller than without (fig 8)",
                   f"tracking RMS {r_on:.4f} m with, {r_off:.4f} m without (ratio {decisive(ratio, 1.0)})", "ratio < 1",
                   judge([ratio]), ratio, [_name(on), _name(off)], ratio_fragile(judge, [ratio]))


def claim5(runs):
    by = _by(runs, "communication.delay_steps")
    d0, d2 = by[0], by[2]
    r0, r2 = tracking_rms(d0), tracking_rms(d2)
    ratio = r2 / r0

    def judge(rs):
        return rs[0] <= SLIGHT_RATIO

    return Verdict(5, "a 2-step delay degrades tracking only slightly (fig 9)",
                   f"tracking RMS {r2:.4f} m with D = 2, {r0:.4f} m with D = 0 (ratio {decisive(ratio, SLIGHT_RATIO)})",
                   f"ratio <= {SLIGHT_RATIO}", judge([ratio]), ratio, [_name(d0), _name(d2)],
                   ratio_fragile(judge, [ratio]))


def claim6(runs):
    by = _by(runs, "observer.a_psi")
    gammas = sorted(by)
    rs = [by[g] for g in gammas]
    t = [convergence_time(r) for r in rs]
    osc = [oscillation(r) for r in rs]
    faster = all(a <= b for a, b in zip(t, t[1:]))
    rings_more = all(a >= b for a, b in zip(osc, osc[1:]))

    def judge(f, w):
        tw = [convergence_time(r, w, f) for r in rs]
        ow = [oscillation(r, w) for r in rs]
        return all(a <= b for a, b in zip(tw, tw[1:])) and all(a >= b for a, b in zip(ow, ow[1:]))

    measured = ", ".join(f"gamma {g:g}: {_settles(r, ti)}, oscillation {o:.2e} m" for g, r, ti, o in zip(gammas, rs, t, osc))
    return Verdict(6, "smaller gamma converges faster but oscillates more (fig 10)", measured,
                   "settling time non-decreasing and oscillation non-increasing in gamma", faster and rings_more,
                   float(faster) + float(rings_more), [_name(r) for r in rs], _fragile(judge))


def claim7(runs):
    by = _by(runs, "disturbance.kind")
    kinds = sorted(by)
    maxes = {k: summary(by[k])["centre_max_m"] for k in kinds}
    track = {k: float(np.max(np.linalg.norm(tracking_errors(by[k])[steady_window(by[k])], axis=-1))) for k in kinds}
    worst = max(track.values())
    measured = ", ".join(f"{k}: max {track[k]:.3f} m" for k in kinds)
    return Verdict(7, "errors stay bounded under f1, f2 and f3 (figs 11-12)", measured + " (steady-state, per spacecraft)",
                   f"all < {BOUNDED_ERROR_M} m and finite", bool(np.isfinite(worst) and worst < BOUNDED_ERROR_M and all(np.isfinite(list(maxes.values())))),
                   worst, [_name(by[k]) for k in kinds])


#: the paper's methods the proposed one is compared with in fig 13 (claim 8)
COMPARED_VARIANTS = ("dlmpc-nominal", "dmpc", "auxiliary")


def claim8(runs):
    by = _by(runs, "controller.variant")
    rms = {v: tracking_rms(by[v]) for v in sorted(by)}
    # the proposed method: dlmpc, or the variant `tsnr reproduce --variant` put in its place
    proposed = next(v for v in rms if v not in COMPARED_VARIANTS)
    prop = rms[proposed]
    ratios = {k: prop / v for k, v in rms.items() if k != proposed}
    measured = ", ".join(f"vs {k}: {decisive(r, 1.0)}" for k, r in ratios.items()) + f" ({proposed} tracking RMS {prop:.4f} m)"

    def judge(rs):
        return all(r < 1.0 for r in rs)

    return Verdict(8, "the proposed method beats standard DLMPC, DMPC and the auxiliary law (fig 13)",
                   "ratio of tracking RMS " + measured, "every ratio < 1", judge(ratios.values()),
                   max(ratios.values()), [_name(by[v]) for v in sorted(by)],
                   ratio_fragile(judge, list(ratios.values())))


def claim9(runs):
    res = _only(runs)
    s = summary(res)
    ok = s["violation_samples"] == 0 and s["centre_rms_m"] < SMALL_ERROR_M
    return Verdict(9, "trajectory 2 is tracked with the constraints held (fig 14)",
                   f"centre RMS {s['centre_rms_m']:.4f} m, {s['violation_samples']} violating samples, distance in "
                   f"[{s['min_distance_m']:.3f}, {s['max_distance_m']:.3f}] m",
                   f"centre RMS < {SMALL_ERROR_M} m and 0 violations", ok, s["centre_rms_m"], [_name(res)])


CLAIMS = (claim1, claim2, claim3, claim4, claim5, claim6, claim7, claim8, claim9)


def by_figure_config(results) -> dict[str, list[Result]]:
    """Loaded runs grouped by the file name of the figure config each one came from."""
    from pathlib import Path

    groups: dict[str, list[Result]] = {}
    for res in results:
        groups.setdefault(Path(str(res.attrs.get("config_file", ""))).name, []).append(res)
    return groups


def evaluate(results) -> list[Verdict]:
    """Every claim's verdict from the loaded runs of the figure configs (any order)."""
    groups = by_figure_config(results)
    return [claim(groups.get(CLAIM_CONFIGS[n], [])) for n, claim in enumerate(CLAIMS, start=1)]


def claims_of(config_name: str, results) -> list[Verdict]:
    """The verdicts of the claims judged on figure config ``config_name`` (a file name of
    configs/paper), from its loaded runs; none for a config no claim is judged on."""
    return [claim(results) for n, claim in enumerate(CLAIMS, start=1) if CLAIM_CONFIGS[n] == config_name]
