"""The optimum of Sigma over one scene key (``macfsi optimum``): the best viscosity for a frequency.

For a given lamina and amplitude, Sigma has a maximum in omega*mu (the reference study's
practical conclusion): the fluid's viscosity can be chosen for the driving frequency. This
finds it, or the maximum over any other scalar scene key, with
:func:`orchestrator.problem.maximum.find_maximum` (a scan, then golden section, in
``ln x``): each evaluation is one run of the scene with the key at ``x``, on the slice
model by default (seconds a point). The key is ``omega_mu`` (Pa: ``fluid.mu = x /
loading.omega``, as in a sweep) or a scene key such as ``fluid.mu`` or
``loading.amplitude_ratio`` (a log search needs a positive range; a negative one, like
A/H, is searched in x).

A run that stops on closure is infeasible: where Sigma still rises up to closure the
answer says so, and where the limit lies. ``confirm`` runs the 3D model at the optimum and
at its two neighbours (a factor :data:`CONFIRM_FACTOR` either side, or the ends of the flat
range when it is wider) on the scene's mesh level, and says whether the 3D Sigma also peaks
at the middle point.

The 3D figure's error
    With ``confirm``, the optimum (the middle point only) also runs on a 3D mesh ladder
    (``confirm_levels``, coarse to fine; the scene's steps per cycle) through
    :mod:`orchestrator.workflows.converge`: its sweep, its analysis and its report, so the
    observed order, the Richardson-extrapolated Sigma and the GCI band ``f1 +- U`` (``f1``
    the finest level's Sigma) are converge's, with converge's rule (``asymptotic``: three
    levels, Fs = 1.25 with the observed order; else its stated fallback, Fs = 3 with the
    formal order or 3 x the spread). The report states that rule and where the search's
    Sigma at the optimum lies against the band (:class:`ConfirmEstimate`). When the ladder
    holds the scene's level, its run there is the middle confirmation point (one run, not
    two).

Output directory
    ``points/<id>/`` (each evaluation's run; a rerun reuses finished ones),
    ``confirm/<id>/`` (the neighbours' 3D runs, and the middle one's when the ladder lacks
    the scene's level), ``confirm/gci/`` (the ladder: a converge directory with its
    ``points/<level>-<steps>/``, ``results.csv`` and converge's ``report.md``,
    ``report.json``, ``convergence.png``; a rerun reuses its finished points),
    :data:`REPORT_MD`, :data:`REPORT_JSON` and :data:`PLOT_FILE` (Sigma against the key,
    the optimum, its flat range, where runs closed, the 3D confirmation and its error
    bar).
"""

from __future__ import annotations

import dataclasses
import json
import logging
import math
import multiprocessing
from collections.abc import Sequence
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from orchestrator.outputs.json_values import json_safe
from orchestrator.outputs.layout import SCENE_FILE, SUMMARY_FILE, checkpoint_path
from orchestrator.problem.maximum import MaximumResult, find_maximum
from orchestrator.problem.mesh import LEVELS
from orchestrator.problem.richardson import STATUSES as GCI_RULES
from orchestrator.problem.richardson import Estimate
from orchestrator.problem.scene import FIDELITIES, Scene, SceneError, scene_to_dict
from orchestrator.workflows.converge import (
    ConvergeError,
    ConvergeResult,
    Ladder,
    build_ladder,
    converge,
    ladder_sweep,
    parse_levels,
)
from orchestrator.workflows.converge import point_id as ladder_point_id
from orchestrator.workflows.sweep import POINTS_DIR, SweepError, resolve_point

log = logging.getLogger(__name__)

REPORT_MD = "optimum.md"
REPORT_JSON = "optimum.json"
PLOT_FILE = "optimum.png"
#: Default omega*mu range (Pa): the reference's 10 pi ... 200 pi Pa and ten times beyond,
#: where the maxima of small |A/H| lie.
DEFAULT_OMEGA_MU = (10 * math.pi, 2000 * math.pi)
CONFIRM_FACTOR = 1.5
#: The confirmation's directory in the study's, and the 3D mesh ladder's in it.
CONFIRM_DIR, GCI_DIR = "confirm", "gci"
#: Statuses of a run that end an evaluation; ``closed`` makes the point infeasible.
INFEASIBLE = ("closed",)


