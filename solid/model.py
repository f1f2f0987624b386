"""Finite-element model on a given hexahedral mesh and its vectorised kernel.

The mesh comes as plain arrays: ``points`` (N, 3) in m, ``hexes`` (M, 8) in VTK
hexahedron order, ``element_region`` (M,) indexing ``materials``. scikit-fem builds the
element family's basis (:mod:`solid.discretisation`): trilinear ``"hex1"``, serendipity
``"hexs2"`` or triquadratic ``"hex2"``, or per region a mix of the two quadratic ones
(hexs2 elements as hex2 elements with their extra nodes constrained). One kernel evaluates the internal forces and the
element tangents of all elements and quadrature points from its arrays with numpy
batched products (scikit-fem's generic form assembly is ~20x slower for these elements).

Regions whose material has a volumetric part (Neo-Hookean) use a mixed formulation by
default, with the pressure discontinuous and condensed per element so that the global
system stays displacement-only and symmetric: the volumetric energy is
``int U(Pi J) dV`` with ``Pi`` the L2 projection onto the element's pressure space,
constants (P0: Q1/P0 mean dilatation, ``Pi J = v_e / V_e``) for ``hex1``, linears (P1:
Q2/P1 and S2/P1) for the quadratic families. Other regions are plain displacement.
"""

from __future__ import annotations

import logging
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from .discretisation import Discretisation, SerendipityConstraint, basis_family, element_families, match_faces
from .geometry import hex_jacobians
from .materials import (
    VOIGT_I,
    VOIGT_J,
    Material,
    add_pressure_terms,
    cofactor3,
    det3,
    full_stress_tangent,
    inv3,
)

__all__ = ["SolidModel", "KernelResult", "PRESSURE_MODES", "node_dofs"]

log = logging.getLogger(__name__)

#: Element family -> modes of its discontinuous element pressure (1: P0, 4: P1).
PRESSURE_MODES = {"hex1": 1, "hexs2": 4, "hex2": 4}
_VOIGT_OF = np.empty((3, 3), dtype=np.int64)
_VOIGT_OF[VOIGT_I, VOIGT_J] = np.arange(6)
_VOIGT_OF[VOIGT_J, VOIGT_I] = np.arange(6)


def node_dofs(nodes: np.ndarray, components: Sequence[int] = (0, 1, 2)) -> np.ndarray:
    """Global dof numbers ``3 * node + component`` of ``nodes`` for the given components."""
    nodes = np.asarray(nodes, dtype=np.int64).ravel()
    return (3 * nodes[:, None] + np.asarray(components, dtype=np.int64)[None]).ravel()


def mixed_regions(
    materials: Sequence[Material], mean_dilatation: bool | Sequence[bool] | None
) -> tuple[bool, ...]:
    """Per region: whether its volumetric energy is mixed (condensed element pressure).

    None: where the material has a volumetric part (Neo-Hookean); a bool: there, if True; a
    sequence: one flag per region (True only for materials with a volumetric part).
    """
    nreg = len(materials)
    if mean_dilatation is None:
        md = [bool(m.has_volumetric) for m in materials]
    elif isinstance(mean_dilatation, bool):
        md = [mean_dilatation and m.has_volumetric for m in materials]
    else:
        md = [bool(x) for x in mean_dilatation]
        if len(md) != nreg:
            raise ValueError("mean_dilatation needs one flag per region")
    for r, (flag, m) in enumerate(zip(md, materials)):
        if flag and not m.has_volumetric:
            raise ValueError(f"region {r}: mean dilatation needs a material with a volumetric part")
    return tuple(md)


@dataclass
class _Eval:
    F: np.ndarray  #: (m, q, 3, 3)
    J: np.ndarray  #: (m, q)
    theta: np.ndarray | None  #: (m, q) projected dilatation of mixed regions
    w: np.ndarray  #: (m, q)
    W: np.ndarray  #: stored energy per element, J
    S: np.ndarray  #: (m, q, 3, 3) second Piola-Kirchhoff stress, Pa
    D: np.ndarray  #: (m q, 6, 6) dS/dE at fixed element pressure, Pa
    H: np.ndarray | None  #: (m, k, k) d(pressure modes)/d(dilatation moments)


@dataclass
class KernelResult:
    """Output of one kernel call (all arrays in element order)."""

    f_int: np.ndarray  #: (ndof,) internal force, N
    Ke: np.ndarray | None  #: (M, 3 nb, 3 nb) element tangents, N/m (None if not requested)
    valid: bool  #: all J > 0 and projected dilatation > 0 and finite
    min_J: float  #: smallest quadrature-point J over the valid batches


