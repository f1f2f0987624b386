"""One run driver for every time-stepping model: the step loop, statuses, the summary.

A model (the 3D coupled run, the slice model) is a :class:`Stepper`: it knows how to
advance one step (and to checkpoint it), and what it adds to ``summary.json``. The
driver owns what every run shares:

* the run directory (:func:`prepare_run_dir`: created, ``scene.toml`` written unless the
  run resumes);
* the loop with its progress bar, and the map from failures to the statuses
  :data:`STATUSES` (the only ones a run reports):

  ============== ===========================================================
  ``finished``   every step done
  ``closed``     cavity side walls at :data:`CLOSURE_LIMIT` (:class:`CavityClosed`)
  ``diverged``   the coupling iterations failed (:class:`~orchestrator.coupling.CouplingDivergence`)
  ``fluid_failed`` the fluid could not do a step (:class:`~orchestrator.coupling.participants.FluidFailed`)
  ``solid_failed`` the solid could not do a step (:class:`~orchestrator.coupling.participants.SolidFailed`)
  ============== ===========================================================

* the summary skeleton (status, reason, steps, wall time and its fluid / solid / other
  split, mean coupling iterations, closure record, Pi groups) completed with the steady
  cycle's figures (:func:`orchestrator.outputs.summary.finish_summary`);
* :class:`RunFailed` for every status but ``finished``, naming what happened, where the
  logs, the finished steps and the summary are. Finished rows and the checkpoint stay.
"""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Protocol

import numpy as np
from tqdm import tqdm

from orchestrator.coupling.participants import FluidFailed, SolidFailed
from orchestrator.coupling.picard import CouplingDivergence
from orchestrator.outputs.history import History
from orchestrator.outputs.layout import SCENE_FILE, SUMMARY_FILE, checkpoint_path
from orchestrator.outputs.summary import finish_summary, flow_balance
from orchestrator.problem.pi_groups import pi_groups
from orchestrator.problem.scene import Scene, write_scene

log = logging.getLogger(__name__)

STATUSES = ("finished", "closed", "diverged", "fluid_failed", "solid_failed")
#: Side-wall closure (fraction of the half gap) at which a run stops: contact is not modelled.
CLOSURE_LIMIT = 0.95

#: The columns of ``history.csv`` of a run with fluid (both models write all of them).
RUN_COLUMNS = (
    "step",
    "t",
    "omega_t",
    "top_displacement",
    "strain",
    "stress_avg",
    "p_center",
    "v_exit",
    "exit_flow_rate",
    "cavity_volume",
    "fluid_work",
    "closure_mid",
    "closure_exit",
    "strain_energy",
    "j_min_matrix",
    "j_max_matrix",
    "newton_iterations",
    "coupling_iterations",
    "coupling_residual",
    "wall_time_s",
)


class RunFailed(RuntimeError):
    """A run stopped; the message says what happened, when, and where the logs are.

    Attributes
    ----------
    status : str
        One of :data:`STATUSES` other than ``finished``.
    """

    def __init__(self, message: str, status: str):
        if status not in STATUSES or status == "finished":
            raise ValueError(f"RunFailed status {status!r} is not one of {', '.join(STATUSES[1:])}")
        super().__init__(message)
        self.status = status


class CavityClosed(RunFailed):
    """The cavity side walls reached :data:`CLOSURE_LIMIT` (status ``closed``).

    Attributes
    ----------
    details : dict
        ``closure`` (1), ``step``, ``omega_t`` (rad), the position of the worst side-wall
        point (``z``, and ``x``, ``y`` where the model resolves them; initial coordinates,
        m) and ``stage`` (where the limit was met: ``predictor``, ``coupling``,
        ``converged`` or ``within step``). Goes to ``summary.json`` as ``closed_at``.
    """

    def __init__(self, message: str, details: dict):
        super().__init__(message, "closed")
        self.details = details


@dataclass
class Timers:
    """Wall-clock seconds of a run, with the fluid's and the solid's shares."""

    fluid: float = 0.0
    solid: float = 0.0
    total: float = 0.0

    def other(self) -> float:
        return self.total - self.fluid - self.solid

    def split(self) -> dict[str, float]:
        return {"fluid": self.fluid, "solid": self.solid, "other": self.other()}


@dataclass
class RunResult:
    out: Path
    summary: dict
    history_path: Path
    timers: Timers = field(default_factory=Timers)


class Stepper(Protocol):
    """What the driver needs of a model.

    ``advance`` does one step: solves it, appends its history row, checkpoints, and
    returns the row; it raises the failures listed in the module docstring.
    """

    scene: Scene
    out: Path
    step: int
    timers: Timers
    history: History
    #: the largest side-wall closure of the accepted steps: ``value``, ``step``, ``omega_t``, ``z``...
    closure_max: dict
    #: a name for the progress bar and the summary (``"3d"``, ``"slice"``)
    model: str
    #: where the solver logs are (None: the model writes none)
    logs: Path | None

    @property
    def flow_scheme(self) -> str:
        """The differences in which its exit flow is its cavity's volume loss rate
        (:func:`orchestrator.outputs.summary.flow_balance`)."""
        ...

    def advance(self) -> dict[str, Any]: ...

    def summary_extra(self) -> dict[str, Any]: ...


