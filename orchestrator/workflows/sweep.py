"""Parameter sweeps: a TOML sweep file -> validated points -> runs in a process pool or on Dask.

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

Every point's scene is validated before anything runs, including the up-front feasibility
check (:mod:`orchestrator.models.feasibility`: the dry cross-section must reach the point's
peak amplitude; one ramp per distinct geometry, tube, matrix and mesh level, to the largest
amplitude of the sweep); errors name the point and the key.

Fidelity
--------
Each point runs through :func:`orchestrator.workflows.simulate.run_scene`, so at the model its
``numerics.fidelity`` names: ``"3d"`` (coupled OpenFOAM + solid), ``"slice"`` or ``"auto"``
(the cheapest valid model, chosen per point; the choice is in its ``summary.json``). A
sweep picks it for all its points with ``[set] "numerics.fidelity" = "auto"``, or varies
it like any other key.

Running
-------
Locally (the default), ``workers`` spawned processes run one point each at a time.
With ``scheduler`` (``macfsi sweep ... --scheduler tcp://host:8786``) the points are
Dask tasks (``dask.distributed``, one task per point) on the workers of that scheduler;
how many run at once is the number of worker threads, so start the workers with
``dask worker tcp://host:8786 --nthreads 1`` (one point per process; the worker's nanny
sets ``OMP_NUM_THREADS`` etc. to 1, and :func:`run_point` does too where unset). The
workers need macfsi installed and OpenFOAM on their PATH, and **the output directory must
be on a filesystem that every worker sees at the same absolute path** (the points' case
directories are written by the workers; a point whose worker cannot see it is recorded
as an error saying so). An unreachable scheduler stops the sweep before anything is
written. Both backends share one loop that records each completed point in
``results.csv``. Ctrl-C cancels the points not yet started; with Dask, the points already
running go on to their end on their workers (Dask cannot stop a running task), their
case directories locked meanwhile, so a rerun records such a point as ``busy`` and runs
it on the following rerun.

Output directory
----------------
``DIR/points.csv`` (id and parameters), ``DIR/sweep.json`` (each point's resolved scene,
so that a rerun with a changed sweep file into the same DIR is refused),
``DIR/points/<id>/`` (each point's run directory, as ``macfsi run`` makes it, with an
empty ``DIR/points/.<id>.lock`` held while it runs) and
``DIR/results.csv``: one row per point that has run (finished or failed), rewritten
atomically (temporary file + ``os.replace``) after each point, so a Ctrl-C or a kill
always leaves a consistent file. A rerun skips the points whose row says ``finished``;
the others run again, resuming from their checkpoint when they have one.
"""

from __future__ import annotations

import contextlib
import copy
import csv
import fcntl
import io
import itertools
import json
import logging
import math
import multiprocessing
import os
import signal
import socket
import threading
import time
import tomllib
import uuid
from collections.abc import Callable, Iterable, Iterator, Mapping
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from orchestrator.outputs.layout import SUMMARY_FILE, checkpoint_path
from orchestrator.problem.scene import Scene, SceneError, scene_from_dict, scene_to_dict, set_key
from orchestrator.problem.units import to_si

log = logging.getLogger(__name__)

DERIVED_KEYS = ("omega_mu", "scale")
POINTS_DIR = "points"
POINTS_FILE = "points.csv"
RESULTS_FILE = "results.csv"
SWEEP_RECORD = "sweep.json"
#: Figures taken from each point's summary.json (nan when a run has none, e.g. < 1 cycle).
FIGURES = (
    "efficiency",
    "efficiency_cycle_change",
    "energy_dissipated",
    "energy_input",
    "max_p_center",
    "max_v_exit",
    "closure_mid",
    "closure_exit",
    "mean_coupling_iterations",
)
RESULT_TAIL = ("status", "reason", *FIGURES, "steps", "wall_time_s")


class SweepError(Exception):
    """A sweep cannot run: an unreachable or missing Dask scheduler, ``--workers`` < 1, or a
    sweep directory made by another sweep. Not a scene error."""


class SweepFileError(SweepError, ValueError):
    """Invalid sweep file content: malformed, or an invalid point (the message names the
    point and the key)."""


@dataclass(frozen=True)
class SweepPoint:
    id: str
    params: dict[str, Any]  # grid key -> value as written in the sweep file
    scene: Scene


