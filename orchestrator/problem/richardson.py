"""Discretisation error from a ladder of solutions: observed order, Richardson extrapolation, GCI.

Pure functions of numbers (no solver, no files), so that every layer may state the error of
what it computes. Notation of Celik et al. (2008), *Procedure for estimation and reporting
of uncertainty due to discretization in CFD applications*, J. Fluids Eng. 130, 078001:
levels 1 (fine), 2, 3 (coarse) with sizes ``h1 < h2 < h3``, ratios ``r21 = h2 / h1`` and
``r32 = h3 / h2`` (they may differ), differences ``e21 = f2 - f1`` and ``e32 = f3 - f2``.

Observed order
    The ``p`` for which ``f = f0 + C h^p`` passes through the three solutions:
    ``p ln r21 = ln|e32 / e21| + q(p)``, ``q(p) = ln((r21^p - 1) / (r32^p - 1))``, solved
    by Celik's fixed-point iteration (bisection when it does not contract, which happens
    only for very unequal ratios); ``q = 0`` for a constant ratio, where
    ``p = ln|e32 / e21| / ln r``. Celik writes ``|...|`` around the right-hand side; it is
    left out here, so a sequence whose differences grow under refinement has ``p < 0``
    instead of a made-up positive order.
Extrapolation and GCI
    ``f_ext = f1 + (f1 - f2) / (r21^p - 1)``; the uncertainty of ``f1``
    ``U = Fs |f1 - f2| / (r21^p - 1)`` (same unit as ``f``), ``GCI = U / |f1|``
    (Roache's grid convergence index on the fine level).

Which ``Fs`` and which ``p`` (the :attr:`Estimate.status`):

``asymptotic``
    three levels, monotone, observed order within :data:`ORDER_BAND` times the formal
    order: ``Fs = 1.25`` (:data:`SAFETY_FACTOR`) with the observed order.
``not_asymptotic``
    three levels, monotone, observed order outside that band: ``Fs = 3``
    (:data:`FALLBACK_FACTOR`) with the smaller of the observed and the formal order (the
    larger ``U``).
``two_levels``, ``not_systematic``
    two levels, or sizes that are not one refinement family (the caller says so):
    ``Fs = 3`` with the formal order on the finest pair. The observed order, if three
    levels give one, is reported for information only.
``oscillatory``, ``irregular``
    the differences change sign, or give no positive order (they grow under refinement,
    or the finest pair agrees to round-off while the coarser does not): no order, no
    extrapolation (``f_ext = f1``), ``U = 3 (max f - min f)`` (:data:`SPREAD_FACTOR`, the
    factor Eca and Hoekstra use for data without a convergence order).
``converged``
    every difference within round-off: ``U`` = the largest difference, ``f_ext = f1``.

Why the asymptotic check is on the order: Roache's ratio ``GCI32 / (r21^p GCI21)``
computed with the observed order is ``|f1 / f2|`` identically (the order is fitted to the
same three values), so it says nothing. :attr:`Estimate.asymptotic_ratio` computes it
with the formal order and with the uncertainties in the quantity's unit (not relative to
``f1`` and ``f2``), where it is ``r^(p - p_formal)`` for a constant ratio: 1 when the
solutions follow the formal order, the same test as the order band.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import asdict, dataclass
from typing import Any

#: Roache's safety factor for three levels in the asymptotic range.
SAFETY_FACTOR = 1.25
#: Roache's safety factor for two levels, or an order not verified.
FALLBACK_FACTOR = 3.0
#: Uncertainty per unit spread (max - min) of the solutions when they give no order.
SPREAD_FACTOR = 3.0
#: The asymptotic range: observed order / formal order within this band.
ORDER_BAND = (0.5, 1.5)
#: Differences at most this times the largest |f| are round-off (converged).
ROUNDOFF = 1e-12
_MAX_ITERATIONS = 200
_ORDER_TOL = 1e-12
#: Bisection bracket of the observed order; beyond it the order is no order.
_ORDER_LIMIT = 64.0

#: What each status means (for reports).
STATUSES = {
    "asymptotic": "three levels in the asymptotic range: Fs = 1.25 with the observed order",
    "not_asymptotic": "observed order outside the asymptotic band: Fs = 3 with min(observed, formal) order",
    "two_levels": "two levels only: Fs = 3 with the formal order",
    "not_systematic": "the levels are not one refinement family: Fs = 3 with the formal order on the finest pair",
    "oscillatory": "the differences change sign: no order; U = 3 x spread of the solutions",
    "irregular": "the differences give no positive order: no order; U = 3 x spread of the solutions",
    "converged": "the solutions agree to round-off: U = their largest difference",
}


@dataclass(frozen=True)
class Estimate:
    """The discretisation error of one quantity from a ladder of solutions.

    Attributes
    ----------
    status : str
        One of :data:`STATUSES`.
    warning : str
        Empty for ``asymptotic``; else why the fallback was taken, in words.
    values, sizes : tuple of float
        The solutions and their sizes ``h``, finest first (units of the quantity and of h).
    ratios : tuple of float
        ``(r21, r32)`` (or ``(r21,)``), each > 1.
    formal_order : float
        The scheme's order, as given.
    observed_order : float
        From the three finest levels; nan with two levels or when there is none.
    order : float
        The order used for the extrapolation and ``U``; nan when none is (``oscillatory``,
        ``irregular``, ``converged``).
    safety_factor : float
        ``Fs`` (or the spread factor), nan for ``converged``.
    extrapolated : float
        The Richardson-extrapolated value (``f1`` when there is no order).
    uncertainty : float
        ``U``: the true value is within ``f1 +- U`` (units of the quantity).
    gci : float
        ``U / |f1|`` (1); nan when ``f1 = 0``.
    approximate_error, extrapolated_error : float
        ``|(f1 - f2) / f1|`` and ``|(f_ext - f1) / f_ext|`` (1); nan on a zero denominator.
    asymptotic_ratio : float
        ``U32 / (r21^p U21)`` with the formal order ``p`` (1 when the solutions follow
        it); nan with two levels or ``f1 = f2``.
    """

    status: str
    warning: str
    values: tuple[float, ...]
    sizes: tuple[float, ...]
    ratios: tuple[float, ...]
    formal_order: float
    observed_order: float
    order: float
    safety_factor: float
    extrapolated: float
    uncertainty: float
    gci: float
    approximate_error: float
    extrapolated_error: float
    asymptotic_ratio: float

    @property
    def fine(self) -> float:
        """The finest level's value ``f1``."""
        return self.values[0]

    @property
    def band(self) -> tuple[float, float]:
        """``(f1 - U, f1 + U)``."""
        return self.fine - self.uncertainty, self.fine + self.uncertainty

    def as_dict(self) -> dict[str, Any]:
        return asdict(self)


