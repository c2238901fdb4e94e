"""Per-sub-step cost of the net kernels on the paper net: generic bodies+elements vs grid fast path.

Runs both kernels on the same paper net (SPEC 9, four spacecraft pulled outwards so that
the net is towed taut, then loose) for ``--steps`` control steps of 0.1 s, alternating the
kernels repeat by repeat so that both see the same machine load. Prints the median and
the smallest CPU time (process time, less sensitive to a shared machine than wall time)
per sub-step of each and the largest difference of their final states.

Run: ``python benchmarks/bench_net_kernel.py [--repeats N] [--steps K]``
"""

from __future__ import annotations

import argparse
import statistics
import time

import numpy as np

from tsnr_cli.plants.net import build_net, choose_substep

from bench_net import P0, paper_cfg


def make():
    lay = build_net(paper_cfg(), P0, 7.2388e-5)
    s = lay.system
    h_lim = s.stability_limit()[0]
    h, nsub = choose_substep(h_lim, 0.1, None, 0.9, 0.1)
    s.vel[:4] = 0.05 * (P0 - P0.mean(axis=0))
    return s, h, nsub


def run(generic: bool, steps: int):
    s, h, nsub = make()
    ext = np.zeros((4, 3))
    start = time.process_time()
    for k in range(steps):
        s.advance(0.1 * k, h, nsub, ext, None, generic=generic)
    cpu = time.process_time() - start
    return cpu / (steps * nsub), np.concatenate([s.pos.ravel(), s.vel.ravel()])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--steps", type=int, default=100)
    args = parser.parse_args()
    run(True, 1)
    run(False, 1)
    per = {True: [], False: []}
    final = {}
    for _ in range(args.repeats):
        for generic in (True, False):
            t, final[generic] = run(generic, args.steps)
            per[generic].append(t)
    for generic, name in ((True, "generic"), (False, "grid fast path")):
        print(f"{name:15s}: median {statistics.median(per[generic]) * 1e6:.3f}, min {min(per[generic]) * 1e6:.3f} "
              f"us CPU per sub-step ({', '.join(f'{t * 1e6:.3f}' for t in per[generic])})")
    print(f"largest |difference| of the final states: {np.max(np.abs(final[True] - final[False])):.3e}")


if __name__ == "__main__":
    main()