def prepare_run_dir(scene: Scene, out: Path, resume: bool) -> bool:
    """Create ``out`` and write its ``scene.toml``; returns whether the run resumes.

    A run resumes when asked and a checkpoint exists. ``scene.toml`` is left as it is when
    it already holds this scene (its time stamp tells a case directory's fluid case is
    current) or when the run resumes.
    """
    out.mkdir(parents=True, exist_ok=True)
    resuming = resume and checkpoint_path(out).exists()
    if not resuming:
        path = out / SCENE_FILE
        tmp = write_scene(scene, out / (SCENE_FILE + ".tmp"))
        if path.exists() and path.read_text() == tmp.read_text():
            tmp.unlink()
        else:
            tmp.replace(path)
    return resuming


def track_closure(record: dict, value: float, step: int, omega_t: float, **where: float) -> None:
    """Keep in ``record`` the largest closure seen, with when and where."""
    if value > record.get("value", -np.inf):
        record.clear()
        record.update(
            value=float(value),
            step=int(step),
            omega_t=float(omega_t),
            **{k: float(v) for k, v in where.items()},
        )


def run_steps(model: Stepper, progress: bool = True, plot: bool = True) -> RunResult:
    """Advance ``model`` to the scene's last step; write ``summary.json`` (and, with
    ``plot``, the hysteresis loop's PNG).

    Raises
    ------
    RunFailed
        For every status but ``finished`` (``closed`` as :class:`CavityClosed`); the
        message names the failure, the step, the logs, the history and the summary.
    """
    scene = model.scene
    status, reason, closed_at = "finished", "", None
    bar = tqdm(
        total=scene.n_steps,
        initial=model.step,
        desc=f"{scene.name} ({model.model})",
        unit="step",
        disable=not progress,
    )
    try:
        while model.step < scene.n_steps:
            start = time.perf_counter()
            try:
                row = model.advance()
            finally:
                model.timers.total += time.perf_counter() - start
            bar.update(1)
            bar.set_postfix(
                cycle=f"{row['t'] / scene.period:.2f}",
                its=row["coupling_iterations"],
                res=f"{row['coupling_residual']:.1e}",
            )
    except CavityClosed as exc:
        status, reason, closed_at = "closed", str(exc), exc.details
    except CouplingDivergence as exc:
        t = (model.step + 1) * scene.time_step
        status, reason = "diverged", f"coupling failed in step {model.step + 1} (t = {t:.6g} s): {exc}"
    except FluidFailed as exc:
        log.debug("fluid failure", exc_info=True)
        status, reason = "fluid_failed", f"fluid solver failed in step {model.step + 1}: {exc}"
    except SolidFailed as exc:
        log.debug("solid failure", exc_info=True)
        status, reason = "solid_failed", f"solid solver failed in step {model.step + 1}: {exc}"
    finally:
        bar.close()
    summary = summarise(model, status, reason, closed_at, plot)
    if status != "finished":
        where = [f"logs: {model.logs}"] if model.logs is not None else []
        where += [f"finished steps: {model.history.path}", f"summary: {model.out / SUMMARY_FILE}"]
        message = f"{reason}\n{'; '.join(where)}"
        if closed_at is not None:
            raise CavityClosed(message, closed_at)
        raise RunFailed(message, status)
    return RunResult(model.out, summary, model.history.path, model.timers)


def summarise(
    model: Stepper, status: str, reason: str = "", closed_at: dict | None = None, plot: bool = True
) -> dict:
    """Write ``summary.json``: the skeleton every model shares, the model's own entries,
    and the figures of the steady cycle when there is one."""
    if status not in STATUSES:
        raise ValueError(f"status {status!r} is not one of {', '.join(STATUSES)}")
    h = model.history.arrays()
    record = dict(model.closure_max)
    summary: dict = {
        "status": status,
        "reason": reason,
        "model": model.model,
        "steps": int(model.step),
        "wall_time_s": model.timers.total,
        "time_split_s": model.timers.split(),
        "mean_coupling_iterations": float(np.nanmean(h["coupling_iterations"][1:]))
        if len(h["step"]) > 1
        else float("nan"),
        "closure_max": record.pop("value", 0.0),
        "closure_max_at": record,
        "closure_limit": CLOSURE_LIMIT,
        **({"closed_at": closed_at} if closed_at else {}),
        "pi_groups": pi_groups(model.scene).as_dict(),
    }
    summary |= flow_balance(model.scene, h, model.flow_scheme)
    summary |= model.summary_extra()
    return finish_summary(model.scene, h, model.out, summary, model=model.model, plot=plot)
