"""Partitioned coupling: Picard (fixed-point) iterations with acceleration.

Each time step solves the interface fixed point ``x = H(x)``, where ``x`` is the interface
displacement (m, flattened), ``H`` runs the fluid with the wall at ``x`` and then the solid
under the resulting traction, and returns the solid's interface displacement ``x~``.
The residual is ``r = x~ - x``.

Accelerations
-------------
- ``constant``: ``x <- x + omega r``.
- ``aitken``: the same with Aitken's dynamic factor
  ``omega_k = -omega_{k-1} (r_{k-1} . (r_k - r_{k-1})) / |r_k - r_{k-1}|^2``.
- ``iqn-ils``: interface quasi-Newton with an inverse Jacobian from least squares
  (Degroote et al. 2009): with ``V`` the residual differences and ``W`` the matching
  output differences, ``c = argmin |V c + r_k|`` and ``x <- x~_k + W c``. Columns of the
  last few time steps are reused; near-dependent columns are dropped by a QR filter
  (Haelterman et al. 2016, "QR1"). Reused columns describe the interface Jacobian of
  earlier states; when an estimate that used them makes the residual grow by more than
  ``reuse_reset_factor``, they are dropped and the step goes on with its own columns
  (measured: at 12 steps per cycle the columns of the loading phase sent the unloading
  steps' residual from 0.16 to 1.7 and on to divergence).

The iteration history (V, W of past steps) is plain arrays that a checkpoint can store.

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
from dataclasses import dataclass, field
from typing import Callable, Sequence

import numpy as np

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
class CouplingOptions:
    """Picard settings.

    Parameters
    ----------
    method : "constant", "aitken" or "iqn-ils".
    tolerance : convergence when |r| <= tolerance * |x~| (relative; 1).
    absolute_tolerance : or when |r| <= absolute_tolerance (m); 0 disables.
    max_iterations : iterations per time step before giving up.
    relaxation : the constant factor, Aitken's first factor, IQN-ILS's first step (1).
    reuse_steps : IQN-ILS: time steps whose columns are reused.
    filter_epsilon : IQN-ILS QR filter: drop column i when |R_ii| < eps |R|_2.
    divergence_factor : stop when the residual exceeds this multiple of the first one.
    predictor_order : 0 (previous step), 1 (linear) or 2 (quadratic) extrapolation.
    reuse_reset_factor : IQN-ILS: drop the reused columns when an estimate made with them
        multiplies the residual norm by more than this (> 0).
    inadmissible_strikes : stop the step (:class:`InadmissibleIterate`) when the
        accelerator's estimate is refused by ``admissible`` this many iterations in a row.
    """

    method: str = "iqn-ils"
    tolerance: float = 1e-4
    absolute_tolerance: float = 0.0
    max_iterations: int = 50
    relaxation: float = 0.5
    reuse_steps: int = 8
    filter_epsilon: float = 1e-10
    divergence_factor: float = 1e4
    predictor_order: int = 2
    reuse_reset_factor: float = 1.0
    inadmissible_strikes: int = 3

    def __post_init__(self):
        if self.method not in ACCELERATORS:
            raise ValueError(f"coupling method {self.method!r} is not one of {', '.join(ACCELERATORS)}")
        if not 0 < self.relaxation <= 1:
            raise ValueError(f"relaxation = {self.relaxation} must be in (0, 1]")
        if self.tolerance <= 0 and self.absolute_tolerance <= 0:
            raise ValueError("tolerance or absolute_tolerance must be > 0")
        if self.predictor_order not in (0, 1, 2):
            raise ValueError(f"predictor_order = {self.predictor_order} must be 0, 1 or 2")
        if not self.reuse_reset_factor > 0:
            raise ValueError(f"reuse_reset_factor = {self.reuse_reset_factor} must be > 0")
        if int(self.inadmissible_strikes) != self.inadmissible_strikes or self.inadmissible_strikes < 1:
            raise ValueError(f"inadmissible_strikes = {self.inadmissible_strikes} must be an "
                             "integer >= 1")


class ConstantRelaxation:
    """x <- x + omega r."""

    def __init__(self, options: CouplingOptions):
        self.omega0 = options.relaxation

    def begin_step(self) -> None:
        pass

    def next_iterate(self, x: np.ndarray, x_tilde: np.ndarray) -> np.ndarray:
        return x + self.omega0 * (x_tilde - x)

    def end_step(self) -> None:
        pass

    def state(self) -> dict[str, np.ndarray]:
        return {}

    def load_state(self, state: dict[str, np.ndarray]) -> None:
        pass


class Aitken(ConstantRelaxation):
    """Aitken's dynamic relaxation; the factor restarts from ``relaxation`` each step."""

    def begin_step(self) -> None:
        self.omega = self.omega0
        self.r_prev: np.ndarray | None = None

    def next_iterate(self, x, x_tilde):
        r = x_tilde - x
        if self.r_prev is not None:
            dr = r - self.r_prev
            denom = float(dr @ dr)
            if denom > 0:
                self.omega = -self.omega * float(self.r_prev @ dr) / denom
        self.r_prev = r
        return x + self.omega * r