class OptimumError(ValueError):
    """Bad ``macfsi optimum`` input (one line naming the option and its valid values)."""


@dataclass(frozen=True)
class Evaluation:
    x: float
    id: str
    status: str
    sigma: float
    closure_max: float
    reason: str = ""


@dataclass(frozen=True)
class ConfirmEstimate:
    """The 3D mesh ladder at the optimum and where the search's Sigma lies against its band.

    Every error figure is converge's mesh study of Sigma
    (:func:`orchestrator.workflows.converge.analyse`); nothing here estimates one.

    Attributes
    ----------
    x : float
        The optimum (the key's unit).
    levels : tuple of str
        The ladder's mesh levels, coarse to fine.
    steps_per_cycle : int
        Its time steps per load cycle (the scene's).
    status, sigma : dict
        Per level: the 3D run's status, and its Sigma (1; nan when it did not finish).
    estimate : Estimate or None
        converge's mesh study of Sigma (finest level first); None with fewer than two
        finished levels.
    reference : float
        The search's Sigma at the optimum (1).
    reference_model : str
        The search's model (``slice`` by default).
    notes : tuple of str
        converge's warnings and notes on the ladder and the study.
    out : Path
        The ladder's directory (``OUT/confirm/gci``).
    """

    x: float
    levels: tuple[str, ...]
    steps_per_cycle: int
    status: dict[str, str]
    sigma: dict[str, float]
    estimate: Estimate | None
    reference: float
    reference_model: str
    notes: tuple[str, ...] = ()
    out: Path = Path(".")

    @property
    def rule(self) -> str:
        """What gave the band, in converge's words (its status and the rule of that status)."""
        if self.estimate is None:
            return "no estimate: fewer than 2 levels finished"
        return f"{self.estimate.status}: {GCI_RULES[self.estimate.status]}"

    @property
    def difference(self) -> float:
        """The search's Sigma less the finest level's 3D Sigma ``f1`` (1; nan without an estimate)."""
        return self.reference - self.estimate.fine if self.estimate is not None else math.nan

    @property
    def difference_from_extrapolated(self) -> float:
        """The search's Sigma less the extrapolated 3D Sigma (1; nan without an estimate)."""
        return self.reference - self.estimate.extrapolated if self.estimate is not None else math.nan

    @property
    def inside(self) -> bool | None:
        """Whether the search's Sigma lies in the band ``f1 +- U``; None without an estimate."""
        if self.estimate is None or not math.isfinite(self.reference):
            return None
        lo, hi = self.estimate.band
        return bool(lo <= self.reference <= hi)

    def as_dict(self) -> dict[str, Any]:
        est = self.estimate
        return {
            "directory": str(self.out),
            "x": self.x,
            "levels": list(self.levels),
            "steps_per_cycle": self.steps_per_cycle,
            "status_per_level": dict(self.status),
            "sigma_3d_per_level": dict(self.sigma),
            "rule": self.rule,
            "status": est.status if est else None,
            "observed_order": est.observed_order if est else None,
            "order_used": est.order if est else None,
            "safety_factor": est.safety_factor if est else None,
            "finest_level": self.levels[-1],
            "sigma_3d_finest": est.fine if est else None,
            "extrapolated": est.extrapolated if est else None,
            "uncertainty": est.uncertainty if est else None,
            "gci": est.gci if est else None,
            "band": list(est.band) if est else None,
            "reference_model": self.reference_model,
            "reference_sigma": self.reference,
            "difference": self.difference,
            "difference_from_extrapolated": self.difference_from_extrapolated,
            "inside_band": self.inside,
            "notes": list(self.notes),
        }


