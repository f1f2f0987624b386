"""Predictors: the first coupling iterate of a time step from the last accepted ones."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np


def predict(previous: Sequence[np.ndarray], order: int) -> np.ndarray:
    """Extrapolate the next step's interface displacement from the last accepted ones.

    ``previous`` is newest last; the order drops to what the history allows.
    """
    k = min(order, len(previous) - 1)
    if k <= 0:
        return previous[-1].copy()
    if k == 1:
        return 2.0 * previous[-1] - previous[-2]
    return 3.0 * previous[-1] - 3.0 * previous[-2] + previous[-3]
