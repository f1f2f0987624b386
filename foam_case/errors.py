"""Failures of an OpenFOAM run, each its own exception, and the log checks that raise them."""

from __future__ import annotations

import logging
import re
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

log = logging.getLogger(__name__)

__all__ = [
    "FoamError",
    "FoamFatalError",
    "MissingOutputError",
    "NegativeCellVolumeError",
    "SolverNotConvergedError",
    "SolverRecord",
    "StepNotRunError",
    "check_log",
    "solver_records",
]


class FoamError(RuntimeError):
    """Base of all run failures; names the case directory and the log file."""

    def __init__(self, message: str, case_dir: Path, log_path: Path | None) -> None:
        self.case_dir = Path(case_dir)
        self.log_path = None if log_path is None else Path(log_path)
        super().__init__(f"{message} [case: {self.case_dir}; log: {self.log_path}]")


class FoamFatalError(FoamError):
    """OpenFOAM stopped with FOAM FATAL (IO) ERROR, a signal, or a non-zero exit code."""


class NegativeCellVolumeError(FoamError):
    """The moved mesh has cells of zero or negative volume (e.g. an inverting wall motion)."""


class SolverNotConvergedError(FoamError):
    """A linear solver reached its iteration cap, or a residual was not finite."""


class StepNotRunError(FoamError):
    """The solver exited without advancing time (no ``Time =`` line or no new time directory)."""


class MissingOutputError(FoamError):
    """An expected output file or value is absent, malformed, or not finite."""


@dataclass(frozen=True)
class SolverRecord:
    """One ``Solving for`` line of the log."""

    solver: str
    field: str
    initial_residual: float
    final_residual: float
    iterations: int


_SOLVING = re.compile(
    r"^(\w+):\s+Solving for (\w+), Initial residual = (\S+), Final residual = (\S+), No Iterations (\d+)",
    re.MULTILINE,
)
_FATAL = re.compile(
    r"FOAM FATAL (IO )?ERROR|Foam::error::printStack|Foam::sigFpe::sigHandler|Foam::sigSegv::sigHandler"
)
_TIME_LINE = re.compile(r"^Time = (\S+)", re.MULTILINE)
_OUTER_LOOP = re.compile(r"^PIMPLE: iteration (\d+)", re.MULTILINE)
_OUTER_CONVERGED = re.compile(r"^PIMPLE: converged in (\d+) iterations", re.MULTILINE)


def solver_records(text: str) -> Iterator[SolverRecord]:
    """All linear solves in a log text."""
    for m in _SOLVING.finditer(text):
        yield SolverRecord(m[1], m[2], float(m[3]), float(m[4]), int(m[5]))


def outer_loops(text: str) -> tuple[int, bool]:
    """PIMPLE outer loops of the (last) time step in a log text, and whether they met the
    residual control (``False`` also when the case sets none)."""
    loops = _OUTER_LOOP.findall(text)
    return (int(loops[-1]) if loops else 0), _OUTER_CONVERGED.search(text) is not None


def _excerpt(text: str, start: int, lines: int = 12) -> str:
    return "\n".join(text[start:].splitlines()[:lines])


def check_log(
    text: str,
    returncode: int,
    max_iterations: int,
    case_dir: Path,
    log_path: Path,
    stall_residual: float = 0.0,
) -> list[str]:
    """Raise the matching :class:`FoamError` for a failed run; return the ``Time =`` values.

    Order of the checks: fatal error (the most specific message), then solver
    convergence, then whether time advanced at all. A solve that hit ``max_iterations``
    with a final residual <= ``stall_residual`` is only logged.
    """
    m = _FATAL.search(text)
    if m or returncode != 0:
        where = _excerpt(text, m.start()) if m else "\n".join(text.splitlines()[-12:])
        raise FoamFatalError(f"OpenFOAM failed (exit code {returncode}):\n{where}", case_dir, log_path)
    for rec in solver_records(text):
        if rec.iterations >= max_iterations and rec.final_residual <= stall_residual:
            log.warning(
                "%s for %s hit maxIter %d at residual %g (<= %g, accepted) [%s]",
                rec.solver,
                rec.field,
                max_iterations,
                rec.final_residual,
                stall_residual,
                log_path,
            )
        elif rec.iterations >= max_iterations:
            raise SolverNotConvergedError(
                f"{rec.solver} for {rec.field} hit maxIter {max_iterations} "
                f"(final residual {rec.final_residual:g})",
                case_dir,
                log_path,
            )
        if not (rec.initial_residual == rec.initial_residual and rec.final_residual == rec.final_residual):
            raise SolverNotConvergedError(
                f"{rec.solver} for {rec.field}: residual is NaN", case_dir, log_path
            )
    times = _TIME_LINE.findall(text)
    if not times or "\nEnd" not in text:
        raise StepNotRunError("the solver advanced no time step (no 'Time =' line)", case_dir, log_path)
    return times
