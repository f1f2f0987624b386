"""Dimensionless groups of a scene and the physical regime they imply.

The reference study's claim: with inertia negligible, the efficiency is
Sigma = g(E_i/(omega mu), nu_i, H/L_T, W/H, A/H) (i = tube, matrix).
Inertia is negligible when the solid groups rho_i H W omega^2 / E_i and the Reynolds
number Re = rho_f |A| omega H / mu are small.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

from orchestrator.problem.scene import Scene

#: Below this rho H W omega^2 / E the solid is treated as quasi-static.
#: The reference's similarity study reached 3e-5 (matrix) with no visible inertia.
SOLID_INERTIA_QUASI_STATIC = 1e-3
#: Below this Reynolds number the fluid is Stokes-like (the reference reached 0.3).
REYNOLDS_STOKES = 1.0


def matrix_young_modulus(scene: Scene) -> float:
    """E of the matrix from G and nu, E = 2 G (1 + nu) (Pa)."""
    return 2.0 * scene.matrix.G * (1.0 + scene.matrix.nu)


@dataclass(frozen=True)
class PiGroups:
    """The dimensionless groups (all 1) and what they imply."""

    inertia_tube: float
    inertia_matrix: float
    reynolds: float
    stiffness_tube: float
    stiffness_matrix: float
    nu_tube: float
    nu_matrix: float
    height_to_length: float
    width_to_height: float
    amplitude_ratio: float
    solid_quasi_static: bool
    fluid_stokes: bool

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
    return PiGroups(
        inertia_tube=inertia_tube,
        inertia_matrix=inertia_matrix,
        reynolds=reynolds,
        stiffness_tube=scene.tube.E / (w * mu),
        stiffness_matrix=e_matrix / (w * mu),
        nu_tube=scene.tube.nu,
        nu_matrix=scene.matrix.nu,
        height_to_length=g.cell_height / g.tube_half_length,
        width_to_height=g.cell_width / g.cell_height,
        amplitude_ratio=scene.loading.amplitude_ratio,
        solid_quasi_static=max(inertia_tube, inertia_matrix) < SOLID_INERTIA_QUASI_STATIC,
        fluid_stokes=reynolds < REYNOLDS_STOKES,
    )
