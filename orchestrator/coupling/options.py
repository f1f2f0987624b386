"""Coupling settings: one frozen dataclass, and the one made from a scene."""

from __future__ import annotations

from dataclasses import dataclass

from orchestrator.problem.scene import Scene

from .accelerators import ACCELERATORS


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



def coupling_options(scene: Scene) -> CouplingOptions:
    """The coupling settings of a scene's ``[coupling]`` section."""
    c = scene.coupling
    return CouplingOptions(method=c.method, tolerance=c.tolerance,
                           absolute_tolerance=c.absolute_tolerance,
                           max_iterations=c.max_iterations, relaxation=c.relaxation)
