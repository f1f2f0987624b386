"""Parameter sweeps: a TOML sweep file -> validated points -> coupled runs in a process pool.

Sweep file
----------
::

    base = "default.toml"            # the base scene, relative to the sweep file
    name = "mu_study"                # optional; default: the sweep file's stem

    [set]                            # fixed overrides for every point (key.path = value)
    "numerics.mesh" = "draft"        # quoted or plain dotted keys both work

    [grid.product]                   # every combination of these lists (file order)
    "loading.amplitude_ratio" = [-0.005, -0.0125]
    omega_mu = ["90 pi Pa", "200 pi Pa"]

    [grid.zip]                       # lists of one length, taken side by side
    "loading.omega" = ["20 pi rad/s", "100 pi rad/s"]
    scale = [1.0, 10.0]

The points are the product of the ``product`` lists (first key outermost) and the rows of
the ``zip`` lists (innermost); with neither there is one point. Any scene key may appear
in ``[set]``, ``product`` or ``zip`` (each key in one place only), as may two derived keys:

``omega_mu``
    omega * mu in Pa (a number or a string with units, e.g. ``"90 pi Pa"``): the point's
    ``fluid.mu = omega_mu / loading.omega`` at that point's omega. Not with ``fluid.mu``.
``scale``
    one factor multiplying ``tube.E``, ``matrix.G`` and ``fluid.mu`` together (applied
    after ``omega_mu``, so the point's omega * mu is ``scale * omega_mu``).

Every point's scene is validated before anything runs; errors name the point and the key.

Output directory
----------------
``DIR/points.csv`` (id and parameters), ``DIR/sweep.json`` (each point's resolved scene,
so that a rerun with a changed sweep file into the same DIR is refused),
``DIR/points/<id>/`` (each point's run directory, as ``macfsi run`` makes it) and
``DIR/results.csv``: one row per point that has run (finished or failed), rewritten
atomically (temporary file + ``os.replace``) after each point, so a Ctrl-C or a kill
always leaves a consistent file. A rerun skips the points whose row says ``finished``;
the others run again, resuming from their checkpoint when they have one.
"""

from __future__ import annotations

import copy
import csv
import io
import itertools
import json
import math
import multiprocessing
import os
import time
import tomllib
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Mapping

from .scene import Scene, SceneError, scene_from_dict, scene_to_dict, set_key
from .units import to_si

DERIVED_KEYS = ("omega_mu", "scale")
POINTS_DIR = "points"
POINTS_FILE = "points.csv"
RESULTS_FILE = "results.csv"
SWEEP_RECORD = "sweep.json"
#: Figures taken from each point's summary.json (nan when a run has none, e.g. < 1 cycle).
FIGURES = ("efficiency", "energy_dissipated", "energy_input", "max_p_center", "max_v_exit",
           "closure_mid", "closure_exit", "mean_coupling_iterations")
RESULT_TAIL = ("status", "reason", *FIGURES, "steps", "wall_time_s")


class SweepError(SceneError):
    """Invalid sweep file or sweep directory; the message names the point and the key."""


@dataclass(frozen=True)
class SweepPoint:
    id: str
    params: dict[str, Any]   # grid key -> value as written in the sweep file
    scene: Scene


@dataclass(frozen=True)
class Sweep:
    path: Path
    name: str
    keys: tuple[str, ...]    # the grid keys (columns of points.csv / results.csv)
    fixed: dict[str, Any]    # the [set] overrides
    points: tuple[SweepPoint, ...]


# ---------------------------------------------------------------------- reading
def _flatten(table: Mapping[str, Any], where: str, prefix: str = "") -> dict[str, Any]:
    """``{"loading": {"omega": x}}`` and ``{"loading.omega": x}`` -> ``{"loading.omega": x}``."""
    out: dict[str, Any] = {}
    for key, value in table.items():
        full = f"{prefix}{key}"
        if isinstance(value, Mapping):
            out |= _flatten(value, where, f"{full}.")
        elif full in out:
            raise SweepError(f"{where}: key {full} is given twice")
        else:
            out[full] = value
    return out


