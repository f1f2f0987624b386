"""Matching hexahedral meshes of the solid (tube + matrix) and of the fluid (cavity).

One structured quad mesh of the quarter cross-section is built and extruded along z, so the
two meshes share their interface nodes exactly. The quarter section is

* a *core* inside the cavity (``end x side`` cells): the cavity shrunk towards x = 0, with a
  corner joined to the cavity wall's split point (see ``geometry.SPLIT_ANGLE``);
* a *strip* wrapped around the core: its tangential index runs along the cavity wall from
  y = 0 (``side`` cells) over a split point to x = 0 (``end`` cells); its radial lines are
  straight pieces from the core through the cavity wall and the tube surface to the cell
  boundary, with ``fluid_layer``, ``tube`` and ``matrix`` cells on them.

Every shape uses this one topology (an O-grid around the cavity corner, so a smooth cavity
wall never carries a block corner). Along z the layers come in pairs (:func:`paired_layers`);
the fluid has a cell on every layer, a solid hex spans one layer, or two with quadratic
elements (:data:`SOLID_Z_STEP`; the points between are its mid-nodes, still solid nodes
the fluid's wall points sit on). The cell counts of each level are in :data:`LEVELS`;
cells across the cavity half gap = ``end + fluid_layer``.

All arrays are plain numpy, SI metres, hexahedra and quads in VTK order (hexahedron bottom
0-1-2-3 counter-clockwise seen from the top face 4-5-6-7: positive Jacobian; boundary quads
counter-clockwise seen from outside, i.e. right-hand normal pointing out of the mesh).
"""

from __future__ import annotations

import logging
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray

from orchestrator.problem.geometry import CrossSection, GeometryConfig, cross_section

if TYPE_CHECKING:
    from orchestrator.problem.scene import Scene

log = logging.getLogger(__name__)

#: Region ids (``SolidMesh.region``; ``CAVITY`` appears only in the plane mesh).
MATRIX, TUBE, CAVITY = 0, 1, 2
REGION_NAMES = {MATRIX: "matrix", TUBE: "tube", CAVITY: "cavity"}

#: Solid facet sets and fluid patches by the plane (or surface) they lie on.
SOLID_FACETS = ("top", "bottom", "symmetry_x", "outer", "symmetry_z", "exit", "interface")
FLUID_PATCHES = ("wall", "symmetry_x", "symmetry_y", "symmetry_z", "exit")
_SOLID_NAMES = {
    "y0": "bottom",
    "x0": "symmetry_x",
    "yH": "top",
    "xW": "outer",
    "wall": "interface",
    "z0": "symmetry_z",
    "zL": "exit",
}
_FLUID_NAMES = {"y0": "symmetry_y", "x0": "symmetry_x", "wall": "wall", "z0": "symmetry_z", "zL": "exit"}

#: Default exit refinement: first layer (z = 0) / last layer (exit z = L_T) thickness.
Z_GRADING = 4.0
#: Refinement towards the cavity's split point (the slot's corner, where the stresses are
#: singular), first / last interval along the side wall and along the cavity end, and of
#: the matrix towards the tube surface (outermost / innermost radial interval). Measured on
#: the dry cell (bench/dry_section.py, hex2, coarse): peak stress error 2.1 % ungraded with
#: 2 + 3 cells through tube and matrix, 0.94 % with these and 4 + 4 (docs/solver-facts.md).
SIDE_GRADING, END_GRADING, MATRIX_GRADING = 4.0, 4.0, 4.0


@dataclass(frozen=True)
class MeshLevel:
    """Cell counts of one mesh level (see the module docstring for the topology)."""

    side: int  #: along the cavity side wall (y = 0 to the split point)
    end: int  #: along the cavity end (split point to x = 0); also across the core
    fluid_layer: int  #: cavity cells between the core and the cavity wall
    tube: int  #: through the tube wall
    matrix: int  #: from the tube surface to the cell boundary
    z: int  #: layers along the tube half-length
    graded: bool = True  #: refined towards the cavity corner (:data:`SIDE_GRADING` ...)

    @property
    def solid_hexes(self) -> int:
        return (self.side + self.end) * (self.tube + self.matrix) * self.z

    @property
    def fluid_cells(self) -> int:
        return (self.end * self.side + (self.side + self.end) * self.fluid_layer) * self.z

    @property
    def half_gap_cells(self) -> int:
        """Fluid cells across the cavity half gap at y = 0."""
        return self.end + self.fluid_layer


