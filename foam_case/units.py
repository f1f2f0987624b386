"""The one place where SI quantities meet OpenFOAM's kinematic ones.

incompressible solvers work with pressure and stresses divided by density
(m^2/s^2) and with kinematic viscosity (m^2/s). Everything outside the case is SI.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

__all__ = ["FluidProperties"]


@dataclass(frozen=True)
class FluidProperties:
    """Incompressible Newtonian fluid.

    Parameters
    ----------
    rho : float
        Density (kg/m^3), > 0.
    mu : float
        Dynamic viscosity (Pa s), > 0.
    """

    rho: float
    mu: float

    def __post_init__(self) -> None:
        for name in ("rho", "mu"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise ValueError(f"FluidProperties.{name} must be a finite number > 0, got {v!r}")

    @property
    def nu(self) -> float:
        """Kinematic viscosity (m^2/s)."""
        return self.mu / self.rho

    def kinematic_pressure(self, p_pa: float | np.ndarray) -> float | np.ndarray:
        """Pa -> m^2/s^2."""
        return p_pa / self.rho

    def stress_si(self, kinematic: float | np.ndarray) -> float | np.ndarray:
        """Kinematic pressure or stress (m^2/s^2) -> Pa."""
        return kinematic * self.rho