def _axes(grid: Mapping[str, Any], path: Path) -> tuple[dict[str, list], dict[str, list]]:
    unknown = set(grid) - {"product", "zip"}
    if unknown:
        raise SweepError(f"sweep file {path}: unknown [grid] entries {sorted(unknown)}; "
                         "valid: product, zip")
    axes = {}
    for kind in ("product", "zip"):
        table = grid.get(kind, {})
        if not isinstance(table, Mapping):
            raise SweepError(f"sweep file {path}: grid.{kind} must be a table of key = [values]")
        axes[kind] = _flatten(table, f"grid.{kind}")
        for key, values in axes[kind].items():
            if not isinstance(values, list) or not values:
                raise SweepError(f"sweep file {path}: grid.{kind}.{key} = {values!r} must be a "
                                 "non-empty list of values")
    lengths = {key: len(v) for key, v in axes["zip"].items()}
    if len(set(lengths.values())) > 1:
        raise SweepError(f"sweep file {path}: the grid.zip lists have different lengths {lengths}")
    return axes["product"], axes["zip"]


def _param_text(params: Mapping[str, Any]) -> str:
    return ", ".join(f"{k}={v!r}" for k, v in params.items())


def _positive(value: Any, key: str, unit: str) -> float:
    try:
        x = to_si(value, unit, key)
    except ValueError as exc:
        raise SceneError(str(exc)) from None
    if not (math.isfinite(x) and x > 0):
        raise SceneError(f"{key} = {value!r} must be a finite number > 0"
                         + ("" if unit == "1" else f" ({unit})"))
    return x


def resolve_point(base: Mapping[str, Any], params: Mapping[str, Any], name: str) -> Scene:
    """The validated scene of one point: base raw scene + overrides + derived keys."""
    raw: dict[str, Any] = copy.deepcopy(dict(base))
    raw["name"] = name
    for key, value in params.items():
        if key in DERIVED_KEYS:
            continue
        set_key(raw, key, value)
    scene = scene_from_dict(raw)
    if not any(k in params for k in DERIVED_KEYS):
        return scene
    if "omega_mu" in params and "fluid.mu" in params:
        raise SceneError("omega_mu and fluid.mu are both given; omega_mu sets fluid.mu")
    mu = scene.fluid.mu
    if "omega_mu" in params:
        mu = _positive(params["omega_mu"], "omega_mu", "Pa") / scene.loading.omega
    if "scale" in params:
        s = _positive(params["scale"], "scale", "1")
        raw.setdefault("tube", {})["E"] = scene.tube.E * s
        raw.setdefault("matrix", {})["G"] = scene.matrix.G * s
        mu *= s
    raw.setdefault("fluid", {})["mu"] = mu
    return scene_from_dict(raw)


def _read_toml(path: Path, what: str) -> dict:
    try:
        return tomllib.loads(path.read_text())
    except FileNotFoundError:
        raise SweepError(f"{what} {path} does not exist") from None
    except tomllib.TOMLDecodeError as exc:
        raise SweepError(f"{what} {path} is not valid TOML: {exc}") from None


def load_sweep(path: str | Path) -> Sweep:
    """Read a sweep file and validate the scene of every point (before any run).

    Raises
    ------
    SweepError
        A malformed sweep file, or an invalid point (the message names it and the key).
    """
    path = Path(path)
    data = _read_toml(path, "sweep file")
    unknown = set(data) - {"base", "name", "set", "grid"}
    if unknown:
        raise SweepError(f"sweep file {path}: unknown keys {sorted(unknown)}; "
                         "valid: base, name, set, grid")
    if not isinstance(data.get("base"), str):
        raise SweepError(f"sweep file {path}: base = \"scene.toml\" (relative to the sweep "
                         "file) is required")
    base = _read_toml(path.parent / data["base"], f"sweep file {path}: base scene")
    name = data.get("name", path.stem)
    if not isinstance(name, str) or not name:
        raise SweepError(f"sweep file {path}: name = {name!r} must be a non-empty string")
    fixed_table = data.get("set", {})
    grid = data.get("grid", {})
    if not isinstance(fixed_table, Mapping) or not isinstance(grid, Mapping):
        raise SweepError(f"sweep file {path}: [set] and [grid] must be tables")
    fixed = _flatten(fixed_table, "set")
    product, zipped = _axes(grid, path)
    seen: dict[str, str] = {}
    for where, keys in (("set", fixed), ("grid.product", product), ("grid.zip", zipped)):
        for key in keys:
            if key in seen:
                raise SweepError(f"sweep file {path}: {key} is in both [{seen[key]}] and [{where}]")
            seen[key] = where
    keys = (*product, *zipped)
    zip_rows = list(zip(*zipped.values())) if zipped else [()]
    points = []
    for i, combo in enumerate(itertools.product(*product.values(), zip_rows)):
        values = (*combo[:-1], *combo[-1])
        params = dict(zip(keys, values))
        pid = f"p{i:04d}"
        try:
            scene = resolve_point(base, fixed | params, f"{name}-{pid}")
        except SceneError as exc:
            raise SweepError(f"point {pid} ({_param_text(params) or 'no grid keys'}): {exc}") from None
        points.append(SweepPoint(pid, params, scene))
    return Sweep(path, name, keys, fixed, tuple(points))


