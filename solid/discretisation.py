"""The mesh, elements, quadrature and node numbering, as scikit-fem builds them.

The solid takes its mesh as plain arrays (points in m, hexahedra in VTK order). This
module turns them into a scikit-fem ``MeshHex`` and a scalar ``Basis`` of the chosen
element, and hands the kernel plain arrays: per element the shape-function values and
gradients at the quadrature points, the quadrature weights times the Jacobian
determinant, and the element's nodes. A *node* is a scalar dof of the basis (scikit-fem
numbers the mesh vertices first, so node ``i < n_vertices`` is mesh point ``i``; then
edge, face and interior nodes); the solid's vector dofs are ``3 * node + component``. A
higher-order node that coincides with a mesh point no element uses is that point: a mesh
can carry its quadratic elements' mid-nodes as points (the cell's odd z layers).

Element families (:data:`ELEMENTS`):

- ``"hex1"``: trilinear, 8 nodes, 2x2x2 Gauss points;
- ``"hexs2"``: quadratic serendipity, 20 nodes, 3x3x3 Gauss points;
- ``"hex2"``: triquadratic Lagrange, 27 nodes, 3x3x3 Gauss points.

The two quadratic families mix in one mesh (:func:`element_families`): the basis is then
``hex2``'s and a ``hexs2`` element's face and interior nodes follow the serendipity
interpolant of its 20 nodes (:class:`SerendipityConstraint`). The serendipity space is the
Lagrange space with those values, so such an element *is* the 20-node element; a ``hex2``
element's face shared with a ``hexs2`` one takes the same constraint, which keeps the
interface conforming.

The geometry stays trilinear (the mesh's straight-edged hexes): the higher-order nodes
sit at edge midpoints, face and element centres.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
import skfem
from scipy.spatial import cKDTree
from skfem.io.meshio import INV_HEX_MAPPING
from skfem.quadrature import get_quadrature

__all__ = [
    "ELEMENTS",
    "SECTION_ELEMENTS",
    "QuadDiscretisation",
    "FACE_ELEMENTS",
    "FACE_NODE_COORDINATES",
    "HEX_FACES",
    "Discretisation",
    "FaceRule",
    "SerendipityConstraint",
    "basis_family",
    "element_families",
    "face_rule",
    "face_shape_functions",
    "match_faces",
]

#: Element family name -> (scikit-fem hexahedral element, its face trace element, quadrature order).
ELEMENTS: dict[str, tuple[type, type, int]] = {
    "hex1": (skfem.ElementHex1, skfem.ElementQuad1, 2),
    "hexs2": (skfem.ElementHexS2, skfem.ElementQuadS2, 4),
    "hex2": (skfem.ElementHex2, skfem.ElementQuad2, 4),
}
#: Nodes per face -> face element (the trace of the hexahedral family).
FACE_ELEMENTS = {4: "hex1", 8: "hexs2", 9: "hex2"}

#: The six faces of a VTK hexahedron (local vertex ids), each ordered so that the right-hand
#: normal points outward.
HEX_FACES = np.array([[0, 3, 2, 1], [4, 5, 6, 7], [0, 1, 5, 4], [1, 2, 6, 5], [2, 3, 7, 6], [3, 0, 4, 7]])
_VTK_TO_SKFEM = np.asarray(INV_HEX_MAPPING[:8])  # skfem local vertex s is VTK local vertex _VTK_TO_SKFEM[s]


def match_faces(hexes: np.ndarray, quads: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Owning element and local face (0..5, :data:`HEX_FACES`) of each boundary quad (K, 4) of
    vertex ids (any order and orientation) among the faces of ``hexes`` (M, 8)."""
    quads = np.asarray(quads, dtype=np.int64)
    if quads.ndim != 2 or quads.shape[1] != 4:
        raise ValueError(f"facets must be (K, 4) node ids, got {quads.shape}")
    faces = np.asarray(hexes)[:, HEX_FACES].reshape(-1, 4)  # (6M, 4) outward-ordered
    lookup = {tuple(k): i for i, k in enumerate(np.sort(faces, axis=1).tolist())}
    try:
        idx = np.array([lookup[tuple(k)] for k in np.sort(quads, axis=1).tolist()], dtype=np.int64)
    except KeyError as exc:
        raise ValueError(f"facet with nodes {exc.args[0]} is not a face of any hex") from None
    return idx // 6, idx % 6


