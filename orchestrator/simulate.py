"""One entry point for running a scene at the fidelity it asks for.

``numerics.fidelity`` picks the model: ``"3d"`` (the coupled OpenFOAM + solid run,
:mod:`orchestrator.fsi`), ``"slice"`` (plane-strain sections + 1D lubrication flow,
:mod:`orchestrator.slice`) or ``"auto"`` (the cheapest valid one, chosen by
:func:`orchestrator.fidelity.choose_fidelity` from the Pi groups and the geometry; the
choice and its reasons go into ``summary.json``).
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

from .fsi import RunFailed, RunResult
from .scene import Scene

__all__ = ["RunFailed", "RunResult", "run_scene"]


def run_scene(scene: Scene, out: str | Path, resume: bool = False, progress: bool = True,
              existing_case: bool = False) -> RunResult:
    """Run (or resume) ``scene`` in ``out`` with the model its fidelity names.

    Raises
    ------
    RunFailed
        The run stopped (solver failure, coupling divergence, cavity closure); finished
        steps and ``summary.json`` stay in ``out``.
    """
    choice = None
    if scene.numerics.fidelity == "auto":
        from .fidelity import choose_fidelity

        choice = choose_fidelity(scene)
        scene = choice.apply(scene)
    if scene.numerics.fidelity == "slice":
        from .slice import run_slice

        result = run_slice(scene, out, resume=resume, progress=progress)
    else:
        from .fsi import run_coupled

        result = run_coupled(scene, out, resume=resume, progress=progress,
                             existing_case=existing_case)
    if choice is not None:
        from .post import write_summary

        result = dataclasses.replace(result, summary=result.summary | {"fidelity": choice.as_dict()})
        write_summary(result.out, result.summary)
    return result