class _Hyperelastic:
    """The constitutive evaluation a model shares with others, whatever its element geometry.

    A subclass sets ``materials``, ``mean_dilatation``, ``regions`` (element ids per
    region), ``chunk``, ``n_elements``, ``nq``, ``w`` (M, q) quadrature weights times the
    Jacobian determinant, ``_phi`` and ``_Minv`` (:meth:`_pressure_space`), and defines
    ``deformation_gradient(u, elems) -> (m, q, 3, 3)``.
    """

    materials: tuple[Material, ...]
    mean_dilatation: tuple[bool, ...]
    regions: list[np.ndarray]
    chunk: int
    n_elements: int
    nq: int
    w: np.ndarray
    _phi: np.ndarray
    _Minv: np.ndarray

    #: The constrained nodes of a mixed mesh's serendipity elements (None: no constraint).
    constraint: SerendipityConstraint | None = None

    def deformation_gradient(self, u: np.ndarray, elems: np.ndarray | slice = slice(None)) -> np.ndarray:
        raise NotImplementedError

    def nodal(self, u: np.ndarray) -> np.ndarray:
        """``u`` as (n_nodes, 3) floats, the constrained nodes' values from the others."""
        u = np.asarray(u, dtype=np.float64).reshape(-1, 3)
        return u if self.constraint is None else self.constraint.complete(u)

    @property
    def constrained_dofs(self) -> np.ndarray:
        """Dofs whose values follow others (a mixed mesh's serendipity nodes): no unknowns."""
        if self.constraint is None:
            return np.zeros(0, dtype=np.int64)
        return (3 * self.constraint.nodes[:, None] + np.arange(3)).ravel()

    @staticmethod
    def _pressure_space(w: np.ndarray, x_q: np.ndarray, linear: bool) -> tuple[np.ndarray, np.ndarray]:
        """Element pressure modes at the quadrature points (M, q, k) and their inverse Gram
        matrices, from the weights ``w`` (M, q) and the points ``x_q`` (M, q, d): constants, or
        (``linear``) 1 and the d coordinates about the element centroid, scaled by its size."""
        if not linear:
            phi = np.ones(w.shape + (1,))
        else:
            V = w.sum(axis=1)
            size = np.cbrt(V) if x_q.shape[-1] == 3 else V ** (1.0 / x_q.shape[-1])  # conditioning
            centre = np.einsum("eq,eqi->ei", w, x_q) / V[:, None]
            rel = (x_q - centre[:, None, :]) / size[:, None, None]
            phi = np.concatenate([np.ones(w.shape + (1,)), rel], axis=2)
        gram = np.einsum("eq,eqk,eql->ekl", w, phi, phi)
        return phi, np.linalg.inv(gram)

    def _batches(self):
        for r, idx in enumerate(self.regions):
            for s in range(0, len(idx), self.chunk):
                yield r, idx[s : s + self.chunk]

    def _dilatation(self, e: np.ndarray, J: np.ndarray) -> np.ndarray:
        """Projected dilatation ``Pi J`` at the quadrature points (m, q)."""
        phi, Minv = self._phi[e], self._Minv[e]
        # Pi J = 1 + Pi (J - 1): exactly 1 in the reference configuration (no round-off pressure)
        moments = np.einsum("eq,eqk->ek", self.w[e] * (J - 1.0), phi)
        return 1.0 + np.einsum("eqk,ekl,el->eq", phi, Minv, moments)

    def _constitutive(self, r: int, e: np.ndarray, u: np.ndarray, need_D: bool = True) -> _Eval | None:
        """Stress, tangent and energy of region r's elements ``e``; None if some J or Pi J <= 0."""
        F = self.deformation_gradient(u, e)
        J = det3(F)
        w = self.w[e]
        mixed = self.mean_dilatation[r]
        theta = self._dilatation(e, J) if mixed else None
        if not (np.all(J > 0) and np.all(np.isfinite(J)) and (theta is None or np.all(theta > 0))):
            return None
        m, q = J.shape
        mat = self.materials[r]
        Ff = F.reshape(-1, 3, 3)
        H = None
        if theta is None:
            W, S, D = full_stress_tangent(mat, Ff)
            We = (W.reshape(m, q) * w).sum(axis=1)
        else:
            phi, Minv = self._phi[e], self._Minv[e]
            W, S, D = mat.pointwise(Ff)
            U, dU, ddU = (x.reshape(m, q) for x in mat.volumetric(theta.ravel()))
            modes = np.einsum("ekl,el->ek", Minv, np.einsum("eq,eqk->ek", w * dU, phi))
            p = np.einsum("eqk,ek->eq", phi, modes)  # element pressure, Pa
            a = (p * J).ravel()
            if need_D:
                D = np.array(D)
                add_pressure_terms(S, D, inv3(Ff.transpose(0, 2, 1) @ Ff), a, a)
                H = Minv @ np.einsum("eq,eqk,eql->ekl", w * ddU, phi, phi) @ Minv
            else:
                S = S + a[:, None, None] * inv3(Ff.transpose(0, 2, 1) @ Ff)
            We = ((W.reshape(m, q) + U) * w).sum(axis=1)
        return _Eval(F, J, theta, w, We, S.reshape(m, q, 3, 3), D, H)

    def strain_energy(self, u: np.ndarray) -> float:
        """Total stored energy, J (nan if some element is inverted)."""
        u = self.nodal(u)
        parts = [self._constitutive(r, e, u, need_D=False) for r, e in self._batches()]
        return float("nan") if any(p is None for p in parts) else float(sum(p.W.sum() for p in parts))

    def jacobian_range(self, u: np.ndarray) -> dict[int, dict[str, float]]:
        """Per region: min/max of J at the quadrature points and of the projected dilatation ``Pi J``."""
        u = self.nodal(u)
        out: dict[int, dict[str, float]] = {}
        for r, e in self._batches():
            J = det3(self.deformation_gradient(u, e))
            theta = self._dilatation(e, J)
            d = out.setdefault(
                r, {"min_J": np.inf, "max_J": -np.inf, "min_theta": np.inf, "max_theta": -np.inf}
            )
            d["min_J"] = min(d["min_J"], float(J.min()))
            d["max_J"] = max(d["max_J"], float(J.max()))
            d["min_theta"] = min(d["min_theta"], float(theta.min()))
            d["max_theta"] = max(d["max_theta"], float(theta.max()))
        return out

    def second_piola_kirchhoff(self, u: np.ndarray) -> np.ndarray:
        """S at the quadrature points (M, q, 3, 3), Pa (element pressure in mixed regions)."""
        u = self.nodal(u)
        out = np.full((self.n_elements, self.nq, 3, 3), np.nan)
        for r, e in self._batches():
            ev = self._constitutive(r, e, u, need_D=False)
            if ev is not None:
                out[e] = ev.S
        return out

    def cauchy_stress(self, u: np.ndarray) -> np.ndarray:
        """Cauchy stress at the quadrature points (M, q, 3, 3), Pa."""
        F = self.deformation_gradient(self.nodal(u))
        S = self.second_piola_kirchhoff(u)
        J = det3(F)
        return F @ S @ F.transpose(0, 1, 3, 2) / J[..., None, None]


