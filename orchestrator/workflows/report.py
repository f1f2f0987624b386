"""Sweep reports: tests of the reference's similarity claims, plots and tables of a sweep.

``macfsi report DIR`` reads a sweep directory made by ``macfsi sweep`` (``results.csv``,
each point's resolved scene from ``sweep.json`` or ``points/<id>/scene.toml``, and each
run's ``history.csv``) and writes ``DIR/report.json``, ``DIR/report.md`` and PNG plots in
``DIR/report/``. Parameters always come from the resolved scenes, never from the grid keys.

Similarity metric
-----------------
Two curves ``a`` and ``b`` sampled at the same abscissae are compared by::

    d(a, b) = rms(a - b) / rms((a + b) / 2)

the RMS difference over the RMS (discrete L2) norm of their mean; ``d = 0`` for identical
curves and ``d = e / (1 + e/2)`` when ``b = (1 + e) a``.

Claims tested (``docs/reference-study.md``, "The study's claims")
-----------------------------------------------------------------
Eq. 6
    With everything else fixed, Sigma depends on omega and mu only through omega * mu.
    Finished points are grouped by every scene value except ``loading.omega`` and
    ``fluid.mu``; within a group, each pair of frequencies compares its two
    Sigma(omega mu) curves on the union of their omega * mu values inside the overlap of
    the two ranges (linear interpolation where one curve has no point of its own).
Eqs. 7-8
    Scaling every solid modulus and mu by one factor at fixed omega, geometry, A/H and
    Poisson ratios leaves P/(omega mu) (``p_center``) and V/(omega L_T) (``v_exit``)
    unchanged as functions of omega t. Pairs of finished points with equal scenes apart
    from ``tube.E``, ``matrix.G`` and ``fluid.mu``, and equal ``E/mu`` and ``G/mu``, are
    compared over the steady (last full) cycle, sample by sample (same steps, same times).

A claim *holds* when every comparison's ``d`` is at most the tolerance, *does not hold*
when one exceeds it, and is *not tested* when the sweep has no comparison for it.
Failed and closed points are plotted and listed but never enter a metric.
"""

from __future__ import annotations

import json
import logging
import math
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass, fields
from itertools import combinations
from pathlib import Path
from typing import Any

import numpy as np

from orchestrator.outputs.energy import CYCLE_CHANGE_WARNING, steady_cycle
from orchestrator.outputs.history import read_history
from orchestrator.outputs.json_values import json_safe
from orchestrator.outputs.layout import HISTORY_FILE
from orchestrator.problem.scene import SECTIONS, Scene, SceneError, load_scene, scene_from_dict, scene_to_dict
from orchestrator.workflows.sweep import POINTS_DIR, RESULTS_FILE, SWEEP_RECORD, read_results

log = logging.getLogger(__name__)

#: Eq. 6 tolerance on d(Sigma_a, Sigma_b). The reference needed a coupling tolerance of
#: 2.5e-5 for 1 % convergence of its outputs; two curves each within 1 % of their converged
#: values may differ by up to 2 %, so a larger d is a real departure from similarity.
SIGMA_TOLERANCE = 0.02
#: Eqs. 7-8 tolerance on d of P/(omega mu) and of V/(omega L_T): the same 1 % convergence
#: budget per run, two runs per comparison. The scaled pair's inertia groups (solid
#: rho H W omega^2 / E <= 3e-5, Re <= 0.3 in the reference) change far less than that.
PV_TOLERANCE = 0.02
#: Relative tolerance under which two scene values are the same parameter value:
#: omega * mu recomputed from omega_mu / omega, or E / mu after a scale, differ in the
#: last bits between points that the sweep file gives equal values.
MATCH_RTOL = 1e-9

REPORT_JSON = "report.json"
REPORT_MD = "report.md"
PLOTS_DIR = "report"
FINISHED = "finished"
CLOSED = "closed"
SIGMA_BY_OMEGA = "sigma_by_omega"
SIGMA_BY_AMPLITUDE = "sigma_by_amplitude"
OMEGA, MU, AMPLITUDE = "loading.omega", "fluid.mu", "loading.amplitude_ratio"
MODULI = ("tube.E", "matrix.G")
#: Short names of the keys that label curves and panels.
SHORT_NAMES = {OMEGA: "omega", AMPLITUDE: "A/H", MU: "mu", "tube.E": "E_tube", "matrix.G": "G"}
METRIC_TEXT = "d(a, b) = rms(a - b) / rms((a + b) / 2)"


class ReportError(ValueError):
    """A directory that is not a sweep directory, or an invalid report option."""


