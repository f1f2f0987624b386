"""The maximum of an expensive scalar function on an interval: scan, then golden section.

Used by ``macfsi optimum`` (Sigma over omega*mu, or any scalar scene key) and tested on
closed forms. One evaluation is one run, so the search is built to spend few of them:

1. **Scan** ``n_scan`` points evenly spaced in ``u`` (``u = ln x`` for a ``log`` search, the
   natural choice for omega*mu, which matters in ratios; else ``u = x``), evaluated as one
   batch (they may run in parallel).
2. **Classify** by where the largest feasible value lies. An infeasible point (``None``: a
   run that stopped on closure) counts as below every feasible one.

   ============== ==============================================================
   ``interior``   a feasible point with feasible, lower neighbours on both sides
   ``at_lower``   the first scan point: the maximum may lie below the range
   ``at_upper``   the last scan point: the maximum may lie above the range
   ``closure``    the next point is infeasible: the value still rises where the runs
                  stop on closure; the feasibility limit is bisected to ``rtol``
   ``infeasible`` no feasible point
   ============== ==============================================================

3. **Refine** an ``interior`` maximum by golden-section search on its bracket (the scan
   neighbours) until the bracket is narrower than ``rtol`` in ``u`` (a relative width in x
   for a log search).
4. **Flatness**: the range within ``flat`` (default 1 %) of the maximum, estimated from the
   parabola in ``u`` (``f = f* - a (u - u*)^2``) through the best point and its feasible
   scan neighbours, clipped to the searched range; None when they do not form a maximum.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

#: The golden ratio's conjugate: each golden step keeps this fraction of the bracket.
GOLDEN = (math.sqrt(5.0) - 1.0) / 2.0
STATUSES = ("interior", "at_lower", "at_upper", "closure", "infeasible")

Evaluate = Callable[[Sequence[float]], Sequence[float | None]]


@dataclass(frozen=True)
class MaximumResult:
    """Where the maximum is, how sure the search is, and every evaluation made."""

    status: str
    x: float  # the best evaluated x (nan if none is feasible)
    value: float  # its value
    flat_range: tuple[float, float] | None  # x where the value is within `flat` of the maximum
    feasible_limit: float | None  # status closure: the largest feasible x found (within rtol)
    evaluations: tuple[tuple[float, float | None], ...] = field(default=())
    message: str = ""


def _check(lo: float, hi: float, log: bool, n_scan: int, rtol: float, flat: float) -> None:
    if not (math.isfinite(lo) and math.isfinite(hi) and lo < hi):
        raise ValueError(f"range {lo!r}, {hi!r}: need finite lo < hi")
    if log and lo <= 0:
        raise ValueError(f"range {lo!r}, {hi!r}: a log search needs lo > 0")
    if n_scan < 3:
        raise ValueError(f"n_scan = {n_scan}: need at least 3 scan points")
    if not 0 < rtol < 1:
        raise ValueError(f"rtol = {rtol!r} must lie in (0, 1)")
    if not 0 < flat < 1:
        raise ValueError(f"flat = {flat!r} must lie in (0, 1)")


def _parabola_band(pts: Sequence[tuple[float, float]], flat: float) -> tuple[float, float] | None:
    """u-range where the parabola through three (u, f) points is within ``flat`` of its top."""
    (u0, f0), (u1, f1), (u2, f2) = sorted(pts)
    # divided differences: f = f0 + d1 (u - u0) + d2 (u - u0)(u - u1)
    d1a, d1b = (f1 - f0) / (u1 - u0), (f2 - f1) / (u2 - u1)
    d2 = (d1b - d1a) / (u2 - u0)
    if not d2 < 0:
        return None
    u_top = 0.5 * (u0 + u1) - d1a / (2 * d2)
    f_top = f0 + d1a * (u_top - u0) + d2 * (u_top - u0) * (u_top - u1)
    if f_top <= 0:
        return None
    half = math.sqrt(flat * f_top / -d2)
    return u_top - half, u_top + half


def find_maximum(
    evaluate: Evaluate,
    lo: float,
    hi: float,
    log: bool = True,
    n_scan: int = 7,
    rtol: float = 0.02,
    flat: float = 0.01,
    max_evaluations: int = 40,
) -> MaximumResult:
    """Find the maximum of ``evaluate`` on ``[lo, hi]``.

    Parameters
    ----------
    evaluate : callable
        ``evaluate(xs) -> values``: one value per x, ``None`` where infeasible. Called with
        the ``n_scan`` scan points at once, then with one point at a time.
    lo, hi : float
        The range (``lo > 0`` for a log search).
    log : bool
        Search in ``ln x`` (ratios matter) rather than in ``x``.
    n_scan : int
        Scan points (>= 3), evenly spaced in u, ends included.
    rtol : float
        Width of the final bracket in u (relative in x for a log search), and the accuracy
        of a feasibility limit.
    flat : float
        The flatness band: values within this fraction of the maximum.
    max_evaluations : int
        Stop refining after this many evaluations in all.

    Raises
    ------
    ValueError
        A bad range or setting (the message names it).
    """
    _check(lo, hi, log, n_scan, rtol, flat)
    u_lo, u_hi = (math.log(lo), math.log(hi)) if log else (float(lo), float(hi))

    def to_x(u: float) -> float:
        if u in (u_lo, u_hi):  # the range's ends exactly, not exp(log(x))
            return float(lo) if u == u_lo else float(hi)
        return math.exp(u) if log else u

    seen: dict[float, float | None] = {}

    def run(us: Sequence[float]) -> list[float | None]:
        todo = [u for u in us if u not in seen]
        if todo:
            values = list(evaluate([to_x(u) for u in todo]))
            if len(values) != len(todo):
                raise ValueError(f"evaluate returned {len(values)} values for {len(todo)} points")
            for u, v in zip(todo, values, strict=True):
                seen[u] = None if v is None or not math.isfinite(v) else float(v)
        return [seen[u] for u in us]

    def score(v: float | None) -> float:
        return -math.inf if v is None else v

    grid = [u_lo + (u_hi - u_lo) * i / (n_scan - 1) for i in range(n_scan)]
    grid[-1] = u_hi
    values = run(grid)
    k = max(range(n_scan), key=lambda i: score(values[i]))

    def result(status: str, u_best: float, message: str, limit: float | None = None) -> MaximumResult:
        band = None
        # the scan neighbours, not the refinement's close points: a curvature from points
        # a bracket's width apart would amplify the runs' noise
        left = [u for u in grid if u < u_best and seen[u] is not None]
        right = [u for u in grid if u > u_best and seen[u] is not None]
        if left and right and seen.get(u_best) is not None:
            pts = [(u, seen[u]) for u in (left[-1], u_best, right[0])]
            b = _parabola_band(pts, flat)  # type: ignore[arg-type]
            if b is not None:
                band = (to_x(max(b[0], u_lo)), to_x(min(b[1], u_hi)))
        evaluations = tuple((to_x(u), seen[u]) for u in sorted(seen))
        best = seen.get(u_best)
        return MaximumResult(
            status,
            to_x(u_best) if best is not None else math.nan,
            best if best is not None else math.nan,
            band,
            None if limit is None else to_x(limit),
            evaluations,
            message,
        )

    if values[k] is None:
        return result("infeasible", grid[0], "no point of the range is feasible (every run stopped)")
    limit = None
    if k < n_scan - 1 and values[k + 1] is None:
        # The runs stop past grid[k]: bisect that feasibility limit (the maximum may sit on it).
        a, b = grid[k], grid[k + 1]
        while b - a > rtol and len(seen) < max_evaluations:
            m = 0.5 * (a + b)
            if run([m])[0] is None:
                b = m
            else:
                a = m
        limit = a
    feasible = sorted(u for u, v in seen.items() if v is not None)
    u_best = max(feasible, key=lambda u: score(seen[u]))
    i = feasible.index(u_best)
    if limit is not None and u_best == limit:
        return result(
            "closure",
            u_best,
            f"the maximum lies at the feasibility limit x = {to_x(limit):.4g}: the value still rises "
            "where the runs stop (closure)",
            limit,
        )
    if i == 0:
        return result(
            "at_lower", u_best, f"the maximum lies at or below the range's lower end {lo:.4g}", limit
        )
    if i == len(feasible) - 1:
        return result(
            "at_upper", u_best, f"the maximum lies at or above the range's upper end {hi:.4g}", limit
        )
    # golden section on the bracket of the best point's feasible neighbours
    a, b = feasible[i - 1], feasible[i + 1]
    c, d = b - GOLDEN * (b - a), a + GOLDEN * (b - a)
    fc, fd = (score(v) for v in run([c, d]))
    while b - a > rtol and len(seen) < max_evaluations:
        if fc >= fd:
            b, d, fd = d, c, fc
            c = b - GOLDEN * (b - a)
            fc = score(run([c])[0])
        else:
            a, c, fc = c, d, fd
            d = a + GOLDEN * (b - a)
            fd = score(run([d])[0])
    u_best = max((u for u, v in seen.items() if v is not None), key=lambda u: score(seen[u]))
    message = (
        f"interior maximum, bracket {to_x(a):.4g} ... {to_x(b):.4g}"
        if b - a <= rtol
        else f"stopped after {len(seen)} evaluations with the bracket {to_x(a):.4g} ... {to_x(b):.4g} "
        f"wider than rtol = {rtol:g}"
    )
    return result("interior", u_best, message, limit)