@dataclass(frozen=True)
class OptimumResult:
    scene: Scene
    key: str
    fidelity: str
    search: MaximumResult
    evaluations: tuple[Evaluation, ...]
    confirm: tuple[Evaluation, ...] = ()
    out: Path = Path(".")
    confirm_error: ConfirmEstimate | None = None

    @property
    def best(self) -> Evaluation | None:
        return next((e for e in self.evaluations if e.x == self.search.x), None)

    @property
    def closure_margin(self) -> float:
        """0.95 closure limit less the optimum run's largest closure (fraction of the half gap)."""
        from orchestrator.models.driver import CLOSURE_LIMIT

        best = self.best
        return CLOSURE_LIMIT - best.closure_max if best is not None else math.nan


def point_id(key: str, x: float) -> str:
    return f"{key.replace('.', '_')}_{x:.6g}"


def scene_at(scene: Scene, key: str, x: float, fidelity: str, name: str) -> Scene:
    """The scene with ``key = x`` (``omega_mu`` as a sweep takes it) at ``fidelity``."""
    raw = scene_to_dict(scene)
    return resolve_point(raw, {key: x, "numerics.fidelity": fidelity}, name)


def check_key(scene: Scene, key: str, lo: float, hi: float, fidelity: str) -> None:
    """Refuse a key, range or fidelity before any run (the message names it).

    Raises
    ------
    OptimumError, SceneError
    """
    if fidelity not in FIDELITIES:
        raise OptimumError(f"--fidelity {fidelity!r}: valid: {', '.join(FIDELITIES)}")
    check_scalar_key(scene, key)
    if not (math.isfinite(lo) and math.isfinite(hi) and lo < hi):
        raise OptimumError(f"--range {lo:g},{hi:g}: need two finite numbers LO < HI")
    for x in (lo, hi):
        try:
            scene_at(scene, key, x, fidelity, "check")
        except SceneError as exc:
            raise SceneError(f"--over {key} at {x:g}: {exc}") from None


def check_scalar_key(scene: Scene, key: str) -> None:
    """Refuse a key that is neither ``omega_mu`` nor a number of the scene."""
    if key != "omega_mu":
        value = _lookup(scene_to_dict(scene), key)
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise OptimumError(f"--over {key}: not a scalar scene key (see macfsi keys), nor omega_mu")


def parse_range(scene: Scene, key: str, text: str) -> tuple[float, float]:
    """``"LO,HI"`` in SI or with units (``"10 pi Pa,2000 pi Pa"``, ``"1 Pa s,20 Pa s"``).

    Raises
    ------
    OptimumError
    """
    from orchestrator.problem.units import to_si

    check_scalar_key(scene, key)
    parts = [s.strip() for s in text.split(",")]
    if len(parts) != 2 or not all(parts):
        raise OptimumError(f"--range {text!r}: give LO,HI (two values, SI or with units)")
    values = []
    for part in parts:
        value: Any = part
        try:
            value = float(part)
        except ValueError:
            pass
        try:
            if key == "omega_mu":
                values.append(to_si(value, "Pa", "omega_mu"))
            else:  # the scene converts its own units: read the value back
                s = resolve_point(scene_to_dict(scene), {key: value}, "range")
                values.append(float(_lookup(scene_to_dict(s), key)))
        except (ValueError, SceneError) as exc:
            raise OptimumError(f"--range {text!r}: {exc}") from None
    return values[0], values[1]


def default_confirm_levels(level: str) -> tuple[str, str]:
    """The default 3D ladder at the optimum: the scene's level and the next coarser one
    (draft and coarse for a draft scene, which has none coarser).

    Why: two levels are the cheapest ladder that gives converge an estimate at all (its
    two-level fallback, Fs = 3 with the formal mesh order: wider than a three-level band,
    never narrower), and the coarser level costs little beside the confirmation itself:
    the next coarser in the coarse / medium / fine family has 1/8 of the cells, draft 1/6
    of coarse's, and the ladder's run on the scene's level is the middle confirmation
    point. A third level means a finer one (medium: 8 x coarse's cells, fine 27 x; hours
    in 3D): give ``confirm_levels="coarse,medium,fine"`` for converge's three-level GCI.
    draft is outside the family, so a ladder with it takes converge's ``not_systematic``
    fallback (the same Fs = 3 formula) and says so.
    """
    names = list(LEVELS)  # coarse to fine, as mesh.LEVELS lists them
    i = names.index(level)
    return (names[i - 1], level) if i > 0 else (level, names[i + 1])


