"""Turning analysis results into JSON documents (the model file, comparisons)."""

from __future__ import annotations

import numpy as np


def json_ready(obj):
    """A copy that ``json.dumps(allow_nan=False)`` accepts: numpy values become Python
    numbers, non-finite floats become None (JSON has no NaN)."""
    if isinstance(obj, dict):
        return {str(k): json_ready(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [json_ready(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return json_ready(obj.tolist())
    if isinstance(obj, (bool, np.bool_)):
        return bool(obj)
    if isinstance(obj, np.integer):
        return int(obj)
    if isinstance(obj, (float, np.floating)):
        return float(obj) if np.isfinite(obj) else None
    return obj
