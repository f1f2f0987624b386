"""One mesh, two quadratic families: hexs2 (20-node) elements beside hex2 (27-node) ones.

A hexs2 element of a mixed mesh is a hex2 element whose six face nodes and centre node follow
the serendipity interpolant of its 20 nodes; a hex2 face shared with it takes the same
constraint, so the interface is conforming by construction. The references: the native
20-node element (the constrained space is the serendipity space, so the two must agree to
round-off), the linear field (patch test), and the minimum of the potential energy (the mixed
space lies between the two uniform ones).
"""

import numpy as np
import pytest
import skfem

from orchestrator.problem.scene import SceneError, load_scene
from solid import (
    FacetSet,
    NeoHookean,
    SaintVenantKirchhoff,
    SolidModel,
    SolidState,
    StaticSolver,
    node_dofs,
)
from solid.discretisation import element_families
from solid.section import SectionModel
from solid.simple_meshes import boundary_quads, box_mesh, distorted_box, select_quads
from solid.solvers import DynamicSolver, NewtonOptions

TUBE = SaintVenantKirchhoff(2000e6, 0.35, rho=1200.0)
MATRIX = NeoHookean(10e6, 0.4995, rho=1000.0)


def _checkerboard(H):
    """Region 0 (tube, SVK) and 1 (matrix, NH) alternating, so that most faces are shared."""
    return np.arange(len(H)) % 2


def _stretch(model):
    """Face x = 0 clamped, face x = 1 mm moved by (0.1, 0.05 z / 1 mm, 0) mm: dofs and values."""
    X = model.points
    left = np.flatnonzero(X[:, 0] < 1e-12)
    right = np.flatnonzero(X[:, 0] > 1e-3 - 1e-12)
    fixed = np.concatenate([node_dofs(left), node_dofs(right)])
    values = np.zeros((len(left) + len(right), 3))
    values[len(left) :, 0] = 1e-4
    values[len(left) :, 1] = 0.05 * X[right, 2]
    return fixed, values.ravel()


def _solve(P, H, region, element):
    model = SolidModel(P, H, region, [TUBE, MATRIX], element=element)
    fixed, values = _stretch(model)
    tight = NewtonOptions(rtol=1e-13, atol=1e-15)  # to round-off: the comparisons are exact
    state, info = StaticSolver(model, fixed, tight).solve(SolidState.zeros(model.n_nodes), values)
    assert info.converged
    return model, state


def test_hexs2_through_the_constraint_is_the_native_20_node_element():
    """Every element hexs2, once natively and once as constrained hex2 elements (a hex2 region
    without elements makes the mesh mixed): the same nodal displacements at the 20-node
    element's nodes (which are the hex2 basis's first nodes) and the same stored energy.

    Tolerance 1e-12 relative: measured 2.3e-15 on u, 2.8e-15 on the energy (Newton to round-off
    both ways)."""
    P, H = distorted_box()
    matrix_only = np.ones(len(H), dtype=int)
    native, u_native = _solve(P, H, matrix_only, "hexs2")
    mixed, u_mixed = _solve(P, H, matrix_only, ("hex2", "hexs2"))
    assert mixed.constraint is not None and native.constraint is None
    n = native.n_nodes
    assert np.array_equal(native.points, mixed.points[:n])
    assert np.abs(u_mixed.u[:n] - u_native.u).max() <= 1e-12 * np.abs(u_native.u).max()
    assert mixed.strain_energy(u_mixed.u) == pytest.approx(native.strain_energy(u_native.u), rel=1e-12)