#: The mesh levels (the one place for cell counts). coarse, medium and fine are one
#: refinement family: medium and fine have 2 and 3 times coarse's cells in every direction
#: (through the tube wall too; the grading ratios are the same), so their results give
#: observed orders and an extrapolated limit. Solid / fluid hexes: coarse 2912 / 2296, medium
#: 23296 / 18368, fine 78624 / 61992 (quadratic solids: half the solid hexes, each over two
#: layers). Cells across the cavity half gap 7 / 14 / 21: a finite-volume Poiseuille flow rate
#: across n uniform cells is 1 / (2 n^2) high, i.e. 1.0 / 0.26 / 0.11 %.
LEVELS: dict[str, MeshLevel] = {
    # draft: for quick looks and the coupled-run tests (384 / 432 hexes, 5 cells across the
    # half gap: Poiseuille ~2 % high; ungraded); not for numbers to quote.
    "draft": MeshLevel(side=6, end=2, fluid_layer=3, tube=2, matrix=2, z=12, graded=False),
    "coarse": MeshLevel(side=10, end=3, fluid_layer=4, tube=4, matrix=4, z=28),
    "medium": MeshLevel(side=20, end=6, fluid_layer=8, tube=8, matrix=8, z=56),
    "fine": MeshLevel(side=30, end=9, fluid_layer=12, tube=12, matrix=12, z=84),
}

_ARC_WEIGHT = 0.3  # share of a curved piece's nodes placed by turning angle (rest: arc length)
_N_DENSE = 513  # samples used to place nodes along a boundary piece


# --------------------------------------------------------------------------- data


def _facet_nodes(faces: Mapping[str, NDArray[np.int64]], name: str) -> NDArray[np.int64]:
    if name not in faces:
        raise KeyError(f"no facet set {name!r}; known: {', '.join(faces)}")
    return np.unique(faces[name])


@dataclass(frozen=True, eq=False)
class SolidMesh:
    """Hexahedral mesh of tube + matrix.

    Attributes
    ----------
    points : ndarray, shape (N, 3)
        Node coordinates (m).
    hexes : ndarray, shape (M, 8)
        VTK_HEXAHEDRON connectivity.
    region : ndarray, shape (M,)
        ``MATRIX`` or ``TUBE``.
    facets : dict of str to ndarray, shape (K, 4)
        Boundary quads (outward orientation) named as in :data:`SOLID_FACETS`.
    """

    points: NDArray[np.float64]
    hexes: NDArray[np.int64]
    region: NDArray[np.int64]
    facets: dict[str, NDArray[np.int64]]

    def nodes(self, name: str) -> NDArray[np.int64]:
        """Unique sorted node ids of facet set ``name``."""
        return _facet_nodes(self.facets, name)


@dataclass(frozen=True, eq=False)
class FluidMesh:
    """Hexahedral mesh of the cavity (the fluid domain).

    Attributes
    ----------
    points : ndarray, shape (Nf, 3)
        Node coordinates (m).
    cells : ndarray, shape (Mf, 8)
        VTK_HEXAHEDRON connectivity.
    patches : dict of str to ndarray, shape (K, 4)
        Boundary quads (oriented out of the fluid) named as in :data:`FLUID_PATCHES`.
    """

    points: NDArray[np.float64]
    cells: NDArray[np.int64]
    patches: dict[str, NDArray[np.int64]]

    def nodes(self, name: str) -> NDArray[np.int64]:
        """Unique sorted node ids of patch ``name``."""
        return _facet_nodes(self.patches, name)


@dataclass(frozen=True, eq=False)
class PlaneMesh:
    """The quarter cross-section quad mesh that is extruded (points (N, 2) m, quads (M, 4)
    counter-clockwise, region (M,) in ``MATRIX``, ``TUBE``, ``CAVITY``)."""

    points: NDArray[np.float64]
    quads: NDArray[np.int64]
    region: NDArray[np.int64]