def parse_confirm_levels(text: str) -> tuple[str, ...]:
    """``"draft,coarse"`` -> the 3D ladder's levels, checked by converge's
    :func:`~orchestrator.workflows.converge.parse_levels` (known, coarse to fine, >= 2).

    Raises
    ------
    OptimumError
        The message names ``--confirm-levels`` and the valid levels.
    """
    try:
        return parse_levels(text, option="--confirm-levels")
    except ConvergeError as exc:
        raise OptimumError(str(exc)) from None


def _confirm_ladder(scene3d: Scene, levels: Sequence[str]) -> Ladder:
    """converge's ladder of ``scene3d`` over ``levels`` at the scene's steps per cycle only
    (a mesh study: with one step count converge reports no time estimate).

    Raises
    ------
    OptimumError
        converge refuses the ladder (the message names ``--confirm-levels``).
    """
    n = scene3d.numerics.steps_per_cycle
    try:
        return build_ladder(scene3d, levels, (n,), fidelity="3d")
    except ConvergeError as exc:
        raise OptimumError(f"--confirm-levels {','.join(levels)}: {exc}") from None


def _lookup(raw: dict[str, Any], key: str) -> Any:
    value: Any = raw
    for part in key.split("."):
        value = value.get(part) if isinstance(value, dict) else None
    return value


def _summary(case: Path) -> dict[str, Any] | None:
    try:
        return json.loads((case / SUMMARY_FILE).read_text())
    except (OSError, ValueError):
        return None


def _evaluate(scene: Scene, case_dir: str) -> dict[str, Any]:
    """Run (or reuse, or resume) one evaluation in ``case_dir``; its summary (in a worker)."""
    from orchestrator.models.driver import RunFailed
    from orchestrator.problem.scene import load_scene
    from orchestrator.workflows.simulate import run_scene

    case = Path(case_dir)
    done = _summary(case)
    if (
        done
        and done.get("status")
        and (case / SCENE_FILE).exists()
        and load_scene(case / SCENE_FILE) == scene
    ):
        return done
    try:
        return run_scene(scene, case, resume=checkpoint_path(case).exists(), progress=False).summary
    except RunFailed as exc:
        return _summary(case) or {"status": exc.status, "reason": str(exc)}
    except SceneError as exc:  # infeasible up front: the dry section closes before the peak
        return {"status": "closed", "reason": str(exc)}


def _run_all(scenes: Sequence[tuple[Scene, Path]], workers: int) -> list[dict[str, Any]]:
    if workers == 1 or len(scenes) == 1:
        return [_evaluate(s, str(c)) for s, c in scenes]
    with ProcessPoolExecutor(
        min(workers, len(scenes)), mp_context=multiprocessing.get_context("spawn")
    ) as pool:
        return list(pool.map(_evaluate, [s for s, _ in scenes], [str(c) for _, c in scenes]))


def _evaluation(x: float, pid: str, summary: dict[str, Any]) -> Evaluation:
    sigma = summary.get("efficiency")
    return Evaluation(
        x,
        pid,
        str(summary.get("status", "error")),
        float(sigma) if isinstance(sigma, (int, float)) else math.nan,
        float(summary.get("closure_max", math.nan)),
        " ".join(str(summary.get("reason", "")).split()),
    )