# ---------------------------------------------------------------------- files
def _atomic_write(path: Path, text: str) -> None:
    tmp = path.with_name(f".{path.name}.tmp")
    with open(tmp, "w", newline="") as fh:
        fh.write(text)
        fh.flush()
        os.fsync(fh.fileno())
    os.replace(tmp, path)


def _csv_text(columns: tuple[str, ...], rows: list[Mapping[str, Any]]) -> str:
    buf = io.StringIO()
    writer = csv.DictWriter(buf, fieldnames=list(columns), lineterminator="\n")
    writer.writeheader()
    for row in rows:
        writer.writerow({c: _cell(row.get(c, "")) for c in columns})
    return buf.getvalue()


def _cell(value: Any) -> str:
    if isinstance(value, float):
        return repr(value)
    return str(value)


def read_results(out: str | Path) -> dict[str, dict[str, str]]:
    """The rows of ``DIR/results.csv`` by point id (values as strings); {} when none."""
    path = Path(out) / RESULTS_FILE
    if not path.exists():
        return {}
    with open(path, newline="") as fh:
        return {row["id"]: row for row in csv.DictReader(fh)}


def _record(sweep: Sweep) -> dict[str, Any]:
    points = {}
    for p in sweep.points:
        d = scene_to_dict(p.scene)
        d.pop("name")
        points[p.id] = d
    return {"points": points}


def _check_directory(sweep: Sweep, out: Path) -> None:
    """Refuse a DIR made by a different sweep (ids would name other points)."""
    path = out / SWEEP_RECORD
    new = _record(sweep)
    if path.exists():
        old = json.loads(path.read_text())["points"]
        for pid, scene in new["points"].items():
            if pid in old and old[pid] != scene:
                diff = [f"{s}.{k}" for s in scene if isinstance(scene[s], dict)
                        for k in scene[s] if old[pid].get(s, {}).get(k) != scene[s][k]]
                raise SweepError(f"{out} was made by a different sweep: point {pid} differs in "
                                 f"{', '.join(diff) or 'its scene'}; use another --out")
        if set(old) - set(new["points"]):
            raise SweepError(f"{out} was made by a different sweep (it has points "
                             f"{sorted(set(old) - set(new['points']))}); use another --out")
    _atomic_write(path, json.dumps(new, indent=1) + "\n")
    _atomic_write(out / POINTS_FILE, _csv_text(("id", *sweep.keys),
                                               [{"id": p.id} | p.params for p in sweep.points]))


# ---------------------------------------------------------------------- running
def _worker_init() -> None:
    # Each OpenFOAM process is single-core; keep the solid's BLAS/MKL to one thread too.
    for var in ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS"):
        os.environ.setdefault(var, "1")


