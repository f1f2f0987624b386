"""Verification ladders (``macfsi converge``): every figure with its discretisation error.

A ladder is a scene run on several mesh levels at the finest time step (the mesh study)
and at several time steps on the finest level (the time study); the two share the point
(finest level, finest step). Its points run through the sweep machinery
(:mod:`orchestrator.workflows.sweep`: a process pool or Dask, ``results.csv`` rewritten
after each point, a rerun skips finished points and resumes the others from their
checkpoints), and each study of each figure gets an observed order, a Richardson
extrapolation and Roache's GCI (:mod:`orchestrator.problem.richardson`).

Sizes
    Mesh: Celik's representative cell size ``h = (V / N)^(1/3)`` (m), ``V`` the modelled
    volume and ``N`` the level's solid hexes plus fluid cells (:data:`LEVELS`); within the
    refinement family coarse / medium / fine it is 1 / 2 / 3 times smaller, as every cell
    count is. Time: ``dt = period / steps_per_cycle`` (s).
Formal orders (the fallbacks' orders and the centre of the asymptotic band)
    Mesh :data:`MESH_ORDER` = 1.09, ``2 lambda`` with ``lambda = 0.5445`` Williams' first
    eigenvalue of an elastic wedge of angle 3 pi / 2: the slot's square corners are
    re-entrant in the solid, and an energy-like figure (Sigma, a reaction force, a
    displacement functional) converges like ``h^(2 lambda)`` under a refinement that keeps
    the grading, whatever the element's order. The fluid's finite volumes (second order)
    converge faster; the slowest part governs. Measured: the dry cell's stress, area and
    closure at orders 1.06-1.22 (``bench/dry_section.py``), the slice model's Sigma at 0.95.
    Time :data:`TIME_ORDERS` of ``numerics.time_scheme``: 1 for ``euler``, 2 for ``bdf2``.
Levels outside the family
    ``draft`` is ungraded and refined differently in each direction, so no observed
    order involving it means anything; it is accepted (a quick look costs little), the
    report warns, and a study whose levels are not one family takes Roache's two-level
    fallback (``Fs = 3`` with the formal order) on its finest pair.
Combined uncertainty
    Of the shared point: ``U = U_mesh + U_time`` (their sum, conservatively; the errors
    need not be independent), around the shared point's value.

Output directory
    The sweep's files (``points.csv``, ``sweep.json``, ``results.csv``,
    ``points/<level>-<steps>/``), the report :data:`REPORT_MD`, :data:`REPORT_JSON` and the
    plot :data:`PLOT_FILE`. The slice runs of one level share one section table through
    the shared table cache (:mod:`orchestrator.models.section_cache`): the first builds it.
"""

from __future__ import annotations

import dataclasses
import json
import logging
import math
from collections.abc import Sequence
from dataclasses import dataclass
from fractions import Fraction
from pathlib import Path
from typing import Any

from orchestrator.outputs.json_values import json_safe
from orchestrator.outputs.layout import SUMMARY_FILE
from orchestrator.problem.mesh import LEVELS, MeshLevel
from orchestrator.problem.richardson import STATUSES, Combined, Estimate, combine, estimate
from orchestrator.problem.scene import FIDELITIES, NumericsConfig, Scene, SceneError, scene_to_dict
from orchestrator.workflows.sweep import (
    POINTS_DIR,
    Sweep,
    SweepOutcome,
    SweepPoint,
    check_feasible,
    resolve_point,
    run_point,
    run_sweep,
)

log = logging.getLogger(__name__)

#: 2 x Williams' first eigenvalue of a 3 pi / 2 elastic wedge (see the module docstring).
MESH_ORDER = 1.09
TIME_ORDERS = {"euler": 1.0, "bdf2": 2.0}
DEFAULT_LEVELS = ("coarse", "medium", "fine")
DEFAULT_STEPS = (18, 36, 72)
#: The figures of a run's summary.json studied, with their names and units.
QUANTITIES = {
    "efficiency": ("Sigma", "1"),
    "max_p_center": ("max centre pressure", "Pa"),
    "max_v_exit": ("max exit velocity", "m/s"),
    "closure_mid": ("max closure at mid-length", "1"),
    "closure_exit": ("max closure at the exit", "1"),
}
REPORT_MD, REPORT_JSON, PLOT_FILE = "report.md", "report.json", "convergence.png"
#: The models a ladder may run (``auto`` is resolved once, for the whole ladder).
MODELS = tuple(f for f in FIDELITIES if f != "auto")


