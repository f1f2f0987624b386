"""Cross-sections in generalized plane strain (solid.section).

References: the one-layer hexahedral model of the same family with z-uniform fields (the
section is that model's exact reduction); homogeneous deformations (patch test); finite
differences of the model's own forces; closed forms for pressure resultants and areas.
"""

import numpy as np
import pytest

from orchestrator.models.solid_cell import materials, section_model, solid_model
from orchestrator.problem.mesh import MATRIX, TUBE, build_section_meshes
from orchestrator.problem.scene import load_scene
from solid import (
    EdgePressure,
    EdgeSet,
    FacetSet,
    FollowerPressure,
    Loads,
    NeoHookean,
    NewtonOptions,
    SaintVenantKirchhoff,
    SectionModel,
    SolidState,
    StaticSolver,
    enclosed_volume,
    nodal_reactions,
    node_dofs,
    strain_energy,
)

FAMILIES = ["hex1", "hexs2", "hex2"]
SIZE = 1e-3


def _distorted_square(n=3, seed=0, amp=0.2):
    """An n x n quad mesh of the square [0, SIZE]^2, interior vertices moved at random."""
    g = np.linspace(0.0, SIZE, n + 1)
    X, Y = np.meshgrid(g, g, indexing="ij")
    points = np.stack([X.ravel(), Y.ravel()], axis=1)
    inside = np.all((points > 0.1 * SIZE / n) & (points < SIZE * (1 - 0.1 / n)), axis=1)
    points[inside] += amp * SIZE / n * np.random.default_rng(seed).uniform(-1, 1, (inside.sum(), 2))
    ids = np.arange((n + 1) ** 2).reshape(n + 1, n + 1)
    quads = np.stack([ids[:-1, :-1], ids[1:, :-1], ids[1:, 1:], ids[:-1, 1:]], axis=-1).reshape(-1, 4)
    return points, quads


def _boundary_edges(quads):
    edges = np.stack([quads, np.roll(quads, -1, axis=1)], axis=2).reshape(-1, 2)
    keys, counts = np.unique(np.sort(edges, axis=1), axis=0, return_counts=True)
    return keys[counts == 1]


@pytest.fixture(scope="module", params=FAMILIES)
def layer_and_section(request):
    """The default scene's coarse section as one hex layer (3D) and as a SectionModel."""
    scene = load_scene(
        "cases/default.toml",
        [f"numerics.tube_element={request.param}", f"numerics.matrix_element={request.param}"],
    )
    meshes = build_section_meshes(scene.geometry, "coarse")
    return scene, meshes, solid_model(scene, meshes.solid), section_model(scene, meshes)