def optimum(
    scene: Scene,
    out: str | Path,
    key: str = "omega_mu",
    lo: float | None = None,
    hi: float | None = None,
    fidelity: str = "slice",
    confirm: bool = False,
    workers: int = 1,
    rtol: float = 0.05,
    n_scan: int = 7,
    confirm_levels: str | Sequence[str] | None = None,
) -> OptimumResult:
    """Find the maximum of Sigma over ``key`` in ``[lo, hi]`` and write the report.

    Parameters
    ----------
    scene : Scene
        The base scene (every other key as it is).
    out : str or Path
        The study's directory (a rerun reuses its finished evaluations).
    key : str
        ``omega_mu`` (Pa) or a scalar scene key.
    lo, hi : float, optional
        The range (SI); default :data:`DEFAULT_OMEGA_MU` for ``omega_mu``, required otherwise.
    fidelity : str
        The model of the search (``slice``, ``3d`` or ``auto``).
    confirm : bool
        Also run the 3D model at the optimum and its neighbours, and the 3D mesh ladder at
        the optimum (``OUT/confirm/gci``).
    workers : int
        Runs at a time (the scan's points, the ladder's and the confirmation's run in
        parallel).
    rtol, n_scan
        As :func:`~orchestrator.problem.maximum.find_maximum`.
    confirm_levels : str or sequence of str, optional
        The ladder's mesh levels, coarse to fine (``"draft,coarse"``); only with
        ``confirm``. Default :func:`default_confirm_levels` of the scene's level.

    Raises
    ------
    OptimumError, SceneError
        Bad input, before any run. OptimumError also when ``OUT/confirm/gci`` holds the
        ladder of another optimum (after the search, before any 3D run).
    """
    if lo is None or hi is None:
        if key != "omega_mu":
            raise OptimumError(f"--over {key}: give --range LO,HI (SI units)")
        lo, hi = DEFAULT_OMEGA_MU
    if workers < 1:
        raise OptimumError(f"--workers {workers}: must be >= 1")
    if not 0 < rtol < 1:
        raise OptimumError(f"--rtol {rtol:g}: must lie in (0, 1)")
    check_key(scene, key, lo, hi, fidelity)
    levels: tuple[str, ...] = ()
    if confirm_levels is not None:
        text = confirm_levels if isinstance(confirm_levels, str) else ",".join(confirm_levels)
        if not confirm:
            raise OptimumError(
                f"--confirm-levels {text}: only with --confirm (the levels of its 3D mesh ladder); "
                f"valid: levels of {', '.join(LEVELS)}, coarse to fine"
            )
        levels = parse_confirm_levels(text)
    elif confirm:
        levels = default_confirm_levels(scene.numerics.mesh)
    if confirm:  # converge's checks of the ladder (no run), at one end of the range
        _confirm_ladder(scene_at(scene, key, lo, "3d", "check"), levels)
    out = Path(out)
    log_search = lo > 0
    evaluations: dict[float, Evaluation] = {}

    def evaluate(xs: Sequence[float]) -> list[float | None]:
        jobs = [
            (
                scene_at(scene, key, x, fidelity, f"{scene.name}-{point_id(key, x)}"),
                out / "points" / point_id(key, x),
            )
            for x in xs
        ]
        for (_, case), x, summary in zip(jobs, xs, _run_all(jobs, workers), strict=True):
            e = _evaluation(x, case.name, summary)
            evaluations[x] = e
            log.info("%s = %.6g: %s, Sigma %.5g", key, x, e.status, e.sigma)
            if e.status not in ("finished", *INFEASIBLE):
                log.warning(
                    "%s = %.6g: the run ended %s (%s); counted as infeasible", key, x, e.status, e.reason
                )
        return [evaluations[x].sigma if evaluations[x].status == "finished" else None for x in xs]

    search = find_maximum(evaluate, lo, hi, log=log_search, n_scan=n_scan, rtol=rtol)
    confirmed: tuple[Evaluation, ...] = ()
    error: ConfirmEstimate | None = None
    if confirm and math.isfinite(search.x):
        confirmed, error = _confirm(scene, key, search, out, workers, log_search, levels, fidelity)
    result = OptimumResult(
        scene,
        key,
        fidelity,
        search,
        tuple(evaluations[x] for x in sorted(evaluations)),
        confirm=confirmed,
        out=out,
        confirm_error=error,
    )
    write_report(result)
    return result


