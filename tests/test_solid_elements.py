"""The element families hex1 (trilinear), hexs2 (serendipity) and hex2 (triquadratic), each
against a closed form: patch test, Lame cylinder convergence, thin-wall bending, face loads.

Every test runs for all three families. The figures quoted in the docstrings were measured
with this file (2 cores, PARDISO); each tolerance is a small factor above them.
"""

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
    node_dofs,
)
from solid.discretisation import HEX_FACES
from solid.materials import det3
from solid.simple_meshes import boundary_quads, box_mesh, distorted_box, quarter_annulus_mesh, select_quads

FAMILIES = ("hex1", "hexs2", "hex2")
TUBE = SaintVenantKirchhoff(2000e6, 0.35)
G = 10e6
MATRIX = NeoHookean(G, 0.4999)


def _model(P, H, material, element):
    return SolidModel(P, H, np.zeros(len(H), int), [material], element=element)


# --------------------------------------------------------------------------- 1. patch test

#: Interior (free) nodes of the distorted 3x3x3 box: 2^3 vertices, + 36 edge nodes (hexs2),
#: + 54 face and 27 centre nodes (hex2).
PATCH_INTERIOR_NODES = {"hex1": 8, "hexs2": 44, "hex2": 125}


@pytest.mark.parametrize("scale", [1e-6, 0.05], ids=["small", "finite"])
@pytest.mark.parametrize(
    "material, tol",
    [(TUBE, 5e-14), (NeoHookean(G, 0.4995), 1e-12)],
    ids=["svk", "nh_mixed"],
)
@pytest.mark.parametrize("element", FAMILIES)
def test_patch_linear_field_every_node(element, material, tol, scale):
    """Distorted 3x3x3 box, every node on the boundary faces (vertices and higher-order nodes)
    prescribed u = A X with |A| ~ scale (1e-6 and 5 %): all interior nodes, the edge, face and
    centre nodes included, reproduce u = A X (homogeneous F).

    Reference: the linear field (it lies in every family's space on the trilinear geometry).
    Tolerance, max |u - A X| / max |A X|: SVK 5e-14 (measured <= 7.0e-15, hexs2), Neo-Hookean
    at nu = 0.4995 with the condensed pressure 1e-12 (measured <= 2.6e-13, hexs2; the volumetric
    stiffness ~ 1000 G amplifies the round-off)."""
    P, H = distorted_box()
    model = _model(P, H, material, element)
    A = scale * np.array([[1.0, 0.3, -0.2], [0.1, -0.8, 0.4], [-0.3, 0.2, 0.5]])
    exact = model.points @ A.T
    boundary = model.face_nodes(boundary_quads(H))
    assert model.n_nodes - len(boundary) == PATCH_INTERIOR_NODES[element]
    fixed = node_dofs(boundary)
    state, info = StaticSolver(model, fixed).solve(SolidState.zeros(model.n_nodes), exact.ravel()[fixed])
    assert info.converged
    assert np.abs(state.u - exact).max() <= tol * np.abs(exact).max()


# --------------------------------------------------------------------------- 2. Lame cylinder

A_IN, B_OUT = 1e-3, 2e-3  # inner and outer radius, m
LAME_MESHES = (2, 4, 8)  # nr: nr x 2nr hexes over the quarter annulus, one layer


def _lame_radial(nu, p, r):
    """Lame's plane-strain radial displacement u_r(r), m, for internal pressure p (linear theory)."""
    E = 2 * G * (1 + nu)
    return (1 + nu) * p * A_IN**2 / (E * (B_OUT**2 - A_IN**2)) * ((1 - 2 * nu) * r + B_OUT**2 / r)


def _annulus(element, nr):
    """Quarter annulus model (NH, nu = 0.4999), its radii, and the plane-strain and symmetry dofs."""
    P, H = quarter_annulus_mesh(A_IN, B_OUT, (B_OUT - A_IN) / nr, nr, 2 * nr, 1)
    model = _model(P, H, MATRIX, element)
    X = model.points
    tol = 1e-9 * B_OUT
    fixed = [
        node_dofs(np.arange(model.n_nodes), [2]),  # plane strain: w = 0 at every node
        node_dofs(np.flatnonzero(np.abs(X[:, 0]) < tol), [0]),  # symmetry x = 0
        node_dofs(np.flatnonzero(np.abs(X[:, 1]) < tol), [1]),  # symmetry y = 0
    ]
    return model, P, H, np.hypot(X[:, 0], X[:, 1]), fixed


def _surface_quads(P, H, radius):
    return select_quads(P, boundary_quads(H), lambda X: np.abs(np.hypot(X[:, 0], X[:, 1]) - radius) < 1e-9)


