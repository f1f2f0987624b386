"""Slice sweeps with and without the shared section-table cache, and old code against new,
side by side in one run.

Runs a sweep file (default: cases/efficiency_map.toml, "auto" = the slice model) with
``macfsi sweep --workers N`` under each code version (a git commit, exported with ``git
archive``, or ``.`` for this checkout) in up to three variants:

``uncached``
    ``MACFSI_TABLE_CACHE=off``: every point builds its own table (as before the cache);
``cold``
    a fresh, empty cache: the sweep builds each table it needs once;
``warm``
    the sweep again, in a new directory, with the cache the cold run filled: what a
    rerun, a new map over omega*mu at known amplitudes or an optimum search pays.

Printed per (version, variant): wall time of the whole ``macfsi sweep`` (Python start-up,
the up-front feasibility ramps and the pool included), the points' median and largest run
time (a point's ``wall_time_s`` in results.csv: the run in its worker), points by status,
tables in the cache; written to bench/results/slice_map.{csv,json}.

    python3 bench/slice_map.py [--sweep cases/efficiency_map.toml] [--workers 2]
                               [--variants cold,warm] [--versions 5e8281f,.]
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

from _common import REPO, print_table, source_tree, write_atomic, write_csv

RESULTS = REPO / "bench" / "results"
VARIANTS = ("uncached", "cold", "warm")


def run(tree: Path, sweep: Path, workers: int, cache: str, out: Path) -> dict:
    env = {**os.environ, "MACFSI_TABLE_CACHE": cache, "PYTHONPATH": str(tree)}
    cmd = [sys.executable, "-m", "orchestrator.workflows.cli", "sweep", str(sweep), "--out", str(out)]
    t0 = time.perf_counter()
    subprocess.run([*cmd, "--workers", str(workers), "--quiet"], env=env, cwd=tree, check=False)
    wall = time.perf_counter() - t0
    with open(out / "results.csv", newline="") as fh:
        rows = list(csv.DictReader(fh))
    times = [float(r["wall_time_s"]) for r in rows if r["wall_time_s"]]
    status: dict[str, int] = {}
    for r in rows:
        status[r["status"]] = status.get(r["status"], 0) + 1
    return {
        "points": len(rows),
        "wall_s": round(wall, 1),
        "median_point_s": round(statistics.median(times), 2) if times else None,
        "max_point_s": round(max(times), 2) if times else None,
        "status": " ".join(f"{k} {v}" for k, v in sorted(status.items())),
        "tables": len(list(Path(cache).glob("*.npz"))) if cache != "off" else len(rows),
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sweep", type=Path, default=REPO / "cases" / "efficiency_map.toml")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--variants", default="cold,warm", help=f"comma-separated, of {', '.join(VARIANTS)}")
    ap.add_argument("--versions", default=".", help="comma-separated git commits or . (this checkout)")
    ap.add_argument("--work", type=Path, help="directory for the sweeps (default: a temporary one)")
    args = ap.parse_args()
    variants = args.variants.split(",")
    if bad := set(variants) - set(VARIANTS):
        ap.error(f"--variants: {', '.join(sorted(bad))} not among {', '.join(VARIANTS)}")
    if "warm" in variants and "cold" not in variants:
        ap.error("--variants: warm reuses the cold run's cache; name cold too")
    work = args.work or Path(tempfile.mkdtemp(prefix="slice-map-"))
    work.mkdir(parents=True, exist_ok=True)
    sweep = args.sweep.resolve()
    rows = []
    for i, version in enumerate(args.versions.split(",")):
        tree, commit = source_tree(version, work / f"src{i}")
        cache = work / f"cache{i}"
        for variant in (v for v in VARIANTS if v in variants):
            out = work / f"sweep{i}-{variant}"
            row = run(tree, sweep, args.workers, "off" if variant == "uncached" else str(cache), out)
            rows.append({"version": commit, "variant": variant, **row, "workers": args.workers})
            print(f"{commit} {variant}: {row['wall_s']} s", flush=True)
    cols = [
        "version",
        "variant",
        "points",
        "wall_s",
        "median_point_s",
        "max_point_s",
        "status",
        "tables",
        "workers",
    ]
    print_table(rows, cols)
    for r in rows:
        r["sweep"] = str(sweep.relative_to(REPO) if sweep.is_relative_to(REPO) else sweep)
    RESULTS.mkdir(parents=True, exist_ok=True)
    stem = "slice_map" if sweep == (REPO / "cases" / "efficiency_map.toml") else f"slice_map_{sweep.stem}"
    write_csv(RESULTS / f"{stem}.csv", rows, cols + ["sweep"])
    write_atomic(RESULTS / f"{stem}.json", json.dumps(rows, indent=1) + "\n")
    print(f"sweeps in {work}")


if __name__ == "__main__":
    main()