def test_the_constrained_nodes_follow_the_serendipity_interpolant():
    """Weights of a face centre: -1/4 on the face's corners, 1/2 on its mid-sides; of an element
    centre: -1/4 on the corners, 1/4 on the edge nodes. A field quadratic in x, y, z (in the
    serendipity space on an undistorted box) is reproduced at every constrained node."""
    P, H = box_mesh(1e-3, 1e-3, 1e-3, 2, 2, 2)
    model = SolidModel(P, H, _checkerboard(H), [TUBE, MATRIX], element=("hex2", "hexs2"))
    c = model.constraint
    assert c is not None
    weights = sorted({round(w, 12) for w in c.matrix.data})
    assert weights == [-0.25, 0.25, 0.5]
    assert np.allclose(c.matrix.sum(axis=1), 1.0, rtol=0, atol=1e-14)
    X = model.points / 1e-3
    field = np.stack(
        [X[:, 0] ** 2 + X[:, 1] * X[:, 2], X[:, 1] ** 2 - X[:, 0], X[:, 2] ** 2 * X[:, 0]], axis=1
    )
    assert np.abs(c.complete(np.where(c.mask[:, None], 7.0, field)) - field).max() <= 1e-14


@pytest.mark.parametrize("scale", [1e-6, 0.05], ids=["small", "finite"])
@pytest.mark.parametrize("material", [TUBE, MATRIX], ids=["svk", "nh_mixed"])
def test_a_mixed_mesh_passes_the_patch_test(material, scale):
    """Distorted 3x3x3 box of one material, its elements alternating as hex2 / hexs2: the
    boundary nodes prescribed u = A X, every interior node (the constrained ones included)
    reproduces it.

    Tolerance 1e-12 relative, as the uniform families' patch test for the nearly incompressible
    matrix (measured: SVK 1.7e-15, Neo-Hookean at nu = 0.4995 2.4e-13)."""
    P, H = distorted_box()
    model = SolidModel(P, H, _checkerboard(H), [material, material], element=("hex2", "hexs2"))
    A = scale * np.array([[1.0, 0.3, -0.2], [0.1, -0.8, 0.4], [-0.3, 0.2, 0.5]])
    exact = model.points @ A.T
    fixed = node_dofs(model.face_nodes(boundary_quads(H)))
    state, info = StaticSolver(model, fixed).solve(SolidState.zeros(model.n_nodes), exact.ravel()[fixed])
    assert info.converged
    assert np.abs(state.u - exact).max() <= 1e-12 * np.abs(exact).max()


def test_the_mixed_space_lies_between_the_two_uniform_ones():
    """Under prescribed displacements the discrete solution minimises the stored energy over its
    space; hexs2 in both regions is a subspace of the mixed mesh's, which is one of hex2's. So
    E(hex2) <= E(mixed) <= E(hexs2), either way round, and the mixed meshes lie strictly inside.

    Reference: the minimum-energy principle (the condensed pressure leaves an energy of u alone)."""
    P, H = distorted_box()
    region = _checkerboard(H)
    energy = {}
    for element in ["hex2", ("hex2", "hexs2"), ("hexs2", "hex2"), "hexs2"]:
        model, state = _solve(P, H, region, element)
        energy[element] = model.strain_energy(state.u)
    for mixed in [("hex2", "hexs2"), ("hexs2", "hex2")]:
        assert energy["hex2"] < energy[mixed] < energy["hexs2"]


def test_the_mass_of_a_mixed_mesh_is_its_volume_times_density():
    """A rigid translation's mass: 1^T M 1 = sum rho V per component (the constrained nodes'
    mass goes to the nodes they follow); a dynamic step converges and returns the constrained
    nodes at their interpolated values."""
    P, H = distorted_box()
    region = _checkerboard(H)
    model = SolidModel(P, H, region, [TUBE, MATRIX], element=("hex2", "hexs2"))
    Me = model.element_mass()
    ones = np.zeros(model.ndof)
    ones[0::3] = 1.0
    mass = sum(float(ones[d] @ m @ ones[d]) for d, m in zip(model.edofs, Me, strict=True))
    rho = np.array([TUBE.rho, MATRIX.rho])[region]
    assert mass == pytest.approx(float(rho @ model.V0), rel=1e-12)
    fixed, values = _stretch(model)
    solver = DynamicSolver(model, fixed)
    state, info = solver.step(SolidState.zeros(model.n_nodes), 1e-6, values)
    assert info.converged
    c = model.constraint
    assert np.abs(state.u[c.nodes] - c.matrix @ state.u[: c.matrix.shape[1]]).max() == 0.0


