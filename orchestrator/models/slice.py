"""The slice model (``numerics.fidelity = "slice"``): cross-sections + 1D lubrication flow.

For a long tube (H/L_T small) with a slow, viscous flow (Re small) and a quasi-static
solid, each cross-section deforms as in (generalized) plane strain under the lamina's top
displacement ``v``, its local fluid pressure ``p`` and its axial strain ``eps``, and the
fluid flows along the tube as in a duct whose cross-section is the deformed cavity
(Reynolds lubrication):

* **Sections.** Finite-strain solves of the section (same materials, same elements as
  the 3D solid: :class:`solid.SectionModel`, the in-plane displacement on the family's
  quadrilaterals and one axial strain, the equations of a one-layer hex mesh whose every
  node moves by ``eps`` times its z along z) give, per unit length of the quarter
  section, the cavity area ``a``, the top-face force
  ``f``, the solid's axial force ``N``, the stored energy ``w``, the side-wall closure and
  the conductance ``k`` of the deformed cavity: the duct-flow problem ``-lap(phi) = 1`` in
  the cavity, ``phi = 0`` on the wall, symmetry on x = 0 and y = 0 (bilinear quads),
  ``k = int phi dA`` (m^4), so that the quarter's flow rate is
  ``q = -(k / mu) dp/dz``. The sections are identical along z, so one table over a
  ``(v, p)`` grid (at ``eps = 0``, with the ``eps``-derivatives) serves every station; it is
  interpolated by bicubic splines. The solid has no memory (hyperelastic, quasi-static).
* **Axial coupling.** The lateral faces carry no axial shear and both ends are held in z,
  so the total axial force of a section (solid ``N`` plus fluid ``-p a``) is the same at
  every station and the axial strains integrate to zero: pressurised sections near the
  centre stretch, and those near the exit shorten and close further. (Plane strain,
  ``eps = 0``, overestimates Sigma by ~5 % at the default point.)
* **Flow.** Finite volumes on the z stations of the mesh level (graded towards the exit):
  ``d a/dt + dq/dz = 0``, ``p = 0`` at the exit z = L_T, ``q = 0`` at z = 0 (symmetry);
  backward Euler or BDF2 in time (``numerics.time_scheme``, as the 3D fluid), iterated on
  the nodal pressures each step.

Outputs are those of ``macfsi run`` (``history.csv``, ``summary.json``, ``hysteresis.png``);
``slice_table.npz`` keeps the section table. The run checkpoints (every
CHECKPOINT_INTERVAL_S of wall time and at its last step) and resumes.
"""

from __future__ import annotations

import dataclasses
import functools
import json
import logging
import math
import os
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import scipy.linalg
import scipy.sparse.linalg
from scipy.interpolate import BSpline, RectBivariateSpline

from orchestrator.coupling.participants import FluidFailed, SolidFailed
from orchestrator.models import section_cache
from orchestrator.models.driver import (
    CLOSURE_LIMIT,
    RUN_COLUMNS,
    CavityClosed,
    RunResult,
    Timers,
    prepare_run_dir,
    run_steps,
    track_closure,
)
from orchestrator.models.solid_cell import section_model
from orchestrator.outputs.checkpoint import load_checkpoint, save_checkpoint
from orchestrator.outputs.history import History
from orchestrator.outputs.layout import HISTORY_FILE, SLICE_TABLE_FILE
from orchestrator.problem.fidelity import choose_fidelity
from orchestrator.problem.mesh import CAVITY, MATRIX, SectionMeshes, build_section_meshes
from orchestrator.problem.scene import Scene, SceneError
from orchestrator.problem.time_schemes import rate_terms
from solid import (
    EdgePressure,
    EdgeSet,
    Loads,
    NewtonOptions,
    SolidState,
    StaticSolver,
    jacobian_range,
    nodal_reactions,
    node_dofs,
    strain_energy,
)

log = logging.getLogger(__name__)
# scikit-fem logs every assembly at INFO; a table build does hundreds.
logging.getLogger("skfem").setLevel(logging.WARNING)

#: Bump when the section computation changes: cached tables of other versions are rebuilt.
TABLE_VERSION = 7
#: Section table fields (per unit length of the quarter section, SI).
FIELDS = (
    "area",
    "force",
    "axial_force",
    "energy",
    "conductance",
    "phi_center",
    "closure",
    "theta_min",
    "theta_max",
)
#: Fields whose axial-strain derivative is tabulated too (generalized plane strain).
AXIAL_FIELDS = ("area", "force", "axial_force", "conductance", "phi_center", "closure")
#: Axial strain of the central differences along the tangent response. The derivatives
#: agree with central differences of nonlinear solves at +-1e-6 to 7e-10 (tests/test_slice.py);
#: the forward difference of a nonlinear solve at 1e-4, used up to table version 6, was off
#: by 2e-5 (area) to 2e-3 (conductance).
AXIAL_STEP = 1e-6
#: Grid sizes of the section table: top displacements x pressures (odd: p = 0 is a node).
#: Against 9 x 9, over slice runs at omega*mu = 10 pi, 200 pi Pa and the default scene, 7
#: pressures move Sigma by 3e-10 and the peak closure by 1e-9, and 5 by 8.5e-9 and 4e-8; but
#: in the closing regression case (|p| to 28 MPa in a 164 MPa table) the mid-length closure
#: before the stop is 0.050 with 7, 0.054 with 9 and 0.088 with 5. 7 displacements would
#: move Sigma by 1.5e-7 and the peak closure by 2e-4.
N_DISPLACEMENT, N_PRESSURE = 9, 7
#: Least pressure range of the table / estimated peak |p|; the table grows if the run
#: leaves it. 1: the estimate is a bound (measured peak / estimate 0.69-0.70 over omega*mu =
#: 10 pi ... 200 pi Pa at A/H = -0.0125); the quantised range is then 1 to 4 x the estimate.
#: 1.6 gave 1.6 to 6.4 x, where more section solves near closure fail and builds are slower.
PRESSURE_MARGIN = 1.0
MAX_TABLE_GROWTHS = 4
NEWTON_TOL = 1e-10
#: Table evaluations (every field at one v, p and p-derivative) kept for reuse.
RECENT_EVALUATIONS = 16
#: Sections in generalized plane strain (uniform axial strain per station, equal total axial
#: force along the tube) rather than plane strain (eps = 0 everywhere).
GENERALIZED_PLANE_STRAIN = True
NEWTON_MAX = 30
#: A step whose flow Newton fails is split in two, up to this many times (2^4 = 16 substeps):
#: near closure the exit conductance collapses within one step and the full step overshoots.
MAX_SUBSTEP_LEVELS = 4
#: Wall time (s) between checkpoints: a killed run repeats at most this much. A step takes
#: milliseconds, and writing a checkpoint each step was a tenth of a cached run.
CHECKPOINT_INTERVAL_S = 2.0


