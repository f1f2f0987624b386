"""Small structured hex meshes for verification and benchmarks (not the cell mesher)."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from .discretisation import HEX_FACES

__all__ = [
    "structured_hexes",
    "box_mesh",
    "distorted_box",
    "quarter_annulus_mesh",
    "boundary_quads",
    "select_quads",
]


def structured_hexes(nx: int, ny: int, nz: int) -> np.ndarray:
    """VTK-ordered hexes of an (nx, ny, nz) cell grid over nodes numbered ``i + (nx+1)(j + (ny+1) k)``."""
    i, j, k = np.meshgrid(np.arange(nx), np.arange(ny), np.arange(nz), indexing="ij")
    i, j, k = (a.transpose(2, 1, 0).ravel() for a in (i, j, k))

    def n(a, b, c):
        return a + (nx + 1) * (b + (ny + 1) * c)

    return np.stack(
        [
            n(i, j, k),
            n(i + 1, j, k),
            n(i + 1, j + 1, k),
            n(i, j + 1, k),
            n(i, j, k + 1),
            n(i + 1, j, k + 1),
            n(i + 1, j + 1, k + 1),
            n(i, j + 1, k + 1),
        ],
        axis=1,
    )


def _grid_points(xs: np.ndarray, ys: np.ndarray, zs: np.ndarray) -> np.ndarray:
    Z, Y, X = np.meshgrid(zs, ys, xs, indexing="ij")
    return np.stack([X.ravel(), Y.ravel(), Z.ravel()], axis=1)


def box_mesh(lx: float, ly: float, lz: float, nx: int, ny: int, nz: int) -> tuple[np.ndarray, np.ndarray]:
    """Box [0, lx] x [0, ly] x [0, lz] (m) in nx x ny x nz hexes: (points, hexes)."""
    pts = _grid_points(np.linspace(0, lx, nx + 1), np.linspace(0, ly, ny + 1), np.linspace(0, lz, nz + 1))
    return pts, structured_hexes(nx, ny, nz)


def distorted_box(
    n: int = 3, size: float = 1e-3, seed: int = 0, amp: float = 0.25
) -> tuple[np.ndarray, np.ndarray]:
    """Cube of side ``size`` (m) in n^3 hexes whose interior vertices are moved randomly by up
    to ``amp`` times the spacing in each direction (the patch tests' mesh): (points, hexes)."""
    rng = np.random.default_rng(seed)
    P, H = box_mesh(size, size, size, n, n, n)
    interior = np.all((P > 1e-9 * size) & (P < size * (1 - 1e-9)), axis=1)
    P[interior] += amp * size / n * rng.uniform(-1, 1, (interior.sum(), 3))
    return P, H


def quarter_annulus_mesh(
    a: float, b: float, lz: float, nr: int, nt: int, nz: int = 1
) -> tuple[np.ndarray, np.ndarray]:
    """Quarter annulus a <= r <= b, 0 <= angle <= pi/2, 0 <= z <= lz: (points, hexes).

    Index i runs in r, j in angle (counter-clockwise from +x), k in z.
    """
    r = np.linspace(a, b, nr + 1)
    t = np.linspace(0, np.pi / 2, nt + 1)
    z = np.linspace(0, lz, nz + 1)
    Z, T, R = np.meshgrid(z, t, r, indexing="ij")
    pts = np.stack([(R * np.cos(T)).ravel(), (R * np.sin(T)).ravel(), Z.ravel()], axis=1)
    return pts, structured_hexes(nr, nt, nz)


def boundary_quads(hexes: np.ndarray) -> np.ndarray:
    """Faces (K, 4) that belong to exactly one hex, outward-ordered."""
    faces = hexes[:, HEX_FACES].reshape(-1, 4)
    key = np.sort(faces, axis=1)
    _, inv, cnt = np.unique(key, axis=0, return_inverse=True, return_counts=True)
    return faces[cnt[inv.ravel()] == 1]


def select_quads(
    points: np.ndarray, quads: np.ndarray, predicate: Callable[[np.ndarray], np.ndarray]
) -> np.ndarray:
    """Quads all of whose nodes satisfy ``predicate(xyz) -> bool array``."""
    ok = predicate(points[quads.ravel()]).reshape(quads.shape)
    return quads[ok.all(axis=1)]
