"""Boundary facet sets and loads: nodal forces, dead tractions, follower pressure.

Facets are faces of the model's hexes with the element family's face nodes (4, 8 or 9:
:class:`~solid.discretisation.FaceRule`) and its face quadrature. A :class:`FacetSet`
stores each facet's nodes in the order of the owning hex's face, so that
``x_s x x_t`` is the outward normal of the solid.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal

import numpy as np

from .discretisation import FaceRule, face_rule, face_shape_functions, match_faces
from .model import SolidModel

__all__ = ["FacetSet", "DeadTraction", "FollowerPressure", "Loads", "facet_nodal_values"]


def _skew(a: np.ndarray) -> np.ndarray:
    """(..., 3) -> (..., 3, 3) with ``skew(a) @ b = a x b``."""
    W = np.zeros(a.shape + (3,))
    W[..., 0, 1], W[..., 0, 2] = -a[..., 2], a[..., 1]
    W[..., 1, 0], W[..., 1, 2] = a[..., 2], -a[..., 0]
    W[..., 2, 0], W[..., 2, 1] = -a[..., 1], a[..., 0]
    return W


@dataclass(frozen=True, eq=False)
class FacetSet:
    """Boundary faces of a model, oriented outward from the solid.

    Build with :meth:`from_quads`. ``nodes`` (K, nf) node ids in the owning hex's face
    order (:class:`~solid.discretisation.FaceRule`), ``element`` (K,) owning hex,
    ``dofs`` (K, 3 nf), ``rule`` the face shape functions and quadrature.
    """

    nodes: np.ndarray
    element: np.ndarray
    dofs: np.ndarray
    area_matrix: np.ndarray  #: (K, nf, nf) reference ``int N_a N_b dA``, m^2
    rule: FaceRule

    @classmethod
    def from_quads(cls, model: SolidModel, quads: np.ndarray) -> FacetSet:
        """Match (K, 4) vertex-id quads (any order/orientation) to faces of the model's hexes."""
        element, face = match_faces(model.hexes, quads)
        nodes = model.disc.face_nodes(element, face)
        if model.constraint is not None and nodes.shape[1] == 9:
            # a hexs2 face's centre follows its other 8 nodes: the face is the 8-node one
            centre = model.constraint.mask[nodes[:, 8]]
            if centre.all():
                nodes = nodes[:, :8]
            elif centre.any():
                raise ValueError("a facet set must lie on faces of one element family (hex2 or hexs2)")
        rule = face_rule(nodes.shape[1])
        dA = np.linalg.norm(_area_vectors(rule, model.points[nodes]), axis=2)
        area_matrix = np.einsum("kg,ga,gb->kab", dA, rule.N, rule.N)
        dofs = (3 * nodes[:, :, None] + np.arange(3)).reshape(len(nodes), -1)
        return cls(nodes, element, dofs, area_matrix, rule)

    @property
    def n_facets(self) -> int:
        return len(self.nodes)

    def unique_nodes(self) -> np.ndarray:
        """Sorted node ids of the set."""
        return np.unique(self.nodes)

    def area_vectors(self, points: np.ndarray) -> np.ndarray:
        """``(x_s x x_t) w`` at the quadrature points for node coordinates ``points``: (K, g, 3), m^2."""
        return _area_vectors(self.rule, points[self.nodes])

    def areas(self, points: np.ndarray) -> np.ndarray:
        """Facet areas (K,), m^2."""
        return np.linalg.norm(self.area_vectors(points), axis=2).sum(axis=1)

    def part_shares(self, points: np.ndarray, facet: np.ndarray, corners: np.ndarray) -> np.ndarray:
        """Shares ``int_part N_a dA / int_part dA`` (P, nf) of each facet node in a part of a facet.

        Part ``p`` is the rectangle of facet ``facet[p]``'s unit square spanned by the points
        ``corners[p]`` (m, 2) (e.g. the half of the face that a finer mesh's face covers). A
        force of uniform traction over the part, spread by these shares, keeps its resultant
        and its moment exactly (the face's shape functions reproduce its geometry).
        """
        facet = np.asarray(facet)
        st = np.asarray(corners, dtype=float)
        lo, span = st.min(axis=1), np.ptp(st, axis=1)  # (P, 2)
        g = self.rule.w
        X = lo[:, None, :] + span[:, None, :] * self.rule.X[None]  # (P, g, 2)
        N, dN = face_shape_functions(self.rule.n_nodes, X.reshape(-1, 2))
        N, dN = N.reshape(len(facet), len(g), -1), dN.reshape(len(facet), len(g), -1, 2)
        t = np.einsum("pgad,pai->pgdi", dN, points[self.nodes[facet]])
        dA = np.linalg.norm(np.cross(t[:, :, 0], t[:, :, 1]), axis=2) * g * span.prod(axis=1)[:, None]
        return np.einsum("pg,pga->pa", dA, N) / dA.sum(axis=1)[:, None]


def _tangents(rule: FaceRule, X: np.ndarray) -> np.ndarray:
    return np.einsum("gad,kai->kgdi", rule.dN, X)  # (K, g, 2, 3)


def _area_vectors(rule: FaceRule, X: np.ndarray) -> np.ndarray:
    t = _tangents(rule, X)
    return np.cross(t[:, :, 0], t[:, :, 1]) * rule.w[None, :, None]


