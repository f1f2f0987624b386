"""The 3D coupled FSI run: Picard iterations of a fluid and a solid participant per step.

Per time step t_n -> t_n+1 the interface fixed point ``x = H(x)`` is iterated, with ``x``
the displacement of the solid's interface nodes (m):

1. the fluid participant runs one step from t_n with its wall at ``x`` (OpenFOAM,
   :mod:`orchestrator.models.foam_fluid`: the moved mesh goes to
   ``fluid/<t_n>/polyMesh/points0``);
2. it returns nodal forces on the solid's interface nodes (N, on the deformed wall: for
   OpenFOAM, the wall pressure and shear stress of its ``postProcessing`` raw files);
3. the solid solves t_n+1 under those forces and the prescribed top displacement;
4. its interface displacement is ``H(x)``; the accelerator proposes the next ``x``.

After convergence the step is accepted: the history row and the checkpoint (both
participants' restart tokens, the predictor's history, the quasi-Newton columns, the
largest interface displacement so far: the convergence test's scale) go to
disk first, then both participants accept, so a killed run resumes from the last
accepted step. The participants are behind interfaces
(:mod:`orchestrator.coupling.participants`): :func:`openfoam_run` builds the run with
OpenFOAM, tests build it with a lumped squeeze-film fluid
(:mod:`orchestrator.models.squeeze_film`). The step loop, the statuses and the summary
are the run driver's (:mod:`orchestrator.models.driver`).

Side-wall closure (contact is not modelled)
-------------------------------------------
The closure of the whole cavity side wall (every interface node on it, every z; see
:mod:`orchestrator.models.solid_cell`) is watched at three places, so that the fluid is never
asked to move its mesh to a wall at or past ``CLOSURE_LIMIT``:

1. the predictor: its order drops (quadratic, linear, previous step) until its wall is
   below the limit;
2. every coupling iterate, before the fluid runs: an estimate at the limit is re-made
   without the quasi-Newton columns reused from past steps (if it used any), else halved
   towards the last evaluated iterate until below; when the accelerator's estimate of the
   step's solution is at the limit ``CouplingOptions.inadmissible_strikes`` iterations in
   a row, the run stops with status ``closed`` (see :func:`orchestrator.coupling.solve_step`);
3. the accepted step (the solid's converged output).

The fluid mesh follows the wall as its harmonic extension, computed by macfsi
(:mod:`orchestrator.coupling.mesh_motion`) and imposed exactly
(``CaseConfig.mesh_motion = "harmonic"``): a closing gap shrinks the cells across it
evenly (each keeps about 1 - closure of its size), so no cell folds below the limit.
OpenFOAM's own ``displacementLaplacian`` folded cells at 60-86 % closure where the walls
close unevenly (at the exit, at large omega*mu).
"""

from __future__ import annotations

import logging
import math
import time
from pathlib import Path

import numpy as np

from orchestrator.coupling import (
    Accelerator,
    InadmissibleIterate,
    RejectedIterate,
    coupling_options,
    make_accelerator,
    predict,
    solve_step,
)
from orchestrator.coupling.participants import (
    FluidLoads,
    FluidParticipant,
    ParticipantError,
    SolidParticipant,
)
from orchestrator.models.driver import (
    CLOSURE_LIMIT,
    RUN_COLUMNS,
    CavityClosed,
    RunResult,
    Timers,
    prepare_run_dir,
    run_steps,
    track_closure,
)
from orchestrator.models.foam_fluid import FoamFluid, case_is_current, fluid_config, fluid_hexmesh
from orchestrator.models.solid_cell import CellSolid, Closure
from orchestrator.outputs.checkpoint import load_checkpoint, save_checkpoint
from orchestrator.outputs.history import History
from orchestrator.outputs.layout import FLUID_DIR, HISTORY_FILE, SCENE_FILE, SOLID_SERIES, checkpoint_path
from orchestrator.outputs.vtk_series import VtuSeries
from orchestrator.problem.mesh import scene_meshes
from orchestrator.problem.scene import Scene, write_scene

log = logging.getLogger(__name__)

#: Accepted interface displacements kept for the predictor (quadratic needs three).
PREDICTOR_HISTORY = 3


def _prefixed(arrays: dict[str, np.ndarray], prefix: str) -> dict[str, np.ndarray]:
    """The checkpoint arrays stored under ``prefix``, with it stripped."""
    return {k[len(prefix) :]: v for k, v in arrays.items() if k.startswith(prefix)}