# --------------------------------------------------------------------------- sections
def section_key(scene: Scene) -> str:
    """What a cross-section depends on (JSON): :func:`orchestrator.models.section_cache.section_key`."""
    return json.dumps(section_cache.section_key(scene), sort_keys=True)


@dataclass(frozen=True)
class SectionState:
    """One converged section: its solid state and what the flow needs (per unit length)."""

    state: SolidState
    values: dict[str, float]


class CrossSectionModel:
    """The section of the cell under top displacement ``v``, cavity pressure ``p`` and axial
    strain ``eps`` (generalized plane strain; ``eps = 0``: plane strain).

    Parameters
    ----------
    scene : Scene
    meshes : SectionMeshes
    """

    def __init__(self, scene: Scene, meshes: SectionMeshes):
        import skfem
        from skfem.models.poisson import laplace

        self.scene, self.meshes = scene, meshes
        self.model = section_model(scene, meshes)
        edges = meshes.section_edges
        self.top_dofs = node_dofs(self.model.edge_nodes(edges("top")), [1])
        fixed = [
            node_dofs(self.model.edge_nodes(edges("bottom")), [1]),
            node_dofs(self.model.edge_nodes(edges("symmetry_x")), [0]),
            node_dofs(self.model.edge_nodes(edges("outer")), [0]),
            self.model.unused_dofs,
            [self.model.axial_dof],
            self.top_dofs,
        ]
        self.fixed = np.unique(np.concatenate(fixed))
        self._top_mask = np.isin(self.fixed, self.top_dofs)
        # generalized plane strain: the axial dof is eps (the model's reference length is 1 m)
        self._axial_of_fixed = (self.fixed == self.model.axial_dof).astype(float)
        self.back_dofs = np.array([self.model.axial_dof])
        # Tiny systems: SuperLU. Full Newton, and modified Newton for the table's small steps
        # along p: there the tangent of the grid's last point (from its axial response)
        # serves the next (a table in 0.87 x the time); from rest to the amplitude at once
        # (the pressure probe) modified Newton stalls where full Newton converges.
        options = NewtonOptions(follower_stiffness="full", max_cuts=4, linear_solver="scipy")
        self.solver = StaticSolver(self.model, self.fixed, options)
        self._table_solver = StaticSolver(self.model, self.fixed, dataclasses.replace(options, modified=True))
        self.wall = EdgeSet.from_edges(self.model, edges("interface"))

        # Cavity quads with plane-node ids -> local cavity numbering for scikit-fem.
        plane = meshes.plane
        quads = plane.quads[plane.region == CAVITY]
        cav_ids = np.unique(quads)
        local = np.full(len(plane.points), -1)
        local[cav_ids] = np.arange(len(cav_ids))
        self._cav_quads = local[quads]
        self._cav_points = plane.points[cav_ids]
        # solid node (face z = 0) of each cavity node on the wall
        solid_of_plane = np.full(len(plane.points), -1)
        solid_of_plane[meshes.plane_ids] = np.arange(len(meshes.plane_ids))
        on_wall = solid_of_plane[cav_ids] >= 0
        self._wall_cav = np.flatnonzero(on_wall)
        self._wall_solid = solid_of_plane[cav_ids[on_wall]]
        self._axis = int(np.argmin(np.linalg.norm(self._cav_points, axis=1)))  # x = y = 0
        # side-wall nodes (outer half of the wall in x) for the closure measure
        x = self._cav_points[self._wall_cav, 0]
        side = x > 0.5 * x.max()
        self._side_solid, self._side_x = self._wall_solid[side], x[side]
        # Harmonic extension of the wall displacement into the cavity (reference mesh), with
        # u_x = 0 on x = 0 and u_y = 0 on y = 0 (symmetry planes).
        mesh0 = skfem.MeshQuad(self._cav_points.T.copy(), self._cav_quads.T.copy())
        lap0 = laplace.assemble(skfem.Basis(mesh0, skfem.ElementQuad1())).tocsc()
        self._extension = []
        for c in range(2):
            on_plane = np.flatnonzero(np.isclose(self._cav_points[:, c], 0.0, atol=1e-12))
            free = np.setdiff1d(np.arange(len(cav_ids)), np.union1d(self._wall_cav, on_plane))
            lu = scipy.sparse.linalg.splu(lap0[free][:, free].tocsc())
            self._extension.append((free, lu, lap0[free][:, self._wall_cav]))
        self._duct = _DuctPoisson(self._cav_quads, len(cav_ids), self._wall_cav)

    def initial_state(self) -> SolidState:
        return SolidState.zeros(self.model.n_nodes)

    def solve(
        self,
        start: SolidState,
        v: float,
        p: float,
        start_p: float | None = None,
        eps: float = 0.0,
        previous: SolidState | None = None,
        small_step: bool = False,
    ) -> SectionState:
        """Equilibrium at top displacement ``v`` (m), cavity pressure ``p`` (Pa) and axial
        strain ``eps`` (1; 0 is plane strain), continued from ``start`` (in equilibrium with
        ``start_p``); Newton starts from the secant ``2 start - previous`` if ``previous``
        (the state one equal step before ``start`` on a grid line) is given; ``small_step``:
        modified Newton from the last tangent (:meth:`axial_derivatives` leaves one).

        Raises
        ------
        SolidFailed
            The solid's Newton did not converge (the message says how far it got).
        """
        values = np.where(self._top_mask, v, 0.0) + eps * self._axial_of_fixed
        loads = self._loads(p)
        guess = None
        if previous is not None:  # a third of the iterations (measured: 3 -> 2 per point)
            guess = 2.0 * start.u - previous.u
            guess.ravel()[self.fixed] = values
        solver = self._table_solver if small_step else self.solver
        state, info = solver.solve(
            start,
            values,
            loads,
            start_loads=self._loads(start_p if start_p is not None else 0.0),
            guess=guess,
        )
        if not info.converged:
            raise SolidFailed(f"section solve at v = {v:.4g} m, p = {p:.4g} Pa: {info.message}")
        return SectionState(state, self.observe(state, p))

    def axial_derivatives(self, sec: SectionState, p: float) -> dict[str, float]:
        """d/d eps of the :data:`AXIAL_FIELDS` at the equilibrium ``sec`` (eps = 0, pressure
        ``p``), from the values along its tangent response to the axial strain, ``u +-
        AXIAL_STEP du/d eps`` (one tangent and one factorization, no solve): central
        differences, but the closure's is forward. The closure is a maximum over the side
        wall's nodes, with a kink where that node changes (at v = 0 every node ties), and its
        forward slope is the one for stretching sections, as the nonlinear forward
        difference of table version 6 gave it."""
        du = AXIAL_STEP * self._table_solver.linear_response(sec.state, self._axial_of_fixed, self._loads(p))
        plus, minus = (
            self.observe(sec.state.replace(u=sec.state.u + s * du), p, AXIAL_FIELDS) for s in (1, -1)
        )
        d = {name: (plus[name] - minus[name]) / (2 * AXIAL_STEP) for name in AXIAL_FIELDS}
        d["closure"] = (plus["closure"] - sec.values["closure"]) / AXIAL_STEP
        return d

    def _loads(self, p: float) -> Loads:
        return Loads(pressures=(EdgePressure(self.wall, np.full(self.wall.n_facets, p)),))

    def observe(self, state: SolidState, p: float, names: tuple[str, ...] = FIELDS) -> dict[str, float]:
        """Per-unit-length section values (see :data:`FIELDS`): those of ``names`` (at least)."""
        reactions = nodal_reactions(self.model, state, self._loads(p))
        u = np.asarray(state.u)
        k, phi_center = self.duct(u[self._wall_solid, :2])
        values = {
            "area": self.wall.enclosed_volume(self.model.points + state.u, axis=0),
            "force": float(reactions[self.top_dofs].sum()),
            "axial_force": float(reactions[self.back_dofs].sum()),
            "conductance": k,
            "phi_center": phi_center,
            "closure": float(np.max(-u[self._side_solid, 0] / self._side_x)),
        }
        if not set(names) <= set(values):
            theta = jacobian_range(self.model, state)[MATRIX]
            values |= {
                "energy": strain_energy(self.model, state),
                "theta_min": theta["min_theta"],
                "theta_max": theta["max_theta"],
            }
        return values

    def duct(self, wall_displacement: np.ndarray) -> tuple[float, float]:
        """Conductance ``k = int phi dA`` (m^4) and ``phi`` on the axis (m^2) of the deformed cavity.

        ``wall_displacement``: (n_wall, 2) x, y displacements of the cavity wall nodes (m);
        interior nodes follow by harmonic extension.
        """
        disp = np.zeros_like(self._cav_points)
        disp[self._wall_cav] = wall_displacement
        for c, (free, lu, coupling) in enumerate(self._extension):
            disp[free, c] = lu.solve(-(coupling @ wall_displacement[:, c]))
        b, phi = self._duct.solve(self._cav_points + disp)
        return float(b @ phi), float(phi[self._axis])