def facet_nodal_values(facets: FacetSet, values: np.ndarray, per: str, width: int) -> np.ndarray:
    """Values at the facets' nodes, (K, nf, width): ``per='facet'`` (K, width) constant per facet,
    ``per='node'`` (n_nodes, width) global nodal field."""
    v = np.asarray(values, dtype=np.float64)
    if width == 1 and v.ndim == 1:
        v = v[:, None]
    if per == "facet":
        if v.shape != (facets.n_facets, width):
            raise ValueError(f"per-facet values must be ({facets.n_facets}, {width}), got {v.shape}")
        return np.broadcast_to(v[:, None, :], (facets.n_facets, facets.nodes.shape[1], width))
    if per == "node":
        if v.ndim != 2 or v.shape[1] != width or v.shape[0] <= facets.nodes.max():
            raise ValueError(f"per-node values must be (N, {width}) over all model nodes, got {v.shape}")
        return v[facets.nodes]
    raise ValueError(f"per = {per!r}; valid: 'facet', 'node'")


@dataclass(frozen=True, eq=False)
class DeadTraction:
    """Traction fixed in the reference configuration (force per reference area, Pa).

    ``values``: (K, 3) per facet (``per='facet'``) or (n_nodes, 3) per node
    (``per='node'``, the face's shape functions); lumped consistently on the
    reference facets.
    """

    facets: FacetSet
    values: np.ndarray
    per: Literal["facet", "node"] = "facet"
    _nodal: np.ndarray = field(init=False, repr=False)

    def __post_init__(self) -> None:
        object.__setattr__(self, "_nodal", facet_nodal_values(self.facets, self.values, self.per, 3))

    def force(self) -> np.ndarray:
        """Consistent facet nodal forces (K, nf, 3), N."""
        return np.einsum("kab,kbi->kai", self.facets.area_matrix, self._nodal)


@dataclass(frozen=True, eq=False)
class FollowerPressure:
    """Pressure ``p`` (Pa) acting on the current facets: traction ``-p n`` (n outward from the solid).

    ``values``: (K,) per facet or (n_nodes,) per node (interpolated with the face's shape functions).
    """

    facets: FacetSet
    values: np.ndarray
    per: Literal["facet", "node"] = "facet"
    _nodal: np.ndarray = field(init=False, repr=False)

    def __post_init__(self) -> None:
        object.__setattr__(self, "_nodal", facet_nodal_values(self.facets, self.values, self.per, 1)[..., 0])

    def force_and_stiffness(self, x: np.ndarray, tangent: bool) -> tuple[np.ndarray, np.ndarray | None]:
        """Facet nodal forces (K, nf, 3), N, and load stiffness ``-d f / d x`` (K, 3 nf, 3 nf), N/m.

        ``x`` (n_nodes, 3) current coordinates. The load stiffness is the one to add to
        the tangent ``K = d(f_int - f_ext)/du``.
        """
        rule = self.facets.rule
        t = _tangents(rule, x[self.facets.nodes])
        n = np.cross(t[:, :, 0], t[:, :, 1])  # (K, g, 3)
        pg = (self._nodal @ rule.N.T) * rule.w[None, :]  # (K, g): pressure times weight
        f = -np.einsum("kg,ga,kgi->kai", pg, rule.N, n)
        if not tangent:
            return f, None
        # d n / d x_b = dN_b/ds (-skew(x_t)) + dN_b/dt skew(x_s)
        Ws, Wt = _skew(t[:, :, 0]), _skew(t[:, :, 1])
        dn = np.einsum("gb,kgij->kgibj", rule.dN[:, :, 0], -Wt) + np.einsum(
            "gb,kgij->kgibj", rule.dN[:, :, 1], Ws
        )  # (K, g, 3i, nf b, 3j)
        K = np.einsum("kg,ga,kgibj->kaibj", pg, rule.N, dn)
        nf = rule.n_nodes
        return f, K.reshape(-1, 3 * nf, 3 * nf)


@dataclass(frozen=True, eq=False)
class Loads:
    """External loads.

    Parameters
    ----------
    nodal_forces : (N, 3) float, optional
        Dead nodal forces, N.
    tractions : tuple of DeadTraction
    pressures : tuple of FollowerPressure
    """

    nodal_forces: np.ndarray | None = None
    tractions: tuple[DeadTraction, ...] = ()
    pressures: tuple[FollowerPressure, ...] = ()

    def __post_init__(self) -> None:
        object.__setattr__(self, "tractions", tuple(self.tractions))
        object.__setattr__(self, "pressures", tuple(self.pressures))

    def external_force(
        self, ndof: int, x: np.ndarray, tangent: bool
    ) -> tuple[np.ndarray, list[tuple[FacetSet, np.ndarray]]]:
        """Global external force (ndof,), N, and the follower load stiffness blocks per facet set."""
        f = np.zeros(ndof)
        if self.nodal_forces is not None:
            nf = np.asarray(self.nodal_forces, dtype=np.float64)
            if nf.size != ndof:
                raise ValueError(f"nodal_forces must be (N, 3) with N = {ndof // 3}")
            f += nf.ravel()
        for tr in self.tractions:
            f += np.bincount(tr.facets.dofs.ravel(), weights=tr.force().ravel(), minlength=ndof)
        blocks = []
        for pr in self.pressures:
            fp, Kp = pr.force_and_stiffness(x, tangent)
            f += np.bincount(pr.facets.dofs.ravel(), weights=fp.ravel(), minlength=ndof)
            if tangent:
                blocks.append((pr.facets, Kp))
        return f, blocks
