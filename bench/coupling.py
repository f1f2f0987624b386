"""Coupling benchmark: iterations and wall time per step per acceleration, fluid/solid/other split.

Issue 4 section 6: at each mesh level and for each Picard acceleration, the default scene
runs its first ``--steps`` time steps (default 9: the first quarter cycle at 36 steps per
cycle, the loading ramp) as a real coupled run (``openfoam_run(...).run()``, no VTU output,
in a temporary directory). Reported per run: coupling iterations per step (mean / max),
wall time per step split into the fluid solver, the solid solver and everything else
(goal: other < 15 % of the wall time), seconds per fluid run, and the last step's
stress_avg and p_center with their relative difference to the IQN-ILS run at the same
level and step (the methods must agree where they converge). A run that stops (constant
relaxation diverging, say) is a result too: its status and the steps it reached are kept.

``--full`` instead runs the whole default point (1.5 cycles, IQN-ILS) at each level in
``--levels`` and prints Sigma, mean iterations, wall time and the split ("one coarse
Sigma point in a few minutes").

Each run is its own process (``--budget`` seconds at most; a run stopped by the budget
reports the steps its history reached, status "timeout"). Results go to
bench/results/coupling.{csv,json}: rows of the other study (steps / full) already there
are kept.

    python3 bench/coupling.py [--levels coarse medium] [--methods iqn-ils aitken constant]
                              [--steps 9] [--level-steps medium=4] [--relaxation 0.5]
                              [--budget 1800] [--full]
"""

from __future__ import annotations

import argparse
import json
import math
import os
import shutil
import sys
import tempfile
import time
from pathlib import Path

from _common import merge_json, print_table, run_budgeted, write_csv
from _common import to_float as _f

RESULTS = Path(__file__).parent / "results"
SCENE = Path(__file__).resolve().parents[1] / "cases" / "default.toml"
# bench/solid.py would shadow the `solid` package: drop bench/ from the import path.
sys.path[:] = [p for p in sys.path if Path(p or ".").resolve() != Path(__file__).parent.resolve()]
os.environ.setdefault("WM_PROJECT_DIR", "/usr/share/openfoam")


def _timed(fn, acc: dict, key: str):
    """Wrap ``fn`` so that its calls are counted and timed into ``acc[key]`` = [calls, s]."""
    acc[key] = [0, 0.0]

    def wrapper(*args, **kwargs):
        t0 = time.perf_counter()
        try:
            return fn(*args, **kwargs)
        finally:
            acc[key][0] += 1
            acc[key][1] += time.perf_counter() - t0

    return wrapper


