"""Computing a function of many rows once per distinct row: a flow's images of CEM's base
points (drawn, redrawn and scored again within one search) and its base points of latents
(a relabelled goal is a latent seen before)."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np


def rows_once(
    cache: dict[bytes, np.ndarray], rows: np.ndarray, compute: Callable[[np.ndarray], np.ndarray]
) -> np.ndarray:
    """``compute`` of each row of ``rows`` ``(n, dim)``, of the same shape, computing only
    the rows ``cache`` (row bytes -> result, filled here) does not hold yet, in one call."""
    keys = [row.tobytes() for row in rows]
    missing = [i for i, key in enumerate(keys) if key not in cache]
    if missing:
        cache.update(zip((keys[i] for i in missing), compute(rows[missing])))
    return np.array([cache[key] for key in keys]).reshape(rows.shape)
