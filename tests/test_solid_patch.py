"""Patch test, reaction balance and enclosed volume."""

import numpy as np
import pytest

from solid import (
    DeadTraction,
    FacetSet,
    FollowerPressure,
    Loads,
    NeoHookean,
    SaintVenantKirchhoff,
    SolidModel,
    SolidState,
    StaticSolver,
    enclosed_volume,
    nodal_reactions,
    node_dofs,
)
from solid.simple_meshes import boundary_quads, distorted_box, select_quads
from solid.verification import face_dofs, lame_cylinder

TUBE = SaintVenantKirchhoff(2000e6, 0.35)
MATRIX = NeoHookean(10e6, 0.4995)


@pytest.mark.parametrize("scale", [1e-6, 0.05], ids=["small", "finite"])
@pytest.mark.parametrize("material", [TUBE, MATRIX], ids=["svk_q1", "nh_q1p0"])
def test_patch_linear_field(material, scale):
    """Distorted 3x3x3 mesh: boundary nodes prescribed u = A X (|A| ~ scale); the interior nodes
    reproduce the linear field (homogeneous F, one material) to round-off: 1e-12 of max|u|
    (measured 1.6e-14)."""
    P, H = distorted_box()
    model = SolidModel(P, H, np.zeros(len(H), int), [material])
    A = scale * np.array([[1.0, 0.3, -0.2], [0.1, -0.8, 0.4], [-0.3, 0.2, 0.5]])
    exact = P @ A.T
    bnd = np.unique(boundary_quads(H))
    fixed = node_dofs(bnd)
    state, info = StaticSolver(model, fixed).solve(SolidState.zeros(model.n_nodes), exact.ravel()[fixed])
    assert info.converged
    assert np.abs(state.u - exact).max() <= 1e-12 * np.abs(exact).max()


def _clamped_block_with_top_load(load_kind, magnitude):
    P, H = distorted_box(n=3, amp=0.15)
    model = SolidModel(P, H, np.zeros(len(H), int), [MATRIX])
    size = 1e-3
    fixed = face_dofs(P, 1, 0.0, [0, 1, 2])
    quads = select_quads(P, boundary_quads(H), lambda X: np.abs(X[:, 1] - size) < 1e-12)
    fs = FacetSet.from_quads(model, quads)
    if load_kind == "dead":
        t = magnitude * np.array([0.3, -1.0, 0.2])
        loads = Loads(tractions=(DeadTraction(fs, np.tile(t, (fs.n_facets, 1))),))
    else:
        loads = Loads(pressures=(FollowerPressure(fs, np.full(fs.n_facets, magnitude)),))
    state, info = StaticSolver(model, fixed).solve(
        SolidState.zeros(model.n_nodes), np.zeros(len(fixed)), loads
    )
    return model, state, info, loads, fixed, fs


@pytest.mark.parametrize("kind", ["dead", "follower"])
def test_reactions_balance_applied_tractions(kind):
    """Block clamped at y = 0, top loaded by a dead traction (0.3, -1, 0.2) x 1 MPa or a follower
    pressure of 1 MPa: the sum of the reactions balances the applied load to 1e-8 (relative);
    dead: total load = t x reference area; follower: total load = -p x deformed area vector."""
    model, state, info, loads, fixed, fs = _clamped_block_with_top_load(kind, 1e6)
    assert info.converged
    R = nodal_reactions(model, state, loads)
    Rsum = R[fixed].reshape(-1, 3).sum(axis=0)
    if kind == "dead":
        applied = 1e6 * np.array([0.3, -1.0, 0.2]) * fs.areas(model.points).sum()
    else:
        applied = -1e6 * fs.area_vectors(model.points + state.u).sum(axis=(0, 1))
    assert np.allclose(Rsum, -applied, rtol=1e-8, atol=1e-8 * np.abs(applied).max())
    free = np.setdiff1d(np.arange(model.ndof), fixed)
    assert np.abs(R[free]).max() <= 1e-9 * np.abs(applied).max()  # measured 2.3e-10


def test_enclosed_volume_closed_box_affine():
    """Volume enclosed by all boundary facets of a distorted box under an affine map (side='inside'),
    every axis: det(I + A) x V0 to 1e-12 (exact for planar faces)."""
    P, H = distorted_box()
    model = SolidModel(P, H, np.zeros(len(H), int), [TUBE])
    fs = FacetSet.from_quads(model, boundary_quads(H))
    A = np.array([[0.05, 0.02, -0.01], [0.0, -0.03, 0.02], [0.01, 0.0, 0.04]])
    u = P @ A.T
    V = np.linalg.det(np.eye(3) + A) * 1e-9
    for axis in range(3):
        assert abs(enclosed_volume(model, u, fs, axis=axis, side="inside") / V - 1) < 1e-12


def test_enclosed_volume_cavity_of_quarter_cylinder():
    """Cavity of the Lame quarter annulus (bounded by the inner facets and the planes x = 0, y = 0,
    z = 0, z = L, axis 0) before and after pressurisation vs the polygon (shoelace) area x L, 1e-12."""
    r = lame_cylinder(NeoHookean(10e6, 0.3), 8, pressure=2e5)
    model, state, fs = r.model, r.state, r.inner
    L = model.points[:, 2].max()
    for u in (np.zeros_like(state.u), state.u):
        x = model.points + u
        ring = np.flatnonzero(
            (np.abs(np.hypot(*model.points[:, :2].T) - 1e-3) < 1e-12) & (model.points[:, 2] < 1e-12)
        )
        ring = ring[np.argsort(np.arctan2(model.points[ring, 1], model.points[ring, 0]))]
        poly = np.vstack([[0.0, 0.0], x[ring, :2]])
        area = 0.5 * abs(np.sum(poly[:, 0] * np.roll(poly[:, 1], -1) - np.roll(poly[:, 0], -1) * poly[:, 1]))
        V = enclosed_volume(model, u, fs, axis=0)
        assert abs(V / (area * L) - 1) < 1e-12