def _solve_layer(model, meshes, v, p, eps):
    """The hex layer under top displacement v, cavity pressure p and axial strain eps."""
    m, L = meshes.solid, meshes.thickness
    z = model.points[:, 2]
    top = node_dofs(model.face_nodes(m.facets["top"]), [1])
    back = node_dofs(np.flatnonzero(np.isclose(z, L)), [2])
    fixed = np.unique(
        np.concatenate(
            [
                node_dofs(model.face_nodes(m.facets["bottom"]), [1]),
                node_dofs(model.face_nodes(m.facets["symmetry_x"]), [0]),
                node_dofs(model.face_nodes(m.facets["outer"]), [0]),
                node_dofs(np.arange(model.n_nodes), [2]),
                top,
            ]
        )
    )
    values = np.where(np.isin(fixed, top), v, 0.0) + np.where(fixed % 3 == 2, eps * z[fixed // 3], 0.0)
    wall = FacetSet.from_quads(model, m.facets["interface"])
    loads = Loads(pressures=(FollowerPressure(wall, np.full(wall.n_facets, p)),))
    solver = StaticSolver(model, fixed, NewtonOptions(follower_stiffness="full", linear_solver="scipy"))
    state, info = solver.solve(SolidState.zeros(model.n_nodes), values, loads)
    assert info.converged
    r = nodal_reactions(model, state, loads)
    return {
        "force": r[top].sum() / L,
        "axial_force": r[back].sum(),
        "area": enclosed_volume(model, state, wall, axis=0) / L,
        "energy": strain_energy(model, state) / L,
    }


def _section_problem(model, meshes, p):
    """The slice model's supports on the section: the solver (fixed dofs), the top's y dofs,
    the wall's edges and the cavity pressure ``p`` on them."""
    edges = meshes.section_edges
    top = node_dofs(model.edge_nodes(edges("top")), [1])
    fixed = np.unique(
        np.concatenate(
            [
                node_dofs(model.edge_nodes(edges("bottom")), [1]),
                node_dofs(model.edge_nodes(edges("symmetry_x")), [0]),
                node_dofs(model.edge_nodes(edges("outer")), [0]),
                model.unused_dofs,
                [model.axial_dof],
                top,
            ]
        )
    )
    wall = EdgeSet.from_edges(model, edges("interface"))
    loads = Loads(pressures=(EdgePressure(wall, np.full(wall.n_facets, p)),))
    solver = StaticSolver(model, fixed, NewtonOptions(follower_stiffness="full", linear_solver="scipy"))
    return solver, top, wall, loads


def _solve_section(model, meshes, v, p, eps):
    solver, top, wall, loads = _section_problem(model, meshes, p)
    fixed = solver.fixed_dofs
    values = np.where(np.isin(fixed, top), v, 0.0) + np.where(fixed == model.axial_dof, eps, 0.0)
    state, info = solver.solve(SolidState.zeros(model.n_nodes), values, loads)
    assert info.converged
    r = nodal_reactions(model, state, loads)
    return {
        "force": r[top].sum(),
        "axial_force": r[model.axial_dof],
        "area": wall.enclosed_volume(model.points + state.u, axis=0),
        "energy": strain_energy(model, state),
    }


@pytest.mark.parametrize("p_of_G", [0.0, 0.5], ids=["dry", "pressurised"])
def test_section_is_the_hex_layer_with_uniform_fields(layer_and_section, p_of_G):
    """Top displacement -1.25 % of H, axial strain 1e-3, cavity pressure 0 or G/2: the
    section's per-length top force, axial force, cavity area and energy equal the hex
    layer's to 1e-8 (both are Newton solutions to a residual of 1e-8 of the forces;
    measured at most 1.1e-9, hex1 dry; 1.4e-12 for the quadratic families)."""
    scene, meshes, layer, section = layer_and_section
    v, p, eps = scene.amplitude, p_of_G * scene.matrix.G, 1e-3
    a = _solve_layer(layer, meshes, v, p, eps)
    b = _solve_section(section, meshes, v, p, eps)
    for name in a:
        assert b[name] == pytest.approx(a[name], rel=1e-8), name


@pytest.mark.parametrize("scale", [1e-6, 0.05], ids=["small", "finite"])
@pytest.mark.parametrize(
    "material", [SaintVenantKirchhoff(2000e6, 0.35), NeoHookean(10e6, 0.4995)], ids=["svk", "nh_mixed"]
)
@pytest.mark.parametrize("family", FAMILIES)
def test_patch_homogeneous_deformation(family, material, scale):
    """Distorted 3 x 3 mesh, boundary nodes at u = A X and the axial strain prescribed: the
    interior nodes reproduce the linear field to 1e-12 of max |u| (measured 9e-14) and the
    section's axial force is the homogeneous one, S_zz F_zz x area, to 1e-12 (measured 1.6e-15)."""
    points, quads = _distorted_square()
    model = SectionModel(points, quads, np.zeros(len(quads), int), [material], element=family)
    A = scale * np.array([[0.8, 0.3], [-0.2, -0.6]])
    eps = 0.5 * scale
    X = model.points[: model.n_section, :2]
    exact = X @ A.T
    boundary = model.edge_nodes(_boundary_edges(quads))
    fixed = np.concatenate([node_dofs(boundary, [0, 1]), model.unused_dofs, [model.axial_dof]])
    full = np.zeros((model.n_nodes, 3))
    full[: model.n_section, :2] = exact
    full[model.axial_node, 2] = eps
    state, info = StaticSolver(model, fixed).solve(SolidState.zeros(model.n_nodes), full.ravel()[fixed])
    assert info.converged
    assert np.abs(state.u[: model.n_section, :2] - exact).max() <= 1e-12 * np.abs(exact).max()
    F = np.eye(3)
    F[:2, :2] += A
    F[2, 2] += eps
    _, S, _ = material.pointwise(F[None])
    if material.has_volumetric:  # the mixed pressure of a homogeneous state is the pointwise one
        J = np.linalg.det(F)
        S = S + J * material.volumetric(np.array([J]))[1][:, None, None] * np.linalg.inv(F.T @ F)[None]
    axial = nodal_reactions(model, state)[model.axial_dof]
    assert axial == pytest.approx(F[2, 2] * S[0, 2, 2] * SIZE**2, rel=1e-12)


@pytest.mark.parametrize("family", FAMILIES)
def test_tangent_is_the_derivative_of_the_forces(family):
    """At a deformed state with axial strain, K du equals the central difference of the
    internal forces along du, in-plane and axial, in the mixed Neo-Hookean and the SVK
    region: 1e-7 (measured 1.5e-10 to 2.7e-9, the differences' round-off: it falls tenfold
    from steps of 1e-4 to 1e-3 of du)."""
    scene = load_scene(
        "cases/default.toml", [f"numerics.tube_element={family}", f"numerics.matrix_element={family}"]
    )
    model = section_model(scene, build_section_meshes(scene.geometry, "coarse"))
    rng = np.random.default_rng(1)
    u = rng.normal(size=model.ndof) * 2e-9
    u[model.unused_dofs], u[model.axial_dof] = 0.0, 2e-3
    Ke = model.kernel(u).Ke
    for direction in ("in-plane", "axial"):
        d = np.zeros(model.ndof)
        if direction == "in-plane":
            d = rng.normal(size=model.ndof) * 1e-9
            d[model.unused_dofs], d[model.axial_dof] = 0.0, 0.0
        else:
            d[model.axial_dof] = 1e-3
        Kd = np.zeros(model.ndof)
        np.add.at(Kd, model.edofs, np.einsum("mab,mb->ma", Ke, d[model.edofs]))
        h = 1e-3
        fd = (model.kernel(u + h * d, False).f_int - model.kernel(u - h * d, False).f_int) / (2 * h)
        assert np.linalg.norm(Kd - fd) <= 1e-7 * np.linalg.norm(fd), direction
    assert set(np.unique(model.element_region)) == {MATRIX, TUBE}


@pytest.mark.parametrize("family", ["hex1", "hex2"])
def test_edge_pressure_resultant_area_and_load_stiffness(family):
    """Pressure p on the left side (x = 0) of a square section stretched by lambda and
    deformed affinely: the force resultant is p lambda |edge| along +x (the solid's outward
    normal is -x), the area left of the edges is lambda x_edge |edge|, both to 1e-12; the
    load stiffness matches central differences of the forces to 2e-9 (measured 1.3e-10: the
    forces are quadratic in the coordinates, so the differences are exact but for round-off)."""
    points, quads = _distorted_square(n=2, amp=0.0)
    model = SectionModel(points, quads, np.zeros(len(quads), int), [NeoHookean(10e6, 0.45)], element=family)
    left = _boundary_edges(quads)
    left = left[np.all(np.isclose(points[left, 0], 0.0), axis=1)]
    edges = EdgeSet.from_edges(model, left)
    p, stretch = 2e5, 1.02
    x = model.points.copy()
    x[:, 0] = 0.3e-3 + 0.9 * x[:, 0]  # the left side moves to x = 0.3 mm
    x[:, 1] *= 1.1
    x[model.axial_node, 2] = stretch
    load = EdgePressure(edges, np.full(edges.n_facets, p))
    f, K = load.force_and_stiffness(x, True)
    total = np.bincount(edges.dofs.ravel(), weights=f.ravel(), minlength=model.ndof).reshape(-1, 3)
    assert total[:, 0].sum() == pytest.approx(p * stretch * 1.1 * SIZE, rel=1e-12)
    assert abs(total[:, 1].sum()) <= 1e-12 * p * SIZE
    assert edges.enclosed_volume(x) == pytest.approx(stretch * 0.3e-3 * 1.1 * SIZE, rel=1e-12)
    rng = np.random.default_rng(2)
    d = rng.normal(size=x.shape) * 1e-6
    d[:, 2] = 0.0
    d[model.axial_node, 2] = 1e-2
    h = 1e-4
    fp, _ = load.force_and_stiffness(x + h * d, False)
    fm, _ = load.force_and_stiffness(x - h * d, False)
    Kd = np.einsum("kab,kb->ka", K, d.ravel()[edges.dofs])
    fd = (fp - fm) / (2 * h)
    assert np.abs(-Kd - fd).max() <= 2e-9 * np.abs(fd).max()


def test_linear_response_is_the_derivative_of_the_equilibrium():
    """The default section at its peak compression under G/2: the response to the axial strain
    (one tangent solve) equals the derivative of nonlinear solves at eps = 1e-4 and 1e-5,
    extrapolated (Richardson), to 1e-10 of its largest component (measured 3.5e-12; the two
    forward differences are 8.5e-8 apart)."""
    scene = load_scene("cases/default.toml")
    meshes = build_section_meshes(scene.geometry, "coarse")
    model = section_model(scene, meshes)
    v, p = scene.amplitude, 0.5 * scene.matrix.G
    solver, top, _, loads = _section_problem(model, meshes, p)
    fixed = solver.fixed_dofs
    at = np.where(np.isin(fixed, top), v, 0.0)
    axial = (fixed == model.axial_dof).astype(float)
    state, _ = solver.solve(SolidState.zeros(model.n_nodes), at, loads)
    du = solver.linear_response(state, axial, loads)
    slopes = []
    for h in (1e-4, 1e-5):
        stretched, info = solver.solve(state, at + h * axial, loads, start_loads=loads)
        assert info.converged
        slopes.append((stretched.u - state.u) / h)
    exact = slopes[1] + (slopes[1] - slopes[0]) / 9
    assert np.abs(du - exact).max() <= 1e-10 * np.abs(exact).max()
    assert materials(scene)[MATRIX].has_volumetric