@dataclass(frozen=True)
class Sweep:
    path: Path
    name: str
    keys: tuple[str, ...]  # the grid keys (columns of points.csv / results.csv)
    fixed: dict[str, Any]  # the [set] overrides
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
            raise SweepFileError(f"{where}: key {full} is given twice")
        else:
            out[full] = value
    return out


def _axes(grid: Mapping[str, Any], path: Path) -> tuple[dict[str, list], dict[str, list]]:
    unknown = set(grid) - {"product", "zip"}
    if unknown:
        raise SweepFileError(
            f"sweep file {path}: unknown [grid] entries {sorted(unknown)}; valid: product, zip"
        )
    axes = {}
    for kind in ("product", "zip"):
        table = grid.get(kind, {})
        if not isinstance(table, Mapping):
            raise SweepFileError(f"sweep file {path}: grid.{kind} must be a table of key = [values]")
        axes[kind] = _flatten(table, f"grid.{kind}")
        for key, values in axes[kind].items():
            if not isinstance(values, list) or not values:
                raise SweepFileError(
                    f"sweep file {path}: grid.{kind}.{key} = {values!r} must be a non-empty list of values"
                )
    lengths = {key: len(v) for key, v in axes["zip"].items()}
    if len(set(lengths.values())) > 1:
        raise SweepFileError(f"sweep file {path}: the grid.zip lists have different lengths {lengths}")
    return axes["product"], axes["zip"]


def _param_text(params: Mapping[str, Any]) -> str:
    return ", ".join(f"{k}={v!r}" for k, v in params.items())


def _point_text(pid: str, params: Mapping[str, Any]) -> str:
    """How an error names a point: its id and grid values."""
    return f"point {pid} ({_param_text(params) or 'no grid keys'})"


def _positive(value: Any, key: str, unit: str) -> float:
    try:
        x = to_si(value, unit, key)
    except ValueError as exc:
        raise SceneError(str(exc)) from None
    if not (math.isfinite(x) and x > 0):
        raise SceneError(
            f"{key} = {value!r} must be a finite number > 0" + ("" if unit == "1" else f" ({unit})")
        )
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
        raise SweepFileError(f"{what} {path} does not exist") from None
    except tomllib.TOMLDecodeError as exc:
        raise SweepFileError(f"{what} {path} is not valid TOML: {exc}") from None


def load_sweep(path: str | Path, check: bool = True) -> Sweep:
    """Read a sweep file and validate the scene of every point (before any run).

    Parameters
    ----------
    path : str or Path
        The sweep file.
    check : bool
        Also run the feasibility check of every point
        (:class:`~orchestrator.models.feasibility.FeasibilityCheck`; seconds per distinct
        section, whatever the number of points).

    Raises
    ------
    SweepFileError
        A malformed sweep file, or an invalid or infeasible point (the message names it
        and the key).
    """
    path = Path(path)
    data = _read_toml(path, "sweep file")
    unknown = set(data) - {"base", "name", "set", "grid"}
    if unknown:
        raise SweepFileError(
            f"sweep file {path}: unknown keys {sorted(unknown)}; valid: base, name, set, grid"
        )
    if not isinstance(data.get("base"), str):
        raise SweepFileError(
            f'sweep file {path}: base = "scene.toml" (relative to the sweep file) is required'
        )
    base = _read_toml(path.parent / data["base"], f"sweep file {path}: base scene")
    name = data.get("name", path.stem)
    if not isinstance(name, str) or not name:
        raise SweepFileError(f"sweep file {path}: name = {name!r} must be a non-empty string")
    fixed_table = data.get("set", {})
    grid = data.get("grid", {})
    if not isinstance(fixed_table, Mapping) or not isinstance(grid, Mapping):
        raise SweepFileError(f"sweep file {path}: [set] and [grid] must be tables")
    fixed = _flatten(fixed_table, "set")
    product, zipped = _axes(grid, path)
    seen: dict[str, str] = {}
    for where, keys in (("set", fixed), ("grid.product", product), ("grid.zip", zipped)):
        for key in keys:
            if key in seen:
                raise SweepFileError(f"sweep file {path}: {key} is in both [{seen[key]}] and [{where}]")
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
            raise SweepFileError(f"{_point_text(pid, params)}: {exc}") from None
        points.append(SweepPoint(pid, params, scene))
    if check:
        check_feasible(points)
    return Sweep(path, name, keys, fixed, tuple(points))