@dataclass(frozen=True)
class ReportPoint:
    """One sweep point: its row of ``results.csv`` and its resolved scene.

    ``values`` is the scene as flat ``section.key -> SI value`` (without the name).
    """

    id: str
    status: str
    reason: str
    efficiency: float
    scene: Scene
    values: dict[str, Any]
    #: Sigma's change from the cycle a quarter period earlier (nan if not recorded)
    cycle_change: float = math.nan

    @property
    def omega(self) -> float:
        """Angular frequency (rad/s)."""
        return self.scene.loading.omega

    @property
    def omega_mu(self) -> float:
        """omega * mu (Pa)."""
        return self.scene.loading.omega * self.scene.fluid.mu

    @property
    def has_sigma(self) -> bool:
        """A finished point with a finite efficiency (it had a full cycle)."""
        return self.status == FINISHED and math.isfinite(self.efficiency)


# ---------------------------------------------------------------------- metric
def relative_rms_difference(a: Sequence[float], b: Sequence[float]) -> float:
    """d(a, b) = rms(a - b) / rms((a + b)/2) of two curves on the same abscissae (1).

    Returns 0 for two zero curves and inf when only their mean is zero.

    Raises
    ------
    ValueError
        Curves of different lengths or with no samples.
    """
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    if a.shape != b.shape or a.size == 0:
        raise ValueError(f"curves of shapes {a.shape} and {b.shape}: need equal, non-empty")
    diff = math.sqrt(float(np.mean((a - b) ** 2)))
    norm = math.sqrt(float(np.mean((0.5 * (a + b)) ** 2)))
    if norm == 0.0:
        return 0.0 if diff == 0.0 else math.inf
    return diff / norm


def verdict(metrics: Iterable[float], tolerance: float) -> str:
    """The verdict on a claim from its comparisons' metrics (1).

    "holds" when every metric is <= ``tolerance``, "does not hold" when one exceeds it,
    "not tested" when there is none.
    """
    metrics = list(metrics)
    if not metrics:
        return "not tested"
    return "holds" if all(m <= tolerance for m in metrics) else "does not hold"


# ---------------------------------------------------------------------- reading
def _flat(scene: Scene) -> dict[str, Any]:
    d = scene_to_dict(scene)
    d.pop("name", None)
    return {f"{s}.{k}": v for s, section in d.items() for k, v in section.items()}


def _float(text: str | None) -> float:
    try:
        return float(text)
    except (TypeError, ValueError):
        return float("nan")


def _scenes(out: Path, ids: Iterable[str]) -> dict[str, Scene]:
    """Each point's resolved scene: ``sweep.json``, else ``points/<id>/scene.toml``."""
    record: dict[str, Any] = {}
    path = out / SWEEP_RECORD
    if path.exists():
        try:
            record = json.loads(path.read_text())["points"]
        except (ValueError, KeyError, TypeError) as exc:
            log.warning("%s is unreadable (%s); using each point's scene.toml", path, exc)
    scenes = {}
    for pid in ids:
        try:
            if pid in record:
                scenes[pid] = scene_from_dict({"name": pid, **record[pid]})
            else:
                scenes[pid] = load_scene(out / POINTS_DIR / pid / "scene.toml")
        except SceneError as exc:
            log.warning("point %s has no usable scene (%s); left out of the report", pid, exc)
    return scenes


def load_points(out: str | Path) -> list[ReportPoint]:
    """The points of a sweep directory that have a row in ``results.csv`` and a scene.

    Raises
    ------
    ReportError
        ``out`` has no ``results.csv``.
    """
    out = Path(out)
    if not (out / RESULTS_FILE).exists():
        raise ReportError(
            f"{out} has no {RESULTS_FILE}: not a sweep directory (make one with macfsi sweep FILE --out DIR)"
        )
    rows = read_results(out)
    scenes = _scenes(out, rows)
    return [
        ReportPoint(
            pid,
            row.get("status", ""),
            row.get("reason", ""),
            _float(row.get("efficiency")),
            scenes[pid],
            _flat(scenes[pid]),
            _float(row.get("efficiency_cycle_change")),
        )
        for pid, row in rows.items()
        if pid in scenes
    ]


def load_history(out: str | Path, pid: str) -> dict[str, np.ndarray]:
    """The ``history.csv`` of point ``pid`` as arrays ({} when there is none)."""
    path = Path(out) / POINTS_DIR / pid / HISTORY_FILE
    return read_history(path) if path.exists() else {}


# ---------------------------------------------------------------------- grouping
def _close(a: Any, b: Any) -> bool:
    if isinstance(a, (int, float)) and isinstance(b, (int, float)):
        return math.isclose(a, b, rel_tol=MATCH_RTOL, abs_tol=0.0)
    return a == b


def same_except(a: Mapping[str, Any], b: Mapping[str, Any], exclude: Iterable[str]) -> bool:
    """Whether two flat scenes agree (within :data:`MATCH_RTOL`) on every key but ``exclude``."""
    skip = set(exclude)
    keys = (set(a) | set(b)) - skip
    return all(k in a and k in b and _close(a[k], b[k]) for k in keys)


def group(
    points: Iterable[ReportPoint], same: Callable[[ReportPoint, ReportPoint], bool]
) -> list[list[ReportPoint]]:
    """Points in groups of mutually ``same`` ones (compared with each group's first point),
    in the order of their first members."""
    groups: list[list[ReportPoint]] = []
    for p in points:
        for g in groups:
            if same(g[0], p):
                g.append(p)
                break
        else:
            groups.append([p])
    return groups