def _lame_pressure_error(element, nr, p=1e-6 * G):
    """Max relative error of u_r over the inner vertices (on the circle) under follower pressure p."""
    model, P, H, r, fixed = _annulus(element, nr)
    fixed = np.unique(np.concatenate(fixed))
    inner = FacetSet.from_quads(model, _surface_quads(P, H, A_IN))
    loads = Loads(pressures=(FollowerPressure(inner, np.full(inner.n_facets, p)),))
    state, info = StaticSolver(model, fixed).solve(
        SolidState.zeros(model.n_nodes), np.zeros(len(fixed)), loads
    )
    assert info.converged
    X = model.points
    ids = np.flatnonzero(np.abs(r[: model.n_vertices] - A_IN) < 1e-9 * A_IN)
    ur = (state.u[ids, 0] * X[ids, 0] + state.u[ids, 1] * X[ids, 1]) / r[ids]
    return float(np.abs(ur / _lame_radial(MATRIX.nu, p, A_IN) - 1).max())


#: Follower-pressure cylinder: (measured errors on nr = 2, 4, 8; smallest measured order).
LAME_PRESSURE = {
    "hex1": ((3.560e-2, 9.483e-3, 2.414e-3), 1.91),
    "hexs2": ((2.678e-2, 6.595e-3, 1.629e-3), 2.02),
    "hex2": ((2.837e-2, 6.778e-3, 1.650e-3), 2.04),
}


@pytest.mark.parametrize("element", FAMILIES)
def test_lame_cylinder_pressure_order_limited_by_straight_edges(element):
    """Thick cylinder a = 1 mm, b = 2 mm, plane strain, Neo-Hookean nu = 0.4999 (mixed, no locking),
    follower pressure p = 1e-6 G on the inner surface (linear regime: the finite-strain deviation
    ~ p/G is far below the errors); u_r at the inner vertices vs Lame, meshes nr = 2, 4, 8.

    Expected order 2 for hex1. The quadratic families also converge at order 2 here, not 3:
    the geometry stays trilinear, so the curved surfaces are polygons (mid-side nodes on the
    chords) and the O(h^2) geometry error dominates. Measured errors hex1 3.56e-2, 9.48e-3,
    2.41e-3 (orders 1.91, 1.97); hexs2 2.68e-2, 6.60e-3, 1.63e-3 (2.02, 2.02); hex2 2.84e-2,
    6.78e-3, 1.65e-3 (2.07, 2.04). Asserted: every order >= smallest measured - 0.3, the
    quadratic orders < 2.5 (if curved geometry arrives this fails and should be raised), and
    the finest error <= 1.1 x measured."""
    errors = np.array([_lame_pressure_error(element, n) for n in LAME_MESHES])
    orders = np.log2(errors[:-1] / errors[1:])
    measured, order = LAME_PRESSURE[element]
    assert np.all(orders >= order - 0.3), (errors, orders)
    if element != "hex1":
        assert np.all(orders < 2.5), (errors, orders)
    assert errors[-1] <= 1.1 * measured[-1], errors


def _lame_dirichlet_error(element, nr, p=1e-4 * G):
    """Max relative nodal error (all nodes, all components) with the exact Lame displacement
    prescribed at every node of the inner and outer surfaces; the solutions at +p and -p are
    differenced, (u(p) - u(-p)) / 2, which cancels the finite-strain terms of even order."""
    model, P, H, r, fixed = _annulus(element, nr)
    ring = model.face_nodes(np.concatenate([_surface_quads(P, H, A_IN), _surface_quads(P, H, B_OUT)]))
    fixed = np.unique(np.concatenate(fixed + [node_dofs(ring, [0, 1])]))
    X = model.points
    exact = np.zeros_like(X)
    exact[:, :2] = (_lame_radial(MATRIX.nu, p, r) / r)[:, None] * X[:, :2]
    solver = StaticSolver(model, fixed)
    u = []
    for sign in (1.0, -1.0):
        state, info = solver.solve(SolidState.zeros(model.n_nodes), sign * exact.ravel()[fixed])
        assert info.converged
        u.append(state.u)
    return float(np.abs(0.5 * (u[0] - u[1]) - exact).max() / np.abs(exact).max())


#: Exact boundary displacements: (measured errors on nr = 2, 4, 8; smallest measured order).
LAME_DIRICHLET = {
    "hex1": ((5.794e-7, 1.739e-7, 4.627e-8), 1.73),
    "hexs2": ((9.116e-4, 7.394e-5, 5.565e-6), 3.62),
    "hex2": ((3.728e-4, 3.533e-5, 2.867e-6), 3.40),
}


