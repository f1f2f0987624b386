"""The fluid's time schemes (``numerics.time_scheme``) and the rates they imply.

``euler`` is backward Euler; ``bdf2`` the second-order backward differences
``dy/dt ~ (3 y_n+1 - 4 y_n + y_n-1) / (2 dt)`` (OpenFOAM's ``backward``), started by one
backward-Euler step. OpenFOAM's moving-mesh fluxes follow the same scheme, so the exit
flow of a step equals the cavity's volume loss rate in that scheme's differences.
"""

from __future__ import annotations

import numpy as np

#: Scene values of ``numerics.time_scheme``.
TIME_SCHEMES = ("euler", "bdf2")


def rate_terms(scheme: str, old: np.ndarray, older: np.ndarray | None) -> tuple[float, np.ndarray]:
    """``(c0, h)`` with ``dy/dt ~ (c0 y_n+1 - h) / dt`` from ``y_n`` (``old``) and, for
    ``bdf2``, ``y_n-1`` (``older``; None on the first step: backward Euler)."""
    if scheme not in TIME_SCHEMES:
        raise ValueError(f"time scheme: one of {TIME_SCHEMES}, got {scheme!r}")
    if scheme == "euler" or older is None:
        return 1.0, old
    return 1.5, 2.0 * old - 0.5 * older


def history_rates(scheme: str, y: np.ndarray, dt: float) -> np.ndarray:
    """Rates ``dy/dt`` at samples 1..n of a history ``y`` at a constant step ``dt`` (s),
    as the scheme discretises them (sample 1 by backward Euler)."""
    y = np.asarray(y, dtype=float)
    rates = np.diff(y) / dt
    if scheme == "bdf2":
        rates[1:] = (1.5 * y[2:] - 2.0 * y[1:-1] + 0.5 * y[:-2]) / dt
    elif scheme != "euler":
        raise ValueError(f"time scheme: one of {TIME_SCHEMES}, got {scheme!r}")
    return rates
