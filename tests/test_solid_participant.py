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


def test_a_steps_first_guess_is_the_quadratic_extrapolation_of_the_accepted_states(solid):
    """From the third step on, the first coupling iteration starts from the accepted state
    extrapolated quadratically in time (its backward-difference velocity and acceleration),
    scaled so the top is at its prescribed value. A field made of two modes quadratic in
    time, one moving the top with the prescribed motion and one inside that leaves the top
    alone, is then predicted to round-off (measured 5e-16 of the field; bound 1e-14), where
    a linear guess misses the inner mode's curvature (its error ~ dt^2 b'': 3.4e-3)."""
    cell, dt = solid.cell, solid.cell.scene.time_step
    n_dofs = cell.model.ndof
    top_mode = np.zeros(n_dofs)
    top_mode[1::3] = cell.model.points[:, 1] / cell.model.points[:, 1].max()
    inner_mode = np.sin(np.arange(n_dofs)) * 1e-7
    inner_mode[cell.top_dofs] = 0.0
    assert np.allclose(top_mode[cell.top_dofs], 1.0)
    t = 5 * dt + dt * np.arange(-2, 2)  # t_n-2 ... t_n+1
    # top amplitude: the quadratic through the prescribed top at t_n-1, t_n, t_n+1
    a = np.polyfit(t[1:], [cell.scene.top_displacement(x) for x in t[1:]], 2)
    b = np.array([3e4, -2e2, 1.0])  # the inner mode's amplitude, quadratic in t
    u = [np.polyval(a, x) * top_mode + np.polyval(b, x) * inner_mode for x in t]
    v = [(u[k] - u[k - 1]) / dt for k in (1, 2)]
    state = solid.state.replace(
        u=u[2].reshape(-1, 3), v=v[1].reshape(-1, 3), a=((v[1] - v[0]) / dt).reshape(-1, 3), t=t[2]
    )
    fresh = CellSolid(cell)
    fresh.state = state
    guess = fresh._extrapolated(t[3])
    assert guess is not None
    guess = guess.ravel()
    assert np.abs(guess - u[3]).max() <= 1e-14 * np.abs(u[3]).max()
    fresh.state = state.replace(a=np.zeros_like(state.a))  # the linear guess
    miss = np.abs(fresh._extrapolated(t[3]).ravel() - u[3]).max() / np.abs(u[3]).max()
    assert miss > 1e-3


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