def measure(level: str, method: str, steps: int | None, relaxation: float, out: Path) -> dict:
    """One coupled run in ``out``; ``steps`` None: the default scene's whole length."""
    import numpy as np

    from orchestrator.models.driver import RunFailed
    from orchestrator.models.fsi import openfoam_run
    from orchestrator.outputs.history import read_history

    overrides = [f"numerics.mesh={level}", f"coupling.method={method}", "numerics.vtu_interval=0"]
    if method == "constant":
        overrides += [f"coupling.relaxation={relaxation}", "coupling.max_iterations=50"]
    from orchestrator.problem.scene import load_scene

    scene = load_scene(SCENE, overrides)
    if steps is not None:
        scene = load_scene(SCENE, overrides + [f"numerics.cycles={steps / scene.numerics.steps_per_cycle!r}"])
        assert scene.n_steps == steps, (scene.n_steps, steps)

    t0 = time.perf_counter()
    run = openfoam_run(scene, out)
    t_setup = time.perf_counter() - t0
    # Count and time the pieces (instance attributes only; the library is untouched).
    calls: dict = {}
    run.fluid.step = _timed(run.fluid.step, calls, "fluid_runs")
    run.solid.step = _timed(run.solid.step, calls, "solid_solves")
    run.fluid.accept = _timed(run.fluid.accept, calls, "fluid_accept")
    run._save_checkpoint = _timed(run._save_checkpoint, calls, "checkpoint")
    run._record = _timed(run._record, calls, "record")
    run.accelerator.next_iterate = _timed(run.accelerator.next_iterate, calls, "accelerator")

    status, reason, summary = "finished", "", {}
    t1 = time.perf_counter()
    try:
        summary = run.run(progress=False).summary
    except RunFailed as exc:
        reason = str(exc).splitlines()[0]
        try:
            summary = json.loads((out / "summary.json").read_text())
            status = summary.get("status", "failed")
        except (OSError, ValueError):
            status = "failed"
    t_run = time.perf_counter() - t1

    h = read_history(out / "history.csv")
    done = int(run.step)
    its = np.asarray(h["coupling_iterations"][1:], float)
    tm = run.timers
    # A stopped run's failing step is in the fluid/solid timers but not in timers.total:
    # then the whole run() wall time is the total and the failing step counts as a step.
    total = tm.total if status == "finished" else t_run
    timed_steps = done + (status != "finished")
    fluid, solid = tm.fluid, tm.solid
    other = total - fluid - solid
    per = max(timed_steps, 1)
    row = {
        "study": "steps" if steps is not None else "full",
        "level": level,
        "method": method,
        "relaxation": scene.coupling.relaxation,
        "solid_hexes": len(run.solid.mesh.hexes),
        "fluid_cells": len(run.fluid.runner.case.mesh.cells),
        "interface_nodes": len(run.solid.nodes),
        "steps_requested": scene.n_steps,
        "steps_done": done,
        "status": status,
        "iters_mean": float(its.mean()) if its.size else math.nan,
        "iters_max": int(its.max()) if its.size else 0,
        "step_s": total / per,
        "fluid_s_step": fluid / per,
        "solid_s_step": solid / per,
        "other_s_step": other / per,
        "other_pct": 100.0 * other / total if total > 0 else math.nan,
        "fluid_s_run": calls["fluid_runs"][1] / max(calls["fluid_runs"][0], 1),
        "fluid_runs": calls["fluid_runs"][0],
        "solid_solves": calls["solid_solves"][0],
        "setup_s": t_setup,
        "run_wall_s": t_run,
        "total_s": total,
        "fluid_s": fluid,
        "solid_s": solid,
        "other_s": other,
        "other_parts_s": {
            k: v[1] for k, v in calls.items() if k in ("fluid_accept", "checkpoint", "record", "accelerator")
        },
        "stress_avg": float(h["stress_avg"][-1]),
        "p_center": _f(h["p_center"][-1]),
        "stress_avg_steps": [float(v) for v in h["stress_avg"]],
        "p_center_steps": [_f(v) for v in h["p_center"]],
        "sigma": _f(summary.get("efficiency", math.nan)),
        "reason": reason,
    }
    return row


def partial_row(level: str, method: str, steps: int | None, out: Path, wall: float) -> dict:
    """What a run stopped by the budget reached, from its history file."""
    import numpy as np

    from orchestrator.outputs.history import read_history

    row = {
        "study": "steps" if steps is not None else "full",
        "level": level,
        "method": method,
        "status": "timeout",
        "steps_requested": steps,
        "run_wall_s": wall,
        "reason": f"stopped by the --budget after {wall:.0f} s",
    }
    try:
        h = read_history(out / "history.csv")
    except (OSError, ValueError, KeyError):
        return row | {"steps_done": 0}
    its = np.asarray(h["coupling_iterations"][1:], float)
    wt = np.asarray(h["wall_time_s"][1:], float)
    done = len(its)
    row |= {
        "steps_done": done,
        "iters_mean": float(its.mean()) if done else math.nan,
        "iters_max": int(its.max()) if done else 0,
        "step_s": float(wt.mean()) if done else math.nan,
        "stress_avg": float(h["stress_avg"][-1]),
        "p_center": _f(h["p_center"][-1]),
        "stress_avg_steps": [float(v) for v in h["stress_avg"]],
        "p_center_steps": [_f(v) for v in h["p_center"]],
    }
    return row


def run_child(level: str, method: str, steps: int | None, a) -> dict:
    out = Path(tempfile.mkdtemp(prefix=f"bench-coupling-{level}-{method}-"))
    cmd = [
        sys.executable,
        __file__,
        "--child",
        level,
        method,
        "--out",
        str(out),
        "--relaxation",
        str(a.relaxation),
    ]
    if steps is not None:
        cmd += ["--steps", str(steps)]
    t0 = time.perf_counter()
    code, stdout, _ = run_budgeted(cmd, a.budget)
    if code == 0:
        row = json.loads(stdout.strip().splitlines()[-1])
    else:  # an error, or the budget stopped it (status "timeout")
        row = partial_row(level, method, steps, out, time.perf_counter() - t0)
        if code is not None:
            row |= {"status": "error", "reason": f"child exit {code}"}
    if not a.keep:
        shutil.rmtree(out, ignore_errors=True)
    else:
        row["out"] = str(out)
    return row