@dataclass(frozen=True, eq=False)
class CellMeshes:
    """Solid and fluid meshes of one cell and how they match.

    Attributes
    ----------
    solid, fluid : SolidMesh, FluidMesh
    section : CrossSection
    level : str
    fluid_wall_nodes, solid_interface_nodes : ndarray, shape (n,)
        Aligned node ids: ``fluid.points[fluid_wall_nodes] == solid.points[solid_interface_nodes]``
        exactly.
    wall_face_map : ndarray, shape (K,)
        ``solid.facets["interface"][wall_face_map[k]]`` is the solid face that holds the fluid
        face ``fluid.patches["wall"][k]``: the same face (same nodes, opposite orientation),
        or with solid hexes over two layers the half of it on the fluid cell's layer.
    wall_quads : ndarray, shape (K, 4)
        ``fluid.patches["wall"][k]`` in solid point ids, oriented out of the solid (solid
        nodes all: with hexes over two layers, the odd layers' points are mid-nodes).
    plane : PlaneMesh
        The cross-section mesh.
    z : ndarray, shape (nz + 1,)
        Layer coordinates (m), 0 to L_T.
    """

    solid: SolidMesh
    fluid: FluidMesh
    section: CrossSection
    level: str
    fluid_wall_nodes: NDArray[np.int64]
    solid_interface_nodes: NDArray[np.int64]
    wall_face_map: NDArray[np.int64]
    wall_quads: NDArray[np.int64]
    plane: PlaneMesh
    z: NDArray[np.float64]


# --------------------------------------------------------------------------- plane mesh


def geometric_fractions(n: int, ratio: float) -> NDArray[np.float64]:
    """n + 1 fractions 0..1 whose n intervals shrink geometrically, first / last = ``ratio``
    (1: uniform). The same ratio at every level keeps the levels one refinement family."""
    if ratio == 1.0 or n < 2:
        return np.linspace(0.0, 1.0, n + 1)
    sizes = ratio ** (-np.arange(n) / (n - 1))
    f = np.concatenate([[0.0], np.cumsum(sizes)])
    return f / f[-1]


def _place(piece, n: int, ratio: float = 1.0) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """n + 1 nodes along a boundary piece (cavity wall, tube surface), spaced by a blend of
    arc length and turning angle of the cavity wall so curved ends are resolved, the
    spacing shrinking towards the piece's end by ``ratio`` (first / last interval)."""
    s = np.linspace(0.0, 1.0, _N_DENSE)
    inner, _ = piece(s)
    d = np.diff(inner, axis=0)
    length = np.concatenate([[0.0], np.cumsum(np.hypot(d[:, 0], d[:, 1]))])
    bend = np.abs(np.diff(np.unwrap(np.arctan2(d[:, 1], d[:, 0]))))  # at interior samples
    turn = np.concatenate([[0.0], np.cumsum(0.5 * (np.r_[0.0, bend] + np.r_[bend, 0.0]))])
    measure = length / length[-1]
    if turn[-1] > 1e-6:
        measure = (1.0 - _ARC_WEIGHT) * measure + _ARC_WEIGHT * turn / turn[-1]
    sigma = np.interp(geometric_fractions(n, ratio), measure, s)
    sigma[[0, -1]] = 0.0, 1.0
    return piece(sigma)


def _radial(
    start: NDArray[np.float64], stop: NDArray[np.float64], n: int, ratio: float = 1.0
) -> NDArray[np.float64]:
    """n + 1 points on each straight line start[i] -> stop[i]: shape (len, n + 1, 2), the
    spacing growing away from ``start`` by ``ratio`` (last / first interval)."""
    f = (1.0 - geometric_fractions(n, ratio)[::-1])[None, :, None]
    return (1.0 - f) * start[:, None, :] + f * stop[:, None, :]


def _reversed(piece):
    """The boundary piece run backwards (its parameter s -> 1 - s)."""
    return lambda s: piece(1.0 - np.asarray(s))


