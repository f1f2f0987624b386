"""The per-step history file (``history.csv``): one row per accepted time step, SI units.

Rows are appended and flushed to disk as each step is accepted, so a killed run keeps
every finished step. Extensive quantities (volumes, flow rates, forces) are for the
modelled quarter cross-section x half length; stresses and strains are cell averages.
"""

from __future__ import annotations

import csv
import os
from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np

#: Column name -> (unit, meaning). The one place that documents history.csv.
COLUMNS: dict[str, tuple[str, str]] = {
    "step": ("1", "time step index (0 = initial state)"),
    "t": ("s", "time"),
    "omega_t": ("rad", "load phase omega * t"),
    "top_displacement": ("m", "prescribed y-displacement v of the top face"),
    "strain": ("1", "engineering strain v / (H/2), negative in compression"),
    "stress_avg": ("Pa", "y reaction force on the top face / top face area (force on the body)"),
    "cavity_volume": ("m^3", "cavity volume of the modelled quarter"),
    "p_center": ("Pa", "fluid pressure at the tube centre z = 0"),
    "v_exit": ("m/s", "axial fluid velocity at the exit, farthest from the walls"),
    "exit_flow_rate": ("m^3/s", "volumetric flow out of the modelled quarter's exit"),
    "fluid_work": ("J", "work done by the wall on the fluid since t = 0 (modelled quarter)"),
    "closure_mid": ("1", "side-wall x-displacement at half wall height, mid-length / half gap"),
    "closure_exit": ("1", "side-wall x-displacement at half wall height, exit / half gap"),
    "strain_energy": ("J", "stored elastic energy of the modelled quarter"),
    "j_min_matrix": ("1", "smallest element volume ratio (mean dilatation v_e/V_e) in the matrix"),
    "j_max_matrix": ("1", "largest element volume ratio (mean dilatation v_e/V_e) in the matrix"),
    "newton_iterations": ("1", "solid Newton iterations in the step (summed over coupling)"),
    "coupling_iterations": ("1", "Picard iterations of the step"),
    "coupling_residual": (
        "1",
        "final interface displacement residual relative to coupling.relative_to's size",
    ),
    "wall_time_s": ("s", "wall-clock time of the step"),
}


class History:
    """Append-only CSV of step rows with a fixed set of columns.

    Parameters
    ----------
    path : the CSV file.
    columns : names from :data:`COLUMNS`; missing values are written empty.
    resume : keep the rows already in the file (a resumed run); otherwise start afresh.
    """

    def __init__(self, path: str | Path, columns: Sequence[str], resume: bool = False):
        unknown = set(columns) - set(COLUMNS)
        if unknown:
            raise ValueError(f"unknown history columns {sorted(unknown)}")
        self.path = Path(path)
        self.columns = list(columns)
        if not (resume and self.path.exists()):
            with self.path.open("w", newline="") as f:
                csv.writer(f).writerow(self.columns)

    def rows(self) -> list[dict[str, float]]:
        """The rows on disk, as floats (empty cells -> nan)."""
        return _read_rows(self.path)

    def truncate(self, n_rows: int) -> None:
        """Keep the first ``n_rows`` rows (drop steps a resumed run will redo)."""
        rows = self.rows()[:n_rows]
        tmp = self.path.with_suffix(".tmp")
        with tmp.open("w", newline="") as f:
            w = csv.DictWriter(f, self.columns)
            w.writeheader()
            w.writerows({k: _fmt(r.get(k)) for k in self.columns} for r in rows)
        os.replace(tmp, self.path)

    def append(self, row: Mapping[str, float | None], sync: bool = True) -> None:
        """Append one row; with ``sync``, force the file to disk (a run that checkpoints
        less often than it steps syncs with :meth:`sync` before each checkpoint: an fsync
        costs more than a step of the slice model)."""
        unknown = set(row) - set(self.columns)
        if unknown:
            raise ValueError(f"row has columns {sorted(unknown)} not in the history")
        with self.path.open("a", newline="") as f:
            csv.writer(f).writerow([_fmt(row.get(k)) for k in self.columns])
            if sync:
                f.flush()
                os.fsync(f.fileno())

    def sync(self) -> None:
        """Force the rows appended so far to disk."""
        with self.path.open("a") as f:
            os.fsync(f.fileno())

    def arrays(self) -> dict[str, np.ndarray]:
        """Column name -> array over the rows."""
        rows = self.rows()
        return {k: np.array([r[k] for r in rows]) for k in self.columns}


def _read_rows(path: Path) -> list[dict[str, float]]:
    with Path(path).open(newline="") as f:
        return [
            {k: (float(v) if v != "" else float("nan")) for k, v in row.items()} for row in csv.DictReader(f)
        ]


def read_history(path: str | Path) -> dict[str, np.ndarray]:
    """Every column of a history file as arrays (empty cells -> nan)."""
    rows = _read_rows(Path(path))
    return {k: np.array([r[k] for r in rows]) for k in rows[0]} if rows else {}


def _fmt(value) -> str:
    if value is None or (isinstance(value, float) and np.isnan(value)):
        return ""
    if isinstance(value, (int, np.integer)):
        return str(int(value))
    return repr(float(value))