class IQNILS:
    """Interface quasi-Newton, inverse Jacobian by least squares, with reuse and QR filter."""

    def __init__(self, options: CouplingOptions):
        self.options = options
        self.past: list[tuple[np.ndarray, np.ndarray]] = []  # (V, W) of finished steps

    def begin_step(self) -> None:
        self.v_cols: list[np.ndarray] = []
        self.w_cols: list[np.ndarray] = []
        self.r_prev: np.ndarray | None = None
        self.xt_prev: np.ndarray | None = None
        self.used_past = False  # whether the last estimate used reused columns

    def _columns(self) -> tuple[np.ndarray, np.ndarray] | None:
        """Newest-first V, W of this step and the reused steps, QR-filtered."""
        v = self.v_cols[::-1] + [c for V, _ in reversed(self.past) for c in V.T]
        w = self.w_cols[::-1] + [c for _, W in reversed(self.past) for c in W.T]
        if not v:
            return None
        V, W = np.column_stack(v), np.column_stack(w)
        while V.shape[1] > 0:
            _, R = np.linalg.qr(V)
            diag = np.abs(np.diag(R))
            bad = np.nonzero(diag < self.options.filter_epsilon * np.linalg.norm(R, 2))[0]
            if bad.size == 0:
                return V, W
            keep = np.ones(V.shape[1], bool)
            keep[bad[0]] = False  # drop one at a time: the QR changes when a column goes
            V, W = V[:, keep], W[:, keep]
        return None

    def next_iterate(self, x, x_tilde):
        r = x_tilde - x
        if self.r_prev is not None:
            growth = float(np.linalg.norm(r)) / max(float(np.linalg.norm(self.r_prev)), 1e-300)
            if self.used_past and growth > self.options.reuse_reset_factor:
                log.info("IQN-ILS: the reused columns of %d past steps made the residual grow "
                         "%.3gx: dropping them", len(self.past), growth)
                self.past = []
            self.v_cols.append(r - self.r_prev)
            self.w_cols.append(x_tilde - self.xt_prev)
        self.r_prev, self.xt_prev = r, x_tilde
        cols = self._columns()
        self.used_past = bool(self.past) and cols is not None
        if cols is None:
            return x + self.options.relaxation * r
        V, W = cols
        c, *_ = np.linalg.lstsq(V, -r, rcond=None)
        return x_tilde + W @ c

    def discard_reused(self) -> np.ndarray | None:
        """Re-make the last estimate without the reused columns (dropped for good).

        Returns the new estimate, or None if the last estimate used none.
        """
        if not self.used_past:
            return None
        log.info("IQN-ILS: the estimate made with the reused columns of %d past steps is "
                 "inadmissible: dropping them", len(self.past))
        self.past = []
        cols = self._columns()
        self.used_past = False
        x, x_tilde = self.xt_prev - self.r_prev, self.xt_prev
        if cols is None:
            return x + self.options.relaxation * self.r_prev
        V, W = cols
        c, *_ = np.linalg.lstsq(V, -self.r_prev, rcond=None)
        return x_tilde + W @ c

    def end_step(self) -> None:
        if self.v_cols and self.options.reuse_steps > 0:
            self.past.append((np.column_stack(self.v_cols), np.column_stack(self.w_cols)))
            self.past = self.past[-self.options.reuse_steps:]

    def state(self) -> dict[str, np.ndarray]:
        out = {}
        for i, (V, W) in enumerate(self.past):
            out[f"V{i}"], out[f"W{i}"] = V, W
        return out

    def load_state(self, state: dict[str, np.ndarray]) -> None:
        n = len([k for k in state if k.startswith("V")])
        self.past = [(np.asarray(state[f"V{i}"]), np.asarray(state[f"W{i}"])) for i in range(n)]


ACCELERATORS: dict[str, type] = {"constant": ConstantRelaxation, "aitken": Aitken,
                                 "iqn-ils": IQNILS}


def make_accelerator(options: CouplingOptions):
    """The accelerator object for ``options.method``."""
    return ACCELERATORS[options.method](options)


def predict(previous: Sequence[np.ndarray], order: int) -> np.ndarray:
    """Extrapolate the next step's interface displacement from the last accepted ones.

    ``previous`` is newest last; the order drops to what the history allows.
    """
    k = min(order, len(previous) - 1)
    if k <= 0:
        return previous[-1].copy()
    if k == 1:
        return 2.0 * previous[-1] - previous[-2]
    return 3.0 * previous[-1] - 3.0 * previous[-2] + previous[-3]


