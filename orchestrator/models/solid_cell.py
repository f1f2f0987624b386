"""The solid side of one cell: materials, boundary conditions, solves and observables.

Boundary conditions of the modelled quarter (reference study):

- top ``y = H/2``: ``u_y = v(t)`` (prescribed);
- ``y = 0``: ``u_y = 0``; ``x = 0``: ``u_x = 0``; outer ``x = W/2``: ``u_x = 0``;
- ``z = 0`` and the exit ``z = L_T``: ``u_z = 0``.

Used by the dry cell (no fluid) and by the coupled run (interface forces from the fluid).

Side-wall closure
-----------------
The modelled quarter has the symmetry plane ``x = 0`` between the two side walls of the
cavity, so the gap between opposite side walls at a wall point is twice its distance to
that plane. The closure of a side-wall node with initial position ``x0`` is
``1 - (x0 + u_x) / x0 = -u_x / x0``: 0 for the undeformed gap, 1 when the walls touch (at
that node's current y and z; the mirror image of a node lies at the same y and z). On
the bilinear wall facets the distance to ``x = 0`` is smallest at a node, so the largest
nodal closure is the closure of the discrete wall. The side wall is the cavity wall from
``y = 0`` to the split point (``CrossSection.side``); the end (``x`` down to 0 at the top)
does not close against anything.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from orchestrator.coupling.participants import FluidLoads, SolidFailed, SolidStep
from orchestrator.problem.mesh import MATRIX, TUBE, CellMeshes, SectionMeshes, SolidMesh
from orchestrator.problem.scene import Scene
from solid import (
    DynamicOptions,
    DynamicSolver,
    FacetSet,
    Loads,
    NeoHookean,
    NewtonOptions,
    SaintVenantKirchhoff,
    SectionModel,
    SolidModel,
    SolidState,
    SolveInfo,
    StaticSolver,
    enclosed_volume,
    jacobian_range,
    node_dofs,
    reaction_force,
    strain_energy,
)
from solid.discretisation import FACE_NODE_COORDINATES

#: (facet set, displacement component) pairs held at zero.
ZERO_DISPLACEMENT = (("bottom", 1), ("symmetry_x", 0), ("outer", 0), ("symmetry_z", 2), ("exit", 2))

#: A coupled solid's Newton tolerance (``NewtonOptions.rtol``, on the force residual) as a
#: share of the coupling tolerance (a relative change of the interface displacement). Measured
#: on the default scene, coarse, over its first four steps: at rtol 1e-6 every solve's
#: interface displacement is within 6e-7 (relative) of a solve to 1e-11, 1/160 of what the
#: default coupling tolerance 1e-4 accepts; at 1e-8 (the dry cell's) within 2.4e-9.
SOLID_TOLERANCE_SHARE = 1e-2


def materials(scene: Scene) -> list:
    """Materials indexed by region id (``MATRIX``, ``TUBE``)."""
    mats: list = [None, None]
    mats[MATRIX] = NeoHookean(G=scene.matrix.G, nu=scene.matrix.nu, rho=scene.matrix.rho)
    mats[TUBE] = SaintVenantKirchhoff(E=scene.tube.E, nu=scene.tube.nu, rho=scene.tube.rho)
    return mats


def elements(scene: Scene) -> list[str]:
    """Element families indexed by region id, as :func:`materials`."""
    fams = [""] * 2
    fams[MATRIX] = scene.numerics.matrix_element
    fams[TUBE] = scene.numerics.tube_element
    return fams


def solid_model(scene: Scene, mesh: SolidMesh) -> SolidModel:
    """The solid model of a cell's (or a section's) mesh with the scene's materials and elements."""
    return SolidModel(mesh.points, mesh.hexes, mesh.region, materials(scene), element=elements(scene))


def section_model(scene: Scene, meshes: SectionMeshes) -> SectionModel:
    """The slice model's cross-section in generalized plane strain: the section (face z = 0)
    of its one-layer mesh, with the scene's materials and the elements' section."""
    points = meshes.solid.points[: len(meshes.plane_ids), :2]
    return SectionModel(
        points,
        meshes.section_quads,
        meshes.solid.region,
        materials(scene),
        element=elements(scene),
    )


def _side_wall_probe(meshes: CellMeshes, z_target: float) -> int:
    """Interface node on the cavity side wall at half wall height (y = 0), nearest z_target."""
    pts = meshes.solid.points
    iface = meshes.solid_interface_nodes
    on_plane = iface[np.isclose(pts[iface, 1], 0.0, atol=1e-12)]
    # At y = 0 the interface runs only along the side wall: its largest x is the wall.
    x_wall = pts[on_plane, 0].max()
    wall = on_plane[np.isclose(pts[on_plane, 0], x_wall, rtol=1e-9)]
    return int(wall[np.argmin(np.abs(pts[wall, 2] - z_target))])


