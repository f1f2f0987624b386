"""The two participants of a coupled run, as the Picard loop sees them.

A time step t_n -> t_n+1 evaluates the interface operator ``x -> x~`` several times
(:func:`orchestrator.coupling.solve_step`); each evaluation is one fluid step and one
solid step *from the same accepted state* t_n. So each participant can

* ``step``: compute t_n+1 from its accepted state under the partner's interface data,
  as often as asked (nothing is committed);
* ``accept``: make the last ``step`` its new accepted state;
* ``restart_token`` / ``restore``: name the state to resume from for a checkpoint (plain
  JSON or arrays) and come back to it after a kill. The run checkpoints after a step has
  converged and *before* the participants accept it, so the fluid's token names the state
  its last ``step`` computed (the one ``accept`` keeps); an accept that prunes files runs
  only once the checkpoint is on disk.

Interface data travel in the solid's interface node order (``(n, 3)`` arrays, SI):
the solid gives wall displacements (m), the fluid gives nodal forces on those nodes (N).
Any adapter behind these shapes serves: OpenFOAM (:mod:`orchestrator.models.foam_fluid`),
a fake fluid for tests, the finite-strain solid cell.

Failures
--------
A participant that cannot do a step raises a :class:`ParticipantError`
(:class:`FluidFailed` or :class:`SolidFailed`), with what happened and where its logs are.
The run driver maps them to the statuses ``fluid_failed`` and ``solid_failed``; within a
step's coupling iterations the same error on a later iterate is an overshoot and is
backed off (:class:`~orchestrator.coupling.picard.RejectedIterate`).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any, Protocol

import numpy as np


class ParticipantError(RuntimeError):
    """A participant could not compute a step.

    Parameters
    ----------
    message : what happened, with where (time, step) when known.
    log_path : the log of the failed solve, if it has one.
    """

    def __init__(self, message: str, log_path: Path | None = None):
        super().__init__(message)
        self.log_path = log_path


class FluidFailed(ParticipantError):
    """The fluid step failed (solver crash, inverted cells, no convergence, missing output)."""


class SolidFailed(ParticipantError):
    """The solid step failed (Newton did not converge, even with load-increment cuts)."""


@dataclass(frozen=True, eq=False)
class FluidLoads:
    """What one fluid step gives the solid and the outputs, SI units.

    Attributes
    ----------
    forces : (n, 3)
        Nodal forces of the fluid on the solid's interface nodes (N), in the solid's
        interface node order.
    face_forces : (K, 3) or None
        The same forces per fluid wall face before they were shared out to the face's
        corners (N), in the order of the fluid's wall faces (``CellMeshes.wall_quads``): a
        solid with higher-order faces distributes them with its own shape functions.
    centre_pressure : float
        Fluid pressure at the tube centre z = 0 (Pa).
    exit_velocity : float
        Axial fluid velocity at the exit, farthest from the walls (m/s).
    exit_flow_rate : float
        Volumetric flow out of the modelled quarter's exit (m^3/s).
    """

    forces: np.ndarray
    centre_pressure: float
    exit_velocity: float
    exit_flow_rate: float
    face_forces: np.ndarray | None = None


class FluidParticipant(Protocol):
    """A fluid solver behind the coupling loop."""

    #: the differences (``"euler"`` or ``"bdf2"``) in which its exit flow is the rate at
    #: which its cavity loses volume (the run's mass balance is checked in them)
    time_scheme: str

    def step(self, t_n: float, dt: float, wall_displacement: np.ndarray) -> FluidLoads:
        """One step from the accepted state at ``t_n`` with the wall at ``wall_displacement``
        ((n, 3), m, from the reference configuration) at ``t_n + dt``; repeatable."""
        ...

    def accept(self) -> None:
        """The last ``step`` becomes the accepted state."""
        ...

    def restart_token(self) -> dict[str, Any]:
        """JSON-serialisable name of the state the last ``step`` computed (the accepted
        state if none since the last ``accept``), for the checkpoint."""
        ...

    def restore(self, token: dict[str, Any], step: int) -> None:
        """Go back to the accepted state ``token`` (from :meth:`restart_token`) at ``step``."""
        ...


@dataclass(frozen=True, eq=False)
class SolidStep:
    """What one solid step gives the fluid.

    Attributes
    ----------
    displacement : (n, 3)
        Displacement of the interface nodes (m), in the solid's interface node order.
    iterations : int
        Newton iterations it took (for the history).
    """

    displacement: np.ndarray
    iterations: int


class SolidParticipant(Protocol):
    """A solid solver behind the coupling loop, with the observables a cell run records."""

    def step(self, t_next: float, loads: FluidLoads) -> SolidStep:
        """Solve t_next from the accepted state under the fluid's ``loads``; repeatable."""
        ...

    def interface_work(self) -> float:
        """Work of the fluid on the solid over the last ``step`` (J, trapezoidal rule)."""
        ...

    def accept(self) -> None:
        """The last ``step`` becomes the accepted state."""
        ...

    def interface_displacement(self) -> np.ndarray:
        """(n, 3) displacement of the interface nodes in the accepted state (m)."""
        ...

    def side_wall_closure(self, interface_displacement: np.ndarray) -> Any:
        """The worst cavity side-wall closure of an interface displacement
        (:class:`orchestrator.models.solid_cell.Closure`)."""
        ...

    def observe(self) -> dict[str, float]:
        """History fields of the accepted state (see orchestrator.outputs.history.COLUMNS)."""
        ...

    def point_data(self) -> dict[str, np.ndarray]:
        """Nodal fields of the accepted state for the VTU series (e.g. ``displacement``)."""
        ...

    def restart_token(self) -> dict[str, np.ndarray]:
        """The accepted state as arrays (for a checkpoint)."""
        ...

    def restore(self, token: dict[str, np.ndarray]) -> None:
        """Go back to an accepted state from :meth:`restart_token`."""
        ...
