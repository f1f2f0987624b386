"""Shared pieces of the benchmark scripts: budgeted child runs, tables, result files.

Imported by the scripts before they drop bench/ from the import path (bench/solid.py
would shadow the ``solid`` package), so this module imports nothing of the project.
"""

from __future__ import annotations

import csv
import json
import math
import os
import signal
import subprocess
from collections.abc import Callable, Hashable
from pathlib import Path

#: The repository (bench/..).
REPO = Path(__file__).resolve().parents[1]


def element_overrides(spec: str) -> list[str]:
    """Scene overrides of a bench's element entry: a family for tube and matrix, or
    ``TUBE/MATRIX`` (e.g. ``hexs2/hex2``)."""
    tube, _, matrix = spec.partition("/")
    return [f"numerics.tube_element={tube}", f"numerics.matrix_element={matrix or tube}"]


def to_float(v) -> float:
    try:
        return float(v)
    except (TypeError, ValueError):
        return math.nan


def fmt(v) -> str:
    if isinstance(v, float):
        return "nan" if math.isnan(v) else f"{v:.4g}"
    return "" if v is None else str(v)


def print_table(
    rows: list[dict], cols: list[str], right: bool = False, cut: dict[str, int] | None = None
) -> None:
    """Rows as a ``|``-separated table; ``cut`` limits a column's width (characters)."""
    cut = cut or {}
    cells = [[fmt(r.get(c))[: cut.get(c)] for c in cols] for r in rows]
    widths = [max(len(c), *(len(x[i]) for x in cells)) for i, c in enumerate(cols)]
    pad = str.rjust if right else str.ljust
    print(" | ".join(pad(c, w) for c, w in zip(cols, widths)))
    print("-+-".join("-" * w for w in widths))
    for x in cells:
        print(" | ".join(pad(v, w) for v, w in zip(x, widths)))


def run_budgeted(
    cmd: list[str], budget: float, stderr: bool = False, cwd: Path | None = None
) -> tuple[int | None, str, str]:
    """Run ``cmd`` in its own session for at most ``budget`` s: (exit code or None on
    timeout, stdout, stderr if captured). On timeout the whole session (OpenFOAM included)
    is stopped."""
    proc = subprocess.Popen(
        cmd,
        stdout=subprocess.PIPE,
        text=True,
        start_new_session=True,
        stderr=subprocess.PIPE if stderr else None,
        cwd=cwd,
    )
    try:
        out, err = proc.communicate(timeout=budget)
        return proc.returncode, out, err or ""
    except subprocess.TimeoutExpired:
        os.killpg(proc.pid, signal.SIGTERM)
        try:
            proc.wait(timeout=30)
        except subprocess.TimeoutExpired:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
        return None, "", ""


def merge_json(path: Path, rows: list[dict], key: Callable[[dict], Hashable]) -> list[dict]:
    """Write ``rows`` to ``path`` (atomically), keeping earlier rows whose ``key`` none of
    ``rows`` has; returns all rows written."""
    old = []
    if path.exists():
        try:
            old = json.loads(path.read_text())
        except ValueError:
            old = []
    new = {key(r) for r in rows}
    rows = [r for r in old if key(r) not in new] + rows
    write_atomic(path, json.dumps(rows, indent=2, default=float) + "\n")
    return rows


def write_csv(path: Path, rows: list[dict], columns: list[str] | None = None) -> None:
    """Rows as CSV (atomically); columns default to every key, in first-seen order."""
    columns = columns or list(dict.fromkeys(k for r in rows for k in r))
    tmp = path.with_name(path.name + ".tmp")
    with tmp.open("w", newline="") as f:
        w = csv.DictWriter(f, columns, extrasaction="ignore")
        w.writeheader()
        w.writerows(rows)
    os.replace(tmp, path)


def write_atomic(path: Path, text: str) -> None:
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(text)
    os.replace(tmp, path)


def source_tree(version: str, into: Path) -> tuple[Path, str]:
    """The source tree of ``version`` and its commit id (``.``: this checkout, as it is)."""
    head = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=REPO, capture_output=True, text=True)
    if version == ".":
        dirty = subprocess.run(["git", "status", "--porcelain"], cwd=REPO, capture_output=True, text=True)
        return REPO, head.stdout.strip() + ("+changes" if dirty.stdout.strip() else "")
    commit = subprocess.run(
        ["git", "rev-parse", "--short", version], cwd=REPO, capture_output=True, text=True, check=True
    ).stdout.strip()
    into.mkdir(parents=True)
    archive = subprocess.run(["git", "archive", commit], cwd=REPO, capture_output=True, check=True).stdout
    subprocess.run(["tar", "-x", "-C", str(into)], input=archive, check=True)
    return into, commit
