"""The same run under several versions of the code, side by side in one invocation.

Each version is a git commit (its tree exported with ``git archive`` into a temporary
directory) or ``.`` (this working tree, uncommitted changes included), optionally followed
by scene overrides of its own, ``@KEY=VALUE`` (e.g. ``.@numerics.tube_element=hex1``: keys an
older version does not know go there). The versions run
one after the other, each in its own process (``python3 -m orchestrator run``) on the
version's own copy of the scene file, so the machine's load is as alike as it gets. Per
version: wall time, its fluid / solid / other split, coupling iterations per step, steps
done, the efficiency Sigma and the energy balance error (when a full cycle was run) and the
last step's average stress
and centre pressure. ``--repeat`` runs the whole sequence again (the table keeps each run).

    python3 bench/versions.py 6f1725b . .@numerics.tube_element=hex1@numerics.matrix_element=hex1
                              [--scene cases/default.toml]
                              [--set numerics.cycles=0.25] [--set ...] [--repeat 1]
                              [--budget 3600] [--name main_job]

Written: bench/results/versions_<name>.{csv,json}.
"""

from __future__ import annotations

import argparse
import csv
import json
import sys
import tempfile
import time
from pathlib import Path

from _common import print_table, run_budgeted, source_tree, to_float, write_csv

ROOT = Path(__file__).resolve().parents[1]
RESULTS = Path(__file__).resolve().parent / "results"
COLUMNS = [
    "version",
    "commit",
    "run",
    "status",
    "steps",
    "wall_s",
    "fluid_s",
    "solid_s",
    "other_s",
    "iterations",
    "sigma",
    "energy_error",
    "stress_avg",
    "p_center",
]


def _last_row(history: Path) -> dict[str, str]:
    if not history.exists():
        return {}
    rows = list(csv.DictReader(history.open()))
    return rows[-1] if rows else {}


def run_version(tree: Path, scene: str, sets: list[str], out: Path, budget: float) -> dict:
    cmd = [sys.executable, "-m", "orchestrator", "run", str(tree / scene), "--out", str(out), "--quiet"]
    for s in sets:
        cmd += ["--set", s]
    env_cmd = ["env", f"PYTHONPATH={tree}", *cmd]
    t0 = time.perf_counter()
    code, _, err = run_budgeted(env_cmd, budget, stderr=True, cwd=tree)
    wall = time.perf_counter() - t0
    summary_file = out / "summary.json"
    summary = json.loads(summary_file.read_text()) if summary_file.exists() else {}
    split = summary.get("time_split_s", {})
    last = _last_row(out / "history.csv")
    status = "timeout" if code is None else summary.get("status", f"exit {code}")
    if code not in (0, None) and not summary:
        print(err[-2000:], file=sys.stderr)
    return {
        "status": status,
        "steps": int(to_float(last.get("step", "nan"))) if last else 0,
        "wall_s": summary.get("wall_time_s", wall),
        "fluid_s": split.get("fluid"),
        "solid_s": split.get("solid"),
        "other_s": split.get("other"),
        "iterations": summary.get("mean_coupling_iterations"),
        "sigma": summary.get("efficiency"),
        "energy_error": summary.get("energy_balance_error"),
        "stress_avg": to_float(last.get("stress_avg")),
        "p_center": to_float(last.get("p_center")),
    }


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("versions", nargs="+", help="git commits, or . for this working tree")
    p.add_argument("--scene", default="cases/default.toml", help="scene file, relative to the repository")
    p.add_argument(
        "--set", action="append", default=[], metavar="KEY=VALUE", help="scene override (repeatable)"
    )
    p.add_argument("--repeat", type=int, default=1, help="runs of the whole sequence")
    p.add_argument("--budget", type=float, default=3600.0, help="wall seconds per run at most")
    p.add_argument("--name", default="run", help="result file suffix")
    args = p.parse_args(argv)

    rows: list[dict] = []
    with tempfile.TemporaryDirectory(prefix="macfsi-versions-") as tmp:
        specs = [v.split("@") for v in args.versions]
        trees = [
            (v, *source_tree(spec[0], Path(tmp) / f"src{i}"), spec[1:])
            for i, (v, spec) in enumerate(zip(args.versions, specs))
        ]
        for run in range(args.repeat):
            for i, (version, tree, commit, own) in enumerate(trees):
                out = Path(tmp) / f"out{run}_{i}"
                row = {"version": version, "commit": commit, "run": run}
                row.update(run_version(tree, args.scene, args.set + own, out, args.budget))
                rows.append(row)
                print(f"{version} ({commit}) run {run}: {row['status']}, {row['wall_s']:.0f} s", flush=True)
    print()
    print_table(rows, COLUMNS)
    RESULTS.mkdir(exist_ok=True)
    write_csv(RESULTS / f"versions_{args.name}.csv", rows, COLUMNS)
    meta = {"scene": args.scene, "set": args.set, "rows": rows}
    (RESULTS / f"versions_{args.name}.json").write_text(json.dumps(meta, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
