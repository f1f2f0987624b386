"""Solid and fluid hex meshes: validity, volume fractions, named boundaries, interface matching."""

from functools import cache

import meshio
import numpy as np
import pytest
from test_geometry import config

from foam_case.mesh import corner_jacobians
from orchestrator.problem.geometry import CAVITY_SHAPES, GeometryConfig
from orchestrator.problem.mesh import (
    CAVITY,
    FLUID_PATCHES,
    LEVELS,
    MATRIX,
    SOLID_FACETS,
    TUBE,
    build_meshes,
    graded_layers,
    paired_layers,
    plot_cross_section,
    write_vtu,
)
from orchestrator.problem.scene import SceneError
from solid import hex_volumes
from solid.discretisation import HEX_FACES

#: Levels with stated accuracy; "draft" (quick looks, coupled-run tests) is checked separately.
ACCURATE = ("coarse", "medium", "fine")
CASES = [(shape, level) for shape in CAVITY_SHAPES for level in ACCURATE]

#: Documented solid hex ranges per level (the coarse dry cell must run in under a minute).
SOLID_HEX_RANGE = {"coarse": (2500, 3500), "medium": (20_000, 30_000), "fine": (70_000, 90_000)}
#: Meshed / requested volume fraction, curved shapes (chords of the curved walls).
FRACTION_TOL = {"coarse": 1e-2, "medium": 5e-3, "fine": 2.5e-3}


@cache
def meshes(shape, level):
    return build_meshes(config(shape), level)


def area_vectors(points, quads):
    """Vector area of each quad (m^2): half the cross product of its diagonals."""
    x = points[quads]
    return 0.5 * np.cross(x[:, 2] - x[:, 0], x[:, 3] - x[:, 1])


def unique_rows(keys):
    """Unique rows in lexicographic order and their counts (np.unique(axis=0), faster)."""
    keys = keys[np.lexsort(keys.T[::-1])]
    start = np.r_[True, np.any(keys[1:] != keys[:-1], axis=1)]
    return keys[start], np.diff(np.r_[np.flatnonzero(start), len(keys)])


def boundary_faces(cells):
    """Sorted-node keys of the hex faces used once (the boundary of the mesh)."""
    uniq, count = unique_rows(np.sort(cells[:, HEX_FACES].reshape(-1, 4), axis=1))
    return uniq[count == 1]


def face_keys(faces):
    return np.sort(np.vstack(list(faces)), axis=1)


@pytest.mark.parametrize("shape, level", CASES)
def test_valid_hexes_and_fractions(shape, level):
    """All 8 corner Jacobians of every solid and fluid hex are positive (VTK ordering), the
    meshes use every node (no cavity-only node in the solid), and the meshed tube / cavity
    volumes equal fraction * cell volume: slot rel. 1e-12, curved shapes FRACTION_TOL."""
    m = meshes(shape, level)
    cfg = config(shape)
    for points, cells in ((m.solid.points, m.solid.hexes), (m.fluid.points, m.fluid.cells)):
        assert corner_jacobians(points, cells).min() > 0.0
        assert np.array_equal(np.unique(cells), np.arange(len(points)))
    cell_volume = 0.25 * cfg.cell_height * cfg.cell_width * cfg.tube_half_length
    tube = hex_volumes(m.solid.points, m.solid.hexes[m.solid.region == TUBE]).sum()
    fluid = hex_volumes(m.fluid.points, m.fluid.cells).sum()
    solid = hex_volumes(m.solid.points, m.solid.hexes).sum()
    tol = 1e-12 if shape == "slot" else FRACTION_TOL[level]
    assert tube / cell_volume == pytest.approx(cfg.tube_volume_fraction, rel=tol)
    assert fluid / cell_volume == pytest.approx(cfg.fluid_volume_fraction, rel=tol)
    assert (solid + fluid) / cell_volume == pytest.approx(1.0, rel=1e-12)
    assert set(np.unique(m.solid.region)) == {MATRIX, TUBE}


