"""Trilinear hexahedron geometry: Jacobians, gradients and signed volumes of a mesh's cells.

Used to check a mesh (inverted cells have negative volume) and by the fluid's mesh motion;
the solid's elements themselves come from scikit-fem (:mod:`solid.discretisation`).
"""

from __future__ import annotations

import numpy as np

__all__ = ["GAUSS_HEX", "hex_shape", "hex_jacobians", "hex_gradients", "hex_volumes"]

#: Reference coordinates of the VTK hexahedron's nodes.
HEX_NODES = np.array(
    [[-1, -1, -1], [1, -1, -1], [1, 1, -1], [-1, 1, -1], [-1, -1, 1], [1, -1, 1], [1, 1, 1], [-1, 1, 1]],
    dtype=float,
)
_G = 1.0 / np.sqrt(3.0)
#: The 2x2x2 Gauss points on [-1, 1]^3 (all weights 1), first coordinate fastest.
GAUSS_HEX = np.array([[a, b, c] for c in (-_G, _G) for b in (-_G, _G) for a in (-_G, _G)])


def hex_shape(xi: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Trilinear shape functions (g, 8) and their gradients (g, 8, 3) at points ``xi`` (g, 3)."""
    f = 1 + xi[:, None, :] * HEX_NODES[None]  # (g, 8, 3)
    N = f.prod(axis=2) / 8
    dN = np.empty(f.shape)
    for k in range(3):
        others = [m for m in range(3) if m != k]
        dN[..., k] = HEX_NODES[None, :, k] * f[..., others[0]] * f[..., others[1]] / 8
    return N, dN


_DN_GAUSS = hex_shape(GAUSS_HEX)[1]  # (8 Gauss points, 8 nodes, 3): fixed, computed once


def hex_jacobians(points: np.ndarray, hexes: np.ndarray) -> np.ndarray:
    """Jacobians ``J[e, g, i, k] = d x_i / d xi_k`` of trilinear hexahedra at :data:`GAUSS_HEX`.

    Parameters
    ----------
    points : (N, 3) float
        Node coordinates, m.
    hexes : (M, 8) int
        Node ids per element, VTK hexahedron order.

    Returns
    -------
    (M, 8, 3, 3) float
        m per unit reference coordinate (the reference cube is [-1, 1]^3).
    """
    return np.einsum("gak,eai->egik", _DN_GAUSS, np.asarray(points)[hexes])


def hex_gradients(jacobians: np.ndarray) -> np.ndarray:
    """Shape-function gradients ``d N_a / d x_i`` (M, 8, 8, 3), 1/m, at :data:`GAUSS_HEX`.

    ``jacobians`` are those of :func:`hex_jacobians` (M, 8, 3, 3); they must be invertible.
    """
    return np.einsum("gak,egki->egai", _DN_GAUSS, np.linalg.inv(jacobians))


def hex_volumes(points: np.ndarray, hexes: np.ndarray) -> np.ndarray:
    """Volumes (M,) of trilinear hexahedra, m^3: exact, since 2x2x2 Gauss integrates det J exactly.

    Signed: an element with VTK node order reversed has a negative volume.
    """
    return np.linalg.det(hex_jacobians(points, hexes)).sum(axis=1)  # Gauss weights are 1