class CoupledRun:
    """One coupled run of a fluid and a solid participant in directory ``out`` (created, or
    resumed from its checkpoint).

    Parameters
    ----------
    scene : Scene
    out : run directory
    fluid, solid : the participants (:mod:`orchestrator.coupling.participants`)
    accelerator : optional; default: the one the scene's ``coupling.method`` names
    resume : continue from the checkpoint in ``out`` if there is one

    The solid's VTU series is written every ``numerics.vtu_interval`` steps (0: never)
    when the solid participant has a ``mesh``.
    """

    model = "3d"

    def __init__(
        self,
        scene: Scene,
        out: str | Path,
        fluid: FluidParticipant,
        solid: SolidParticipant,
        accelerator: Accelerator | None = None,
        resume: bool = False,
    ):
        self.scene, self.out = scene, Path(out)
        self.fluid, self.solid = fluid, solid
        self.options = coupling_options(scene)
        self.accelerator = accelerator if accelerator is not None else make_accelerator(self.options)
        self.timers = Timers()
        self.logs = getattr(fluid, "logs", None)
        resuming = prepare_run_dir(scene, self.out, resume)
        self.history = History(self.out / HISTORY_FILE, RUN_COLUMNS, resume=resuming)
        mesh = getattr(solid, "mesh", None)
        self.series = (
            VtuSeries(self.out, SOLID_SERIES, mesh.points, mesh.hexes, {"region": mesh.region})
            if mesh is not None and scene.numerics.vtu_interval
            else None
        )
        if resuming:
            self._load_checkpoint()
        else:
            self.step = 0
            self.previous = [solid.interface_displacement()]
            self.fluid_work = 0.0
            self.closure_max: dict = {}
            self.interface_peak = 0.0  # largest |x~| of the accepted steps (m)
            self._record(None, 0, [0.0], 0, 0.0)
            self._save_checkpoint()

    # ------------------------------------------------------------------ checkpoint
    def _save_checkpoint(self) -> None:
        """Everything needed to continue after this step, in one atomic file; taken before
        the participants accept, so that their restart tokens name states that exist."""
        meta = {
            "step": self.step,
            "fluid": self.fluid.restart_token(),
            "fluid_work": self.fluid_work,
            "closure_max": self.closure_max,
            "interface_peak": self.interface_peak,
            "timers": {"fluid": self.timers.fluid, "solid": self.timers.solid},
        }
        arrays = {f"solid_{k}": v for k, v in self.solid.restart_token().items()}
        arrays["previous"] = np.array(self.previous[-PREDICTOR_HISTORY:])
        arrays |= {f"qn_{k}": v for k, v in self.accelerator.state().items()}
        save_checkpoint(self.out, self.model, arrays, meta)

    def _load_checkpoint(self) -> None:
        arrays, meta = load_checkpoint(self.out, self.model)
        self.step = int(meta["step"])
        self.fluid_work = float(meta["fluid_work"])
        self.closure_max = dict(meta["closure_max"])
        self.solid.restore(_prefixed(arrays, "solid_"))
        self.fluid.restore(meta["fluid"], self.step)
        self.previous = list(arrays["previous"])
        # a checkpoint from before the key: the peak of the steps it still holds
        self.interface_peak = float(
            meta.get("interface_peak", max(float(np.linalg.norm(x)) for x in self.previous))
        )
        self.accelerator.load_state(_prefixed(arrays, "qn_"))
        # Rows after the checkpoint (a kill between row and checkpoint) are redone.
        self.history.truncate(self.step + 1)
        # the earlier sessions' time: the summary's is the whole run's (the checkpoint is
        # written within a step, so its total comes from the steps' rows; an older checkpoint
        # has no timers: the fluid/solid split is then unknown, nan)
        spent = meta.get("timers", {})
        self.timers.fluid = float(spent.get("fluid", math.nan))
        self.timers.solid = float(spent.get("solid", math.nan))
        self.timers.total = float(np.nansum(self.history.arrays()["wall_time_s"][1:]))
        if self.series is not None:
            interval = self.scene.numerics.vtu_interval
            for step in range(0, self.step + 1, interval):
                self.series.adopt(step, step * self.scene.time_step)
        log.info("resuming at step %d (t = %.6g s)", self.step, self.step * self.scene.time_step)

    # ------------------------------------------------------------------ closure
    def _closure_text(self, c: Closure) -> str:
        return (
            f"side-wall closure {100 * c.value:.1f} % >= {100 * CLOSURE_LIMIT:.0f} % "
            f"{c.where(self.scene.geometry.tube_half_length)}"
        )

    def _closed(self, c: Closure, step: int, t: float, stage: str, how: str) -> CavityClosed:
        """The ``closed`` failure: where and when the walls reach the limit, and how we know.

        ``c`` is the closure that tells (the converged step's, or the coupling's last
        estimate of the step); the headline gives the limit when ``c`` is an estimate.
        """
        omega_t = self.scene.loading.omega * t
        details = {
            "closure": c.value,
            "step": step,
            "omega_t": omega_t,
            "x": c.x,
            "y": c.y,
            "z": c.z,
            "stage": stage,
        }
        reached = c.value if stage == "converged" else CLOSURE_LIMIT
        return CavityClosed(
            f"cavity side walls {c.where(self.scene.geometry.tube_half_length)} reach "
            f"{100 * reached:.0f} % closure at omega t = {omega_t:.3f} rad (step {step}, "
            f"t = {t:.6g} s): {how}; contact is not modelled (the run stops at "
            f"{100 * CLOSURE_LIMIT:.0f} % closure)",
            details,
        )

    def _predictor(self) -> np.ndarray:
        """The first iterate: the highest extrapolation order whose wall is below the limit."""
        for order in range(self.options.predictor_order, -1, -1):
            x0 = predict(self.previous, order).ravel()
            c = self.solid.side_wall_closure(x0)
            if c.value < CLOSURE_LIMIT:
                if order < self.options.predictor_order:
                    log.info(
                        "step %d: predictor order %d (higher orders extrapolate the side "
                        "walls to >= %.0f %% closure)",
                        self.step + 1,
                        order,
                        100 * CLOSURE_LIMIT,
                    )
                return x0
        raise self._closed(
            c,
            self.step,
            self.step * self.scene.time_step,
            "predictor",
            f"the last accepted step is at {100 * c.value:.0f} %",
        )

    # ------------------------------------------------------------------ one step
    @staticmethod
    def _overshoot(exc: ParticipantError, first: bool) -> Exception:
        """A participant failure on a later iterate (inverted fluid cells, a crashed solver,
        Newton stalled under an overshooting load) is the accelerator's overshoot: the
        iteration backs off. On the first iterate, the predictor, it is a real failure."""
        return exc if first else RejectedIterate(str(exc).splitlines()[0])

    def advance(self) -> dict:
        """Iterate step n+1 to convergence, record and checkpoint it, accept it."""
        start = time.perf_counter()
        dt = self.scene.time_step
        t_n, t_next = self.step * dt, (self.step + 1) * dt
        trial: dict = {}

        def operator(x: np.ndarray) -> np.ndarray:
            t0 = time.perf_counter()
            try:
                loads = self.fluid.step(t_n, dt, x.reshape(-1, 3))
            except ParticipantError as exc:
                self.timers.fluid += time.perf_counter() - t0
                raise self._overshoot(exc, first=not trial) from exc
            t1 = time.perf_counter()
            self.timers.fluid += t1 - t0
            try:
                solid = self.solid.step(t_next, loads)
            except ParticipantError as exc:
                raise self._overshoot(exc, first=not trial) from exc
            finally:
                self.timers.solid += time.perf_counter() - t1
            trial.update(fluid=loads, newton=trial.get("newton", 0) + solid.iterations)
            return solid.displacement.ravel()

        refused: list[Closure] = []

        def admissible(x: np.ndarray) -> str | None:
            c = self.solid.side_wall_closure(x)
            if c.value < CLOSURE_LIMIT:
                return None
            refused.append(c)
            return self._closure_text(c)

        x0 = self._predictor()
        try:
            floor = self.interface_peak if self.options.relative_to == "peak" else 0.0
            result = solve_step(operator, x0, self.accelerator, self.options, admissible, floor)
        except InadmissibleIterate as exc:
            last = refused[-1]
            raise self._closed(
                last,
                self.step + 1,
                t_next,
                "coupling",
                f"the coupling's estimate of the step closes them to {100 * last.value:.0f} % "
                f"({exc}); the fluid mesh was not moved there",
            ) from exc
        if refused:
            log.info(
                "step %d: %d coupling iterates held back at the closure limit", self.step + 1, len(refused)
            )
        x_new = result.x.reshape(-1, 3)
        loads: FluidLoads = trial["fluid"]
        # Work of the wall on the fluid: minus the fluid's work on the solid, counted on the
        # solid's own nodes (higher-order faces included) so the energy balance closes.
        self.fluid_work -= self.solid.interface_work()
        self.previous = (self.previous + [x_new])[-PREDICTOR_HISTORY:]
        self.interface_peak = max(self.interface_peak, float(np.linalg.norm(result.x)))
        self.step += 1
        # The solid accepts in memory; the fluid accepts (and prunes t_n on disk) only after
        # the row and the checkpoint are written: a kill in between leaves a checkpoint whose
        # fluid state exists.
        self.solid.accept()
        c = self.solid.side_wall_closure(x_new)
        track_closure(
            self.closure_max, c.value, self.step, self.scene.loading.omega * t_next, x=c.x, y=c.y, z=c.z
        )
        row = self._record(
            loads, trial["newton"], result.residuals, result.iterations, time.perf_counter() - start
        )
        self._save_checkpoint()
        self.fluid.accept()
        if c.value >= CLOSURE_LIMIT:
            raise self._closed(c, self.step, t_next, "converged", "the converged step, accepted and kept")
        return row

    def _record(self, fluid: FluidLoads | None, newton: int, residuals, iterations, wall_time) -> dict:
        row = self.solid.observe() | {
            "step": self.step,
            "newton_iterations": newton,
            "coupling_iterations": iterations,
            "coupling_residual": residuals[-1],
            "wall_time_s": wall_time,
            "fluid_work": self.fluid_work,
        }
        if fluid is not None:
            row |= {
                "p_center": fluid.centre_pressure,
                "v_exit": fluid.exit_velocity,
                "exit_flow_rate": fluid.exit_flow_rate,
            }
        self.history.append({k: row.get(k) for k in RUN_COLUMNS})
        if self.series is not None and self.step % self.scene.numerics.vtu_interval == 0:
            self.series.write(self.step, row["t"], self.solid.point_data())
        return row

    # ------------------------------------------------------------------ the loop
    @property
    def flow_scheme(self) -> str:
        return self.fluid.time_scheme

    def summary_extra(self) -> dict:
        return {}

    def run(self, progress: bool = True, plot: bool = True) -> RunResult:
        """Run to the scene's last step (see :func:`orchestrator.models.driver.run_steps`)."""
        return run_steps(self, progress, plot)


