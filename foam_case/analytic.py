"""Exact laminar flow in a rectangular duct: references for verification and estimates.

The duct has half-widths ``a`` (x) and ``b`` (y); the series is the classical one
(e.g. White, *Viscous Fluid Flow*, eq. 3-48):

    Q = (4 a^3 b / (3 mu)) (-dp/dz) [1 - (192 a / (pi^5 b)) sum_{n odd} tanh(n pi b / (2 a)) / n^5]

for the full section, a <= b (the formula is symmetric in use: the smaller half-width is
taken as ``a``).
"""

from __future__ import annotations

import numpy as np

__all__ = ["duct_flow_rate", "duct_resistance", "squeeze_centre_pressure"]


def _shape_factor(a: float, b: float, terms: int = 200) -> float:
    a, b = min(a, b), max(a, b)
    n = np.arange(1, 2 * terms, 2, dtype=float)
    return float(1.0 - 192.0 * a / (np.pi**5 * b) * np.sum(np.tanh(n * np.pi * b / (2.0 * a)) / n**5))


def _check_positive(**values: float) -> None:
    for name, v in values.items():
        if not (np.isfinite(v) and v > 0):
            raise ValueError(f"{name} must be finite and > 0, got {v}")


def duct_resistance(a: float, b: float, mu: float, quarter: bool = True) -> float:
    """Hydraulic resistance per length R' = (-dp/dz) / Q (Pa s / m^4).

    Parameters
    ----------
    a, b : float
        Half-widths of the full rectangular section (m).
    mu : float
        Dynamic viscosity (Pa s).
    quarter : bool
        Resistance of the quarter section (x > 0, y > 0) carrying a quarter of the flow,
        i.e. four times that of the full section.
    """
    _check_positive(a=a, b=b, mu=mu)
    lo, hi = min(a, b), max(a, b)
    r_full = 3.0 * mu / (4.0 * lo**3 * hi * _shape_factor(a, b))
    return 4.0 * r_full if quarter else r_full


def duct_flow_rate(a: float, b: float, mu: float, dp_dz: float, quarter: bool = True) -> float:
    """Flow rate (m^3/s) for a pressure gradient ``dp_dz`` (Pa/m); positive for dp_dz < 0."""
    return -dp_dz / duct_resistance(a, b, mu, quarter)


def squeeze_centre_pressure(a: float, b: float, mu: float, area_loss_rate: float, length: float) -> float:
    """Lubrication centre pressure p(0) = R' q L^2 / 2 (Pa) of a duct closed at z = 0.

    ``area_loss_rate`` q (m^2/s) is the rate at which the quarter cross-section loses
    area, ``length`` L (m) the distance from the centre to the open end (p = 0).
    """
    _check_positive(length=length)
    return duct_resistance(a, b, mu, quarter=True) * area_loss_rate * length**2 / 2.0