class ConvergeError(ValueError):
    """A bad ladder option: the message names the option, its value and the valid values."""


# ---------------------------------------------------------------------- the ladder
def mesh_size(scene: Scene, level: str) -> float:
    """Celik's representative cell size ``(V / N)^(1/3)`` of a mesh level (m), N the 3D
    cell's solid hexes + fluid cells (the slice model's sections and stations refine by the
    same factors)."""
    lv = LEVELS[level]
    return (scene.model_volume / (lv.solid_hexes + lv.fluid_cells)) ** (1.0 / 3.0)


def _counts(level: MeshLevel) -> list[int]:
    values = [getattr(level, f.name) for f in dataclasses.fields(level)]
    return [v for v in values if isinstance(v, int) and not isinstance(v, bool)]


def outside_family(levels: Sequence[str]) -> list[str]:
    """The levels that are not a uniform refinement (or coarsening) of the finest of
    ``levels``: every cell count the same multiple of its, and the same grading (as
    :data:`LEVELS` defines them)."""
    base = LEVELS[levels[-1]]
    out = []
    for name in levels[:-1]:
        lv = LEVELS[name]
        factors = {Fraction(n, b) for n, b in zip(_counts(lv), _counts(base))}
        if len(factors) != 1 or lv.graded != base.graded:
            out.append(name)
    return out


@dataclass(frozen=True)
class Ladder:
    """A validated ladder: the base scene (model fixed), mesh levels coarse to fine and
    steps per cycle fewest first."""

    scene: Scene
    levels: tuple[str, ...]
    steps: tuple[int, ...]
    warnings: tuple[str, ...] = ()

    @property
    def model(self) -> str:
        return self.scene.numerics.fidelity

    @property
    def mesh_points(self) -> list[tuple[str, int]]:
        return [(level, self.steps[-1]) for level in self.levels]

    @property
    def time_points(self) -> list[tuple[str, int]]:
        return [(self.levels[-1], n) for n in self.steps]

    @property
    def points(self) -> list[tuple[str, int]]:
        """Every point once, the most expensive first (cells x steps: the pool's longest
        runs start first)."""
        unique = dict.fromkeys(self.mesh_points + self.time_points)
        return sorted(unique, key=lambda p: -(_cells(p[0]) * p[1]))

    def time_step(self, steps: int) -> float:
        """dt (s) at ``steps`` per cycle."""
        return self.scene.period / steps


def point_id(level: str, steps: int) -> str:
    return f"{level}-{steps}"


def _cells(level: str) -> int:
    return LEVELS[level].solid_hexes + LEVELS[level].fluid_cells


def parse_levels(text: str, option: str = "--levels") -> tuple[str, ...]:
    """``"coarse,medium,fine"`` -> the level names, checked (coarse to fine, at least two);
    errors name ``option``."""
    names = tuple(s.strip() for s in text.split(",") if s.strip())
    valid = ", ".join(LEVELS)
    for name in names:
        if name not in LEVELS:
            raise ConvergeError(f"{option} {text}: unknown level {name!r}; valid: {valid}")
    if len(names) < 2:
        raise ConvergeError(f"{option} {text}: at least 2 levels are needed, e.g. coarse,medium,fine")
    cells = [_cells(n) for n in names]
    if any(b <= a for a, b in zip(cells, cells[1:])):
        raise ConvergeError(
            f"{option} {text}: give distinct levels coarse to fine (cells increasing), in the order {valid}"
        )
    return names


