"""Fluid mesh motion: every fluid mesh point's displacement from the wall's.

The fluid mesh follows the solid's wall as the harmonic extension of the wall displacement,
computed with trilinear finite elements on the fluid's hexahedra (the cell geometry of
:mod:`solid.geometry`). The result goes to :class:`foam_case.runner.FoamRunner` as its
``mesh_motion`` callable, with ``CaseConfig.mesh_motion = "harmonic"``: the runner checks
the moved mesh and hands it to OpenFOAM as the exact mesh at t_n + dt. This lives here, not
in ``foam_case``, because ``foam_case`` knows nothing of finite elements.
"""

from __future__ import annotations

import logging

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from foam_case.case import CaseConfig
from foam_case.mesh import HexMesh, face_geometry
from solid import hex_gradients, hex_jacobians

__all__ = ["HarmonicExtension", "hex_laplacian"]

log = logging.getLogger(__name__)


def hex_laplacian(points: np.ndarray, hexes: np.ndarray) -> sp.csr_matrix:
    """Stiffness matrix (N, N) of the 3D Laplacian with trilinear hexahedra (2x2x2 Gauss), m.

    ``K[a, b] = integral of grad N_a . grad N_b`` over the mesh ``points`` (N, 3) m,
    ``hexes`` (M, 8) in VTK order.
    """
    jac = hex_jacobians(points, hexes)  # (M, 8 Gauss points, 3, 3)
    grad = hex_gradients(jac)  # (M, 8 Gauss points, 8 nodes, 3)
    weight = np.abs(np.linalg.det(jac))  # Gauss weights are 1
    ke = np.einsum("mg,mgad,mgbd->mab", weight, grad, grad, optimize=True)
    rows = np.repeat(hexes, 8, axis=1).ravel()
    cols = np.tile(hexes, (1, 8)).ravel()
    n = len(points)
    return sp.csr_matrix((ke.ravel(), (rows, cols)), shape=(n, n))


class HarmonicExtension:
    """Every mesh point's displacement from the wall's: harmonic, by finite elements.

    Each component solves Laplace's equation on the undeformed mesh with the wall
    displacement on the wall points and zero on the points of planes that hold it
    (symmetry planes and outlets: their normal component); elsewhere on the boundary
    the normal derivative is zero. Linear (trilinear, bilinear) elements reproduce a
    displacement that is linear in space exactly, so a gap closing uniformly shrinks every
    cell across it in proportion. The matrices are factorised once (SuperLU, minimum-degree
    order on the symmetric pattern; measured: 3 x 7 s for the 53k points of the fine cavity
    mesh, then 0.5 s per call).

    Parameters
    ----------
    stiffness : (N, N) sparse
        Laplacian stiffness matrix of the undeformed mesh (m in 3D, 1 in 2D), e.g.
        :func:`hex_laplacian`; any mesh and element for which it is assembled.
    wall_ids : (P,) sorted point ids of the moving wall.
    planes : list of (point ids, axis)
        Points whose ``axis`` component is zero (each plane normal to a coordinate axis).
    dim : int
        Number of displacement components (3 for the fluid's hexahedra).
    """

    def __init__(
        self, stiffness: sp.spmatrix, wall_ids: np.ndarray, planes: list[tuple[np.ndarray, int]], dim: int = 3
    ) -> None:
        stiffness = sp.csr_matrix(stiffness)
        self.n, self.dim, self.wall_ids = stiffness.shape[0], int(dim), np.asarray(wall_ids)
        self._parts = []
        for axis in range(self.dim):
            fixed = np.zeros(self.n, bool)
            fixed[self.wall_ids] = True
            for ids, plane_axis in planes:
                if plane_axis == axis:
                    fixed[ids] = True
            free = np.flatnonzero(~fixed)
            fixed_ids = np.flatnonzero(fixed)
            solve = (
                spla.splu(stiffness[free][:, free].tocsc(), permc_spec="MMD_AT_PLUS_A").solve
                if free.size
                else None
            )
            self._parts.append((free, fixed_ids, stiffness[free][:, fixed_ids], solve))

    @classmethod
    def for_case(cls, mesh: HexMesh, config: CaseConfig) -> HarmonicExtension:
        """The extension for a fluid case: its ``moving_wall`` patch moves; the points of its
        ``symmetry``, ``outlet`` and ``inlet`` patches keep their normal component zero.

        Raises
        ------
        ValueError
            No moving wall, or one of those patches is not a plane normal to a coordinate axis.
        """
        movers = config.patches_with("moving_wall")
        if not movers:
            raise ValueError("mesh_motion 'harmonic': the case has no moving_wall patch")
        planes = []
        for name in (
            config.patches_with("symmetry") + config.patches_with("outlet") + config.patches_with("inlet")
        ):
            faces = mesh.patches[name]
            _, area = face_geometry(mesh.points, faces)
            n = np.abs(area).sum(axis=0)  # |.|: input patches may have either orientation
            axis = int(np.argmax(n))
            if n[axis] < (1 - 1e-9) * np.linalg.norm(n):
                raise ValueError(
                    f"mesh_motion 'harmonic': patch {name!r} is not a plane normal to a coordinate axis"
                )
            planes.append((np.unique(faces), axis))
        log.debug("harmonic extension: wall %r, %d planes", movers[0], len(planes))
        stiffness = hex_laplacian(np.asarray(mesh.points, float), np.asarray(mesh.cells))
        return cls(stiffness, mesh.patch_point_ids(movers[0]), planes)

    def __call__(self, wall_displacement: np.ndarray) -> np.ndarray:
        """(N, dim) displacement of every point for the (P, dim) wall displacement (m)."""
        out = np.zeros((self.n, self.dim))
        for axis, (free, fixed_ids, k_fd, solve) in enumerate(self._parts):
            values = np.zeros(self.n)
            values[self.wall_ids] = wall_displacement[:, axis]  # planes stay 0 (wall wins)
            if solve is not None:
                values[free] = solve(-(k_fd @ values[fixed_ids]))
            out[:, axis] = values
        return out