def side_wall_nodes(meshes: CellMeshes) -> NDArray[np.int64]:
    """Positions in ``meshes.solid_interface_nodes`` of the nodes on the cavity side walls.

    Every interface node from ``y = 0`` up to the side piece's split point (every z),
    including the split point itself (for square-ended shapes the corner ``(a, h)``),
    excluding the cavity end.
    """
    pts = meshes.solid.points[meshes.solid_interface_nodes]
    ((x_split, y_split),) = meshes.section.side(np.array([1.0]))[0]
    tol = 1e-9 * max(meshes.section.cavity_half_height, meshes.section.half_gap)
    below = pts[:, 1] < y_split - tol
    at_split = (np.abs(pts[:, 1] - y_split) <= tol) & (pts[:, 0] >= x_split - tol)
    side = np.flatnonzero(below | at_split)
    if side.size == 0 or np.any(pts[side, 0] <= tol):
        raise RuntimeError(
            "side_wall_nodes: no side-wall nodes with x > 0 found; "
            "the mesh does not have the expected topology"
        )
    return side


@dataclass(frozen=True)
class Closure:
    """The worst side-wall closure of one interface displacement.

    Attributes
    ----------
    value : float
        Largest closure ``-u_x / x0`` over the side-wall nodes (1; 0 open, 1 touching,
        > 1 the wall has crossed the symmetry plane).
    node : int
        Position of the worst node in the solid interface node list.
    x, y, z : float
        Initial coordinates of the worst node (m).
    """

    value: float
    node: int
    x: float
    y: float
    z: float

    def where(self, tube_half_length: float) -> str:
        """Where the worst node is, in words: the exit, the tube centre, or a z (mm)."""
        tol = 1e-6 * tube_half_length
        if abs(self.z - tube_half_length) <= tol:
            at = "at the exit"
        elif abs(self.z) <= tol:
            at = "at the tube centre"
        else:
            at = f"at {100 * self.z / tube_half_length:.0f} % of the half length"
        return f"{at} (z = {1e3 * self.z:.3g} mm, y = {1e3 * self.y:.3g} mm)"


