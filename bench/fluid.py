"""Benchmark of the fluid case: start-up vs per-step cost, ascii vs binary, pressure solvers,
and the accuracy of one squeeze step against the same step converged.

Run ``python bench/fluid.py`` (``--quick`` for the small meshes only; ``--study accuracy``
or ``--study cost`` for one part). Prints tables and writes ``bench/results/fluid.csv``
and ``fluid.json`` (``fluid_accuracy.*`` for the accuracy study). All ratios come from
one run, side by side on the same machine.

Accuracy study: the default scene's fluid (rho 970 kg/m^3, mu 4.5 Pa s, dt = T/36) in
the box cavity, the wall squeezing the gap by 0.3 sin(omega t) of the half gap (more at
z = 0 than at the exit), the mesh moved by the orchestrator's harmonic extension. After 3
steps, step 4 is run with each setting and compared with step 4 converged by
``REFERENCE_LOOPS`` outer loops: exit flow and centre pressure. ``step s`` is the run's
wall time less its start-up (a run of 0 steps); settings are interleaved, best of
``--repeat``. The quasi-steady row (``CaseConfig.inertia = False``) times a rerun of step 4
that goes on from a first run with the wall ``PRIMING`` short of its place.

Method: for a case (mesh, format, solver), after one step through the runner, pimpleFoam
restarts from that step's output (as a Picard rerun does) and runs 0 steps (start-up
only: read mesh and fields, set up function objects) or 2 steps; start-up = T0,
per step = (T2 - T0) / 2, wall clock, the best of ``--repeat`` runs (the machine may be
shared). ``cpu/step`` is from OpenFOAM's own ExecutionTime, robust to load. The wall
closes 1 % of the half gap in the first step (squeeze flow).
"""

from __future__ import annotations

import argparse
import json
import logging
import os
import re
import shutil
import subprocess
import sys
import tempfile
import time
from dataclasses import asdict, dataclass, replace
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from foam_case import layout  # noqa: E402
from foam_case.case import CaseConfig, write_case, write_case_dicts, write_control_dict  # noqa: E402
from foam_case.errors import FoamError, solver_records  # noqa: E402
from foam_case.mesh import box_mesh  # noqa: E402
from foam_case.runner import FoamRunner  # noqa: E402
from foam_case.units import FluidProperties  # noqa: E402
from orchestrator.coupling.mesh_motion import HarmonicExtension  # noqa: E402
from orchestrator.models.foam_fluid import SQUEEZE_FLOW_LOOPS  # noqa: E402

A, B, L = 5e-5, 7.5e-4, 1e-2
DT = 1e-4
SIZES = {"2k": (4, 12, 40), "10k": (8, 24, 50), "50k": (12, 40, 100)}
RESULTS = Path(__file__).resolve().parent / "results"
REFERENCE_LOOPS = 300
#: settings of the accuracy study: CaseConfig fields over the defaults
ACCURACY_SETTINGS: dict[str, dict] = {
    "before: 50 loops, PCG-DIC": {},
    "p residual 1e-5, PCG-DIC": dict(SQUEEZE_FLOW_LOOPS),
    "p residual 1e-5, GAMG-faceAreaPair": dict(SQUEEZE_FLOW_LOOPS, pressure_solver="GAMG-faceAreaPair-DIC"),
    # a quasi-steady fluid's later Picard iteration: the timed run is a rerun after one with
    # the wall PRIMING short of its place (see _step_with)
    "quasi-steady rerun, p residual 1e-5": dict(SQUEEZE_FLOW_LOOPS, inertia=False),
}
#: How far (of the wall displacement) a quasi-steady rerun's last iterate was from the wall:
#: 10 x the default coupling tolerance, a late Picard iteration's distance; 1e-2 is an early one.
PRIMING = 1e-3
log = logging.getLogger("bench.fluid")


@dataclass
class Row:
    study: str
    cells: int
    write_format: str
    pressure_solver: str
    n_outer: int
    startup_s: float
    per_step_s: float
    cpu_per_step_s: float
    p_iterations_mean: float
    p_iterations_max: int
    status: str


def _timed_run(case_dir: Path, config: CaseConfig, start: str, n_steps: int) -> tuple[float, str, int]:
    """Run ``n_steps`` from time directory ``start`` (later ones removed first)."""
    for d in case_dir.iterdir():
        if d.name[0].isdigit() and float(d.name) > float(start):
            shutil.rmtree(d)
    shutil.rmtree(case_dir / "postProcessing", ignore_errors=True)
    write_control_dict(case_dir, config, start, float(start) + n_steps * DT, DT)
    env = {**os.environ, **layout.FOAM_ENV}
    t0 = time.perf_counter()
    out = subprocess.run([layout.SOLVER, "-case", str(case_dir)], capture_output=True, text=True, env=env)
    return time.perf_counter() - t0, out.stdout, out.returncode


