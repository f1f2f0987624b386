"""Regression tests on coarse meshes (``macfsi regress``): stored baselines, field comparison.

The set
    A manifest (:data:`SET_FILE`, ``cases/regression/regression.toml`` in the repository)
    names its cases: a scene file each, its ``kind`` (:data:`KINDS`), the steps whose
    fields are compared, whether the cheap CI run includes it, and its tolerance class.
    A tolerance class holds one relative tolerance per group of quantities
    (:data:`GROUPS`) and the reason for it: the measured run-to-run and 1-vs-2-thread
    spread (``bench/regression_spread.py``).
What is compared, per case
    ``summary``: the numbers of ``summary.json`` (status and step count exactly; each
    figure within ``tol x |baseline|``, a residual of :data:`RESIDUAL_FIGURES` within
    ``tol``); ``history``: every column of ``history.csv``
    but timings and iteration counts (:data:`HISTORY_SKIP`), each within ``tol x`` the
    column's largest baseline magnitude; ``fields``: at the case's field steps, the
    solid's VTU (displacement) and, in a 3D run, the fluid's p and U on the fluid cells
    (:func:`fluid_snapshot`), each field within ``tol x`` its largest baseline magnitude.
    The comparison of each group is fieldcompare's (the library the preCICE system tests
    use): the domain (table length, mesh points and cells) must agree, every field must be
    present on both sides, and each field must pass its fuzzy-equality predicate.
Baselines
    ``BASELINES/<case>/``: :data:`BASELINE_FILE` (the summary figures and the run's
    provenance: git commit, OpenFOAM and package versions, date, threads),
    ``history.csv`` and ``fields/step_NNNNN_<solid|fluid>.vtu``. ``--update`` rewrites
    them from the run just made.
Running
    The cases are the points of a sweep (:mod:`orchestrator.workflows.sweep`: a process
    pool or Dask, one row per case in ``results.csv``). Each ``macfsi regress`` starts
    afresh in its output directory (a regression run must not reuse old results);
    ``--resume`` continues an interrupted one. A ``resume`` case is killed (SIGKILL)
    after half its steps and resumed, and compared with the baseline of the same scene
    run straight through (``--update`` runs it straight). The slice cases share section
    tables through a cache of the regress run's own (``OUT/section_tables``), never the
    user's: a cached table is bitwise the table a fresh build gives.
Output
    ``OUT/regress.md`` (the table and each failure's fieldcompare report) and
    ``OUT/regress.xml`` (JUnit: one test case per case and quantity).
"""

from __future__ import annotations

import csv
import datetime
import importlib.metadata
import json
import logging
import math
import os
import shutil
import signal
import subprocess
import sys
import time
import tomllib
import xml.etree.ElementTree as ET
from collections.abc import Callable, Collection, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from orchestrator.outputs.json_values import json_safe
from orchestrator.outputs.layout import (
    FLUID_DIR,
    HISTORY_FILE,
    SOLID_SERIES,
    SUMMARY_FILE,
)
from orchestrator.problem.scene import Scene, SceneError, load_scene, write_scene
from orchestrator.workflows.sweep import (
    POINTS_DIR,
    SWEEP_RECORD,
    Sweep,
    SweepError,
    SweepOutcome,
    SweepPoint,
    run_point,
    run_sweep,
)

log = logging.getLogger(__name__)

#: The manifest's name in a set directory; the repository's set is ``cases/regression``.
SET_FILE = "regression.toml"
BASELINE_FILE = "baseline.json"
FIELDS_DIR = "fields"
REPORT_MD = "regress.md"
REPORT_XML = "regress.xml"
TABLES_DIR = "section_tables"
#: run: ``macfsi run``; solid: the dry cell (``macfsi solid``); resume: killed after half
#: its steps (SIGKILL) and resumed.
KINDS = ("run", "solid", "resume")
GROUPS = ("summary", "history", "fields")
#: summary.json entries that are not answers (timings, cost) or not numbers.
SUMMARY_SKIP = ("wall_time_s", "mean_coupling_iterations")
#: history.csv columns that are cost, not answers.
HISTORY_SKIP = ("wall_time_s", "newton_iterations", "coupling_iterations", "coupling_residual")
SUMMARY_EXACT = ("status", "steps")
#: Summary figures that are a residual already divided by the quantity it balances (the
#: energy balance error, of the input energy): compared within ``tol`` of 1, not of their
#: own magnitude, which is round-off near zero (a 2-thread or another CPU's run moves the
#: energy balance error by 2e-6 to 2e-3 of itself, 1e-13 to 1.2e-7 of the input energy).
#: Sigma's change from the cycle a quarter period earlier is a share of the input energy too,
#: and the mass balance one of the peak exit flow (round-off in the slice model: 3e-14).
RESIDUAL_FIGURES = ("energy_balance_error", "efficiency_cycle_change", "flow_balance_error")
#: The environment variables that set a run's threads (the sweep sets them to 1 if unset).
THREAD_ENV = ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS")
PACKAGES = ("macfsi", "numpy", "scipy", "scikit-fem", "pypardiso", "mkl", "meshio", "fieldcompare")
#: How long a ``resume`` case may take to reach half its steps before the kill (s).
KILL_TIMEOUT_S = 1800.0