@dataclass
class SolidCell:
    """Solid model of one cell with its boundary conditions and observables.

    Parameters
    ----------
    scene : the scene (materials, loading, numerics).
    meshes : the cell's meshes (only the solid one is used here).
    newton : Newton options for the solid solves.
    """

    scene: Scene
    meshes: CellMeshes
    newton: NewtonOptions = NewtonOptions(modified=True)

    def __post_init__(self):
        mesh = self.meshes.solid
        self.model = solid_model(self.scene, mesh)
        fixed = [node_dofs(self.model.face_nodes(mesh.facets[name]), [c]) for name, c in ZERO_DISPLACEMENT]
        self.top_dofs = node_dofs(self.model.face_nodes(mesh.facets["top"]), [1])
        self.fixed_dofs = np.unique(np.concatenate(fixed + [self.top_dofs]))
        self._top_mask = np.isin(self.fixed_dofs, self.top_dofs)
        if self.scene.numerics.solid_dynamics == "dynamic":
            self.solver = DynamicSolver(self.model, self.fixed_dofs, self.newton, DynamicOptions())
        else:
            self.solver = StaticSolver(self.model, self.fixed_dofs, self.newton)
        self.interface = FacetSet.from_quads(self.model, mesh.facets["interface"])
        g = self.scene.geometry
        self.top_area = 0.5 * g.cell_width * g.tube_half_length
        self.probe_mid = _side_wall_probe(self.meshes, 0.5 * g.tube_half_length)
        self.probe_exit = _side_wall_probe(self.meshes, g.tube_half_length)
        self.side_wall = side_wall_nodes(self.meshes)
        self._side_x0 = mesh.points[self.meshes.solid_interface_nodes[self.side_wall]]
        self.cavity_volume0 = self.cavity_volume(self.initial_state())

    def initial_state(self) -> SolidState:
        return SolidState.zeros(self.model.n_nodes)

    def fixed_values(self, t: float) -> np.ndarray:
        """Values of the prescribed dofs at time ``t`` (m)."""
        values = np.zeros(len(self.fixed_dofs))
        values[self._top_mask] = self.scene.top_displacement(t)
        return values

    def solve(
        self,
        state: SolidState,
        t: float,
        loads: Loads | None = None,
        start_loads: Loads | None = None,
        guess: np.ndarray | None = None,
    ) -> tuple[SolidState, SolveInfo]:
        """Advance from ``state`` to time ``t`` under ``loads``; Newton starts from ``guess``
        (m, (n_nodes, 3); its prescribed dofs are set to their values at ``t``) if given.

        Raises
        ------
        SolidFailed
            If Newton does not converge (the message says where and how far it got).
        """
        values = self.fixed_values(t)
        if guess is not None:
            guess = np.array(guess, dtype=np.float64).ravel()
            guess[self.fixed_dofs] = values
        if isinstance(self.solver, DynamicSolver):
            new, info = self.solver.step(
                state, t - state.t, values, loads, start_loads=start_loads, guess=guess
            )
            new = new.replace(t=t)
        else:
            # A factorization is reused within a step only: a resumed run repeats the solves.
            new, info = self.solver.solve(
                state,
                values,
                loads,
                start_loads=start_loads,
                t=t,
                factor_tag=("step", state.t),
                guess=guess,
            )
        if not info.converged:
            raise SolidFailed(f"solid Newton failed at t = {t:.6g} s: {info.message}")
        return new, info

    # ------------------------------------------------------------------ observables
    def side_wall_closure(self, u_interface: np.ndarray) -> Closure:
        """Worst side-wall closure of an interface displacement (see the module docstring).

        Parameters
        ----------
        u_interface : (n, 3) or (3 n,) array
            Displacement (m) of the interface nodes, in ``meshes.solid_interface_nodes``
            order (the coupling iterate ``x`` or ``state.u[interface nodes]``).
        """
        u = np.asarray(u_interface, dtype=float).reshape(-1, 3)[self.side_wall]
        closure = -u[:, 0] / self._side_x0[:, 0]
        if not np.all(np.isfinite(closure)):
            return Closure(float("inf"), -1, float("nan"), float("nan"), float("nan"))
        k = int(np.argmax(closure))
        x, y, z = self._side_x0[k]
        return Closure(float(closure[k]), int(self.side_wall[k]), float(x), float(y), float(z))

    def cavity_volume(self, state: SolidState) -> float:
        """Cavity volume of the modelled quarter (m^3)."""
        return enclosed_volume(self.model, state, self.interface, axis=0)

    def observe(self, state: SolidState, loads: Loads | None = None) -> dict[str, float]:
        """History fields of a converged state (SI; see orchestrator.outputs.history.COLUMNS)."""
        g = self.scene.geometry
        v = self.scene.top_displacement(state.t)
        mass = getattr(self.solver, "mass", None)
        force = reaction_force(self.model, state, self.top_dofs, loads, mass)
        j = jacobian_range(self.model, state)[MATRIX]
        pts = self.model.points
        closure = {
            name: -state.u[node, 0] / pts[node, 0]
            for name, node in (("closure_mid", self.probe_mid), ("closure_exit", self.probe_exit))
        }
        return {
            "t": state.t,
            "omega_t": self.scene.loading.omega * state.t,
            "top_displacement": v,
            "strain": v / (0.5 * g.cell_height),
            "stress_avg": force / self.top_area,
            "cavity_volume": self.cavity_volume(state),
            "strain_energy": strain_energy(self.model, state),
            "j_min_matrix": j["min_theta"],
            "j_max_matrix": j["max_theta"],
            **closure,
        }


def _wall_face_shares(cell: SolidCell) -> tuple[NDArray[np.int64], NDArray[np.float64]]:
    """Nodes (K, nf) of the solid face under each of the fluid's wall faces and the share of
    the fluid face's force each takes (K, nf): ``int N_a dA / A`` over the part of the solid
    face the fluid face covers (all of it, or half with solid hexes over two layers)."""
    meshes, facets = cell.meshes, cell.interface
    parent = meshes.wall_face_map
    nodes = facets.nodes[parent]  # (K, nf)
    nf = nodes.shape[1]
    quads = meshes.wall_quads
    at = nodes[:, None, :] == quads[:, :, None]  # (K, 4 corners, nf)
    if not np.all(at.sum(axis=2) == 1):
        raise RuntimeError("a fluid wall face's corner is not a node of the solid face under it")
    corners = FACE_NODE_COORDINATES[:nf][np.argmax(at, axis=2)]  # (K, 4, 2)
    return nodes, facets.part_shares(cell.model.points, parent, corners)