def _merge_unused_vertices(
    points: np.ndarray, hexes: np.ndarray, nodes: np.ndarray, n_nodal: int
) -> np.ndarray:
    """Node id of each scikit-fem dof (``nodes`` their positions, the first ``n_nodal`` the
    vertices'). A higher-order node that sits on a mesh point no element uses takes that
    point's id (a mesh may carry its quadratic elements' mid-nodes as points, e.g. to share
    them with another mesh); the other higher-order nodes then follow all mesh points in order.
    Without such nodes the numbering is scikit-fem's."""
    n_vertices = len(points)
    node_of = np.arange(len(nodes), dtype=np.int64)
    unused = np.setdiff1d(np.arange(n_vertices), np.asarray(hexes).ravel())
    extra = np.arange(n_nodal, len(nodes))
    if len(unused) == 0 or len(extra) == 0:
        return node_of
    scale = np.ptp(points, axis=0).max()
    dist, hit = cKDTree(points[unused]).query(nodes[extra], distance_upper_bound=1e-9 * scale)
    found = np.isfinite(dist)
    if not found.any():
        return node_of
    node_of[extra[found]] = unused[hit[found]]
    node_of[extra[~found]] = n_vertices + np.arange(np.count_nonzero(~found))
    return node_of


def _check_element(element: str) -> None:
    if element not in ELEMENTS:
        raise ValueError(f"element = {element!r} is not one of {', '.join(ELEMENTS)}")


#: Families that share a node layout and so can mix in one mesh: the basis family first.
MIXABLE = ("hex2", "hexs2")


def element_families(element: str | Sequence[str], n_regions: int) -> tuple[str, ...]:
    """One element family per region from a family name or a sequence of them (one per region);
    a mix must be of :data:`MIXABLE` families (hex1's nodes and z layers differ)."""
    fams = (element,) * n_regions if isinstance(element, str) else tuple(element)
    if len(fams) != n_regions:
        raise ValueError(f"element must name one family or one per region ({n_regions}), got {len(fams)}")
    for f in fams:
        _check_element(f)
    if len(set(fams)) > 1 and not set(fams) <= set(MIXABLE):
        raise ValueError(
            f"element families {sorted(set(fams))} cannot share a mesh: only {' and '.join(MIXABLE)} mix"
        )
    return fams


def basis_family(families: Sequence[str], element_region: np.ndarray) -> tuple[str, np.ndarray | None]:
    """The basis family of a mesh whose regions have ``families`` (:func:`element_families`)
    and, for a mix, which elements are serendipity ones ((M,) bool; None otherwise: a uniform
    hexs2 mesh uses the native 20-node basis)."""
    if len(set(families)) == 1:
        return families[0], None
    return "hex2", np.asarray([f == "hexs2" for f in families])[np.asarray(element_region)]


