"""Integration: a small tube/matrix quarter cell with a slot cavity (the scene's boundary conditions)."""

import numpy as np
import pytest

from solid import (
    FacetSet,
    FollowerPressure,
    Loads,
    NeoHookean,
    NewtonOptions,
    SaintVenantKirchhoff,
    SolidModel,
    SolidState,
    StaticSolver,
    enclosed_volume,
    reaction_force,
)
from solid.simple_meshes import boundary_quads, structured_hexes
from solid.verification import face_dofs

H2, W2, LZ = 1e-3, 0.5e-3, 2e-3  # half height, half width, length (shortened), m
GAP2, SLOT2, WALL = 0.05e-3, 0.75e-3, 0.1e-3


def _axis(breaks, counts):
    return np.unique(
        np.concatenate([np.linspace(a, b, n + 1) for a, b, n in zip(breaks[:-1], breaks[1:], counts)])
    )


def _cell():
    xs = _axis([0, GAP2, GAP2 + WALL, W2], [2, 4, 5])
    ys = _axis([0, SLOT2, SLOT2 + WALL, H2], [6, 4, 3])
    zs = np.linspace(0, LZ, 5)
    Z, Y, X = np.meshgrid(zs, ys, xs, indexing="ij")
    P = np.stack([X.ravel(), Y.ravel(), Z.ravel()], axis=1)
    hexes = structured_hexes(len(xs) - 1, len(ys) - 1, len(zs) - 1)
    c = P[hexes].mean(axis=1)
    cavity = (c[:, 0] < GAP2) & (c[:, 1] < SLOT2)
    tube = (c[:, 0] < GAP2 + WALL) & (c[:, 1] < SLOT2 + WALL) & ~cavity
    solid_hexes = hexes[~cavity]
    region = np.where(tube[~cavity], 0, 1)
    return P, solid_hexes, region, hexes[cavity]


@pytest.fixture(scope="module")
def cell():
    P, Hs, region, Hc = _cell()
    model = SolidModel(
        P, Hs, region, [SaintVenantKirchhoff(2000e6, 0.35, 1100), NeoHookean(10e6, 0.4995, 1100)]
    )
    fixed = np.concatenate(
        [
            face_dofs(P, 0, 0.0),
            face_dofs(P, 0, W2),
            face_dofs(P, 1, 0.0),
            face_dofs(P, 1, H2),
            face_dofs(P, 2, 0.0),
            face_dofs(P, 2, LZ),
        ]
    )
    used = np.zeros(len(P), bool)
    used[Hs.ravel()] = True
    fixed = fixed[used[fixed // 3]]  # cavity-only nodes are not solid dofs: keep them out
    # cavity wall = faces shared by a solid hex and a cavity hex
    solid_faces = {tuple(sorted(f)) for f in boundary_quads(Hs).tolist()}
    cav = np.array([f for f in boundary_quads(Hc).tolist() if tuple(sorted(f)) in solid_faces])
    wall = FacetSet.from_quads(model, cav)
    return model, fixed, wall, Hc, ~used


def _cavity_mesh_volume(model, u, Hc, orphan):
    """Deformed cavity volume from the cavity's own hexes (orphan nodes = cavity-only, u = 0)."""
    uc = u.copy()
    uc[orphan] = 0.0
    cm = SolidModel(model.points, Hc, np.zeros(len(Hc), int), [SaintVenantKirchhoff(1.0, 0.0)])
    F = cm.deformation_gradient(uc)
    return float((np.linalg.det(F) * cm.w).sum())


def test_cell_compression_cavity_volume(cell):
    """Quarter cell (SVK tube wall 4 el thick, NH matrix Q1/P0), top y-displacement -1 % of H/2,
    symmetry/periodic rollers as in the scene: converges; enclosed_volume of the cavity wall equals
    the cavity hex mesh volume (1e-12); the matrix element volume ratios stay within 1e-3 of 1; the
    cavity absorbs > 50 % of the cell's volume loss; an internal follower pressure of 0.1 MPa
    re-opens the cavity and makes the top reaction more compressive (the fluid resists closure)."""
    model, fixed, wall, Hc, orphan = cell
    top = face_dofs(model.points, 1, H2)
    vals = np.where(np.isin(fixed, top), -0.01 * H2, 0.0)
    solver = StaticSolver(model, fixed)
    dry, info = solver.solve(SolidState.zeros(model.n_nodes), vals)
    assert info.converged
    V0 = enclosed_volume(model, np.zeros_like(dry.u), wall)
    assert abs(V0 / (GAP2 * SLOT2 * LZ) - 1) < 1e-12
    V = enclosed_volume(model, dry, wall)
    assert abs(V / _cavity_mesh_volume(model, dry.u, Hc, orphan) - 1) < 1e-12
    jr = model.jacobian_range(dry.u)[1]
    assert abs(jr["min_theta"] - 1) < 1e-3 and abs(jr["max_theta"] - 1) < 1e-3
    dV_cell = W2 * LZ * 0.01 * H2
    assert (V0 - V) / dV_cell > 0.5
    loads = Loads(pressures=(FollowerPressure(wall, np.full(wall.n_facets, 1e5)),))
    wet, info = solver.solve(dry, vals, loads)
    assert info.converged
    assert enclosed_volume(model, wet, wall) > V
    assert reaction_force(model, wet, top, loads) < reaction_force(model, dry, top)  # more compressive


def test_cell_modified_newton_matches_full(cell):
    """Same cell, modified Newton vs full Newton: displacements agree to 1e-8 (relative)."""
    model, fixed, wall, _, _ = cell
    top = face_dofs(model.points, 1, H2)
    vals = np.where(np.isin(fixed, top), -0.01 * H2, 0.0)
    s0 = SolidState.zeros(model.n_nodes)
    a, _ = StaticSolver(model, fixed).solve(s0, vals)
    b, ib = StaticSolver(model, fixed, NewtonOptions(modified=True)).solve(s0, vals)
    assert ib.converged
    assert np.abs(a.u - b.u).max() <= 1e-8 * np.abs(a.u).max()
