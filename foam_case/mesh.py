"""Hexahedral cavity mesh (the input interface) and its conversion to an OpenFOAM polyMesh.

Point numbering is kept: OpenFOAM point ``i`` is input point ``i``, so results on points
map back without a table. Faces are the only thing renumbered.
"""

from __future__ import annotations

import logging
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .foamfile import FaceList, FoamHeader, Format, read_foam, write_foam
from .layout import POLYMESH_DIR, WALL_PATCH

__all__ = [
    "HexMesh",
    "Patch",
    "PolyMesh",
    "box_mesh",
    "cell_volumes",
    "corner_jacobians",
    "face_geometry",
    "inverted_corners",
    "patch_point_order",
    "read_polymesh",
    "write_polymesh",
]

log = logging.getLogger(__name__)

# Outward faces of a hex in VTK/OpenFOAM ordering (right-hand rule gives the outward normal).
HEX_FACES = np.array([[0, 3, 2, 1], [4, 5, 6, 7], [0, 1, 5, 4], [1, 2, 6, 5], [2, 3, 7, 6], [3, 0, 4, 7]])


def _frozen(a: np.ndarray) -> np.ndarray:
    a = np.array(a)  # own copy
    a.setflags(write=False)
    return a


def face_geometry(points: np.ndarray, quads: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Centres (F, 3) and area vectors (F, 3) of quads, as OpenFOAM computes them.

    OpenFOAM splits a face into triangles about its point average and weights the
    triangle centroids by area; the area vector is exact for any polygon.
    """
    p = points[quads]  # (F, 4, 3)
    mid = p.mean(axis=1)
    q = np.roll(p, -1, axis=1)
    tri_s = 0.5 * np.cross(p - mid[:, None], q - mid[:, None])  # (F, 4, 3)
    tri_c = (p + q + mid[:, None]) / 3.0
    area = tri_s.sum(axis=1)
    w = np.linalg.norm(tri_s, axis=2)
    wsum = w.sum(axis=1, keepdims=True)
    centre = np.where(wsum > 0, (w[..., None] * tri_c).sum(axis=1) / np.where(wsum > 0, wsum, 1.0), mid)
    return centre, area


def cell_volumes(points: np.ndarray, cells: np.ndarray) -> np.ndarray:
    """Volumes (m^3) of hexahedra by the divergence theorem over their face triangles."""
    quads = cells[:, HEX_FACES].reshape(-1, 4)
    p = points[quads]
    mid = p.mean(axis=1)
    q = np.roll(p, -1, axis=1)
    s = 0.5 * np.cross(p - mid[:, None], q - mid[:, None])
    c = (p + q + mid[:, None]) / 3.0
    flux = np.einsum("fkd,fkd->f", s, c).reshape(len(cells), 6)
    return flux.sum(axis=1) / 3.0


#: Corner i of a VTK/OpenFOAM hexahedron and its three edge neighbours, right-handed.
_HEX_CORNERS = np.array(
    [
        [0, 1, 3, 4],
        [1, 2, 0, 5],
        [2, 3, 1, 6],
        [3, 0, 2, 7],
        [4, 7, 5, 0],
        [5, 4, 6, 1],
        [6, 5, 7, 2],
        [7, 6, 4, 3],
    ]
)


def corner_jacobians(points: np.ndarray, cells: np.ndarray) -> np.ndarray:
    """Triple product of the three edges at each corner of hexahedra (M, 8), m^3.

    All positive for a valid hexahedron in VTK/OpenFOAM order.
    """
    x = points[cells]
    e = x[:, _HEX_CORNERS[:, 1:], :] - x[:, _HEX_CORNERS[:, :1], :]  # (M, 8, 3 edges, 3)
    return np.einsum("mci,mci->mc", e[:, :, 0], np.cross(e[:, :, 1], e[:, :, 2]))


def inverted_corners(points: np.ndarray, cells: np.ndarray) -> np.ndarray:
    """Cells with a corner whose three edges are not right-handed (triple product <= 0).

    A hexahedron can keep a positive volume with a folded corner; OpenFOAM then still
    runs, but its face-pyramid decomposition is broken and the flow field is garbage
    (seen: centre pressure -3e119 Pa on a wall that had folded two corners near the exit).
    """
    return np.flatnonzero((corner_jacobians(points, cells) <= 0).any(axis=1))


def patch_point_order(quads: np.ndarray) -> np.ndarray:
    """Point ids of a patch in the order OpenFOAM numbers patch points.

    That is the order of first appearance walking the patch faces and, within a face,
    its points; ``pointDisplacement`` patch values follow it.
    """
    flat = np.asarray(quads).ravel()
    _, first = np.unique(flat, return_index=True)
    return flat[np.sort(first)]


@dataclass(frozen=True, eq=False)
class HexMesh:
    """Fluid mesh of hexahedra, SI units.

    Parameters
    ----------
    points : (N, 3) float
        Coordinates in metres.
    cells : (M, 8) int
        Hexahedra in VTK/OpenFOAM ordering: bottom face 0-1-2-3 counter-clockwise seen
        from above (from the side of 4-7), then 4-7 above 0-3.
    patches : mapping of name to (K, 4) int
        Boundary quads, any orientation. Together they must cover the boundary exactly.
    """

    points: np.ndarray
    cells: np.ndarray
    patches: Mapping[str, np.ndarray]

    def __post_init__(self) -> None:
        points = np.asarray(self.points, dtype=np.float64)
        if points.ndim != 2 or points.shape[1] != 3 or len(points) == 0:
            raise ValueError(f"HexMesh.points: need shape (N, 3) with N > 0, got {points.shape}")
        if not np.all(np.isfinite(points)):
            raise ValueError("HexMesh.points: all coordinates must be finite")
        cells = np.asarray(self.cells)
        if (
            cells.ndim != 2
            or cells.shape[1] != 8
            or len(cells) == 0
            or not np.issubdtype(cells.dtype, np.integer)
        ):
            raise ValueError(
                f"HexMesh.cells: need integer shape (M, 8) with M > 0, got {cells.dtype} {cells.shape}"
            )
        if cells.min() < 0 or cells.max() >= len(points):
            raise ValueError(f"HexMesh.cells: point ids must be in [0, {len(points) - 1}]")
        patches = {}
        for name, quads in self.patches.items():
            quads = np.asarray(quads)
            if quads.ndim != 2 or quads.shape[1] != 4 or not np.issubdtype(quads.dtype, np.integer):
                raise ValueError(
                    f"HexMesh.patches[{name!r}]: need integer shape (K, 4), got {quads.dtype} {quads.shape}"
                )
            if len(quads) and (quads.min() < 0 or quads.max() >= len(points)):
                raise ValueError(f"HexMesh.patches[{name!r}]: point ids must be in [0, {len(points) - 1}]")
            patches[str(name)] = _frozen(quads.astype(np.int64))
        if not patches:
            raise ValueError("HexMesh.patches: need at least one patch")
        vol = cell_volumes(points, cells)
        if np.any(vol <= 0):
            bad = np.flatnonzero(vol <= 0)
            raise ValueError(
                f"HexMesh.cells: {len(bad)} cells with volume <= 0 (first: cell {bad[0]}); "
                "check the ordering (0-1-2-3 counter-clockwise seen from 4-7)"
            )
        object.__setattr__(self, "points", _frozen(points))
        object.__setattr__(self, "cells", _frozen(cells.astype(np.int64)))
        object.__setattr__(self, "patches", patches)

    @property
    def n_cells(self) -> int:
        return len(self.cells)

    def patch_point_ids(self, name: str) -> np.ndarray:
        """Sorted unique point ids of a patch."""
        return np.unique(self.patches[name])

    def cell_centres(self, points: np.ndarray | None = None) -> np.ndarray:
        """Point averages of the cells (m); ``points`` overrides the coordinates."""
        pts = self.points if points is None else points
        return pts[self.cells].mean(axis=1)


def _graded_coordinates(length: float, n: int, grading: float) -> np.ndarray:
    """``n + 1`` coordinates on [0, length], last/first cell size ratio ``grading``."""
    if grading == 1.0 or n == 1:
        return np.linspace(0.0, length, n + 1)
    r = grading ** (1.0 / (n - 1))
    sizes = r ** np.arange(n)
    return np.concatenate([[0.0], np.cumsum(sizes)]) * (length / sizes.sum())


def box_mesh(
    x_half: float,
    y_half: float,
    length: float,
    nx: int,
    ny: int,
    nz: int,
    grading_z: float = 1.0,
    grading_y: float = 1.0,
) -> HexMesh:
    """Structured quarter-cavity box [0, x_half] x [0, y_half] x [0, length] (m).

    Patches: ``wall`` (x = x_half and y = y_half), ``symmetry_x`` (x = 0),
    ``symmetry_y`` (y = 0), ``symmetry_z`` (z = 0), ``exit`` (z = length).
    ``grading_z`` (``grading_y``) is the ratio of the last to the first cell length along
    z (y), > 0; ``grading_y < 1`` refines towards the wall at y = y_half.
    """
    for name, v in (
        ("x_half", x_half),
        ("y_half", y_half),
        ("length", length),
        ("grading_z", grading_z),
        ("grading_y", grading_y),
    ):
        if not (np.isfinite(v) and v > 0):
            raise ValueError(f"box_mesh: {name} must be finite and > 0, got {v}")
    for name, n in (("nx", nx), ("ny", ny), ("nz", nz)):
        if int(n) != n or n < 1:
            raise ValueError(f"box_mesh: {name} must be an integer >= 1, got {n}")
    xs = np.linspace(0.0, x_half, nx + 1)
    ys = _graded_coordinates(y_half, ny, grading_y)
    zs = _graded_coordinates(length, nz, grading_z)
    X, Y, Z = np.meshgrid(xs, ys, zs, indexing="ij")
    points = np.column_stack([X.ravel(), Y.ravel(), Z.ravel()])
    idx = np.arange(len(points)).reshape(nx + 1, ny + 1, nz + 1)
    i, j, k = np.meshgrid(np.arange(nx), np.arange(ny), np.arange(nz), indexing="ij")
    i, j, k = i.ravel(), j.ravel(), k.ravel()
    cells = np.column_stack(
        [
            idx[i, j, k],
            idx[i + 1, j, k],
            idx[i + 1, j + 1, k],
            idx[i, j + 1, k],
            idx[i, j, k + 1],
            idx[i + 1, j, k + 1],
            idx[i + 1, j + 1, k + 1],
            idx[i, j + 1, k + 1],
        ]
    )

    def side(a: np.ndarray) -> np.ndarray:  # quads of a 2-D slice of the index grid
        return np.column_stack(
            [a[:-1, :-1].ravel(), a[1:, :-1].ravel(), a[1:, 1:].ravel(), a[:-1, 1:].ravel()]
        )

    patches = {
        WALL_PATCH: np.vstack([side(idx[-1, :, :]), side(idx[:, -1, :])]),
        "symmetry_x": side(idx[0, :, :]),
        "symmetry_y": side(idx[:, 0, :]),
        "symmetry_z": side(idx[:, :, 0]),
        "exit": side(idx[:, :, -1]),
    }
    return HexMesh(points, cells, patches)


@dataclass(frozen=True)
class Patch:
    """One boundary patch of a polyMesh: faces ``start .. start + size - 1``."""

    name: str
    type: str
    start: int
    size: int


@dataclass(frozen=True, eq=False)
class PolyMesh:
    """OpenFOAM polyMesh arrays (faces oriented out of their owner)."""

    points: np.ndarray
    faces: FaceList
    owner: np.ndarray
    neighbour: np.ndarray
    patches: tuple[Patch, ...]

    @property
    def n_internal_faces(self) -> int:
        return len(self.neighbour)

    @property
    def n_cells(self) -> int:
        return int(self.owner.max()) + 1

    def patch(self, name: str) -> Patch:
        for p in self.patches:
            if p.name == name:
                return p
        raise KeyError(f"no patch {name!r}; patches are {[p.name for p in self.patches]}")

    def patch_faces(self, name: str) -> np.ndarray:
        """(K, 4) quads of a patch, oriented out of the domain."""
        p = self.patch(name)
        quads = self.faces.as_quads()
        return quads[p.start : p.start + p.size]

    def patch_owners(self, name: str) -> np.ndarray:
        p = self.patch(name)
        return self.owner[p.start : p.start + p.size]

    @classmethod
    def from_hex(cls, mesh: HexMesh, patch_types: Mapping[str, str]) -> PolyMesh:
        """Convert; internal faces in upper-triangular order, boundary faces by patch.

        Boundary faces keep the order of ``mesh.patches[name]`` rows; patches follow
        the order of ``mesh.patches``. ``patch_types`` gives the OpenFOAM type of each.
        """
        missing = set(mesh.patches) - set(patch_types)
        if missing:
            raise ValueError(f"patch_types: no type for patches {sorted(missing)}")
        n_cells = mesh.n_cells
        cell_faces = mesh.cells[:, HEX_FACES].reshape(-1, 4)  # outward from their cell
        cell_of = np.repeat(np.arange(n_cells), 6)
        keys = np.sort(cell_faces, axis=1)
        order = np.lexsort(keys.T[::-1])
        sk = keys[order]
        same_next = np.all(sk[1:] == sk[:-1], axis=1)
        if np.any(same_next[1:] & same_next[:-1]):
            raise ValueError("HexMesh.cells: a face is shared by more than two cells")
        first = np.flatnonzero(same_next)  # order[first], order[first+1] are one internal face
        a, b = order[first], order[first + 1]
        ca, cb = cell_of[a], cell_of[b]
        own_face = np.where(ca < cb, a, b)
        owner, neigh = np.minimum(ca, cb), np.maximum(ca, cb)
        srt = np.lexsort((neigh, owner))
        internal = cell_faces[own_face[srt]]
        owner, neigh = owner[srt], neigh[srt]

        is_paired = np.zeros(len(cell_faces), bool)
        is_paired[a] = is_paired[b] = True
        bnd = np.flatnonzero(~is_paired)
        bnd_keys = {tuple(k): f for k, f in zip(keys[bnd].tolist(), bnd.tolist())}
        faces, owners, patches, start = [internal], [owner], [], len(internal)
        seen: set[int] = set()
        for name, quads in mesh.patches.items():
            ids = []
            for q in np.sort(quads, axis=1).tolist():
                f = bnd_keys.get(tuple(q))
                if f is None:
                    raise ValueError(
                        f"HexMesh.patches[{name!r}]: quad {q} is not a boundary face of the cells"
                    )
                if f in seen:
                    raise ValueError(f"HexMesh.patches[{name!r}]: quad {q} is listed twice")
                seen.add(f)
                ids.append(f)
            ids_arr = np.asarray(ids, dtype=np.int64)
            faces.append(cell_faces[ids_arr].reshape(-1, 4))
            owners.append(cell_of[ids_arr])
            patches.append(Patch(name, patch_types[name], start, len(ids)))
            start += len(ids)
        if len(seen) != len(bnd):
            raise ValueError(f"HexMesh.patches: {len(bnd) - len(seen)} boundary faces belong to no patch")
        return cls(
            points=mesh.points,
            faces=FaceList.from_quads(np.vstack(faces)),
            owner=np.concatenate(owners).astype(np.int64),
            neighbour=neigh.astype(np.int64),
            patches=tuple(patches),
        )


_POLYMESH_CLASSES = {"points": "vectorField", "owner": "labelList", "neighbour": "labelList"}


def write_polymesh(case_dir: str | Path, mesh: PolyMesh, fmt: Format = "binary") -> Path:
    """Write ``constant/polyMesh/{points,faces,owner,neighbour,boundary}``."""
    d = Path(case_dir) / POLYMESH_DIR
    location = str(POLYMESH_DIR)
    n_points, n_faces = len(mesh.points), len(mesh.faces)
    note = {
        "note": f'"nPoints:{n_points}  nCells:{mesh.n_cells}  nFaces:{n_faces}  nInternalFaces:{mesh.n_internal_faces}"'
    }
    arrays = {"points": mesh.points, "owner": mesh.owner, "neighbour": mesh.neighbour}
    for name, arr in arrays.items():
        extra = note if name != "points" else {}
        write_foam(d / name, FoamHeader(_POLYMESH_CLASSES[name], name, location, fmt, extra), arr)
    face_cls = "faceCompactList" if fmt == "binary" else "faceList"
    write_foam(d / "faces", FoamHeader(face_cls, "faces", location, fmt), mesh.faces)
    boundary = {}
    for p in mesh.patches:
        entry: dict = {"type": p.type}
        if p.type in ("wall", "symmetryPlane", "symmetry"):
            entry["inGroups"] = [p.type]
        entry.update(nFaces=p.size, startFace=p.start)
        boundary[p.name] = entry
    write_foam(d / "boundary", FoamHeader("polyBoundaryMesh", "boundary", location, fmt), boundary)
    return d


def read_polymesh(polymesh_dir: str | Path) -> PolyMesh:
    """Read a polyMesh directory (as written by OpenFOAM or by :func:`write_polymesh`)."""
    d = Path(polymesh_dir)
    boundary = read_foam(d / "boundary").body
    patches = tuple(
        Patch(name, str(p["type"]), int(p["startFace"]), int(p["nFaces"])) for name, p in boundary.items()
    )
    return PolyMesh(
        points=read_foam(d / "points").body,
        faces=read_foam(d / "faces").body,
        owner=read_foam(d / "owner").body,
        neighbour=read_foam(d / "neighbour").body,
        patches=patches,
    )