class SerendipityConstraint:
    """Serendipity elements on a Lagrange basis: the nodes beyond the serendipity element's
    (face and interior nodes) of every serendipity element follow its interpolant.

    Parameters
    ----------
    element_nodes : (M, nb) int
        Nodes of each element in the Lagrange element's local order.
    serendipity : (M,) bool
        The elements that are serendipity elements.
    lagrange, serendipity_element : scikit-fem elements
        The Lagrange element (``ElementHex2`` or ``ElementQuad2``) and its serendipity
        counterpart, whose nodes are the Lagrange element's first ``ns``.
    n_nodes : int

    Attributes
    ----------
    nodes : (c,) int
        The constrained nodes, sorted. Their values are ``matrix @ values`` (:meth:`complete`).
    mask : (n_nodes,) bool
    groups : list of (elements, T)
        Per pattern of constrained local nodes: the elements and the (nb, nb) local map
        ``u_e = T u_e`` (identity rows for the free local nodes, interpolation weights on the
        element's first ``ns`` nodes for the constrained ones).
    """

    def __init__(
        self, element_nodes: np.ndarray, serendipity: np.ndarray, lagrange, serendipity_element, n_nodes: int
    ) -> None:
        ns, nb = len(serendipity_element.doflocs), element_nodes.shape[1]
        extra = np.asarray(lagrange.doflocs, dtype=float)[ns:]
        W = np.stack([serendipity_element.lbasis(extra.T, j)[0] for j in range(ns)], axis=1)
        W[np.abs(W) < 1e-12] = 0.0  # a face node's weights are on that face's 8 nodes only
        self.mask = np.zeros(n_nodes, dtype=bool)
        self.mask[element_nodes[np.asarray(serendipity, dtype=bool), ns:]] = True
        self.nodes = np.flatnonzero(self.mask)
        local = self.mask[element_nodes[:, ns:]]  # (M, nb - ns)
        patterns, inverse = np.unique(local, axis=0, return_inverse=True)
        inverse = np.asarray(inverse).ravel()
        self.groups: list[tuple[np.ndarray, np.ndarray]] = []
        for k, pattern in enumerate(patterns):
            if pattern.any():
                T = np.eye(nb)
                rows = ns + np.flatnonzero(pattern)
                T[rows] = 0.0
                T[rows, :ns] = W[pattern]
                self.groups.append((np.flatnonzero(inverse == k), T))
        # each constrained node's interpolation, from the first element that holds it (a shared
        # face's two elements give the same weights on the same face nodes)
        e, i = np.nonzero(local)
        node = element_nodes[e, ns + i]
        _, first = np.unique(node, return_index=True)
        e, i = e[first], i[first]
        rows = np.repeat(np.searchsorted(self.nodes, element_nodes[e, ns + i]), ns)
        self.matrix = sp.csr_matrix(
            (W[i].ravel(), (rows, element_nodes[e, :ns].ravel())), shape=(len(self.nodes), n_nodes)
        )
        self.matrix.eliminate_zeros()

    def complete(self, values: np.ndarray) -> np.ndarray:
        """Nodal ``values`` (n_nodes or more, ...) with the constrained nodes' rows set from the others."""
        out = np.array(values, dtype=np.float64)
        shape = out.shape
        flat = out.reshape(shape[0], -1)  # rows past the mesh's nodes (e.g. a section's axial node) stay
        flat[self.nodes] = self.matrix @ flat[: self.matrix.shape[1]]
        return flat.reshape(shape)

    def transform(self, fe: np.ndarray, Ke: np.ndarray | None, ncomp: int, n_extra: int = 0) -> None:
        """Element forces (M, n) and tangents (M, n, n) in place to ``T^t fe`` and ``T^t Ke T``,
        with ``T`` the local map on the element dofs (``ncomp`` per node, node-major, then
        ``n_extra`` other dofs): the constrained dofs' rows and columns become zero."""
        for elems, T in self.groups:
            Td = np.kron(T, np.eye(ncomp))
            if n_extra:
                Td = np.block(
                    [[Td, np.zeros((len(Td), n_extra))], [np.zeros((n_extra, len(Td))), np.eye(n_extra)]]
                )
            fe[elems] = fe[elems] @ Td
            if Ke is not None:
                m, n = len(elems), len(Td)
                KT = (Ke[elems].reshape(m * n, n) @ Td).reshape(m, n, n)  # K T
                Ke[elems] = (KT.transpose(0, 2, 1).reshape(m * n, n) @ Td).reshape(m, n, n).transpose(0, 2, 1)


@dataclass(frozen=True, eq=False)
class FaceRule:
    """Shape functions of a quadrilateral face at its quadrature points.

    Face nodes are ordered as scikit-fem's quadrilaterals: 4 corners counter-clockwise,
    then the mid-sides (0-1, 1-2, 2-3, 3-0), then the centre.

    Attributes
    ----------
    N : (g, n) values; dN : (g, n, 2) derivatives in the unit square's coordinates;
    w : (g,) weights (they sum to 1, the unit square's area); X : (g, 2) the points.
    """

    N: np.ndarray
    dN: np.ndarray
    w: np.ndarray
    X: np.ndarray

    @property
    def n_nodes(self) -> int:
        return self.N.shape[1]


#: Unit-square coordinates of the face nodes in :class:`FaceRule` order (the first 4, 8 or 9).
FACE_NODE_COORDINATES = np.asarray(skfem.ElementQuad2().doflocs, dtype=float)


def _face_element(n_nodes: int):
    if n_nodes not in FACE_ELEMENTS:
        raise ValueError(f"faces have 4, 8 or 9 nodes, not {n_nodes}")
    _, face_element, order = ELEMENTS[FACE_ELEMENTS[n_nodes]]
    return face_element(), order


