"""The dry cell: the solid alone (cavity at zero pressure) through the reference load cycle."""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from tqdm import tqdm

from orchestrator.models.driver import RUN_COLUMNS
from orchestrator.models.solid_cell import SolidCell
from orchestrator.outputs.history import History
from orchestrator.outputs.layout import HISTORY_FILE, SCENE_FILE, SOLID_SERIES
from orchestrator.outputs.vtk_series import VtuSeries
from orchestrator.problem.mesh import scene_meshes
from orchestrator.problem.scene import Scene, write_scene

log = logging.getLogger(__name__)

#: The run's columns less those of the fluid and of the coupling.
DRY_COLUMNS = tuple(
    c
    for c in RUN_COLUMNS
    if c
    not in ("p_center", "v_exit", "exit_flow_rate", "fluid_work", "coupling_iterations", "coupling_residual")
)


@dataclass(frozen=True)
class DryResult:
    n_steps: int
    wall_time_s: float
    max_abs_stress: float
    max_cavity_volume_change: float
    history_path: Path
    vtu_series: Path


def run_dry_cell(scene: Scene, out: str | Path, progress: bool = True) -> DryResult:
    """Run the dry cell and write ``history.csv``, the solid VTU series and the scene.

    Parameters
    ----------
    scene : validated scene; its loading, mesh level and steps are used.
    out : output directory (created).
    progress : show a progress bar on stderr.
    """
    start = time.perf_counter()
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    write_scene(scene, out / SCENE_FILE)
    meshes = scene_meshes(scene)
    cell = SolidCell(scene, meshes)
    history = History(out / HISTORY_FILE, DRY_COLUMNS)
    mesh = meshes.solid
    series = VtuSeries(out, SOLID_SERIES, mesh.points, mesh.hexes, {"region": mesh.region})
    interval = scene.numerics.vtu_interval
    log.info("dry cell: %d hexes, %d dofs, %d steps", len(mesh.hexes), cell.model.ndof, scene.n_steps)

    state = cell.initial_state()
    stresses, volumes = [], []
    bar = tqdm(range(scene.n_steps + 1), desc="dry cell", unit="step", disable=not progress)
    for step in bar:
        t0 = time.perf_counter()
        iterations = 0
        if step > 0:
            state, info = cell.solve(state, step * scene.time_step)
            iterations = info.total_iterations
        row = cell.observe(state) | {
            "step": step,
            "newton_iterations": iterations,
            "wall_time_s": time.perf_counter() - t0,
        }
        history.append({k: row[k] for k in DRY_COLUMNS})
        stresses.append(row["stress_avg"])
        volumes.append(row["cavity_volume"])
        if interval and step % interval == 0:
            series.write(step, state.t, {"displacement": cell.model.vertex_values(state.u)})
        bar.set_postfix(strain=f"{row['strain']:.4f}", newton=iterations)
    return DryResult(
        n_steps=scene.n_steps,
        wall_time_s=time.perf_counter() - start,
        max_abs_stress=float(np.max(np.abs(stresses))),
        max_cavity_volume_change=float(np.max(np.abs(np.array(volumes) / cell.cavity_volume0 - 1))),
        history_path=history.path,
        vtu_series=series.pvd,
    )