class _DuctPoisson:
    """``-lap phi = 1`` in the cavity, ``phi = 0`` on its wall, on bilinear quads (scikit-fem's
    ``ElementQuad1`` shape functions and its order-3 quadrature) for given node positions:
    vectorised, with the sparsity fixed (a scikit-fem mesh and basis per call took 6 ms of a
    section solve's 20 on the coarse level).

    ``quads`` (M, 4) node ids, counter-clockwise; ``wall`` the nodes where phi = 0.
    """

    def __init__(self, quads: np.ndarray, n_nodes: int, wall: np.ndarray):
        import skfem
        from skfem.quadrature import get_quadrature

        element = skfem.ElementQuad1()
        X, self.w = get_quadrature(element.refdom, 3)
        shapes = [element.lbasis(X, a) for a in range(4)]
        self.N = np.stack([v for v, _ in shapes], axis=1)  # (g, a)
        self.dN = np.stack([g for _, g in shapes], axis=2).transpose(1, 2, 0)  # (g, a, k)
        self.quads, self.n_nodes = quads, n_nodes
        self.free = np.setdiff1d(np.arange(n_nodes), wall)
        index = np.full(n_nodes, -1)
        index[self.free] = np.arange(len(self.free))
        rows = np.broadcast_to(index[quads][:, :, None], (len(quads), 4, 4))
        cols = rows.transpose(0, 2, 1)
        self.keep = ((rows >= 0) & (cols >= 0)).ravel()
        self.rows, self.cols = rows.ravel()[self.keep], cols.ravel()[self.keep]

    def solve(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The load vector ``int N_a dA`` (n,) and phi (n,) on the mesh with node ``points`` (n, 2)."""
        J = points[self.quads].transpose(0, 2, 1)[:, None] @ self.dN  # (m, g, i, k): dx_i / dxi_k
        det = J[..., 0, 0] * J[..., 1, 1] - J[..., 0, 1] * J[..., 1, 0]
        inv = np.stack([J[..., 1, 1], -J[..., 0, 1], -J[..., 1, 0], J[..., 0, 0]], axis=-1)
        inv = inv.reshape(J.shape) / det[..., None, None]  # dxi_k / dx_i
        grad = self.dN @ inv  # (m, g, a, i)
        wd = self.w * det
        Ke = ((grad * wd[..., None, None]) @ grad.transpose(0, 1, 3, 2)).sum(axis=1)
        b = np.bincount(self.quads.ravel(), weights=(wd @ self.N).ravel(), minlength=self.n_nodes)
        n = len(self.free)
        A = scipy.sparse.csc_matrix((Ke.ravel()[self.keep], (self.rows, self.cols)), shape=(n, n))
        phi = np.zeros(self.n_nodes)
        phi[self.free] = scipy.sparse.linalg.splu(A, permc_spec="MMD_AT_PLUS_A").solve(b[self.free])
        return b, phi


# --------------------------------------------------------------------------- the table
@dataclass
class SectionTable:
    """Section values on a grid of top displacements ``v`` (m) x pressures ``p`` (Pa).

    ``values[name]`` has shape (len(v), len(p)), for every name in :data:`FIELDS` at zero
    axial strain and, as ``values["d_" + name]``, the derivative with respect to the axial
    strain of the :data:`AXIAL_FIELDS`. ``failed`` marks grid points whose section solve did
    not converge (their values are extrapolated; closure is set to 1).
    """

    v: np.ndarray
    p: np.ndarray
    values: dict[str, np.ndarray]
    failed: np.ndarray
    build_time_s: float = 0.0
    _recent: dict = field(default_factory=dict, repr=False)
    _at_v: tuple | None = field(default=None, repr=False)

    @classmethod
    def build(
        cls,
        section: CrossSectionModel,
        v_max: float,
        p_max: float,
        n_v: int | None = None,
        n_p: int | None = None,
    ) -> SectionTable:
        """Solve every grid point, continuing along v at p = 0 and from there along +-p
        (``n_v`` x ``n_p`` points; default :data:`N_DISPLACEMENT` x :data:`N_PRESSURE`)."""
        start = time.perf_counter()
        n_v, n_p = n_v or N_DISPLACEMENT, n_p or N_PRESSURE
        v = np.linspace(0.0, v_max, n_v)
        p = np.linspace(-p_max, p_max, n_p)
        mid = n_p // 2
        names = [*FIELDS, *(f"d_{name}" for name in AXIAL_FIELDS)]
        values = {name: np.full((n_v, n_p), np.nan) for name in names}
        failed = np.zeros((n_v, n_p), bool)
        base, base_before = section.initial_state(), None
        for i, vi in enumerate(v):
            try:
                at_rest_p = section.solve(base, vi, 0.0, previous=base_before)
                base, base_before = at_rest_p.state, (base if i > 0 else None)  # v[0] = 0: the start itself
            except SolidFailed as exc:  # e.g. the side walls touch: so do all larger |v|
                log.info("section table: %s", exc)
                failed[i:] = True
                break
            for order in (range(mid, n_p), range(mid - 1, -1, -1)):
                state, p_prev, before = base, 0.0, None
                for j in order:  # outward from p = 0; past a failure every point fails
                    try:
                        sec = (  # p[mid] = 0: the row's own solve
                            at_rest_p
                            if j == mid
                            else section.solve(state, vi, p[j], p_prev, previous=before, small_step=True)
                        )
                        derivatives = section.axial_derivatives(sec, p[j])
                    except SolidFailed as exc:
                        log.info("section table: %s", exc)
                        failed[i, list(order)[list(order).index(j) :]] = True
                        break
                    before = state if j != mid else None  # the step to p[mid] = 0 is none
                    state, p_prev = sec.state, p[j]
                    for name in FIELDS:
                        values[name][i, j] = sec.values[name]
                    for name in AXIAL_FIELDS:
                        values[f"d_{name}"][i, j] = derivatives[name]
        _fill_failed(values, failed)
        if v[-1] < v[0]:  # compression: store v ascending for the splines
            v, failed = v[::-1].copy(), failed[::-1].copy()
            values = {k: a[::-1].copy() for k, a in values.items()}
        return cls(v, p, values, failed, time.perf_counter() - start)

    @functools.cached_property
    def _surface(self) -> tuple[BSpline, np.ndarray, tuple[str, ...]]:
        """Every field's interpolating bicubic spline (FITPACK's ``RectBivariateSpline``) as
        one vector-valued spline in v whose values are the B-spline coefficients in p; the
        knots in p; the fields' order."""
        names = tuple(self.values)
        fits = [RectBivariateSpline(self.v, self.p, self.values[n], kx=3, ky=3) for n in names]
        tv, tp = fits[0].get_knots()
        shape = (len(tv) - 4, len(tp) - 4)
        coef = np.stack([f.get_coeffs().reshape(shape) for f in fits], axis=-1)  # (v, p, field)
        return BSpline.construct_fast(tv, coef.reshape(shape[0], -1), 3), tp, names

    def _in_p(self, v: float) -> BSpline:
        """Every field at top displacement ``v`` as one vector-valued cubic spline in p."""
        if self._at_v is None or self._at_v[0] != v:
            surface, tp, names = self._surface
            v_in = min(max(v, self.v[0]), self.v[-1])  # FITPACK clamps to the table, so do we
            coef = surface(v_in).reshape(len(tp) - 4, len(names))
            self._at_v = (v, BSpline.construct_fast(tp, coef, 3))
        return self._at_v[1]

    def __call__(self, name: str, v: float, p: np.ndarray, dp: int = 0) -> np.ndarray:
        """``name`` (or its ``dp``-th p-derivative) at top displacement ``v`` and pressures ``p``
        (both clamped to the table's range).

        Every field is evaluated at once and the last few evaluations are kept: a flow
        Newton iteration asks for a dozen fields at the same pressures, some several times.
        """
        p = np.asarray(p, float)
        key = (float(v), dp, p.tobytes())
        values = self._recent.get(key)
        if values is None:
            if len(self._recent) >= RECENT_EVALUATIONS:
                self._recent.clear()
            values = self._recent[key] = self._in_p(v)(np.clip(p, self.p[0], self.p[-1]), nu=dp)
            values.flags.writeable = False  # shared by every caller that hits the same key
        return values[..., self._column[name]]

    @functools.cached_property
    def _column(self) -> dict[str, int]:
        return {n: i for i, n in enumerate(self._surface[2])}

    def save(self, path: Path, key: str) -> None:
        tmp = path.with_name(path.name + ".tmp.npz")
        np.savez(
            tmp,
            v=self.v,
            p=self.p,
            failed=self.failed,
            key=key,
            build_time_s=self.build_time_s,
            **{f"value_{k}": a for k, a in self.values.items()},
        )
        os.replace(tmp, path)

    @classmethod
    def load(cls, path: Path, key: str) -> SectionTable | None:
        """The table stored at ``path`` if it was built for ``key``, else None."""
        try:
            with np.load(path) as d:
                if str(d["key"]) != key:
                    return None
                values = {k[len("value_") :]: d[k] for k in d.files if k.startswith("value_")}
                return cls(d["v"], d["p"], values, d["failed"], float(d["build_time_s"]))
        except (OSError, KeyError, ValueError):
            return None