def _varying(points: Sequence[ReportPoint], exclude: Iterable[str]) -> list[str]:
    """The scene keys (not in ``exclude``) whose values differ among ``points``."""
    skip = set(exclude)
    keys = [k for k in points[0].values if k not in skip] if points else []
    return [k for k in keys if any(not _close(p.values[k], points[0].values[k]) for p in points)]


def _unit(key: str) -> str:
    """The SI unit of a scene key ("1" when dimensionless or not numeric)."""
    section, _, name = key.partition(".")
    cls = SECTIONS.get(section)
    known = {f.name: f for f in fields(cls)} if cls else {}
    return known[name].metadata.get("unit", "1") if name in known else "1"


def _fmt_value(key: str, value: Any, unicode: bool = False) -> str:
    name = SHORT_NAMES.get(key, key)
    if key == OMEGA:
        pi = "π" if unicode else " pi"
        return f"{name} = {value / math.pi:.6g}{pi} rad/s"
    if not isinstance(value, (int, float)):
        return f"{name} = {value}"
    unit = _unit(key)
    if unit == "Pa" and abs(value) >= 1e6:
        value, unit = value / 1e6, "MPa"
    return f"{name} = {value:.6g}" + ("" if unit == "1" else f" {unit}")


def describe(point: ReportPoint, keys: Iterable[str], unicode: bool = False) -> str:
    """``"A/H = -0.0125, omega = 20 pi rad/s"`` for the given scene keys of a point."""
    return ", ".join(_fmt_value(k, point.values[k], unicode) for k in keys)


# ---------------------------------------------------------------------- Eq. 6
def _curve(points: Iterable[ReportPoint]) -> tuple[np.ndarray, np.ndarray, list[str]]:
    """omega * mu (Pa, increasing, duplicates dropped), Sigma and ids of finished points."""
    pts = sorted((p for p in points if p.has_sigma), key=lambda p: p.omega_mu)
    kept: list[ReportPoint] = []
    for p in pts:
        if kept and _close(kept[-1].omega_mu, p.omega_mu):
            log.warning(
                "points %s and %s have the same omega*mu; %s is left out of the curve",
                kept[-1].id,
                p.id,
                p.id,
            )
            continue
        kept.append(p)
    return (
        np.array([p.omega_mu for p in kept]),
        np.array([p.efficiency for p in kept]),
        [p.id for p in kept],
    )


def common_abscissae(xa: np.ndarray, xb: np.ndarray) -> np.ndarray:
    """The union of two increasing abscissa sets inside the overlap of their ranges,
    values within :data:`MATCH_RTOL` merged; empty when the ranges do not overlap."""
    if xa.size == 0 or xb.size == 0:
        return np.empty(0)
    lo, hi = max(xa[0], xb[0]), min(xa[-1], xb[-1])
    slack = MATCH_RTOL * max(abs(lo), abs(hi))
    if lo > hi + slack:
        return np.empty(0)
    x = np.sort(np.concatenate([xa, xb]))
    x = x[(x >= lo - slack) & (x <= hi + slack)]
    merged: list[float] = []
    for v in x:
        if not merged or not _close(merged[-1], v):
            merged.append(float(v))
    return np.clip(np.array(merged), lo, hi)


def compare_sigma_curves(
    xa: np.ndarray, ya: np.ndarray, xb: np.ndarray, yb: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray, float]:
    """Two Sigma(omega mu) curves on their common abscissae (linear interpolation).

    Parameters
    ----------
    xa, xb : omega * mu (Pa), increasing.
    ya, yb : Sigma (1) at ``xa``, ``xb``.

    Returns
    -------
    x, a, b, d : the common omega * mu (Pa), both curves there, and d(a, b) (nan when the
        ranges do not overlap).
    """
    x = common_abscissae(xa, xb)
    if x.size == 0:
        return x, x, x, float("nan")
    a, b = np.interp(x, xa, ya), np.interp(x, xb, yb)
    return x, a, b, relative_rms_difference(a, b)


