"""Run one pimpleFoam time step from t_n as often as the coupler asks, then accept it.

Every :meth:`FoamRunner.step` restarts OpenFOAM from the time directory of t_n, whose
``polyMesh/points``, ``meshPhi``, ``U_0``, ``Uf_0`` and ``V0`` make the restart exact.
Only ``t_n/pointDisplacement`` (the wall values) and ``system/controlDict`` change between
Picard iterations (and, with a given mesh motion, ``t_n/polyMesh/points0``); the output
directory t_n+dt is removed before each run because a stale one makes OpenFOAM silently
run zero steps.

With ``CaseConfig.mesh_motion = "harmonic"`` the caller moves the mesh: the runner gets a
``mesh_motion`` callable (every point's displacement from the wall's; the orchestrator's is
a finite-element harmonic extension), checks that no cell of the moved mesh inverts or
folds (before OpenFOAM runs), and writes its points as ``t_n/polyMesh/points0``, the motion
solver's reference, with zero ``pointDisplacement``. OpenFOAM's ``displacementLaplacian``
then moves nothing relative to that reference, so the mesh at t_n+dt is exactly those
points (``points0`` is read from the latest time directory that has one; it is written
afresh before every run and removed from kept directories).
"""

from __future__ import annotations

import logging
import math
import os
import shutil
import subprocess
import time as _time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from . import layout
from .case import CaseConfig, FoamCase, open_case, write_control_dict, write_field
from .errors import (
    FoamFatalError,
    MissingOutputError,
    NegativeCellVolumeError,
    StepNotRunError,
    check_log,
    outer_loops,
)
from .foamfile import FoamHeader, Uniform, read_foam, write_foam
from .mesh import HexMesh, cell_volumes, face_geometry, inverted_corners

__all__ = ["FoamRunner", "MeshMotion", "StepResult"]

log = logging.getLogger(__name__)

#: Mesh motion given to the runner: (P, 3) wall displacement, m, in ``wall_point_ids`` order
#: -> (N, 3) displacement of every mesh point from the initial mesh, m.
MeshMotion = Callable[[np.ndarray], np.ndarray]


@dataclass(frozen=True, eq=False)
class StepResult:
    """Fluid results at the end of one step, SI units.

    Attributes
    ----------
    time : float
        End time t_n + dt (s).
    face_traction : (F, 3)
        Traction on the solid per wall face (Pa): ``rho (p n - tau_w)`` with ``n`` the
        unit normal out of the fluid (into the solid). Faces in ``FoamCase.wall_faces`` order.
    face_centres, face_normals : (F, 3)
        Wall face centres (m) and unit normals out of the fluid, on the moved mesh.
    face_areas : (F,)
        Wall face areas (m^2).
    point_traction : (P, 3)
        Area-weighted average of the adjacent face tractions (Pa), per ``wall_point_ids``.
    point_force : (P, 3)
        Lumped nodal forces (N): each face gives a quarter of its force to each node.
    force : (3,)
        Resultant force of the fluid on the wall (N), for the modelled quarter.
    exit_flow_rate : float
        Volumetric flow out of the outlet patch(es) (m^3/s), for the modelled quarter.
    centre_pressure : float
        Pressure (Pa) of the cell nearest the tube centre (origin: axis at z = 0); a
        cell-centre value, half a cell off the axis and off z = 0, not extrapolated.
    exit_velocity : (3,)
        Velocity (m/s) of the outlet cell nearest the axis (farthest from the walls):
        the cell-centre value, which the zeroGradient outlet also takes on its face.
    log_path : Path
    wall_time : float
        Wall-clock time of the OpenFOAM run (s).
    outer_loops : int
        PIMPLE outer loops the step took.
    """

    time: float
    face_traction: np.ndarray
    face_centres: np.ndarray
    face_normals: np.ndarray
    face_areas: np.ndarray
    point_traction: np.ndarray
    point_force: np.ndarray
    force: np.ndarray
    exit_flow_rate: float
    centre_pressure: float
    exit_velocity: np.ndarray
    log_path: Path
    wall_time: float
    outer_loops: int = 0


