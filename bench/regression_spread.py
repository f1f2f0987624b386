"""Regression-set spread: how far an unchanged code's answers move between runs.

The tolerances in ``cases/regression/regression.toml`` come from this table. The set is
run once to write scratch baselines (one thread per run, ``--workers`` cases at a time),
then compared with them by further runs of the same code:

``rerun``     the same settings again (run-to-run noise);
``threads2``  every run with 2 threads (OMP/MKL/OpenBLAS_NUM_THREADS = 2), one case at a
              time: the 1-vs-2-core spread (PARDISO's threaded factorisation rounds
              differently, and a different round-off can change a coupling iteration).

A ``resume`` case is killed and resumed in both comparisons, against a straight-through
baseline. Printed per case and group (summary, history, fields): the largest difference
relative to the baseline's magnitude over the comparisons, and the tolerance the set gives;
written to bench/results/regression_spread.{csv,json}.

    python3 bench/regression_spread.py [CASES ...] [--workers 2] [--out DIR]
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import tempfile
from pathlib import Path

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
sys.path.insert(0, str(HERE))  # also in the pool's spawned workers, which re-run this file
from _common import print_table, write_atomic, write_csv  # noqa: E402

while str(HERE) in sys.path:  # bench/solid.py would shadow the solid package
    sys.path.remove(str(HERE))
sys.path.insert(0, str(ROOT))

from orchestrator.workflows.regress import GROUPS, load_set, regress  # noqa: E402

RESULTS = ROOT / "bench" / "results"


def _group(quantity: str) -> str:
    if quantity.startswith("history"):
        return "history"
    if quantity.startswith("step"):
        return "fields"
    return "summary"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("cases", nargs="*")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--out", type=Path, help="work directory (default: a temporary one)")
    args = ap.parse_args()
    work = args.out or Path(tempfile.mkdtemp(prefix="regression-spread-"))
    rset = load_set(ROOT / "cases" / "regression").select(args.cases)
    scratch = load_set(rset.path, work / "baselines").select([c.name for c in rset.cases])
    regress(scratch, work / "baseline-run", update=True, workers=args.workers, progress=False)
    worst: dict[tuple[str, str], dict] = {}
    for name, threads, workers in (("rerun", None, args.workers), ("threads2", "2", 1)):
        saved = {v: os.environ.get(v) for v in ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS")}
        if threads:
            os.environ.update({v: threads for v in saved})
        try:
            result = regress(scratch, work / name, workers=workers, progress=False)
        finally:
            for v, value in saved.items():
                if value is None:
                    os.environ.pop(v, None)
                else:
                    os.environ[v] = value
        for c in result.checks:
            key = (c.case, _group(c.quantity))
            row = worst.setdefault(
                key,
                {"case": c.case, "group": key[1], "rerun": 0.0, "threads2": 0.0, "worst quantity": ""},
            )
            d = c.difference if math.isfinite(c.difference) else math.inf
            if c.quantity in ("status", "steps") and not c.passed:
                d = math.inf
            if d > row[name]:
                row[name] = d
                row["worst quantity"] = f"{c.quantity} ({name})"
    tol = {c.name: c.tolerance for c in rset.cases}
    rows = []
    for (case, group), row in worst.items():
        row["tolerance"] = tol[case].of(group)
        row["spread"] = max(row["rerun"], row["threads2"])
        rows.append(row)
    rows.sort(key=lambda r: ([c.name for c in rset.cases].index(r["case"]), GROUPS.index(r["group"])))
    cols = ["case", "group", "rerun", "threads2", "spread", "tolerance", "worst quantity"]
    print_table(rows, cols)
    RESULTS.mkdir(parents=True, exist_ok=True)
    write_csv(RESULTS / "regression_spread.csv", rows, cols)
    write_atomic(RESULTS / "regression_spread.json", json.dumps(rows, indent=1, default=str) + "\n")
    print(f"work directory: {work}")


if __name__ == "__main__":
    main()