def parse_steps(text: str, least: int = 2) -> tuple[int, ...]:
    """``"18,36,72"`` -> steps per cycle, checked (integers in the scene's range, increasing,
    at least ``least``: two for a time study)."""
    lo = {f.name: f for f in dataclasses.fields(NumericsConfig)}["steps_per_cycle"].metadata["lo"]
    try:
        steps = tuple(int(s) for s in text.split(",") if s.strip())
    except ValueError:
        raise ConvergeError(
            f"--steps {text}: steps per cycle must be integers >= {lo}, e.g. 18,36,72"
        ) from None
    if len(steps) < least:
        raise ConvergeError(f"--steps {text}: at least {least} values are needed, e.g. 18,36,72")
    if min(steps) < lo:
        raise ConvergeError(f"--steps {text}: steps per cycle must be integers >= {lo}")
    if any(b <= a for a, b in zip(steps, steps[1:])):
        raise ConvergeError(f"--steps {text}: give them strictly increasing, e.g. 18,36,72")
    return steps


def build_ladder(
    scene: Scene,
    levels: Sequence[str] = DEFAULT_LEVELS,
    steps: Sequence[int] = DEFAULT_STEPS,
    fidelity: str | None = None,
) -> Ladder:
    """A ladder of ``scene`` (its ``numerics.mesh`` and ``steps_per_cycle`` replaced).

    Parameters
    ----------
    scene : Scene
        The base scene.
    levels : sequence of str
        Mesh levels of :data:`LEVELS`, coarse to fine (>= 2).
    steps : sequence of int
        Steps per load cycle, increasing: two or more for a time study, one for a mesh
        study alone (its report then has no time estimate).
    fidelity : str, optional
        ``"3d"`` or ``"slice"``; default: the scene's, ``auto`` resolved once for the
        whole ladder (:func:`orchestrator.problem.fidelity.choose_fidelity`).

    Raises
    ------
    ConvergeError
        A bad level, step list or fidelity (the message names the option).
    """
    levels = parse_levels(",".join(levels))
    steps = parse_steps(",".join(str(s) for s in steps), least=1)
    if fidelity is not None and fidelity not in MODELS:
        raise ConvergeError(f"--fidelity {fidelity}: valid: {', '.join(MODELS)}")
    if fidelity is None and scene.numerics.fidelity == "auto":
        from orchestrator.problem.fidelity import choose_fidelity

        scene = choose_fidelity(scene).apply(scene)
        log.info("numerics.fidelity = auto: the ladder runs the %s model", scene.numerics.fidelity)
    elif fidelity is not None:
        scene = dataclasses.replace(scene, numerics=dataclasses.replace(scene.numerics, fidelity=fidelity))
    if scene.numerics.time_scheme not in TIME_ORDERS:  # a scheme added without its order here
        raise ConvergeError(
            f"numerics.time_scheme = {scene.numerics.time_scheme!r}: no formal order known "
            f"(known: {', '.join(TIME_ORDERS)})"
        )
    warnings = []
    stray = outside_family(levels)
    if stray:
        warnings.append(
            f"{', '.join(stray)} {'is' if len(stray) == 1 else 'are'} not in the refinement family of "
            f"{levels[-1]} (not the same multiple of its cells in every direction, or not its grading): "
            "no observed mesh order involving it is meaningful, and a mesh study whose three finest "
            "levels include it falls back to Fs = 3 with the formal order on its finest pair"
        )
    return Ladder(scene, levels, steps, tuple(warnings))


def ladder_sweep(ladder: Ladder, check: bool = True) -> Sweep:
    """The ladder's points as a sweep (every scene validated; with ``check``, also the
    feasibility of each level's dry section).

    Raises
    ------
    SceneError
        An invalid or infeasible point (the message names it).
    """
    base = scene_to_dict(ladder.scene)
    points = []
    for level, n in ladder.points:
        pid = point_id(level, n)
        params: dict[str, Any] = {"numerics.mesh": level, "numerics.steps_per_cycle": n}
        try:
            scene = resolve_point(base, params, f"{ladder.scene.name}-{pid}")
        except SceneError as exc:
            raise SceneError(f"point {pid}: {exc}") from None
        points.append(SweepPoint(pid, params, scene))
    if check:
        check_feasible(points, SceneError)  # one dry ramp per level
    return Sweep(
        path=Path(f"{ladder.scene.name}.toml"),
        name=f"{ladder.scene.name}-converge",
        keys=("numerics.mesh", "numerics.steps_per_cycle"),
        fixed={"numerics.fidelity": ladder.model},
        points=tuple(points),
    )