def run_point(scene: Scene, case_dir: str, resume: bool) -> dict[str, Any]:
    """Run one point in ``case_dir`` (in a worker process); never raises for a failed run.

    Returns status, reason, the summary figures (nan when absent), steps and the wall time
    of this attempt (s).
    """
    start = time.perf_counter()
    try:
        from .fsi import RunFailed, run_coupled

        try:
            summary = run_coupled(scene, case_dir, resume=resume, progress=False).summary
        except RunFailed as exc:
            try:
                summary = json.loads((Path(case_dir) / "summary.json").read_text())
            except (OSError, ValueError):
                summary = {}
            if summary.get("status", "finished") == "finished":
                summary = {"status": "failed", "reason": str(exc)}
    except Exception as exc:  # any failure of one point is recorded, the sweep goes on
        summary = {"status": "error", "reason": f"{type(exc).__name__}: {exc}"}
    row = {"status": summary.get("status", "error"),
           "reason": " ".join(str(summary.get("reason", "")).split())}
    for key in FIGURES:
        value = summary.get(key)
        row[key] = float(value) if isinstance(value, (int, float)) else float("nan")
    row["steps"] = summary.get("steps", "")
    row["wall_time_s"] = time.perf_counter() - start
    return row


@dataclass
class SweepOutcome:
    out: Path
    ran: list[str]           # ids run this time
    skipped: list[str]       # ids already finished
    failed: list[str]        # ids whose row is not finished (after this run)
    results_path: Path


def run_sweep(sweep: Sweep, out: str | Path, workers: int = 1, progress: bool = True,
              runner: Callable[[Scene, str, bool], dict] = run_point) -> SweepOutcome:
    """Run every point of ``sweep`` not yet finished in ``out``, ``workers`` at a time.

    ``results.csv`` is rewritten atomically after each point. Points whose case directory
    holds a checkpoint are resumed.
    """
    from tqdm import tqdm

    if workers < 1:
        raise SweepError(f"--workers = {workers} must be >= 1")
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    _check_directory(sweep, out)
    columns = ("id", *sweep.keys, *RESULT_TAIL)
    rows: dict[str, dict[str, Any]] = read_results(out)
    by_id = {p.id: p for p in sweep.points}
    skipped = [pid for pid, row in rows.items() if row.get("status") == "finished" and pid in by_id]
    todo = [p for p in sweep.points if p.id not in skipped]

    def write() -> None:
        ordered = [rows[p.id] for p in sweep.points if p.id in rows]
        _atomic_write(out / RESULTS_FILE, _csv_text(columns, ordered))

    write()
    bar = tqdm(total=len(sweep.points), initial=len(skipped), desc=sweep.name, unit="point",
               disable=not progress)
    ran: list[str] = []
    try:
        if todo:
            # spawn: clean workers (no inherited threads or BLAS state from this process)
            pool = ProcessPoolExecutor(max_workers=min(workers, len(todo)),
                                       mp_context=multiprocessing.get_context("spawn"),
                                       initializer=_worker_init)
            try:
                futures = {}
                for p in todo:
                    case = out / POINTS_DIR / p.id
                    resume = (case / "checkpoint" / "state.npz").exists()
                    futures[pool.submit(runner, p.scene, str(case), resume)] = p
                pending = set(futures)
                while pending:
                    done, pending = wait(pending, return_when=FIRST_COMPLETED)
                    for fut in sorted(done, key=lambda f: futures[f].id):
                        p = futures[fut]
                        try:
                            result = fut.result()
                        except Exception as exc:  # the worker process died
                            result = {"status": "error", "reason": f"{type(exc).__name__}: {exc}"}
                        rows[p.id] = {"id": p.id} | p.params | result
                        ran.append(p.id)
                        write()
                        bar.update(1)
                        if result["status"] != "finished":
                            bar.write(f"{p.id}: {result['status']}: {result['reason'][:200]}")
            except BaseException:
                # Ctrl-C or an error here: stop the workers now (the points they were running
                # have checkpoints and resume on the next run); results.csv is consistent.
                procs = list((pool._processes or {}).values())  # before shutdown clears it
                pool.shutdown(wait=False, cancel_futures=True)
                for proc in procs:
                    proc.terminate()
                raise
            finally:
                pool.shutdown(wait=True)
    finally:
        bar.close()
    failed = [p.id for p in sweep.points if rows.get(p.id, {}).get("status") != "finished"]
    return SweepOutcome(out, ran, skipped, failed, out / RESULTS_FILE)