def check_feasible(points: list[SweepPoint], error: type[Exception] = SweepFileError) -> None:
    """Refuse the points at the first whose dry section cannot reach its peak (``error``
    names it and counts the others refused)."""
    from orchestrator.models.feasibility import FeasibilityCheck, InfeasibleScene

    checker = FeasibilityCheck()
    checker.prepare(p.scene for p in points)  # one ramp per section, to its largest |A/H|
    refused = []
    for p in points:
        try:
            checker.check(p.scene)
        except InfeasibleScene as exc:
            refused.append((p, exc))
    if refused:
        p, exc = refused[0]
        more = f" ({len(refused) - 1} more points likewise)" if len(refused) > 1 else ""
        raise error(f"{_point_text(p.id, p.params)}: {exc}{more}")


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
    """Refuse a DIR made by a different sweep (ids would name other points).

    A key the record lacks is one macfsi gained after DIR was made: it is not a
    difference, and the points continue with its value now (logged, so that a rerun can
    ``--set`` the old behaviour)."""
    path = out / SWEEP_RECORD
    new = _record(sweep)
    if path.exists():
        old = json.loads(path.read_text())["points"]
        added: dict[str, Any] = {}
        for pid, scene in new["points"].items():
            if pid not in old:
                continue
            sections = [s for s in scene if isinstance(scene[s], dict)]
            diff = [
                f"{s}.{k}"
                for s in sections
                for k in scene[s]
                if k in old[pid].get(s, {}) and old[pid][s][k] != scene[s][k]
            ]
            if diff or any(old[pid].get(s) != v for s, v in scene.items() if s not in sections):
                raise SweepError(
                    f"{out} was made by a different sweep: point {pid} differs in "
                    f"{', '.join(diff) or 'its scene'}; use another --out"
                )
            added |= {
                f"{s}.{k}": v for s in sections for k, v in scene[s].items() if k not in old[pid].get(s, {})
            }
        if set(old) - set(new["points"]):
            raise SweepError(
                f"{out} was made by a different sweep (it has points "
                f"{sorted(set(old) - set(new['points']))}); use another --out"
            )
        if added:
            log.warning(
                "%s was made before macfsi had %s: its points continue with %s",
                out,
                ", ".join(sorted(added)),
                ", ".join(f"{k} = {v!r}" for k, v in sorted(added.items())),
            )
    _atomic_write(path, json.dumps(new, indent=1) + "\n")
    _atomic_write(
        out / POINTS_FILE, _csv_text(("id", *sweep.keys), [{"id": p.id} | p.params for p in sweep.points])
    )


# ---------------------------------------------------------------------- running
#: Thread-count variables set to 1 in every worker: each OpenFOAM process is single-core,
#: and the solid's BLAS/MKL must not start a thread per core in each of N workers.
SINGLE_THREAD_ENV = ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS")
#: Default time (s) to wait for a Dask scheduler to answer before giving up.
CONNECT_TIMEOUT_S = 10.0

#: What a backend yields as each point completes: the point and a call returning its row
#: (raising when the worker died or the task was lost).
_Completed = Iterator[tuple[SweepPoint, Callable[[], dict[str, Any]]]]
_Task = tuple[SweepPoint, str, bool]  # point, absolute case directory, resume


def _single_thread_env() -> None:
    for var in SINGLE_THREAD_ENV:
        os.environ.setdefault(var, "1")


def _worker_init() -> None:
    """Initializer of the local pool's (spawned) worker processes: one thread each."""
    _single_thread_env()


