"""macfsi fluid side: OpenFOAM (pimpleFoam, moving mesh) case I/O, writer and one-step runner.

Typical use::

    from foam_case import CaseConfig, FluidProperties, FoamRunner, box_mesh, write_case

    case = write_case("run/fluid", box_mesh(5e-5, 7.5e-4, 1e-2, 8, 24, 50), CaseConfig(FluidProperties(970.0, 1.0)))
    runner = FoamRunner(case)
    result = runner.step(runner.time, 1e-4, wall_displacement)   # Picard: repeat as needed
    runner.accept()

Everything in and out is SI; :mod:`foam_case.units` is the only place that converts to
OpenFOAM's kinematic units.
"""

from .case import PRESSURE_SOLVERS, ROLES, CaseConfig, FoamCase, write_case
from .errors import (
    FoamError,
    FoamFatalError,
    MissingOutputError,
    NegativeCellVolumeError,
    SolverNotConvergedError,
    StepNotRunError,
)
from .mesh import HexMesh, PolyMesh, box_mesh
from .runner import FoamRunner, StepResult, read_cell_field, time_directories
from .units import FluidProperties

__all__ = [
    "PRESSURE_SOLVERS",
    "ROLES",
    "CaseConfig",
    "FluidProperties",
    "FoamCase",
    "FoamError",
    "FoamFatalError",
    "FoamRunner",
    "HexMesh",
    "MissingOutputError",
    "NegativeCellVolumeError",
    "PolyMesh",
    "SolverNotConvergedError",
    "StepNotRunError",
    "StepResult",
    "box_mesh",
    "read_cell_field",
    "time_directories",
    "write_case",
]
