"""Verification problems with closed-form references (used by the tests and benchmarks).

Each function builds a small model, solves it and returns measured and
reference values; the tolerances live in the tests.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .loads import DeadTraction, FacetSet, FollowerPressure, Loads
from .materials import Material, NeoHookean, SaintVenantKirchhoff
from .model import SolidModel, node_dofs
from .outputs import reaction_force
from .simple_meshes import boundary_quads, box_mesh, quarter_annulus_mesh, select_quads
from .solvers import DynamicOptions, DynamicSolver, NewtonOptions, SolveInfo, StaticSolver
from .state import SolidState

__all__ = [
    "face_dofs",
    "confined_compression",
    "confined_compression_reference",
    "lame_cylinder",
    "vibrating_bar",
    "CylinderResult",
]

_TOL = 1e-9


def face_dofs(points: np.ndarray, axis: int, value: float, components=None) -> np.ndarray:
    """Dofs (component ``axis`` by default) of the nodes on the plane ``x_axis = value``."""
    comps = [axis] if components is None else list(components)
    scale = max(float(np.ptp(points)), 1e-30)
    return node_dofs(np.flatnonzero(np.abs(points[:, axis] - value) < _TOL * scale), comps)


def confined_compression_reference(material: Material, stretch: float) -> tuple[float, float]:
    """First Piola-Kirchhoff stresses (P_yy, P_xx), Pa, for ``F = diag(1, stretch, 1)``."""
    lam = stretch
    if not lam > 0:
        return float("nan"), float("nan")
    if isinstance(material, NeoHookean):
        Syy = material.G * (1 - 1 / lam**2) + material.lam * np.log(lam) / lam**2
        Sxx = material.lam * np.log(lam)
    elif isinstance(material, SaintVenantKirchhoff):
        E = 0.5 * (lam**2 - 1)
        Syy = (material.lam + 2 * material.mu) * E
        Sxx = material.lam * E
    else:
        raise TypeError(f"no closed form for {type(material).__name__}")
    return lam * Syy, Sxx


def confined_compression(
    material: Material,
    strain: float = 0.03,
    n: int = 2,
    size: float = 1e-3,
    mean_dilatation: bool | None = None,
    options: NewtonOptions = NewtonOptions(),
) -> dict:
    """Uniaxial-strain compression of a cube (side ``size``, m) by ``strain``: all faces on rollers,
    top face moved by ``-strain * size`` in y. Returns measured and closed-form P_yy, P_xx (Pa)."""
    P, H = box_mesh(size, size, size, n, n, n)
    model = SolidModel(P, H, np.zeros(len(H), int), [material], mean_dilatation=mean_dilatation)
    fixed = np.concatenate([face_dofs(P, ax, v) for ax in range(3) for v in (0.0, size)])
    top = face_dofs(P, 1, size)
    values = np.where(np.isin(fixed, top), -strain * size, 0.0)
    state, info = StaticSolver(model, fixed, options).solve(SolidState.zeros(model.n_nodes), values)
    area = size * size
    Pyy_ref, Pxx_ref = confined_compression_reference(material, 1 - strain)
    return {
        "Pyy": reaction_force(model, state, top) / area,
        "Pxx": reaction_force(model, state, face_dofs(P, 0, size)) / area,
        "Pyy_ref": Pyy_ref,
        "Pxx_ref": Pxx_ref,
        "info": info,
        "model": model,
        "state": state,
    }


@dataclass
class CylinderResult:
    """Lame cylinder: max relative error of u_r on the inner surface and the solve info."""

    error: float
    u_inner: float  #: reference radial displacement at r = a, m
    info: SolveInfo
    model: SolidModel
    state: SolidState
    inner: FacetSet


def lame_cylinder(
    material: Material,
    nr: int,
    a: float = 1e-3,
    b: float = 2e-3,
    pressure: float | None = None,
    mean_dilatation: bool | None = None,
    follower: bool = True,
    options: NewtonOptions = NewtonOptions(),
) -> CylinderResult:
    """Plane-strain thick cylinder (quarter annulus, nr x 2nr hexes, one layer with w = 0) under
    internal pressure; u_r(a) vs Lame: ``u_r = (1+nu) p a^2 / (E (b^2 - a^2)) ((1-2nu) r + b^2/r)``.

    Default pressure: 1e-4 of the shear modulus (linear regime).
    """
    if isinstance(material, NeoHookean):
        G, nu = material.G, material.nu
    else:
        G, nu = material.mu, material.nu
    p = 1e-4 * G if pressure is None else pressure
    P, H = quarter_annulus_mesh(a, b, (b - a) / nr, nr, 2 * nr, 1)
    model = SolidModel(P, H, np.zeros(len(H), int), [material], mean_dilatation=mean_dilatation)
    fixed = np.unique(
        np.concatenate([node_dofs(np.arange(len(P)), [2]), face_dofs(P, 0, 0.0), face_dofs(P, 1, 0.0)])
    )
    r = np.hypot(P[:, 0], P[:, 1])
    quads = select_quads(P, boundary_quads(H), lambda X: np.abs(np.hypot(X[:, 0], X[:, 1]) - a) < 1e-9 * a)
    inner = FacetSet.from_quads(model, quads)
    if follower:
        loads = Loads(pressures=(FollowerPressure(inner, np.full(inner.n_facets, p)),))
    else:  # dead traction p e_r on the reference inner surface
        c = P[inner.nodes].mean(axis=1)
        er = c / np.linalg.norm(c, axis=1, keepdims=True)
        er[:, 2] = 0
        nodal = np.zeros((len(P), 3))
        nodal[:, :2] = p * P[:, :2] / np.maximum(r, 1e-30)[:, None]
        loads = Loads(tractions=(DeadTraction(inner, nodal, per="node"),))
    solver = StaticSolver(model, fixed, options)
    state, info = solver.solve(SolidState.zeros(model.n_nodes), np.zeros(len(fixed)), loads)
    E = 2 * G * (1 + nu)
    ua = (1 + nu) * p * a**2 / (E * (b**2 - a**2)) * ((1 - 2 * nu) * a + b**2 / a)
    ni = np.flatnonzero(np.abs(r - a) < 1e-9 * a)
    ur = (state.u[ni, 0] * P[ni, 0] + state.u[ni, 1] * P[ni, 1]) / r[ni]
    return CylinderResult(float(np.abs(ur / ua - 1).max()), ua, info, model, state, inner)


def vibrating_bar(
    n: int = 40,
    length: float = 1.0,
    E: float = 1e6,
    rho: float = 1000.0,
    periods: float = 1.25,
    steps_per_period: int = 200,
    scheme: DynamicOptions = DynamicOptions(),
    options: NewtonOptions = NewtonOptions(),
) -> dict:
    """Axial vibration of a fixed-free bar (SVK, nu = 0, lateral dofs fixed) released from the first
    mode shape ``u = U0 sin(pi x / 2L)`` with U0 = 1e-5 L. Period from the tip's zero crossings vs
    ``T = 4 L / sqrt(E / rho)``."""
    h = length / n
    P, H = box_mesh(length, h, h, n, 1, 1)
    model = SolidModel(P, H, np.zeros(len(H), int), [SaintVenantKirchhoff(E, 0.0, rho)])
    fixed = np.unique(np.concatenate([face_dofs(P, 0, 0.0), node_dofs(np.arange(len(P)), [1, 2])]))
    solver = DynamicSolver(model, fixed, options, scheme)
    T = 4 * length / np.sqrt(E / rho)
    u0 = np.zeros_like(P)
    u0[:, 0] = 1e-5 * length * np.sin(np.pi * P[:, 0] / (2 * length))
    state = solver.initial_acceleration(SolidState(u0, np.zeros_like(P), np.zeros_like(P)))
    tip = np.flatnonzero(np.abs(P[:, 0] - length) < 1e-9)
    dt = T / steps_per_period
    ts, us = [0.0], [state.u[tip, 0].mean()]
    infos = []
    for _ in range(int(round(periods * steps_per_period))):
        state, info = solver.step(state, dt, np.zeros(len(fixed)))
        infos.append(info)
        ts.append(state.t)
        us.append(state.u[tip, 0].mean())
    ts, us = np.array(ts), np.array(us)
    k = np.flatnonzero(np.sign(us[:-1]) != np.sign(us[1:]))
    crossings = ts[k] - us[k] * (ts[k + 1] - ts[k]) / (us[k + 1] - us[k])
    T_num = 2 * (crossings[1] - crossings[0]) if len(crossings) >= 2 else float("nan")
    return {"T": T_num, "T_ref": T, "t": ts, "u_tip": us, "infos": infos, "state": state, "solver": solver}
