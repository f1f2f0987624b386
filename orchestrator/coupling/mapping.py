"""Interface mapping between the solid's and the fluid's wall points.

A mapping is a linear operator ``M`` (n_target x n_source) for point values:

- consistent (displacements): ``u_target = M @ u_source``; reproduces constant (and, for
  RBF, linear) fields exactly;
- conservative (forces): ``f_source = M.T @ f_target``; because the rows of ``M`` sum to
  one, the force resultant is the same on both sides (and, for RBF, the moment too).

Kinds: ``identity`` (matching meshes from the geometry module), ``nearest``
(nearest neighbour), ``rbf`` (Wendland C2 radial basis functions with a linear
polynomial).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
import scipy.linalg
from scipy.spatial import cKDTree
from scipy.spatial.distance import cdist


@dataclass(frozen=True)
class Mapping:
    """A point-value mapping ``source -> target`` (sparse matrix)."""

    matrix: sp.csr_matrix

    def consistent(self, values_source: np.ndarray) -> np.ndarray:
        """Interpolate point values (e.g. displacements, (n_source, 3)) to the target."""
        return self.matrix @ values_source

    def conservative(self, forces_target: np.ndarray) -> np.ndarray:
        """Carry point forces (N, (n_target, 3)) back to the source, same resultant."""
        return self.matrix.T @ forces_target


def identity_mapping(source: np.ndarray, target: np.ndarray, tol: float = 1e-12) -> Mapping:
    """Matching point sets (in any order): a permutation. Raises if a point has no twin."""
    tree = cKDTree(source)
    dist, idx = tree.query(target)
    scale = max(np.ptp(source, axis=0).max(), 1e-300)
    if np.any(dist > tol * scale):
        k = int(np.argmax(dist))
        raise ValueError(f"identity mapping: target point {k} at {target[k]} is {dist[k]:.3g} m "
                         "from the nearest source point; the meshes do not match")
    n = len(target)
    return Mapping(sp.csr_matrix((np.ones(n), (np.arange(n), idx)), shape=(n, len(source))))


def nearest_mapping(source: np.ndarray, target: np.ndarray) -> Mapping:
    """Each target point takes the value of its nearest source point."""
    _, idx = cKDTree(source).query(target)
    n = len(target)
    return Mapping(sp.csr_matrix((np.ones(n), (np.arange(n), idx)), shape=(n, len(source))))


def _wendland_c2(r: np.ndarray) -> np.ndarray:
    """phi(r) = (1 - r)^4 (4 r + 1) for r < 1 (positive definite in 3D)."""
    return np.where(r < 1.0, (1.0 - r) ** 4 * (4.0 * r + 1.0), 0.0)


def rbf_mapping(source: np.ndarray, target: np.ndarray, support: float = 0.5,
                neighbours: int = 24) -> Mapping:
    """Wendland C2 RBF interpolation with a linear polynomial (dense: interfaces here
    have at most a few thousand points).

    Coordinates are first scaled axis by axis to the source's bounding box, because tube
    interfaces are long and thin (mesh spacing along z far exceeds that around the wall).

    Parameters
    ----------
    source, target : (n, 3) point coordinates (m).
    support : support radius in scaled coordinates (the box is [0, 1] per axis); widened
        where needed so that every source point sees ``neighbours`` others. A fixed
        radius makes the interpolation converge as the source is refined.
    """
    source = np.asarray(source, float)
    target = np.asarray(target, float)
    lo, extent = source.min(axis=0), np.ptp(source, axis=0)
    keep = extent > 1e-9 * extent.max()  # a planar interface drops an axis
    s = (source - lo)[:, keep] / extent[keep]
    t = (target - lo)[:, keep] / extent[keep]
    k = min(neighbours, len(s) - 1)
    support = max(support, float(cKDTree(s).query(s, k + 1)[0][:, -1].max()))
    ps = np.column_stack([np.ones(len(s)), s])
    pt = np.column_stack([np.ones(len(t)), t])
    n, q = len(s), ps.shape[1]
    saddle = np.zeros((n + q, n + q))
    saddle[:n, :n] = _wendland_c2(cdist(s, s) / support)
    saddle[:n, n:], saddle[n:, :n] = ps, ps.T
    rhs = np.hstack([_wendland_c2(cdist(t, s) / support), pt])
    # M = [phi_ts, pt] inv(saddle), first n columns; the saddle is symmetric. (LU: scipy's
    # symmetric-indefinite path was 7x slower here with many right-hand sides.)
    m = scipy.linalg.lu_solve(scipy.linalg.lu_factor(saddle), rhs.T).T[:, :n]
    m[np.abs(m) < 1e-14] = 0.0
    return Mapping(sp.csr_matrix(m))


def make_mapping(kind: str, source: np.ndarray, target: np.ndarray) -> Mapping:
    """Build a mapping of kind ``identity``, ``nearest`` or ``rbf``."""
    kinds = {"identity": identity_mapping, "nearest": nearest_mapping, "rbf": rbf_mapping}
    if kind not in kinds:
        raise ValueError(f"mapping kind {kind!r} is not one of {', '.join(kinds)}")
    return kinds[kind](source, target)
