"""macfsi's orchestrator: scenes, the models of a tube/matrix cell, coupling, workflows, outputs.

The data flow, one subpackage each::

    problem/    scene (TOML -> validated frozen dataclasses, SI), geometry, meshes, Pi groups
      |
    models/     dry cell, 3D coupled FSI run, slice model; the run driver; participants
      |           (OpenFOAM fluid, squeeze-film fluid, finite-strain solid cell)
    coupling/   Picard iterations, accelerators, predictors, participant interfaces
      |
    workflows/  one scene at its fidelity, sweeps (pool or Dask), reports, the CLI
      |
    outputs/    run-directory names, history rows, checkpoint, summary and plots, VTU

Typical use::

    from orchestrator import load_scene, run_scene

    scene = load_scene("cases/default.toml", ["numerics.fidelity=slice"])
    result = run_scene(scene, "out/s1")          # raises RunFailed for any status but finished
    print(result.summary["efficiency"])

The names below are imported on first use, so that ``macfsi --help`` stays quick.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

_EXPORTS = {
    # problem definition
    "Scene": "orchestrator.problem.scene",
    "SceneError": "orchestrator.problem.fields",
    "load_scene": "orchestrator.problem.scene",
    "scene_from_dict": "orchestrator.problem.scene",
    "write_scene": "orchestrator.problem.scene",
    "pi_groups": "orchestrator.problem.pi_groups",
    "build_meshes": "orchestrator.problem.mesh",
    # models and the run driver
    "CoupledRun": "orchestrator.models.fsi",
    "openfoam_run": "orchestrator.models.fsi",
    "run_coupled": "orchestrator.models.fsi",
    "write_case_dir": "orchestrator.models.fsi",
    "SliceRun": "orchestrator.models.slice",
    "run_slice": "orchestrator.models.slice",
    "run_dry_cell": "orchestrator.models.dry",
    "squeeze_film_run": "orchestrator.models.squeeze_film",
    "SqueezeFilmFluid": "orchestrator.models.squeeze_film",
    "FoamFluid": "orchestrator.models.foam_fluid",
    "CellSolid": "orchestrator.models.solid_cell",
    "STATUSES": "orchestrator.models.driver",
    "RunFailed": "orchestrator.models.driver",
    "CavityClosed": "orchestrator.models.driver",
    "RunResult": "orchestrator.models.driver",
    # coupling
    "CouplingOptions": "orchestrator.coupling.options",
    "ACCELERATORS": "orchestrator.coupling.accelerators",
    "make_accelerator": "orchestrator.coupling.accelerators",
    "solve_step": "orchestrator.coupling.picard",
    "FluidParticipant": "orchestrator.coupling.participants",
    "SolidParticipant": "orchestrator.coupling.participants",
    "ParticipantError": "orchestrator.coupling.participants",
    "FluidFailed": "orchestrator.coupling.participants",
    "SolidFailed": "orchestrator.coupling.participants",
    # workflows
    "run_scene": "orchestrator.workflows.simulate",
    "choose_fidelity": "orchestrator.problem.fidelity",
    "load_sweep": "orchestrator.workflows.sweep",
    "run_sweep": "orchestrator.workflows.sweep",
    "write_report": "orchestrator.workflows.report",
    # outputs
    "read_history": "orchestrator.outputs.history",
}

__all__ = sorted(_EXPORTS)


def __getattr__(name: str) -> Any:
    if name not in _EXPORTS:
        raise AttributeError(f"module 'orchestrator' has no attribute {name!r}")
    value = getattr(importlib.import_module(_EXPORTS[name]), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return __all__


if TYPE_CHECKING:
    from orchestrator.coupling.accelerators import ACCELERATORS, make_accelerator
    from orchestrator.coupling.options import CouplingOptions
    from orchestrator.coupling.participants import (
        FluidFailed,
        FluidParticipant,
        ParticipantError,
        SolidFailed,
        SolidParticipant,
    )
    from orchestrator.coupling.picard import solve_step
    from orchestrator.models.driver import STATUSES, CavityClosed, RunFailed, RunResult
    from orchestrator.models.dry import run_dry_cell
    from orchestrator.models.foam_fluid import FoamFluid
    from orchestrator.models.fsi import CoupledRun, openfoam_run, run_coupled, write_case_dir
    from orchestrator.models.slice import SliceRun, run_slice
    from orchestrator.models.solid_cell import CellSolid
    from orchestrator.models.squeeze_film import SqueezeFilmFluid, squeeze_film_run
    from orchestrator.outputs.history import read_history
    from orchestrator.problem.fidelity import choose_fidelity
    from orchestrator.problem.fields import SceneError
    from orchestrator.problem.mesh import build_meshes
    from orchestrator.problem.pi_groups import pi_groups
    from orchestrator.problem.scene import Scene, load_scene, scene_from_dict, write_scene
    from orchestrator.workflows.report import write_report
    from orchestrator.workflows.simulate import run_scene
    from orchestrator.workflows.sweep import load_sweep, run_sweep
