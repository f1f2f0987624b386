"""Cross-sections in generalized plane strain: a 2D section and one axial strain.

A prismatic solid whose supports and loads do not vary along its axis z deforms, away from
its ends, as ``u = (u_x(x, y), u_y(x, y), eps z)``: every section alike, stretched by one
axial strain ``eps`` (plane strain: ``eps = 0``). :class:`SectionModel` discretises the
section with the quadrilateral of an element family (scikit-fem's ``ElementQuad1``,
``ElementQuadS2``, ``ElementQuad2`` for ``"hex1"``, ``"hexs2"``, ``"hex2"``, with the same
in-plane quadrature: :data:`~solid.discretisation.SECTION_ELEMENTS`). It solves the same
equations as one layer of that family's hexahedra with z-uniform fields, the 3D form of the
section (its z quadrature integrates them exactly and its P1 pressure's z mode vanishes),
with 9 instead of 27 quadrature points per element and 2 instead of 9 dofs per section
node (``tests/test_section.py`` checks the equality).

Degrees of freedom follow :class:`~solid.model.SolidModel`'s ``3 * node + component``, so
that the solvers, loads and outputs of the package work unchanged:

- node ``i < n_section`` is a section node: its x and y dofs are the in-plane
  displacement, its z dof is unused;
- the last node, the *axial node* at (0, 0, 1) m, carries ``eps`` as its z displacement
  (its x and y dofs are unused). Its reaction is the axial force, N.

The unused dofs (:attr:`SectionModel.unused_dofs`) must be prescribed (to zero). Forces are
per unit length along z (N/m), energies J/m, the enclosed volume m^3/m, since the reference
length is 1 m.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from .discretisation import QuadDiscretisation, basis_family, element_families
from .materials import Material, cofactor3
from .model import _VOIGT_OF, KernelResult, _Hyperelastic, mixed_regions

__all__ = ["SectionModel", "EdgeSet", "EdgePressure"]

#: The F components a section dof moves: (0, 0), (0, 1), (1, 0), (1, 1) and the axial (2, 2).
_I = np.array([0, 0, 1, 1, 2])
_J = np.array([0, 1, 0, 1, 2])
_VOIGT_OF_J = _VOIGT_OF[:, _J]  # Voigt index of (I, J_c): (3, 5)


class SectionModel(_Hyperelastic):
    """A cross-section mesh, its element family, materials and quadrature data.

    Parameters
    ----------
    points : (N, 2) float
        Section vertices, m.
    quads : (M, 4) int
        Vertex ids per element, counter-clockwise.
    element_region : (M,) int
        Index into ``materials`` per element.
    materials : sequence of Material
    element : {"hex1", "hexs2", "hex2"} or sequence of them
        The element family whose section is used
        (:data:`~solid.discretisation.SECTION_ELEMENTS`), or one per region as for
        :class:`~solid.model.SolidModel`.
    mean_dilatation : bool or sequence of bool, optional
        As for :class:`~solid.model.SolidModel` (P0 pressure for ``hex1``, P1 otherwise).

    Attributes
    ----------
    points : (n_nodes, 3) float
        Section nodes (vertices first, z = 0), then the axial node (0, 0, 1), m.
    edofs : (M, 2 nb + 1) int
        Each element's x and y dofs, node-major, then the axial dof.
    """

    def __init__(
        self,
        points: np.ndarray,
        quads: np.ndarray,
        element_region: np.ndarray,
        materials: Sequence[Material],
        element: str | Sequence[str] = "hex1",
        mean_dilatation: bool | Sequence[bool] | None = None,
    ) -> None:
        vertices = np.ascontiguousarray(points, dtype=np.float64)
        quads = np.ascontiguousarray(quads, dtype=np.int64)
        self.element_region = np.ascontiguousarray(element_region, dtype=np.int64).ravel()
        self.materials = tuple(materials)
        if vertices.ndim != 2 or vertices.shape[1] != 2:
            raise ValueError(f"points must be (N, 2), got {vertices.shape}")
        if quads.ndim != 2 or quads.shape[1] != 4 or quads.min() < 0 or quads.max() >= len(vertices):
            raise ValueError(f"quads must be (M, 4) vertex ids in 0..{len(vertices) - 1}")
        if self.element_region.shape != (len(quads),) or not (
            0 <= self.element_region.min() and self.element_region.max() < len(self.materials)
        ):
            raise ValueError(f"element_region must give one region in 0..{len(self.materials) - 1} per quad")
        x = vertices[quads]
        d1, d2 = x[:, 2] - x[:, 0], x[:, 3] - x[:, 1]
        area2 = d1[:, 0] * d2[:, 1] - d1[:, 1] * d2[:, 0]  # twice the signed area
        if not np.all(area2 > 0):
            raise ValueError(f"{int(np.sum(area2 <= 0))} quads are not counter-clockwise")
        self.mean_dilatation = mixed_regions(self.materials, mean_dilatation)
        self.families = element_families(element, len(self.materials))
        element, serendipity = basis_family(self.families, self.element_region)
        disc = QuadDiscretisation(vertices, quads, element, serendipity)
        self.constraint = disc.constraint
        self.element, self.quads = element, quads
        self.nodes_per_edge = 2 if element == "hex1" else 3
        self.element_nodes = disc.element_nodes
        self.n_section = len(disc.nodes)
        self.n_nodes = self.n_section + 1
        self.axial_node = self.n_section
        self.ndof = 3 * self.n_nodes
        self.axial_dof = 3 * self.axial_node + 2
        self.points = np.zeros((self.n_nodes, 3))
        self.points[: self.n_section, :2] = disc.nodes
        self.points[self.axial_node, 2] = 1.0
        self.n_elements, self.nb = self.element_nodes.shape
        self.dNdX, self.w = disc.dN, disc.w
        self.nq = self.w.shape[1]
        self._phi, self._Minv = self._pressure_space(self.w, disc.x_q, linear=element != "hex1")
        inplane = (3 * self.element_nodes[:, :, None] + np.arange(2)).reshape(self.n_elements, -1)
        self.edofs = np.concatenate([inplane, np.full((self.n_elements, 1), self.axial_dof)], axis=1)
        self.unused_dofs = np.concatenate(
            [3 * np.arange(self.n_section) + 2, 3 * self.axial_node + np.arange(2)]
        )
        # B[e, q, dof, c]: d F_(I_c J_c) / d dof (node dofs: dN_aJ in row i; the axial dof: 1)
        ne = self.edofs.shape[1]
        B = np.zeros((self.n_elements, self.nq, ne, 5))
        for i in range(2):
            for j in range(2):
                B[:, :, i : 2 * self.nb : 2, 2 * i + j] = self.dNdX[..., j]
        B[:, :, -1, 4] = 1.0
        self._B = B
        self.regions = [np.flatnonzero(self.element_region == r) for r in range(len(self.materials))]
        self.chunk = max(32, 2**16 // (self.nq * ne))

    def deformation_gradient(self, u: np.ndarray, elems: np.ndarray | slice = slice(None)) -> np.ndarray:
        """F at the quadrature points of ``elems``: (m, q, 3, 3), ``F_zz = 1 + eps``."""
        u = np.asarray(u, dtype=np.float64).reshape(-1, 3)
        ue = u[self.element_nodes[elems], :2]  # (m, a, i)
        dN = self.dNdX[elems]
        F = np.zeros(dN.shape[:2] + (3, 3))
        F[..., :2, :2] = np.eye(2) + ue.transpose(0, 2, 1)[:, None] @ dN
        F[..., 2, 2] = 1.0 + u[self.axial_node, 2]
        return F

    def kernel(self, u: np.ndarray, tangent: bool = True) -> KernelResult:
        """Internal forces (N/m) and, optionally, element tangents (M, 2 nb + 1, 2 nb + 1), N/m^2."""
        u = self.nodal(u)
        ne = self.edofs.shape[1]
        fe = np.zeros((self.n_elements, ne))
        Ke = np.zeros((self.n_elements, ne, ne)) if tangent else None
        valid, min_J = True, np.inf
        for r, e in self._batches():
            ev = self._constitutive(r, e, u, need_D=tangent)
            if ev is None:
                valid = False
                continue
            min_J = min(min_J, float(ev.J.min()))
            B, wq = self._B[e], ev.w[..., None, None]
            P = (ev.F @ ev.S)[..., _I, _J]  # (m, q, 5)
            fe[e] = (B @ (P * ev.w[..., None])[..., None]).sum(axis=1)[..., 0]
            if Ke is None:
                continue
            # first elasticity tensor A_iJkL = F_iI C_IJKL F_kK + delta_ik S_JL on the 5 components
            n = ev.F.shape[0] * ev.F.shape[1]
            F = ev.F.reshape(n, 3, 3)
            C = ev.D[:, _VOIGT_OF_J[:, :, None, None], _VOIGT_OF_J[None, None]]  # C_(I J_c K L_d)
            FI = F[:, _I]  # F_(i_c I): (n, c, I)
            A = np.einsum("ncKd,ndK->ncd", np.einsum("ncI,nIcKd->ncKd", FI, C), FI)
            A += (_I[:, None] == _I[None, :]) * ev.S.reshape(n, 3, 3)[:, _J[:, None], _J[None, :]]
            BA = B @ A.reshape(B.shape[:2] + (5, 5))
            Ke[e] = ((BA * wq) @ B.transpose(0, 1, 3, 2)).sum(axis=1)
            if ev.H is not None:  # the condensed pressure: g^T H g, g_k = d(int phi_k J dA)/du
                cof = cofactor3(ev.F)[..., _I, _J]  # (m, q, 5)
                g = (self._phi[e] * ev.w[..., None]).transpose(0, 2, 1) @ (B @ cof[..., None])[..., 0]
                Ke[e] += g.transpose(0, 2, 1) @ (ev.H @ g)
        if self.constraint is not None:
            self.constraint.transform(fe, Ke, 2, n_extra=1)
        f = np.bincount(self.edofs.ravel(), weights=fe.ravel(), minlength=self.ndof)
        return KernelResult(f, Ke, valid, min_J)

    def edge_nodes(self, edges: np.ndarray) -> np.ndarray:
        """Every node (sorted, unique) on the boundary edges ``edges`` (K, 2) of vertex ids."""
        return np.unique(EdgeSet.from_edges(self, edges).nodes)


def _edge_rule(n_nodes: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Shape functions of an edge (nodes at s = 0, 1 and, quadratic, 1/2), their derivatives
    in s and Gauss weights on [0, 1], at as many points as the element's quadrature has per
    direction: (g, n), (g, n), (g,)."""
    xg, wg = np.polynomial.legendre.leggauss(n_nodes)
    s, w = 0.5 * (xg + 1.0), 0.5 * wg
    if n_nodes == 2:
        N = np.stack([1 - s, s], axis=1)
        dN = np.stack([-np.ones_like(s), np.ones_like(s)], axis=1)
    else:
        N = np.stack([(1 - s) * (1 - 2 * s), s * (2 * s - 1), 4 * s * (1 - s)], axis=1)
        dN = np.stack([4 * s - 3, 4 * s - 1, 4 - 8 * s], axis=1)
    return N, dN, w