def confirm_points(search: MaximumResult, log_search: bool) -> list[float]:
    """The optimum and a neighbour either side: CONFIRM_FACTOR away, or the flat range's
    ends when they lie farther (in x for a linear search: the flat range or +-10 %)."""
    x = search.x
    if log_search:
        lo, hi = x / CONFIRM_FACTOR, x * CONFIRM_FACTOR
    else:
        lo, hi = x - 0.1 * abs(x), x + 0.1 * abs(x)
    if search.flat_range is not None:
        lo, hi = min(lo, search.flat_range[0]), max(hi, search.flat_range[1])
    return [lo, x, hi]


def _confirm(
    scene: Scene,
    key: str,
    search: MaximumResult,
    out: Path,
    workers: int,
    log_search: bool,
    levels: Sequence[str],
    fidelity: str,
) -> tuple[tuple[Evaluation, ...], ConfirmEstimate]:
    """The 3D runs at the optimum and its neighbours, and the 3D mesh ladder at the optimum.

    The ladder runs first (through :func:`~orchestrator.workflows.converge.converge`, in
    ``OUT/confirm/gci``); its run on the scene's level is the middle point when it is the
    same scene but for the name, else the middle point runs in ``OUT/confirm/<id>`` too.
    """
    xs = confirm_points(search, log_search)
    x = xs[1]
    middle = scene_at(scene, key, x, "3d", f"{scene.name}-3d-{point_id(key, x)}")
    ladder = _confirm_ladder(middle, levels)
    sweep = ladder_sweep(ladder)
    gci = out / CONFIRM_DIR / GCI_DIR
    log.info(
        "3D mesh ladder at %s = %.6g: %s at %d steps per cycle, in %s",
        key,
        x,
        ", ".join(ladder.levels),
        ladder.steps[-1],
        gci,
    )
    for warning in ladder.warnings:
        log.warning("%s", warning)
    try:
        outcome, ladder_result = converge(ladder, gci, workers=workers, progress=False, sweep=sweep)
    except SweepError as exc:  # the directory holds the ladder of an earlier optimum
        raise OptimumError(f"--confirm: {exc} ({gci} is the 3D ladder of another optimum)") from None
    log.info("3D ladder: %d points run, %d already finished", len(outcome.ran), len(outcome.skipped))
    shared = ladder_point_id(scene.numerics.mesh, ladder.steps[-1])
    reuse = any(
        p.id == shared and dataclasses.replace(p.scene, name=middle.name) == middle for p in sweep.points
    )
    jobs = [
        (
            scene_at(scene, key, xi, "3d", f"{scene.name}-3d-{point_id(key, xi)}"),
            out / CONFIRM_DIR / point_id(key, xi),
        )
        for i, xi in enumerate(xs)
        if not (i == 1 and reuse)
    ]
    summaries = iter(_run_all(jobs, workers))
    evaluations = []
    for i, xi in enumerate(xs):
        if i == 1 and reuse:
            case = gci / POINTS_DIR / shared
            summary = _summary(case) or {"status": ladder_result.points[shared]["status"]}
            evaluations.append(_evaluation(xi, f"{GCI_DIR}/{POINTS_DIR}/{shared}", summary))
        else:
            evaluations.append(_evaluation(xi, point_id(key, xi), next(summaries)))
    return tuple(evaluations), confirm_estimate(ladder_result, x, search.value, fidelity)


def confirm_estimate(result: ConvergeResult, x: float, reference: float, model: str) -> ConfirmEstimate:
    """What the ladder's converge analysis says of Sigma at ``x`` (its mesh study; the ladder
    has one step count, so no time study), with the search's ``reference`` Sigma."""
    ladder = result.ladder
    n = ladder.steps[-1]
    rows = {lv: result.points[ladder_point_id(lv, n)] for lv in ladder.levels}
    q = result.quantities["efficiency"]
    notes = [*result.warnings, *q.notes]
    if q.mesh is not None and q.mesh.warning:
        notes.append(q.mesh.warning)
    return ConfirmEstimate(
        x=x,
        levels=ladder.levels,
        steps_per_cycle=n,
        status={lv: str(r["status"]) for lv, r in rows.items()},
        sigma={lv: float(r["efficiency"]) for lv, r in rows.items()},
        estimate=q.mesh,
        reference=reference,
        reference_model=model,
        notes=tuple(notes),
        out=result.out,
    )