def _fill_failed(values: dict[str, np.ndarray], failed: np.ndarray) -> None:
    """Give failed grid points finite values for the splines: linear extrapolation along p
    from the two nearest converged points of their row, and along v (build order) for rows
    with none; their closure is set to 1 (closed), so a run stops before it reaches them."""
    rows_ok = [i for i in range(len(failed)) if not failed[i].all()]
    for a in values.values():
        for i in range(len(failed)):
            ok = np.flatnonzero(~failed[i])
            if ok.size == 0:
                i0, i1 = rows_ok[-2:] if len(rows_ok) > 1 else (rows_ok[-1],) * 2
                slope = (a[i1] - a[i0]) / (i1 - i0) if i1 != i0 else 0.0
                a[i] = a[i1] + slope * (i - i1)
                continue
            for j in np.flatnonzero(failed[i]):
                j0, j1 = (ok[:2] if j < ok[0] else ok[-2:]) if ok.size > 1 else (ok[0], ok[0])
                slope = (a[i, j1] - a[i, j0]) / (j1 - j0) if j1 != j0 else 0.0
                a[i, j] = a[i, j0] + slope * (j - j0)
    values["closure"][failed] = 1.0
    values["d_closure"][failed] = 0.0


# --------------------------------------------------------------------------- the flow
@dataclass(frozen=True)
class Stations:
    """Finite-volume stations along the tube: nodes ``z`` (m), control-volume lengths (m)."""

    z: np.ndarray

    @property
    def h(self) -> np.ndarray:
        return np.diff(self.z)

    @property
    def lengths(self) -> np.ndarray:
        h = self.h
        return 0.5 * (np.concatenate([[0.0], h]) + np.concatenate([h, [0.0]]))