def sigma_similarity(points: Sequence[ReportPoint], tolerance: float) -> dict[str, Any]:
    """Eq. 6: every pair of frequencies within each group of otherwise equal scenes.

    Returns
    -------
    dict with ``tolerance``, ``verdict``, ``worst`` (largest d, nan when none) and
    ``comparisons``: one entry per pair of frequencies with a common omega * mu range.
    """
    finished = [p for p in points if p.has_sigma]
    groups = group(finished, lambda a, b: same_except(a.values, b.values, (OMEGA, MU)))
    label_keys = _varying([g[0] for g in groups], (OMEGA, MU))
    comparisons = []
    for g in groups:
        by_omega = group(g, lambda a, b: _close(a.omega, b.omega))
        curves = sorted((_curve(c) + (c[0].omega,) for c in by_omega), key=lambda c: c[3])
        for (xa, ya, ida, wa), (xb, yb, idb, wb) in combinations(curves, 2):
            x, a, b, d = compare_sigma_curves(xa, ya, xb, yb)
            if x.size == 0:
                log.info("omega %.6g and %.6g rad/s: omega*mu ranges do not overlap", wa, wb)
                continue
            comparisons.append(
                {
                    "group": describe(g[0], label_keys) or "all points",
                    "omega_a": wa,
                    "omega_b": wb,
                    "ids_a": ida,
                    "ids_b": idb,
                    "n": int(x.size),
                    "omega_mu": x.tolist(),
                    "sigma_a": a.tolist(),
                    "sigma_b": b.tolist(),
                    "metric": d,
                    "holds": d <= tolerance,
                }
            )
    metrics = [c["metric"] for c in comparisons]
    return {
        "claim": "Sigma depends on omega and mu only through omega*mu (Eq. 6)",
        "tolerance": tolerance,
        "verdict": verdict(metrics, tolerance),
        "worst": max(metrics) if metrics else float("nan"),
        "comparisons": comparisons,
    }


# ---------------------------------------------------------------------- Eqs. 7-8
def is_scaled_pair(a: ReportPoint, b: ReportPoint) -> bool:
    """Equal scenes apart from a common factor on tube.E, matrix.G and fluid.mu."""
    if not same_except(a.values, b.values, (*MODULI, MU)):
        return False
    return all(_close(a.values[k] / a.values[MU], b.values[k] / b.values[MU]) for k in MODULI)


def scaled_groups(points: Sequence[ReportPoint]) -> list[list[ReportPoint]]:
    """Groups of >= 2 finished points that are scaled copies of each other, with distinct mu."""
    groups = group([p for p in points if p.status == FINISHED], is_scaled_pair)
    out = []
    for g in groups:
        distinct = group(g, lambda a, b: _close(a.values[MU], b.values[MU]))
        if len(distinct) >= 2:
            out.append([d[0] for d in distinct])
    return out


def normalised_response(scene: Scene, h: Mapping[str, np.ndarray]) -> dict[str, np.ndarray]:
    """omega t (rad), P/(omega mu) and V/(omega L_T) (1) of a history, and its steady cycle.

    ``P`` is ``p_center`` (Pa), ``V`` is ``v_exit`` (m/s).
    """
    w, mu, length = scene.loading.omega, scene.fluid.mu, scene.geometry.tube_half_length
    t = np.asarray(h["t"], dtype=float)
    return {
        "t": t,
        "omega_t": w * t,
        "P": np.asarray(h["p_center"]) / (w * mu),
        "V": np.asarray(h["v_exit"]) / (w * length),
        "cycle": np.arange(len(t))[steady_cycle(t, scene.period)],
    }


def compare_scaled(a: Mapping[str, np.ndarray], b: Mapping[str, np.ndarray]) -> dict[str, Any]:
    """d of P/(omega mu) and of V/(omega L_T) over the steady cycle of two normalised runs.

    Samples where either run lacks P or V (empty history cells, e.g. step 0) are left out.

    Returns
    -------
    ``{"metric_P", "metric_V", "n", "n_missing"}`` (samples compared and left out), or
    ``{"error": text}`` when the steady cycles are not sampled at the same times or no
    sample has both values in both runs.
    """
    ia, ib = a["cycle"], b["cycle"]
    ta, tb = a["t"][ia], b["t"][ib]
    if ta.shape != tb.shape or not np.allclose(ta, tb, rtol=MATCH_RTOL, atol=0.0):
        return {"error": f"steady cycles sampled at different times ({ta.size} and {tb.size} samples)"}
    # The initial state (step 0) has no fluid solution: its p_center and v_exit are empty.
    ok = np.all([np.isfinite(r[k][i]) for r, i in ((a, ia), (b, ib)) for k in ("P", "V")], axis=0)
    if not ok.any():
        return {"error": "no steady-cycle sample with p_center and v_exit in both runs"}
    ia, ib = ia[ok], ib[ok]
    return {
        "n": int(ok.sum()),
        "n_missing": int((~ok).sum()),
        "metric_P": relative_rms_difference(a["P"][ia], b["P"][ib]),
        "metric_V": relative_rms_difference(a["V"][ia], b["V"][ib]),
    }


def _responses(out: Path, points: Iterable[ReportPoint]) -> dict[str, dict[str, np.ndarray]]:
    responses = {}
    for p in points:
        h = load_history(out, p.id)
        try:
            responses[p.id] = normalised_response(p.scene, h)
        except (KeyError, ValueError, IndexError) as exc:
            log.warning("point %s: no steady-cycle P and V (%s)", p.id, exc)
    return responses


