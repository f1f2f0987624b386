"""Single-cycle energy balance and efficiency of a stress-strain history.

Definitions (per unit cell volume, J/m^3)
-----------------------------------------
The boundary does work on the lamina through the top face. With the average top stress
``sigma = F_y / A_top`` (the force the boundary applies on the body, +y) and the
engineering strain ``eps = v / (H/2)``, the work per unit volume over one time step,
by the trapezoidal rule, is::

    dW_k = (sigma_k + sigma_{k+1}) / 2 * (eps_{k+1} - eps_k)

Over the steady cycle (the last full period of the history):

- ``energy_dissipated`` = sum_k dW_k, the area of the hysteresis loop;
- ``energy_input`` = sum_k max(dW_k, 0), the positive boundary work, i.e. the integral
  of max(power, 0) dt resolved at the time step;
- ``efficiency`` Sigma = energy_dissipated / energy_input, in [0, 1] for a passive body:
  0 for an elastic solid (the work put in is returned), 1 for a purely viscous one
  (none is returned).

Both sums converge to their integrals at second order in the time step.

A run starts from rest, so its first cycles carry a start-up transient. In the periodic
state every full period gives the same loop, so the change of Sigma between the last full
cycle and the full cycle a quarter period earlier (:func:`cycle_change`; Sigma is itself a
share of the energy put in, so the change is taken as it is, not relative to Sigma, which
would make a near-elastic run's round-off look large) shows what is left of it. Measured on
the slice model (A/H -0.0125 at omega 20 pi rad/s, -0.005 at 100 pi; error: the 1.5-cycle
Sigma against the last cycle of 2.5), change and error at 1.5 cycles:

============================  ===========  ===========
omega*mu                       change       error
============================  ===========  ===========
10 pi Pa                       1.3e-10      4e-16
90 pi Pa (the default point)   2.1e-7       1.2e-11
200 pi Pa (omega 20 / 100 pi)  3.0e-6/8e-7  1.5e-7/3e-9
500 pi Pa                      2.1e-4       8.3e-5
1000 pi Pa                     3.9e-3       5.4e-3
============================  ===========  ===========

So the change is an upper estimate where the transient decays fast, and of the error's size
where it does not (1000 pi Pa, near closure). The 3D default run: 6.8e-7 (coarse), 1.5e-6
(medium).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class CycleEnergy:
    """Energy figures of one load cycle (J/m^3 of cell volume)."""

    energy_dissipated: float
    energy_input: float
    efficiency: float
    t_start: float
    t_end: float


def work_increments(stress: np.ndarray, strain: np.ndarray) -> np.ndarray:
    """Trapezoidal work increments dW_k (J/m^3) between consecutive samples."""
    stress = np.asarray(stress, dtype=float)
    strain = np.asarray(strain, dtype=float)
    return 0.5 * (stress[1:] + stress[:-1]) * np.diff(strain)


def steady_cycle(t: np.ndarray, period: float) -> slice:
    """Index range of the last full period of a history sampled at times ``t`` (s).

    Raises
    ------
    ValueError
        If the history is shorter than one period.
    """
    t = np.asarray(t, dtype=float)
    t_start = t[-1] - period
    tol = 1e-9 * period
    if t_start < t[0] - tol:
        raise ValueError(
            f"history spans {t[-1] - t[0]:.6g} s, less than one period "
            f"{period:.6g} s: no full cycle to evaluate"
        )
    first = int(np.searchsorted(t, t_start - tol))
    return slice(first, len(t))


def cycle_energy(t: np.ndarray, strain: np.ndarray, stress: np.ndarray, period: float) -> CycleEnergy:
    """Energy dissipated, energy put in and efficiency over the last full cycle.

    Parameters
    ----------
    t : (n,) s, increasing; must sample the cycle's end points.
    strain : (n,) engineering strain (1).
    stress : (n,) average top stress (Pa), the boundary's force on the body / area.
    period : load period (s).
    """
    cyc = steady_cycle(t, period)
    dw = work_increments(np.asarray(stress)[cyc], np.asarray(strain)[cyc])
    dissipated = float(dw.sum())
    energy_in = float(np.clip(dw, 0.0, None).sum())
    efficiency = dissipated / energy_in if energy_in > 0.0 else float("nan")
    tt = np.asarray(t)[cyc]
    return CycleEnergy(dissipated, energy_in, efficiency, float(tt[0]), float(tt[-1]))


#: A change of Sigma from the cycle a quarter period earlier above this (a tenth of a per cent
#: of the energy put in) says that the start-up transient has not died out
#: (``numerics.cycles`` too small for the scene).
CYCLE_CHANGE_WARNING = 1e-3


def cycle_change(t: np.ndarray, strain: np.ndarray, stress: np.ndarray, period: float) -> float:
    """Change of the efficiency between the last full cycle and the full cycle that ends a
    quarter period (rounded to whole samples, at least one) earlier.

    Parameters
    ----------
    t : (n,) s, increasing, uniformly sampled with a whole number of samples per period.
    strain, stress : as in :func:`cycle_energy`.
    period : load period (s).

    Returns
    -------
    float
        ``|Sigma_last - Sigma_earlier|``; nan if the history is shorter than 1.25 periods.
    """
    t = np.asarray(t, dtype=float)
    if len(t) < 2:
        return float("nan")
    dt = float(t[1] - t[0])
    shift = max(1, round(0.25 * period / dt))
    n = len(t) - shift
    if t[n - 1] - t[0] < period * (1 - 1e-9):
        return float("nan")
    last = cycle_energy(t, strain, stress, period).efficiency
    earlier = cycle_energy(t[:n], np.asarray(strain)[:n], np.asarray(stress)[:n], period).efficiency
    return abs(last - earlier)
