"""The dry cell's mesh convergence per element family, against its own extrapolated limit.

The default cell without fluid, compressed to 2.5 % strain (top displacement -0.025 H/2),
is a plane-strain problem (u_z = 0 at both tube ends, nothing varies along z), so one
section of the slice model's solid gives the 3D dry cell's values exactly. For each element
family and each refinement factor r of a level (every cell count of the level times r), it
reports the peak average stress (top force / top area), the worst side-wall closure and the
relative cavity-area change. From three factors r1 < r2 < r3 it estimates the observed order
p (h ~ 1/r) and the Richardson limit, and each level's error against the limit of the
``--reference`` family (hex2: hex1's three factors are not yet in the asymptotic range).

An element entry is a family (tube and matrix) or ``TUBE/MATRIX`` (e.g. ``hex2/hexs2``).

    python3 bench/dry_section.py [--elements hex1,hex2,hex2/hexs2] [--level coarse] [--factors 1,2,3]
                                 [--levels draft,coarse,medium,fine]

Written: bench/results/dry_section.{csv,json}.
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import sys
import time
from pathlib import Path

import numpy as np
from _common import element_overrides, merge_json, print_table, write_csv

# bench/solid.py would shadow the solid package
sys.path[:] = [p for p in sys.path if Path(p or ".").resolve() != Path(__file__).parent.resolve()]

from scipy.optimize import brentq  # noqa: E402

import orchestrator.problem.mesh as mesh  # noqa: E402
from orchestrator.models.slice import CrossSectionModel  # noqa: E402
from orchestrator.problem.scene import load_scene  # noqa: E402

RESULTS = Path(__file__).resolve().parent / "results"
STRAIN = 0.025
INCREMENTS = 5
QUANTITIES = ("stress", "closure", "area_change")


def section_values(scene, lv: mesh.MeshLevel) -> dict[str, float]:
    """Peak stress (Pa), closure (1) and cavity-area change (1) of the dry section at STRAIN."""
    mesh.LEVELS["_bench"] = lv  # build_section_meshes takes a level name
    try:
        meshes = mesh.build_section_meshes(scene.geometry, "_bench")
    finally:
        del mesh.LEVELS["_bench"]
    t0 = time.perf_counter()
    sec = CrossSectionModel(scene, meshes)
    state = sec.initial_state()
    a0 = sec.observe(state, 0.0)["area"]
    v = -STRAIN * 0.5 * scene.geometry.cell_height
    for k in range(1, INCREMENTS + 1):
        result = sec.solve(state, v * k / INCREMENTS, 0.0)
        state = result.state
    val = result.values
    return {
        # the 2D section's unknowns: x and y per node, less a mixed mesh's constrained nodes
        "free_dofs": sec.model.ndof - len(np.union1d(sec.fixed, sec.model.constrained_dofs)),
        "stress": -val["force"] / (0.5 * scene.geometry.cell_width),
        "closure": val["closure"],
        "area_change": -(val["area"] - a0) / a0,
        "time_s": time.perf_counter() - t0,
    }


def refined(lv: mesh.MeshLevel, r: int) -> mesh.MeshLevel:
    return dataclasses.replace(lv, **{f.name: r * getattr(lv, f.name) for f in dataclasses.fields(lv)})


def observed_order(f: list[float], r: list[int]) -> tuple[float, float]:
    """Order p and limit of f(h) = f0 + C h^p through three values at h = 1/r."""
    h = [1.0 / x for x in r]
    d12, d23 = f[0] - f[1], f[1] - f[2]
    if d12 == 0 or d23 == 0 or (d12 > 0) != (d23 > 0):
        return math.nan, math.nan

    def g(p):
        return (h[0] ** p - h[1] ** p) / (h[1] ** p - h[2] ** p) - d12 / d23

    try:
        p = brentq(g, 0.05, 8.0)
    except ValueError:
        return math.nan, math.nan
    C = d12 / (h[0] ** p - h[1] ** p)
    return p, f[0] - C * h[0] ** p


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--elements", default="hex1,hex2")
    ap.add_argument("--level", default="coarse", help="the level refined by --factors")
    ap.add_argument("--factors", default="1,2,3", help="three refinement factors of --level")
    ap.add_argument("--levels", default="draft,coarse,medium,fine", help="named levels to compare")
    ap.add_argument(
        "--reference", default="hex2", help="the element whose extrapolated limit every error is taken from"
    )
    args = ap.parse_args()
    factors = [int(x) for x in args.factors.split(",")]
    rows, summary = [], []
    for el in args.elements.split(","):
        scene = load_scene("cases/default.toml", element_overrides(el))
        fam = []
        for r in factors:
            vals = section_values(scene, refined(mesh.LEVELS[args.level], r))
            fam.append(vals)
            rows.append({"element": el, "mesh": f"{args.level} x{r}", **vals})
            print(f"{el} {args.level} x{r}: {vals}", flush=True)
        for q in QUANTITIES:
            p, f0 = observed_order([v[q] for v in fam], factors)
            summary.append({"element": el, "quantity": q, "order": p, "limit": f0})
        for name in args.levels.split(","):
            vals = section_values(scene, mesh.LEVELS[name])
            rows.append({"element": el, "mesh": name, **vals})
    # one limit for all: the families converge to the same solution, the reference's best
    limits = {s["quantity"]: s["limit"] for s in summary if s["element"] == args.reference}
    for row in rows:
        for q in QUANTITIES:
            row[f"{q}_error"] = row[q] / limits[q] - 1.0 if q in limits else math.nan
    cols = ["element", "mesh", "free_dofs", "time_s"]
    cols += [c for q in QUANTITIES for c in (q, f"{q}_error")]
    print_table(rows, cols, right=True)
    print()
    print_table(summary, ["element", "quantity", "order", "limit"], right=True)
    RESULTS.mkdir(exist_ok=True)
    write_csv(RESULTS / "dry_section.csv", rows, cols)
    merge_json(
        RESULTS / "dry_section.json",
        rows + summary,
        key=lambda r: (r["element"], r.get("mesh"), r.get("quantity")),
    )


if __name__ == "__main__":
    main()