def axial_strains(
    table: SectionTable, lengths: np.ndarray, v: float, p: np.ndarray, derivatives: bool = False
):
    """Axial strain of each station (1), generalized plane strain along the tube.

    The cell's lateral faces carry no axial shear and the exit and z = 0 are held in z, so
    the total axial force of a cross-section, solid ``N`` plus fluid ``-p a``, is the same
    value ``T`` at every station, and ``sum(lengths * eps) = 0``. Both are linear in ``eps``
    here: ``N = N0 + N' eps``, ``a = a0 + a' eps``, so ``eps_i = (T - F_i) / S_i`` with
    ``F = N0 - p a0`` and ``S = N' - p a'``.

    With ``derivatives`` also returns ``c, g, S`` with ``d eps_i / d p_j = c_i delta_ij +
    g_j / S_i`` (a diagonal plus a rank-one matrix).
    """
    n0, dn = table("axial_force", v, p), table("d_axial_force", v, p)
    a0, da = table("area", v, p), table("d_area", v, p)
    S, F = dn - p * da, n0 - p * a0
    U, W = np.sum(lengths * F / S), np.sum(lengths / S)
    T = U / W
    eps = (T - F) / S
    if not derivatives:
        return eps
    dF = table("axial_force", v, p, 1) - a0 - p * table("area", v, p, 1)
    dS = table("d_axial_force", v, p, 1) - da - p * table("d_area", v, p, 1)
    dU = lengths * (dF * S - F * dS) / S**2
    dW = -lengths * dS / S**2
    g = (dU - T * dW) / W
    c = -(dF + eps * dS) / S
    return eps, c, g, S


def section_values(
    table: SectionTable, v: float, p: np.ndarray, eps: np.ndarray | None, name: str, dp: int = 0
) -> np.ndarray:
    """``name`` (or its ``dp``-th p-derivative at fixed ``eps``) at the stations' states;
    ``eps`` None: plane strain."""
    value = table(name, v, p, dp)
    if eps is None:
        return value
    if name in AXIAL_FIELDS:
        value = value + table(f"d_{name}", v, p, dp) * eps
    elif name == "energy" and dp == 0:  # dw/deps = N + p a', d2w/deps2 = N'
        value = (
            value
            + (table("axial_force", v, p) + p * table("d_area", v, p)) * eps
            + 0.5 * table("d_axial_force", v, p) * eps**2
        )
    return value


def flow_step(
    table: SectionTable,
    stations: Stations,
    v: float,
    area_old: np.ndarray,
    p_guess: np.ndarray,
    dt: float,
    mu: float,
    axial: bool = True,
    area_older: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray | None, int]:
    """Backward-Euler (or BDF2) step of ``d a/dt + dq/dz = 0`` for the nodal pressures (Pa).

    Finite volumes: ``r_i = L_i (a_i - a_i^n) / dt + q_i - q_(i-1)`` with the segment flows
    ``q_s = -(k_s + k_s+1) / (2 mu) (p_s+1 - p_s) / h_s``. Given ``area_older`` (the areas
    at t_n - dt), the rate is BDF2's ``(3 a_i - 4 a_i^n + a_i^(n-1)) / (2 dt)``. Nodes
    0..N-1 are unknown (node N, the exit, has p = 0). With ``axial`` the stations' axial strains follow from
    :func:`axial_strains` (else plane strain). Newton: the Jacobian is tridiagonal plus,
    through the axial strains, a rank-one term (Sherman-Morrison).
    Returns the pressures and axial strains (None: plane strain) of all nodes and the
    Newton iterations.

    Raises
    ------
    FluidFailed
        Newton did not converge.
    """
    h, L = stations.h, stations.lengths
    n = len(stations.z) - 1
    c0, history = rate_terms("bdf2", area_old, area_older)
    p = np.append(p_guess[:n], 0.0)
    scale = None
    for it in range(1, NEWTON_MAX + 1):
        eps, c, g, S = axial_strains(table, L, v, p, derivatives=True) if axial else (None, None, None, None)
        a = section_values(table, v, p, eps, "area")
        k = section_values(table, v, p, eps, "conductance")
        da = section_values(table, v, p, eps, "area", dp=1)
        dk = section_values(table, v, p, eps, "conductance", dp=1)
        kbar, grad = 0.5 * (k[:-1] + k[1:]), (p[1:] - p[:-1]) / h
        q = -kbar * grad / mu
        r = L[:n] * (c0 * a[:n] - history[:n]) / dt + q - np.concatenate([[0.0], q[:-1]])
        # dq_s/dp_s, dq_s/dp_s+1 and dq_s/dk_s = dq_s/dk_s+1
        ql, qr, qk = (
            (-0.5 * dk[:-1] * grad + kbar / h) / mu,
            (-0.5 * dk[1:] * grad - kbar / h) / mu,
            -0.5 * grad / mu,
        )
        band = np.zeros((3, n))  # tridiagonal dr_i/dp_j at fixed eps (upper, diagonal, lower)
        band[0, 1:], band[1], band[2, :-1] = (
            qr[:-1],
            c0 * L[:n] * da[:n] / dt + ql - np.r_[0.0, qr[:-1]],
            -ql[:-1],
        )
        if axial:
            # dr_i/deps_m (m = i-1, i, i+1; n x (n+1)) through a and k, times deps/dp
            ae, ke = table("d_area", v, p), table("d_conductance", v, p)
            e_diag = c0 * L[:n] * ae[:n] / dt + (qk - np.r_[0.0, qk[:-1]]) * ke[:n]
            e_up = qk * ke[1:]  # dr_i/deps_i+1, i = 0..n-1
            e_low = -qk[:-1] * ke[: n - 1]  # dr_i/deps_i-1, i = 1..n-1
            band[1] += e_diag * c[:n]
            band[0, 1:] += e_up[:-1] * c[1:n]
            band[2, :-1] += e_low * c[: n - 1]
            s = 1.0 / S
            u = e_diag * s[:n] + e_up * s[1:] + np.r_[0.0, e_low * s[: n - 1]]
            y = scipy.linalg.solve_banded((1, 1), band, np.column_stack([-r, u]))
            dp = y[:, 0] - y[:, 1] * (g[:n] @ y[:, 0]) / (1.0 + g[:n] @ y[:, 1])
        else:
            dp = scipy.linalg.solve_banded((1, 1), band, -r)
        p[:n] += dp
        scale = scale or max(np.abs(p).max(), 1e-30)
        if np.abs(dp).max() <= NEWTON_TOL * max(scale, np.abs(p).max()):
            return p, (axial_strains(table, L, v, p) if axial else None), it
    raise FluidFailed(
        f"lubrication Newton did not converge in {NEWTON_MAX} iterations "
        f"(last correction {np.abs(dp).max():.3g} Pa)"
    )