@pytest.mark.parametrize("element", FAMILIES)
def test_lame_field_element_order(element):
    """The element's own order, free of the geometry error: the same annulus (nu = 0.4999), the
    Lame field for p = 1e-4 G prescribed at every node of the inner and outer (polygonal)
    surfaces, so the exact solution on the meshed domain is Lame's; nodal max error over all
    nodes, meshes nr = 2, 4, 8.

    Expected: ~2 for hex1, >= 3 for the quadratic families. Measured: hex1 5.79e-7, 1.74e-7,
    4.63e-8 (orders 1.74, 1.91; the error is tiny because near incompressibility fixes the
    radial field B/r and Q1/P0 reproduces it closely); hexs2 9.12e-4, 7.39e-5, 5.57e-6 (3.62,
    3.73); hex2 3.73e-4, 3.53e-5, 2.87e-6 (3.40, 3.62). Asserted: every order >= smallest
    measured - 0.3 and the finest error <= 1.2 x measured."""
    errors = np.array([_lame_dirichlet_error(element, n) for n in LAME_MESHES])
    orders = np.log2(errors[:-1] / errors[1:])
    measured, order = LAME_DIRICHLET[element]
    assert np.all(orders >= order - 0.3), (errors, orders)
    assert errors[-1] <= 1.2 * measured[-1], errors


# --------------------------------------------------------------------------- 3. thin-wall bending

#: Tip deflection / Timoshenko on the 20 x 2 mesh, measured.
CANTILEVER = {"hex1": 0.6946, "hexs2": 0.9913, "hex2": 0.9934}


@pytest.mark.parametrize("element", FAMILIES)
def test_thin_wall_cantilever_bending(element):
    """Tube-wall strip: thickness t = 0.1 mm, length L = 20 t, width t, SVK (E = 2 GPa, nu =
    0.35), plane strain (w = 0), clamped at x = 0, tip shear F (dead, uniform over the end face)
    giving deflection/L ~ 7e-6. Mesh 20 x 2 x 1: two elements through the thickness, element
    length/thickness 2, as in the tube wall. Deflection of the tip's mid-plane nodes vs
    Timoshenko with E' = E/(1 - nu^2): F L^3/(3 E' I) + F L/(5/6 G A).

    Measured d/d_Timoshenko: hexs2 0.9913, hex2 0.9934 (the continuum limit, hex2 on 80 x 8, is
    0.9970: the clamped plane-strain root is 0.3 % stiffer than beam theory); hex1 0.6946, i.e.
    30.5 % too stiff (shear locking): the reason the tube wall uses a quadratic family.
    Asserted: quadratic families within 1 % of Timoshenko, hex1 more than 25 % too stiff, each
    within 0.002 of its measured ratio."""
    t, b = 1e-4, 1e-4
    L = 20 * t
    P, H = box_mesh(L, t, b, 20, 2, 1)
    model = _model(P, H, TUBE, element)
    X = model.points
    tol = 1e-9 * L
    root = np.flatnonzero(np.abs(X[:, 0]) < tol)
    fixed = np.unique(np.concatenate([node_dofs(np.arange(model.n_nodes), [2]), node_dofs(root, [0, 1])]))
    tip = FacetSet.from_quads(model, select_quads(P, boundary_quads(H), lambda Y: np.abs(Y[:, 0] - L) < tol))
    F = 1e-7  # N
    loads = Loads(tractions=(DeadTraction(tip, np.tile([0.0, -F / (t * b), 0.0], (tip.n_facets, 1))),))
    state, info = StaticSolver(model, fixed).solve(
        SolidState.zeros(model.n_nodes), np.zeros(len(fixed)), loads
    )
    assert info.converged
    mid = np.flatnonzero((np.abs(X[:, 0] - L) < tol) & (np.abs(X[:, 1] - t / 2) < tol))
    deflection = -state.u[mid, 1].mean()
    E, nu = TUBE.E, TUBE.nu
    I, area = b * t**3 / 12, b * t
    timoshenko = F * L**3 / (3 * E / (1 - nu**2) * I) + F * L / (5 / 6 * E / (2 * (1 + nu)) * area)
    ratio = deflection / timoshenko
    assert abs(ratio - CANTILEVER[element]) < 0.002, ratio
    if element == "hex1":
        assert ratio < 0.75, ratio
    else:
        assert abs(ratio - 1) < 0.01, ratio


# --------------------------------------------------------------------------- 4. face loads, volumes

#: int N_a dA / A on a rectangular face: corners, mid-sides, centre (FaceRule order).
FACE_SHARES = {
    "hex1": [1 / 4] * 4,
    "hexs2": [-1 / 12] * 4 + [1 / 3] * 4,
    "hex2": [1 / 36] * 4 + [1 / 9] * 4 + [4 / 9],
}