@dataclass(frozen=True, eq=False)
class EdgeSet:
    """Boundary edges of a section, each traversed with the solid on its left.

    ``nodes`` (K, n) the edge's start, end and (quadratic) middle node; ``dofs`` (K, 2 n + 1)
    their x and y dofs and the axial dof; ``N``, ``dN`` (g, n) and ``w`` (g,) the edge's
    shape functions, their s-derivatives and weights on [0, 1].
    """

    nodes: np.ndarray
    dofs: np.ndarray
    N: np.ndarray
    dN: np.ndarray
    w: np.ndarray
    axial_node: int

    @classmethod
    def from_edges(cls, model: SectionModel, edges: np.ndarray) -> EdgeSet:
        """Match (K, 2) vertex-id pairs (either order) to element edges of ``model``."""
        edges = np.asarray(edges, dtype=np.int64)
        if edges.ndim != 2 or edges.shape[1] != 2:
            raise ValueError(f"edges must be (K, 2) vertex ids, got {edges.shape}")
        q = model.quads
        ccw = np.stack([q, np.roll(q, -1, axis=1)], axis=2).reshape(-1, 2)  # solid on the left
        lookup = {tuple(sorted(k)): i for i, k in enumerate(ccw.tolist())}
        try:
            idx = np.array([lookup[tuple(sorted(k))] for k in edges.tolist()], dtype=np.int64)
        except KeyError as exc:
            raise ValueError(f"edge {exc.args[0]} is not an edge of any element") from None
        ends = ccw[idx]
        nodes = ends
        if model.nodes_per_edge == 3:  # the element node at the edge's midpoint
            element = idx // 4
            mid = 0.5 * (model.points[ends[:, 0]] + model.points[ends[:, 1]])
            cand = model.element_nodes[element]  # (K, nb)
            d = np.linalg.norm(model.points[cand] - mid[:, None, :], axis=2)
            middle = cand[np.arange(len(idx)), np.argmin(d, axis=1)]
            nodes = np.concatenate([ends, middle[:, None]], axis=1)
        dofs = np.concatenate(
            [
                (3 * nodes[:, :, None] + np.arange(2)).reshape(len(nodes), -1),
                np.full((len(nodes), 1), model.axial_dof),
            ],
            axis=1,
        )
        return cls(nodes, dofs, *_edge_rule(nodes.shape[1]), model.axial_node)

    @property
    def n_facets(self) -> int:
        return len(self.nodes)

    def _geometry(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray, float]:
        """Current points (K, g, 2), normals times ds/ds_ref (K, g, 2, outward) and stretch."""
        X = x[self.nodes, :2]
        t = np.einsum("gb,kbi->kgi", self.dN, X)
        return (
            np.einsum("ga,kai->kgi", self.N, X),
            np.stack([t[..., 1], -t[..., 0]], axis=-1),
            float(x[self.axial_node, 2]),
        )

    def enclosed_volume(self, x: np.ndarray, axis: int = 0) -> float:
        """Volume per unit reference length (m^3/m) bounded by the edges, stretched axially, and
        planes ``x_axis = 0`` (and ones parallel to ``e_axis``): ``-lambda int x_axis n_axis ds``.

        ``x`` (n_nodes, 3) current coordinates (the axial node's z is the stretch lambda).
        """
        xq, n, stretch = self._geometry(x)
        return -stretch * float(np.einsum("g,kg,kg->", self.w, xq[..., axis], n[..., axis]))


