"""Picard (fixed-point) iterations of one time step, with acceleration and safeguards.

Each time step solves the interface fixed point ``x = H(x)``, where ``x`` is the interface
displacement (m, flattened), ``H`` runs the fluid with the wall at ``x`` and then the solid
under the resulting traction, and returns the solid's interface displacement ``x~``.
The residual is ``r = x~ - x``; the accelerators
(:mod:`orchestrator.coupling.accelerators`) propose the next ``x``. The step has converged
when the criterion named by ``options.convergence``
(:mod:`orchestrator.coupling.convergence`) holds; an operator may return an
:class:`Evaluation`, ``x~`` with further exchanged quantities (the fluid's pressure, say)
that the criterion measures too.

Safeguards
----------
- An iterate the operator cannot evaluate (:class:`RejectedIterate`: inverted fluid
  cells, a crashed solver) is halved towards the last evaluated iterate.
- An optional ``admissible(x)`` check runs before the operator: an iterate it refuses
  (cavity side walls at the closure limit, say) is never evaluated. An IQN-ILS estimate
  made with reused columns is first re-made without them (measured: at omega*mu = 1000 pi
  Pa the columns of step 1 put step 2's estimate 200 times past the symmetry plane);
  otherwise the iterate is halved towards the last evaluated one, which was admissible,
  until it is admissible. When the accelerator's own estimate
  of the fixed point is refused ``inadmissible_strikes`` iterations in a row, the fixed
  point itself is taken to lie outside the admissible set and :class:`InadmissibleIterate`
  stops the step (an overshoot of a poor quasi-Newton estimate is refused once or twice,
  then the new secant information brings the estimate back).
"""

from __future__ import annotations

import logging
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np

from .accelerators import Accelerator
from .convergence import INTERFACE, Measure, make_criterion, measure
from .options import CouplingOptions

log = logging.getLogger(__name__)


class RejectedIterate(RuntimeError):
    """Raised by an operator whose input cannot be evaluated (e.g. it inverts fluid cells);
    the iteration then backtracks halfway towards the last evaluated iterate."""


#: Halvings of a rejected step before the time step is given up.
MAX_BACKTRACKS = 6
#: Halvings of an inadmissible iterate (no operator run: cheap) before the step is given up;
#: 2^-40 of the step is below round-off of any interface displacement.
MAX_ADMISSIBLE_HALVINGS = 40


class CouplingDivergence(RuntimeError):
    """The Picard iteration diverged or did not converge; carries the residual history."""

    def __init__(self, message: str, residuals: Sequence[float]):
        history = ", ".join(f"{r:.3e}" for r in residuals)
        super().__init__(f"{message}; relative residuals per iteration: [{history}]")
        self.residuals = list(residuals)


class InadmissibleIterate(RuntimeError):
    """The iteration's estimate of the fixed point stays outside the admissible set.

    Attributes
    ----------
    reason : str
        What ``admissible`` said about the last refused iterate.
    x : ndarray
        That iterate.
    residuals : list of float
        Relative residuals of the iterations evaluated in the step.
    """

    def __init__(self, message: str, reason: str, x: np.ndarray, residuals: Sequence[float]):
        super().__init__(message)
        self.reason, self.x, self.residuals = reason, np.asarray(x), list(residuals)


@dataclass(frozen=True)
class Evaluation:
    """What an operator may return instead of the bare ``x~``: it and further exchanged
    quantities by name (e.g. ``{"pressure": p}``, any unit), which a convergence criterion
    measures by their change between iterations (:mod:`orchestrator.coupling.convergence`)."""

    x: np.ndarray
    quantities: Mapping[str, np.ndarray] = field(default_factory=dict)


Operator = Callable[[np.ndarray], np.ndarray | Evaluation]


@dataclass
class PicardResult:
    """Outcome of one time step's fixed-point iteration.

    ``residuals`` are the relative interface residuals ``|x~ - x| / max(|x~|, size_floor)``
    per iteration;
    ``quantities`` the last evaluation's reported quantities (empty for a bare operator).
    """

    x: np.ndarray
    iterations: int
    residuals: list[float] = field(default_factory=list)
    quantities: dict[str, np.ndarray] = field(default_factory=dict)