# --------------------------------------------------------------------------- the run
def check_slice_scene(scene: Scene) -> None:
    """Refuse what the slice model cannot represent (before any work)."""
    if scene.numerics.solid_dynamics != "quasi-static":
        raise SceneError(
            "numerics.solid_dynamics = 'dynamic' is not available with "
            "numerics.fidelity = 'slice' (the slice model is quasi-static); use "
            "numerics.fidelity = '3d' or 'auto'"
        )


def section_probe(scene: Scene, section: CrossSectionModel, v_max: float) -> dict[str, float]:
    """What the pressure estimate needs of the section (mu-independent, so cached with the
    tables): the dry area loss at ``v_max`` (m^2/m), the area's pressure compliance there
    (m^2/m/Pa) and the smaller conductance of the rest and the compressed cavity (m^4)."""
    s0 = section.solve(section.initial_state(), 0.0, 0.0)
    # in two steps: in one, Newton at A/H = -0.0125 took 2.3 x as long (line search and a cut)
    s1 = section.solve(section.solve(s0.state, 0.5 * v_max, 0.0).state, v_max, 0.0)
    dp_probe = 1e-3 * scene.matrix.G
    s2 = section.solve(s1.state, v_max, dp_probe, 0.0)
    return {
        "loss": s0.values["area"] - s1.values["area"],
        "compliance": (s2.values["area"] - s1.values["area"]) / dp_probe,
        "conductance": min(s0.values["conductance"], s1.values["conductance"]),
    }


def estimate_peak_pressure(scene: Scene, section: Callable[[], CrossSectionModel], v_max: float) -> float:
    """A bound on the centre pressure (Pa) for sizing the table.

    The smaller of the rigid-section lubrication pressure for the dry cavity's largest
    area-loss rate, mu q L^2 / (2 k), and the pressure that keeps the cavity at its rest
    area at full compression (the fluid cannot leave at all). The section's part comes
    from :func:`section_probe`, through the table cache; ``section`` gives the section
    model when the probe must be computed (building one costs more than a cached run).
    """
    key = section_cache.record_key("probe", scene, v_max=v_max)
    probe = section_cache.cached_json(key, lambda: section_probe(scene, section(), v_max))
    loss, compliance, k = probe["loss"], probe["compliance"], probe["conductance"]
    omega, L = scene.loading.omega, scene.geometry.tube_half_length
    rate = loss / abs(v_max) * 0.5 * abs(scene.amplitude) * omega  # max |da/dt|
    p_lub = scene.fluid.mu * rate * L**2 / (2.0 * k)
    p_lock = loss / compliance if compliance > 0 else math.inf
    return float(min(p_lub, p_lock))


def first_table_level(scene: Scene, section: Callable[[], CrossSectionModel]) -> int:
    """The pressure level (:func:`~orchestrator.models.section_cache.p_level`) of the first
    table a slice run of ``scene`` uses: the level its estimated peak pressure needs."""
    need = PRESSURE_MARGIN * max(
        estimate_peak_pressure(scene, section, scene.amplitude), 1e-6 * scene.matrix.G
    )
    return section_cache.p_level(scene, need)


def table_key(scene: Scene, level: int) -> str:
    """The cache key of ``scene``'s section table at pressure level ``level``."""
    return section_cache.table_key(scene, level, TABLE_VERSION, (N_DISPLACEMENT, N_PRESSURE))


def first_table_key(scene: Scene) -> str:
    """The cache key of the first section table a slice run of ``scene`` uses; the pressure
    probe behind it is cached (computed here if missing: four section solves)."""
    return table_key(
        scene,
        first_table_level(
            scene, lambda: CrossSectionModel(scene, build_section_meshes(scene.geometry, scene.numerics.mesh))
        ),
    )