class RegressError(ValueError):
    """A set or a baseline that cannot be used (the message names the file and the entry)."""


@dataclass(frozen=True)
class Tolerance:
    """Relative tolerances of one class, per group, and why they are what they are."""

    name: str
    summary: float
    history: float
    fields: float
    reason: str

    def of(self, group: str) -> float:
        return float(getattr(self, group))


@dataclass(frozen=True)
class RegressionCase:
    name: str
    scene_file: Path
    scene: Scene
    kind: str
    tolerance: Tolerance
    field_steps: tuple[int, ...] = ()
    ci: bool = False
    description: str = ""


@dataclass(frozen=True)
class RegressionSet:
    path: Path  # the manifest
    cases: tuple[RegressionCase, ...]
    baselines: Path

    def select(self, names: Sequence[str]) -> RegressionSet:
        """The cases named (all with none), in the set's order.

        Raises
        ------
        RegressError
            A name that is not a case of the set.
        """
        if not names:
            return self
        known = [c.name for c in self.cases]
        unknown = [n for n in names if n not in known]
        if unknown:
            raise RegressError(f"cases {unknown} are not in the set {self.path}; valid: {', '.join(known)}")
        return RegressionSet(self.path, tuple(c for c in self.cases if c.name in names), self.baselines)


# ---------------------------------------------------------------------- the set
def _positive_tol(value: Any, where: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not (0 <= value < 1):
        raise RegressError(f"{where} = {value!r} must be a number in [0, 1)")
    return float(value)


def load_set(path: str | Path, baselines: str | Path | None = None) -> RegressionSet:
    """Read and validate a regression set (every scene validated, nothing run).

    Parameters
    ----------
    path : str or Path
        The manifest, or the directory holding :data:`SET_FILE`.
    baselines : str or Path, optional
        The baseline directory; default: the manifest's ``baselines`` entry, relative to it.

    Raises
    ------
    RegressError
        A missing or malformed manifest, an unknown kind or tolerance class, a tolerance
        out of range; SceneError for an invalid scene (the message names the case).
    """
    path = Path(path)
    if path.is_dir():
        path = path / SET_FILE
    try:
        data = tomllib.loads(path.read_text())
    except FileNotFoundError:
        raise RegressError(f"regression set {path} does not exist") from None
    except tomllib.TOMLDecodeError as exc:
        raise RegressError(f"regression set {path} is not valid TOML: {exc}") from None
    tolerances = {}
    for name, t in data.get("tolerances", {}).items():
        where = f"{path}: tolerances.{name}"
        missing = [k for k in (*GROUPS, "reason") if k not in t]
        if missing:
            raise RegressError(f"{where} lacks {missing}")
        values = {g: _positive_tol(t[g], f"{where}.{g}") for g in GROUPS}
        tolerances[name] = Tolerance(name, reason=str(t["reason"]).strip(), **values)
    cases = []
    for name, c in data.get("cases", {}).items():
        where = f"{path}: cases.{name}"
        kind = c.get("kind", "run")
        if kind not in KINDS:
            raise RegressError(f"{where}.kind = {kind!r}; valid: {', '.join(KINDS)}")
        tol = c.get("tolerance")
        if tol not in tolerances:
            raise RegressError(f"{where}.tolerance = {tol!r}; valid: {', '.join(tolerances)}")
        steps = c.get("fields", [])
        if not isinstance(steps, list) or not all(isinstance(s, int) and s >= 0 for s in steps):
            raise RegressError(f"{where}.fields = {steps!r} must be a list of step numbers >= 0")
        scene_file = (path.parent / c.get("scene", f"{name}.toml")).resolve()
        try:
            scene = load_scene(scene_file)
        except SceneError as exc:
            raise SceneError(f"regression case {name} ({scene_file}): {exc}") from None
        if scene.name != name:
            raise RegressError(f"{where}: its scene {scene_file} is named {scene.name!r}, not {name!r}")
        late = [s for s in steps if s > scene.n_steps]
        if late:
            raise RegressError(f"{where}.fields: steps {late} lie past the scene's {scene.n_steps} steps")
        cases.append(
            RegressionCase(
                name,
                scene_file,
                scene,
                kind,
                tolerances[tol],
                tuple(steps),
                bool(c.get("ci", False)),
                str(c.get("description", "")),
            )
        )
    if not cases:
        raise RegressError(f"regression set {path} has no [cases.NAME] entries")
    base = Path(baselines) if baselines is not None else path.parent / data.get("baselines", "baselines")
    return RegressionSet(path, tuple(cases), base)


# ---------------------------------------------------------------------- running
def _dry_row(scene: Scene, case: Path) -> dict[str, Any]:
    """Run the dry cell in ``case`` and leave a summary.json as a run does."""
    from orchestrator.models.dry import run_dry_cell
    from orchestrator.outputs.summary import write_summary

    start = time.perf_counter()
    try:
        result = run_dry_cell(scene, case, progress=False)
        summary = {
            "status": "finished",
            "reason": "",
            "model": "dry",
            "steps": result.n_steps,
            "wall_time_s": result.wall_time_s,
            "max_abs_stress": result.max_abs_stress,
            "max_cavity_volume_change": result.max_cavity_volume_change,
        }
    except Exception as exc:  # recorded, the other cases go on
        summary = {"status": "error", "reason": f"{type(exc).__name__}: {exc}"}
    write_summary(case, summary)
    return {
        "status": summary["status"],
        "reason": summary["reason"],
        "wall_time_s": time.perf_counter() - start,
    }


def _kill_midway(scene: Scene, case: Path) -> tuple[bool, str]:
    """Start the run as ``macfsi run`` in a subprocess and SIGKILL it once half its steps
    are in history.csv; whether it was killed midway, and what happened."""
    case.mkdir(parents=True, exist_ok=True)
    scene_file = write_scene(scene, case.parent / f".{case.name}.scene.toml")
    cmd = [sys.executable, "-m", "orchestrator.workflows.cli", "run", str(scene_file), "--out", str(case)]
    proc = subprocess.Popen(
        [*cmd, "--quiet"], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True
    )
    history, half = case / HISTORY_FILE, scene.n_steps // 2 + 1  # rows: step 0 .. n/2
    deadline = time.monotonic() + KILL_TIMEOUT_S
    rows = 0
    while proc.poll() is None and time.monotonic() < deadline:
        rows = len(history.read_text().splitlines()) - 1 if history.exists() else 0
        if rows >= half:
            break
        time.sleep(0.05)
    running = proc.poll() is None
    if running:
        os.killpg(proc.pid, signal.SIGKILL)
    proc.wait()
    scene_file.unlink(missing_ok=True)
    if not running:
        return False, f"the run ended (exit {proc.returncode}) before half its steps: not killed midway"
    if rows < half:
        return False, f"the run had {rows} rows after {KILL_TIMEOUT_S:g} s: not killed midway"
    return True, f"killed (SIGKILL) after step {rows - 1} of {scene.n_steps}, then resumed"


@dataclass(frozen=True)
class CaseRunner:
    """The sweep runner of a regress run: each case by its kind (picklable, for the pool
    and Dask). ``straight`` runs a ``resume`` case without the kill (baseline updates)."""

    kinds: Mapping[str, str]
    straight: bool = False

    def __call__(self, scene: Scene, case_dir: str, resume: bool) -> dict[str, Any]:
        from orchestrator.models.section_cache import CACHE_ENV

        case = Path(case_dir)
        # the run's own section-table cache: a regression run never reads tables of others
        os.environ[CACHE_ENV] = str(case.parent.parent / TABLES_DIR)
        kind = self.kinds.get(case.name, "run")
        if kind == "solid":
            row = _dry_row(scene, case)
        elif kind == "resume" and not self.straight and not resume:
            killed, what = _kill_midway(scene, case)
            row = run_point(scene, case_dir, resume=True)
            if not killed:
                row |= {"status": "error", "reason": what}
            elif row["status"] == "finished":
                row["reason"] = what
        else:
            row = run_point(scene, case_dir, resume)
        return row


def regression_sweep(rset: RegressionSet) -> Sweep:
    points = tuple(SweepPoint(c.name, {"case": c.name}, c.scene) for c in rset.cases)
    return Sweep(path=rset.path, name="regress", keys=("case",), fixed={}, points=points)


def _fresh(out: Path, resume: bool) -> None:
    """Clear the earlier regress run in ``out`` (unless resuming); refuse another directory."""
    if not out.exists() or not any(out.iterdir()):
        return
    record = out / SWEEP_RECORD
    try:
        name = json.loads(record.read_text()).get("name")
    except (OSError, ValueError):
        name = None
    if name != "regress":
        raise SweepError(f"--out {out} is not empty and was not made by macfsi regress: give a new directory")
    if resume:
        return
    for entry in out.iterdir():
        if entry.is_dir():
            shutil.rmtree(entry)
        else:
            entry.unlink()


# ---------------------------------------------------------------------- what a run gives
def _read_csv(path: Path) -> dict[str, np.ndarray]:
    with open(path, newline="") as fh:
        rows = list(csv.reader(fh))
    if not rows:
        return {}
    header, body = rows[0], rows[1:]
    return {
        name: np.array([float(r[i]) if i < len(r) and r[i] != "" else math.nan for r in body])
        for i, name in enumerate(header)
    }


def history_columns(run_dir: Path) -> dict[str, np.ndarray]:
    """The compared columns of a run's history.csv."""
    return {k: v for k, v in _read_csv(run_dir / HISTORY_FILE).items() if k not in HISTORY_SKIP}


def summary_figures(run_dir: Path) -> dict[str, Any]:
    """The compared entries of a run's summary.json: status, steps and every top-level number."""
    try:
        summary = json.loads((run_dir / SUMMARY_FILE).read_text())
    except (OSError, ValueError):
        return {"status": "no summary.json"}
    out: dict[str, Any] = {"status": summary.get("status", "unknown"), "steps": summary.get("steps")}
    for key, value in summary.items():
        if key in SUMMARY_SKIP or key in out or isinstance(value, bool):
            continue
        if isinstance(value, (int, float)):
            out[key] = float(value)
    return out


def fluid_snapshot(scene: Scene, run_dir: Path, step: int, path: Path) -> Path | None:
    """Write the fluid's p and U of ``step`` on the reference fluid cells as a VTU file
    (None when the run has no fluid fields at that step)."""
    import meshio

    from foam_case import read_cell_field, time_directories
    from orchestrator.models.foam_fluid import fluid_hexmesh
    from orchestrator.problem.mesh import scene_meshes

    case = run_dir / FLUID_DIR
    if not case.is_dir():
        return None
    t = step * scene.time_step
    times = time_directories(case)
    match = [name for name, value in times.items() if math.isclose(value, t, rel_tol=1e-9, abs_tol=1e-15)]
    if not match:
        return None
    mesh = fluid_hexmesh(scene_meshes(scene))
    n = len(mesh.cells)
    data = {name: [read_cell_field(case, match[0], name, n)] for name in ("p", "U")}
    path.parent.mkdir(parents=True, exist_ok=True)
    meshio.Mesh(mesh.points, [("hexahedron", mesh.cells)], cell_data=data).write(path)
    return path


def snapshot_fields(case: RegressionCase, run_dir: Path, into: Path) -> list[Path]:
    """Copy or write the case's field snapshots of ``run_dir`` into ``into``."""
    written = []
    for step in case.field_steps:
        solid = run_dir / SOLID_SERIES / f"step_{step:05d}.vtu"
        if solid.exists():
            dst = into / f"step_{step:05d}_solid.vtu"
            dst.parent.mkdir(parents=True, exist_ok=True)
            shutil.copyfile(solid, dst)
            written.append(dst)
        fluid = fluid_snapshot(case.scene, run_dir, step, into / f"step_{step:05d}_fluid.vtu")
        if fluid is not None:
            written.append(fluid)
    return written


# ---------------------------------------------------------------------- comparing
@dataclass(frozen=True)
class Check:
    """One row of the regress table: a quantity of a case against its baseline."""

    case: str
    quantity: str
    baseline: str
    now: str
    difference: float  # relative to the baseline's magnitude (nan when not a number)
    tolerance: float
    passed: bool
    report: str = ""


class _PeakEquality:
    """fieldcompare predicate: |a - b| <= tol x max|b| per value; NaN equals NaN (a figure
    a short run cannot have, such as Sigma below one cycle, is NaN on both sides)."""

    def __init__(self, tol: float, scale: float):
        from fieldcompare.predicates import FuzzyEquality

        self.atol = tol * scale
        self._fuzzy = FuzzyEquality(rel_tol=0.0, abs_tol=self.atol)

    def __call__(self, first: Any, second: Any) -> Any:
        from fieldcompare.predicates import ExactEquality, PredicateResult

        a, b = np.asarray(first), np.asarray(second)
        if a.dtype.kind not in "fc" and b.dtype.kind not in "fc":
            return ExactEquality()(a, b)
        a, b = a.astype(float), b.astype(float)
        if a.shape != b.shape:
            return PredicateResult(False, f"shapes differ: {a.shape} and {b.shape}")
        both = np.isnan(a) & np.isnan(b)
        return self._fuzzy(np.where(both, 0.0, a), np.where(both, 0.0, b))

    def __str__(self) -> str:
        return f"|now - baseline| <= {self.atol:.3g}"


def _peak(values: np.ndarray) -> float:
    v = np.abs(np.asarray(values, float))
    v = v[np.isfinite(v)]
    return float(v.max()) if v.size else 0.0


def _fmt(x: Any) -> str:
    if isinstance(x, (float, np.floating)):
        return f"{x:.6g}"
    return str(x)


def _compare_data(
    name: str,
    group: str,
    now: Any,
    base: Any,
    tol: float,
    label: Callable[[str], str],
    arrays: Callable[[Any], dict[str, np.ndarray]],
    unit_scale: Collection[str] = (),
) -> list[Check]:
    """fieldcompare's comparison of two FieldData, one Check per field (each relative to its
    largest baseline magnitude, those named in ``unit_scale`` to 1)."""
    from fieldcompare import FieldDataComparator

    base_fields, now_fields = arrays(base), arrays(now)
    scales = {k: _peak(v) if np.asarray(v).dtype.kind in "fc" else 0.0 for k, v in base_fields.items()}
    scales.update((k, 1.0) for k in unit_scale if k in scales)
    reports: dict[str, tuple[bool, str]] = {}

    def callback(c: Any) -> None:
        reports[_plain_name(c.name)] = (c.passed, c.report)

    suite = FieldDataComparator(now, base)(
        predicate_selector=lambda _s, ref: _PeakEquality(tol, scales.get(_plain_name(ref.name), 0.0)),
        fieldcomp_callback=callback,
    )
    if not suite.domain_equality_check:
        report = str(suite.domain_equality_check.report).strip()
        return [
            Check(name, f"{group} (domain)", "", "", math.nan, tol, False, report or "the domains differ")
        ]
    checks = []
    for key in sorted(set(base_fields) | set(now_fields)):
        passed, report = reports.get(key, (False, "not compared"))
        b, n = base_fields.get(key), now_fields.get(key)
        if b is None or n is None:
            checks.append(
                Check(
                    name, label(key), _fmt(b) if b is not None else "missing", "missing", math.nan, tol, False
                )
            )
            continue
        b, n = np.asarray(b), np.asarray(n)
        if b.dtype.kind in "fc" and n.dtype.kind in "fc" and b.shape == n.shape:
            scale = scales[key] or 1.0
            both = np.isnan(b) & np.isnan(n)
            diff = np.abs(np.where(both, 0.0, n - b))
            worst = float(np.nanmax(diff)) / scale if diff.size else 0.0
            if np.any(np.isnan(diff)):
                worst = math.inf
            shown = (
                (_fmt(float(b.ravel()[0])), _fmt(float(n.ravel()[0])))
                if b.size == 1
                else (
                    f"peak {_peak(b):.6g}",
                    f"peak {_peak(n):.6g}",
                )
            )
        else:
            worst, shown = (0.0 if passed else math.nan), (_fmt(b.ravel()[0]), _fmt(n.ravel()[0]))
        checks.append(Check(name, label(key), *shown, worst, tol, bool(passed), "" if passed else report))
    return checks


def _table(values: Mapping[str, Any]) -> Any:
    from fieldcompare.tabular import Table, TabularFields

    return TabularFields(Table(num_rows=1), {k: np.array([v]) for k, v in values.items()})


def _history_table(columns: Mapping[str, np.ndarray]) -> Any:
    from fieldcompare.tabular import Table, TabularFields

    n = len(next(iter(columns.values()))) if columns else 0
    return TabularFields(Table(num_rows=n), dict(columns))


def _plain_name(name: str) -> str:
    """A field's name without fieldcompare's cell-type annotation (``"p @ HEXAHEDRON"``)."""
    return name.split(" @ ")[0]


def _fields_of(data: Any) -> dict[str, np.ndarray]:
    return {_plain_name(f.name): np.asarray(f.values) for f in data}


def compare_case(case: RegressionCase, run_dir: Path, baseline: Path) -> list[Check]:
    """Every quantity of one case's run against its baseline directory."""
    from fieldcompare.io import read_field_data

    tol = case.tolerance
    if not (baseline / BASELINE_FILE).exists():
        return [
            Check(
                case.name, "baseline", "missing", "", math.nan, 0.0, False, f"no {baseline / BASELINE_FILE}"
            )
        ]
    stored = json.loads((baseline / BASELINE_FILE).read_text())
    base_fig, now_fig = stored["summary"], summary_figures(run_dir)
    checks = []
    for key in SUMMARY_EXACT:  # the run must end where the baseline's did
        b, n = base_fig.get(key), now_fig.get(key)
        checks.append(Check(case.name, key, str(b), str(n), 0.0 if b == n else math.nan, 0.0, b == n))
    # JSON has no NaN: a figure a short run cannot have (Sigma below one cycle) is null
    numbers = {k: math.nan if v is None else v for k, v in base_fig.items() if k not in SUMMARY_EXACT}
    now_numbers = {k: v for k, v in now_fig.items() if k not in SUMMARY_EXACT}
    checks += _compare_data(
        case.name,
        "summary",
        _table(now_numbers),
        _table(numbers),
        tol.summary,
        lambda k: k,
        _fields_of,
        RESIDUAL_FIGURES,
    )
    base_hist = _read_csv(baseline / HISTORY_FILE)
    now_hist = history_columns(run_dir) if (run_dir / HISTORY_FILE).exists() else {}
    if not now_hist:
        checks.append(Check(case.name, "history", "", "missing", math.nan, tol.history, False))
    elif len(next(iter(now_hist.values()))) != len(next(iter(base_hist.values()))):
        rows = (len(next(iter(base_hist.values()))), len(next(iter(now_hist.values()))))
        checks.append(Check(case.name, "history rows", str(rows[0]), str(rows[1]), math.nan, 0.0, False))
    else:
        checks += _compare_data(
            case.name,
            "history",
            _history_table(now_hist),
            _history_table(base_hist),
            tol.history,
            lambda k: f"history {k}",
            _fields_of,
        )
    fields = sorted((baseline / FIELDS_DIR).glob("*.vtu")) if (baseline / FIELDS_DIR).is_dir() else []
    now_dir = run_dir.parent.parent / "snapshots" / case.name
    shutil.rmtree(now_dir, ignore_errors=True)
    snapshot_fields(case, run_dir, now_dir)
    for ref in fields:
        now_file = now_dir / ref.name
        label = ref.stem.replace("_", " ", 2)
        if not now_file.exists():
            checks.append(Check(case.name, f"{label}", "present", "missing", math.nan, tol.fields, False))
            continue
        checks += _compare_data(
            case.name,
            "fields",
            read_field_data(str(now_file)),
            read_field_data(str(ref)),
            tol.fields,
            lambda k, s=label: f"{s} {k}",  # type: ignore[misc]
            _fields_of,
        )
    return checks


# ---------------------------------------------------------------------- baselines
def provenance() -> dict[str, Any]:
    """Where a baseline comes from: commit, OpenFOAM and package versions, date, threads."""
    root = Path(__file__).resolve().parents[2]
    commit = "unknown"
    try:
        commit = subprocess.run(
            ["git", "-C", str(root), "rev-parse", "HEAD"], capture_output=True, text=True, check=True
        ).stdout.strip()
        dirty = subprocess.run(
            ["git", "-C", str(root), "status", "--porcelain", "--untracked-files=no"],
            capture_output=True,
            text=True,
            check=True,
        ).stdout.strip()
        commit += "+uncommitted changes" if dirty else ""
    except (OSError, subprocess.CalledProcessError):
        pass
    versions = {}
    for name in PACKAGES:
        try:
            versions[name] = importlib.metadata.version(name)
        except importlib.metadata.PackageNotFoundError:
            versions[name] = "not installed"
    try:
        foam = subprocess.run(
            ["dpkg-query", "-W", "-f=${Version}", "openfoam"], capture_output=True, text=True, check=True
        ).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        foam = "unknown"
    return {
        "git_commit": commit,
        "openfoam": foam,
        "python": sys.version.split()[0],
        "packages": versions,
        "date": datetime.datetime.now(datetime.UTC).isoformat(timespec="seconds"),
        "threads": {v: os.environ.get(v, "1 (set by the sweep)") for v in THREAD_ENV},
    }


def write_baseline(case: RegressionCase, run_dir: Path, baseline: Path, origin: Mapping[str, Any]) -> Path:
    """Replace one case's baseline with the run in ``run_dir``."""
    tmp = baseline.with_name(f".{baseline.name}.new")
    shutil.rmtree(tmp, ignore_errors=True)
    tmp.mkdir(parents=True)
    hist = history_columns(run_dir)
    with open(tmp / HISTORY_FILE, "w", newline="") as fh:
        writer = csv.writer(fh)
        writer.writerow(list(hist))
        for row in zip(*hist.values(), strict=True):
            writer.writerow(["" if math.isnan(x) else repr(float(x)) for x in row])
    snapshot_fields(case, run_dir, tmp / FIELDS_DIR)
    record = {
        "case": case.name,
        "scene": case.scene_file.name,
        "kind": case.kind,
        "summary": summary_figures(run_dir),
        "provenance": dict(origin),
    }
    (tmp / BASELINE_FILE).write_text(json.dumps(json_safe(record, infinite_as_text=True), indent=2) + "\n")
    shutil.rmtree(baseline, ignore_errors=True)
    os.replace(tmp, baseline)
    return baseline


# ---------------------------------------------------------------------- the command
@dataclass(frozen=True)
class RegressResult:
    out: Path
    outcome: SweepOutcome
    checks: list[Check] = field(default_factory=list)
    updated: list[str] = field(default_factory=list)

    @property
    def failed(self) -> list[Check]:
        return [c for c in self.checks if not c.passed]


def regress(
    rset: RegressionSet,
    out: str | Path,
    update: bool = False,
    workers: int = 1,
    scheduler: Any = None,
    progress: bool = True,
    resume: bool = False,
    runner: Callable[[Scene, str, bool], dict] | None = None,
) -> RegressResult:
    """Run the set's cases in ``out`` and compare them with their baselines (or, with
    ``update``, rewrite the baselines of the cases that finished as their baseline did).

    Parameters
    ----------
    rset : RegressionSet
        From :func:`load_set` (and :meth:`RegressionSet.select`).
    out : str or Path
        The regress run's directory (cleared first unless ``resume``).
    update : bool
        Write the baselines from this run instead of comparing.
    workers, scheduler, progress
        As :func:`orchestrator.workflows.sweep.run_sweep`.
    runner : callable, optional
        The sweep runner; default :class:`CaseRunner` (tests wrap it to perturb a run).

    Raises
    ------
    SweepError
        ``out`` holds something else, ``workers`` < 1, or an unreachable scheduler.
    """
    out = Path(out)
    _fresh(out, resume)
    kinds = {c.name: c.kind for c in rset.cases}
    runner = runner or CaseRunner(kinds, straight=update)
    outcome = run_sweep(
        regression_sweep(rset), out, workers=workers, progress=progress, runner=runner, scheduler=scheduler
    )
    result = RegressResult(out, outcome)
    if update:
        origin = provenance()
        for case in rset.cases:
            run_dir = out / POINTS_DIR / case.name
            if summary_figures(run_dir).get("status") in ("finished", "closed"):
                write_baseline(case, run_dir, rset.baselines / case.name, origin)
                result.updated.append(case.name)
        return result
    for case in rset.cases:
        result.checks.extend(compare_case(case, out / POINTS_DIR / case.name, rset.baselines / case.name))
    write_reports(result, rset)
    return result


def table_text(checks: Sequence[Check], failures_only: bool = False) -> str:
    """The regress table (markdown): case, quantity, baseline, now, difference, tolerance, verdict."""
    rows = [
        "| case | quantity | baseline | now | difference | tolerance | verdict |",
        "|---|---|---|---|---|---|---|",
    ]
    for c in checks:
        if failures_only and c.passed:
            continue
        diff = "" if math.isnan(c.difference) else f"{c.difference:.2e}"
        rows.append(
            f"| {c.case} | {c.quantity} | {c.baseline} | {c.now} | {diff} | {c.tolerance:.1e} | "
            f"{'ok' if c.passed else 'REGRESSION'} |"
        )
    return "\n".join(rows) + "\n"


def case_table_text(checks: Sequence[Check], rset: RegressionSet | None = None) -> str:
    """One row per case: what it is (its ``description`` in ``rset``), quantities compared,
    regressions, the closest call (difference / tolerance of the quantity nearest its
    tolerance)."""
    about = {c.name: c.description for c in rset.cases} if rset is not None else {}
    rows = [
        "| case | description | quantities | regressions | closest call | verdict |",
        "|---|---|---|---|---|---|",
    ]
    for name in dict.fromkeys(c.case for c in checks):
        mine = [c for c in checks if c.case == name]
        bad = [c for c in mine if not c.passed]
        ratios = [
            (c.difference / c.tolerance, c.quantity)
            for c in mine
            if c.passed and c.tolerance > 0 and math.isfinite(c.difference)
        ]
        close = max(ratios, default=None)
        if close is None or close[0] == 0:
            closest = "every value equal" if close else ""
        else:
            closest = f"{close[1]}: {close[0]:.2g} of its tolerance"
        rows.append(
            f"| {name} | {about.get(name, '')} | {len(mine)} | {len(bad)} | {closest} | "
            f"{'ok' if not bad else 'REGRESSION'} |"
        )
    return "\n".join(rows) + "\n"


def write_reports(result: RegressResult, rset: RegressionSet) -> tuple[Path, Path]:
    """``regress.md`` (table, failure reports, tolerance reasons) and ``regress.xml`` (JUnit)."""
    failed = result.failed
    cases = {c.case for c in result.checks}
    lines = [
        "# macfsi regress",
        "",
        f"{len(cases)} cases, {len(result.checks)} quantities, {len(failed)} regressions; "
        f"baselines: {rset.baselines}",
        "",
        "Differences are relative to the baseline's magnitude (a field's or column's largest).",
        "",
        case_table_text(result.checks, rset),
        "",
        table_text(result.checks),
    ]
    if failed:
        lines += ["## Regressions", ""]
        lines += [f"- {c.case}, {c.quantity}: {c.report or 'outside the tolerance'}" for c in failed]
        lines.append("")
    lines += ["## Tolerances", ""]
    for tol in {c.tolerance.name: c.tolerance for c in rset.cases}.values():
        lines.append(
            f"- `{tol.name}` (summary {tol.summary:.1e}, history {tol.history:.1e}, fields {tol.fields:.1e}): "
            f"{tol.reason}"
        )
    md = result.out / REPORT_MD
    md.write_text("\n".join(lines) + "\n")
    suite = ET.Element(
        "testsuite",
        name="macfsi-regress",
        tests=str(len(result.checks)),
        failures=str(len(failed)),
        errors="0",
    )
    for c in result.checks:
        tc = ET.SubElement(suite, "testcase", classname=f"regress.{c.case}", name=c.quantity)
        if not c.passed:
            failure = ET.SubElement(
                tc, "failure", message=f"{c.quantity}: baseline {c.baseline}, now {c.now}"
            )
            failure.text = c.report
    xml = result.out / REPORT_XML
    ET.ElementTree(suite).write(xml, encoding="utf-8", xml_declaration=True)
    return md, xml