def solve_step(
    operator: Operator,
    x0: np.ndarray,
    accelerator: Accelerator,
    options: CouplingOptions,
    admissible: Callable[[np.ndarray], str | None] | None = None,
    size_floor: float = 0.0,
) -> PicardResult:
    """Iterate ``x = operator(x)`` from ``x0`` until the interface residual converges.

    Returns the converged solid output ``x~`` (the last operator value); the caller
    accepts the fluid and solid states of that last evaluation.

    Parameters
    ----------
    operator : x -> x~ (one fluid and one solid solve), or x -> :class:`Evaluation` to
        report further quantities to the convergence test; may raise :class:`RejectedIterate`.
    x0 : the first iterate (the predictor).
    accelerator : from :func:`make_accelerator`.
    options : the settings.
    admissible : optional; ``admissible(x)`` returns None if ``x`` may be evaluated, or a
        short reason why not. Refused iterates are halved towards the last evaluated one
        and never reach ``operator`` (see the module docstring).
    size_floor : the relative test's smallest size of ``x~`` (its unit, >= 0): the step has
        converged when ``|x~ - x| <= tolerance max(|x~|, size_floor)``; 0 (default): relative
        to ``|x~|`` alone. The residuals reported are relative to the same size.

    Raises
    ------
    CouplingDivergence
        Non-finite values, growth past ``divergence_factor``, ``max_iterations`` reached,
        or an iterate still rejected by the operator after ``MAX_BACKTRACKS`` halvings.
    InadmissibleIterate
        ``x0`` is refused, or the estimate is refused ``inadmissible_strikes`` iterations
        in a row, or still after ``MAX_ADMISSIBLE_HALVINGS`` halvings.
    """
    criterion = make_criterion(options)
    accelerator.begin_step()
    x = np.array(x0, dtype=float)
    reported: dict[str, np.ndarray] = {}  # the last evaluation's further quantities
    x_last: np.ndarray | None = None  # last iterate the operator accepted
    residuals: list[float] = []
    first_norm = None
    strikes = 0  # consecutive iterations whose estimate was refused by `admissible`
    for k in range(1, options.max_iterations + 1):
        halvings = 0
        refusals = 0  # halvings for admissibility (cheap: no operator run)
        while True:
            why = admissible(x) if admissible is not None else None
            discard: Callable[[], np.ndarray | None] | None = getattr(accelerator, "discard_reused", None)
            if why is not None and halvings == refusals == 0 and x_last is not None and discard:
                remade = discard()
                if remade is not None and admissible is not None:
                    x = remade
                    why = admissible(x)
            if why is not None:
                strikes += halvings == 0
                if x_last is None:
                    raise InadmissibleIterate(f"the first iterate is inadmissible: {why}", why, x, residuals)
                if strikes >= options.inadmissible_strikes:
                    raise InadmissibleIterate(
                        f"the estimate was inadmissible in {strikes} iterations in a row "
                        f"(iteration {k}: {why})",
                        why,
                        x,
                        residuals,
                    )
                if refusals == MAX_ADMISSIBLE_HALVINGS:
                    raise InadmissibleIterate(
                        f"iterate {k} is still inadmissible after {refusals} halvings ({why})",
                        why,
                        x,
                        residuals,
                    )
                refusals += 1
                log.info("coupling iterate %d inadmissible (%s): halving the step", k, why)
            else:
                if halvings == 0:
                    strikes = 0
                try:
                    out = operator(x)
                    break
                except RejectedIterate as exc:
                    if x_last is None or halvings - refusals == MAX_BACKTRACKS:
                        raise CouplingDivergence(f"iterate {k} rejected ({exc})", residuals) from exc
                    log.info("coupling iteration %d rejected (%s): halving the step", k, exc)
            halvings += 1
            x = x_last + 0.5 * (x - x_last)
        x_last = x
        x_tilde, quantities = (out.x, dict(out.quantities)) if isinstance(out, Evaluation) else (out, {})
        measures: dict[str, Measure] = {INTERFACE: measure(x_tilde, x, size_floor)}
        measures.update({q: measure(v, reported[q]) for q, v in quantities.items() if q in reported})
        reported = quantities
        norm_r, rel = measures[INTERFACE].change, measures[INTERFACE].relative
        residuals.append(rel)
        first_norm = norm_r if first_norm is None else first_norm
        log.debug("coupling iteration %d: relative residual %.3e", k, rel)
        if not all(np.all(np.isfinite(v)) for v in (x_tilde, *quantities.values())):
            raise CouplingDivergence(f"non-finite interface values at iteration {k}", residuals)
        if criterion.satisfied(measures, frozenset(quantities)):
            accelerator.end_step(x, x_tilde)
            return PicardResult(x_tilde, k, residuals, quantities)
        # A diverging iterate grows with its residual, so the absolute norm tells.
        if norm_r > options.divergence_factor * first_norm:
            raise CouplingDivergence(
                f"residual norm grew {norm_r / first_norm:.3g}x in {k} iterations", residuals
            )
        x = accelerator.next_iterate(x, x_tilde)
    raise CouplingDivergence(
        f"no convergence ({criterion.describe()}) in {options.max_iterations} iterations", residuals
    )
