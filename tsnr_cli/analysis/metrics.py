"""Error signals and headline numbers computed from a stored :class:`~tsnr_cli.io.results.Result`."""

from __future__ import annotations

import warnings

import numpy as np

from tsnr_cli.errors import AnalysisError, ResultFileError
from tsnr_cli.io.results import Result


def tracking_errors(res: Result) -> np.ndarray:
    """Per-spacecraft position error tau_i - p_i: (K+1, M, 3) [m]."""
    return res["reference"][..., :3] - res["state"][..., :3]


def centre_error(res: Result) -> np.ndarray:
    """Error of the geometric centre: mean over agents of tau_i - p_i, (K+1, 3) [m] (paper fig 5)."""
    return tracking_errors(res).mean(axis=1)


def formation_errors(res: Result) -> np.ndarray:
    """(p_i - p_j) - (d_i - d_j) for each neighbour pair: (K+1, P, 3) [m] (paper fig 6)."""
    pairs = np.array(res.pairs, dtype=int).reshape(-1, 2) - 1
    p = res["state"][..., :3]
    d = np.asarray(res["offsets"])
    return (p[:, pairs[:, 0]] - p[:, pairs[:, 1]]) - (d[pairs[:, 0]] - d[pairs[:, 1]])[None]


def reference_centre(res: Result) -> np.ndarray:
    """Reference of the geometric centre, mean over agents of tau_i - d_i: (K+1, 3) [m]."""
    ref = np.asarray(res["reference"], dtype=float)[..., :3]
    offsets = res.get("offsets")
    if offsets is not None:
        ref = ref - np.asarray(offsets, dtype=float)[None]
    return ref.mean(axis=1)


def estimation_errors(res: Result) -> np.ndarray:
    """Observer state-estimation error x_e = x - x_o: (K+1, M, 6) [m, m/s] (paper fig 7)."""
    if "observer/x_e" in res:
        return np.asarray(res["observer/x_e"], dtype=float)
    if "observer/x_o" in res:
        return np.asarray(res["state"], dtype=float) - np.asarray(res["observer/x_o"], dtype=float)
    raise ResultFileError(f"{res.path}: the run has no observer datasets (observer/x_e or observer/x_o)")


def cable_loads(res: Result) -> tuple[np.ndarray, np.ndarray]:
    """Per towing cable, both (K, cables) [N]: the magnitude of the force the net transmits
    to the cable's spacecraft, averaged over each control step (every snap of the cable
    shows in it, spread over its step), and the cable's tension at the step end (a sample:
    a snap shorter than a step can fall between two samples and not show at all)."""
    tension = np.asarray(res["net/cable_tension"], dtype=float)
    spacecraft = np.asarray(res.get("net/cable_spacecraft", np.arange(tension.shape[1])), dtype=int)
    force = np.linalg.norm(np.asarray(res["net/force_on_spacecraft"], dtype=float), axis=-1)
    return force[:, spacecraft], tension


def gamma_of(res: Result) -> float | None:
    """The scalar gamma of A_psi = gamma I, or None when A_psi is not a multiple of I."""
    a_psi = res.config.observer.a_psi
    if isinstance(a_psi, (int, float)) and not isinstance(a_psi, bool):
        return float(a_psi)
    if isinstance(a_psi, list) and a_psi and all(isinstance(v, (int, float)) for v in a_psi) and len(set(a_psi)) == 1:
        return float(a_psi[0])
    return None


