"""Size of the coupled solid's factor per mesh level: PARDISO's symbolic analysis of K_ff.

For each level the default scene's solid cell is built as a coupled run builds it (the
cell's meshes, the scene's elements and materials, the cell's fixed dofs) and PARDISO
analyses the free-free block's pattern (Cholesky, ``mtype 2``, the solver's own
``iparm``; values do not enter the analysis). Reported per level: free dofs, nonzeros of
K_ff's upper triangle and of the factor (``iparm(18)``), PARDISO's memory estimate
(``max(iparm(15), iparm(16) + iparm(17))``, the factorisation's and the solve's), the
setup and analysis times and the process's peak resident memory. Measured, not timed:
the numbers are those of the pattern, so a loaded machine does not change them.

    python3 bench/factor_size.py [--levels coarse medium]

Written: bench/results/factor_size.{csv,json} (rows of other levels from earlier runs kept).
"""

from __future__ import annotations

import argparse
import resource
import sys
import time
from pathlib import Path

import numpy as np
from _common import merge_json, print_table, write_csv

RESULTS = Path(__file__).parent / "results"
SCENE = Path(__file__).resolve().parents[1] / "cases" / "default.toml"
# bench/solid.py would shadow the `solid` package: drop bench/ from the import path.
sys.path[:] = [p for p in sys.path if Path(p or ".").resolve() != Path(__file__).parent.resolve()]

COLUMNS = ["level", "free_dofs", "nnz_k", "nnz_factor", "memory_gb", "setup_s", "analysis_s", "max_rss_gb"]


def measure(level: str) -> dict:
    import solid
    from orchestrator.models.solid_cell import ZERO_DISPLACEMENT, elements, materials
    from orchestrator.problem.mesh import scene_meshes
    from orchestrator.problem.scene import load_scene
    from solid.linalg import _new_pardiso

    t0 = time.perf_counter()
    scene = load_scene(SCENE, [f"numerics.mesh={level}"])
    mesh = scene_meshes(scene).solid
    model = solid.SolidModel(mesh.points, mesh.hexes, mesh.region, materials(scene), element=elements(scene))
    pairs = [*ZERO_DISPLACEMENT, ("top", 1)]
    fixed = np.unique(
        np.concatenate([solid.node_dofs(model.face_nodes(mesh.facets[n]), [c]) for n, c in pairs])
    )
    pattern = solid.StaticSolver(model, fixed, solid.NewtonOptions()).engine.pattern
    A = pattern.ff.matrix(np.ones(pattern.ff.nnz))
    t1 = time.perf_counter()
    ps = _new_pardiso(2)
    ps.set_iparm(18, -1)  # report the factor's nonzeros
    ps.set_phase(11)
    ps._call_pardiso(A, np.zeros((A.shape[0], 1)))
    t2 = time.perf_counter()
    peak, permanent, numeric = (ps.get_iparm(i) for i in (15, 16, 17))  # KB
    row = {
        "level": level,
        "free_dofs": A.shape[0],
        "nnz_k": A.nnz,
        "nnz_factor": ps.get_iparm(18),
        "memory_gb": max(peak, permanent + numeric) * 1e3 / 1e9,
        "setup_s": t1 - t0,
        "analysis_s": t2 - t1,
        "max_rss_gb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1e3 / 1e9,
    }
    ps.free_memory(everything=True)
    return row


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument(
        "--levels", nargs="+", default=["coarse", "medium"], choices=["draft", "coarse", "medium", "fine"]
    )
    a = p.parse_args()
    rows = [measure(level) for level in a.levels]
    print_table(rows, COLUMNS)
    RESULTS.mkdir(exist_ok=True)
    write_csv(
        RESULTS / "factor_size.csv", merge_json(RESULTS / "factor_size.json", rows, key=lambda r: r["level"])
    )


if __name__ == "__main__":
    main()