def face_shape_functions(n_nodes: int, X: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Values (P, n) and unit-square derivatives (P, n, 2) of the shape functions of the face
    with ``n_nodes`` nodes at the points ``X`` (P, 2) of the unit square."""
    el, _ = _face_element(n_nodes)
    values = [el.lbasis(np.asarray(X, dtype=float).T, i) for i in range(n_nodes)]
    N = np.stack([v[0] for v in values], axis=1)
    dN = np.stack([v[1] for v in values], axis=1).transpose(2, 1, 0)
    return N, dN


def face_rule(n_nodes: int) -> FaceRule:
    """The :class:`FaceRule` of the face with ``n_nodes`` (4, 8 or 9) nodes."""
    el, order = _face_element(n_nodes)
    X, w = get_quadrature(el.refdom, order)
    return FaceRule(*face_shape_functions(n_nodes, X.T), w, np.ascontiguousarray(X.T))


class Discretisation:
    """A scikit-fem mesh and scalar basis of one element family, as arrays.

    Parameters
    ----------
    points : (N, 3) float
        Mesh vertices, m.
    hexes : (M, 8) int
        Vertex ids per element, VTK hexahedron order.
    element : str
        A key of :data:`ELEMENTS`.
    serendipity : (M,) bool, optional
        With ``element = "hex2"``: the elements that are ``hexs2`` (:class:`SerendipityConstraint`).

    Attributes
    ----------
    constraint : SerendipityConstraint or None
        The constrained nodes of the ``hexs2`` elements of a mixed mesh.
    mesh : skfem.MeshHex
    basis : skfem.CellBasis
        The scalar basis (its dofs are the nodes).
    nodes : (n_nodes, 3) float
        Reference coordinates of every node (vertices first), m.
    element_nodes : (M, nb) int
        Nodes of each element, in scikit-fem's local order.
    N : (nq, nb) float
        Shape-function values at the quadrature points (the same in every element).
    dN : (M, nq, nb, 3) float
        Shape-function gradients with respect to the reference configuration, 1/m.
    w : (M, nq) float
        Quadrature weight times the Jacobian determinant, m^3.
    x_q : (M, nq, 3) float
        Reference coordinates of the quadrature points, m.
    """

    def __init__(
        self,
        points: np.ndarray,
        hexes: np.ndarray,
        element: str = "hex1",
        serendipity: np.ndarray | None = None,
    ) -> None:
        _check_element(element)
        hex_element, _, order = ELEMENTS[element]
        self.element = element
        self.mesh = skfem.MeshHex(
            np.ascontiguousarray(np.asarray(points, dtype=float).T),
            np.ascontiguousarray(np.asarray(hexes, dtype=np.int64)[:, _VTK_TO_SKFEM].T),
        )
        el = hex_element()
        self.basis = skfem.Basis(self.mesh, el, intorder=order)
        b = self.basis
        points = np.asarray(points, dtype=float)
        self.n_vertices = len(points)
        nodes = np.array(b.doflocs.T)
        node_of = _merge_unused_vertices(points, hexes, nodes, self.mesh.nvertices)
        self.n_nodes = int(node_of.max()) + 1
        self.nodes = np.empty((self.n_nodes, 3))
        self.nodes[node_of] = nodes
        # the vertices no element uses have no doflocs (and those after the last used one no node)
        k = min(self.n_nodes, self.n_vertices)
        self.nodes[:k] = points[:k]
        self.element_nodes = np.ascontiguousarray(node_of[b.element_dofs.T], dtype=np.int64)
        self.dN = np.ascontiguousarray(
            np.stack([phi[0].grad for phi in b.basis], axis=0).transpose(2, 3, 0, 1)
        )
        self.N = np.stack([phi[0].value[0] for phi in b.basis], axis=1)
        self.w = np.ascontiguousarray(b.dx)
        self.x_q = np.ascontiguousarray(np.asarray(b.global_coordinates().value).transpose(1, 2, 0))
        self._face_local = self._face_local_nodes(el)
        self.constraint = _constraint(element, serendipity, self.element_nodes, self.n_nodes, 3)

    @staticmethod
    def _face_local_nodes(el) -> np.ndarray:
        """(6, nf) local node of each VTK face's nodes, in :class:`FaceRule` order."""
        ref = np.asarray(el.doflocs, dtype=float)  # (nb, 3) in scikit-fem's local order
        # scikit-fem's local vertex s is VTK vertex _VTK_TO_SKFEM[s]: the inverse map
        corner_of_vtk = np.empty(8, dtype=np.int64)
        corner_of_vtk[_VTK_TO_SKFEM] = np.arange(8)
        nf = {8: 4, 20: 8, 27: 9}[len(ref)]
        out = np.empty((6, nf), dtype=np.int64)
        quad_nodes = FACE_NODE_COORDINATES[:nf]  # face node positions on the unit square
        for f, face in enumerate(HEX_FACES):
            corners = ref[corner_of_vtk[face]]  # (4, 3) reference coordinates of the face corners
            # bilinear map of the unit square onto this reference face
            s, t = quad_nodes[:, 0:1], quad_nodes[:, 1:2]
            pos = (
                (1 - s) * (1 - t) * corners[0]
                + s * (1 - t) * corners[1]
                + s * t * corners[2]
                + (1 - s) * t * corners[3]
            )
            d = np.linalg.norm(ref[None, :, :] - pos[:, None, :], axis=2)
            out[f] = np.argmin(d, axis=1)
            if not np.allclose(d[np.arange(nf), out[f]], 0.0):
                raise RuntimeError("face node lookup failed: the element's nodes are not where expected")
        return out

    def face_nodes(self, elements: np.ndarray, faces: np.ndarray) -> np.ndarray:
        """Nodes (K, nf) of face ``faces[k]`` (0..5, :data:`HEX_FACES`) of element ``elements[k]``."""
        return self.element_nodes[np.asarray(elements)[:, None], self._face_local[np.asarray(faces)]]


#: Element family -> (scikit-fem quadrilateral of its cross-section, quadrature order): the
#: family's elements with fields uniform along z (solid.section).
SECTION_ELEMENTS: dict[str, tuple[type, int]] = {
    "hex1": (skfem.ElementQuad1, 2),
    "hexs2": (skfem.ElementQuadS2, 4),
    "hex2": (skfem.ElementQuad2, 4),
}


class QuadDiscretisation:
    """A scikit-fem quadrilateral mesh and the scalar basis of a family's section, as arrays.

    Parameters
    ----------
    points : (N, 2) float
        Mesh vertices, m (every one used by some quad).
    quads : (M, 4) int
        Vertex ids per element, counter-clockwise.
    element : str
        A key of :data:`SECTION_ELEMENTS`.
    serendipity : (M,) bool, optional
        As for :class:`Discretisation`.

    Attributes
    ----------
    nodes : (n_nodes, 2) float
        Node coordinates, vertices first (node ``i < N`` is point ``i``), m.
    element_nodes : (M, nb) int
        Nodes of each element; the first 4 are its vertices in ``quads`` order.
    dN : (M, nq, nb, 2) float
        Shape-function gradients, 1/m.
    w : (M, nq) float
        Quadrature weight times the Jacobian determinant, m^2.
    x_q : (M, nq, 2) float
        Quadrature points, m.
    constraint : SerendipityConstraint or None
        As for :class:`Discretisation` (the interior node of a ``hexs2`` section element).
    """

    def __init__(
        self, points: np.ndarray, quads: np.ndarray, element: str, serendipity: np.ndarray | None = None
    ) -> None:
        if element not in SECTION_ELEMENTS:
            raise ValueError(f"element = {element!r} is not one of {', '.join(SECTION_ELEMENTS)}")
        quad_element, order = SECTION_ELEMENTS[element]
        mesh = skfem.MeshQuad(np.ascontiguousarray(points.T), np.ascontiguousarray(quads.T))
        b = skfem.Basis(mesh, quad_element(), intorder=order)
        self.element_nodes = np.ascontiguousarray(b.element_dofs.T, dtype=np.int64)
        if not np.array_equal(self.element_nodes[:, :4], quads):
            raise RuntimeError("scikit-fem renumbered the section's vertices")
        self.nodes = np.ascontiguousarray(b.doflocs.T)
        self.dN = np.ascontiguousarray(np.stack([phi[0].grad for phi in b.basis]).transpose(2, 3, 0, 1))
        self.w = np.ascontiguousarray(b.dx)
        self.x_q = np.ascontiguousarray(np.asarray(b.global_coordinates().value).transpose(1, 2, 0))
        self.constraint = _constraint(element, serendipity, self.element_nodes, len(self.nodes), 2)


def _constraint(
    element: str, serendipity: np.ndarray | None, element_nodes: np.ndarray, n_nodes: int, dim: int
) -> SerendipityConstraint | None:
    """The constraint of a mixed mesh's serendipity elements on the ``hex2`` basis, or None."""
    if serendipity is None or not np.any(serendipity):
        return None
    if element != "hex2":
        raise ValueError(f"serendipity elements mix into a hex2 basis, not {element!r}")
    if len(serendipity) != len(element_nodes):
        raise ValueError("serendipity must have one entry per element")
    lagrange, ser = (
        (skfem.ElementHex2, skfem.ElementHexS2) if dim == 3 else (skfem.ElementQuad2, skfem.ElementQuadS2)
    )
    return SerendipityConstraint(element_nodes, serendipity, lagrange(), ser(), n_nodes)