@dataclass
class PicardResult:
    """Outcome of one time step's fixed-point iteration."""

    x: np.ndarray
    iterations: int
    residuals: list[float] = field(default_factory=list)


def solve_step(operator: Callable[[np.ndarray], np.ndarray], x0: np.ndarray, accelerator,
               options: CouplingOptions,
               admissible: Callable[[np.ndarray], str | None] | None = None) -> PicardResult:
    """Iterate ``x = operator(x)`` from ``x0`` until the interface residual converges.

    Returns the converged solid output ``x~`` (the last operator value); the caller
    accepts the fluid and solid states of that last evaluation.

    Parameters
    ----------
    operator : x -> x~ (one fluid and one solid solve); may raise :class:`RejectedIterate`.
    x0 : the first iterate (the predictor).
    accelerator : from :func:`make_accelerator`.
    options : the settings.
    admissible : optional; ``admissible(x)`` returns None if ``x`` may be evaluated, or a
        short reason why not. Refused iterates are halved towards the last evaluated one
        and never reach ``operator`` (see the module docstring).

    Raises
    ------
    CouplingDivergence
        Non-finite values, growth past ``divergence_factor``, ``max_iterations`` reached,
        or an iterate still rejected by the operator after ``MAX_BACKTRACKS`` halvings.
    InadmissibleIterate
        ``x0`` is refused, or the estimate is refused ``inadmissible_strikes`` iterations
        in a row, or still after ``MAX_ADMISSIBLE_HALVINGS`` halvings.
    """
    accelerator.begin_step()
    x = np.array(x0, dtype=float)
    x_last: np.ndarray | None = None  # last iterate the operator accepted
    residuals: list[float] = []
    first_norm = None
    strikes = 0  # consecutive iterations whose estimate was refused by `admissible`
    for k in range(1, options.max_iterations + 1):
        halvings = 0
        refusals = 0  # halvings for admissibility (cheap: no operator run)
        while True:
            why = admissible(x) if admissible is not None else None
            if why is not None and halvings == refusals == 0 and x_last is not None:
                remade = getattr(accelerator, "discard_reused", lambda: None)()
                if remade is not None:
                    x = remade
                    why = admissible(x)
            if why is not None:
                strikes += halvings == 0
                if x_last is None:
                    raise InadmissibleIterate(f"the first iterate is inadmissible: {why}", why,
                                              x, residuals)
                if strikes >= options.inadmissible_strikes:
                    raise InadmissibleIterate(
                        f"the estimate was inadmissible in {strikes} iterations in a row "
                        f"(iteration {k}: {why})", why, x, residuals)
                if refusals == MAX_ADMISSIBLE_HALVINGS:
                    raise InadmissibleIterate(
                        f"iterate {k} is still inadmissible after {refusals} halvings ({why})",
                        why, x, residuals)
                refusals += 1
                log.info("coupling iterate %d inadmissible (%s): halving the step", k, why)
            else:
                if halvings == 0:
                    strikes = 0
                try:
                    x_tilde = operator(x)
                    break
                except RejectedIterate as exc:
                    if x_last is None or halvings - refusals == MAX_BACKTRACKS:
                        raise CouplingDivergence(f"iterate {k} rejected ({exc})", residuals) from exc
                    log.info("coupling iteration %d rejected (%s): halving the step", k, exc)
            halvings += 1
            x = x_last + 0.5 * (x - x_last)
        x_last = x
        r = x_tilde - x
        norm_r = float(np.linalg.norm(r))
        scale = float(np.linalg.norm(x_tilde))
        rel = norm_r / scale if scale > 0 else (0.0 if norm_r == 0 else np.inf)
        residuals.append(rel)
        first_norm = norm_r if first_norm is None else first_norm
        log.debug("coupling iteration %d: relative residual %.3e", k, rel)
        if not np.all(np.isfinite(x_tilde)):
            raise CouplingDivergence(f"non-finite interface displacement at iteration {k}",
                                     residuals)
        if rel <= options.tolerance or norm_r <= options.absolute_tolerance:
            accelerator.end_step()
            return PicardResult(x_tilde, k, residuals)
        # A diverging iterate grows with its residual, so the absolute norm tells.
        if norm_r > options.divergence_factor * first_norm:
            raise CouplingDivergence(f"residual norm grew {norm_r / first_norm:.3g}x in {k} "
                                     "iterations", residuals)
        x = accelerator.next_iterate(x, x_tilde)
    raise CouplingDivergence(f"no convergence to {options.tolerance:g} in "
                             f"{options.max_iterations} iterations", residuals)