def test_the_section_of_a_mixed_mesh():
    """The 2D section (quad2 / quads2): all-serendipity through the constraint equals the native
    quads2 section to round-off (measured 1e-16 relative), and a mixed section's free dofs are
    the hex2 section's less one interior node per quads2 element."""
    P, H = box_mesh(1e-3, 1e-3, 1e-3, 3, 3, 1)
    bottom = H[:, :4]
    pts = P[: bottom.max() + 1, :2]
    region = np.arange(len(bottom)) % 2
    native = SectionModel(pts, bottom, np.ones(len(bottom), int), [TUBE, MATRIX], element="hexs2")
    mixed = SectionModel(pts, bottom, np.ones(len(bottom), int), [TUBE, MATRIX], element=("hex2", "hexs2"))
    u = np.zeros((native.n_nodes, 3))
    rng = np.random.default_rng(1)
    u[: native.n_section, :2] = 1e-5 * rng.standard_normal((native.n_section, 2))
    u[native.axial_node, 2] = 0.01
    um = np.zeros((mixed.n_nodes, 3))
    um[: native.n_section] = u[: native.n_section]
    um[mixed.axial_node] = u[native.axial_node]
    assert mixed.strain_energy(um) == pytest.approx(native.strain_energy(u), rel=1e-12)
    half = SectionModel(pts, bottom, region, [TUBE, MATRIX], element=("hex2", "hexs2"))
    assert len(half.constraint.nodes) == np.count_nonzero(region == 1)


def test_a_facet_set_on_hexs2_faces_has_the_8_node_rule():
    """Loads on faces whose centre is constrained use the 8-node face (no load on a node that
    is not an unknown); a set over faces of both families is refused."""
    P, H = box_mesh(1e-3, 1e-3, 1e-3, 2, 2, 1)
    region = (P[H].mean(axis=1)[:, 0] > 0.5e-3).astype(int)  # x < 0.5 mm: hex2, beyond: hexs2
    model = SolidModel(P, H, region, [TUBE, MATRIX], element=("hex2", "hexs2"))
    quads = boundary_quads(H)
    top = select_quads(P, quads, lambda X: np.isclose(X[:, 2], 1e-3))
    x_mid = P[top].mean(axis=1)[:, 0]
    assert FacetSet.from_quads(model, top[x_mid < 0.5e-3]).nodes.shape[1] == 9
    assert FacetSet.from_quads(model, top[x_mid > 0.5e-3]).nodes.shape[1] == 8
    with pytest.raises(ValueError, match="one element family"):
        FacetSet.from_quads(model, top)


def test_only_the_quadratic_families_mix():
    assert element_families(("hex2", "hexs2"), 2) == ("hex2", "hexs2")
    with pytest.raises(ValueError, match="only hex2 and hexs2 mix"):
        element_families(("hex2", "hex1"), 2)


def test_a_scene_takes_a_hexs2_tube_in_a_hex2_matrix_and_refuses_hex1_beside_them():
    mixed = load_scene("cases/default.toml", ["numerics.tube_element=hexs2"])
    assert (mixed.numerics.tube_element, mixed.numerics.matrix_element) == ("hexs2", "hex2")
    with pytest.raises(
        SceneError, match=r"numerics.matrix_element = 'hex2' with numerics.tube_element = 'hex1'"
    ):
        load_scene("cases/default.toml", ["numerics.tube_element=hex1"])


def test_skfem_numbers_the_serendipity_nodes_first():
    """The construction rests on it: ElementHexS2's nodes are ElementHex2's first 20 and
    ElementQuadS2's are ElementQuad2's first 8, in the same places."""
    assert np.array_equal(skfem.ElementHex2().doflocs[:20], skfem.ElementHexS2().doflocs)
    assert np.array_equal(skfem.ElementQuad2().doflocs[:8], skfem.ElementQuadS2().doflocs)
