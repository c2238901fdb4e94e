"""Small helpers shared by the numba kernels.

:func:`copy_into` stands in for slice assignment between arrays (``dst[:] = src``): for
every such statement numba compiles a shape-mismatch check whose error message formats
both shapes, and the string formatting it pulls in cost some 8 s of CPU of the 40 s that a
fresh install spent compiling the kernels of ``tsnr run configs/f3.yaml`` (measured with
numba 0.68). The kernels only copy between arrays of equal shape, so a plain loop is enough.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from tsnr_cli.kernel_cache import drop_if_stale


@njit(cache=True, inline="always")
def copy_into(dst, src):
    """``dst[...] = src`` for arrays of the same shape, element by element (exact)."""
    for idx in np.ndindex(src.shape):
        dst[idx] = src[idx]


# numba keys its cache on this file alone; kernels here may use the other kernel modules
drop_if_stale(globals())
