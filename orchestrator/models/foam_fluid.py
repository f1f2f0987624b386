"""OpenFOAM behind the fluid participant interface: :class:`FoamFluid` adapts :class:`foam_case.FoamRunner`.

The runner speaks in the fluid's wall point order and raises :class:`foam_case.FoamError`;
the coupling loop speaks in the solid's interface node order and knows only
:class:`~orchestrator.coupling.participants.FluidFailed`. The meshes are conforming on
the wall (the fluid's wall points are the solid's interface nodes), so the map between
the two orders is a permutation.
"""

from __future__ import annotations

import logging
from pathlib import Path
from typing import Any

import numpy as np

from foam_case.case import CaseConfig, write_case
from foam_case.errors import FoamError
from foam_case.mesh import HexMesh
from foam_case.runner import FoamRunner
from foam_case.units import FluidProperties
from orchestrator.coupling.mesh_motion import HarmonicExtension
from orchestrator.coupling.participants import FluidFailed, FluidLoads
from orchestrator.outputs.layout import SCENE_FILE
from orchestrator.problem.mesh import CellMeshes
from orchestrator.problem.pi_groups import fluid_inertia
from orchestrator.problem.scene import Scene

log = logging.getLogger(__name__)

#: Outer loops and pressure solves for the wall-driven cavity flow: loops until p's
#: residual is 1e-5 (at most 100), U relaxed by 0.9 (unrelaxed diverges with 14 cells
#: across the half gap, the medium cavity), pressure solves to 5 % of their initial
#: residual (the harmonic motion's meshes are checked before each run, see CaseConfig).
SQUEEZE_FLOW_LOOPS: dict[str, Any] = dict(
    n_outer_correctors=100, outer_tolerance=1e-5, relax_u=0.9, pressure_rel_tol=0.05
)


def fluid_config(scene: Scene) -> CaseConfig:
    """The OpenFOAM case settings a scene implies (fluid fields kept every vtu_interval steps).

    The outer loops stop on the pressure residual (the wall motion drives this flow), at
    a tolerance that puts a step's centre pressure within 3e-5 (the coarse cavity) to
    2.3e-4 (a 9.6k-cell box) of the fully converged step's (see :class:`foam_case.CaseConfig`;
    bench/fluid.py, study ``accuracy``). With a quasi-steady fluid
    (:func:`~orchestrator.problem.pi_groups.fluid_inertia`) each Picard iterate's outer
    loops continue from the last iterate's fields.
    """
    return CaseConfig(
        fluid=FluidProperties(rho=scene.fluid.rho, mu=scene.fluid.mu),
        dt=scene.time_step,
        ddt_scheme="backward" if scene.numerics.time_scheme == "bdf2" else "Euler",
        paraview_interval=scene.numerics.vtu_interval,
        mesh_motion="harmonic",
        inertia=fluid_inertia(scene) == "transient",
        **SQUEEZE_FLOW_LOOPS,
    )


def fluid_hexmesh(meshes: CellMeshes) -> HexMesh:
    m = meshes.fluid
    return HexMesh(m.points, m.cells, m.patches)


def case_is_current(case_dir: Path, run_dir: Path) -> bool:
    """Whether the fluid case in ``case_dir`` was written after the run's ``scene.toml``."""
    written = case_dir / "constant" / "transportProperties"
    scene = run_dir / SCENE_FILE
    return written.exists() and scene.exists() and written.stat().st_mtime >= scene.stat().st_mtime


class FoamFluid:
    """pimpleFoam on the cavity, one process per coupling iteration (see :mod:`foam_case.runner`).

    Parameters
    ----------
    runner : FoamRunner
        On the case of the cell's fluid mesh.
    meshes : CellMeshes
        The cell's meshes (for the wall point <-> interface node map).
    """

    def __init__(self, runner: FoamRunner, meshes: CellMeshes):
        self.runner = runner
        pos = {int(f): i for i, f in enumerate(meshes.fluid_wall_nodes)}
        #: fluid wall point (runner order) -> position in the solid interface node list
        self.wall_to_iface = np.array([pos[int(p)] for p in runner.wall_point_ids])
        self.n_interface = len(meshes.solid_interface_nodes)
        #: runner wall face -> position in the cell's wall faces (matched by their nodes)
        self.wall_to_face = _wall_face_map(runner.case.wall_faces, meshes)
        self.logs = runner.case_dir / "logs"
        #: OpenFOAM's ddt scheme moves the mesh with its own differences
        self.time_scheme = "bdf2" if runner.case.config.ddt_scheme == "backward" else "euler"

    @classmethod
    def create(cls, scene: Scene, meshes: CellMeshes, case_dir: Path, attach: bool) -> FoamFluid:
        """Write the case (or, with ``attach``, use the one in ``case_dir`` as it is)."""
        config, mesh = fluid_config(scene), fluid_hexmesh(meshes)
        # The mesh follows the wall by a harmonic extension computed here, not by OpenFOAM.
        motion = HarmonicExtension.for_case(mesh, config)
        if attach:
            runner = FoamRunner.attach(case_dir, mesh, config, mesh_motion=motion)
        else:
            runner = FoamRunner(write_case(case_dir, mesh, config, overwrite=True), mesh_motion=motion)
        return cls(runner, meshes)

    def step(self, t_n: float, dt: float, wall_displacement: np.ndarray) -> FluidLoads:
        try:
            result = self.runner.step(t_n, dt, np.asarray(wall_displacement)[self.wall_to_iface])
        except FoamError as exc:
            raise FluidFailed(str(exc), exc.log_path) from exc
        forces = np.zeros((self.n_interface, 3))
        forces[self.wall_to_iface] = result.point_force
        face_forces = np.zeros((len(self.wall_to_face), 3))
        face_forces[self.wall_to_face] = result.face_traction * result.face_areas[:, None]
        return FluidLoads(
            forces,
            result.centre_pressure,
            float(result.exit_velocity[2]),
            result.exit_flow_rate,
            face_forces=face_forces,
        )

    def accept(self) -> None:
        self.runner.accept()

    def restart_token(self) -> dict[str, Any]:
        # The state accept() keeps: checkpointed before accept() prunes the old time.
        return {"time_name": self.runner.pending_time_name or self.runner.time_name}

    def restore(self, token: dict[str, Any], step: int) -> None:
        self.runner.resume(token["time_name"], step)


def _wall_face_map(wall_faces: np.ndarray, meshes: CellMeshes) -> np.ndarray:
    """Position in ``meshes.fluid.patches["wall"]`` of each of the runner's wall faces (fluid point ids)."""
    lookup = {tuple(f): k for k, f in enumerate(np.sort(meshes.fluid.patches["wall"], axis=1).tolist())}
    return np.array([lookup[tuple(f)] for f in np.sort(np.asarray(wall_faces), axis=1).tolist()])