# ---------------------------------------------------------------------- the report
def report_data(result: OptimumResult) -> dict[str, Any]:
    s = result.search
    middle_best = None
    if len(result.confirm) == 3 and all(e.status == "finished" for e in result.confirm):
        sig = [e.sigma for e in result.confirm]
        middle_best = sig[1] >= max(sig[0], sig[2])
    return {
        "scene": result.scene.name,
        "key": result.key,
        "fidelity": result.fidelity,
        "status": s.status,
        "message": s.message,
        "optimum": s.x,
        "sigma": s.value,
        "flat_range_1pct": list(s.flat_range) if s.flat_range else None,
        "feasible_limit": s.feasible_limit,
        "closure_margin": result.closure_margin,
        "evaluations": [e.__dict__ for e in result.evaluations],
        "confirm_3d": [e.__dict__ for e in result.confirm],
        "confirm_3d_peaks_at_optimum": middle_best,
        "confirm_3d_error": result.confirm_error.as_dict() if result.confirm_error else None,
    }


def _g(x: float | None) -> str:
    return "" if x is None or (isinstance(x, float) and math.isnan(x)) else f"{x:.5g}"


def _value(key: str, x: float | None) -> str:
    """A value of the key as the report shows it (omega*mu also in units of pi Pa)."""
    if key != "omega_mu" or x is None or not math.isfinite(x):
        return _g(x)
    return f"{x:.5g} Pa ({x / math.pi:.4g} pi Pa)"


def report_text(result: OptimumResult) -> str:
    d = report_data(result)
    unit = "Pa" if result.key == "omega_mu" else ""
    lines = [
        f"# Optimum of Sigma over {result.key}: {result.scene.name} ({result.fidelity} model)",
        "",
        f"- status: **{d['status']}**: {d['message']}",
        f"- optimum: {result.key} = {_value(result.key, d['optimum'])}, Sigma = {_g(d['sigma'])}",
    ]
    if d["flat_range_1pct"]:
        a, b = d["flat_range_1pct"]
        lines.append(
            f"- within 1 % of the maximum: {result.key} = {_g(a)} ... {_g(b)} {unit} (parabola through the scan)"
        )
    if d["feasible_limit"] is not None:
        lines.append(f"- runs stop on closure above {result.key} = {_value(result.key, d['feasible_limit'])}")
    stopped = [e for e in result.evaluations if e.status != "finished"]
    if stopped:
        first = min(stopped, key=lambda e: e.x)
        lines.append(
            f"- {len(stopped)} runs did not finish, the first at {result.key} = {_value(result.key, first.x)} "
            f"({first.status})"
        )
    lines.append(f"- closure margin at the optimum: {_g(d['closure_margin'])} of the half gap (limit 0.95)")
    lines += ["", "| " + result.key + " | status | Sigma | max closure |", "|---|---|---|---|"]
    lines += [f"| {_g(e.x)} | {e.status} | {_g(e.sigma)} | {_g(e.closure_max)} |" for e in result.evaluations]
    if result.confirm:
        verdict = {True: "yes", False: "no", None: "not every run finished"}[d["confirm_3d_peaks_at_optimum"]]
        lines += [
            "",
            f"## 3D confirmation (mesh {result.scene.numerics.mesh}): peaks at the optimum: {verdict}",
            "",
        ]
        lines += ["| " + result.key + " | status | Sigma 3D |", "|---|---|---|"]
        lines += [f"| {_g(e.x)} | {e.status} | {_g(e.sigma)} |" for e in result.confirm]
    if result.confirm_error is not None:
        lines += ["", *_error_lines(result.key, result.confirm_error)]
    return "\n".join(lines) + "\n"