def scaling_similarity(
    groups: Sequence[Sequence[ReportPoint]],
    responses: Mapping[str, Mapping[str, np.ndarray]],
    tolerance: float,
) -> dict[str, Any]:
    """Eqs. 7-8: every pair within each scaled group (see :func:`scaled_groups`)."""
    comparisons = []
    for g in groups:
        for a, b in combinations(g, 2):
            entry: dict[str, Any] = {"id_a": a.id, "id_b": b.id, "scale": b.scene.fluid.mu / a.scene.fluid.mu}
            if a.id not in responses or b.id not in responses:
                entry["error"] = "no history with p_center and v_exit over a full cycle"
            else:
                entry |= compare_scaled(responses[a.id], responses[b.id])
            if "error" not in entry:
                entry["holds"] = max(entry["metric_P"], entry["metric_V"]) <= tolerance
            comparisons.append(entry)
    metrics = [max(c["metric_P"], c["metric_V"]) for c in comparisons if "error" not in c]
    return {
        "claim": "P/(omega mu) and V/(omega L_T) vs omega t are unchanged by scaling the "
        "solid moduli and mu together (Eqs. 7-8)",
        "tolerance": tolerance,
        "verdict": verdict(metrics, tolerance),
        "worst": max(metrics) if metrics else float("nan"),
        "comparisons": comparisons,
    }


# ---------------------------------------------------------------------- plot data
def curve_maximum(omega_mu: Sequence[float], sigma: Sequence[float], closed: Sequence[float]) -> dict | None:
    """The largest Sigma of one curve and where it lies: ``interior`` (lower finished
    points on both sides), ``at closure`` (the next larger omega*mu closed: Sigma still
    rose where the runs stopped), ``at the largest omega*mu`` or ``at the smallest
    omega*mu`` (the maximum may lie outside the swept range); None without a finite Sigma."""
    x, y = np.asarray(omega_mu, float), np.asarray(sigma, float)
    ok = np.isfinite(y)
    if not ok.any():
        return None
    x, y = x[ok], y[ok]
    i = int(np.argmax(y))
    if 0 < i < len(x) - 1:
        where = "interior"
    elif i == len(x) - 1 and any(c > x[i] for c in closed):
        where = "at closure"
    elif i == len(x) - 1:
        where = "at the largest omega*mu"
    else:
        where = "at the smallest omega*mu"
    return {"omega_mu": float(x[i]), "sigma": float(y[i]), "where": where}


def sigma_plot_data(points: Sequence[ReportPoint], primary: str, min_curves: int = 1) -> dict[str, Any]:
    """Sigma vs omega * mu, one panel per group of scenes equal except mu and ``primary``,
    one curve per value of ``primary`` (``loading.omega`` or ``loading.amplitude_ratio``);
    only the panels with at least ``min_curves`` curves.

    Each curve holds its finished points (``omega_mu`` in Pa, ``sigma``, ``ids``), its
    ``closed`` and ``failed`` points (``sigma`` None where there is no finite value), its
    ``maximum`` (:func:`curve_maximum`) and its ``closure_limit``: the smallest omega*mu
    (Pa) whose run closed, or None.
    """
    panels_pts = group(points, lambda a, b: same_except(a.values, b.values, (MU, primary)))
    panels_pts = [g for g in panels_pts if _distinct(g, primary) >= min_curves]
    panel_keys = _varying([g[0] for g in panels_pts], (MU, primary))
    panels = []
    for pts in panels_pts:
        curve_pts = group(pts, lambda a, b: same_except(a.values, b.values, (MU,)))
        curve_pts.sort(key=lambda c: c[0].values[primary])
        curves = []
        for c in curve_pts:
            x, y, ids = _curve(c)
            marks: dict[str, list] = {CLOSED: [], "failed": []}
            for p in sorted(c, key=lambda p: p.omega_mu):
                if p.status != FINISHED:
                    marks[CLOSED if p.status == CLOSED else "failed"].append(
                        {
                            "id": p.id,
                            "status": p.status,
                            "omega_mu": p.omega_mu,
                            "sigma": p.efficiency if math.isfinite(p.efficiency) else None,
                        }
                    )
            closed_at = [m["omega_mu"] for m in marks[CLOSED]]
            curves.append(
                {
                    "label": describe(c[0], [primary], unicode=True),
                    "value": c[0].values[primary],
                    "omega_mu": x.tolist(),
                    "sigma": y.tolist(),
                    "ids": ids,
                    CLOSED: marks[CLOSED],
                    "failed": marks["failed"],
                    "maximum": curve_maximum(x, y, closed_at),
                    "closure_limit": min(closed_at) if closed_at else None,
                }
            )
        panels.append({"title": describe(pts[0], panel_keys, unicode=True), "curves": curves})
    return {"primary": primary, "panels": panels}


def _distinct(points: Sequence[ReportPoint], key: str) -> int:
    return len(group(points, lambda a, b: _close(a.values[key], b.values[key])))


