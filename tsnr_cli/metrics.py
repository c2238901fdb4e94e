"""Error signals and headline numbers computed from a stored :class:`~tsnr_cli.store.Result`."""

from __future__ import annotations

import numpy as np

from tsnr_cli.store import Result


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


def steady_window(res: Result, fraction: float = 0.3) -> slice:
    """The last ``fraction`` of the samples."""
    n = res["time"].shape[0]
    return slice(max(0, int(np.floor(n * (1.0 - fraction)))), n)


def _rms(err: np.ndarray) -> float:
    """sqrt(mean ||e||^2) over every axis-0 sample (and pair) of an error array (..., 3)."""
    return float(np.sqrt(np.mean(np.sum(err**2, axis=-1)))) if err.size else float("nan")


def _max(err: np.ndarray) -> float:
    return float(np.max(np.linalg.norm(err, axis=-1))) if err.size else float("nan")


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
    with np.errstate(over="ignore", invalid="ignore"):
        return _summary(res, window, settle_tol_m)


def _summary(res: Result, window: float, settle_tol_m: float) -> dict:
    cfg = res.config
    safety = cfg.get("safety", {})
    r_min, r_max = safety.get("r_min_m", float("nan")), safety.get("r_max_m", float("nan"))
    w = steady_window(res, window)
    ce, fe = centre_error(res), formation_errors(res)
    dist = res["distance"]
    dt = cfg.get("simulation", {}).get("dt_s", float(np.diff(res["time"][:2])[0]) if res["time"].size > 1 else 0.0)
    below = np.clip(r_min - dist, 0, None)
    above = np.clip(dist - r_max, 0, None)
    out = {
        "complete": res.complete,
        "steps": res.n_steps,
        "centre_rms_m": _rms(ce[w]),
        "centre_max_m": _max(ce[w]),
        "formation_rms_m": _rms(fe[w]),
        "formation_max_m": _max(fe[w]),
        "tracking_rms_m": _rms(tracking_errors(res)[w]),
        "settling_time_s": settling_time(res, settle_tol_m),
        "min_distance_m": float(dist.min()) if dist.size else float("nan"),
        "max_distance_m": float(dist.max()) if dist.size else float("nan"),
        "violation_samples": int(np.count_nonzero((below > 1e-9) | (above > 1e-9))),
        "violation_max_m": float(max(below.max(initial=0.0), above.max(initial=0.0))),
        "fuel_mps": (np.linalg.norm(res["input"], axis=-1).sum(axis=0) * dt).tolist(),
    }
    out["fuel_total_mps"] = float(np.sum(out["fuel_mps"]))
    if "solver/wall_time_s" in res:
        wall = np.asarray(res["solver/wall_time_s"], dtype=float)
        path = np.asarray(res["solver/path"])
        by_design = res.attrs.get("variant") == "auxiliary"  # uhat is the law: nothing falls back
        out.update({
            "solve_ms_median": float(np.median(wall) * 1e3) if wall.size else float("nan"),
            "solve_ms_p95": float(np.percentile(wall, 95) * 1e3) if wall.size else float("nan"),
            "solve_ms_max": float(wall.max() * 1e3) if wall.size else float("nan"),
            "optimal_count": int(np.count_nonzero(path == "optimal")),
            "relaxed_count": int(np.count_nonzero(path == "relaxed")),
            "auxiliary_count": int(np.count_nonzero(path == "auxiliary")),
            "fallback_count": 0 if by_design else int(np.count_nonzero(path != "optimal")),
            "solver_violation_max": float(np.nanmax(res["solver/violation"])) if res["solver/violation"].size else 0.0,
        })
    return out