def plane_mesh(section: CrossSection, lv: MeshLevel) -> PlaneMesh:
    """The structured quad mesh of the quarter cross-section (see the module docstring)."""
    H2, W2 = 0.5 * section.cell_height, 0.5 * section.cell_width
    side, end, matrix = (SIDE_GRADING, END_GRADING, MATRIX_GRADING) if lv.graded else (1.0, 1.0, 1.0)
    side_in, side_out = _place(section.side, lv.side, side)
    # the end piece runs from the split point to x = 0: finer at its start
    end_in, end_out = (x[::-1] for x in _place(_reversed(section.end), lv.end, end))
    wall = np.vstack([side_in, end_in[1:]])  # cavity wall, tangential index 0..side+end
    surface = np.vstack([side_out, end_out[1:]])  # tube surface
    boundary = _cell_boundary(surface, lv.side, W2, H2)

    # core: the cavity side wall scaled in x by r (equal cells across the gap at y = 0), its
    # corner joined to the wall's split point by a 45 degree line (no degenerate block)
    split = side_in[-1]
    r = lv.end / (lv.end + lv.fluid_layer)
    yi = split[1] - (1.0 - r) * split[0]
    # 0..1 across the core, spaced like the ungraded cavity end (even cells across the gap)
    fx = _place(section.end, lv.end)[0][::-1, 0] / split[0]
    core_x = fx[:, None] * (r * side_in[None, :, 0])
    core_y = np.broadcast_to(yi * side_in[None, :, 1] / split[1], core_x.shape)
    core_ids = np.arange((lv.end + 1) * (lv.side + 1)).reshape(lv.end + 1, lv.side + 1)
    core_pts = np.stack([core_x, core_y], axis=-1).reshape(-1, 2)

    nt, nr = lv.side + lv.end, lv.fluid_layer + lv.tube + lv.matrix
    inner = np.vstack([core_pts[core_ids[-1, :]], core_pts[core_ids[-2::-1, -1]]])
    strip = np.concatenate(
        [
            _radial(inner, wall, lv.fluid_layer),
            _radial(wall, surface, lv.tube)[:, 1:],
            _radial(surface, boundary, lv.matrix, matrix)[:, 1:],
        ],
        axis=1,
    )
    strip_ids = np.empty((nt + 1, nr + 1), dtype=np.int64)
    strip_ids[:, 0] = np.concatenate([core_ids[-1, :], core_ids[-2::-1, -1]])
    strip_ids[:, 1:] = core_ids.size + np.arange((nt + 1) * nr).reshape(nt + 1, nr)

    points = np.vstack([core_pts, strip[:, 1:].reshape(-1, 2)])
    for axis, value in ((0, 0.0), (1, 0.0), (0, W2), (1, H2)):  # exact planes
        points[np.abs(points[:, axis] - value) < 1e-9 * W2, axis] = value

    core_q = _grid_quads(core_ids)
    strip_q = _grid_quads(strip_ids.T)  # (radial, tangential) acts like (x, y)
    layer = np.repeat(np.arange(nr), nt)  # radial index of each strip quad
    region = np.concatenate(
        [
            np.full(len(core_q), CAVITY),
            np.where(
                layer < lv.fluid_layer, CAVITY, np.where(layer < lv.fluid_layer + lv.tube, TUBE, MATRIX)
            ),
        ]
    )
    quads = np.vstack([core_q, strip_q])
    bad = (_corner_cross(points, quads) <= 0.0).any(axis=1)
    if bad.any():  # a geometry the topology cannot map: a bug, not a user error
        raise RuntimeError(f"{section.shape} cross-section mesh folds ({bad.sum()} quads)")
    return PlaneMesh(points, quads, region)


def _cell_boundary(surface: NDArray[np.float64], split: int, W2: float, H2: float) -> NDArray[np.float64]:
    """Cell-boundary end of each matrix line: up x = W/2, then along y = H/2 to x = 0.

    Anchors keep the corner cells square-ish: the cell corner takes the line from the
    surface node that faces it at about 45 degrees, and the line from the tube's split
    node (its corner, or the point with a 45 degree normal) also runs at 45 degrees. In
    between, the ends are spaced like the tube surface by arc length.
    """
    arc = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(surface, axis=0), axis=1))])
    # position along the cell boundary: beta = y on x = W/2, H/2 + (W/2 - x) on y = H/2
    corner = 1 + int(np.argmin(np.abs((W2 - surface[1:-1, 0]) - (H2 - surface[1:-1, 1]))))
    x45 = surface[split, 0] + (H2 - surface[split, 1])
    tau, beta = [0, corner], [0.0, H2]
    if corner < split < len(surface) - 1 and 0.0 < x45 < W2:
        tau.append(split)
        beta.append(H2 + W2 - x45)
    tau.append(len(surface) - 1)
    beta.append(H2 + W2)
    b = np.interp(arc, arc[tau], beta)
    return np.column_stack([np.where(b <= H2, W2, W2 - (b - H2)), np.minimum(b, H2)])