def _cpu_per_step(text: str) -> float:
    """Mean CPU time of the steps after the first, from OpenFOAM's cumulative ExecutionTime."""
    cpu = [float(x) for x in re.findall(r"^ExecutionTime = (\S+) s", text, re.MULTILINE)]
    return float(np.mean(np.diff(cpu))) if len(cpu) > 1 else float("nan")


def measure(study: str, cells: tuple[int, int, int], config: CaseConfig, work: Path, repeat: int) -> Row:
    mesh = box_mesh(A, B, L, *cells)
    case = write_case(work / "case", mesh, config, overwrite=True)
    # one step through the runner: the timed runs restart from its output, like Picard reruns
    runner = FoamRunner(case)
    d = np.zeros((len(runner.wall_point_ids), 3))
    d[:, 0] = -0.01 * mesh.points[runner.wall_point_ids, 0]
    try:
        runner.step(0.0, DT, d)
        runner.accept()
    except FoamError as err:
        log.warning("first step failed: %s", err)
    start = runner.time_name
    t0 = min(_timed_run(case.case_dir, config, start, 0)[0] for _ in range(repeat))
    runs = [_timed_run(case.case_dir, config, start, 2) for _ in range(repeat)]
    t2, log2, rc = min(runs, key=lambda r: r[0])
    its = [r.iterations for r in solver_records(log2) if r.field == "p"]
    hit = any(i >= config.max_iterations for i in its)
    status = "ok" if rc == 0 and not hit else ("maxIter" if hit else f"exit {rc}")
    return Row(
        study,
        mesh.n_cells,
        config.write_format,
        config.pressure_solver,
        config.n_outer_correctors,
        t0,
        (t2 - t0) / 2,
        _cpu_per_step(log2),
        float(np.mean(its)) if its else 0.0,
        max(its, default=0),
        status,
    )


@dataclass
class AccuracyRow:
    cells: int
    setting: str
    outer_loops: int
    startup_s: float
    step_s: float
    p_iterations_mean: float
    exit_flow_error: float
    centre_pressure_error: float


def _squeeze_case(cells: tuple[int, int, int], work: Path) -> tuple:
    """A squeeze case after 3 steps: (case, motion, t_n name, t_n, dt, wall displacement)."""
    period = 0.1
    dt = period / 36
    mesh = box_mesh(A, B, L, *cells)
    config = CaseConfig(FluidProperties(970.0, 4.5), dt=dt, mesh_motion="harmonic", **SQUEEZE_FLOW_LOOPS)
    case = write_case(work / "case", mesh, config, overwrite=True)
    motion = HarmonicExtension.for_case(mesh, config)
    runner = FoamRunner(case, mesh_motion=motion)
    wall = mesh.points[runner.wall_point_ids]

    def wall_displacement(t: float) -> np.ndarray:
        d = np.zeros_like(wall)
        d[:, 0] = -0.3 * np.sin(2 * np.pi * t / period) * wall[:, 0] * (1 - 0.5 * wall[:, 2] / L)
        return d

    for k in range(3):
        runner.step(k * dt, dt, wall_displacement((k + 1) * dt))
        runner.accept()
    return case, motion, runner.time_name, runner.time, dt, wall_displacement(runner.time + dt)


def _step_with(setup: tuple, config: CaseConfig):
    """Step 4 of the squeeze case under ``config``: (result, wall time, log text)."""
    case, motion, name, t, dt, d = setup
    write_case_dicts(case.case_dir, config)
    runner = FoamRunner(replace(case, config=config), mesh_motion=motion)
    runner.resume(name, 3)
    if not config.inertia:  # the iterate the rerun goes on from
        runner.step(t, dt, (1 - PRIMING) * d)
    t0 = time.perf_counter()
    res = runner.step(t, dt, d)
    return res, time.perf_counter() - t0, res.log_path.read_text()


def measure_accuracy(cells: tuple[int, int, int], work: Path, repeat: int) -> list[AccuracyRow]:
    setup = _squeeze_case(cells, work)
    case, name = setup[0], setup[2]
    base = CaseConfig(case.config.fluid, dt=setup[4], mesh_motion="harmonic", max_iterations=5000)
    ref, _, _ = _step_with(setup, replace(base, n_outer_correctors=REFERENCE_LOOPS))
    best: dict[str, AccuracyRow] = {}
    for _ in range(repeat):
        for label, fields in ACCURACY_SETTINGS.items():
            config = replace(base, **fields)
            res, wall, text = _step_with(setup, config)
            startup = _timed_run(case.case_dir, config, name, 0)[0]
            its = [r.iterations for r in solver_records(text) if r.field == "p"]
            row = AccuracyRow(
                int(np.prod(cells)),
                label,
                res.outer_loops,
                startup,
                wall - startup,
                float(np.mean(its)),
                abs(res.exit_flow_rate / ref.exit_flow_rate - 1),
                abs(res.centre_pressure / ref.centre_pressure - 1),
            )
            if label not in best or row.step_s < best[label].step_s:
                best[label] = row
    return list(best.values())