class CellSolid:
    """The solid participant of a coupled run (:class:`~orchestrator.coupling.participants.SolidParticipant`):
    a :class:`SolidCell` with its accepted state and the forces that state was solved under.

    Interface arrays are (n, 3) in ``meshes.solid_interface_nodes`` order (the fluid's wall
    points, solid nodes all). The fluid's force on each of its wall faces is spread over the
    nodes of the solid face under it with the element's own shape functions,
    ``f_a = F int N_a dA / A`` over the part of the solid face the fluid face covers (for a
    trilinear face, its four corners): the resultant is the fluid's exactly, and so is the
    moment of its traction, uniform on each fluid face. Without face forces, the nodal
    forces are applied at the interface nodes as they come.
    """

    def __init__(self, cell: SolidCell):
        self.cell = cell
        self.mesh = cell.meshes.solid
        self.nodes = cell.meshes.solid_interface_nodes
        self.state = cell.initial_state()
        self.forces = np.zeros((cell.model.n_nodes, 3))  #: nodal forces of the accepted state, N
        self._face_nodes, self._shares = _wall_face_shares(cell)
        self._trial: tuple[SolidState, np.ndarray] | None = None

    def nodal_forces(self, loads: FluidLoads) -> np.ndarray:
        """The fluid's loads as nodal forces on every solid node (n_nodes, 3), N."""
        forces = np.zeros((self.cell.model.n_nodes, 3))
        if loads.face_forces is None:
            forces[self.nodes] = loads.forces
        else:
            f = self._shares[:, :, None] * np.asarray(loads.face_forces)[:, None, :]
            np.add.at(forces, self._face_nodes, f)
        return forces

    @classmethod
    def create(cls, scene: Scene, meshes: CellMeshes) -> CellSolid:
        """The coupled run's solid: its Newton solves to ``SOLID_TOLERANCE_SHARE`` x the
        coupling tolerance, tighter than the coupling needs and no tighter."""
        rtol = SOLID_TOLERANCE_SHARE * scene.coupling.tolerance
        return cls(SolidCell(scene, meshes, NewtonOptions(modified=True, rtol=rtol)))

    @staticmethod
    def _loads(forces: np.ndarray) -> Loads:
        return Loads(nodal_forces=forces) if np.any(forces) else Loads()

    def step(self, t_next: float, loads: FluidLoads) -> SolidStep:
        forces = self.nodal_forces(loads)
        # Newton starts from the step's previous coupling iterate (its top already at t_next,
        # its loads close) or, in a step's first iteration, from the state extrapolated in
        # time: either is much closer than the step's start, and the path to the prescribed
        # top costs a second tangent.
        trial = self._trial[0] if self._trial is not None else None
        if trial is not None and trial.t == t_next:
            guess = trial.u
        else:
            guess = self._extrapolated(t_next)
        state, info = self.cell.solve(
            self.state, t_next, self._loads(forces), start_loads=self._loads(self.forces), guess=guess
        )
        self._trial = (state, forces)
        return SolidStep(np.asarray(state.u[self.nodes]), info.total_iterations)

    def _extrapolated(self, t_next: float) -> np.ndarray | None:
        """The accepted state extrapolated in time (m), scaled so that the top reaches its
        value at ``t_next``, or None without a usable top velocity. From the third step on
        quadratic, ``u + dt v + c dt^2 a``: c = 1 for a quasi-static state, whose v and a are
        backward differences (the parabola through the last three states), 1/2 for a
        dynamic one (Taylor); linear before. From the state alone, so a resumed run makes
        the same guess."""
        s, cell = self.state, self.cell
        if s.t <= 0:
            return None
        dt = t_next - s.t
        path = dt * s.v
        if s.t >= 2 * dt * (1 - 1e-9):  # the acceleration needs two earlier steps
            c = 0.5 if isinstance(cell.solver, DynamicSolver) else 1.0
            path = path + c * dt * dt * s.a
        top = float(path.ravel()[cell.top_dofs[0]])
        if abs(top) < 1e-3 * abs(cell.scene.amplitude):
            return None
        d_next = cell.scene.top_displacement(t_next) - cell.scene.top_displacement(s.t)
        scale = d_next / top  # how far along the path the top takes to get there
        if not 0 < scale <= 3:
            return None
        return s.u + scale * path

    def interface_work(self) -> float:
        if self._trial is None:
            raise RuntimeError("interface_work: no solid step to measure")
        state, forces = self._trial
        return float(np.sum(0.5 * (self.forces + forces) * (state.u - self.state.u)))

    def accept(self) -> None:
        if self._trial is None:
            raise RuntimeError("accept: no solid step to accept")
        self.state, self.forces = self._trial
        self._trial = None

    def interface_displacement(self) -> np.ndarray:
        return np.asarray(self.state.u[self.nodes])

    def side_wall_closure(self, interface_displacement: np.ndarray) -> Closure:
        return self.cell.side_wall_closure(interface_displacement)

    def observe(self) -> dict[str, float]:
        return self.cell.observe(self.state, self._loads(self.forces))

    def point_data(self) -> dict[str, np.ndarray]:
        """Fields of the accepted state for the VTU series."""
        return {"displacement": self.cell.model.vertex_values(self.state.u)}

    def restart_token(self) -> dict[str, np.ndarray]:
        s = self.state
        return {"u": s.u, "v": s.v, "a": s.a, "t": np.array(s.t), "forces": self.forces}

    def restore(self, token: dict[str, np.ndarray]) -> None:
        self.state = SolidState(token["u"], token["v"], token["a"], float(token["t"]))
        self.forces = np.array(token["forces"])
        self._trial = None