@pytest.mark.parametrize("shape, level", CASES)
def test_named_boundaries(shape, level):
    """Solid facets and fluid patches lie on their planes, point outwards (area-weighted
    normal sum = outward normal x area, rel. 1e-9; divergence theorem: sum(x.n A)/3 = volume,
    rel. 1e-9) and cover each mesh's boundary exactly once."""
    m = meshes(shape, level)
    cfg = config(shape)
    H2, W2, L = 0.5 * cfg.cell_height, 0.5 * cfg.cell_width, cfg.tube_half_length
    s, f = m.solid, m.fluid
    assert set(s.facets) == set(SOLID_FACETS) and set(f.patches) == set(FLUID_PATCHES)
    x_wall0 = m.section.cavity_curve[0, 0]  # the cavity wall on y = 0
    h = m.section.cavity_half_height
    planes = {  # name: (axis, value, outward normal, area)
        "top": (1, H2, [0, 1, 0], W2 * L),
        "bottom": (1, 0.0, [0, -1, 0], (W2 - x_wall0) * L),
        "symmetry_x": (0, 0.0, [-1, 0, 0], (H2 - h) * L),
        "outer": (0, W2, [1, 0, 0], H2 * L),
        "symmetry_z": (2, 0.0, [0, 0, -1], None),
        "exit": (2, L, [0, 0, 1], None),
    }
    fluid_planes = {
        "symmetry_y": (1, 0.0, [0, -1, 0], x_wall0 * L),
        "symmetry_x": (0, 0.0, [-1, 0, 0], h * L),
        "symmetry_z": planes["symmetry_z"],
        "exit": planes["exit"],
    }
    for mesh_points, faces, table, cells in (
        (s.points, s.facets, planes, s.hexes),
        (f.points, f.patches, fluid_planes, f.cells),
    ):
        volume = hex_volumes(mesh_points, cells).sum()
        section_area = volume / L
        for name, (axis, value, normal, area) in table.items():
            quads = faces[name]
            assert np.all(mesh_points[quads][..., axis] == value), name
            area = section_area if area is None else area
            assert area_vectors(mesh_points, quads).sum(axis=0) == pytest.approx(
                area * np.array(normal), rel=1e-9, abs=1e-9 * area
            ), name
        everything = np.vstack(list(faces.values()))
        av = area_vectors(mesh_points, everything)
        centre = mesh_points[everything].mean(axis=1)
        assert np.abs(av.sum(axis=0)).max() < 1e-12 * np.abs(av).sum()  # closed surface
        assert (centre * av).sum() / 3.0 == pytest.approx(volume, rel=1e-9)
        keys = face_keys(faces.values())
        uniq, count = unique_rows(keys)
        assert count.max() == 1  # no face twice
        assert np.array_equal(uniq, boundary_faces(cells))
    # the cavity wall is the only curved boundary: its nodes are off all planes except at ends
    on_wall = s.points[s.nodes("interface")]
    assert np.all((on_wall[:, 0] < W2) & (on_wall[:, 1] < H2))


@pytest.mark.parametrize("shape, level", CASES)
def test_interface_matching(shape, level):
    """Fluid wall nodes and solid interface nodes coincide exactly (bitwise), cover both
    interface node sets, and the wall face map pairs faces with the same nodes and opposite
    normals."""
    m = meshes(shape, level)
    s, f = m.solid, m.fluid
    assert np.array_equal(f.points[m.fluid_wall_nodes], s.points[m.solid_interface_nodes])
    assert np.array_equal(np.sort(m.fluid_wall_nodes), f.nodes("wall"))
    assert np.array_equal(np.sort(m.solid_interface_nodes), s.nodes("interface"))
    to_solid = np.full(len(f.points), -1)
    to_solid[m.fluid_wall_nodes] = m.solid_interface_nodes
    fluid_faces = np.sort(to_solid[f.patches["wall"]], axis=1)
    solid_faces = np.sort(s.facets["interface"][m.wall_face_map], axis=1)
    assert np.array_equal(fluid_faces, solid_faces)
    solid_av = area_vectors(s.points, s.facets["interface"][m.wall_face_map])
    assert np.allclose(area_vectors(f.points, f.patches["wall"]), -solid_av, rtol=0, atol=1e-18)


@pytest.mark.parametrize("level", ACCURATE)
def test_level_table(level):
    """Hex counts per level within the documented ranges and equal to the table's formulas;
    >= 4 fluid cells across the half gap at y = 0 (more at finer levels); >= 4 elements
    through the tube wall."""
    m = meshes("slot", level)
    lv = LEVELS[level]
    lo, hi = SOLID_HEX_RANGE[level]
    assert lo <= len(m.solid.hexes) == lv.solid_hexes <= hi
    assert len(m.fluid.cells) == lv.fluid_cells
    # count from the mesh itself: fluid edges on y = 0 at z = 0, tube edges on y = 0
    bottom = m.fluid.patches["symmetry_y"]
    assert (m.fluid.points[bottom][:, :, 2].max(axis=1) == m.z[1]).sum() == lv.half_gap_cells
    assert lv.half_gap_cells >= {"coarse": 4, "medium": 6, "fine": 8}[level]
    tube_bottom = m.solid.facets["bottom"][:, 0]
    x_bottom = m.solid.points[tube_bottom, 0]
    in_tube = x_bottom < m.section.tube_outer_half_width - 1e-12
    assert in_tube.sum() == lv.tube * lv.z
    assert lv.tube >= 4


