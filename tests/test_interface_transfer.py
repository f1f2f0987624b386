"""What crosses the fluid-solid interface: the fluid's wall points are solid nodes, and its
wall forces reach the solid with their resultant and their moment.

With quadratic elements each solid hex spans two fluid layers (``SOLID_Z_STEP``), so a
fluid wall face covers half a solid face; with trilinear ones it is a whole face.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from orchestrator.coupling.participants import FluidLoads
from orchestrator.models.solid_cell import CellSolid, SolidCell
from orchestrator.problem.mesh import CAVITY, SOLID_Z_STEP, scene_meshes
from orchestrator.problem.scene import load_scene

ROOT = Path(__file__).resolve().parents[1]


def _cell(element: str) -> CellSolid:
    scene = load_scene(
        ROOT / "cases" / "default.toml",
        ["numerics.mesh=draft", f"numerics.tube_element={element}", f"numerics.matrix_element={element}"],
    )
    return CellSolid(SolidCell(scene, scene_meshes(scene)))


def _face_centroids(points: np.ndarray, quads: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Area and area-weighted centroid of bilinear quads by 4x4 Gauss points (exact: the
    integrands are polynomials of degree <= 3 in each unit-square coordinate)."""
    g, w = np.polynomial.legendre.leggauss(4)
    g, w = 0.5 * (g + 1), 0.5 * w
    s, t = np.meshgrid(g, g, indexing="ij")
    W = np.outer(w, w).ravel()
    s, t = s.ravel(), t.ravel()
    N = np.stack([(1 - s) * (1 - t), s * (1 - t), s * t, (1 - s) * t], axis=1)
    dNs = np.stack([-(1 - t), 1 - t, t, -t], axis=1)
    dNt = np.stack([-(1 - s), -s, s, 1 - s], axis=1)
    X = points[quads]  # (K, 4, 3)
    x = np.einsum("ga,kai->kgi", N, X)
    dA = (
        np.linalg.norm(np.cross(np.einsum("ga,kai->kgi", dNs, X), np.einsum("ga,kai->kgi", dNt, X)), axis=2)
        * W
    )
    area = dA.sum(axis=1)
    return area, np.einsum("kg,kgi->ki", dA, x) / area[:, None]


@pytest.mark.parametrize("element", ["hex1", "hex2"])
def test_the_fluid_wall_points_are_solid_nodes(element):
    """Every fluid wall point is a node of the solid model at the same place (bitwise), so
    the fluid's wall moves with the solid's own nodal displacements; with quadratic elements
    the odd layers' wall points are the elements' mid-nodes (the solid has half the hexes)."""
    solid = _cell(element)
    m, model = solid.cell.meshes, solid.cell.model
    assert np.array_equal(model.points[m.solid_interface_nodes], m.fluid.points[m.fluid_wall_nodes])
    assert len(m.solid.hexes) * SOLID_Z_STEP[element] == len(m.plane.quads[m.plane.region != CAVITY]) * (
        len(m.z) - 1
    )
    assert np.all(m.solid_interface_nodes < model.n_vertices)


@pytest.mark.parametrize("element", ["hex1", "hex2"])
def test_fluid_face_forces_keep_their_resultant_and_moment_on_the_solid(element):
    """Random forces on the fluid's wall faces, spread over the solid face under each with the
    solid's shape functions (over the half a fluid face covers): the nodal forces' resultant is
    the fluid's, and their moment about the origin is that of the fluid forces acting at their
    faces' centroids (a traction uniform on each fluid face), both to 1e-14 of the forces'
    magnitude (round-off; measured 5e-17 and 2e-17; whole-face shares would miss the
    moment by 6e-4)."""
    solid = _cell(element)
    m, model = solid.cell.meshes, solid.cell.model
    rng = np.random.default_rng(7)
    F = rng.normal(size=(len(m.wall_quads), 3))
    forces = solid.nodal_forces(FluidLoads(np.zeros((len(m.solid_interface_nodes), 3)), 0.0, 0.0, 0.0, F))
    size = np.abs(F).sum()
    assert np.abs(forces.sum(axis=0) - F.sum(axis=0)).max() <= 1e-14 * size
    _, centroid = _face_centroids(m.fluid.points, m.fluid.patches["wall"])
    moment = np.cross(model.points, forces).sum(axis=0)
    expected = np.cross(centroid, F).sum(axis=0)
    assert np.abs(moment - expected).max() <= 1e-14 * size * np.abs(model.points).max()
