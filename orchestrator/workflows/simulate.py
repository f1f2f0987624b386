"""One entry point for running a scene at the fidelity it asks for.

``numerics.fidelity`` picks the model: ``"3d"`` (the coupled OpenFOAM + solid run,
:mod:`orchestrator.models.fsi`), ``"slice"`` (plane-strain sections + 1D lubrication flow,
:mod:`orchestrator.models.slice`) or ``"auto"`` (the cheapest valid one, chosen by
:func:`orchestrator.problem.fidelity.choose_fidelity` from the Pi groups and the geometry; the
choice and its reasons go into ``summary.json`` under ``"fidelity"``).

Before any model runs, :func:`orchestrator.models.feasibility.check_feasible` refuses a
scene whose dry cross-section closes or fails before the peak amplitude (seconds, where the
run would take minutes to stop as ``closed``).
"""

from __future__ import annotations

import json
from pathlib import Path

from orchestrator.coupling.participants import FluidFailed, ParticipantError
from orchestrator.models.driver import RunFailed, RunResult
from orchestrator.models.feasibility import check_feasible
from orchestrator.outputs.layout import SUMMARY_FILE
from orchestrator.outputs.summary import write_summary
from orchestrator.problem.accuracy import expected_error
from orchestrator.problem.scene import Scene

__all__ = ["RunFailed", "RunResult", "run_scene"]


def run_scene(
    scene: Scene,
    out: str | Path,
    resume: bool = False,
    progress: bool = True,
    existing_case: bool = False,
    check: bool = True,
    plot: bool = True,
) -> RunResult:
    """Run (or resume) ``scene`` in ``out`` with the model its fidelity names.

    Parameters
    ----------
    check : bool
        Run the up-front feasibility check first (a sweep has checked all its points).
    plot : bool
        Draw the hysteresis loop (``hysteresis.png``; a third of a slice run's time when its
        section table is cached).

    Raises
    ------
    InfeasibleScene
        (a :class:`~orchestrator.problem.scene.SceneError`) The dry cross-section closes or
        fails before the peak amplitude; nothing is run or written.
    RunFailed
        The run stopped (solver failure, coupling divergence, cavity closure), also when a
        participant failed outside the run's step loop (e.g. while setting up); finished
        steps and ``summary.json`` stay in ``out``.
    """
    if check:
        check_feasible(scene)
    fidelity = {"requested": scene.numerics.fidelity, "model": scene.numerics.fidelity}
    if scene.numerics.fidelity == "auto":
        from orchestrator.problem.fidelity import choose_fidelity

        choice = choose_fidelity(scene)
        scene = choice.apply(scene)
        fidelity = choice.as_dict()
    try:
        if scene.numerics.fidelity == "slice":
            from orchestrator.models.slice import run_slice

            result = run_slice(scene, out, resume=resume, progress=progress, plot=plot)
        else:
            from orchestrator.models.fsi import run_coupled

            result = run_coupled(
                scene, out, resume=resume, progress=progress, existing_case=existing_case, plot=plot
            )
    except RunFailed:
        _record_fidelity(Path(out), fidelity)
        raise
    except ParticipantError as exc:  # failed before the run's driver could map it to a status
        status = "fluid_failed" if isinstance(exc, FluidFailed) else "solid_failed"
        reason = f"{type(exc).__name__}: {exc} (while setting up the run)"
        Path(out).mkdir(parents=True, exist_ok=True)
        write_summary(Path(out), {"status": status, "reason": reason, "fidelity": fidelity})
        raise RunFailed(f"{reason}\nsummary: {Path(out) / SUMMARY_FILE}", status) from exc
    result.summary["fidelity"] = fidelity
    expected = expected_error(scene)
    result.summary["expected_error"] = expected.as_dict() if expected else None
    write_summary(result.out, result.summary)
    return result


def _record_fidelity(out: Path, fidelity: dict) -> None:
    """Add the fidelity record to the summary a failed run left."""
    try:
        summary = json.loads((out / SUMMARY_FILE).read_text())
    except (OSError, ValueError):
        return
    write_summary(out, summary | {"fidelity": fidelity})
