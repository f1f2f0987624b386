"""The fluid mesh's harmonic extension (orchestrator.coupling.mesh_motion), without OpenFOAM."""

import numpy as np
import pytest

from foam_case.case import CaseConfig
from foam_case.mesh import HexMesh, box_mesh
from foam_case.units import FluidProperties
from orchestrator.coupling.mesh_motion import HarmonicExtension, hex_laplacian
from solid import hex_volumes

A, B, L = 5e-5, 7.5e-4, 1e-2
CONFIG = CaseConfig(FluidProperties(970.0, 1.0), mesh_motion="harmonic")


def distorted_box(seed=0, amount=0.3):
    """box_mesh with its interior points moved at random by up to ``amount`` of a cell
    (the boundary planes stay planes), so that no element is a scaled cube."""
    box = box_mesh(A, B, L, 3, 5, 6)
    pts = box.points.copy()
    cell = np.array([A / 3, B / 5, L / 6])
    inside = np.all((pts > 1e-9 * cell) & (pts < np.array([A, B, L]) - 1e-9 * cell), axis=1)
    rng = np.random.default_rng(seed)
    pts[inside] += amount * cell * rng.uniform(-0.5, 0.5, (inside.sum(), 3))
    return HexMesh(pts, box.cells, box.patches)


def test_laplacian_of_a_linear_field_has_the_mesh_volume_as_energy():
    """grad x = e_x exactly in trilinear elements, so x^T K x = integral 1 = the volume
    (to 1e-12 on a distorted mesh), and K annihilates constants."""
    mesh = distorted_box()
    k = hex_laplacian(mesh.points, mesh.cells)
    volume = hex_volumes(mesh.points, mesh.cells).sum()
    assert volume == pytest.approx(A * B * L, rel=1e-12)  # the boundary is the box's
    for axis in range(3):
        x = mesh.points[:, axis]
        assert x @ (k @ x) == pytest.approx(volume, rel=1e-12)
    np.testing.assert_allclose(k @ np.ones(len(mesh.points)), 0.0, atol=1e-12 * abs(k).max())


def test_an_affine_wall_motion_moves_every_point_affinely():
    """u = (-c x, -e y, 0) keeps zero normal displacement on the symmetry planes and the exit:
    the extension is that field at every point, to 1e-12 of its size."""
    mesh = distorted_box(seed=1)
    ext = HarmonicExtension.for_case(mesh, CONFIG)
    c, e = 0.9, 0.05

    def field(p):
        return np.column_stack([-c * p[:, 0], -e * p[:, 1], np.zeros(len(p))])

    u = ext(field(mesh.points[ext.wall_ids]))
    np.testing.assert_allclose(u, field(mesh.points), rtol=0, atol=1e-12 * c * A)
    np.testing.assert_array_equal(ext.wall_ids, mesh.patch_point_ids("wall"))


def test_the_extension_is_refused_for_a_case_it_cannot_hold():
    """A symmetry patch that is not a coordinate plane, or a case without a moving wall."""
    box = box_mesh(A, B, L, 3, 5, 6)
    pts = box.points.copy()
    on_x0 = pts[:, 0] == 0.0
    pts[on_x0, 0] = 0.1 * A * pts[on_x0, 2] / L  # symmetry_x tilted
    with pytest.raises(ValueError, match="'symmetry_x' is not a plane"):
        HarmonicExtension.for_case(HexMesh(pts, box.cells, box.patches), CONFIG)
    rigid = CaseConfig(
        FluidProperties(970.0, 1.0),
        mesh_motion="harmonic",
        patch_roles={**CONFIG.patch_roles, "wall": "rigid_wall"},
    )
    with pytest.raises(ValueError, match="no moving_wall"):
        HarmonicExtension.for_case(box, rigid)


def test_a_2d_extension_on_any_laplacian_reproduces_an_affine_wall_motion():
    """The same extension in 2D on scikit-fem's bilinear Laplacian (the slice model's
    cavity): wall at x = 1 and y = 1, symmetry planes x = 0 and y = 0."""
    import skfem
    from skfem.models.poisson import laplace

    mesh = skfem.MeshQuad.init_tensor(np.linspace(0, 1, 6), np.linspace(0, 1, 8))
    p = mesh.p.T.copy()
    inside = np.all((p > 1e-9) & (p < 1 - 1e-9), axis=1)
    p[inside] += 0.05 * np.random.default_rng(2).uniform(-1, 1, (inside.sum(), 2))
    mesh = skfem.MeshQuad(p.T.copy(), mesh.t)
    stiffness = laplace.assemble(skfem.Basis(mesh, skfem.ElementQuad1()))
    wall = np.flatnonzero((p[:, 0] == 1) | (p[:, 1] == 1))
    planes = [(np.flatnonzero(p[:, 0] == 0), 0), (np.flatnonzero(p[:, 1] == 0), 1)]
    ext = HarmonicExtension(stiffness, wall, planes, dim=2)
    field = p * np.array([-0.3, 0.1])
    np.testing.assert_allclose(ext(field[wall]), field, rtol=0, atol=1e-12)