def disturbance_estimates(res: Result) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Applied disturbance and the observer's estimate of it, aligned in time.

    The observer's ``-zeta(k)`` estimates ``B f``; ``f_hat(k) = pinv(B) (-zeta(k))``. It is
    computed from ``x_e(k)``, which holds the disturbance of step k-1 at the latest, so
    ``f_hat(k)`` is compared with ``f(k-1)``.

    Returns
    -------
    t : ndarray, shape (K-1,)
        Times t_k, k = 1..K-1 [s].
    f : ndarray, shape (K-1, M, 3)
        f(k-1) as applied by the plant [m/s^2].
    f_hat : ndarray, shape (K-1, M, 3)
        pinv(B) (-zeta(k)) [m/s^2].
    """
    for key in ("observer/zeta", "disturbance", "model/B"):
        if key not in res:
            raise ResultFileError(f"{res.path}: dataset {key!r} is missing; cannot compare the disturbance estimate")
    zeta = np.asarray(res["observer/zeta"], dtype=float)
    f = np.asarray(res["disturbance"], dtype=float)
    f_hat = np.einsum("ij,kmj->kmi", np.linalg.pinv(np.asarray(res["model/B"], dtype=float)), -zeta)
    n = min(zeta.shape[0], f.shape[0])
    return np.asarray(res["time"], dtype=float)[1:n], f[: n - 1], f_hat[1:n]


def closest_approach(res: Result) -> tuple[float, float, int]:
    """Smallest neighbour distance: (distance [m], time [s], pair index)."""
    d = np.asarray(res["distance"], dtype=float)
    k, n = np.unravel_index(int(np.argmin(d)), d.shape)
    return float(d[k, n]), float(res["time"][k]), int(n)


def violation_mask(res: Result) -> np.ndarray:
    """(K+1, P) True where a neighbour distance lies outside [R_min, R_max]."""
    r_min, r_max = res.config.safety.r_min_m, res.config.safety.r_max_m
    d = np.asarray(res["distance"], dtype=float)
    with np.errstate(invalid="ignore"):
        return (d < r_min - 1e-9) | (d > r_max + 1e-9)



def at_input_bound(res: Result) -> np.ndarray:
    """Which applied input components sit at the box, |u| >= u_max (to 1e-9 relative): (K, M, 3)."""
    return np.abs(np.asarray(res["input"], dtype=float)) >= res.config.controller.u_max_mps2 * (1 - 1e-9)


def solve_time_stats(wall_s) -> dict:
    """Median, 95th percentile and largest of solver wall times given in seconds, in ms (NaN
    when there are none), and their count: of one run (:func:`summary`) or pooled over many
    (the sweep report)."""
    w = np.asarray(wall_s, dtype=float)
    if not w.size:
        return {"n": 0, "median": float("nan"), "p95": float("nan"), "max": float("nan")}
    return {"n": int(w.size), "median": float(np.median(w) * 1e3), "p95": float(np.percentile(w, 95) * 1e3),
            "max": float(w.max() * 1e3)}


def check_window(fraction: float) -> float:
    """``fraction`` if it is a steady-state window, the last part of a run: 0 < fraction <= 1.

    Raises
    ------
    AnalysisError
        Otherwise (the window would hold no sample, or more than the run).
    """
    if not 0.0 < float(fraction) <= 1.0:
        raise AnalysisError(f"window = {fraction}: the steady-state window is a fraction of the run, "
                            "0 < window <= 1 (e.g. 0.3)")
    return float(fraction)


def steady_window(res: Result, fraction: float = 0.3) -> slice:
    """The last ``fraction`` of the samples (:func:`check_window`)."""
    check_window(fraction)
    n = res["time"].shape[0]
    return slice(max(0, int(np.floor(n * (1.0 - fraction)))), n)


def _rms(err: np.ndarray) -> float:
    """sqrt(mean ||e||^2) over every axis-0 sample (and pair) of an error array (..., 3)."""
    return float(np.sqrt(np.mean(np.sum(err**2, axis=-1)))) if err.size else float("nan")


def _max(err: np.ndarray) -> float:
    return float(np.max(np.linalg.norm(err, axis=-1))) if err.size else float("nan")


def tracking_rms(res: Result, window: float = 0.3) -> float:
    """Steady-state RMS of the per-spacecraft tracking error over the last ``window`` [m]."""
    return _rms(tracking_errors(res)[steady_window(res, window)])


def settling_time(res: Result, tolerance_m: float = 0.1) -> float:
    """First time after which ||centre error|| stays below ``tolerance_m``; nan if it never does."""
    norm = np.linalg.norm(centre_error(res), axis=-1)
    above = np.nonzero(norm > tolerance_m)[0]
    t = res["time"]
    if above.size == 0:
        return float(t[0])
    last = above[-1]
    return float(t[last + 1]) if last + 1 < t.shape[0] else float("nan")


#: the datasets :func:`summary` uses: ``summary(load_result(path, SUMMARY_KEYS))``
SUMMARY_KEYS = ("time", "state", "reference", "input", "distance", "distance_pairs", "offsets",
                "solver/wall_time_s", "solver/path", "solver/violation")


def summary(res: Result, window: float = 0.3, settle_tol_m: float = 0.1) -> dict:
    """Headline metrics of a run (steady state = the last ``window`` of it); a run that
    failed with absurd values gives inf without numpy's overflow warnings."""
    with np.errstate(over="ignore", invalid="ignore"), warnings.catch_warnings():
        if res.n_steps == 0:  # its per-step datasets are empty (numpy warns of their means); all nan
            warnings.simplefilter("ignore", RuntimeWarning)
        return _summary(res, window, settle_tol_m)


