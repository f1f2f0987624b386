"""The coupled run's solid participant: where each coupling iteration's Newton starts.

The equilibrium of a step does not depend on the start, so the starts change the answer
only within Newton's tolerance (``NewtonOptions.rtol`` 1e-8 of the force scale).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from orchestrator.coupling.participants import FluidLoads
from orchestrator.models.solid_cell import CellSolid, SolidCell
from orchestrator.problem.mesh import scene_meshes
from orchestrator.problem.scene import load_scene

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def solid() -> CellSolid:
    scene = load_scene(
        ROOT / "cases" / "default.toml",
        ["numerics.mesh=draft", "numerics.tube_element=hex1", "numerics.matrix_element=hex1"],
    )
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