class SolidModel(_Hyperelastic):
    """Mesh, element family, materials and the precomputed quadrature data.

    Parameters
    ----------
    points : (N, 3) float
        Mesh vertices, m.
    hexes : (M, 8) int
        Vertex ids per element, VTK hexahedron order, positive volume.
    element_region : (M,) int
        Index into ``materials`` per element.
    materials : sequence of Material
        One material per region.
    element : {"hex1", "hexs2", "hex2"} or sequence of them
        Element family of the whole mesh (:data:`solid.discretisation.ELEMENTS`), or one per
        region (``hex2`` and ``hexs2`` mix: :func:`solid.discretisation.element_families`).
    mean_dilatation : bool or sequence of bool, optional
        Per region: mixed volumetric formulation with the condensed element pressure
        (default: True where the material has a volumetric part, i.e. Neo-Hookean).
    chunk : int, optional
        Elements per kernel batch (memory/speed trade-off; default by element size).

    Attributes
    ----------
    points : (n_nodes, 3) float
        Reference coordinates of every node, m: the mesh vertices first (node ``i <
        n_vertices`` is mesh point ``i``), then the higher-order nodes.
    element_nodes : (M, nb) int
        Nodes of each element.
    edofs : (M, 3 nb) int
        Vector dofs of each element, ``3 * node + component``, node-major.
    """

    def __init__(
        self,
        points: np.ndarray,
        hexes: np.ndarray,
        element_region: np.ndarray,
        materials: Sequence[Material],
        element: str | Sequence[str] = "hex1",
        mean_dilatation: bool | Sequence[bool] | None = None,
        chunk: int | None = None,
    ) -> None:
        vertices = np.ascontiguousarray(points, dtype=np.float64)
        self.hexes = np.ascontiguousarray(hexes, dtype=np.int64)
        self.element_region = np.ascontiguousarray(element_region, dtype=np.int64).ravel()
        self.materials = tuple(materials)
        if vertices.ndim != 2 or vertices.shape[1] != 3:
            raise ValueError(f"points must be (N, 3), got {vertices.shape}")
        if self.hexes.ndim != 2 or self.hexes.shape[1] != 8:
            raise ValueError(f"hexes must be (M, 8), got {self.hexes.shape}")
        if self.element_region.shape != (self.hexes.shape[0],):
            raise ValueError("element_region must have one entry per hex")
        if self.hexes.min() < 0 or self.hexes.max() >= len(vertices):
            raise ValueError("hexes reference node ids outside 0..N-1")
        if self.element_region.min() < 0 or self.element_region.max() >= len(self.materials):
            raise ValueError(
                f"element_region must lie in 0..{len(self.materials) - 1} (one material per region)"
            )
        nreg = len(self.materials)
        self.mean_dilatation = mixed_regions(self.materials, mean_dilatation)
        det0 = np.linalg.det(hex_jacobians(vertices, self.hexes))
        if not np.all(det0 > 0):
            bad = np.unique(np.nonzero(det0 <= 0)[0])
            raise ValueError(
                f"{len(bad)} hexes have non-positive Jacobian (first: {bad[:5].tolist()}); "
                "check the VTK node order (bottom 0-1-2-3 counter-clockwise, 4-7 above)"
            )

        self.families = element_families(element, nreg)
        #: the basis family (hex2 for a mix; its hexs2 elements are constrained)
        element, serendipity = basis_family(self.families, self.element_region)
        self.element = element
        self.disc = disc = Discretisation(vertices, self.hexes, element, serendipity)
        self.constraint = disc.constraint
        self.points = disc.nodes
        self.n_vertices = len(vertices)
        self.n_nodes = disc.n_nodes
        self.n_elements = len(self.hexes)
        self.ndof = 3 * self.n_nodes
        self.element_nodes = disc.element_nodes
        self.nb = self.element_nodes.shape[1]
        self.nq = disc.w.shape[1]
        self.edofs = (3 * self.element_nodes[:, :, None] + np.arange(3)).reshape(self.n_elements, -1)
        self.dNdX = disc.dN
        self.w = disc.w
        self.V0 = self.w.sum(axis=1)
        self.chunk = int(chunk) if chunk else max(32, 2**16 // (self.nq * self.nb))
        # dN_aJ per element as (a, q J): the force is then one batched matrix product
        self._dN_a = np.ascontiguousarray(self.dNdX.transpose(0, 2, 1, 3)).reshape(
            self.n_elements, self.nb, -1
        )
        self.regions = [np.flatnonzero(self.element_region == r) for r in range(nreg)]
        self._phi, self._Minv = self._pressure_space(disc.w, disc.x_q, PRESSURE_MODES[element] > 1)
        self._Ke: np.ndarray | None = None
        log.info(
            "SolidModel: %s, %d nodes, %d hexes, %d regions, mixed pressure %s",
            "/".join(self.families),
            self.n_nodes,
            self.n_elements,
            nreg,
            self.mean_dilatation,
        )

    # ------------------------------------------------------------------ queries
    def face_nodes(self, quads: np.ndarray) -> np.ndarray:
        """Every node (sorted, unique) on the boundary faces whose vertices are ``quads`` (K, 4)."""
        elements, faces = match_faces(self.hexes, quads)
        return np.unique(self.disc.face_nodes(elements, faces))

    def vertex_values(self, values: np.ndarray) -> np.ndarray:
        """The rows of a nodal field (n_nodes, ...) at the mesh vertices (N, ...)."""
        return np.asarray(values)[: self.n_vertices]

    # ------------------------------------------------------------------ kernel
    def deformation_gradient(self, u: np.ndarray, elems: np.ndarray | slice = slice(None)) -> np.ndarray:
        """F at the quadrature points of ``elems``: (m, q, 3, 3)."""
        ue = u.reshape(-1, 3)[self.element_nodes[elems]]  # (m, a, i)
        return np.eye(3) + ue.transpose(0, 2, 1)[:, None] @ self.dNdX[elems]

    def kernel(self, u: np.ndarray, tangent: bool = True) -> KernelResult:
        """Internal force vector and (optionally) element tangent matrices at displacement ``u``.

        Parameters
        ----------
        u : (n_nodes, 3) or (ndof,) displacement, m.
        tangent : compute the (M, 3 nb, 3 nb) element stiffness matrices too.
        """
        u = self.nodal(u)
        nb, nq = self.nb, self.nq
        fe = np.zeros((self.n_elements, 3 * nb))
        if tangent and self._Ke is None:
            self._Ke = np.empty((self.n_elements, 3 * nb, 3 * nb))
        Ke = self._Ke
        valid = True
        min_J = np.inf
        for r, e in self._batches():
            ev = self._constitutive(r, e, u, need_D=tangent)
            if ev is None:
                valid = False
                continue
            min_J = min(min_J, float(ev.J.min()))
            m, F, S, w = len(e), ev.F, ev.S, ev.w
            dN = self.dNdX[e]
            P = F @ S  # first Piola-Kirchhoff, (m, q, 3, 3)
            wP = (P * w[:, :, None, None]).transpose(0, 1, 3, 2).reshape(m, nq * 3, 3)  # (q J, i)
            fe[e] = (self._dN_a[e] @ wP).reshape(m, 3 * nb)
            if not tangent:
                continue
            # first elasticity tensor A_iJkL = F_iI C_IJKL F_kK + delta_ik S_JL, (m, q, 3, 3, 3, 3)
            n = m * nq
            C = ev.D[:, _VOIGT_OF[:, :, None, None], _VOIGT_OF[None, None, :, :]].reshape(n, 3, 27)
            Ff = F.reshape(n, 3, 3)
            FC = (Ff @ C).reshape(n, 9, 3, 3).transpose(0, 1, 3, 2)  # (i J, L, K)
            A = (FC @ Ff.transpose(0, 2, 1)[:, None]).reshape(m, nq, 3, 3, 3, 3).transpose(0, 1, 2, 3, 5, 4)
            A += np.eye(3)[None, None, :, None, :, None] * S[:, :, None, :, None, :]
            # K_(a i)(b k) = sum_q w dN_aJ A_iJkL dN_bL as two batched matrix products, ordered so
            # that the large intermediate comes out in the layout the second one needs
            AJ = A.transpose(0, 1, 3, 2, 4, 5).reshape(m, nq, 27, 3)  # (q; J i k, L)
            wdN = (dN * w[:, :, None, None]).transpose(0, 1, 3, 2)  # (q; L, b)
            Z = (AJ @ wdN).reshape(m, nq * 3, 9 * nb)  # (q J; i k b)
            K = (self._dN_a[e] @ Z).reshape(m, nb, 3, 3, nb)  # (a, i, k, b)
            assert Ke is not None
            Kv = Ke.reshape(self.n_elements, nb, 3, nb, 3)
            Kv[e] = K.transpose(0, 1, 2, 4, 3)
            if ev.H is not None:  # the condensed pressure: g^T H g, g_k = d(int phi_k J dV)/du
                cofdN = (dN @ cofactor3(F).transpose(0, 1, 3, 2)).reshape(m, nq, 3 * nb)  # (q, a i)
                g = (self._phi[e] * w[:, :, None]).transpose(0, 2, 1) @ cofdN  # (m, k, 3 nb)
                Ke[e] += g.transpose(0, 2, 1) @ (ev.H @ g)
        if self.constraint is not None:
            self.constraint.transform(fe, Ke if tangent else None, 3)
        f = np.bincount(self.edofs.ravel(), weights=fe.ravel(), minlength=self.ndof)
        return KernelResult(f, Ke if tangent else None, valid, min_J)

    # ------------------------------------------------------------ other fields
    def element_mass(self) -> np.ndarray:
        """Consistent element mass matrices (M, 3 nb, 3 nb), kg."""
        rho = np.array([m.rho for m in self.materials])[self.element_region]
        N = self.disc.N
        Mab = np.einsum("e,eg,ga,gb->eab", rho, self.w, N, N)
        Me = np.zeros((self.n_elements, self.nb, 3, self.nb, 3))
        for i in range(3):
            Me[:, :, i, :, i] = Mab
        Me = Me.reshape(self.n_elements, 3 * self.nb, 3 * self.nb)
        if self.constraint is not None:
            self.constraint.transform(np.zeros(Me.shape[:2]), Me, 3)
        return Me