def sigma_plots(points: Sequence[ReportPoint]) -> dict[str, dict[str, Any]]:
    """The Sigma plots the data supports, as :func:`sigma_plot_data`.

    ``sigma_by_omega`` has the panels where >= 2 frequencies share everything else,
    ``sigma_by_amplitude`` those where >= 2 A/H do; when neither has a panel, one
    ``sigma_by_omega`` plot of every point; nothing without points.
    """
    plots = {}
    for kind, key in ((SIGMA_BY_OMEGA, OMEGA), (SIGMA_BY_AMPLITUDE, AMPLITUDE)):
        data = sigma_plot_data(points, key, min_curves=2)
        if data["panels"]:
            plots[kind] = data
    if not plots and points:
        plots[SIGMA_BY_OMEGA] = sigma_plot_data(points, OMEGA)
    return plots


# ---------------------------------------------------------------------- plotting
def _pyplot():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def plot_sigma(data: Mapping[str, Any], path: Path) -> Path:
    """Render :func:`sigma_plot_data`: lines for finished points; closed points as
    triangles, failed ones as crosses, at their partial Sigma or at the axis bottom."""
    plt = _pyplot()
    from matplotlib.lines import Line2D
    from matplotlib.transforms import blended_transform_factory

    panels = data["panels"]
    ncol = min(3, len(panels))
    nrow = math.ceil(len(panels) / ncol)
    fig, axes = plt.subplots(nrow, ncol, figsize=(5.5 * ncol, 4.2 * nrow), dpi=110, squeeze=False)
    for ax, panel in zip(axes.flat, panels):
        bottom = blended_transform_factory(ax.transData, ax.transAxes)
        extra = at_bottom = False
        for i, c in enumerate(panel["curves"]):
            # Curves that coincide (the point of Eq. 6) stay visible: open markers of
            # decreasing size and different line styles.
            color = f"C{i % 10}"
            ax.plot(
                np.array(c["omega_mu"]) / math.pi,
                c["sigma"],
                color=color,
                marker="osD^v<>p"[i % 8],
                ms=max(9 - 1.5 * i, 3),
                mfc="none",
                ls=("-", "--", ":", "-.")[i % 4],
                lw=1.3,
                label=c["label"],
            )
            top = c["maximum"]
            if top is not None:  # filled: a maximum inside the range; open: at an end
                interior = top["where"] == "interior"
                ax.plot(
                    [top["omega_mu"] / math.pi],
                    [top["sigma"]],
                    "*",
                    color=color,
                    ms=13,
                    mfc=color if interior else "white",
                    zorder=5,
                )
            if c["closure_limit"] is not None:
                ax.axvline(c["closure_limit"] / math.pi, color=color, ls=":", lw=1.0)
            for kind, marker in ((CLOSED, "v"), ("failed", "X")):
                for m in c[kind]:
                    extra = True
                    x = m["omega_mu"] / math.pi
                    if m["sigma"] is None:
                        at_bottom = True
                        ax.plot([x], [0.03], marker, color=color, ms=8, transform=bottom, clip_on=False)
                    else:
                        ax.plot([x], [m["sigma"]], marker, color=color, ms=8)
        handles, _ = ax.get_legend_handles_labels()
        handles += [
            Line2D(
                [], [], ls="", marker="*", color="k", ms=9, label="maximum (open: at an end of the range)"
            ),
        ]
        if any(c["closure_limit"] is not None for c in panel["curves"]):
            handles.append(Line2D([], [], ls=":", color="k", label="closure from here"))
        if extra:
            handles += [
                Line2D([], [], ls="", marker="v", color="k", ms=7, label="closed (contact not modelled)"),
                Line2D(
                    [],
                    [],
                    ls="",
                    marker="X",
                    color="k",
                    ms=7,
                    label="failed (diverged, solver failure, error)",
                ),
            ]
        if at_bottom:
            ax.text(
                0.99,
                0.07,
                "markers on the bottom edge: no Σ",
                transform=ax.transAxes,
                ha="right",
                fontsize=7,
                color="0.4",
            )
        ax.legend(handles=handles, fontsize=7, loc="best", framealpha=0.6)
        ax.set_xlabel("ω μ / π  (Pa)")
        ax.set_ylabel("single-cycle efficiency Σ")
        ax.set_title(panel["title"] or "Σ vs ω μ", fontsize=10)
        ax.grid(alpha=0.3)
    for ax in list(axes.flat)[len(panels) :]:
        ax.set_visible(False)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
    return Path(path)