@dataclass(frozen=True)
class Combined:
    """Two studies (e.g. mesh and time) that share their finest solution, combined.

    Attributes
    ----------
    value : float
        The shared finest solution.
    extrapolated : float
        ``value`` plus both extrapolation corrections (errors assumed additive).
    uncertainty : float
        The sum of the two ``U`` (conservative: not their root sum of squares, since the
        two errors need not be independent).
    relative : float
        ``uncertainty / |value|``; nan when ``value = 0``.
    """

    value: float
    extrapolated: float
    uncertainty: float
    relative: float

    def as_dict(self) -> dict[str, Any]:
        return asdict(self)


# ------------------------------------------------------------------------- checks
def _finite(value: float, name: str) -> float:
    try:
        x = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{name} = {value!r} must be a finite number") from None
    if not math.isfinite(x):
        raise ValueError(f"{name} = {value!r} must be a finite number")
    return x


def _ratio(value: float, name: str) -> float:
    r = _finite(value, name)
    if r <= 1.0:
        raise ValueError(f"{name} = {value!r} must be > 1 (coarse size / fine size)")
    return r


def _order(value: float, name: str = "formal_order") -> float:
    p = _finite(value, name)
    if p <= 0.0:
        raise ValueError(f"{name} = {value!r} must be > 0")
    return p


# ------------------------------------------------------------------------- the order
def _log_abs_expm1(x: float) -> float:
    """``ln|e^x - 1|`` without overflow (x != 0)."""
    return x + math.log1p(-math.exp(-x)) if x > 0 else math.log(-math.expm1(x))


def _q(p: float, ln21: float, ln32: float) -> float:
    """Celik's ``q(p) = ln((r21^p - 1) / (r32^p - 1))`` (its limit ``ln(ln r21 / ln r32)`` at 0)."""
    if abs(p) < 1e-12:
        return math.log(ln21 / ln32)
    return _log_abs_expm1(p * ln21) - _log_abs_expm1(p * ln32)


def _solve_order(ratio: float, r21: float, r32: float) -> float:
    """The p with ``p ln r21 = ln ratio + q(p)``: fixed point, else bisection; nan if none."""
    ln21, ln32, target = math.log(r21), math.log(r32), math.log(ratio)
    if math.isclose(r21, r32, rel_tol=1e-12):
        return target / ln21  # q = 0: closed form
    p = target / ln21
    for _ in range(_MAX_ITERATIONS):
        new = (target + _q(p, ln21, ln32)) / ln21
        if not math.isfinite(new):
            break
        if abs(new - p) <= _ORDER_TOL * max(1.0, abs(new)):
            return new
        p = new

    # it contracts unless r32 is much larger than r21; F(p) is increasing in p
    def residual(x: float) -> float:
        return x * ln21 - target - _q(x, ln21, ln32)

    lo, hi = -_ORDER_LIMIT, _ORDER_LIMIT
    if residual(lo) > 0 or residual(hi) < 0:
        return math.nan
    while hi - lo > _ORDER_TOL * max(1.0, abs(hi)):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if residual(mid) < 0 else (lo, mid)
    return 0.5 * (lo + hi)


