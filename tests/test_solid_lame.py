"""Lame thick-walled cylinder (plane strain) and volumetric locking."""

import numpy as np
import pytest

from solid import (
    NeoHookean,
    SaintVenantKirchhoff,
    SolidModel,
    SolidState,
    StaticSolver,
    node_dofs,
    reaction_force,
)
from solid.simple_meshes import box_mesh
from solid.verification import face_dofs, lame_cylinder

G = 10e6
MESHES = (4, 8, 16)  # nr; the medium mesh is nr = 8 (8 x 16 hexes)


@pytest.mark.parametrize(
    "material",
    [NeoHookean(G, 0.3), SaintVenantKirchhoff(2 * G * 1.3, 0.3), NeoHookean(G, 0.4995)],
    ids=["nh_nu0.3", "svk_nu0.3", "nh_nu0.4995_q1p0"],
)
def test_lame_cylinder_convergence(material):
    """Quarter annulus a = 1 mm, b = 2 mm, p = 1e-4 G (follower), u_r(a) vs Lame's plane-strain
    solution: error < 1 % on the medium mesh (8 x 16) and observed order of convergence >= 1.8
    over the meshes 4 x 8, 8 x 16, 16 x 32 (2 expected for Q1 displacements)."""
    errors = [lame_cylinder(material, n).error for n in MESHES]
    orders = np.log2(np.array(errors[:-1]) / np.array(errors[1:]))
    assert errors[1] < 0.01, errors
    assert np.all(orders > 1.8), (errors, orders)


def test_lame_dead_traction_matches_follower():
    """At p = 1e-4 G the dead radial traction and the follower pressure give the same u_r(a)
    within 1e-3 (relative); both within 1 % of Lame on the medium mesh."""
    m = NeoHookean(G, 0.3)
    rf = lame_cylinder(m, 8, follower=True)
    rd = lame_cylinder(m, 8, follower=False)
    assert rf.error < 0.01 and rd.error < 0.01
    ids = rf.inner.unique_nodes()
    assert np.abs(rf.state.u[ids] - rd.state.u[ids]).max() <= 1e-3 * rf.u_inner


def test_no_locking_lame_nu_to_04999():
    """Lame cylinder, medium mesh: Q1/P0 error stays < 1 % and does not grow from nu = 0.4995 to
    0.4999 (ratio <= 1.05); plain Q1 locks (error > 10 % at 0.4995, larger at 0.4999)."""
    e5 = lame_cylinder(NeoHookean(G, 0.4995), 8).error
    e9 = lame_cylinder(NeoHookean(G, 0.4999), 8).error
    assert e5 < 0.01 and e9 < 0.01 and e9 <= 1.05 * e5
    q5 = lame_cylinder(NeoHookean(G, 0.4995), 8, mean_dilatation=False).error
    q9 = lame_cylinder(NeoHookean(G, 0.4999), 8, mean_dilatation=False).error
    assert q5 > 0.1 and q9 > q5


def _bonded_block(nu, mean_dilatation, n=6):
    L = 1e-3
    P, H = box_mesh(L, L, L / n, n, n, 1)
    model = SolidModel(P, H, np.zeros(len(H), int), [NeoHookean(G, nu)], mean_dilatation=mean_dilatation)
    fixed = np.unique(
        np.concatenate(
            [
                face_dofs(P, 1, 0.0, [0, 1, 2]),
                face_dofs(P, 1, L, [0, 1, 2]),
                node_dofs(np.arange(len(P)), [2]),
            ]
        )
    )
    vals = np.where(np.isin(fixed, face_dofs(P, 1, L)), -0.03 * L, 0.0)
    state, info = StaticSolver(model, fixed).solve(SolidState.zeros(model.n_nodes), vals)
    assert info.converged
    return reaction_force(model, state, face_dofs(P, 1, L)), model.jacobian_range(state.u)[0]


def test_no_locking_bonded_block():
    """Plane-strain block bonded top and bottom, compressed 3 %: with Q1/P0 every element's volume
    ratio v_e/V_e stays within 1e-3 of 1 and the top force changes < 1 % from nu = 0.4995 to 0.4999
    (incompressible limit); plain Q1 locks: its force grows > 2x over the same nu range."""
    f5, j5 = _bonded_block(0.4995, True)
    f9, j9 = _bonded_block(0.4999, True)
    for j in (j5, j9):
        assert abs(j["min_theta"] - 1) < 1e-3 and abs(j["max_theta"] - 1) < 1e-3
    assert abs(f9 / f5 - 1) < 0.01
    q5, _ = _bonded_block(0.4995, False)
    q9, _ = _bonded_block(0.4999, False)
    assert q9 / q5 > 2 and abs(q5) > 3 * abs(f5)


def test_scipy_fallback_matches_pardiso():
    """The scipy (SuperLU) backend gives the same Lame solution as the default backend (1e-11;
    measured 1.1e-12)."""
    from solid import NewtonOptions

    a = lame_cylinder(NeoHookean(G, 0.4995), 4)
    b = lame_cylinder(NeoHookean(G, 0.4995), 4, options=NewtonOptions(linear_solver="scipy"))
    assert np.abs(a.state.u - b.state.u).max() <= 1e-11 * np.abs(a.state.u).max()


@pytest.mark.slow
def test_lame_convergence_study_fine():
    """Slow study: Q1/P0 Lame cylinder at nu = 0.4995 over 5 meshes (nr = 4 .. 64), p = 1e-8 G so that
    the finite-strain deviation from linear theory (~p/G) stays below the discretisation error;
    observed order of the u_r(a) error >= 1.8 between every pair of meshes (reference: Lame; ~2)."""
    errors = [lame_cylinder(NeoHookean(G, 0.4995), n, pressure=1e-8 * G).error for n in (4, 8, 16, 32, 64)]
    orders = np.log2(np.array(errors[:-1]) / np.array(errors[1:]))
    assert np.all(orders > 1.8), (errors, orders)