def _grid_quads(ids: NDArray[np.int64]) -> NDArray[np.int64]:
    """Counter-clockwise quads of a node grid ids[i, j] (i ~ x, j ~ y), ordered j fastest."""
    corners = [ids[:-1, :-1], ids[1:, :-1], ids[1:, 1:], ids[:-1, 1:]]
    return np.stack(corners, axis=-1).reshape(-1, 4)


def _corner_cross(points: NDArray[np.float64], quads: NDArray[np.int64]) -> NDArray[np.float64]:
    """z component of (next - corner) x (previous - corner) at each quad corner, (M, 4) m^2:
    all positive for a convex, counter-clockwise quad."""
    x = points[quads]
    a, b = np.roll(x, -1, axis=1) - x, np.roll(x, 1, axis=1) - x
    return a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0]


# --------------------------------------------------------------------------- extrusion


def graded_layers(n: int, length: float, grading: float) -> NDArray[np.float64]:
    """Layer coordinates 0..length of n layers in geometric progression (m).

    ``grading`` = thickness of the first layer (z = 0) / thickness of the last (z = length);
    > 1 refines towards the exit, 1 is uniform.
    """
    if grading <= 0.0:
        raise ValueError(f"z_grading = {grading!r} must be > 0")
    q = grading ** (-1.0 / max(n - 1, 1))
    z = np.concatenate([[0.0], np.cumsum(q ** np.arange(n))])
    z *= length / z[-1]
    z[-1] = length
    return z


def _boundary_edges(quads: NDArray[np.int64]) -> NDArray[np.int64]:
    """Edges used by one quad only, oriented with the quads on their left."""
    edges = np.stack([quads, np.roll(quads, -1, axis=1)], axis=-1).reshape(-1, 2)
    _, inverse, count = np.unique(np.sort(edges, axis=1), axis=0, return_inverse=True, return_counts=True)
    return edges[count[inverse.ravel()] == 1]


def _edge_kind(
    points: NDArray[np.float64], edges: NDArray[np.int64], W2: float, H2: float
) -> NDArray[np.str_]:
    """Where each 2D boundary edge lies: 'x0', 'y0', 'xW', 'yH' or 'wall' (the cavity wall)."""
    p = points[edges]  # (E, 2 ends, 2 coords)
    kind = np.full(len(edges), "wall", dtype="<U4")
    for name, axis, value in (("x0", 0, 0.0), ("y0", 1, 0.0), ("xW", 0, W2), ("yH", 1, H2)):
        kind[(p[:, :, axis] == value).all(axis=1)] = name
    return kind


@dataclass(frozen=True, eq=False)
class _Extruded:
    points: NDArray[np.float64]
    cells: NDArray[np.int64]
    faces: dict[str, NDArray[np.int64]]
    plane_ids: NDArray[np.int64]  # plane node id of each local 2D node
    edges: dict[str, NDArray[np.int64]]  # plane-node boundary edges by kind