def _check_cells(
    points: np.ndarray, cells: np.ndarray, when: str, case_dir: Path, log_path: Path | None
) -> None:
    """Raise :class:`NegativeCellVolumeError` if a cell has volume <= 0 or a folded corner."""
    vol = cell_volumes(points, cells)
    if np.any(vol <= 0):
        bad = np.flatnonzero(vol <= 0)
        raise NegativeCellVolumeError(
            f"{len(bad)} cells with volume <= 0 {when} (first: cell {bad[0]}, {vol[bad[0]]:.3g} m^3)",
            case_dir,
            log_path,
        )
    folded = inverted_corners(points, cells)
    if folded.size:
        raise NegativeCellVolumeError(
            f"{len(folded)} cells with an inverted corner {when} (first: cell {folded[0]})",
            case_dir,
            log_path,
        )


def _time_dirs(case_dir: Path) -> dict[str, float]:
    """Time directory names and values (``constant``/``system`` are not numbers)."""
    out = {}
    for d in case_dir.iterdir():
        if d.is_dir():
            try:
                out[d.name] = float(d.name)
            except ValueError:
                pass
    return out


def time_directories(case_dir: str | Path) -> dict[str, float]:
    """A case's time directory names and their times (s)."""
    return _time_dirs(Path(case_dir))


def read_cell_field(case_dir: str | Path, time_name: str, name: str, n_cells: int) -> np.ndarray:
    """A volume field's cell values at a time directory: (n_cells,) or (n_cells, 3).

    Raises
    ------
    MissingOutputError
        The field is not in that time directory.
    """
    path = Path(case_dir) / time_name / name
    if not path.exists():
        raise MissingOutputError(f"{path} does not exist", Path(case_dir), None)
    f = read_foam(path)
    width = 3 if "vector" in f.header.cls.lower() else 1
    return np.array(_internal(f.body, n_cells, width), dtype=float)


def _internal(field_body: dict, n: int, width: int) -> np.ndarray:
    """internalField as an array, expanding ``uniform``."""
    v = field_body["internalField"]
    if isinstance(v, Uniform):
        return np.broadcast_to(np.asarray(v.value, dtype=float), (n, width) if width > 1 else (n,))
    return np.asarray(v)


def _patch_values(patch: dict) -> np.ndarray:
    """``value`` of a boundary patch entry as an array (``uniform`` stays a scalar)."""
    v = patch["value"]
    return np.asarray(v.value if isinstance(v, Uniform) else v, dtype=float)


