"""Convergence criteria of a time step's coupling iterations, built by name.

An iteration measures each exchanged quantity by its change: the interface quantity ``x``
(the one the accelerator works on) by ``r = x~ - x``, and each further quantity an
operator reports (the fluid's interface pressure, say; see
:class:`orchestrator.coupling.Evaluation`) by its change since the previous evaluation of
the step, ``q_k - q_{k-1}``. A quantity has no measure before its second evaluation.

Criteria (registry :data:`CONVERGENCE`, built by :func:`make_criterion`):

- ``relative``: ``|r_q|_2 <= tolerance |q_new|_2`` for every measured quantity (as
  preCICE's ``relative-convergence-measure``); for ``x`` the caller may give a size floor
  (:func:`orchestrator.coupling.solve_step`'s ``size_floor``): ``|r_x|_2 <= tolerance
  max(|x~|_2, floor)``. A coupled run's floor (``coupling.relative_to = "peak"``) is the
  largest ``|x~|`` of its accepted steps: where the load passes through zero the
  interface displacement does too, and a test relative to it alone asks for an absolute
  accuracy far below what the rest of the run is solved to (measured below);
- ``absolute``: ``|r_x|_2 <= absolute_tolerance`` on the interface quantity (its unit);
- ``relative-or-absolute``: either of them.

Which quantities ``relative`` reads (:data:`QUANTITY_SETS`): ``interface`` (``x`` only) or
``all`` (``x`` and every reported quantity). The absolute test reads ``x`` only, since
the reported quantities have other units.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import TYPE_CHECKING, Protocol

import numpy as np

if TYPE_CHECKING:
    from .options import CouplingOptions

#: Name of the interface quantity (the accelerated one) among the measures.
INTERFACE = "x"


@dataclass(frozen=True)
class Measure:
    """One quantity's change in one iteration.

    Parameters
    ----------
    change : float
        ``|q_new - q_old|_2`` (the quantity's unit).
    size : float
        ``|q_new|_2`` (the quantity's unit).
    """

    change: float
    size: float

    @property
    def relative(self) -> float:
        """change / size (1); 0 for no change, inf for a change of a zero quantity."""
        if self.size > 0:
            return self.change / self.size
        return 0.0 if self.change == 0 else float(np.inf)


def measure(new: np.ndarray, old: np.ndarray, size_floor: float = 0.0) -> Measure:
    """The :class:`Measure` of a quantity that went from ``old`` to ``new``; its size is
    ``max(|new|, size_floor)`` (a scale below which the relative test does not tighten)."""
    size = max(float(np.linalg.norm(new)), size_floor)
    return Measure(float(np.linalg.norm(np.asarray(new) - np.asarray(old))), size)


class Criterion(Protocol):
    """What :func:`orchestrator.coupling.solve_step` needs of a convergence criterion."""

    def satisfied(self, measures: Mapping[str, Measure], reported: frozenset[str]) -> bool:
        """Whether the iteration converged; ``reported`` names every quantity the operator
        returns (a reported quantity without a measure yet is not converged)."""
        ...

    def describe(self) -> str:
        """A short text for messages, e.g. ``"relative 1e-05 on x, pressure"``."""
        ...


@dataclass(frozen=True)
class NormBelow:
    """``|r_q| <= tolerance |q|`` (``relative``) or ``|r_q| <= tolerance`` for ``x`` and,
    with ``every_quantity``, for each reported quantity too."""

    tolerance: float
    relative: bool = True
    every_quantity: bool = False

    def satisfied(self, measures, reported):
        names = {INTERFACE} | (set(reported) if self.every_quantity else set())
        key = (lambda m: m.relative) if self.relative else (lambda m: m.change)
        return all(n in measures and key(measures[n]) <= self.tolerance for n in names)

    def describe(self):
        kind = "relative" if self.relative else "absolute"
        return f"{kind} {self.tolerance:g} on {'all quantities' if self.every_quantity else 'x'}"


@dataclass(frozen=True)
class AnyOf:
    """Converged when one of ``criteria`` is."""

    criteria: tuple

    def satisfied(self, measures, reported):
        return any(c.satisfied(measures, reported) for c in self.criteria)

    def describe(self):
        return " or ".join(c.describe() for c in self.criteria)


def _relative(o: CouplingOptions) -> Criterion:
    return NormBelow(o.tolerance, every_quantity=o.converge_on == "all")


def _absolute(o: CouplingOptions) -> Criterion:
    return NormBelow(o.absolute_tolerance, relative=False)


def _either(o: CouplingOptions) -> Criterion:
    return AnyOf((_relative(o), _absolute(o)))


#: Criterion builders by name (the scene key ``coupling.convergence``).
CONVERGENCE: dict[str, Callable[[CouplingOptions], Criterion]] = {
    "relative": _relative,
    "absolute": _absolute,
    "relative-or-absolute": _either,
}

#: Quantities the relative test reads (the scene key ``coupling.converge_on``).
QUANTITY_SETS: dict[str, str] = {
    "interface": "the interface quantity x (the accelerated one) only",
    "all": "x and every quantity the operator reports (e.g. the fluid's pressure)",
}


def make_criterion(options: CouplingOptions) -> Criterion:
    """The criterion named by ``options.convergence``."""
    return CONVERGENCE[options.convergence](options)