def _summary(res: Result, window: float, settle_tol_m: float) -> dict:
    cfg = res.config
    r_min, r_max = cfg.safety.r_min_m, cfg.safety.r_max_m
    w = steady_window(res, window)
    ce, fe = centre_error(res), formation_errors(res)
    dist = res["distance"]
    dt = cfg.simulation.dt_s
    below = np.clip(r_min - dist, 0, None)
    above = np.clip(dist - r_max, 0, None)
    out = {
        "complete": res.complete,
        "steps": res.n_steps,
        "centre_rms_m": _rms(ce[w]),
        "centre_max_m": _max(ce[w]),
        "formation_rms_m": _rms(fe[w]),
        "formation_max_m": _max(fe[w]),
        "tracking_rms_m": tracking_rms(res, window),
        "settling_time_s": settling_time(res, settle_tol_m),
        "min_distance_m": float(dist.min()) if dist.size else float("nan"),
        "max_distance_m": float(dist.max()) if dist.size else float("nan"),
        "violation_samples": int(np.count_nonzero(violation_mask(res))),
        "violation_max_m": float(max(below.max(initial=0.0), above.max(initial=0.0))),
        "fuel_mps": (np.linalg.norm(res["input"], axis=-1).sum(axis=0) * dt).tolist(),
    }
    out["fuel_total_mps"] = float(np.sum(out["fuel_mps"]))
    if "solver/wall_time_s" in res:
        wall = np.asarray(res["solver/wall_time_s"], dtype=float)
        path = np.asarray(res["solver/path"])
        by_design = res.is_auxiliary  # uhat is the law: nothing falls back
        times = solve_time_stats(wall)
        fallbacks = 0 if by_design else int(np.count_nonzero(path != "optimal"))
        out.update({
            "solve_ms_median": times["median"],
            "solve_ms_p95": times["p95"],
            "solve_ms_max": times["max"],
            "optimal_count": int(np.count_nonzero(path == "optimal")),
            "relaxed_count": int(np.count_nonzero(path == "relaxed")),
            "auxiliary_count": int(np.count_nonzero(path == "auxiliary")),
            "fallback_count": fallbacks,
            "fallback_share": fallbacks / path.size if path.size else float("nan"),
            "solver_violation_max": float(np.nanmax(res["solver/violation"])) if res["solver/violation"].size else 0.0,
        })
    if res.n_steps == 0:
        # stopped before its first step: the window is the initial sample alone, and numbers
        # from it (the initial error as a 'steady-state RMS') read as results in an index or JSON
        return {k: v if k in ("complete", "steps") else [float("nan")] * len(v) if isinstance(v, list) else float("nan")
                for k, v in out.items()}
    return out
