"""The coupled FSI run: time loop, Picard iterations, checkpoints, outputs.

Per time step t_n -> t_n+1 the interface fixed point ``x = H(x)`` is iterated, with ``x``
the displacement of the solid's interface nodes (m):

1. the fluid runs one step from t_n with its wall at ``x`` (OpenFOAM reads the wall
   motion from ``fluid/<t_n>/pointDisplacement``);
2. the wall pressure and shear stress it writes (``fluid/postProcessing/...`` raw files)
   become nodal forces on the solid's interface nodes (N, on the deformed wall);
3. the solid solves t_n+1 under those forces and the prescribed top displacement;
4. its interface displacement is ``H(x)``; the accelerator proposes the next ``x``.

After convergence the step is accepted: the fluid's t_n+1 becomes its restart time, the
solid state, the quasi-Newton history and the history row go to disk (``checkpoint/``),
so a killed run resumes from the last accepted step.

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

The fluid mesh follows the wall as its harmonic extension, computed here and imposed
exactly (``CaseConfig.mesh_motion = "harmonic"``): a closing gap shrinks the cells across
it evenly (each keeps about 1 - closure of its size), so no cell folds below the limit.
OpenFOAM's own ``displacementLaplacian`` folded cells at 60-86 % closure where the walls
close unevenly (at the exit, at large omega*mu).
"""

from __future__ import annotations

import json
import logging
import os
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from tqdm import tqdm

from foam_case.case import CaseConfig, write_case
from foam_case.errors import FoamError
from foam_case.mesh import HexMesh
from foam_case.runner import FoamRunner, StepResult
from foam_case.units import FluidProperties
from solid import Loads, SolidState

from orchestrator.coupling import (CouplingDivergence, InadmissibleIterate, RejectedIterate, coupling_options,
                                   make_accelerator, predict, solve_step)
from orchestrator.outputs.history import HISTORY_FILE, History
from orchestrator.problem.mesh import CellMeshes, build_meshes
from orchestrator.problem.pi_groups import pi_groups
from orchestrator.outputs.summary import finish_summary
from orchestrator.problem.scene import Scene, write_scene
from orchestrator.models.solid_cell import Closure, SolidCell
from orchestrator.outputs.vtk_series import VtuSeries

log = logging.getLogger(__name__)

RUN_COLUMNS = ("step", "t", "omega_t", "top_displacement", "strain", "stress_avg", "p_center",
               "v_exit", "exit_flow_rate", "cavity_volume", "fluid_work", "closure_mid", "closure_exit",
               "strain_energy", "j_min_matrix", "j_max_matrix", "newton_iterations",
               "coupling_iterations", "coupling_residual", "wall_time_s")
FLUID_DIR = "fluid"
CHECKPOINT_DIR = "checkpoint"
CHECKPOINT_FILE = "state.npz"
#: Side-wall closure (fraction of the half gap) at which the run stops: contact is not modelled.
CLOSURE_LIMIT = 0.95


class RunFailed(RuntimeError):
    """A coupled run stopped; the message says what happened, when, and where the logs are."""


class CavityClosed(RunFailed):
    """The cavity side walls reached ``CLOSURE_LIMIT`` (status ``closed``).

    Attributes
    ----------
    details : dict
        ``closure`` (1), ``step``, ``omega_t`` (rad), ``x``, ``y``, ``z`` (initial position of
        the worst side-wall node, m) and ``stage`` (``predictor``, ``coupling`` or
        ``converged``): where the limit was met. Goes to ``summary.json`` as ``closed_at``.
    """

    def __init__(self, message: str, details: dict):
        super().__init__(message)
        self.details = details


@dataclass
class Timers:
    fluid: float = 0.0
    solid: float = 0.0
    total: float = 0.0

    def other(self) -> float:
        return self.total - self.fluid - self.solid


@dataclass
class RunResult:
    out: Path
    summary: dict
    history_path: Path
    timers: Timers = field(default_factory=Timers)


