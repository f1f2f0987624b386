"""One entry point for running a scene at the fidelity it asks for.

``numerics.fidelity`` picks the model: ``"3d"`` (the coupled OpenFOAM + solid run,
:mod:`orchestrator.models.fsi`), ``"slice"`` (plane-strain sections + 1D lubrication flow,
:mod:`orchestrator.models.slice`) or ``"auto"`` (the cheapest valid one, chosen by
:func:`orchestrator.workflows.fidelity.choose_fidelity` from the Pi groups and the geometry; the
choice and its reasons go into ``summary.json`` under ``"fidelity"``).
"""

from __future__ import annotations

import json
from pathlib import Path

from orchestrator.models.fsi import RunFailed, RunResult
from orchestrator.outputs.summary import SUMMARY_FILE, write_summary
from orchestrator.problem.scene import Scene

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
    fidelity = {"requested": scene.numerics.fidelity, "model": scene.numerics.fidelity}
    if scene.numerics.fidelity == "auto":
        from orchestrator.workflows.fidelity import choose_fidelity

        choice = choose_fidelity(scene)
        scene = choice.apply(scene)
        fidelity = choice.as_dict()
    try:
        if scene.numerics.fidelity == "slice":
            from orchestrator.models.slice import run_slice

            result = run_slice(scene, out, resume=resume, progress=progress)
        else:
            from orchestrator.models.fsi import run_coupled

            result = run_coupled(scene, out, resume=resume, progress=progress,
                                 existing_case=existing_case)
    except RunFailed:
        _record_fidelity(Path(out), fidelity)
        raise
    result.summary["fidelity"] = fidelity
    write_summary(result.out, result.summary)
    return result


def _record_fidelity(out: Path, fidelity: dict) -> None:
    """Add the fidelity record to the summary a failed run left."""
    try:
        summary = json.loads((out / SUMMARY_FILE).read_text())
    except (OSError, ValueError):
        return
    write_summary(out, summary | {"fidelity": fidelity})
