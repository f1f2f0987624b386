"""Finite-element model on a given hexahedral mesh and its vectorised kernel.

The mesh comes as plain arrays: ``points`` (N, 3) in m, ``hexes`` (M, 8) in
VTK hexahedron order, ``element_region`` (M,) indexing ``materials``.
Trilinear (Q1) hexahedra with 2x2x2 Gauss points. Regions whose material has a
volumetric part (Neo-Hookean) use the Q1/P0 mean-dilatation formulation by
default: the volumetric energy is ``V_e U(theta_e)`` with the element mean
dilatation ``theta_e = v_e / V_e``; the pressure is condensed per element so
the global system stays displacement-only and symmetric.

One kernel evaluates internal forces and element tangents for all elements and
Gauss points with numpy batched products; the shape-function gradients, the
quadrature weights and the element dof map are precomputed once.
"""

from __future__ import annotations

import logging
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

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

__all__ = [
    "SolidModel",
    "KernelResult",
    "HEX_FACES",
    "GAUSS_HEX",
    "hex_shape",
    "hex_jacobians",
    "hex_gradients",
    "hex_volumes",
    "node_dofs",
]

log = logging.getLogger(__name__)

#: Reference coordinates of the VTK hexahedron's nodes.
HEX_NODES = np.array(
    [[-1, -1, -1], [1, -1, -1], [1, 1, -1], [-1, 1, -1], [-1, -1, 1], [1, -1, 1], [1, 1, 1], [-1, 1, 1]],
    dtype=float,
)
#: The six faces of a VTK hexahedron, each ordered so that the right-hand normal points outward.
HEX_FACES = np.array([[0, 3, 2, 1], [4, 5, 6, 7], [0, 1, 5, 4], [1, 2, 6, 5], [2, 3, 7, 6], [3, 0, 4, 7]])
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


def node_dofs(nodes: np.ndarray, components: Sequence[int] = (0, 1, 2)) -> np.ndarray:
    """Global dof numbers ``3 * node + component`` of ``nodes`` for the given components."""
    nodes = np.asarray(nodes, dtype=np.int64).ravel()
    return (3 * nodes[:, None] + np.asarray(components, dtype=np.int64)[None]).ravel()


@dataclass
class _Eval:
    F: np.ndarray
    J: np.ndarray
    theta: np.ndarray | None
    w: np.ndarray
    W: np.ndarray  #: stored energy per element, J
    S: np.ndarray
    D: np.ndarray
    ddU: np.ndarray | None


@dataclass
class KernelResult:
    """Output of one kernel call (all arrays in element order)."""

    f_int: np.ndarray  #: (ndof,) internal force, N
    Ke: np.ndarray | None  #: (M, 24, 24) element tangents, N/m (None if not requested)
    valid: bool  #: all J > 0 and theta > 0 and finite
    min_J: float  #: smallest Gauss-point J over the valid batches


