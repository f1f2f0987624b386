"""Solid benchmark: the dry cell's first steps on the coarse, medium and fine meshes.

Prints a table and writes bench/results/solid.{csv,json}: hexes, dofs, set-up time,
assembly / factorization / solve time per call, Newton iterations per step, peak memory.
Each level runs in its own process so that its peak memory is its own.

    python3 bench/solid.py [--levels coarse medium fine] [--steps 4] [--full-newton]
"""

from __future__ import annotations

import argparse
import csv
import json
import resource
import subprocess
import sys
import time
from pathlib import Path

RESULTS = Path(__file__).parent / "results"
# This file's name would shadow the `solid` package: drop bench/ from the import path.
sys.path[:] = [p for p in sys.path if Path(p or ".").resolve() != Path(__file__).parent.resolve()]


def measure(level: str, steps: int, modified: bool) -> dict:
    from orchestrator.models.solid_cell import SolidCell
    from orchestrator.problem.mesh import build_meshes
    from orchestrator.problem.scene import load_scene
    from solid import NewtonOptions, pardiso_available

    scene = load_scene(Path(__file__).parents[1] / "cases" / "default.toml", [f"numerics.mesh={level}"])
    t0 = time.perf_counter()
    meshes = build_meshes(scene.geometry, level)
    t_mesh = time.perf_counter() - t0
    cell = SolidCell(scene, meshes, NewtonOptions(modified=modified))
    t_setup = time.perf_counter() - t0 - t_mesh
    state = cell.initial_state()
    its, n_asm, n_fac, t_asm, t_fac, t_sol, n_sol = 0, 0, 0, 0.0, 0.0, 0.0, 0
    t1 = time.perf_counter()
    for k in range(1, steps + 1):
        state, info = cell.solve(state, k * scene.time_step)
        its += info.total_iterations
        n_asm += info.n_assemblies
        n_fac += info.n_factorizations
        t_asm += info.t_assembly
        t_fac += info.t_factorization
        t_sol += info.t_solve
        n_sol += info.total_iterations
    t_steps = time.perf_counter() - t1
    return {
        "level": level,
        "hexes": len(meshes.solid.hexes),
        "dofs": cell.model.ndof,
        "solver": "pardiso" if pardiso_available() else "scipy",
        "newton": "modified" if modified else "full",
        "mesh_s": t_mesh,
        "setup_s": t_setup,
        "assembly_s": t_asm / max(n_asm, 1),
        "factorization_s": t_fac / max(n_fac, 1),
        "solve_s": t_sol / max(n_sol, 1),
        "factorizations": n_fac,
        "newton_per_step": its / steps,
        "step_s": t_steps / steps,
        "peak_mem_MiB": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024,
    }


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--levels", nargs="+", default=["coarse", "medium", "fine"])
    p.add_argument("--steps", type=int, default=4, help="dry-cell steps (of 36 per cycle)")
    p.add_argument("--full-newton", action="store_true", help="refactor every iteration")
    p.add_argument("--child", help=argparse.SUPPRESS)
    a = p.parse_args()
    if a.child:
        print(json.dumps(measure(a.child, a.steps, not a.full_newton)))
        return
    rows = []
    for level in a.levels:
        cmd = [sys.executable, __file__, "--child", level, "--steps", str(a.steps)]
        if a.full_newton:
            cmd.append("--full-newton")
        out = subprocess.run(cmd, check=True, capture_output=True, text=True).stdout
        rows.append(json.loads(out.strip().splitlines()[-1]))
    cols = [
        "level",
        "hexes",
        "dofs",
        "solver",
        "newton",
        "setup_s",
        "assembly_s",
        "factorization_s",
        "solve_s",
        "factorizations",
        "newton_per_step",
        "step_s",
        "peak_mem_MiB",
    ]
    print(" | ".join(f"{c:>15}" for c in cols))
    for r in rows:
        print(" | ".join(f"{r[c]:>15.3g}" if isinstance(r[c], float) else f"{r[c]:>15}" for c in cols))
    RESULTS.mkdir(exist_ok=True)
    with (RESULTS / "solid.csv").open("w", newline="") as f:
        w = csv.DictWriter(f, list(rows[0]))
        w.writeheader()
        w.writerows(rows)
    (RESULTS / "solid.json").write_text(json.dumps(rows, indent=2))


if __name__ == "__main__":
    main()