def _extrude(
    plane: PlaneMesh,
    keep: NDArray[np.bool_],
    z: NDArray[np.float64],
    names: Mapping[str, str],
    W2: float,
    H2: float,
    step: int = 1,
) -> _Extruded:
    """Extrude the kept plane quads along z and name their boundary faces.

    Points are made on every layer; each hex spans ``step`` layers (with ``step = 2`` the
    odd layers' points are no hex's vertices: they are the quadratic elements' mid-nodes).
    """
    quads = plane.quads[keep]
    plane_ids = np.unique(quads)
    local = np.full(len(plane.points), -1, dtype=np.int64)
    local[plane_ids] = np.arange(len(plane_ids))
    n2, nz = len(plane_ids), len(z) - 1
    if nz % step:
        raise ValueError(f"{nz} layers cannot be split into hexes of {step} layers")
    q = local[quads]
    shift = n2 * np.arange(0, nz, step)[:, None, None]  # node id offset of each hex layer's base
    cells = np.concatenate([q[None] + shift, q[None] + shift + step * n2], axis=2).reshape(-1, 8)
    points = np.column_stack([np.tile(plane.points[plane_ids], (nz + 1, 1)), np.repeat(z, n2)])

    edges = _boundary_edges(quads)
    kind = _edge_kind(plane.points, edges, W2, H2)
    unnamed = set(kind) - set(names)
    if unnamed:
        raise RuntimeError(f"boundary edges on {sorted(unnamed)} have no facet name")
    by_kind = {k: edges[kind == k] for k in names if k not in ("z0", "zL")}
    faces: dict[str, NDArray[np.int64]] = {}
    for k, e in by_kind.items():  # edge p -> q swept up: (p, q, q', p') points outwards
        a, b = local[e[:, 0]][None] + shift[..., 0], local[e[:, 1]][None] + shift[..., 0]
        faces[names[k]] = np.stack([a, b, b + step * n2, a + step * n2], axis=-1).reshape(-1, 4)
    faces[names["z0"]] = q[:, ::-1].copy()  # seen from -z: reversed
    faces[names["zL"]] = q + n2 * nz
    return _Extruded(points, cells, faces, plane_ids, by_kind)


