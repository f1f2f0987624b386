"""Extremes of the 3D coupled run (issue 6 part 4): each case ends in a result or a clear diagnosis.

The cases (``EXTREMES``) start from ``cases/default.toml`` (A/H = -0.0125, omega = 20 pi
rad/s, mu = 4.5 Pa s, matrix nu = 0.4995) and push one thing at a time:

- omega*mu over four decades, 0.1 pi ... 1000 pi Pa (mu = 0.005 ... 50 Pa s at 20 pi rad/s);
- |A/H| up to and past side-wall contact (-0.02, -0.03, -0.05 at omega*mu = 1000 pi Pa):
  the run must stop with status ``closed`` and where/when, before the fluid mesh inverts;
- matrix nu = 0.4999;
- 8, 12 and 144 steps per cycle;
- Reynolds number ~ 1 (omega = 200 pi rad/s, mu = 0.03 Pa s: Re = rho |A| omega H / mu = 1.0).

Each case is a real run (``openfoam_run(...).run()``, no VTU output) in its own process with
a wall-clock budget, on ``--level`` (draft by default) for ``--cycles`` cycles (default 1.25,
so that Sigma has a full cycle) at ``--steps-per-cycle`` unless the case sets its own. A
failing run is a result: its status and the first line of its reason are kept.

Printed: case, status, Sigma, energy balance error, coupling iterations per step, steps
done / requested, worst side-wall closure, wall time, reason. Written:
bench/results/extremes.{csv,json} (rows of cases not run this time are kept).

    python3 bench/extremes.py [--level draft|coarse] [--cycles 1.25] [--steps-per-cycle 24]
                              [--only NAME ...] [--budget 1800] [--keep]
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

from _common import fmt, merge_json, print_table, run_budgeted, write_csv
from _common import to_float as _f

RESULTS = Path(__file__).parent / "results"
SCENE = Path(__file__).resolve().parents[1] / "cases" / "default.toml"
# bench/solid.py would shadow the `solid` package: drop bench/ from the import path.
sys.path[:] = [p for p in sys.path if Path(p or ".").resolve() != Path(__file__).parent.resolve()]
os.environ.setdefault("WM_PROJECT_DIR", "/usr/share/openfoam")

#: name -> (scene overrides, expected status). omega = 20 pi rad/s unless set.
EXTREMES: dict[str, tuple[list[str], str]] = {
    "omega_mu=0.1pi": (["fluid.mu=0.005"], "finished"),
    "omega_mu=1pi": (["fluid.mu=0.05"], "finished"),
    "omega_mu=10pi": (["fluid.mu=0.5"], "finished"),
    "omega_mu=100pi": (["fluid.mu=5.0"], "finished"),
    "omega_mu=1000pi": (["fluid.mu=50.0"], "closed"),
    "A/H=-0.02": (["loading.amplitude_ratio=-0.02"], "closed"),
    "A/H=-0.02,omega_mu=1000pi": (["loading.amplitude_ratio=-0.02", "fluid.mu=50.0"], "closed"),
    "A/H=-0.03,omega_mu=1000pi": (["loading.amplitude_ratio=-0.03", "fluid.mu=50.0"], "closed"),
    "A/H=-0.05,omega_mu=1000pi": (["loading.amplitude_ratio=-0.05", "fluid.mu=50.0"], "closed"),
    "nu_matrix=0.4999": (["matrix.nu=0.4999"], "finished"),
    "steps=8": (["numerics.steps_per_cycle=8"], "finished"),
    "steps=12": (["numerics.steps_per_cycle=12"], "finished"),
    "steps=144": (["numerics.steps_per_cycle=144"], "finished"),
    "Re=1": (["loading.omega=628.3185307179587", "fluid.mu=0.03"], "finished"),
}


def measure(name: str, level: str, cycles: float, steps_per_cycle: int, out: Path) -> dict:
    """Run one case in ``out``; the row of the table."""
    import numpy as np

    from orchestrator.models.driver import RunFailed
    from orchestrator.models.fsi import openfoam_run
    from orchestrator.outputs.history import read_history
    from orchestrator.problem.pi_groups import pi_groups
    from orchestrator.problem.scene import load_scene

    overrides, expected = EXTREMES[name]
    base = [
        f"numerics.mesh={level}",
        f"numerics.cycles={cycles!r}",
        f"numerics.steps_per_cycle={steps_per_cycle}",
        "numerics.vtu_interval=0",
    ]
    scene = load_scene(SCENE, base + overrides)
    t0 = time.perf_counter()
    status, reason = "finished", ""
    try:
        summary = openfoam_run(scene, out).run(progress=False).summary
    except RunFailed as exc:
        reason = str(exc).splitlines()[0]
        summary = json.loads((out / "summary.json").read_text())
        status = summary.get("status", "failed")
    wall = time.perf_counter() - t0
    h = read_history(out / "history.csv")
    its = np.asarray(h["coupling_iterations"][1:], float)
    return {
        "case": name,
        "level": level,
        "overrides": " ".join(overrides),
        "expected": expected,
        "status": status,
        "as_expected": status == expected,
        "sigma": _f(summary.get("efficiency")),
        "energy_balance_error": _f(summary.get("energy_balance_error")),
        "its_per_step": float(its.mean()) if its.size else math.nan,
        "its_max": int(its.max()) if its.size else 0,
        "steps_done": int(summary.get("steps", len(its))),
        "steps_requested": scene.n_steps,
        "closure_max": _f(summary.get("closure_max")),
        "omega_mu_pi": scene.loading.omega * scene.fluid.mu / math.pi,
        "reynolds": pi_groups(scene).reynolds,
        "wall_s": wall,
        "reason": reason,
    }


def run_child(name: str, a) -> dict:
    """One case in its own process (and session, so a budget kill takes OpenFOAM along)."""
    out = Path(tempfile.mkdtemp(prefix="bench-extremes-"))
    cmd = [
        sys.executable,
        __file__,
        "--child",
        name,
        "--out",
        str(out),
        "--level",
        a.level,
        "--cycles",
        repr(a.cycles),
        "--steps-per-cycle",
        str(a.steps_per_cycle),
    ]
    t0 = time.perf_counter()
    row = {
        "case": name,
        "level": a.level,
        "overrides": " ".join(EXTREMES[name][0]),
        "expected": EXTREMES[name][1],
        "as_expected": False,
    }
    code, stdout, _ = run_budgeted(cmd, a.budget)
    if code == 0:
        row = json.loads(stdout.strip().splitlines()[-1])
    elif code is None:
        row |= {
            "status": "timeout",
            "wall_s": time.perf_counter() - t0,
            "reason": f"stopped by --budget {a.budget:.0f} s",
        }
    else:
        row |= {
            "status": "error",
            "wall_s": time.perf_counter() - t0,
            "reason": f"bench child exited with code {code} (a traceback: a bug)",
        }
    if a.keep:
        row["out"] = str(out)
    else:
        shutil.rmtree(out, ignore_errors=True)
    return row


COLUMNS = [
    "case",
    "status",
    "sigma",
    "energy_balance_error",
    "its_per_step",
    "steps_done",
    "steps_requested",
    "closure_max",
    "wall_s",
    "reason",
]


def save(rows: list[dict]) -> None:
    """Write the rows, keeping earlier rows of cases (at a level) not run this time."""
    RESULTS.mkdir(exist_ok=True)
    rows = merge_json(RESULTS / "extremes.json", rows, key=lambda r: (r.get("case"), r.get("level")))
    write_csv(RESULTS / "extremes.csv", rows)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--level", default="draft", choices=["draft", "coarse", "medium", "fine"])
    p.add_argument("--cycles", type=float, default=1.25, help="load cycles per case")
    p.add_argument(
        "--steps-per-cycle",
        type=int,
        default=24,
        help="time steps per cycle (cases that set their own keep theirs)",
    )
    p.add_argument("--only", nargs="+", metavar="NAME", choices=list(EXTREMES), help="run only these cases")
    p.add_argument("--budget", type=float, default=1800.0, help="wall seconds per case at most")
    p.add_argument("--keep", action="store_true", help="keep the run directories")
    p.add_argument("--child", help=argparse.SUPPRESS)
    p.add_argument("--out", help=argparse.SUPPRESS)
    a = p.parse_args()
    if a.child:
        row = measure(a.child, a.level, a.cycles, a.steps_per_cycle, Path(a.out))
        print(json.dumps(row, default=float))
        return
    rows = []
    for name in a.only or list(EXTREMES):
        row = run_child(name, a)
        rows.append(row)
        print(
            f"[{time.strftime('%H:%M:%S')}] {name}: {row.get('status')}, "
            f"{row.get('steps_done')}/{row.get('steps_requested')} steps, "
            f"{fmt(row.get('wall_s'))} s",
            file=sys.stderr,
            flush=True,
        )
        save(rows)
    # reasons cut to 110 characters (the JSON has them whole)
    print_table(rows, COLUMNS, cut={"reason": 110})
    surprises = [r["case"] for r in rows if not r.get("as_expected")]
    if surprises:
        print(f"\nnot as expected: {', '.join(surprises)}")


if __name__ == "__main__":
    main()
