"""A lumped squeeze-film fluid: a cheap fluid participant for testing the coupled loop.

The cavity is a rigid-section duct of the undeformed cavity, closed at the centre z = 0
and open (p = 0) at the exit z = L. The wall motion squeezes it uniformly along z:
with ``V`` the cavity volume of the modelled quarter (from the wall's positions) and
``q = -(V_{n+1} - V_n) / (dt L)`` its area loss rate (m^2/s), lubrication theory gives

    p(z) = R' q (L^2 - z^2) / 2

with ``R'`` the exact resistance per length of the rest cross-section
(:func:`foam_case.analytic.duct_resistance` of the slot's half gap and half height; other
shapes are taken as that slot). The pressure acts on the deformed wall: each wall quad
gives each of its nodes a quarter of ``-p(z_c) A`` (``A`` its area vector out of the solid,
``z_c`` its centre). Backward Euler in time, like the 3D fluid.

It is a model of the right kind and size (it closes the loop with forces that grow with
omega mu and push the walls apart), not of the right accuracy: the section does not
stiffen as it closes, and the flow is axial only. It is what the coupled run's tests use
to exercise every path of the loop in seconds; OpenFOAM's tests test OpenFOAM.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from foam_case.analytic import duct_resistance
from orchestrator.coupling.accelerators import Accelerator
from orchestrator.coupling.participants import FluidFailed, FluidLoads, SolidParticipant
from orchestrator.problem.mesh import CellMeshes, scene_meshes
from orchestrator.problem.scene import Scene

#: ``fail(step, iteration, wall_displacement)`` returns a reason to fail that evaluation, or None.
FailureHook = Callable[[int, int, np.ndarray], "str | None"]


def _volume(centre: np.ndarray, area: np.ndarray) -> float:
    """Cavity volume (m^3) from the wall quads: ``int x n_x dA`` over the cavity's boundary
    (n out of the cavity, so minus the solid's); the symmetry and end planes add nothing
    (x = 0 or n_x = 0 there)."""
    return float(-np.sum(centre[:, 0] * area[:, 0]))


class SqueezeFilmFluid:
    """Lumped squeeze-film fluid on the cell's wall (see the module docstring).

    Parameters
    ----------
    scene : Scene
        Fluid viscosity and the tube half-length.
    meshes : CellMeshes
        The wall: solid interface nodes and facets.
    fail : optional
        Failure injection for tests: called before every evaluation with the step (1-based),
        the coupling iteration within it (0-based) and the wall displacement; a string
        return makes the evaluation raise :class:`FluidFailed` with it.
    """

    #: its outflow is the backward-Euler volume loss, whatever the scene's scheme
    time_scheme = "euler"

    def __init__(self, scene: Scene, meshes: CellMeshes, fail: FailureHook | None = None):
        solid = meshes.solid
        pos = np.full(len(solid.points), -1)
        pos[meshes.solid_interface_nodes] = np.arange(len(meshes.solid_interface_nodes))
        #: the fluid's wall quads in interface node positions, oriented out of the solid
        self.quads = pos[meshes.wall_quads]
        self.x0 = solid.points[meshes.solid_interface_nodes]
        self.length = scene.geometry.tube_half_length
        sec = meshes.section
        self.resistance = duct_resistance(sec.half_gap, sec.cavity_half_height, scene.fluid.mu)
        self.rest_area = 0.25 * sec.cavity_area  # quarter section (m^2)
        self.fail = fail
        self.step_index, self.iteration = 0, 0
        self.volume = self.cavity_volume(np.zeros_like(self.x0))
        self._pending: float | None = None

    def _geometry(self, wall_displacement: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Centres (m) and area vectors out of the solid (m^2) of the deformed wall quads."""
        x = (self.x0 + np.asarray(wall_displacement).reshape(-1, 3))[self.quads]  # (Q, 4, 3)
        area = 0.5 * np.cross(x[:, 2] - x[:, 0], x[:, 3] - x[:, 1])  # exact for a bilinear quad
        return x.mean(axis=1), area

    def cavity_volume(self, wall_displacement: np.ndarray) -> float:
        """Cavity volume of the modelled quarter (m^3)."""
        return _volume(*self._geometry(wall_displacement))

    def step(self, t_n: float, dt: float, wall_displacement: np.ndarray) -> FluidLoads:
        if self.fail is not None:
            why = self.fail(self.step_index + 1, self.iteration, wall_displacement)
            if why:
                self.iteration += 1
                raise FluidFailed(f"squeeze film (injected): {why}")
        self.iteration += 1
        centre, area = self._geometry(wall_displacement)
        volume = _volume(centre, area)
        if not np.isfinite(volume) or volume <= 0:
            raise FluidFailed(f"squeeze film: cavity volume {volume:.3g} m^3 at t = {t_n + dt:.6g} s")
        L, outflow = self.length, -(volume - self.volume) / dt
        p = self.resistance * (outflow / L) * (L**2 - centre[:, 2] ** 2) / 2.0
        forces = np.zeros_like(self.x0)
        quad_force = -p[:, None] * area
        for corner in range(4):
            np.add.at(forces, self.quads[:, corner], 0.25 * quad_force)
        self._pending = volume
        # exit velocity on the axis: plane Poiseuille peak, 1.5 x the mean over the rest section
        return FluidLoads(
            forces,
            self.resistance * outflow * L / 2.0,
            1.5 * outflow / self.rest_area,
            outflow,
            face_forces=quad_force,
        )

    def accept(self) -> None:
        if self._pending is None:
            raise RuntimeError("accept: no fluid step to accept")
        self.volume, self._pending = self._pending, None
        self.step_index, self.iteration = self.step_index + 1, 0

    def restart_token(self) -> dict[str, Any]:
        return {"volume": self._pending if self._pending is not None else self.volume}

    def restore(self, token: dict[str, Any], step: int) -> None:
        self.volume, self._pending = float(token["volume"]), None
        self.step_index, self.iteration = int(step), 0


def squeeze_film_run(
    scene: Scene,
    out: str | Path,
    resume: bool = False,
    fail: FailureHook | None = None,
    solid: SolidParticipant | None = None,
    accelerator: Accelerator | None = None,
):
    """The coupled run of ``scene`` with this fluid and the finite-strain solid cell (or
    ``solid``): :class:`~orchestrator.models.fsi.CoupledRun` without OpenFOAM."""
    from orchestrator.models.fsi import CoupledRun
    from orchestrator.models.solid_cell import CellSolid

    meshes = scene_meshes(scene)
    solid = solid if solid is not None else CellSolid.create(scene, meshes)
    return CoupledRun(
        scene, out, SqueezeFilmFluid(scene, meshes, fail), solid, accelerator=accelerator, resume=resume
    )