def paired_layers(n: int, length: float, grading: float) -> NDArray[np.float64]:
    """Layer coordinates 0..length of n (even) layers (m): :func:`graded_layers` of n / 2 layers,
    each split at its midpoint, so that a quadratic element over two layers has its mid-nodes
    on the layer between them."""
    if n % 2:
        raise ValueError(f"paired layers need an even number of layers, not {n}")
    z2 = graded_layers(n // 2, length, grading)
    z = np.empty(n + 1)
    z[::2], z[1::2] = z2, 0.5 * (z2[:-1] + z2[1:])
    return z


#: Layers each solid hex spans along z, per element family: a quadratic element spans two
#: fluid layers, the solid's nodes on the layer between being its mid-nodes (the fluid still
#: sees the wall at every solid node along z, at half the solid's cost).
SOLID_Z_STEP = {"hex1": 1, "hexs2": 2, "hex2": 2}


def scene_meshes(scene: Scene) -> CellMeshes:
    """The meshes of a scene's cell: its geometry, mesh level and solid element family."""
    return build_meshes(
        scene.geometry, scene.numerics.mesh, solid_z_step=SOLID_Z_STEP[scene.numerics.tube_element]
    )


def build_meshes(
    cfg: GeometryConfig, level: str = "coarse", z_grading: float = Z_GRADING, solid_z_step: int = 1
) -> CellMeshes:
    """Build the matching solid and fluid hexahedral meshes of one cell.

    Parameters
    ----------
    cfg : GeometryConfig
        Cell geometry (SI).
    level : str
        A key of :data:`LEVELS`.
    z_grading : float
        First (z = 0) / last (exit, z = L_T) layer-pair thickness; > 1 refines towards the exit.
    solid_z_step : {1, 2}
        Layers each solid hex spans (:data:`SOLID_Z_STEP`); the fluid has a cell on every layer.

    Returns
    -------
    CellMeshes

    Raises
    ------
    SceneError
        Infeasible geometry (from :func:`~orchestrator.problem.geometry.cross_section`).
    """
    if level not in LEVELS:
        raise ValueError(f"mesh level {level!r} is not one of {', '.join(LEVELS)}")
    lv = LEVELS[level]
    section = cross_section(cfg)
    plane = plane_mesh(section, lv)
    if solid_z_step not in (1, 2):
        raise ValueError(f"solid_z_step = {solid_z_step!r}; valid: 1, 2")
    z = paired_layers(lv.z, cfg.tube_half_length, z_grading)
    W2, H2 = 0.5 * cfg.cell_width, 0.5 * cfg.cell_height
    solid = _extrude(plane, plane.region != CAVITY, z, _SOLID_NAMES, W2, H2, step=solid_z_step)
    fluid = _extrude(plane, plane.region == CAVITY, z, _FLUID_NAMES, W2, H2)

    # interface: plane nodes in both meshes, at every layer
    shared = np.intersect1d(solid.plane_ids, fluid.plane_ids)
    s_loc, f_loc = (np.searchsorted(m.plane_ids, shared) for m in (solid, fluid))
    layers = np.arange(len(z))[:, None]
    solid_nodes = (s_loc[None] + len(solid.plane_ids) * layers).ravel()
    fluid_nodes = (f_loc[None] + len(fluid.plane_ids) * layers).ravel()

    # wall faces: fluid edge (p, q) is solid edge (q, p); faces are stored layer by layer
    s_edges, f_edges = solid.edges["wall"], fluid.edges["wall"]
    s_order = np.lexsort(np.sort(s_edges, axis=1).T)
    f_order = np.lexsort(np.sort(f_edges, axis=1).T)
    perm = np.empty(len(f_edges), dtype=np.int64)
    perm[f_order] = s_order
    fluid_layer = np.arange(len(z) - 1)[:, None]
    wall_face_map = (perm[None] + len(s_edges) * (fluid_layer // solid_z_step)).ravel()
    solid_of = np.full(len(fluid.points), -1)
    solid_of[fluid_nodes] = solid_nodes
    wall_quads = solid_of[fluid.faces["wall"][:, ::-1]]  # reversed: outward from the solid

    meshes = CellMeshes(
        solid=SolidMesh(
            solid.points,
            solid.cells,
            np.tile(plane.region[plane.region != CAVITY], lv.z // solid_z_step),
            solid.faces,
        ),
        fluid=FluidMesh(fluid.points, fluid.cells, fluid.faces),
        section=section,
        level=level,
        fluid_wall_nodes=fluid_nodes,
        solid_interface_nodes=solid_nodes,
        wall_face_map=wall_face_map,
        wall_quads=wall_quads,
        plane=plane,
        z=z,
    )
    log.info(
        "%s mesh (%s): %d solid hexes, %d fluid hexes, %d interface nodes",
        level,
        section.shape,
        len(solid.cells),
        len(fluid.cells),
        len(solid_nodes),
    )
    return meshes


@dataclass(frozen=True, eq=False)
class SectionMeshes:
    """Meshes of the slice model (generalized plane-strain cross-sections + 1D flow along z).

    Attributes
    ----------
    solid : SolidMesh
        One layer of solid hexes, ``0 <= z <= thickness``: with the z-displacement zero on
        the face z = 0 and ``eps * thickness`` on the face z = thickness it is exactly the
        section in generalized plane strain of axial strain ``eps`` (plane strain: eps = 0).
    plane : PlaneMesh
        The cross-section quads (the cavity quads give the duct-flow problem).
    plane_ids : ndarray, shape (n2,)
        Solid node ``i < n2`` (face z = 0) and ``i + n2`` (face z = thickness) lie on plane
        node ``plane_ids[i]``.
    section : CrossSection
    level : str
    z : ndarray, shape (nz + 1,)
        The flow stations along the tube (m), 0 to L_T, as in the 3D mesh of ``level``.
    thickness : float
        Layer thickness (m); per-length results divide by it.
    """

    solid: SolidMesh
    plane: PlaneMesh
    plane_ids: NDArray[np.int64]
    section: CrossSection
    level: str
    z: NDArray[np.float64]
    thickness: float

    @property
    def section_quads(self) -> NDArray[np.int64]:
        """The solid's quads of the section z = 0 (counter-clockwise; solid node ids < n2)."""
        return self.solid.hexes[:, :4]  # a hex's bottom face in VTK order

    def section_edges(self, name: str) -> NDArray[np.int64]:
        """The boundary edges (K, 2) of the section z = 0 on the solid facets ``name``."""
        quads = self.solid.facets[name]
        return quads[quads < len(self.plane_ids)].reshape(-1, 2)


def build_section_meshes(
    cfg: GeometryConfig, level: str = "coarse", z_grading: float = Z_GRADING
) -> SectionMeshes:
    """Build the slice model's meshes with the cross-section and z stations of ``level``."""
    if level not in LEVELS:
        raise ValueError(f"mesh level {level!r} is not one of {', '.join(LEVELS)}")
    lv = LEVELS[level]
    section = cross_section(cfg)
    plane = plane_mesh(section, lv)
    thickness = section.half_gap  # any value: (generalized) plane strain does not depend on it
    W2, H2 = 0.5 * cfg.cell_width, 0.5 * cfg.cell_height
    layer = _extrude(plane, plane.region != CAVITY, np.array([0.0, thickness]), _SOLID_NAMES, W2, H2)
    solid = SolidMesh(layer.points, layer.cells, plane.region[plane.region != CAVITY], layer.faces)
    return SectionMeshes(
        solid,
        plane,
        layer.plane_ids,
        section,
        level,
        paired_layers(lv.z, cfg.tube_half_length, z_grading),
        thickness,
    )


# --------------------------------------------------------------------------- output


def write_vtu(mesh: SolidMesh | FluidMesh, path: str | Path) -> Path:
    """Write a mesh and its named boundary quads as one VTU (meshio) for inspection.

    Cell data: ``region`` (solid: ``MATRIX``/``TUBE``; fluid: ``CAVITY``; boundary quads -1)
    and ``boundary`` (index of the facet/patch name in sorted order; hexes -1).
    """
    import meshio

    path = Path(path)
    if isinstance(mesh, SolidMesh):
        cells, region, faces = mesh.hexes, mesh.region, mesh.facets
    else:
        cells, region, faces = mesh.cells, np.full(len(mesh.cells), CAVITY), mesh.patches
    names = sorted(faces)
    blocks = [("hexahedron", cells)] + [("quad", faces[n]) for n in names]
    region_data = [region] + [np.full(len(faces[n]), -1) for n in names]
    boundary = [np.full(len(cells), -1)] + [np.full(len(faces[n]), i) for i, n in enumerate(names)]
    cell_data = {"region": region_data, "boundary": boundary}
    meshio.Mesh(mesh.points, blocks, cell_data=cell_data).write(path)
    return path


def plot_cross_section(meshes: CellMeshes, path: str | Path) -> Path:
    """PNG of the cross-section mesh coloured by region, with a close-up of the cavity end."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.collections import PolyCollection

    path = Path(path)
    plane, sec = meshes.plane, meshes.section
    colours = {MATRIX: "#d9c38b", TUBE: "#6c8ebf", CAVITY: "#9fd8e8"}
    mm = 1e3
    fig, axes = plt.subplots(1, 2, figsize=(11, 7), gridspec_kw={"width_ratios": [1, 1.2]})
    x_zoom = 1.4 * sec.tube_outer_half_width
    for ax, zoom in zip(axes, (False, True)):
        polys = plane.points[plane.quads] * mm
        ax.add_collection(
            PolyCollection(
                polys, facecolors=[colours[r] for r in plane.region], edgecolors="k", linewidths=0.3
            )
        )
        for curve in (sec.cavity_curve, sec.outer_curve):
            ax.plot(curve[:, 0] * mm, curve[:, 1] * mm, "r-", lw=0.6)
        ax.set_aspect("equal")
        ax.set_xlabel("x (mm)")
        ax.set_ylabel("y (mm)")
        if zoom:
            top = sec.tube_outer_half_height
            ax.set_xlim(0, x_zoom * mm)
            ax.set_ylim((top - 1.6 * x_zoom) * mm, min(top + 0.5 * x_zoom, 0.5 * sec.cell_height) * mm)
            ax.set_title("cavity end (close-up)")
        else:
            ax.set_xlim(0, 0.5 * sec.cell_width * mm)
            ax.set_ylim(0, 0.5 * sec.cell_height * mm)
            ax.set_title(f"{meshes.level} mesh, quarter section")
    handles = [plt.Rectangle((0, 0), 1, 1, fc=c) for c in colours.values()]
    fig.legend(handles, [REGION_NAMES[r] for r in colours], loc="lower center", ncol=3)
    fig.suptitle(sec.describe(), fontsize=8)
    fig.savefig(path, dpi=150)
    plt.close(fig)
    return path
