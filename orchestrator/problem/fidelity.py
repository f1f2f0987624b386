"""Automatic fidelity: the cheapest model that the scene's Pi groups say is valid.

Three choices, each from a dimensionless group and a threshold stated here once:

* **solid**: quasi-static when the largest solid inertia group rho H W omega^2 / E is
  below :data:`~orchestrator.problem.pi_groups.SOLID_INERTIA_QUASI_STATIC`, else dynamic;
* **fluid**: Stokes (creeping) when the Reynolds number rho_f |A| omega H / mu is below
  :data:`~orchestrator.problem.pi_groups.REYNOLDS_STOKES`, else Navier-Stokes;
* **model**: the slice model (generalized plane-strain sections + 1D lubrication) when
  the solid is quasi-static, the fluid is Stokes and the cell is slender,
  H / L_T <= :data:`SLENDER` (the 3D solution is sectional except within about a cell
  height of the exit);
  otherwise the 3D coupled run (OpenFOAM's pimpleFoam always solves Navier-Stokes, which
  is also right, only slower, in the Stokes regime).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

from orchestrator.problem.pi_groups import REYNOLDS_STOKES, SOLID_INERTIA_QUASI_STATIC, pi_groups
from orchestrator.problem.scene import Scene

#: Largest H / L_T for the slice model (the end regions, ~H long, are where it differs from
#: 3D). Measured (bench/tradeoff.py) at the default H / L_T = 0.2, omega*mu = 90 pi Pa: the
#: slice Sigma on coarse is 0.14 % below the extrapolated 3D value (which is itself +- 2.6 %)
#: and 1.5 % above the 3D run on the same level; no H / L_T beyond 0.2 has been measured.
SLENDER = 0.25


@dataclass(frozen=True)
class FidelityChoice:
    """What ``fidelity = "auto"`` chose, with the numbers and thresholds behind it."""

    model: str  #: "slice" or "3d"
    solid_dynamics: str  #: "quasi-static" or "dynamic"
    fluid: str  #: "stokes" or "navier-stokes"
    numbers: dict
    thresholds: dict
    reasons: tuple[str, ...]

    def apply(self, scene: Scene) -> Scene:
        """The scene with the chosen model and solid time integration."""
        numerics = dataclasses.replace(
            scene.numerics, fidelity=self.model, solid_dynamics=self.solid_dynamics
        )
        return dataclasses.replace(scene, numerics=numerics)

    def as_dict(self) -> dict:
        return {
            "requested": "auto",
            "model": self.model,
            "solid_dynamics": self.solid_dynamics,
            "fluid": self.fluid,
            "numbers": self.numbers,
            "thresholds": self.thresholds,
            "reasons": list(self.reasons),
        }


def choose_fidelity(scene: Scene) -> FidelityChoice:
    """Pick the cheapest valid model for ``scene`` (see the module docstring)."""
    g = pi_groups(scene)
    inertia = max(g.inertia_tube, g.inertia_matrix)
    slenderness = g.height_to_length
    quasi_static = inertia < SOLID_INERTIA_QUASI_STATIC
    stokes = g.reynolds < REYNOLDS_STOKES
    slender = slenderness <= SLENDER
    reasons = [
        (
            f"solid inertia rho H W omega^2/E = {inertia:.3g} "
            f"{'<' if quasi_static else '>='} {SOLID_INERTIA_QUASI_STATIC:g}: "
            f"{'quasi-static' if quasi_static else 'dynamic'} solid"
        ),
        (
            f"Reynolds number {g.reynolds:.3g} {'<' if stokes else '>='} {REYNOLDS_STOKES:g}: "
            f"{'Stokes' if stokes else 'Navier-Stokes'} fluid"
        ),
        f"H/L_T = {slenderness:.3g} {'<=' if slender else '>'} {SLENDER:g}: "
        f"{'slender' if slender else 'not slender'} cell",
    ]
    model = "slice" if (quasi_static and stokes and slender) else "3d"
    reasons.append(
        "slice model: every condition holds"
        if model == "slice"
        else "3D coupled run: the slice model needs a quasi-static solid, a Stokes fluid and a slender cell"
    )
    return FidelityChoice(
        model=model,
        solid_dynamics="quasi-static" if quasi_static else "dynamic",
        fluid="stokes" if stokes else "navier-stokes",
        numbers={"solid_inertia": inertia, "reynolds": g.reynolds, "height_to_length": slenderness},
        thresholds={
            "solid_inertia": SOLID_INERTIA_QUASI_STATIC,
            "reynolds": REYNOLDS_STOKES,
            "height_to_length": SLENDER,
        },
        reasons=tuple(reasons),
    )