def observed_order(f1: float, f2: float, f3: float, r21: float, r32: float) -> float:
    """The observed order of convergence of three solutions (Celik et al. 2008).

    Parameters
    ----------
    f1, f2, f3 : float
        Fine, medium and coarse solutions (any one unit).
    r21, r32 : float
        Size ratios ``h2 / h1`` and ``h3 / h2``, each > 1.

    Returns
    -------
    float
        ``p`` (1); negative when the differences grow under refinement; nan when the
        differences change sign (oscillatory), either is zero, or no ``|p| <= 64`` fits.

    Raises
    ------
    ValueError
        A value that is not finite, or a ratio <= 1.
    """
    f1, f2, f3 = (_finite(v, n) for v, n in ((f1, "f1"), (f2, "f2"), (f3, "f3")))
    r21, r32 = _ratio(r21, "r21"), _ratio(r32, "r32")
    e21, e32 = f2 - f1, f3 - f2
    if e21 == 0.0 or e32 == 0.0 or (e21 > 0) != (e32 > 0):
        return math.nan
    return _solve_order(e32 / e21, r21, r32)


def extrapolate(f1: float, f2: float, r21: float, order: float) -> float:
    """Richardson's extrapolation ``f1 + (f1 - f2) / (r21^p - 1)`` of the two finest solutions.

    Parameters
    ----------
    f1, f2 : float
        Fine and medium solutions.
    r21 : float
        ``h2 / h1`` > 1.
    order : float
        ``p`` > 0.
    """
    f1, f2 = _finite(f1, "f1"), _finite(f2, "f2")
    r21, order = _ratio(r21, "r21"), _order(order, "order")
    return f1 + (f1 - f2) / math.expm1(order * math.log(r21))


# ------------------------------------------------------------------------- estimate
def _relative(num: float, den: float) -> float:
    return abs(num / den) if den != 0.0 else math.nan


def estimate(
    values: Sequence[float],
    sizes: Sequence[float],
    formal_order: float,
    *,
    systematic: bool = True,
    roundoff: float = ROUNDOFF,
) -> Estimate:
    """The discretisation error of the finest of two or more solutions.

    The three finest levels are used (the two finest with two); see the module docstring
    for the statuses and what each falls back to.

    Parameters
    ----------
    values : sequence of float
        The solutions, in any order (any one unit).
    sizes : sequence of float
        Their mesh sizes or time steps ``h`` (> 0, distinct, any one unit).
    formal_order : float
        The scheme's order (> 0): the fallback's order; the asymptotic band is around it.
    systematic : bool
        Whether the levels are one refinement family (the same ratio in every direction);
        if not, the observed order is not used.
    roundoff : float
        Differences at most ``roundoff * max|f|`` are round-off (>= 0).

    Raises
    ------
    ValueError
        Fewer than two levels, lengths that differ, a value or size that is not finite,
        a size <= 0, two equal sizes, ``formal_order <= 0`` or ``roundoff < 0``.
    """
    if len(values) != len(sizes):
        raise ValueError(f"values and sizes must have one length, got {len(values)} and {len(sizes)}")
    if len(values) < 2:
        raise ValueError(f"values: at least 2 levels are needed, got {len(values)}")
    f = [_finite(v, f"values[{i}]") for i, v in enumerate(values)]
    h = [_finite(v, f"sizes[{i}]") for i, v in enumerate(sizes)]
    for i, x in enumerate(h):
        if x <= 0.0:
            raise ValueError(f"sizes[{i}] = {x!r} must be > 0")
    if len(set(h)) < len(h):
        raise ValueError(f"sizes = {list(sizes)} must be distinct (one size per level)")
    pf = _order(formal_order)
    roundoff = _finite(roundoff, "roundoff")
    if roundoff < 0:
        raise ValueError(f"roundoff = {roundoff!r} must be >= 0")
    order_idx = sorted(range(len(h)), key=h.__getitem__)[:3]
    f, h = [f[i] for i in order_idx], [h[i] for i in order_idx]
    ratios = tuple(h[i + 1] / h[i] for i in range(len(h) - 1))
    return _estimate(tuple(f), tuple(h), ratios, pf, systematic, roundoff)


