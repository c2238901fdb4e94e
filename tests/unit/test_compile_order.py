"""Regression: a kernel's rounding must not depend on which kernel a process compiled first.

numba compiles a function that several kernels call (not inline) once per process, with the
fastmath options of the first caller it compiled for (numba issue 7168). The disturbance's
phasor functions were such callees of both the net kernels (fastmath "contract") and
``continuous_accel`` (no fastmath), so a process that compiled ``continuous_accel`` first
(``tsnr warmup``, a worker warming up) built a net kernel without fused multiply-adds in the
disturbance, and a chaotic f3 net run ended up to 0.08 m away from the same run elsewhere.
"""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap

SCRIPT = textwrap.dedent('''
    import hashlib, sys
    from types import SimpleNamespace
    import numpy as np
    from tsnr_cli import kernel_compile
    from tsnr_cli.model.disturbances import Disturbance, component_tables
    from tsnr_cli.plants.net import NetPlant

    for name in sys.argv[1:]:
        kernel_compile.compile_kernel(name)
    cfg = SimpleNamespace(side_m=8.0, mesh_m=1.0, cable_length_m=3.0, cable_segments=1, density_kgpm3=1440.0,
                          youngs_modulus_pa=124e9, radius_m=0.005, damping_ratio=0.1, spacecraft_mass_kg=20.0,
                          substep_s=None, substep_safety=0.9, record_every=1)
    terms, comps = component_tables("f3", clip=0.01)
    dist = Disturbance(4, terms, comps, 0.0, np.zeros(3), 0, 0.017)
    pos = np.array([(0, -6, 5), (0, -5, -5.5), (0, 6, -5), (0.5, 5, 5)], dtype=float)
    x = np.hstack([pos, np.full((4, 3), 0.001)])
    plant = NetPlant(cfg, 7.2388e-5, 0.1, x, dist)
    digest = hashlib.sha256()
    for k in range(10):
        x, f = plant.step(k, 0.1 * k, x, np.full((4, 3), 0.01), np.zeros((4, 3)))
        digest.update(x.tobytes() + f.tobytes())
    for k in range(1000):
        digest.update(dist.continuous(0.1 * k, x[:, 3:]).tobytes())
    print(digest.hexdigest())
''')


def _run(tmp_path, tag, kernels):
    env = {**os.environ, "NUMBA_CACHE_DIR": str(tmp_path / tag)}
    out = subprocess.run([sys.executable, "-c", SCRIPT, *kernels], env=env, capture_output=True, text=True,
                         check=True)
    return out.stdout.strip()


def test_net_and_disturbance_kernels_round_the_same_whatever_compiles_first(tmp_path):
    net_first = _run(tmp_path, "net-first", ["net_kernel.advance_grid", "disturbances.continuous_accel"])
    disturbance_first = _run(tmp_path, "disturbance-first", ["disturbances.continuous_accel",
                                                             "net_kernel.advance_grid"])
    assert net_first == disturbance_first
