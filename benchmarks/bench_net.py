"""Speed of the ``net`` plant: simulated seconds per wall-clock second.

The paper's net (SPEC 9) with the four spacecraft of SPEC 2, zero control and no
disturbance, 100 simulated seconds in control steps of 0.1 s (1000 calls of
:meth:`NetPlant.step`). Prints the sub-step, then for the grid fast path that the plant
uses and for the generic bodies+elements kernel (``NetPlant.generic_kernel``) the wall time
of each repeat, the median and the microseconds per sub-step. The two kernels alternate
repeat by repeat so that both see the same load on a shared machine.

Run: ``python benchmarks/bench_net.py [--repeats N] [--duration S] [--fast-only]``
"""

from __future__ import annotations

import argparse
import statistics
import time
from types import SimpleNamespace

import numpy as np

from tsnr_cli.plants.net import NetPlant

P0 = np.array([(0, -6, 5), (0, -5, -5.5), (0, 6, -5), (0.5, 5, 5)], dtype=float)


def paper_cfg():
    """Net values of SPEC 9 / paper table 1, automatic sub-step."""
    return SimpleNamespace(side_m=8.0, mesh_m=1.0, cable_length_m=3.0, cable_segments=1, density_kgpm3=1440.0,
                           youngs_modulus_pa=124e9, radius_m=0.005, damping_ratio=0.1, spacecraft_mass_kg=20.0,
                           substep_s=None, substep_safety=0.9, record_every=1)


def run_once(duration_s: float, dt: float = 0.1, generic: bool = False) -> tuple[float, NetPlant]:
    """Wall time [s] of one run of ``duration_s`` simulated seconds."""
    x = np.hstack([P0, np.zeros((4, 3))])
    plant = NetPlant(paper_cfg(), 7.2388e-5, dt, x, None)
    plant.generic_kernel = generic
    u = np.zeros((4, 3))
    f = np.zeros((4, 3))
    n_steps = int(round(duration_s / dt))
    start = time.perf_counter()
    for k in range(n_steps):
        x, _ = plant.step(k, k * dt, x, u, f)
        plant.records()
    return time.perf_counter() - start, plant


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--duration", type=float, default=100.0, help="simulated seconds per repeat")
    parser.add_argument("--fast-only", action="store_true", help="skip the generic kernel")
    args = parser.parse_args()
    kernels = [("grid fast path", False)] + ([] if args.fast_only else [("generic kernel", True)])
    for _, generic in kernels:
        run_once(0.2, generic=generic)  # compile (or load the numba cache) outside the timing
    walls = {name: [] for name, _ in kernels}
    for _ in range(args.repeats):
        for name, generic in kernels:
            wall, plant = run_once(args.duration, generic=generic)
            walls[name].append(wall)
    n_sub = plant.nsub * int(round(args.duration / plant.dt))
    print(f"sub-step {plant.substep_s:.4g} s ({plant.nsub} per control step), stability limit "
          f"{plant.h_limit:.4g} s")
    for name, _ in kernels:
        med = statistics.median(walls[name])
        print(f"{name}: wall times [s] " + ", ".join(f"{w:.3f}" for w in walls[name]))
        print(f"  median {med:.3f} s for {args.duration:g} s simulated: {args.duration / med:.1f} simulated s "
              f"per wall s, {med / n_sub * 1e6:.3f} us per sub-step")


if __name__ == "__main__":
    main()