# ---------------------------------------------------------------------- running
@dataclass(frozen=True)
class QuantityResult:
    """One figure's studies: ``mesh`` and ``time`` estimates (None with fewer than two
    finished points), their combination, and notes on what is missing."""

    key: str
    label: str
    unit: str
    mesh: Estimate | None
    time: Estimate | None
    combined: Combined | None
    notes: tuple[str, ...] = ()


@dataclass(frozen=True)
class ConvergeResult:
    ladder: Ladder
    out: Path
    points: dict[str, dict[str, Any]]  # id -> level, steps, status and figures
    quantities: dict[str, QuantityResult]
    warnings: tuple[str, ...] = ()

    @property
    def unfinished(self) -> list[str]:
        return [pid for pid, p in self.points.items() if p["status"] != "finished"]


def _read_points(ladder: Ladder, out: Path) -> dict[str, dict[str, Any]]:
    points = {}
    for level, n in dict.fromkeys(ladder.mesh_points + ladder.time_points):
        pid = point_id(level, n)
        try:
            summary = json.loads((out / POINTS_DIR / pid / SUMMARY_FILE).read_text())
        except (OSError, ValueError):
            summary = {"status": "not run"}
        row: dict[str, Any] = {
            "level": level,
            "steps": n,
            "status": summary.get("status", "unknown"),
            "wall_time_s": summary.get("wall_time_s", math.nan),
        }
        for key in QUANTITIES:
            value = summary.get(key)
            row[key] = float(value) if isinstance(value, (int, float)) else math.nan
        points[pid] = row
    return points


def _study(
    points: dict[str, dict[str, Any]],
    ids: list[tuple[str, float]],
    key: str,
    order: float,
    what: str,
    levels_matter: bool = False,
) -> tuple[Estimate | None, str]:
    """The estimate over the finished points ``ids`` = [(id, size)] of one study; with
    ``levels_matter``, not systematic unless its three finest levels are one family."""
    used = [
        (pid, h) for pid, h in ids if points[pid]["status"] == "finished" and math.isfinite(points[pid][key])
    ]
    missing = [pid for pid, _ in ids if pid not in {u for u, _ in used}]
    note = f"{what} study without {', '.join(missing)} (not finished or no value)" if missing else ""
    if len(used) < 2:
        return None, f"{what} study: fewer than 2 finished points, no estimate" if missing else ""
    family = True
    if levels_matter:
        finest = [points[pid]["level"] for pid, _ in used][-3:]
        family = not outside_family(finest)
    est = estimate([points[pid][key] for pid, _ in used], [h for _, h in used], order, systematic=family)
    return est, note


def analyse(ladder: Ladder, out: str | Path) -> ConvergeResult:
    """Read the ladder's run summaries in ``out`` and estimate each figure's errors."""
    out = Path(out)
    points = _read_points(ladder, out)
    scene = ladder.scene
    time_order = TIME_ORDERS[scene.numerics.time_scheme]
    mesh_ids = [(point_id(lv, n), mesh_size(scene, lv)) for lv, n in ladder.mesh_points]
    time_ids = [(point_id(lv, n), ladder.time_step(n)) for lv, n in ladder.time_points]
    quantities = {}
    for key, (label, unit) in QUANTITIES.items():
        mesh, note_m = _study(points, mesh_ids, key, MESH_ORDER, "mesh", levels_matter=True)
        time, note_t = _study(points, time_ids, key, time_order, "time")
        combined = None
        notes = [n for n in (note_m, note_t) if n]
        if mesh is not None and time is not None:
            try:
                combined = combine(mesh, time)
            except ValueError:
                notes.append("the studies do not share their finest point: no combined uncertainty")
        quantities[key] = QuantityResult(key, label, unit, mesh, time, combined, tuple(notes))
    return ConvergeResult(ladder, out, points, quantities, ladder.warnings)


