"""Values as strict JSON takes them, for the commands' ``--json`` output."""

from __future__ import annotations

import math

import numpy as np


def json_ready(value):
    """``value`` with numpy scalars made Python ones, tuples and arrays lists, and every
    non-finite float None (``null``): json.dumps would write NaN and Infinity, which
    strict parsers (JavaScript, Go, serde) refuse."""
    if isinstance(value, dict):
        return {k: json_ready(v) for k, v in value.items()}
    if isinstance(value, (list, tuple, np.ndarray)):
        return [json_ready(v) for v in value]
    if isinstance(value, (bool, np.bool_)):
        return bool(value)
    if isinstance(value, (int, np.integer)):
        return int(value)
    if isinstance(value, (float, np.floating)):
        return float(value) if math.isfinite(value) else None
    return value