@contextlib.contextmanager
def _point_lock(case: Path) -> Iterator[bool]:
    """Hold ``points/.<id>.lock`` while a point runs; yields False when another process has it.

    Guards a case directory against two runs at once, e.g. a rerun while a Dask task of an
    interrupted sweep still runs on its worker (Dask cannot stop a running task).
    """
    case.parent.mkdir(parents=True, exist_ok=True)
    with open(case.parent / f".{case.name}.lock", "a") as fh:
        try:
            fcntl.flock(fh, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            yield False
            return
        except OSError as exc:  # a filesystem without locks: run unguarded
            log.warning("cannot lock %s (%s); running it unguarded", case, exc)
            yield True
            return
        try:
            yield True
        finally:
            fcntl.flock(fh, fcntl.LOCK_UN)


def _run_summary(scene: Scene, case: Path, resume: bool, loops: bool) -> dict[str, Any]:
    from orchestrator.models.driver import RunFailed
    from orchestrator.workflows.simulate import run_scene

    try:
        # check=False: load_sweep has checked every point's feasibility
        return run_scene(scene, case, resume=resume, progress=False, check=False, plot=loops).summary
    except RunFailed as exc:
        try:
            summary = json.loads((case / SUMMARY_FILE).read_text())
        except (OSError, ValueError):
            summary = {}
        if summary.get("status", "finished") == "finished":
            summary = {"status": exc.status, "reason": str(exc)}
        return summary


def run_point(scene: Scene, case_dir: str, resume: bool, loops: bool = False) -> dict[str, Any]:
    """Run one point in ``case_dir`` = ``OUT/points/<id>`` (in a worker); never raises.

    The scene runs through :func:`orchestrator.workflows.simulate.run_scene`, so at the model its
    ``numerics.fidelity`` names. Sets the :data:`SINGLE_THREAD_ENV` variables to 1 where
    unset (Dask's nanny already does so before a worker starts; this also covers the
    OpenFOAM subprocesses of workers started without one).

    Parameters
    ----------
    scene : Scene
        The point's validated scene.
    case_dir : str
        Its run directory, an absolute path inside the sweep directory ``OUT``; ``OUT``
        must be visible here (a shared filesystem for Dask workers on other machines).
    resume : bool
        Continue from the checkpoint in ``case_dir`` (a fresh run when there is none).
    loops : bool
        Draw the point's hysteresis loop (``hysteresis.png``). Off by default: drawing it
        took a third of a slice point whose section table is cached, and the sweep's
        report plots the map; ``history.csv`` holds each loop.

    Returns
    -------
    dict
        ``status`` (``finished``, the run's own status such as ``diverged``, ``failed``,
        ``busy`` when another process is running this point, or ``error``), ``reason``,
        the :data:`FIGURES` (nan when absent), ``steps`` and ``wall_time_s`` (s) of this
        attempt.
    """
    start = time.perf_counter()
    _single_thread_env()
    case = Path(case_dir)
    out = case.parent.parent
    try:
        if not (out / SWEEP_RECORD).exists():
            summary = {
                "status": "error",
                "reason": f"the sweep directory {out} is not visible on "
                f"{socket.gethostname()}: it must be on a filesystem shared "
                "by every worker, at the same path",
            }
        else:
            with _point_lock(case) as held:
                if held:
                    summary = _run_summary(scene, case, resume, loops)
                else:
                    summary = {
                        "status": "busy",
                        "reason": f"{case} is being run by another process (e.g. a "
                        "Dask task of an interrupted sweep); rerun when it "
                        "has stopped",
                    }
    except Exception as exc:  # any failure of one point is recorded, the sweep goes on
        summary = {"status": "error", "reason": f"{type(exc).__name__}: {exc}"}
    row = {
        "status": summary.get("status", "error"),
        "reason": " ".join(str(summary.get("reason", "")).split()),
    }
    for key in FIGURES:
        value = summary.get(key)
        row[key] = float(value) if isinstance(value, (int, float)) else float("nan")
    row["steps"] = summary.get("steps", "")
    row["wall_time_s"] = time.perf_counter() - start
    return row


def _tables_first(tasks: list[_Task]) -> Iterator[_Task]:
    """``tasks`` with, first, one point per distinct slice section table (in sweep order),
    then the rest in sweep order; lazily, so that the workers start on the first while the
    later ones' tables are still being looked up (a pressure probe each: section solves).

    Each table is built by the first point that needs it; the others wait for it in the
    shared cache. In sweep order the workers' first points mostly need the same table and
    all but one wait; this way they build different tables at once (the 120-point map's
    10 tables). Unchanged when the table cache is off.
    """
    from orchestrator.models import section_cache
    from orchestrator.models.slice import first_table_key
    from orchestrator.problem.fidelity import choose_fidelity

    if section_cache.cache_dir() is None:
        yield from tasks
        return
    keys: set[str] = set()
    lead: set[int] = set()
    for i, (p, _, _) in enumerate(tasks):
        scene = p.scene
        if scene.numerics.fidelity == "auto":
            scene = choose_fidelity(scene).apply(scene)
        if scene.numerics.fidelity != "slice":
            continue
        try:
            key = first_table_key(scene)
        except Exception as exc:  # the point's own run reports it
            log.debug("no table key for %s: %s", p.id, exc)
            continue
        if key not in keys:
            keys.add(key)
            lead.add(i)
            yield tasks[i]
    yield from (t for i, t in enumerate(tasks) if i not in lead)


@contextlib.contextmanager
def _terminate_as_interrupt() -> Iterator[None]:
    """While a sweep runs, SIGTERM (``kill``, a batch system's stop) raises KeyboardInterrupt
    in the main thread, so the sweep stops its workers as on Ctrl-C. Python's default is to
    die at once, which left the pool's workers running their points unattended."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def interrupt(signum: int, frame: Any) -> None:
        raise KeyboardInterrupt(f"signal {signum}")

    previous = signal.signal(signal.SIGTERM, interrupt)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous)


def _pool_results(
    tasks: Iterable[_Task], runner: Callable[[Scene, str, bool], dict], workers: int
) -> _Completed:
    """Run ``tasks`` in a local pool of ``workers`` spawned processes; yield them as they complete."""
    # spawn: clean workers (no inherited threads or BLAS state from this process)
    pool = ProcessPoolExecutor(
        max_workers=workers,
        mp_context=multiprocessing.get_context("spawn"),
        initializer=_worker_init,
    )
    try:
        futures = {pool.submit(runner, p.scene, case, resume): p for p, case, resume in tasks}
        pending = set(futures)
        while pending:
            done, pending = wait(pending, return_when=FIRST_COMPLETED)
            for fut in sorted(done, key=lambda f: futures[f].id):
                yield futures[fut], fut.result
    except BaseException:
        # Ctrl-C, an error or the consumer stopping: stop the workers now (the points they
        # were running have checkpoints and resume on the next run).
        procs = list((pool._processes or {}).values())  # before shutdown clears it
        pool.shutdown(wait=False, cancel_futures=True)
        for proc in procs:
            proc.terminate()
        raise
    finally:
        pool.shutdown(wait=True)


def _dask_results(
    client: Any, tasks: Iterable[_Task], runner: Callable[[Scene, str, bool], dict], prefix: str
) -> _Completed:
    """Submit ``tasks`` to a Dask cluster, one task per point; yield them as they complete."""
    from distributed import as_completed

    futures = []
    try:
        by_key = {}
        for p, case, resume in tasks:
            fut = client.submit(runner, p.scene, case, resume, key=f"{prefix}-{p.id}", pure=False)
            by_key[fut.key] = p
            futures.append(fut)
        for fut in as_completed(futures, loop=client.loop):
            yield by_key[fut.key], fut.result
    except BaseException:
        # Pending points never start; running ones go on to their end on their workers
        # (Dask cannot stop a task): their directories stay locked until then.
        try:
            client.cancel(futures, force=True)
        except Exception as exc:
            log.warning("could not cancel the sweep's Dask tasks: %s", exc)
        raise


def _connect(scheduler: Any, timeout: float) -> tuple[Any, bool]:
    """The Dask client for ``scheduler`` (an address or a Client) and whether we opened it."""
    try:
        from distributed import Client
    except ImportError:
        raise SweepError(
            f"--scheduler {scheduler}: Dask is not installed (pip install 'dask[distributed]')"
        ) from None
    if isinstance(scheduler, Client):
        return scheduler, False
    try:
        client = Client(scheduler, timeout=timeout, set_as_default=False)
    except (OSError, TimeoutError, ValueError, TypeError) as exc:
        raise SweepError(
            f"--scheduler {scheduler}: cannot connect to a Dask scheduler there "
            f"within {timeout:g} s ({exc}); start one with `dask scheduler` "
            "and workers with `dask worker ADDRESS --nthreads 1`"
        ) from None
    return client, True


@dataclass(frozen=True)
class SweepOutcome:
    out: Path
    ran: list[str]  # ids run this time
    skipped: list[str]  # ids already finished
    failed: list[str]  # ids whose row is not finished (after this run)
    results_path: Path


def run_sweep(
    sweep: Sweep,
    out: str | Path,
    workers: int = 1,
    progress: bool = True,
    runner: Callable[[Scene, str, bool], dict] = run_point,
    scheduler: Any = None,
    connect_timeout: float | None = None,
) -> SweepOutcome:
    """Run every point of ``sweep`` not yet finished in ``out``.

    ``results.csv`` is rewritten atomically after each point (either backend). Points whose
    case directory holds a checkpoint are resumed.

    Parameters
    ----------
    sweep : Sweep
        The validated sweep (:func:`load_sweep`).
    out : str or Path
        The sweep directory; with ``scheduler`` it must be on a filesystem every worker
        sees at the same absolute path.
    workers : int
        Points run at once in the local process pool; not used with ``scheduler`` (there
        the cluster's worker threads set it).
    progress : bool
        Show a progress bar (points) and one line per point that did not finish.
    runner : callable
        ``runner(scene, case_dir, resume) -> row``; :func:`run_point` unless a test swaps it.
    scheduler : str or distributed.Client, optional
        A Dask scheduler address (``"tcp://host:8786"``) or a connected Client: run the
        points as Dask tasks on its workers instead of the local pool.
    connect_timeout : float, optional
        Time (s) to wait for the scheduler to answer; default :data:`CONNECT_TIMEOUT_S`.

    Raises
    ------
    SweepError
        ``workers`` < 1, an unreachable scheduler (before anything is written or run), or
        ``out`` made by a different sweep.
    """
    if workers < 1:
        raise SweepError(f"--workers = {workers} must be >= 1")
    client, own_client = None, False
    if scheduler is not None:
        timeout = CONNECT_TIMEOUT_S if connect_timeout is None else connect_timeout
        client, own_client = _connect(scheduler, timeout)
    try:
        return _run_sweep(sweep, Path(out), workers, progress, runner, client)
    finally:
        if own_client:
            client.close()


def _run_sweep(
    sweep: Sweep,
    out: Path,
    workers: int,
    progress: bool,
    runner: Callable[[Scene, str, bool], dict],
    client: Any,
) -> SweepOutcome:
    from tqdm import tqdm

    out.mkdir(parents=True, exist_ok=True)
    _check_directory(sweep, out)
    columns = ("id", *sweep.keys, *RESULT_TAIL)
    rows: dict[str, dict[str, Any]] = read_results(out)
    by_id = {p.id: p for p in sweep.points}
    skipped = [pid for pid, row in rows.items() if row.get("status") == "finished" and pid in by_id]
    tasks = []
    for p in sweep.points:
        if p.id not in skipped:
            case = out.resolve() / POINTS_DIR / p.id  # absolute: workers' cwd may differ
            tasks.append((p, str(case), checkpoint_path(case).exists()))

    def write() -> None:
        ordered = [rows[p.id] for p in sweep.points if p.id in rows]
        _atomic_write(out / RESULTS_FILE, _csv_text(columns, ordered))

    write()
    ran: list[str] = []
    if tasks and client is not None:
        if not client.scheduler_info().get("workers"):
            log.warning("the Dask scheduler has no workers yet; the points wait for some")
        prefix = f"{sweep.name}-{uuid.uuid4().hex[:8]}"  # unique per run: no stale results
        completed = _dask_results(client, _tables_first(tasks), runner, prefix)
    elif tasks:
        completed = _pool_results(_tables_first(tasks), runner, min(workers, len(tasks)))
    else:
        completed = (done for done in ())
    with (
        _terminate_as_interrupt(),
        tqdm(
            total=len(sweep.points), initial=len(skipped), desc=sweep.name, unit="point", disable=not progress
        ) as bar,
        contextlib.closing(completed),
    ):
        for p, result in completed:
            try:
                row = result()
            except Exception as exc:  # the worker process died, or the task was lost
                row = {"status": "error", "reason": f"{type(exc).__name__}: {exc}"}
            rows[p.id] = {"id": p.id} | p.params | row
            ran.append(p.id)
            write()
            bar.update(1)
            if row["status"] != "finished":
                bar.write(f"{p.id}: {row['status']}: {row['reason'][:200]}")
    failed = [p.id for p in sweep.points if rows.get(p.id, {}).get("status") != "finished"]
    return SweepOutcome(out, ran, skipped, failed, out / RESULTS_FILE)
