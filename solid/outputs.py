"""Quantities derived from a solid state."""

from __future__ import annotations

from typing import Literal

import numpy as np
import scipy.sparse as sp

from .loads import FacetSet, Loads
from .model import SolidModel
from .state import SolidState

__all__ = [
    "node_displacements",
    "node_velocities",
    "nodal_reactions",
    "reaction_force",
    "strain_energy",
    "enclosed_volume",
    "jacobian_range",
]


def node_displacements(state: SolidState, nodes: np.ndarray) -> np.ndarray:
    """Displacements (n, 3), m, of ``nodes``."""
    return state.u[np.asarray(nodes)]


def node_velocities(state: SolidState, nodes: np.ndarray) -> np.ndarray:
    """Velocities (n, 3), m/s, of ``nodes``."""
    return state.v[np.asarray(nodes)]


def nodal_reactions(
    model: SolidModel,
    state: SolidState,
    loads: Loads | None = None,
    mass: sp.spmatrix | None = None,
) -> np.ndarray:
    """Out-of-balance nodal forces ``f_int - f_ext (+ M a)`` (ndof,), N.

    At a converged state this is zero on free dofs and the reaction on
    prescribed ones. Pass ``mass`` (e.g. ``DynamicSolver.mass``) to include inertia.
    """
    u = state.u.ravel()
    r = model.kernel(u, tangent=False).f_int
    if loads is not None:
        r = r - loads.external_force(model.ndof, model.points + state.u, False)[0]
    if mass is not None:
        r = r + mass @ state.a.ravel()
    return r


def reaction_force(
    model: SolidModel,
    state: SolidState,
    dofs: np.ndarray,
    loads: Loads | None = None,
    mass: sp.spmatrix | None = None,
) -> float:
    """Sum of the reactions on ``dofs`` (e.g. the top face's y dofs), N."""
    return float(nodal_reactions(model, state, loads, mass)[np.asarray(dofs)].sum())


def strain_energy(model: SolidModel, state: SolidState) -> float:
    """Stored elastic energy, J."""
    return model.strain_energy(state.u)


def jacobian_range(model: SolidModel, state: SolidState) -> dict[int, dict[str, float]]:
    """Per region: min/max J at Gauss points and min/max element mean dilatation."""
    return model.jacobian_range(state.u)


def enclosed_volume(
    model: SolidModel,
    state: SolidState | np.ndarray,
    facets: FacetSet,
    axis: int = 0,
    side: Literal["outside", "inside"] = "outside",
) -> float:
    """Volume bounded by the deformed ``facets`` and planes on which ``x_axis n_axis = 0``, m^3.

    ``V = -int x_axis n_axis da`` over the facets (``n`` outward from the solid),
    by the divergence theorem with the field ``x_axis e_axis``. It is exact when
    the rest of the boundary consists of the plane ``x_axis = 0`` and of planes
    parallel to ``e_axis`` (e.g. the cavity of the quarter cell: planes x = 0,
    y = 0, z = 0, z = L_T with axis 0). ``side='inside'`` flips the sign: the
    volume on the solid's side.
    """
    if side not in ("outside", "inside"):
        raise ValueError(f"side = {side!r}; valid: 'outside', 'inside'")
    u = state.u if isinstance(state, SolidState) else np.asarray(state).reshape(-1, 3)
    x = model.points + u
    n = facets.area_vectors(x)  # (K, g, 3)
    xa = np.einsum("ga,ka->kg", facets.rule.N, x[facets.nodes, axis])
    v = float((xa * n[:, :, axis]).sum())
    return -v if side == "outside" else v
