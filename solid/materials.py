"""Hyperelastic materials evaluated over arrays of quadrature points.

Every material is a frozen dataclass with SI parameters (Pa, kg/m^3) and two
pure, vectorised functions:

``pointwise(F)``
    the part of the strain energy that is evaluated at every quadrature point:
    returns ``(W, S, D)`` with the energy density ``W`` (n,) in J/m^3, the
    second Piola-Kirchhoff stress ``S`` (n, 3, 3) in Pa and the material
    tangent ``D = dS/dE`` (n, 6, 6) in Pa in Voigt order
    (11, 22, 33, 12, 23, 13) with engineering shear strains.
``volumetric(theta)``
    the volumetric energy ``U(theta)`` and its first two derivatives (Pa).
    Under the Q1/P0 mean-dilatation formulation ``theta`` is the element mean
    dilatation ``v_e / V_e``; in a plain displacement formulation it is the
    pointwise ``J`` (see :func:`full_stress_tangent`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Protocol, runtime_checkable

import numpy as np

__all__ = [
    "Material",
    "SaintVenantKirchhoff",
    "NeoHookean",
    "full_stress_tangent",
    "VOIGT_I",
    "VOIGT_J",
]

#: Voigt index pairs (11, 22, 33, 12, 23, 13).
VOIGT_I = np.array([0, 1, 2, 0, 1, 0])
VOIGT_J = np.array([0, 1, 2, 1, 2, 2])


@runtime_checkable
class Material(Protocol):
    """What the assembly kernel needs from a material."""

    rho: float
    has_volumetric: bool

    def pointwise(self, F: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]: ...

    def volumetric(self, theta: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]: ...


def _check(name: str, value: float, ok: bool, valid: str) -> None:
    if not (isinstance(value, (int, float)) and math.isfinite(value) and ok):
        raise ValueError(f"{name} = {value!r} is invalid; valid range: {valid}")


def _check_common(E_or_G: str, modulus: float, nu: float, rho: float) -> None:
    _check(E_or_G, modulus, modulus > 0, f"0 < {E_or_G} (Pa)")
    _check("nu", nu, -1.0 < nu < 0.5, "-1 < nu < 0.5")
    _check("rho", rho, rho >= 0, "0 <= rho (kg/m^3)")


def det3(A: np.ndarray) -> np.ndarray:
    """Determinants of (..., 3, 3) matrices (closed form; faster than LAPACK for many small matrices)."""
    return (
        A[..., 0, 0] * (A[..., 1, 1] * A[..., 2, 2] - A[..., 1, 2] * A[..., 2, 1])
        - A[..., 0, 1] * (A[..., 1, 0] * A[..., 2, 2] - A[..., 1, 2] * A[..., 2, 0])
        + A[..., 0, 2] * (A[..., 1, 0] * A[..., 2, 1] - A[..., 1, 1] * A[..., 2, 0])
    )


def cofactor3(A: np.ndarray) -> np.ndarray:
    """Cofactor matrices ``det(A) A^-T`` of (..., 3, 3) matrices."""
    C = np.empty(A.shape)
    for i in range(3):
        i1, i2 = (i + 1) % 3, (i + 2) % 3
        for j in range(3):
            j1, j2 = (j + 1) % 3, (j + 2) % 3
            C[..., i, j] = A[..., i1, j1] * A[..., i2, j2] - A[..., i1, j2] * A[..., i2, j1]
    return C


def inv3(A: np.ndarray) -> np.ndarray:
    """Inverses of (..., 3, 3) matrices."""
    C = cofactor3(A)
    return np.swapaxes(C, -1, -2) / det3(A)[..., None, None]


def sym_outer(A: np.ndarray) -> np.ndarray:
    """Voigt matrix of the fourth-order tensor ``(A (.) A)_IJKL = (A_IK A_JL + A_IL A_JK)/2``.

    A is (n, 3, 3) symmetric; returns (n, 6, 6).
    """
    i, j = VOIGT_I[:, None], VOIGT_J[:, None]
    k, m = VOIGT_I[None, :], VOIGT_J[None, :]
    return 0.5 * (A[:, i, k] * A[:, j, m] + A[:, i, m] * A[:, j, k])


def voigt(A: np.ndarray) -> np.ndarray:
    """(n, 3, 3) symmetric -> (n, 6) stress-like Voigt vector."""
    return A[:, VOIGT_I, VOIGT_J]


_I6 = sym_outer(np.eye(3)[None])[0]
_ONE6 = np.array([1.0, 1, 1, 0, 0, 0])


@dataclass(frozen=True)
class SaintVenantKirchhoff:
    """Saint Venant-Kirchhoff: ``S = lambda tr(E) I + 2 mu E``.

    Parameters
    ----------
    E : float
        Young's modulus, Pa (> 0).
    nu : float
        Poisson's ratio (-1 < nu < 0.5).
    rho : float
        Reference density, kg/m^3 (>= 0).
    """

    E: float
    nu: float
    rho: float = 0.0
    has_volumetric = False

    def __post_init__(self) -> None:
        _check_common("E", self.E, self.nu, self.rho)

    @property
    def lam(self) -> float:
        """First Lame constant, Pa."""
        return self.E * self.nu / ((1 + self.nu) * (1 - 2 * self.nu))

    @property
    def mu(self) -> float:
        """Shear modulus, Pa."""
        return self.E / (2 * (1 + self.nu))

    def pointwise(self, F: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Energy density, S and dS/dE at deformation gradients ``F`` (n, 3, 3)."""
        E = 0.5 * (np.einsum("nki,nkj->nij", F, F) - np.eye(3))
        trE = np.trace(E, axis1=1, axis2=2)
        S = 2 * self.mu * E
        S[:, [0, 1, 2], [0, 1, 2]] += (self.lam * trE)[:, None]
        W = 0.5 * self.lam * trE**2 + self.mu * np.einsum("nij,nij->n", E, E)
        D = self.lam * np.outer(_ONE6, _ONE6) + 2 * self.mu * _I6
        return W, S, np.broadcast_to(D, (F.shape[0], 6, 6))

    def volumetric(self, theta: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """SVK has no separate volumetric part: zeros."""
        z = np.zeros_like(theta)
        return z, z, z


@dataclass(frozen=True)
class NeoHookean:
    """Compressible Neo-Hookean ``W = G/2 (I1 - 3) - G ln J + lambda/2 (ln J)^2``.

    ``lambda = 2 G nu / (1 - 2 nu)``. The ``lambda`` term is the volumetric part
    (replaced by the element mean dilatation under Q1/P0).

    Parameters
    ----------
    G : float
        Shear modulus, Pa (> 0).
    nu : float
        Poisson's ratio (-1 < nu < 0.5); 0.4995 gives bulk/shear ~ 1e3.
    rho : float
        Reference density, kg/m^3 (>= 0).
    """

    G: float
    nu: float
    rho: float = 0.0
    has_volumetric = True

    def __post_init__(self) -> None:
        _check_common("G", self.G, self.nu, self.rho)

    @property
    def lam(self) -> float:
        """Lame constant lambda, Pa."""
        return 2 * self.G * self.nu / (1 - 2 * self.nu)

    def pointwise(self, F: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Isochoric-like part ``G/2 (I1-3) - G ln J``: energy, S, dS/dE."""
        C = np.einsum("nki,nkj->nij", F, F)
        Ci = inv3(C)
        J = det3(F)
        W = 0.5 * self.G * (np.trace(C, axis1=1, axis2=2) - 3) - self.G * np.log(J)
        S = self.G * (np.eye(3) - Ci)
        D = 2 * self.G * sym_outer(Ci)
        return W, S, D

    def volumetric(self, theta: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``U = lambda/2 (ln theta)^2`` and its derivatives with respect to theta."""
        lt = np.log(theta)
        lam = self.lam
        return 0.5 * lam * lt**2, lam * lt / theta, lam * (1 - lt) / theta**2


def add_pressure_terms(S: np.ndarray, D: np.ndarray, Ci: np.ndarray, a: np.ndarray, b: np.ndarray) -> None:
    """In place: ``S += a C^-1``, ``D += b C^-1 (x) C^-1 - 2 a C^-1 (.) C^-1``.

    ``a = p J`` with the (element or pointwise) pressure ``p = U'(theta)``.
    """
    Cv = voigt(Ci)
    S += a[:, None, None] * Ci
    D += b[:, None, None] * np.einsum("np,nq->npq", Cv, Cv) - 2 * a[:, None, None] * sym_outer(Ci)


def full_stress_tangent(material: Material, F: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Pointwise (plain displacement) energy, S and dS/dE including the volumetric part at J.

    Parameters
    ----------
    material : Material
    F : (n, 3, 3) deformation gradients.

    Returns
    -------
    W (n,) J/m^3, S (n, 3, 3) Pa, D (n, 6, 6) Pa.
    """
    W, S, D = material.pointwise(F)
    if material.has_volumetric:
        J = det3(F)
        U, dU, ddU = material.volumetric(J)
        D = np.array(D)
        Ci = inv3(np.einsum("nki,nkj->nij", F, F))
        add_pressure_terms(S, D, Ci, dU * J, ddU * J**2 + dU * J)
        W = W + U
    return W, S, D