def test_z_grading():
    """Layers run 0..L_T, refine towards the exit with first/last thickness = z_grading
    (rel. 1e-12), and z_grading = 1 is uniform."""
    z = graded_layers(20, 10e-3, 5.0)
    dz = np.diff(z)
    assert z[0] == 0.0 and z[-1] == 10e-3 and np.all(dz[1:] < dz[:-1])
    assert dz[0] / dz[-1] == pytest.approx(5.0, rel=1e-12)
    assert np.allclose(np.diff(graded_layers(8, 1.0, 1.0)), 1 / 8, rtol=1e-12)
    m = build_meshes(GeometryConfig(), "coarse", z_grading=2.0)
    assert np.diff(m.z)[0] / np.diff(m.z)[-1] == pytest.approx(2.0, rel=1e-12)


def test_paired_layers_put_a_layer_at_the_midpoint_of_every_pair():
    """The even layers are graded_layers of half as many, the odd ones their midpoints
    (bitwise), so a quadratic element over two layers has its mid-nodes on the odd one."""
    z = paired_layers(12, 10e-3, 4.0)
    assert np.array_equal(z[::2], graded_layers(6, 10e-3, 4.0))
    assert np.array_equal(z[1::2], 0.5 * (z[:-2:2] + z[2::2]))
    with pytest.raises(ValueError, match="even"):
        paired_layers(7, 1.0, 1.0)


@pytest.mark.parametrize("shape", CAVITY_SHAPES)
def test_solid_hexes_over_two_layers_keep_the_fluid_mesh_and_its_wall(shape):
    """solid_z_step=2 (quadratic elements): the fluid mesh and the solid's points are those of
    solid_z_step=1, the solid has half the hexes and its odd layers' points are no hex's
    vertex (they are mid-nodes); each fluid wall face is the half of its solid face on its
    layer: two of its corners are the solid face's, and their vector areas add up to the
    solid face's (to 1e-18 m^2, round-off)."""
    m1, m2 = meshes(shape, "coarse"), build_meshes(config(shape), "coarse", solid_z_step=2)
    assert np.array_equal(m2.fluid.points, m1.fluid.points) and np.array_equal(m2.fluid.cells, m1.fluid.cells)
    assert np.array_equal(m2.solid.points, m1.solid.points)
    assert 2 * len(m2.solid.hexes) == len(m1.solid.hexes)
    odd = np.isin(m2.solid.points[:, 2], m2.z[1::2])
    assert odd.any() and not np.isin(np.flatnonzero(odd), m2.solid.hexes).any()
    assert np.array_equal(m2.fluid.points[m2.fluid_wall_nodes], m2.solid.points[m2.solid_interface_nodes])
    parent = m2.solid.facets["interface"][m2.wall_face_map]
    shared = (m2.wall_quads[:, :, None] == parent[:, None, :]).any(axis=2).sum(axis=1)
    assert np.all(shared == 2)
    halves = np.zeros((len(m2.solid.facets["interface"]), 3))
    np.add.at(halves, m2.wall_face_map, area_vectors(m2.solid.points, m2.wall_quads))
    whole = area_vectors(m2.solid.points, m2.solid.facets["interface"])
    assert np.allclose(halves, whole, rtol=0, atol=1e-18)
    with pytest.raises(ValueError, match="solid_z_step"):
        build_meshes(config(shape), "draft", solid_z_step=3)


def test_infeasible_and_unknown_level():
    """build_meshes raises SceneError for an infeasible section, ValueError for a bad level."""
    with pytest.raises(SceneError, match="tube_volume_fraction"):
        build_meshes(GeometryConfig(tube_volume_fraction=0.6))
    with pytest.raises(ValueError, match="coarse"):
        build_meshes(GeometryConfig(), "huge")