@pytest.mark.parametrize("element", FAMILIES)
def test_follower_pressure_on_a_face_resultant_and_nodal_shares(element):
    """Box 1 x 0.6 x 0.8 mm in 3 x 2 x 4 hexes, uniform pressure p = 0.1 MPa on the top face
    (y = 0.6 mm), undeformed: the assembled resultant is -p A e_y, and each facet's nodal loads
    are -p A_facet int N_a dA/A_facet e_y with the face element's shares: 1/4 (hex1); corners
    -1/12, mid-sides 1/3 (hexs2); corners 1/36, mid-sides 1/9, centre 4/9 (hex2).
    Tolerance 5e-15 of p A (resultant, measured <= 2.6e-16) and 5e-15 on the shares (measured
    <= 3.9e-16)."""
    size = 1e-3
    P, H = box_mesh(size, 0.6 * size, 0.8 * size, 3, 2, 4)
    model = _model(P, H, TUBE, element)
    fs = FacetSet.from_quads(
        model, select_quads(P, boundary_quads(H), lambda X: np.abs(X[:, 1] - 0.6 * size) < 1e-12)
    )
    p, area = 1e5, 0.8 * size**2
    pressure = FollowerPressure(fs, np.full(fs.n_facets, p))
    f_ext, _ = Loads(pressures=(pressure,)).external_force(model.ndof, model.points, False)
    resultant = f_ext.reshape(-1, 3).sum(axis=0)
    assert np.abs(resultant - [0.0, -p * area, 0.0]).max() <= 5e-15 * p * area
    f, _ = pressure.force_and_stiffness(model.points, False)  # (K, nf, 3) per facet node
    shares = -f[:, :, 1] / (p * fs.areas(model.points)[:, None])
    assert np.abs(shares - np.array(FACE_SHARES[element])).max() <= 5e-15
    assert np.abs(f[:, :, [0, 2]]).max() <= 5e-15 * p * area


def _randomly_deformed_box(element):
    P, H = distorted_box()
    model = _model(P, H, TUBE, element)
    rng = np.random.default_rng(1)
    u = 0.05 * 1e-3 / 3 * rng.uniform(-1, 1, (model.n_nodes, 3))  # any nodal values: curved faces
    return model, H, u


@pytest.mark.parametrize("element", FAMILIES)
def test_follower_pressure_on_closed_curved_surface_balances(element):
    """Distorted 3x3x3 box, every node moved randomly by up to 5 % of the spacing (curved,
    quadratic faces for hexs2/hex2), pressure p on the whole closed boundary: the nodal loads
    have zero resultant and zero moment (closed surface: int n da = int x x n da = 0; the face
    quadrature integrates them exactly). Tolerance 5e-15 of p L^2 and p L^3 (measured <= 4.0e-16
    and 5.5e-16)."""
    model, H, u = _randomly_deformed_box(element)
    fs = FacetSet.from_quads(model, boundary_quads(H))
    p, size = 1e5, 1e-3
    x = model.points + u
    f, _ = FollowerPressure(fs, np.full(fs.n_facets, p)).force_and_stiffness(x, False)
    assert np.abs(f.sum(axis=(0, 1))).max() <= 5e-15 * p * size**2
    assert np.abs(np.cross(x[fs.nodes], f).sum(axis=(0, 1))).max() <= 5e-15 * p * size**3


@pytest.mark.parametrize("element", FAMILIES)
def test_enclosed_volume_of_deformed_body_equals_int_J(element):
    """The same randomly deformed box: enclosed_volume of its whole boundary (side='inside', each
    axis) equals int J dV over the elements (both integrands are polynomials the quadratures
    integrate exactly). Tolerance 3e-15 (measured <= 4.4e-16)."""
    model, H, u = _randomly_deformed_box(element)
    fs = FacetSet.from_quads(model, boundary_quads(H))
    volume = float((model.w * det3(model.deformation_gradient(u))).sum())
    for axis in range(3):
        assert abs(enclosed_volume(model, u, fs, axis=axis, side="inside") / volume - 1) <= 3e-15


@pytest.mark.parametrize("element", FAMILIES)
def test_enclosed_volume_of_box_cavity(element):
    """Distorted 3x3x3 box with its centre hex removed: the cavity bounded by the six
    (non-planar, bilinear) faces around it. enclosed_volume (side='outside', each axis) equals
    the removed hex's volume undeformed, and det(I + A) times it under u = A X. Tolerance 3e-15
    (measured <= 6.7e-16)."""
    P, H = distorted_box()
    centre = 13
    model = _model(P, np.delete(H, centre, axis=0), TUBE, element)
    cavity = FacetSet.from_quads(model, H[centre][HEX_FACES])
    V0 = float(_model(P, H[[centre]], TUBE, "hex1").V0.sum())
    A = np.array([[0.05, 0.02, -0.01], [0.0, -0.03, 0.02], [0.01, 0.0, 0.04]])
    for u, V in ((np.zeros((model.n_nodes, 3)), V0), (model.points @ A.T, np.linalg.det(np.eye(3) + A) * V0)):
        for axis in range(3):
            assert abs(enclosed_volume(model, u, cavity, axis=axis) / V - 1) <= 3e-15