def converge(
    ladder: Ladder,
    out: str | Path,
    workers: int = 1,
    scheduler: Any = None,
    progress: bool = True,
    sweep: Sweep | None = None,
) -> tuple[SweepOutcome, ConvergeResult]:
    """Run (or resume) the ladder in ``out``, then write its report.

    Parameters
    ----------
    ladder : Ladder
        From :func:`build_ladder`.
    out : str or Path
        The ladder's directory (a sweep directory; with ``scheduler``, on a filesystem
        every worker sees).
    workers, scheduler, progress
        As :func:`orchestrator.workflows.sweep.run_sweep`.
    sweep : Sweep, optional
        ``ladder_sweep(ladder)`` when the caller has validated it already.

    Raises
    ------
    SceneError
        An invalid or infeasible point (before anything runs).
    SweepError
        ``workers`` < 1, an unreachable scheduler, or ``out`` made by another ladder.
    """
    sweep = ladder_sweep(ladder) if sweep is None else sweep
    outcome = run_sweep(sweep, out, workers=workers, progress=progress, runner=run_point, scheduler=scheduler)
    result = analyse(ladder, out)
    write_report(result)
    return outcome, result


# ---------------------------------------------------------------------- the report
def report_data(result: ConvergeResult) -> dict[str, Any]:
    """Everything :data:`REPORT_JSON` holds (before NaN becomes null)."""
    ladder, scene = result.ladder, result.ladder.scene
    return {
        "scene": scene.name,
        "model": ladder.model,
        "time_scheme": scene.numerics.time_scheme,
        "levels": list(ladder.levels),
        "steps_per_cycle": list(ladder.steps),
        "shared_point": point_id(ladder.levels[-1], ladder.steps[-1]),
        "mesh_size_m": {lv: mesh_size(scene, lv) for lv in ladder.levels},
        "time_step_s": {str(n): ladder.time_step(n) for n in ladder.steps},
        "formal_order": {"mesh": MESH_ORDER, "time": TIME_ORDERS[scene.numerics.time_scheme]},
        "combination": "U = U_mesh + U_time around the shared point's value",
        "statuses": STATUSES,
        "points": result.points,
        "quantities": {
            key: {
                "label": q.label,
                "unit": q.unit,
                "mesh": q.mesh.as_dict() if q.mesh else None,
                "time": q.time.as_dict() if q.time else None,
                "combined": q.combined.as_dict() if q.combined else None,
                "notes": list(q.notes),
            }
            for key, q in result.quantities.items()
        },
        "warnings": list(result.warnings),
    }


def _g(x: float, digits: int = 5) -> str:
    return "-" if x is None or not math.isfinite(x) else f"{x:.{digits}g}"


def _pct(x: float) -> str:
    return "-" if not math.isfinite(x) else f"{100 * x:.3g} %"