def _accuracy_table(rows: list[AccuracyRow]) -> str:
    head = (
        f"{'cells':>7s} {'setting':36s} {'loops':>5s} {'start-up s':>10s} {'step s':>8s} "
        f"{'x faster':>8s} {'p its':>6s} {'exit flow err':>13s} {'centre p err':>12s}"
    )
    lines = [head, "-" * len(head)]
    before = {r.cells: r.step_s for r in rows if r.setting.startswith("before")}
    for r in rows:
        lines.append(
            f"{r.cells:7d} {r.setting:36s} {r.outer_loops:5d} {r.startup_s:10.3f} {r.step_s:8.3f} "
            f"{before.get(r.cells, np.nan) / r.step_s:8.2f} {r.p_iterations_mean:6.0f} "
            f"{r.exit_flow_error:13.1e} {r.centre_pressure_error:12.1e}"
        )
    return "\n".join(lines)


def _write(rows: list, stem: str) -> None:
    RESULTS.mkdir(exist_ok=True)
    with open(RESULTS / f"{stem}.csv", "w") as f:
        keys = list(asdict(rows[0]))
        f.write(",".join(keys) + "\n")
        for r in rows:
            f.write(",".join(str(v) for v in asdict(r).values()) + "\n")
    (RESULTS / f"{stem}.json").write_text(json.dumps([asdict(r) for r in rows], indent=2))
    print(f"\nwrote {RESULTS / stem}.csv and {stem}.json")


def _table(rows: list[Row]) -> str:
    head = f"{'study':10s} {'cells':>7s} {'format':7s} {'p solver':24s} {'outer':>5s} {'start-up s':>10s} {'per step s':>10s} {'cpu/step s':>10s} {'p its mean/max':>15s} status"
    lines = [head, "-" * len(head)]
    for r in rows:
        lines.append(
            f"{r.study:10s} {r.cells:7d} {r.write_format:7s} {r.pressure_solver:24s} {r.n_outer:5d} "
            f"{r.startup_s:10.3f} {r.per_step_s:10.3f} {r.cpu_per_step_s:10.3f} {r.p_iterations_mean:8.1f}/{r.p_iterations_max:<6d} {r.status}"
        )
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="2k and 10k cells only")
    parser.add_argument("--repeat", type=int, default=2, help="runs per measurement; the fastest counts")
    parser.add_argument("--study", choices=("all", "cost", "accuracy"), default="all")
    args = parser.parse_args(argv)
    if shutil.which(layout.SOLVER) is None:
        print("pimpleFoam not on PATH", file=sys.stderr)
        return 1
    sizes = {k: v for k, v in SIZES.items() if not (args.quick and k == "50k")}
    if args.study in ("all", "accuracy"):
        acc: list[AccuracyRow] = []
        with tempfile.TemporaryDirectory(prefix="macfsi-bench-") as tmp:
            for cells in sizes.values():
                acc += measure_accuracy(cells, Path(tmp), 1 if cells == SIZES["50k"] else args.repeat)
                print(_accuracy_table(acc), flush=True)
        _write(acc, "fluid_accuracy")
    if args.study == "accuracy":
        return 0
    base = CaseConfig(FluidProperties(970.0, 1.0), max_iterations=2000)
    rows: list[Row] = []
    with tempfile.TemporaryDirectory(prefix="macfsi-bench-") as tmp:
        work = Path(tmp)
        for name, cells in sizes.items():
            for fmt in ("binary", "ascii"):
                repeat = 1 if name == "50k" else args.repeat
                rows.append(measure("size", cells, replace(base, write_format=fmt), work, repeat))
                print(_table(rows[-1:]).splitlines()[-1], flush=True)
        solver_cells = SIZES["10k"]
        for solver in ("PCG-DIC", "PCG-GAMG", "GAMG", "GAMG-algebraicPair", "GAMG-algebraicPair-DIC"):
            rows.append(
                measure("p solver", solver_cells, replace(base, pressure_solver=solver), work, args.repeat)
            )
            print(_table(rows[-1:]).splitlines()[-1], flush=True)
        if "50k" in sizes:  # 5 outer loops only: a stalling solver costs 1000 iterations each
            for solver in ("PCG-DIC", "PCG-GAMG", "GAMG-algebraicPair-DIC"):
                config = replace(base, pressure_solver=solver, n_outer_correctors=5, max_iterations=1000)
                rows.append(measure("p solver", SIZES["50k"], config, work, 1))
                print(_table(rows[-1:]).splitlines()[-1], flush=True)
        for n_outer in (1, 10):  # what the outer loops cost (1: PISO-like, not converged)
            rows.append(
                measure("outer", solver_cells, replace(base, n_outer_correctors=n_outer), work, args.repeat)
            )
            print(_table(rows[-1:]).splitlines()[-1], flush=True)
    print()
    print(_table(rows))
    _write(rows, "fluid")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
