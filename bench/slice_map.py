"""Slice sweeps with and without the shared section-table cache, side by side.

Runs a sweep file (default: cases/efficiency_map.toml, 120 points, "auto" = the slice
model) with ``macfsi sweep --workers N`` twice in one go: with the cache off
(``MACFSI_TABLE_CACHE=off``: every point builds its own table, as before the cache) and with
a fresh, empty cache. Printed per variant: wall time, the points' median and largest run
time (a point's ``wall_time_s`` in results.csv: the run in its worker, without the Python
start-up), points by status, tables in the cache; written to
bench/results/slice_map.{csv,json}.

    python3 bench/slice_map.py [--sweep cases/efficiency_map.toml] [--workers 2] [--only cached]
"""

from __future__ import annotations

import argparse
import csv
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from _common import print_table, write_atomic, write_csv

ROOT = Path(__file__).resolve().parents[1]
RESULTS = ROOT / "bench" / "results"


def run(sweep: Path, workers: int, cache: str, work: Path) -> dict:
    out = work / f"sweep-{Path(cache).name if cache != 'off' else 'uncached'}"
    env = {**os.environ, "MACFSI_TABLE_CACHE": cache}
    cmd = [sys.executable, "-m", "orchestrator.workflows.cli", "sweep", str(sweep), "--out", str(out)]
    t0 = time.perf_counter()
    subprocess.run([*cmd, "--workers", str(workers), "--quiet"], env=env, cwd=ROOT, check=False)
    wall = time.perf_counter() - t0
    with open(out / "results.csv", newline="") as fh:
        rows = list(csv.DictReader(fh))
    times = [float(r["wall_time_s"]) for r in rows if r["wall_time_s"]]
    status: dict[str, int] = {}
    for r in rows:
        status[r["status"]] = status.get(r["status"], 0) + 1
    tables = len(list(Path(cache).glob("*.npz"))) if cache != "off" else len(rows)
    return {
        "variant": "uncached" if cache == "off" else "cached",
        "points": len(rows),
        "wall_s": round(wall, 1),
        "median_point_s": round(statistics.median(times), 2) if times else None,
        "max_point_s": round(max(times), 2) if times else None,
        "status": " ".join(f"{k} {v}" for k, v in sorted(status.items())),
        "tables": tables,
        "workers": workers,
        "sweep": str(sweep.relative_to(ROOT) if sweep.is_relative_to(ROOT) else sweep),
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sweep", type=Path, default=ROOT / "cases" / "efficiency_map.toml")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--only", choices=("cached", "uncached"))
    ap.add_argument("--work", type=Path, help="directory for the sweeps (default: a temporary one)")
    args = ap.parse_args()
    work = args.work or Path(tempfile.mkdtemp(prefix="slice-map-"))
    work.mkdir(parents=True, exist_ok=True)
    rows = []
    if args.only != "cached":
        rows.append(run(args.sweep.resolve(), args.workers, "off", work))
    if args.only != "uncached":
        rows.append(run(args.sweep.resolve(), args.workers, str(work / "cache"), work))
    cols = ["variant", "points", "wall_s", "median_point_s", "max_point_s", "status", "tables", "workers"]
    print_table(rows, cols)
    RESULTS.mkdir(parents=True, exist_ok=True)
    write_csv(RESULTS / "slice_map.csv", rows, cols + ["sweep"])
    write_atomic(RESULTS / "slice_map.json", json.dumps(rows, indent=1) + "\n")
    print(f"sweeps in {work}")


if __name__ == "__main__":
    main()