class FoamRunner:
    """Steps one case directory.

    Parameters
    ----------
    case : FoamCase
        From :func:`foam_case.case.write_case` or :func:`foam_case.case.open_case`.
    timeout : float, optional
        Seconds allowed per OpenFOAM run.
    mesh_motion : MeshMotion, optional
        Every mesh point's displacement from the wall's (see :data:`MeshMotion`). Required
        with ``case.config.mesh_motion == "harmonic"`` (a moving wall), not allowed otherwise.

    Attributes
    ----------
    time : float
        Current accepted time t_n (s).
    wall_point_ids : (P,) int
        Input point ids of the moving wall, the order of displacements and point results.
    """

    def __init__(
        self, case: FoamCase, timeout: float | None = None, mesh_motion: MeshMotion | None = None
    ) -> None:
        self.case = case
        self.case_dir = case.case_dir
        self.timeout = timeout
        self.time = 0.0
        self.time_name = layout.INITIAL_TIME
        self.step_index = 0
        self.iteration = 0
        self._pending: tuple[str, float] | None = None
        self._last_log: Path | None = None
        self._kept: set[str] = {layout.INITIAL_TIME}
        mesh, poly = case.mesh, case.polymesh
        centres = mesh.cell_centres()
        self._centre_cell = int(np.argmin(np.linalg.norm(centres, axis=1)))
        outlets = case.config.patches_with("outlet")
        self._outlets = outlets
        if outlets:
            exit_cells = poly.patch_owners(outlets[0])
            self._exit_cell = int(exit_cells[np.argmin(np.linalg.norm(centres[exit_cells, :2], axis=1))])
        else:
            self._exit_cell = -1
        cfg = case.config
        given = cfg.moving and cfg.mesh_motion == "harmonic"  # the caller moves the mesh
        if given and mesh_motion is None:
            raise ValueError(
                "FoamRunner: CaseConfig.mesh_motion 'harmonic' needs a mesh_motion callable "
                "(every point's displacement from the wall's)"
            )
        if mesh_motion is not None and not given:
            raise ValueError(
                "FoamRunner: mesh_motion given, but the case takes none (that needs a "
                f"moving_wall patch and CaseConfig.mesh_motion 'harmonic', got {cfg.mesh_motion!r})"
            )
        self.mesh_motion = mesh_motion

    @classmethod
    def attach(
        cls,
        case_dir: str | Path,
        mesh: HexMesh,
        config: CaseConfig,
        timeout: float | None = None,
        mesh_motion: MeshMotion | None = None,
    ) -> FoamRunner:
        """Runner for a case directory written before (e.g. to resume a run); writes nothing.

        It starts at t = 0; call :meth:`resume` to continue from a later accepted time.
        ``timeout`` and ``mesh_motion`` as for the constructor.
        """
        return cls(open_case(case_dir, mesh, config), timeout, mesh_motion)

    def resume(self, time_name: str, step_index: int) -> None:
        """Continue from the accepted time directory ``time_name`` after ``step_index`` steps.

        Directories after it (left by an interrupted run) are removed at the next step.
        """
        if not (self.case_dir / time_name).is_dir():
            raise FileNotFoundError(f"resume: no time directory {self.case_dir / time_name}")
        if int(step_index) != step_index or step_index < 0:
            raise ValueError(f"resume: step_index must be an integer >= 0, got {step_index}")
        self.time, self.time_name = float(time_name), time_name
        self.step_index, self.iteration, self._pending = int(step_index), 0, None
        self._restore_accepted(time_name)  # a quasi-steady step was interrupted
        interval = self.case.config.paraview_interval
        if interval and self.step_index % interval == 0:
            self._kept.add(time_name)

    @property
    def wall_point_ids(self) -> np.ndarray:
        return self.case.wall_point_ids

    @property
    def pending_time_name(self) -> str | None:
        """Time directory of the last successful step, not yet accepted (None if none)."""
        return None if self._pending is None else self._pending[0]

    # ------------------------------------------------------------------ public API

    def step(self, t_n: float, dt: float, wall_displacement: np.ndarray | None = None) -> StepResult:
        """Run t_n -> t_n + dt with the given wall displacement; repeatable (Picard).

        Parameters
        ----------
        t_n : float
            Start time (s); must equal :attr:`time`.
        dt : float
            Time step (s), > 0.
        wall_displacement : (P, 3) array, optional
            Total displacement (m) from the initial mesh of each point in
            :attr:`wall_point_ids`, at t_n + dt. Required when the wall moves.
        """
        if not (math.isfinite(dt) and dt > 0):
            raise ValueError(f"step: dt must be finite and > 0 s, got {dt}")
        if not math.isclose(t_n, self.time, rel_tol=1e-9, abs_tol=1e-6 * dt):
            raise ValueError(
                f"step: t_n = {t_n} s is not the accepted time {self.time} s (call accept() first?)"
            )
        warm, self._pending = self._pending, None
        if not self.case.config.inertia:
            self._start_from(None if warm is None else warm[0])
        self._clear_after(self.time)
        if self.case.config.moving:
            self._write_wall_displacement(self._check_displacement(wall_displacement), t_n + dt)
        elif wall_displacement is not None and np.any(np.asarray(wall_displacement) != 0):
            raise ValueError("step: wall_displacement given but the case has no moving_wall patch")
        t_end = self.time + dt
        write_control_dict(self.case_dir, self.case.config, self.time_name, t_end, dt)
        log_path = (
            self.case_dir / layout.LOG_DIR / f"{_log_stem(self.step_index + 1)}_iter{self.iteration:03d}.log"
        )
        self._last_log = log_path
        wall_time, loops = self._run(log_path)
        new_name = self._new_time_dir(t_end, log_path)
        result = self._collect(new_name, t_end, log_path, wall_time, loops)
        self._pending = (new_name, t_end)
        self.iteration += 1
        return result

    def accept(self) -> None:
        """Make the last successful step's end time the new t_n; prune what a restart no longer needs."""
        if self._pending is None:
            raise RuntimeError("accept: no successful step to accept")
        old = self.time_name
        self._restore_accepted(old)  # a quasi-steady step's accepted fields
        self.time_name, self.time = self._pending
        self._pending = None
        self.step_index += 1
        self.iteration = 0
        interval = self.case.config.paraview_interval
        if interval and self.step_index % interval == 0:
            self._kept.add(self.time_name)
        if old not in self._kept:
            self._remove_time(old)
        elif self.mesh_motion is not None:
            # A kept directory keeps OpenFOAM's own polyMesh only.
            (self.case_dir / old / "polyMesh" / "points0").unlink(missing_ok=True)
            try:
                (self.case_dir / old / "polyMesh").rmdir()  # empty for the initial time
            except OSError:
                pass
        # keep the log of the accepted iteration only
        for path in (self.case_dir / layout.LOG_DIR).glob(f"{_log_stem(self.step_index)}_iter*.log"):
            if path != self._last_log:
                path.unlink()
        log.debug("accepted t = %s", self.time_name)

    # ------------------------------------------------------------------ internals

    def _start_from(self, warm: str | None) -> None:
        """Without inertia: t_n's run starts from the last iterate ``warm`` (a time directory).

        The accepted fields wait in ``ACCEPTED_DIR`` (the first iterate starts from them, a
        resumed step too, and :meth:`accept` puts them back). The iterate is also the old
        time (where t_n has one: the initial time has none, and giving it one would turn
        its first step's mesh fluxes into BDF2's), so the ddt term is a pseudo-time term
        that vanishes as the Picard iterates converge.
        """
        here = self.case_dir / self.time_name
        stash = self.case_dir / layout.ACCEPTED_DIR / self.time_name
        if not stash.is_dir():
            part = stash.with_name(stash.name + ".part")
            shutil.rmtree(part, ignore_errors=True)
            part.mkdir(parents=True)
            for name in _start_files():
                if (here / name).is_file():
                    shutil.copyfile(here / name, part / name)
            part.rename(stash)  # a complete copy or none
        elif warm is None:  # the last run failed: t_n holds an older iterate's fields
            _put_back(stash, here)
        if warm is None:
            return
        for name in layout.START_FIELDS:
            for target in (name, f"{name}_0"):
                if (stash / target).is_file():
                    shutil.copyfile(self.case_dir / warm / name, here / target)

    def _restore_accepted(self, name: str) -> None:
        stash = self.case_dir / layout.ACCEPTED_DIR / name
        if stash.is_dir():
            _put_back(stash, self.case_dir / name)
            shutil.rmtree(stash)

    def _check_displacement(self, d: np.ndarray | None) -> np.ndarray:
        n = len(self.wall_point_ids)
        if d is None:
            raise ValueError(f"step: wall_displacement is required, shape ({n}, 3) in metres")
        d = np.asarray(d, dtype=float)
        if d.shape != (n, 3) or not np.all(np.isfinite(d)):
            raise ValueError(f"step: wall_displacement must be finite with shape ({n}, 3), got {d.shape}")
        return d

    def _moved(self, d: np.ndarray) -> np.ndarray:
        """Every point's displacement (N, 3), m, from the caller's mesh motion, checked."""
        u = np.asarray(self.mesh_motion(d), dtype=float)
        shape = self.case.mesh.points.shape
        if u.shape != shape or not np.all(np.isfinite(u)):
            raise ValueError(
                f"step: mesh_motion must return finite displacements of shape {shape}, got {u.shape}"
            )
        # A motion made for another mesh or wall would move the wall elsewhere than asked.
        miss = np.abs(u[self.wall_point_ids] - d).max(initial=0.0)
        if miss > 1e-9 * np.abs(d).max(initial=0.0):
            raise ValueError(
                f"step: mesh_motion moves the wall points {miss:.3g} m away from "
                "the wall displacement asked for"
            )
        return u

    def _write_wall_displacement(self, d: np.ndarray, t_end: float) -> None:
        path = self.case_dir / self.time_name / layout.POINT_DISPLACEMENT
        f = read_foam(path)
        if self.mesh_motion is not None:
            # The motion solver's reference points are the target mesh; it moves nothing.
            target = self.case.mesh.points + self._moved(d)
            _check_cells(
                target,
                self.case.mesh.cells,
                f"in the mesh for t = {t_end:.15g} (OpenFOAM not run)",
                self.case_dir,
                None,
            )
            folder = self.case_dir / self.time_name / "polyMesh"
            folder.mkdir(exist_ok=True)
            header = FoamHeader(
                "vectorField", "points0", f"{self.time_name}/polyMesh", self.case.config.write_format
            )
            write_foam(folder / "points0", header, target)
            d = np.zeros_like(d)
        f.body["boundaryField"][self.case.wall_patch] = {
            "type": "fixedValue",
            "value": d[self.case.wall_to_foam],
        }
        write_field(self.case_dir, self.time_name, layout.POINT_DISPLACEMENT, self.case.config, f.body)

    def _clear_after(self, t: float) -> None:
        for name, value in _time_dirs(self.case_dir).items():
            if value > t and not math.isclose(value, t, rel_tol=1e-12):
                self._remove_time(name)

    def _remove_time(self, name: str) -> None:
        shutil.rmtree(self.case_dir / name, ignore_errors=True)
        post = self.case_dir / "postProcessing"
        if post.is_dir():
            for fo in post.iterdir():
                shutil.rmtree(fo / name, ignore_errors=True)

    def _run(self, log_path: Path) -> tuple[float, int]:
        """Run the solver into ``log_path``; its wall time (s) and outer loops."""
        env = {**os.environ, **layout.FOAM_ENV}
        log_path.parent.mkdir(exist_ok=True)
        t0 = _time.perf_counter()
        with open(log_path, "wb") as out:
            try:
                proc = subprocess.run(
                    [layout.SOLVER, "-case", str(self.case_dir)],
                    stdout=out,
                    stderr=subprocess.STDOUT,
                    env=env,
                    timeout=self.timeout,
                    check=False,
                )
            except subprocess.TimeoutExpired as err:
                raise FoamFatalError(
                    f"{layout.SOLVER} timed out after {self.timeout} s", self.case_dir, log_path
                ) from err
        wall_time = _time.perf_counter() - t0
        text = log_path.read_text(errors="replace")
        cfg = self.case.config
        check_log(text, proc.returncode, cfg.max_iterations, self.case_dir, log_path, cfg.stall_residual)
        loops, converged = outer_loops(text)
        if cfg.outer_tolerance > 0 and not converged:
            # kept (the step is usable), but not to the accuracy the tolerance stands for
            log.warning(
                "the outer loops stopped at n_outer_correctors = %d before p's residual "
                "fell below outer_tolerance = %g [%s]",
                loops,
                cfg.outer_tolerance,
                log_path,
            )
        log.debug("%s ran in %.3f s (%d outer loops)", log_path.name, wall_time, loops)
        return wall_time, loops

    def _new_time_dir(self, t_end: float, log_path: Path) -> str:
        times = _time_dirs(self.case_dir)
        later = [
            n for n, v in times.items() if v > self.time and not math.isclose(v, self.time, rel_tol=1e-12)
        ]
        if len(later) != 1 or not math.isclose(times[later[0]], t_end, rel_tol=1e-9):
            raise StepNotRunError(
                f"expected one new time directory at t = {t_end!r} s, found {later}", self.case_dir, log_path
            )
        return later[0]

    def _read(self, path: Path, log_path: Path) -> dict:
        if not path.is_file():
            raise MissingOutputError(f"missing output file {path}", self.case_dir, log_path)
        return read_foam(path).body

    def _collect(self, name: str, t_end: float, log_path: Path, wall_time: float, loops: int) -> StepResult:
        case, fluid = self.case, self.case.config.fluid
        poly = case.polymesh
        points = poly.points
        if case.config.moving:
            points = self._read(self.case_dir / name / "polyMesh" / "points", log_path)
            _check_cells(points, case.mesh.cells, f"at t = {name}", self.case_dir, log_path)
        quads = case.wall_faces
        centres, area_vec = face_geometry(points, quads)
        areas = np.linalg.norm(area_vec, axis=1)
        normals = area_vec / areas[:, None]
        p_wall = self._raw_surface(name, layout.PRESSURE, centres, areas, log_path)
        tau = self._raw_surface(name, layout.SHEAR, centres, areas, log_path)
        face_traction = fluid.stress_si(p_wall[:, None] * normals - tau)

        ids = case.wall_point_ids
        share = areas / 4.0
        flat = np.searchsorted(ids, quads.ravel())
        point_force = np.zeros((len(ids), 3))
        np.add.at(point_force, flat, np.repeat(face_traction * share[:, None], 4, axis=0))
        point_area = np.bincount(flat, weights=np.repeat(share, 4), minlength=len(ids))
        point_traction = point_force / point_area[:, None]

        n_cells = case.mesh.n_cells
        p = _internal(self._read(self.case_dir / name / layout.PRESSURE, log_path), n_cells, 1)
        flow, u_exit = 0.0, np.full(3, np.nan)
        if self._outlets:
            phi = self._read(self.case_dir / name / layout.FLUX, log_path)["boundaryField"]
            flow = float(sum(np.sum(_patch_values(phi[o])) for o in self._outlets))
            u = _internal(self._read(self.case_dir / name / layout.VELOCITY, log_path), n_cells, 3)
            u_exit = np.array(u[self._exit_cell], dtype=float)
        result = StepResult(
            time=t_end,
            face_traction=face_traction,
            face_centres=centres,
            face_normals=normals,
            face_areas=areas,
            point_traction=point_traction,
            point_force=point_force,
            force=(face_traction * areas[:, None]).sum(axis=0),
            exit_flow_rate=flow,
            centre_pressure=float(fluid.stress_si(p[self._centre_cell])),
            exit_velocity=u_exit,
            log_path=log_path,
            wall_time=wall_time,
            outer_loops=loops,
        )
        for key in ("face_traction", "exit_flow_rate", "centre_pressure"):
            if not np.all(np.isfinite(getattr(result, key))):
                raise MissingOutputError(f"{key} is not finite at t = {name}", self.case_dir, log_path)
        return result

    def _raw_surface(
        self, name: str, field: str, centres: np.ndarray, areas: np.ndarray, log_path: Path
    ) -> np.ndarray:
        """Face values of ``field`` on the wall from the ``surfaces`` raw output, checked by position."""
        folder = self.case_dir / "postProcessing" / layout.SURFACES_FO
        times = [d for d in folder.iterdir() if _is_time(d.name, float(name))] if folder.is_dir() else []
        path = (times[0] if times else folder / name) / f"{field}_{self.case.wall_patch}.raw"
        if not path.is_file():
            raise MissingOutputError(f"missing surface output {path}", self.case_dir, log_path)
        data = np.loadtxt(path, comments="#", ndmin=2)
        if data.shape[0] != len(centres):
            raise MissingOutputError(
                f"{path}: {data.shape[0]} rows for {len(centres)} wall faces", self.case_dir, log_path
            )
        # The raw writer follows the patch face order; check it, since we rely on it.
        tol = 1e-6 * np.sqrt(areas.max())
        if np.max(np.abs(data[:, :3] - centres)) > tol:
            raise MissingOutputError(
                f"{path}: face centres do not follow the wall face order", self.case_dir, log_path
            )
        values = data[:, 3:]
        return values[:, 0] if values.shape[1] == 1 else values


def _start_files() -> list[str]:
    return [n for f in layout.START_FIELDS for n in (f, f"{f}_0")]


def _put_back(stash: Path, here: Path) -> None:
    """Make ``here``'s start fields exactly those in ``stash`` (absent ones removed)."""
    for name in _start_files():
        if (stash / name).is_file():
            shutil.copyfile(stash / name, here / name)
        else:
            (here / name).unlink(missing_ok=True)


def _log_stem(step: int) -> str:
    return f"step{step:06d}"


def _is_time(dirname: str, value: float) -> bool:
    try:
        return math.isclose(float(dirname), value, rel_tol=1e-12)
    except ValueError:
        return False