def test_outputs(tmp_path):
    """write_vtu round-trips through meshio (points exact, hexes and region kept) and
    plot_cross_section writes a PNG."""
    m = meshes("rounded_slot", "coarse")
    path = write_vtu(m.solid, tmp_path / "solid.vtu")
    back = meshio.read(path)
    assert np.array_equal(back.points, m.solid.points)
    assert np.array_equal(back.cells_dict["hexahedron"], m.solid.hexes)
    assert np.array_equal(back.cell_data["region"][0], m.solid.region)
    write_vtu(m.fluid, tmp_path / "fluid.vtu")
    png = plot_cross_section(m, tmp_path / "section.png")
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def fv_gap_flow_error(x_nodes):
    """Relative flow-rate error of a cell-centred two-point-flux finite-volume solution of
    w'' = -1 on the half gap [0, a] (w'(0) = 0, w(a) = 0) on the cells x_nodes; exact a^3 / 3."""
    d = np.diff(x_nodes)
    centre = 0.5 * (x_nodes[1:] + x_nodes[:-1])
    n = len(d)
    A = np.zeros((n, n))
    for i in range(n - 1):  # interior faces
        c = 1.0 / (centre[i + 1] - centre[i])
        A[i, i] -= c
        A[i + 1, i + 1] -= c
        A[i, i + 1] += c
        A[i + 1, i] += c
    A[-1, -1] -= 1.0 / (x_nodes[-1] - centre[-1])  # wall face, w = 0
    w = np.linalg.solve(A, -d)
    return (w @ d) / (x_nodes[-1] ** 3 / 3.0) - 1.0


def duct_flow(a, b):
    """Flow rate of w'' = -1 in the rectangle |x| < a, |y| < b (a <= b): series solution."""
    n = np.arange(1, 400, 2)
    series = np.sum(np.tanh(n * np.pi * b / (2 * a)) / n**5)
    return 4 * b * a**3 / 3 * (1 - 192 * a / (np.pi**5 * b) * series)


@pytest.mark.parametrize("level", ACCURATE)
def test_poiseuille_resolution(level):
    """The cavity resolves a Poiseuille flow: across the half gap at y = 0 a finite-volume
    flow rate is within 1.05 % (every shape), and in the slot a Q1 finite-element flow rate
    over the quarter cavity mesh is within 1 % of the rectangular-duct series solution."""
    import skfem
    from skfem.models.poisson import laplace, unit_load

    for shape in CAVITY_SHAPES:
        f = meshes(shape, level).fluid
        on_bottom = f.points[f.nodes("symmetry_y")]
        x = np.unique(on_bottom[on_bottom[:, 2] == 0.0, 0])
        assert abs(fv_gap_flow_error(x)) < 0.0105, shape

    m = meshes("slot", level)
    cavity = m.plane.region == CAVITY
    ids, local = np.unique(m.plane.quads[cavity], return_inverse=True)
    quad_mesh = skfem.MeshQuad(m.plane.points[ids].T.copy(), local.reshape(-1, 4).T.copy())
    basis = skfem.Basis(quad_mesh, skfem.ElementQuad1(), intorder=2)
    px, py = quad_mesh.p
    s = m.section
    wall = np.flatnonzero((px == s.half_gap) | (py == s.cavity_half_height))
    w = skfem.solve(*skfem.condense(laplace.assemble(basis), unit_load.assemble(basis), D=wall))
    quarter_flow = unit_load.assemble(basis) @ w
    assert 4 * quarter_flow == pytest.approx(duct_flow(s.half_gap, s.cavity_half_height), rel=1e-2)


@pytest.mark.parametrize("shape, level", CASES)
def test_cross_section_quality(shape, level):
    """Cross-section quads stay well shaped: every corner angle within 35..145 degrees and the
    longest / shortest edge ratio below 35 (the slender cavity cells next to the wall, graded
    towards the cavity corner, are the longest: 30.2 / 32.0 / 32.7 in the rounded slot at
    coarse / medium / fine, the limit of one refinement family)."""
    plane = meshes(shape, level).plane
    x = plane.points[plane.quads]
    edge = np.roll(x, -1, axis=1) - x
    length = np.linalg.norm(edge, axis=2)
    before = -np.roll(edge, 1, axis=1)
    cos = (edge * before).sum(axis=2) / (length * np.roll(length, 1, axis=1))
    angle = np.degrees(np.arccos(np.clip(cos, -1.0, 1.0)))
    assert 35.0 < angle.min() and angle.max() < 145.0
    assert (length.max(axis=1) / length.min(axis=1)).max() < 35.0


def test_draft_level_is_a_valid_matching_mesh():
    """The draft slot mesh: positive corner Jacobians, exact volume fractions (1e-12),
    interface nodes shared bit for bit, 5 fluid cells across the half gap."""
    m = meshes("slot", "draft")
    assert corner_jacobians(m.solid.points, m.solid.hexes).min() > 0
    assert corner_jacobians(m.fluid.points, m.fluid.cells).min() > 0
    cell = m.section.cell_width * m.section.cell_height / 4 * m.z[-1]
    fluid = hex_volumes(m.fluid.points, m.fluid.cells).sum() / cell
    assert abs(fluid - 0.075) < 1e-12
    np.testing.assert_array_equal(m.fluid.points[m.fluid_wall_nodes], m.solid.points[m.solid_interface_nodes])
    assert LEVELS["draft"].half_gap_cells == 5