def _estimate(
    f: tuple[float, ...],
    h: tuple[float, ...],
    ratios: tuple[float, ...],
    pf: float,
    systematic: bool,
    roundoff: float,
) -> Estimate:
    e = [f[i + 1] - f[i] for i in range(len(f) - 1)]
    tol = roundoff * max(abs(x) for x in f)
    spread = max(f) - min(f)
    three = len(f) == 3
    p_obs = observed_order(f[0], f[1], f[2], ratios[0], ratios[1]) if three else math.nan
    ratio_formal = math.nan
    if three and e[0] != 0.0:  # U32 / (r21^p U21) with the formal order, in f's unit
        u21 = abs(e[0]) / math.expm1(pf * math.log(ratios[0]))
        u32 = abs(e[1]) / math.expm1(pf * math.log(ratios[1]))
        ratio_formal = u32 / (ratios[0] ** pf * u21)

    def result(status: str, warning: str, order: float, fs: float, u: float | None = None) -> Estimate:
        if math.isnan(order):
            ext = f[0]
            u = fs * spread if u is None else u
        else:
            ext = f[0] - e[0] / math.expm1(order * math.log(ratios[0]))
            u = fs * abs(e[0]) / math.expm1(order * math.log(ratios[0]))
        return Estimate(
            status=status,
            warning=warning,
            values=f,
            sizes=h,
            ratios=ratios,
            formal_order=pf,
            observed_order=p_obs,
            order=order,
            safety_factor=fs,
            extrapolated=ext,
            uncertainty=u,
            gci=_relative(u, f[0]),
            approximate_error=_relative(e[0], f[0]),
            extrapolated_error=_relative(ext - f[0], ext),
            asymptotic_ratio=ratio_formal,
        )

    if all(abs(x) <= tol for x in e):
        return result("converged", "", math.nan, math.nan, max(abs(x) for x in e))
    if three and abs(e[0]) > tol and abs(e[1]) > tol and (e[0] > 0) != (e[1] > 0):
        return result(
            "oscillatory",
            f"oscillatory convergence (the differences f2 - f1 = {e[0]:.4g} and f3 - f2 = "
            f"{e[1]:.4g} change sign): no order; U = {SPREAD_FACTOR:g} x the spread {spread:.4g}",
            math.nan,
            SPREAD_FACTOR,
        )
    if three and (min(abs(e[0]), abs(e[1])) <= tol or not p_obs > 0):
        # one pair agrees to round-off and the other does not, or the differences grow
        return result(
            "irregular",
            f"the differences f2 - f1 = {e[0]:.4g} and f3 - f2 = {e[1]:.4g} give no positive "
            f"order: no order; U = {SPREAD_FACTOR:g} x the spread {spread:.4g}",
            math.nan,
            SPREAD_FACTOR,
        )
    if not systematic:
        seen = f" (observed {p_obs:.3g})" if three else ""
        return result(
            "not_systematic",
            f"the levels are not one refinement family, so no observed order is meaningful"
            f"{seen}: Fs = {FALLBACK_FACTOR:g} with the formal order {pf:g} on the finest pair",
            pf,
            FALLBACK_FACTOR,
        )
    if not three:
        return result(
            "two_levels",
            f"two levels only: no observed order; Fs = {FALLBACK_FACTOR:g} with the formal order {pf:g}",
            pf,
            FALLBACK_FACTOR,
        )
    lo, hi = ORDER_BAND[0] * pf, ORDER_BAND[1] * pf
    if lo <= p_obs <= hi:
        return result("asymptotic", "", p_obs, SAFETY_FACTOR)
    used = min(p_obs, pf)
    return result(
        "not_asymptotic",
        f"observed order {p_obs:.3g} outside the asymptotic band [{lo:g}, {hi:g}] around the "
        f"formal order {pf:g}: Fs = {FALLBACK_FACTOR:g} with order {used:.3g}",
        used,
        FALLBACK_FACTOR,
    )


def combine(first: Estimate, second: Estimate) -> Combined:
    """Combine two studies of one quantity that share their finest solution (e.g. the mesh
    study at the finest time step and the time study on the finest mesh).

    Raises
    ------
    ValueError
        The two finest values differ (they must be the same run).
    """
    if not math.isclose(first.fine, second.fine, rel_tol=1e-12, abs_tol=0.0):
        raise ValueError(
            f"the studies must share their finest solution, got {first.fine!r} and {second.fine!r}"
        )
    value = first.fine
    extrapolated = value + (first.extrapolated - value) + (second.extrapolated - value)
    u = first.uncertainty + second.uncertainty
    return Combined(value, extrapolated, u, _relative(u, value))
