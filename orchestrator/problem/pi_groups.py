"""Dimensionless groups of a scene and the physical regime they imply.

The reference study's claim: with inertia negligible, the efficiency is
Sigma = g(E_i/(omega mu), nu_i, H/L_T, W/H, A/H) (i = tube, matrix).
Inertia is negligible when the solid groups rho_i H W omega^2 / E_i and the Reynolds
number Re = rho_f |A| omega H / mu are small. The fluid's unsteady inertia (du/dt) is
negligible when the Womersley number of the cavity's half gap a, Wo = a sqrt(omega rho_f / mu),
is small.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

from orchestrator.problem.scene import Scene

#: Below this rho H W omega^2 / E the solid is treated as quasi-static.
#: The reference's similarity study reached 3e-5 (matrix) with no visible inertia.
SOLID_INERTIA_QUASI_STATIC = 1e-3
#: Below this Reynolds number the fluid is Stokes-like (the reference reached 0.3).
REYNOLDS_STOKES = 1.0
#: At or below this Womersley number ``numerics.fluid_inertia = "auto"`` drops the fluid's
#: du/dt. Measured on a coarse-cavity step converged both ways: dropping it moves the pressure
#: by 0.26 Wo^2 and the velocity by 0.12 Wo^2 of their peaks (Wo^2 = 3.4e-5, 1e-3, 1e-2), so
#: 0.02 keeps the step within 1e-4, the coupling's default tolerance. Default scene: 0.0058.
WOMERSLEY_QUASI_STEADY = 0.02


def matrix_young_modulus(scene: Scene) -> float:
    """E of the matrix from G and nu, E = 2 G (1 + nu) (Pa)."""
    return 2.0 * scene.matrix.G * (1.0 + scene.matrix.nu)


@dataclass(frozen=True)
class PiGroups:
    """The dimensionless groups (all 1) and what they imply."""

    inertia_tube: float
    inertia_matrix: float
    reynolds: float
    womersley: float
    stiffness_tube: float
    stiffness_matrix: float
    nu_tube: float
    nu_matrix: float
    height_to_length: float
    width_to_height: float
    amplitude_ratio: float
    solid_quasi_static: bool
    fluid_stokes: bool
    fluid_quasi_steady: bool

    def regime(self) -> str:
        """One line saying which physics the groups call for, with the thresholds."""
        solid = "quasi-static solid" if self.solid_quasi_static else "solid inertia matters"
        fluid = "Stokes-like fluid" if self.fluid_stokes else "fluid inertia matters"
        similar = self.solid_quasi_static and self.fluid_stokes
        return (
            f"{solid} (max rho H W omega^2/E = {max(self.inertia_tube, self.inertia_matrix):.3g},"
            f" threshold {SOLID_INERTIA_QUASI_STATIC:g}); {fluid} (Re = {self.reynolds:.3g},"
            f" threshold {REYNOLDS_STOKES:g}); "
            + (
                "Sigma depends on omega and mu only through omega*mu"
                if similar
                else "the omega*mu similarity law does not hold"
            )
        )

    def as_dict(self) -> dict:
        return asdict(self) | {"regime": self.regime()}


def pi_groups(scene: Scene) -> PiGroups:
    """Compute the reference study's dimensionless groups for ``scene``."""
    g, w = scene.geometry, scene.loading.omega
    mu = scene.fluid.mu
    hw = g.cell_height * g.cell_width
    e_matrix = matrix_young_modulus(scene)
    inertia_tube = scene.tube.rho * hw * w**2 / scene.tube.E
    inertia_matrix = scene.matrix.rho * hw * w**2 / e_matrix
    reynolds = scene.fluid.rho * abs(scene.amplitude) * w * g.cell_height / mu
    womersley = 0.5 * g.cavity_gap * math.sqrt(w * scene.fluid.rho / mu)
    return PiGroups(
        inertia_tube=inertia_tube,
        inertia_matrix=inertia_matrix,
        reynolds=reynolds,
        womersley=womersley,
        stiffness_tube=scene.tube.E / (w * mu),
        stiffness_matrix=e_matrix / (w * mu),
        nu_tube=scene.tube.nu,
        nu_matrix=scene.matrix.nu,
        height_to_length=g.cell_height / g.tube_half_length,
        width_to_height=g.cell_width / g.cell_height,
        amplitude_ratio=scene.loading.amplitude_ratio,
        solid_quasi_static=max(inertia_tube, inertia_matrix) < SOLID_INERTIA_QUASI_STATIC,
        fluid_stokes=reynolds < REYNOLDS_STOKES,
        fluid_quasi_steady=womersley <= WOMERSLEY_QUASI_STEADY,
    )


def fluid_inertia(scene: Scene) -> str:
    """``numerics.fluid_inertia`` resolved: "transient" or "quasi-steady" ("auto" by the Womersley number)."""
    chosen = scene.numerics.fluid_inertia
    if chosen != "auto":
        return chosen
    return "quasi-steady" if pi_groups(scene).fluid_quasi_steady else "transient"