def _error_lines(key: str, c: ConfirmEstimate) -> list[str]:
    """The report's section on the 3D ladder at the optimum."""

    def _dash(x: float | None) -> str:
        return _g(x) or "-"

    def _pct(x: float) -> str:
        return f"{100 * x:.3g} %" if math.isfinite(x) else "-"

    lines = [
        f"## 3D discretisation error at the optimum ({key} = {_value(key, c.x)})",
        "",
        f"Mesh ladder {', '.join(c.levels)} at {c.steps_per_cycle} steps per cycle, run and "
        f"analysed by `macfsi converge`'s machinery in `{c.out}` (its report.md there).",
        "",
        "| level | status | Sigma 3D |",
        "|---|---|---|",
        *[f"| {lv} | {c.status[lv]} | {_dash(c.sigma[lv])} |" for lv in c.levels],
        "",
        f"- rule: {c.rule}",
    ]
    est = c.estimate
    if est is not None:
        lo, hi = est.band
        lines += [
            f"- observed order {_dash(est.observed_order)}, order used {_dash(est.order)}, "
            f"Fs {_dash(est.safety_factor)}",
            f"- 3D Sigma on {c.levels[-1]} {_dash(est.fine)}, extrapolated {_dash(est.extrapolated)}, "
            f"U = {_dash(est.uncertainty)} (GCI {_pct(est.gci)}): band {_dash(lo)} ... {_dash(hi)}",
            f"- {c.reference_model} Sigma at the optimum {_dash(c.reference)}: {_dash(c.difference)} from the "
            f"3D value on {c.levels[-1]}, {_dash(c.difference_from_extrapolated)} from the extrapolated; "
            f"inside the band: {'yes' if c.inside else 'no'}",
        ]
    lines += [f"- {n}" for n in c.notes]
    return lines


def plot_optimum(result: OptimumResult, path: Path) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6.5, 4.2), dpi=110)
    ok = [e for e in result.evaluations if e.status == "finished"]
    ax.plot([e.x for e in ok], [e.sigma for e in ok], "o-", color="C0", label=f"{result.fidelity} runs")
    closed = [e for e in result.evaluations if e.status != "finished"]
    if closed:
        ax.plot([e.x for e in closed], [0.0] * len(closed), "x", color="C3", ms=8, label="closed / failed")
    s = result.search
    if math.isfinite(s.x):
        ax.plot([s.x], [s.value], "*", color="k", ms=14, label=f"optimum ({s.status})")
    if s.flat_range:
        ax.axvspan(*s.flat_range, color="C0", alpha=0.12, label="within 1 % of the maximum")
    if result.confirm:
        c = [e for e in result.confirm if e.status == "finished"]
        ax.plot([e.x for e in c], [e.sigma for e in c], "s--", color="C2", label="3D confirmation")
    est = result.confirm_error.estimate if result.confirm_error else None
    if result.confirm_error is not None and est is not None:
        ce = result.confirm_error
        ax.errorbar(
            [ce.x],
            [est.fine],
            yerr=[[est.uncertainty], [est.uncertainty]],
            fmt="none",
            ecolor="C3",
            capsize=5,
            lw=1.5,
            label=f"3D {ce.levels[-1]} +- U ({est.status})",
        )
        ax.plot([ce.x], [est.extrapolated], "D", mfc="none", color="C3", label="3D extrapolated")
    if s.x > 0 and all(e.x > 0 for e in result.evaluations):
        ax.set_xscale("log")
    ax.set_xlabel(f"{result.key}" + (" (Pa)" if result.key == "omega_mu" else ""))
    ax.set_ylabel("Sigma")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
    return path


def write_report(result: OptimumResult) -> tuple[Path, Path, Path]:
    out = result.out
    out.mkdir(parents=True, exist_ok=True)
    md = out / REPORT_MD
    md.write_text(report_text(result))
    js = out / REPORT_JSON

    js.write_text(json.dumps(json_safe(report_data(result)), indent=1) + "\n")
    return md, js, plot_optimum(result, out / PLOT_FILE)