def report_text(result: ConvergeResult) -> str:
    """The Markdown report."""
    ladder, scene = result.ladder, result.ladder.scene
    lines = [
        f"# Discretisation error: {scene.name} ({ladder.model} model)",
        "",
        f"Mesh study at {ladder.steps[-1]} steps per cycle over {', '.join(ladder.levels)}; "
        + (
            f"time study on {ladder.levels[-1]} over {', '.join(map(str, ladder.steps))} steps per cycle; "
            f"shared point {point_id(ladder.levels[-1], ladder.steps[-1])}"
            if len(ladder.steps) > 1
            else "no time study (one steps-per-cycle value): the time error is not estimated"
        )
        + f". Formal orders: mesh {MESH_ORDER:g}, time "
        f"{TIME_ORDERS[scene.numerics.time_scheme]:g} ({scene.numerics.time_scheme}). U: the value of "
        "the finest point is within +- U of the converged one (Roache's GCI band); combined "
        "U = U_mesh + U_time.",
        "",
        "| point | level | h (mm) | steps | dt (ms) | status | Sigma | wall time (s) |",
        "| --- | --- | --- | --- | --- | --- | --- | --- |",
    ]
    for pid, p in result.points.items():
        lines.append(
            f"| {pid} | {p['level']} | {_g(1e3 * mesh_size(scene, p['level']), 4)} | {p['steps']} | "
            f"{_g(1e3 * ladder.time_step(p['steps']), 4)} | {p['status']} | {_g(p['efficiency'])} | "
            f"{_g(p['wall_time_s'], 3)} |"
        )
    lines += [
        "",
        "| quantity | study | status | observed order | extrapolated | U | GCI |",
        "| --- | --- | --- | --- | --- | --- | --- |",
    ]
    for q in result.quantities.values():
        name = f"{q.label} ({q.unit})" if q.unit != "1" else q.label
        for study, est in (("mesh", q.mesh), ("time", q.time)):
            if est is None:
                lines.append(f"| {name} | {study} | no estimate | - | - | - | - |")
                continue
            lines.append(
                f"| {name} | {study} | {est.status} | {_g(est.observed_order, 3)} | "
                f"{_g(est.extrapolated)} | {_g(est.uncertainty, 3)} | {_pct(est.gci)} |"
            )
        if q.combined is not None:
            c = q.combined
            lines.append(
                f"| {name} | combined | {_g(c.value)} at the shared point | - | {_g(c.extrapolated)} | "
                f"{_g(c.uncertainty, 3)} | {_pct(c.relative)} |"
            )
    notes = list(result.warnings)
    if ladder.model == "slice":
        notes.append(
            "slice model: each level's section table is built by its first run and shared by the "
            "others, whose wall times do not include it"
        )
    for q in result.quantities.values():
        notes += [f"{q.label}: {n}" for n in q.notes]
        for study, est in (("mesh", q.mesh), ("time", q.time)):
            if est is not None and est.warning:
                notes.append(f"{q.label}, {study}: {est.warning}")
    if notes:
        lines += ["", "## Warnings", ""] + [f"- {n}" for n in notes]
    return "\n".join(lines) + "\n"


def plot_convergence(result: ConvergeResult, path: Path) -> Path:
    """Sigma against mesh size and against dt: the points, the fit through the finest two
    with the order used, the extrapolated value (dashed) and the band f1 +- U (shaded)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    q = result.quantities["efficiency"]
    fig, axes = plt.subplots(1, 2, figsize=(10, 4.2), dpi=120, sharey=True)
    for ax, est, study, scale, unit in (
        (axes[0], q.mesh, "mesh size h", 1e3, "mm"),
        (axes[1], q.time, "time step dt", 1e3, "ms"),
    ):
        ax.set_xlabel(f"{study} ({unit})")
        ax.grid(alpha=0.3)
        if est is None:
            ax.set_title(f"{study}: no estimate")
            continue
        h = np.array(est.sizes) * scale
        ax.plot(h, est.values, "o", color="C0", label="runs")
        if math.isfinite(est.order):
            x = np.linspace(0.0, h.max(), 100)
            ax.plot(
                x,
                est.extrapolated + (est.fine - est.extrapolated) * (x / h[0]) ** est.order,
                "-",
                color="C0",
                lw=1,
                label=f"f_ext + C h^p, p = {est.order:.3g}",
            )
        lo, hi = est.band
        ax.axhspan(lo, hi, color="C1", alpha=0.2, label=f"f1 +- U ({_pct(est.gci)})")
        ax.axhline(est.extrapolated, color="C1", ls="--", label=f"extrapolated {est.extrapolated:.4g}")
        ax.set_xlim(left=0.0)
        ax.set_title(f"{study}: {est.status}, p = {_g(est.observed_order, 3)}")
        ax.legend(fontsize=8)
    axes[0].set_ylabel("Sigma")
    fig.suptitle(f"{result.ladder.scene.name} ({result.ladder.model}): Sigma")
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
    return path


def write_report(result: ConvergeResult) -> tuple[Path, Path, Path]:
    """Write :data:`REPORT_MD`, :data:`REPORT_JSON` and :data:`PLOT_FILE` into the ladder's
    directory."""
    out = result.out
    md, js = out / REPORT_MD, out / REPORT_JSON
    md.write_text(report_text(result))
    js.write_text(json.dumps(json_safe(report_data(result)), indent=1) + "\n")
    return md, js, plot_convergence(result, out / PLOT_FILE)
