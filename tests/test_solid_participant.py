"""The coupled run's solid participant: where each coupling iteration's Newton starts, and
how tightly it solves.

The equilibrium of a step does not depend on the start, so the starts change the answer
only within Newton's tolerance (``NewtonOptions.rtol`` of the force scale: 1e-8 here, a
share of the coupling tolerance in a coupled run).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from orchestrator.coupling.participants import FluidLoads
from orchestrator.models.solid_cell import SOLID_TOLERANCE_SHARE, CellSolid, SolidCell
from orchestrator.problem.mesh import scene_meshes
from orchestrator.problem.scene import load_scene
from solid import NewtonOptions

ROOT = Path(__file__).resolve().parents[1]


DRAFT_HEX1 = ["numerics.mesh=draft", "numerics.tube_element=hex1", "numerics.matrix_element=hex1"]


@pytest.fixture(scope="module")
def solid() -> CellSolid:
    scene = load_scene(ROOT / "cases" / "default.toml", DRAFT_HEX1)
    return CellSolid(SolidCell(scene, scene_meshes(scene)))


def _wall_pressure(solid: CellSolid, p: float) -> FluidLoads:
    """A uniform pressure p (Pa) on the wall faces, as face forces along their area vectors."""
    pts, faces = solid.cell.model.points, solid.cell.meshes.wall_quads
    x = pts[faces]
    area = 0.5 * np.cross(x[:, 2] - x[:, 0], x[:, 3] - x[:, 1])  # of a planar quad: exact
    return FluidLoads(np.zeros((len(solid.nodes), 3)), p, 0.0, 0.0, face_forces=p * area)


def test_each_coupling_iteration_reaches_the_equilibrium_of_a_solve_from_the_steps_start(solid):
    """Step 1 starts at rest; step 2's first iteration starts from step 1 moved along its
    velocity until the top is at t_2, its second from its first iterate (other loads). Both
    give the displacement the plain solve from the step's start gives, within 1e-7 of the
    largest displacement (Newton's 1e-8 of the force scale)."""
    dt = solid.cell.scene.time_step
    solid.step(dt, _wall_pressure(solid, 0.0))
    solid.accept()
    start = solid.state
    guess = solid._extrapolated(2 * dt)
    assert guess is not None
    top = guess.ravel()[solid.cell.top_dofs]
    assert np.allclose(top, solid.cell.scene.top_displacement(2 * dt), rtol=1e-12, atol=0)
    for p in (2e5, 3e5):  # first and second coupling iteration of step 2
        loads = _wall_pressure(solid, p)
        got = solid.step(2 * dt, loads).displacement
        forces = solid.nodal_forces(loads)
        plain, info = solid.cell.solve(
            start, 2 * dt, solid._loads(forces), start_loads=solid._loads(solid.forces)
        )
        assert info.converged
        want = plain.u[solid.nodes]
        assert np.abs(got - want).max() <= 1e-7 * np.abs(want).max()


def test_no_extrapolated_start_from_rest_or_when_the_top_turns(solid):
    """From rest there is no velocity to extrapolate along; when the top's motion reverses
    within the step (its velocity and the next move of opposite signs), none either."""
    fresh = CellSolid(solid.cell)
    assert fresh._extrapolated(solid.cell.scene.time_step) is None
    period = 2 * np.pi / solid.cell.scene.loading.omega
    state = fresh.state
    # at the deepest point t = T/2 the top still moves down (v < 0); the next move is back up
    fresh.state = state.replace(t=0.5 * period, v=np.full_like(state.v, -1e-3))
    assert fresh._extrapolated(0.5 * period + solid.cell.scene.time_step) is None


@pytest.mark.parametrize("tolerance", [1e-4, 1e-3])
def test_a_coupled_solid_solves_its_interface_to_a_share_of_the_coupling_tolerance(tolerance):
    """A coupled run's solid (``CellSolid.create``) stops Newton at ``SOLID_TOLERANCE_SHARE``
    x the coupling tolerance (relative to the force scale). Its interface displacement is
    then within that share x the tolerance (relative) of a solve to 1e-11, in a step from
    rest and in the next step under the fluid's pressure: the coupling, which accepts a
    relative change of the tolerance, sees the solid's error at 1 % of it or less. Measured
    (draft, hex1): 1.8e-8 and 6e-9 at tolerance 1e-4, 1.8e-8 and 9.3e-7 at 1e-3; on the
    default coarse hex2 cell, up to 6e-7 at 1e-4 (``SOLID_TOLERANCE_SHARE``)."""
    scene = load_scene(ROOT / "cases" / "default.toml", [*DRAFT_HEX1, f"coupling.tolerance={tolerance}"])
    solid = CellSolid.create(scene, scene_meshes(scene))
    cell = solid.cell
    assert cell.newton.rtol == pytest.approx(SOLID_TOLERANCE_SHARE * tolerance, rel=1e-15)
    tight = SolidCell(scene, solid.cell.meshes, NewtonOptions(modified=True, rtol=1e-11, utol=1e-13))
    dt = scene.time_step
    for t, p in ((dt, 0.0), (2 * dt, 3e5)):
        start, start_forces = solid.state, solid.forces
        loads = _wall_pressure(solid, p)
        got = solid.step(t, loads).displacement
        want, info = tight.solve(
            start, t, solid._loads(solid.nodal_forces(loads)), start_loads=solid._loads(start_forces)
        )
        assert info.converged
        ref = want.u[solid.nodes]
        assert np.linalg.norm(got - ref) <= SOLID_TOLERANCE_SHARE * tolerance * np.linalg.norm(ref)
        solid.accept()