class SliceRun:
    """One slice-model run in directory ``out`` (created, or resumed); a
    :class:`~orchestrator.models.driver.Stepper` for the run driver."""

    model = "slice"
    logs = None

    def __init__(self, scene: Scene, out: str | Path, resume: bool = False):
        check_slice_scene(scene)
        self.scene = scene
        # The slice model neglects inertia and 3D end effects: say so where the groups do.
        choice = choose_fidelity(scene)
        self.warnings = [f"outside the slice model's range: {r}" for r in choice.reasons[:3] if ">" in r]
        for w in self.warnings:
            log.warning("%s", w)
        self.out = Path(out)
        self.timers = Timers()
        self.meshes = build_section_meshes(scene.geometry, scene.numerics.mesh)
        self.stations = Stations(self.meshes.z)
        resuming = prepare_run_dir(scene, self.out, resume)
        self.history = History(self.out / HISTORY_FILE, RUN_COLUMNS, resume=resuming)
        self.level, self.table = self._first_table()
        if resuming:
            arrays, meta = load_checkpoint(self.out, self.model)
            self.step, self.p, self.eps = int(meta["step"]), arrays["p"], arrays["eps"]
            self.previous = (arrays["p_previous"], arrays["eps_previous"]) if self.step > 0 else None
            self.exit_flow, self.fluid_work = float(meta["exit_flow"]), float(meta["fluid_work"])
            self.closure_max = dict(meta["closure_max"])
            self.timers.total += float(meta["wall_time_s"])
            self.history.truncate(self.step + 1)
            self._checkpointed = time.perf_counter()
            log.info("resuming %s at step %d", self.out, self.step)
        else:
            self.step, self.fluid_work = 0, 0.0
            self.p = np.zeros(len(self.stations.z))
            self.eps = np.zeros(len(self.stations.z))
            self.previous = None
            self.exit_flow = 0.0
            self.closure_max: dict = {}
            self._record(0, 0.0)
            self._save_checkpoint()

    # ------------------------------------------------------------------ table
    @functools.cached_property
    def section(self) -> CrossSectionModel:
        """The section model, built only when a table or the pressure probe is not cached."""
        return CrossSectionModel(self.scene, self.meshes)

    def _key(self, level: int) -> str:
        return table_key(self.scene, level)

    def _first_table(self) -> tuple[int, SectionTable]:
        """The pressure level the estimated peak needs, and its table; a resumed run goes
        on with the table in its directory when that is the same or a higher level (it had
        grown), so that it repeats what the straight run computes."""
        level = self.estimated_level = first_table_level(self.scene, lambda: self.section)
        own = self.out / SLICE_TABLE_FILE
        for grown in range(level, level + MAX_TABLE_GROWTHS + 1):
            table = SectionTable.load(own, self._key(grown))
            if table is not None:
                return grown, table
        return level, self._table(level, initial=True)

    def _table(self, level: int, initial: bool = False) -> SectionTable:
        """The table of pressure level ``level`` from the shared cache (built if missing),
        copied into the run directory (a resumed run reads it there); ``initial``: before
        the first step (a table grown within a step counts in that step's time)."""
        key = self._key(level)
        t0 = time.perf_counter()
        table, built = section_cache.cached_table(
            key,
            lambda: SectionTable.build(
                self.section, section_cache.v_range(self.scene), section_cache.p_range(self.scene, level)
            ),
        )
        elapsed = time.perf_counter() - t0
        self.timers.solid += elapsed
        if initial:
            self.timers.total += elapsed
        table.save(self.out / SLICE_TABLE_FILE, key)
        log.info(
            "section table %d x %d, |v| <= %.4g m, |p| <= %.4g Pa: %s in %.2f s (%d failed points)",
            len(table.v),
            len(table.p),
            abs(section_cache.v_range(self.scene)),
            table.p[-1],
            "built" if built else "from the cache",
            table.build_time_s if built else elapsed,
            table.failed.sum(),
        )
        return table

    # ------------------------------------------------------------------ steps
    def _areas_before(self, t0: float, dt: float, previous) -> np.ndarray | None:
        """The stations' areas at ``t0 - dt`` for BDF2 (None: backward Euler)."""
        if previous is None or self.scene.numerics.time_scheme != "bdf2":
            return None
        return section_values(self.table, self.scene.top_displacement(t0 - dt), *previous, "area")

    def _flow(self, t0: float, dt: float, p: np.ndarray, eps: np.ndarray, level: int = 0, previous=None):
        """Pressures and axial strains at ``t0 + dt`` from ``(p, eps)`` at ``t0`` (and, for
        BDF2, ``previous`` = ``(p, eps)`` at ``t0 - dt``), and the Newton iterations; a step
        whose Newton fails is done as two half steps of backward Euler (up to
        :data:`MAX_SUBSTEP_LEVELS` times). The side-wall closure is checked on every
        (sub)step before its state is used."""
        scene = self.scene
        v0, v1 = scene.top_displacement(t0), scene.top_displacement(t0 + dt)
        try:
            for grow in range(MAX_TABLE_GROWTHS + 1):
                area_old = section_values(self.table, v0, p, eps, "area")
                p1, eps1, its = flow_step(
                    self.table,
                    self.stations,
                    v1,
                    area_old,
                    p,
                    dt,
                    scene.fluid.mu,
                    axial=GENERALIZED_PLANE_STRAIN,
                    area_older=self._areas_before(t0, dt, previous),
                )
                if np.abs(p1).max() <= self.table.p[-1]:
                    break
                if grow == MAX_TABLE_GROWTHS:
                    raise FluidFailed(
                        f"pressure {np.abs(p1).max():.4g} Pa leaves the section table "
                        f"(|p| <= {self.table.p[-1]:.4g} Pa) after "
                        f"{MAX_TABLE_GROWTHS} enlargements"
                    )
                log.info(
                    "step %d: |p| = %.4g Pa leaves the section table; enlarging it",
                    self.step + 1,
                    np.abs(p1).max(),
                )
                self.level += 1
                self.table = self._table(self.level)
        except FluidFailed as exc:
            if level == MAX_SUBSTEP_LEVELS:
                raise FluidFailed(f"{exc} (also in steps of dt / {2**level})") from exc
            log.info("step %d: %s; splitting the step", self.step + 1, exc)
            p_half, eps_half, its_a = self._flow(t0, dt / 2, p, eps, level + 1)
            p1, eps1, its_b = self._flow(t0 + dt / 2, dt / 2, p_half, eps_half, level + 1)
            return p1, eps1, its_a + its_b
        eps1 = eps1 if eps1 is not None else np.zeros_like(p1)
        self._check_closure(
            section_values(self.table, v0, p, eps, "closure"),
            section_values(self.table, v1, p1, eps1, "closure"),
            t0,
            dt,
        )
        return p1, eps1, its

    def advance(self) -> dict:
        """One time step: the flow (closure checked), the new state committed and recorded;
        checkpointed when it is the last or :data:`CHECKPOINT_INTERVAL_S` have passed."""
        start = time.perf_counter()
        scene, dt = self.scene, self.scene.time_step
        t0 = self.step * dt
        v0, v1 = scene.top_displacement(t0), scene.top_displacement(t0 + dt)
        p, eps, its = self._flow(t0, dt, self.p, self.eps, previous=self.previous)
        # after _flow: a step may have enlarged the table
        area_old = section_values(self.table, v0, self.p, self.eps, "area")
        area_new = section_values(self.table, v1, p, eps, "area")
        c0, history = rate_terms(
            scene.numerics.time_scheme, area_old, self._areas_before(t0, dt, self.previous)
        )
        L = self.stations.lengths
        self.fluid_work -= float(np.sum(L * 0.5 * (self.p + p) * (area_new - area_old)))
        self.exit_flow = -float(np.sum(L * (c0 * area_new - history))) / dt
        self.previous, self.p, self.eps = (self.p, self.eps), p, eps
        self.step += 1
        elapsed = time.perf_counter() - start
        self.timers.fluid += elapsed
        row = self._record(its, elapsed)
        if self.step == scene.n_steps or time.perf_counter() - self._checkpointed >= CHECKPOINT_INTERVAL_S:
            self._save_checkpoint()
        return row

    def _record(self, its: int, wall_time: float) -> dict:
        scene, table = self.scene, self.table
        t = self.step * scene.time_step
        v = scene.top_displacement(t)
        L, p, z = self.stations.lengths, self.p, self.stations.z
        val = {name: section_values(table, v, p, self.eps, name) for name in FIELDS}
        g = scene.geometry
        q_exit = self.exit_flow
        closure = val["closure"]
        worst = int(np.argmax(closure))
        track_closure(self.closure_max, closure[worst], self.step, scene.loading.omega * t, z=z[worst])
        row = {
            "step": self.step,
            "t": t,
            "omega_t": scene.loading.omega * t,
            "top_displacement": v,
            "strain": v / (0.5 * g.cell_height),
            "stress_avg": float(np.sum(L * val["force"])) / (0.5 * g.cell_width * g.tube_half_length),
            "p_center": float(p[0]),
            # axial velocity on the axis of the exit section: u = q phi(0, 0) / k
            "v_exit": q_exit * float(val["phi_center"][-1] / val["conductance"][-1]),
            "exit_flow_rate": q_exit,
            "cavity_volume": float(np.sum(L * val["area"])),
            "fluid_work": self.fluid_work,
            "closure_mid": float(np.interp(0.5 * g.tube_half_length, z, closure)),
            "closure_exit": float(closure[-1]),
            "strain_energy": float(np.sum(L * val["energy"])),
            "j_min_matrix": float(val["theta_min"].min()),
            "j_max_matrix": float(val["theta_max"].max()),
            "newton_iterations": 0,
            "coupling_iterations": its,
            "coupling_residual": 0.0,
            "wall_time_s": wall_time,
        }
        self.history.append(row, sync=False)  # synced with each checkpoint
        return row

    def _save_checkpoint(self) -> None:
        self._checkpointed = time.perf_counter()
        self.history.sync()  # the checkpoint's rows are on disk before it
        save_checkpoint(
            self.out,
            self.model,
            {
                "p": self.p,
                "eps": self.eps,
                "p_previous": (self.previous or (self.p, self.eps))[0],
                "eps_previous": (self.previous or (self.p, self.eps))[1],
            },
            {
                "step": self.step,
                "exit_flow": self.exit_flow,
                "fluid_work": self.fluid_work,
                "closure_max": self.closure_max,
                "wall_time_s": self.timers.total,
            },
        )

    def _check_closure(self, before: np.ndarray, after: np.ndarray, t0: float, dt: float) -> None:
        """Stop before a (sub)step in which a side wall reaches :data:`CLOSURE_LIMIT`; the
        phase and station of the crossing are interpolated linearly within it."""
        if not (after >= CLOSURE_LIMIT).any():
            return
        crossing = (after >= CLOSURE_LIMIT) & (before < CLOSURE_LIMIT)
        theta = np.ones_like(after)
        theta[crossing] = (CLOSURE_LIMIT - before[crossing]) / (after[crossing] - before[crossing])
        theta[before >= CLOSURE_LIMIT] = 0.0
        worst = int(np.argmin(theta))
        omega_t = self.scene.loading.omega * (t0 + theta[worst] * dt)
        z = float(self.stations.z[worst])
        raise CavityClosed(
            f"cavity side walls reach {100 * CLOSURE_LIMIT:.0f} % closure at "
            f"z = {1e3 * z:.3g} mm, omega t = {omega_t:.3f} rad (in step {self.step + 1}); "
            f"contact is not modelled. The {self.step + 1} states before are kept",
            {
                "closure": CLOSURE_LIMIT,
                "step": self.step + 1,
                "omega_t": omega_t,
                "z": z,
                "stage": "within step",
            },
        )

    @property
    def flow_scheme(self) -> str:
        # the lubrication flow's continuity is discretised in the scene's scheme
        return self.scene.numerics.time_scheme

    def summary_extra(self) -> dict:
        t = self.table
        extra: dict = {
            "slice": {
                "stations": len(self.stations.z),
                "table_shape": list(t.failed.shape),
                "table_pressure_range": [float(t.p[0]), float(t.p[-1])],
                "table_failed_points": int(t.failed.sum()),
                # levels above the estimate's: the run's pressure left its first table
                "table_enlargements": self.level - self.estimated_level,
                "table_build_time_s": t.build_time_s,
                "section_solid_hexes": len(self.meshes.solid.hexes),
                "section_cavity_quads": int((self.meshes.plane.region == CAVITY).sum()),
            }
        }
        if self.warnings:
            extra["warnings"] = self.warnings
        return extra

    def run(self, progress: bool = True, plot: bool = True) -> RunResult:
        """Run to the scene's last step (see :func:`orchestrator.models.driver.run_steps`)."""
        return run_steps(self, progress, plot)


def run_slice(
    scene: Scene, out: str | Path, resume: bool = False, progress: bool = True, plot: bool = True
) -> RunResult:
    """Run (or resume) the slice model of ``scene`` in ``out`` (``plot``: the loop's PNG)."""
    return SliceRun(scene, out, resume).run(progress, plot)