def add_agreement(rows: list[dict]) -> None:
    """Relative difference of the last step's stress_avg / p_center to IQN-ILS at that step."""
    for r in rows:
        ref = next(
            (
                q
                for q in rows
                if q["level"] == r["level"] and q["method"] == "iqn-ils" and q["study"] == r["study"]
            ),
            None,
        )
        r["d_stress_rel"] = r["d_p_center_rel"] = math.nan
        if ref is None or "stress_avg_steps" not in r or "stress_avg_steps" not in ref:
            continue
        k = len(r["stress_avg_steps"]) - 1
        if k < 1 or k >= len(ref["stress_avg_steps"]):
            continue
        for key, col in (("d_stress_rel", "stress_avg_steps"), ("d_p_center_rel", "p_center_steps")):
            x, y = r[col][k], ref[col][k]
            r[key] = abs(x - y) / abs(y) if y else math.nan


def save(rows: list[dict]) -> None:
    """Write the rows, keeping the rows of the other study from an earlier run."""
    RESULTS.mkdir(exist_ok=True)
    rows = merge_json(RESULTS / "coupling.json", rows, key=lambda r: r.get("study"))
    write_csv(
        RESULTS / "coupling.csv",
        [
            {
                k: (json.dumps(v) if isinstance(v, dict) else v)
                for k, v in r.items()
                if not k.endswith("_steps")
            }
            for r in rows
        ],
    )


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--levels", nargs="+", default=["coarse", "medium"])
    p.add_argument("--methods", nargs="+", default=["iqn-ils", "aitken", "constant"])
    p.add_argument("--steps", type=int, default=9, help="time steps per run (of 36 per cycle)")
    p.add_argument(
        "--level-steps",
        nargs="*",
        default=[],
        metavar="LEVEL=N",
        help="per-level steps, e.g. medium=4 (overrides --steps for that level)",
    )
    p.add_argument("--relaxation", type=float, default=0.5, help="constant relaxation factor")
    p.add_argument("--budget", type=float, default=1800.0, help="wall seconds per run at most")
    p.add_argument(
        "--full", action="store_true", help="the whole default point (1.5 cycles, IQN-ILS) per level instead"
    )
    p.add_argument("--keep", action="store_true", help="keep the run directories")
    p.add_argument("--child", nargs=2, help=argparse.SUPPRESS)
    p.add_argument("--out", help=argparse.SUPPRESS)
    a = p.parse_args()
    if a.child:
        steps = a.steps if "--steps" in sys.argv else None
        print(json.dumps(measure(*a.child, steps, a.relaxation, Path(a.out)), default=float))
        return
    level_steps = {k: int(v) for k, v in (s.split("=", 1) for s in a.level_steps)}
    rows = []
    plan = (
        [(lv, "iqn-ils", None) for lv in a.levels]
        if a.full
        else [(lv, m, level_steps.get(lv, a.steps)) for lv in a.levels for m in a.methods]
    )
    for level, method, steps in plan:
        t0 = time.perf_counter()
        row = run_child(level, method, steps, a)
        rows.append(row)
        print(
            f"[{time.strftime('%H:%M:%S')}] {level} {method}: {row['status']}, "
            f"{row.get('steps_done')} steps, {time.perf_counter() - t0:.0f} s"
            + (f" ({row['reason']})" if row.get("reason") else ""),
            file=sys.stderr,
            flush=True,
        )
    add_agreement(rows)
    if a.full:
        cols = [
            "level",
            "method",
            "solid_hexes",
            "fluid_cells",
            "steps_done",
            "status",
            "sigma",
            "iters_mean",
            "iters_max",
            "total_s",
            "step_s",
            "fluid_s_step",
            "solid_s_step",
            "other_s_step",
            "other_pct",
            "fluid_s_run",
            "setup_s",
        ]
    else:
        cols = [
            "level",
            "method",
            "solid_hexes",
            "fluid_cells",
            "steps_done",
            "status",
            "iters_mean",
            "iters_max",
            "step_s",
            "fluid_s_step",
            "solid_s_step",
            "other_s_step",
            "other_pct",
            "fluid_s_run",
            "stress_avg",
            "p_center",
            "d_stress_rel",
            "d_p_center_rel",
        ]
    print_table(rows, cols, right=True)
    print(
        "\nother (s per run): "
        + "; ".join(
            f"{r['level']} {r['method']}: " + ", ".join(f"{k} {v:.2f}" for k, v in r["other_parts_s"].items())
            for r in rows
            if "other_parts_s" in r
        )
    )
    save(rows)


if __name__ == "__main__":
    main()