def openfoam_run(
    scene: Scene, out: str | Path, resume: bool = False, existing_case: bool = False
) -> CoupledRun:
    """The coupled run of ``scene`` with OpenFOAM and the finite-strain solid cell.

    ``existing_case``: ``out`` was made by :func:`write_case_dir`; its fluid case is used
    as written (so edits to ``fluid/system/*`` count) unless ``scene.toml`` is newer.
    """
    out = Path(out)
    meshes = scene_meshes(scene)
    solid = CellSolid.create(scene, meshes)
    case_dir = out / FLUID_DIR
    resuming = resume and checkpoint_path(out).exists()
    current = existing_case and case_is_current(case_dir, out)
    if existing_case and not current:
        log.warning("scene.toml is newer than the fluid case: rewriting %s", case_dir)
    fluid = FoamFluid.create(scene, meshes, case_dir, attach=resuming or current)
    return CoupledRun(scene, out, fluid, solid, resume=resume)


def run_coupled(
    scene: Scene,
    out: str | Path,
    resume: bool = False,
    progress: bool = True,
    existing_case: bool = False,
    plot: bool = True,
) -> RunResult:
    """Run (or resume) the coupled simulation of ``scene`` in ``out`` (OpenFOAM + solid)."""
    return openfoam_run(scene, out, resume, existing_case).run(progress, plot)


RUN_SCRIPT = """#!/usr/bin/env bash
# Runs this case directory (made by `macfsi case`); pass --resume to continue after a stop.
set -euo pipefail
cd "$(dirname "$0")"
exec macfsi run . "$@"
"""


def write_case_dir(scene: Scene, out: str | Path) -> Path:
    """Write a runnable case directory without running it; returns the ``run.sh`` path.

    Contents: ``scene.toml`` (the resolved scene, every default written out), the
    OpenFOAM case in ``fluid/``, the solid and fluid meshes as VTU, and ``run.sh``.
    """
    from foam_case.case import write_case
    from orchestrator.problem.mesh import write_vtu

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    write_scene(scene, out / SCENE_FILE)
    meshes = scene_meshes(scene)
    write_case(out / FLUID_DIR, fluid_hexmesh(meshes), fluid_config(scene), overwrite=True)
    write_vtu(meshes.solid, out / "solid_mesh.vtu")
    write_vtu(meshes.fluid, out / "fluid_mesh.vtu")
    script = out / "run.sh"
    script.write_text(RUN_SCRIPT)
    script.chmod(0o755)
    return script
