"""macfsi solid: total-Lagrangian finite-strain hexahedral solver for the tube/matrix cell.

Works on a given mesh passed as plain arrays (SI units: m, Pa, kg/m^3, s); does
not import ``foam_case`` or ``orchestrator``. Elements, bases and quadrature come from
scikit-fem: trilinear ``hex1``, serendipity ``hexs2`` or triquadratic ``hex2`` hexes
(:data:`ELEMENTS`), evaluated by one vectorised kernel on the basis arrays; Saint
Venant-Kirchhoff (plain displacement) and Neo-Hookean (locking-free: the element
pressure condensed, P0 for hex1, P1 for the quadratic families); the cells' trilinear
geometry (``hex_jacobians``, ``hex_gradients``, ``hex_volumes``) for mesh checks; Newton
with line search and load-increment cutting;
quasi-static or implicit dynamics (Newmark / generalized-alpha); MKL PARDISO
with a scipy fallback.

Example::

    import numpy as np
    from solid import *
    model = SolidModel(points, hexes, element_region,
                       [SaintVenantKirchhoff(E=2e9, nu=0.35, rho=1100), NeoHookean(G=10e6, nu=0.4995, rho=1100)])
    top = node_dofs(top_nodes, [1])                      # y dofs of the top face
    fixed = np.concatenate([top, node_dofs(x0_nodes, [0]), node_dofs(y0_nodes, [1]), ...])
    solver = StaticSolver(model, fixed, NewtonOptions(modified=True))
    values = np.where(np.isin(fixed, top), -1e-5, 0.0)  # v = -10 um on top, 0 elsewhere
    state, info = solver.solve(SolidState.zeros(model.n_nodes), values)
    force = reaction_force(model, state, top)             # N
    cavity = FacetSet.from_quads(model, interface_quads)
    volume = enclosed_volume(model, state, cavity, axis=0)  # m^3
"""

from . import outputs as _outputs
from .discretisation import ELEMENTS
from .geometry import hex_gradients, hex_jacobians, hex_volumes
from .linalg import LinearSolver, pardiso_available
from .loads import DeadTraction, FacetSet, FollowerPressure, Loads
from .materials import Material, NeoHookean, SaintVenantKirchhoff
from .model import SolidModel, node_dofs
from .outputs import *  # noqa: F403 - the output functions, listed in outputs.__all__
from .section import EdgePressure, EdgeSet, SectionModel
from .solvers import DynamicOptions, DynamicSolver, NewtonOptions, SolveInfo, StaticSolver
from .state import SolidState

__all__ = [
    "Material",
    "SaintVenantKirchhoff",
    "NeoHookean",
    "SolidModel",
    "SectionModel",
    "EdgeSet",
    "EdgePressure",
    "ELEMENTS",
    "node_dofs",
    "hex_jacobians",
    "hex_gradients",
    "hex_volumes",
    "FacetSet",
    "DeadTraction",
    "FollowerPressure",
    "Loads",
    "SolidState",
    "NewtonOptions",
    "DynamicOptions",
    "SolveInfo",
    "StaticSolver",
    "DynamicSolver",
    "LinearSolver",
    "pardiso_available",
    *_outputs.__all__,
]