def plot_scaled(
    group_pts: Sequence[ReportPoint], responses: Mapping[str, Mapping[str, np.ndarray]], path: Path
) -> Path:
    """P/(omega mu) and V/(omega L_T) vs omega t of a scaled group, steady cycle shaded."""
    plt = _pyplot()
    fig, (ax_p, ax_v) = plt.subplots(2, 1, figsize=(6.5, 6.0), dpi=110, sharex=True)
    mu0 = group_pts[0].scene.fluid.mu
    for i, p in enumerate(group_pts):
        r = responses[p.id]
        label = (
            f"{p.id}: E_tube = {p.scene.tube.E / 1e6:.5g} MPa, G = "
            f"{p.scene.matrix.G / 1e6:.5g} MPa, μ = {p.scene.fluid.mu:.5g} Pa s "
            f"(x{p.scene.fluid.mu / mu0:.4g})"
        )
        style = dict(color=f"C{i % 10}", ls=("-", "--", ":", "-.")[i % 4], lw=1.5)
        ax_p.plot(r["omega_t"], r["P"], label=label, **style)
        ax_v.plot(r["omega_t"], r["V"], **style)
    r0 = responses[group_pts[0].id]
    for ax in (ax_p, ax_v):
        ax.axvspan(r0["omega_t"][r0["cycle"][0]], r0["omega_t"][r0["cycle"][-1]], color="0.9", zorder=0)
        ax.grid(alpha=0.3)
    ax_p.set_ylabel("P / (ω μ)  at the tube centre")
    ax_v.set_ylabel("V / (ω L_T)  at the exit")
    ax_v.set_xlabel("ω t  (rad); shaded: steady cycle")
    ax_p.legend(fontsize=7, loc="best")
    ax_p.set_title(describe(group_pts[0], [OMEGA, AMPLITUDE], unicode=True), fontsize=10)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
    return Path(path)


def _scaled_name(group_pts: Sequence[ReportPoint]) -> str:
    ids = [p.id for p in group_pts]
    return "scaled_" + "_".join(ids if len(ids) <= 4 else [ids[0], "to", ids[-1]]) + ".png"


# ---------------------------------------------------------------------- report
def _point_entry(p: ReportPoint) -> dict[str, Any]:
    return {
        "id": p.id,
        "status": p.status,
        "reason": p.reason,
        "omega": p.omega,
        "mu": p.scene.fluid.mu,
        "omega_mu": p.omega_mu,
        "amplitude_ratio": p.scene.loading.amplitude_ratio,
        "tube_E": p.scene.tube.E,
        "matrix_G": p.scene.matrix.G,
        "efficiency": p.efficiency,
        "efficiency_cycle_change": p.cycle_change,
    }


def _tolerances(tolerance: float | None) -> tuple[float, float]:
    if tolerance is None:
        return SIGMA_TOLERANCE, PV_TOLERANCE
    if not (math.isfinite(tolerance) and tolerance > 0):
        raise ReportError(f"--tolerance = {tolerance!r} must be a finite number > 0")
    return tolerance, tolerance


def build_report(out: str | Path, tolerance: float | None = None, plots: bool = True) -> dict[str, Any]:
    """Metrics, verdicts and (with ``plots``) the PNGs in ``out/report/`` of a sweep directory.

    Parameters
    ----------
    out : the sweep directory.
    tolerance : overrides both :data:`SIGMA_TOLERANCE` and :data:`PV_TOLERANCE` (1).

    Raises
    ------
    ReportError
        No ``results.csv`` in ``out``, or a tolerance that is not > 0.
    """
    out = Path(out)
    tol_sigma, tol_pv = _tolerances(tolerance)
    points = load_points(out)
    counts: dict[str, int] = {}
    for p in points:
        counts[p.status] = counts.get(p.status, 0) + 1
    groups = scaled_groups(points)
    responses = _responses(out, [p for g in groups for p in g])
    report: dict[str, Any] = {
        "directory": str(out),
        "metric": METRIC_TEXT,
        "tolerances": {"sigma": tol_sigma, "pv": tol_pv, "overridden": tolerance is not None},
        "counts": counts,
        "points": [_point_entry(p) for p in points],
        "eq6": sigma_similarity(points, tol_sigma),
        "eq7_8": scaling_similarity(groups, responses, tol_pv),
        "plots": {},
        "plot_files": [],
    }
    if not plots:
        return report
    plot_dir = out / PLOTS_DIR
    plot_dir.mkdir(exist_ok=True)
    for kind, data in sigma_plots(points).items():
        path = plot_sigma(data, plot_dir / f"{kind}.png")
        report["plots"][kind] = {"file": str(path.relative_to(out))} | data
        report["plot_files"].append(str(path.relative_to(out)))
    for g in groups:
        if all(p.id in responses for p in g):
            path = plot_scaled(g, responses, plot_dir / _scaled_name(g))
            report["plots"][path.stem] = {"file": str(path.relative_to(out)), "ids": [p.id for p in g]}
            report["plot_files"].append(str(path.relative_to(out)))
    return report


def _pct(x: float | None) -> str:
    return "-" if x is None or not math.isfinite(x) else f"{100 * x:.3g} %"