def fluid_config(scene: Scene) -> CaseConfig:
    """The OpenFOAM case settings a scene implies (fluid fields kept every vtu_interval steps)."""
    return CaseConfig(fluid=FluidProperties(rho=scene.fluid.rho, mu=scene.fluid.mu),
                      dt=scene.time_step, paraview_interval=scene.numerics.vtu_interval,
                      mesh_motion="harmonic")


class CoupledRun:
    """One coupled run in directory ``out`` (created, or resumed).

    ``existing_case``: ``out`` was made by :func:`write_case_dir`; its fluid case is used
    as written (so edits to ``fluid/system/*`` count) unless ``scene.toml`` is newer.
    """

    def __init__(self, scene: Scene, out: str | Path, resume: bool = False,
                 existing_case: bool = False):
        self.scene = scene
        self.out = Path(out)
        self.out.mkdir(parents=True, exist_ok=True)
        self.meshes: CellMeshes = build_meshes(scene.geometry, scene.numerics.mesh)
        self.cell = SolidCell(scene, self.meshes)
        self.options = coupling_options(scene)
        self.accelerator = make_accelerator(self.options)
        self.timers = Timers()
        m = self.meshes
        self.iface = m.solid_interface_nodes
        config = fluid_config(scene)
        hexmesh = HexMesh(m.fluid.points, m.fluid.cells, m.fluid.patches)
        ckpt = self.out / CHECKPOINT_DIR
        resuming = resume and (ckpt / CHECKPOINT_FILE).exists()
        if resuming or (existing_case and self._fluid_case_current()):
            self.runner = FoamRunner.attach(self.out / FLUID_DIR, hexmesh, config)
        else:
            if existing_case:
                log.warning("scene.toml is newer than the fluid case: rewriting %s",
                            self.out / FLUID_DIR)
            write_scene(scene, self.out / "scene.toml")
            case = write_case(self.out / FLUID_DIR, hexmesh, config, overwrite=True)
            self.runner = FoamRunner(case)
        # Fluid wall points (runner order) -> position in the solid's interface node list.
        pos = {int(f): i for i, f in enumerate(m.fluid_wall_nodes)}
        self.wall_to_iface = np.array([pos[int(p)] for p in self.runner.wall_point_ids])
        self.history = History(self.out / HISTORY_FILE, RUN_COLUMNS, resume=resuming)
        self.series = VtuSeries(self.out, "solid", m.solid.points, m.solid.hexes,
                                {"region": m.solid.region})
        if resuming:
            self._load_checkpoint()
        else:
            self.step = 0
            self.state = self.cell.initial_state()
            self.loads = Loads()
            self.previous = [np.zeros((len(self.iface), 3))]
            self.fluid_work = 0.0
            self.closure_max: dict = {}
            self._record(self.state, self.loads, None, 0, [0.0], 0, 0.0)
            self._save_checkpoint(self.runner.time_name)

    def _fluid_case_current(self) -> bool:
        written = self.out / FLUID_DIR / "constant" / "transportProperties"
        return written.exists() and written.stat().st_mtime >= (self.out / "scene.toml").stat().st_mtime

    # ------------------------------------------------------------------ checkpoint
    def _save_checkpoint(self, fluid_time_name: str) -> None:
        """Everything needed to continue after this accepted step, in one atomic file
        (``step.json`` beside it is a readable copy of the metadata)."""
        ckpt = self.out / CHECKPOINT_DIR
        ckpt.mkdir(exist_ok=True)
        meta = json.dumps({"step": self.step, "t": self.state.t,
                           "fluid_time_name": fluid_time_name, "fluid_work": self.fluid_work,
                           "closure_max": self.closure_max})
        arrays = {"u": self.state.u, "v": self.state.v, "a": self.state.a,
                  "forces": self._forces_array(self.loads),
                  "previous": np.array(self.previous[-3:]), "meta": np.array(meta)}
        arrays |= {f"qn_{k}": v for k, v in self.accelerator.state().items()}
        tmp = ckpt / "state.tmp.npz"
        np.savez(tmp, **arrays)
        os.replace(tmp, ckpt / CHECKPOINT_FILE)
        (ckpt / "step.tmp").write_text(meta)
        os.replace(ckpt / "step.tmp", ckpt / "step.json")

    def _load_checkpoint(self) -> None:
        data = np.load(self.out / CHECKPOINT_DIR / CHECKPOINT_FILE)
        meta = json.loads(str(data["meta"]))
        self.step = int(meta["step"])
        self.fluid_work = float(meta["fluid_work"])
        self.closure_max = dict(meta.get("closure_max", {}))  # absent in older checkpoints
        self.state = SolidState(data["u"], data["v"], data["a"], float(meta["t"]))
        forces = data["forces"]
        self.loads = Loads(nodal_forces=forces) if forces.size else Loads()
        self.previous = list(data["previous"])
        self.accelerator.load_state({k[3:]: data[k] for k in data.files if k.startswith("qn_")})
        self.runner.resume(meta["fluid_time_name"], self.step)
        # Rows after the checkpoint (a kill between row and checkpoint) are redone.
        self.history.truncate(self.step + 1)
        interval = self.scene.numerics.vtu_interval
        if interval:
            for step in range(0, self.step + 1, interval):
                self.series.adopt(step, step * self.scene.time_step)
        log.info("resuming at step %d (t = %.6g s)", self.step, self.state.t)

    @staticmethod
    def _forces_array(loads: Loads) -> np.ndarray:
        return np.zeros(0) if loads.nodal_forces is None else np.asarray(loads.nodal_forces)

    # ------------------------------------------------------------------ one step
    def _interface_forces(self, fluid: StepResult) -> Loads:
        forces = np.zeros((self.cell.model.n_nodes, 3))
        forces[self.iface[self.wall_to_iface]] = fluid.point_force
        return Loads(nodal_forces=forces)

    def _closure(self, x: np.ndarray) -> Closure:
        """Worst side-wall closure of interface displacement ``x`` (flat or (n, 3))."""
        return self.cell.side_wall_closure(x)

    def _closure_text(self, c: Closure) -> str:
        return (f"side-wall closure {100 * c.value:.1f} % >= {100 * CLOSURE_LIMIT:.0f} % "
                f"{c.where(self.scene.geometry.tube_half_length)}")

    def _closed(self, c: Closure, step: int, t: float, stage: str, how: str) -> CavityClosed:
        """The ``closed`` failure: where and when the walls reach the limit, and how we know.

        ``c`` is the closure that tells (the converged step's, or the coupling's last
        estimate of the step); the headline gives the limit when ``c`` is an estimate.
        """
        omega_t = self.scene.loading.omega * t
        details = {"closure": c.value, "step": step, "omega_t": omega_t, "x": c.x, "y": c.y,
                   "z": c.z, "stage": stage}
        reached = c.value if stage == "converged" else CLOSURE_LIMIT
        return CavityClosed(
            f"cavity side walls {c.where(self.scene.geometry.tube_half_length)} reach "
            f"{100 * reached:.0f} % closure at omega t = {omega_t:.3f} rad (step {step}, "
            f"t = {t:.6g} s): {how}; contact is not modelled (the run stops at "
            f"{100 * CLOSURE_LIMIT:.0f} % closure)", details)

    def _predictor(self) -> np.ndarray:
        """The first iterate: the highest extrapolation order whose wall is below the limit."""
        for order in range(self.options.predictor_order, -1, -1):
            x0 = predict(self.previous, order).ravel()
            c = self._closure(x0)
            if c.value < CLOSURE_LIMIT:
                if order < self.options.predictor_order:
                    log.info("step %d: predictor order %d (higher orders extrapolate the side "
                             "walls to >= %.0f %% closure)", self.step + 1, order,
                             100 * CLOSURE_LIMIT)
                return x0
        raise self._closed(c, self.step, self.state.t, "predictor",
                           f"the last accepted step is at {100 * c.value:.0f} %")

    def _advance(self) -> None:
        start = time.perf_counter()
        scene = self.scene
        t_n, dt = self.state.t, scene.time_step
        t_next = (self.step + 1) * dt
        trial: dict = {}

        def operator(x: np.ndarray) -> np.ndarray:
            wall = x.reshape(-1, 3)[self.wall_to_iface]
            t0 = time.perf_counter()
            try:
                fluid = self.runner.step(t_n, dt, wall)
            except FoamError as exc:
                self.timers.fluid += time.perf_counter() - t0
                # A later iterate that inverts cells, crashes the motion solver or stalls the
                # pressure solver is the accelerator's overshoot: back off. The same on the
                # first iterate, the predictor, is a real failure.
                if not trial:
                    raise
                raise RejectedIterate(str(exc).splitlines()[0]) from exc
            t1 = time.perf_counter()
            self.timers.fluid += t1 - t0
            loads = self._interface_forces(fluid)
            try:
                state, info = self.cell.solve(self.state, t_next, loads, start_loads=self.loads)
            except RuntimeError as exc:  # Newton failed under an overshooting iterate's load
                self.timers.solid += time.perf_counter() - t1
                if not trial:
                    raise
                raise RejectedIterate(str(exc)) from exc
            self.timers.solid += time.perf_counter() - t1
            trial.update(fluid=fluid, loads=loads, state=state,
                         newton=trial.get("newton", 0) + info.total_iterations)
            return np.asarray(state.u[self.iface]).ravel()

        refused: list[Closure] = []

        def admissible(x: np.ndarray) -> str | None:
            c = self._closure(x)
            if c.value < CLOSURE_LIMIT:
                return None
            refused.append(c)
            return self._closure_text(c)

        x0 = self._predictor()
        try:
            result = solve_step(operator, x0, self.accelerator, self.options, admissible)
        except InadmissibleIterate as exc:
            last = refused[-1]
            raise self._closed(
                last, self.step + 1, t_next, "coupling",
                f"the coupling's estimate of the step closes them to {100 * last.value:.0f} % "
                f"({exc}); the fluid mesh was not moved there") from exc
        if refused:
            log.info("step %d: %d coupling iterates held back at the closure limit",
                     self.step + 1, len(refused))
        x_new = result.x.reshape(-1, 3)
        # Work of the wall on the fluid: -(mean force of the fluid on the wall) . (wall motion).
        f_old = self._forces_array(self.loads)
        f_old = f_old[self.iface] if f_old.size else 0.0
        f_new = trial["loads"].nodal_forces[self.iface]
        self.fluid_work -= float(np.sum(0.5 * (f_old + f_new) * (x_new - self.previous[-1])))
        self.state, self.loads = trial["state"], trial["loads"]
        self.previous = (self.previous + [x_new])[-3:]
        self.step += 1
        c = self._closure(x_new)
        if c.value > self.closure_max.get("value", -np.inf):
            self.closure_max = {"value": c.value, "step": self.step,
                                "omega_t": scene.loading.omega * self.state.t,
                                "x": c.x, "y": c.y, "z": c.z}
        self._record(self.state, self.loads, trial["fluid"], trial["newton"], result.residuals,
                     result.iterations, time.perf_counter() - start)
        # Checkpoint first, then let the runner prune t_n: a kill in between leaves a
        # checkpoint whose fluid time directory exists.
        self._save_checkpoint(self.runner.pending_time_name)
        self.runner.accept()

    def _record(self, state, loads, fluid: StepResult | None, newton, residuals, iterations,
                wall_time):
        row = self.cell.observe(state, loads) | {
            "step": self.step, "newton_iterations": newton, "coupling_iterations": iterations,
            "coupling_residual": residuals[-1], "wall_time_s": wall_time,
            "fluid_work": self.fluid_work}
        if fluid is not None:
            row |= {"p_center": fluid.centre_pressure, "v_exit": float(fluid.exit_velocity[2]),
                    "exit_flow_rate": fluid.exit_flow_rate}
        self.history.append({k: row.get(k) for k in RUN_COLUMNS})
        interval = self.scene.numerics.vtu_interval
        if interval and self.step % interval == 0:
            self.series.write(self.step, state.t, {"displacement": np.asarray(state.u)})
        self.last_row = row

    def _check_closure(self) -> None:
        """Stop (``CavityClosed``) if the accepted step's side wall is at the limit anywhere."""
        c = self._closure(self.state.u[self.iface])
        if c.value >= CLOSURE_LIMIT:
            raise self._closed(c, self.step, self.state.t, "converged",
                               "the converged step, accepted and kept")

    # ------------------------------------------------------------------ the loop
    def run(self, progress: bool = True) -> RunResult:
        scene = self.scene
        status, reason, closed_at = "finished", "", None
        bar = tqdm(total=scene.n_steps, initial=self.step, desc=scene.name, unit="step",
                   disable=not progress)
        try:
            while self.step < scene.n_steps:
                start = time.perf_counter()
                try:
                    self._advance()
                finally:
                    self.timers.total += time.perf_counter() - start
                row = self.last_row
                bar.update(1)
                bar.set_postfix(cycle=f"{row['t'] / scene.period:.2f}",
                                its=row["coupling_iterations"],
                                res=f"{row['coupling_residual']:.1e}")
                self._check_closure()
        except CavityClosed as exc:
            status, reason, closed_at = "closed", str(exc), exc.details
        except CouplingDivergence as exc:
            status, reason = "diverged", (f"coupling failed in step {self.step + 1} "
                                          f"(t = {(self.step + 1) * scene.time_step:.6g} s): {exc}")
        except FoamError as exc:
            log.debug("fluid failure", exc_info=True)
            status, reason = "fluid_failed", f"fluid solver failed in step {self.step + 1}: {exc}"
        except RuntimeError as exc:
            status, reason = "solid_failed", f"step {self.step + 1}: {exc}"
        finally:
            bar.close()
        summary = self.summarise(status, reason, closed_at)
        if status != "finished":
            raise RunFailed(f"{reason}\nlogs: {self.out / FLUID_DIR / 'logs'}; "
                            f"finished steps: {self.history.path}; summary: "
                            f"{self.out / 'summary.json'}")
        return RunResult(self.out, summary, self.history.path, self.timers)

    def summarise(self, status: str, reason: str = "", closed_at: dict | None = None) -> dict:
        """Write ``summary.json`` (status, reason, figures of the steady cycle if there is one)."""
        h = self.history.arrays()
        summary: dict = {"status": status, "reason": reason, "steps": int(self.step),
                         "wall_time_s": self.timers.total,
                         "time_split_s": {"fluid": self.timers.fluid, "solid": self.timers.solid,
                                          "other": self.timers.other()},
                         "mean_coupling_iterations": float(np.nanmean(h["coupling_iterations"][1:]))
                         if len(h["step"]) > 1 else float("nan"),
                         "closure_max": self.closure_max.get("value", 0.0),
                         "closure_max_at": {k: v for k, v in self.closure_max.items() if k != "value"},
                         "closure_limit": CLOSURE_LIMIT,
                         **({"closed_at": closed_at} if closed_at else {}),
                         "pi_groups": pi_groups(self.scene).as_dict()}
        return finish_summary(self.scene, h, self.out, summary)


def run_coupled(scene: Scene, out: str | Path, resume: bool = False, progress: bool = True,
                existing_case: bool = False) -> RunResult:
    """Run (or resume) the coupled simulation of ``scene`` in ``out``."""
    return CoupledRun(scene, out, resume, existing_case).run(progress)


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
    from orchestrator.problem.mesh import write_vtu

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    write_scene(scene, out / "scene.toml")
    meshes = build_meshes(scene.geometry, scene.numerics.mesh)
    m = meshes.fluid
    write_case(out / FLUID_DIR, HexMesh(m.points, m.cells, m.patches), fluid_config(scene),
               overwrite=True)
    write_vtu(meshes.solid, out / "solid_mesh.vtu")
    write_vtu(meshes.fluid, out / "fluid_mesh.vtu")
    script = out / "run.sh"
    script.write_text(RUN_SCRIPT)
    script.chmod(0o755)
    return script