class SolidModel:
    """Mesh, materials and precomputed quadrature data.

    Parameters
    ----------
    points : (N, 3) float
        Reference node coordinates, m.
    hexes : (M, 8) int
        Node ids per element, VTK hexahedron order, positive volume.
    element_region : (M,) int
        Index into ``materials`` per element.
    materials : sequence of Material
        One material per region.
    mean_dilatation : bool or sequence of bool, optional
        Per region: use Q1/P0 mean dilatation (default: True where the material
        has a volumetric part, i.e. Neo-Hookean; plain Q1 otherwise).
    chunk : int
        Elements per kernel batch (memory/speed trade-off).
    """

    def __init__(
        self,
        points: np.ndarray,
        hexes: np.ndarray,
        element_region: np.ndarray,
        materials: Sequence[Material],
        mean_dilatation: bool | Sequence[bool] | None = None,
        chunk: int = 256,
    ) -> None:
        self.points = np.ascontiguousarray(points, dtype=np.float64)
        self.hexes = np.ascontiguousarray(hexes, dtype=np.int64)
        self.element_region = np.ascontiguousarray(element_region, dtype=np.int64).ravel()
        self.materials = tuple(materials)
        if self.points.ndim != 2 or self.points.shape[1] != 3:
            raise ValueError(f"points must be (N, 3), got {self.points.shape}")
        if self.hexes.ndim != 2 or self.hexes.shape[1] != 8:
            raise ValueError(f"hexes must be (M, 8), got {self.hexes.shape}")
        if self.element_region.shape != (self.hexes.shape[0],):
            raise ValueError("element_region must have one entry per hex")
        if self.hexes.min() < 0 or self.hexes.max() >= len(self.points):
            raise ValueError("hexes reference node ids outside 0..N-1")
        if self.element_region.min() < 0 or self.element_region.max() >= len(self.materials):
            raise ValueError(
                f"element_region must lie in 0..{len(self.materials) - 1} (one material per region)"
            )
        nreg = len(self.materials)
        if mean_dilatation is None:
            md = [bool(m.has_volumetric) for m in self.materials]
        elif isinstance(mean_dilatation, bool):
            md = [mean_dilatation and m.has_volumetric for m in self.materials]
        else:
            md = [bool(x) for x in mean_dilatation]
            if len(md) != nreg:
                raise ValueError("mean_dilatation needs one flag per region")
        for r, (flag, m) in enumerate(zip(md, self.materials)):
            if flag and not m.has_volumetric:
                raise ValueError(f"region {r}: mean dilatation needs a material with a volumetric part")
        self.mean_dilatation = tuple(md)
        self.chunk = int(chunk)

        self.n_nodes = len(self.points)
        self.n_elements = len(self.hexes)
        self.ndof = 3 * self.n_nodes
        self.edofs = (3 * self.hexes[:, :, None] + np.arange(3)).reshape(-1, 24)

        self._N = hex_shape(GAUSS_HEX)[0]
        J0 = hex_jacobians(self.points, self.hexes)
        det0 = np.linalg.det(J0)
        if not np.all(det0 > 0):
            bad = np.unique(np.nonzero(det0 <= 0)[0])
            raise ValueError(
                f"{len(bad)} hexes have non-positive Jacobian (first: {bad[:5].tolist()}); "
                "check the VTK node order (bottom 0-1-2-3 counter-clockwise, 4-7 above)"
            )
        self.dNdX = hex_gradients(J0)  # (M, 8g, 8a, 3)
        self.w = det0  # Gauss weights are 1 for the 2-point rule
        self.V0 = self.w.sum(axis=1)
        self.regions = [np.flatnonzero(self.element_region == r) for r in range(nreg)]
        self._Ke = None
        log.info(
            "SolidModel: %d nodes, %d hexes, %d regions, mean dilatation %s",
            self.n_nodes,
            self.n_elements,
            nreg,
            self.mean_dilatation,
        )

    # ------------------------------------------------------------------ kernel
    def _batches(self):
        for r, idx in enumerate(self.regions):
            for s in range(0, len(idx), self.chunk):
                yield r, idx[s : s + self.chunk]

    def deformation_gradient(self, u: np.ndarray, elems: np.ndarray | slice = slice(None)) -> np.ndarray:
        """F at the Gauss points of ``elems``: (m, 8, 3, 3)."""
        ue = u.reshape(-1, 3)[self.hexes[elems]]
        return np.eye(3) + np.einsum("eai,egaJ->egiJ", ue, self.dNdX[elems])

    def _element_state(self, r: int, e: np.ndarray, u: np.ndarray):
        """F (m, 8, 3, 3), J (m, 8), theta (m,) or None, weights (m, 8) and material of region r's elements."""
        F = self.deformation_gradient(u, e)
        J = det3(F)
        w = self.w[e]
        theta = (w * J).sum(axis=1) / self.V0[e] if self.mean_dilatation[r] else None
        return F, J, theta, w, self.materials[r]

    def _constitutive(self, r: int, e: np.ndarray, u: np.ndarray, need_D: bool = True) -> _Eval | None:
        """Stress, tangent and energy of region r's elements ``e``; None if some J or theta <= 0."""
        F, J, theta, w, mat = self._element_state(r, e, u)
        if not (np.all(J > 0) and np.all(np.isfinite(J)) and (theta is None or np.all(theta > 0))):
            return None
        m = len(e)
        Ff = F.reshape(-1, 3, 3)
        ddU = None
        if theta is None:
            W, S, D = full_stress_tangent(mat, Ff)
            We = (W.reshape(m, 8) * w).sum(axis=1)
        else:
            W, S, D = mat.pointwise(Ff)
            U, dU, ddU = mat.volumetric(theta)
            Ci = inv3(np.einsum("nki,nkj->nij", Ff, Ff))
            a = (dU[:, None] * J).ravel()
            if need_D:
                D = np.array(D)
                add_pressure_terms(S, D, Ci, a, a)
            else:
                S = S + a[:, None, None] * Ci
            We = (W.reshape(m, 8) * w).sum(axis=1) + self.V0[e] * U
        return _Eval(F, J, theta, w, We, S.reshape(m, 8, 3, 3), D, ddU)

    def kernel(self, u: np.ndarray, tangent: bool = True) -> KernelResult:
        """Internal force vector and (optionally) element tangent matrices at displacement ``u``.

        Parameters
        ----------
        u : (N, 3) or (3N,) displacement, m.
        tangent : compute the (M, 24, 24) element stiffness matrices too.
        """
        u = np.asarray(u, dtype=np.float64).reshape(-1, 3)
        fe = np.zeros((self.n_elements, 24))
        if tangent:
            if self._Ke is None:
                self._Ke = np.empty((self.n_elements, 24, 24))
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
            P = F @ S  # first Piola-Kirchhoff, (m, 8, 3, 3)
            # f_ai = sum_g w P_iJ dN_aJ
            fe[e] = np.einsum("eg,egaJ,egiJ->eai", w, dN, P, optimize=True).reshape(m, 24)
            if not tangent:
                continue
            # Green-Lagrange B operator in Voigt form, (m, 8, 6, 24)
            T = np.einsum("egiJ,egaK->egJKai", F, dN, optimize=True)
            B = T[:, :, VOIGT_I, VOIGT_J] + T[:, :, VOIGT_J, VOIGT_I]
            B[:, :, :3] *= 0.5
            B = B.reshape(m, 8, 6, 24)
            DB = ev.D.reshape(m, 8, 6, 6) @ B
            Bw = (B * w[:, :, None, None]).reshape(m, 48, 24)
            K = np.matmul(Bw.transpose(0, 2, 1), DB.reshape(m, 48, 24))
            SdN = (dN @ S) * w[:, :, None, None]  # (m, g, a, J)
            Gab = np.matmul(
                SdN.transpose(0, 2, 1, 3).reshape(m, 8, 24), dN.transpose(0, 1, 3, 2).reshape(m, 24, 8)
            )
            Kv = K.reshape(m, 8, 3, 8, 3)
            for i in range(3):
                Kv[:, :, i, :, i] += Gab
            if ev.theta is not None:  # rank-one mean-dilatation term U''/V_e g g^T, g = d v_e / du
                g = np.einsum("eg,egaJ,egiJ->eai", w, dN, cofactor3(F), optimize=True).reshape(m, 24)
                K += (ev.ddU / self.V0[e])[:, None, None] * g[:, :, None] * g[:, None, :]
            Ke[e] = K
        f = np.bincount(self.edofs.ravel(), weights=fe.ravel(), minlength=self.ndof)
        return KernelResult(f, Ke if tangent else None, valid, min_J)

    # ------------------------------------------------------------ other fields
    def element_mass(self) -> np.ndarray:
        """Consistent element mass matrices (M, 24, 24), kg."""
        rho = np.array([m.rho for m in self.materials])[self.element_region]
        Mab = np.einsum("e,eg,ga,gb->eab", rho, self.w, self._N, self._N)
        Me = np.zeros((self.n_elements, 8, 3, 8, 3))
        for i in range(3):
            Me[:, :, i, :, i] = Mab
        return Me.reshape(-1, 24, 24)

    def strain_energy(self, u: np.ndarray) -> float:
        """Total stored energy, J (nan if some element is inverted)."""
        u = np.asarray(u, dtype=np.float64).reshape(-1, 3)
        parts = [self._constitutive(r, e, u, need_D=False) for r, e in self._batches()]
        return float("nan") if any(p is None for p in parts) else float(sum(p.W.sum() for p in parts))

    def jacobian_range(self, u: np.ndarray) -> dict[int, dict[str, float]]:
        """Per region: min/max of J at the Gauss points and of the element mean dilatation ``v_e/V_e``."""
        u = np.asarray(u, dtype=np.float64).reshape(-1, 3)
        out: dict[int, dict[str, float]] = {}
        for r, e in self._batches():
            F, J, _, w, _ = self._element_state(r, e, u)
            theta = (w * J).sum(axis=1) / self.V0[e]
            d = out.setdefault(
                r, {"min_J": np.inf, "max_J": -np.inf, "min_theta": np.inf, "max_theta": -np.inf}
            )
            d["min_J"] = min(d["min_J"], float(J.min()))
            d["max_J"] = max(d["max_J"], float(J.max()))
            d["min_theta"] = min(d["min_theta"], float(theta.min()))
            d["max_theta"] = max(d["max_theta"], float(theta.max()))
        return out

    def second_piola_kirchhoff(self, u: np.ndarray) -> np.ndarray:
        """S at the Gauss points (M, 8, 3, 3), Pa (element pressure for mean-dilatation regions)."""
        u = np.asarray(u, dtype=np.float64).reshape(-1, 3)
        out = np.full((self.n_elements, 8, 3, 3), np.nan)
        for r, e in self._batches():
            ev = self._constitutive(r, e, u, need_D=False)
            if ev is not None:
                out[e] = ev.S
        return out

    def cauchy_stress(self, u: np.ndarray) -> np.ndarray:
        """Cauchy stress at the Gauss points (M, 8, 3, 3), Pa."""
        F = self.deformation_gradient(np.asarray(u).reshape(-1, 3))
        S = self.second_piola_kirchhoff(u)
        J = det3(F)
        return F @ S @ F.transpose(0, 1, 3, 2) / J[..., None, None]