@dataclass(frozen=True, eq=False)
class EdgePressure:
    """Pressure ``p`` (Pa) on the current edges, per facet (K,): traction ``-p n`` on the
    section's deformed, axially stretched boundary (force per unit reference length)."""

    facets: EdgeSet
    values: np.ndarray

    def force_and_stiffness(self, x: np.ndarray, tangent: bool) -> tuple[np.ndarray, np.ndarray | None]:
        """Edge forces (K, 2 n + 1), N/m, and the load stiffness ``-d f / d x`` (K, 2 n + 1, 2 n + 1)."""
        es = self.facets
        _, n, stretch = es._geometry(x)
        pg = np.asarray(self.values, dtype=np.float64)[:, None] * es.w[None, :]  # (K, g)
        f_xy = -stretch * np.einsum("kg,ga,kgi->kai", pg, es.N, n).reshape(len(pg), -1)
        f = np.concatenate([f_xy, np.zeros((len(pg), 1))], axis=1)
        if not tangent:
            return f, None
        # n = R t with R = [[0, 1], [-1, 0]]: d f_ai / d x_bj = -lambda sum pg N_a dN_b R_ij
        R = np.array([[0.0, 1.0], [-1.0, 0.0]])
        K = np.zeros((len(pg),) + (f.shape[1],) * 2)
        K[:, :-1, :-1] = (stretch * np.einsum("kg,ga,gb,ij->kaibj", pg, es.N, es.dN, R)).reshape(
            len(pg), *(2 * [f.shape[1] - 1])
        )
        K[:, :-1, -1] = -f_xy / stretch  # f is proportional to the stretch
        return f, K