def format_report(report: Mapping[str, Any]) -> str:
    """The report as Markdown tables (also readable as plain text)."""
    lines = [
        f"# macfsi report: {report['directory']}",
        "",
        "Points: " + ", ".join(f"{n} {s}" for s, n in report["counts"].items()),
        "",
        "| id | status | omega/pi (rad/s) | mu (Pa s) | omega*mu/pi (Pa) | A/H | Sigma | Sigma's cycle change | reason |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    late = []
    for p in report["points"]:
        sigma = "-" if not math.isfinite(p["efficiency"]) else f"{p['efficiency']:.4f}"
        if p["status"] != FINISHED and sigma != "-":
            sigma = f"({sigma}, partial)"
        change = p.get("efficiency_cycle_change", math.nan)
        if change > CYCLE_CHANGE_WARNING:
            late.append(p["id"])
        lines.append(
            f"| {p['id']} | {p['status']} | {p['omega'] / math.pi:.6g} | {p['mu']:.6g} | "
            f"{p['omega_mu'] / math.pi:.6g} | {p['amplitude_ratio']:.6g} | {sigma} | "
            f"{'-' if not math.isfinite(change) else f'{change:.1e}'} | {p['reason'][:80]} |"
        )
    if late:
        lines += [
            "",
            f"Sigma's cycle change (from the full cycle a quarter period earlier) is above "
            f"{CYCLE_CHANGE_WARNING:g} at {len(late)} point(s) ({', '.join(late[:10])}"
            f"{', ...' if len(late) > 10 else ''}): their start-up transient has not died out; "
            "run them with more numerics.cycles.",
        ]
    e6 = report["eq6"]
    lines += [
        "",
        f"## {e6['claim']}",
        "",
        f"Metric {report['metric']} of the two Sigma(omega mu) curves on their common "
        f"omega*mu values; tolerance {_pct(e6['tolerance'])}.",
        "",
        "| group | omega_a/pi | omega_b/pi | n | d | verdict |",
        "|---|---|---|---|---|---|",
    ]
    for c in e6["comparisons"]:
        lines.append(
            f"| {c['group']} | {c['omega_a'] / math.pi:.6g} | {c['omega_b'] / math.pi:.6g} "
            f"| {c['n']} | {_pct(c['metric'])} | {'holds' if c['holds'] else 'does not hold'} |"
        )
    lines += [
        "",
        f"**Eq. 6: {e6['verdict']}** (worst d {_pct(e6['worst'])}, tolerance {_pct(e6['tolerance'])}).",
    ]
    e7 = report["eq7_8"]
    lines += [
        "",
        f"## {e7['claim']}",
        "",
        f"Metric {report['metric']} over the steady cycle; tolerance {_pct(e7['tolerance'])}.",
        "",
        "| pair | scale | n | d P/(omega mu) | d V/(omega L_T) | verdict |",
        "|---|---|---|---|---|---|",
    ]
    for c in e7["comparisons"]:
        if "error" in c:
            lines.append(
                f"| {c['id_a']}, {c['id_b']} | {c['scale']:.6g} | - | - | - | not compared: {c['error']} |"
            )
        else:
            n = f"{c['n']}" + (f" ({c['n_missing']} empty left out)" if c["n_missing"] else "")
            lines.append(
                f"| {c['id_a']}, {c['id_b']} | {c['scale']:.6g} | {n} | "
                f"{_pct(c['metric_P'])} | {_pct(c['metric_V'])} | "
                f"{'holds' if c['holds'] else 'does not hold'} |"
            )
    lines += [
        "",
        f"**Eqs. 7-8: {e7['verdict']}** (worst d {_pct(e7['worst'])}, tolerance {_pct(e7['tolerance'])}).",
    ]
    maxima = [
        (kind, panel["title"], c)
        for kind, plot in report["plots"].items()
        if "panels" in plot
        for panel in plot["panels"]
        for c in panel["curves"]
    ]
    if maxima:
        lines += [
            "",
            "## Maxima of Sigma(omega mu) and closure limits",
            "",
            "| plot | panel | curve | omega*mu/pi at max (Pa) | Sigma max | where | closure from omega*mu/pi (Pa) |",
            "|---|---|---|---|---|---|---|",
        ]
        for kind, title, c in maxima:
            top, limit = c["maximum"], c["closure_limit"]
            at = (
                "-"
                if top is None
                else f"{top['omega_mu'] / math.pi:.6g} | {top['sigma']:.4f} | {top['where']}"
            )
            lines.append(
                f"| {kind} | {title or '-'} | {c['label']} | {at if top else '- | - | -'} | "
                f"{'-' if limit is None else f'{limit / math.pi:.6g}'} |"
            )
    lines += (
        ["", "## Plots", ""]
        + [f"- {f}" for f in report["plot_files"]]
        + (["- none"] if not report["plot_files"] else [])
    )
    return "\n".join(lines) + "\n"


def write_report(out: str | Path, tolerance: float | None = None) -> tuple[dict[str, Any], str]:
    """Build the report of sweep directory ``out`` and write ``report.json`` and ``report.md``.

    Returns the report (JSON-safe: nan -> None) and its Markdown text.
    """
    out = Path(out)
    report = build_report(out, tolerance)
    text = format_report(report)
    safe = json_safe(report)
    (out / REPORT_JSON).write_text(json.dumps(safe, indent=1) + "\n")
    (out / REPORT_MD).write_text(text)
    return safe, text
