"""Partitioned coupling: Picard iterations, accelerators, predictors, fluid mesh motion.

Each time step solves the interface fixed point ``x = H(x)`` (:func:`solve_step`) from a
predicted first iterate (:func:`predict`) with an accelerator built by name
(:func:`make_accelerator`, registry :data:`ACCELERATORS`) until a convergence criterion
built by name holds (:func:`make_criterion`, registry :data:`CONVERGENCE`).
"""

from .accelerators import ACCELERATORS, IQNILS, Accelerator, Aitken, ConstantRelaxation, make_accelerator
from .convergence import CONVERGENCE, QUANTITY_SETS, Criterion, make_criterion
from .options import CouplingOptions, coupling_options
from .picard import (
    MAX_ADMISSIBLE_HALVINGS,
    MAX_BACKTRACKS,
    CouplingDivergence,
    Evaluation,
    InadmissibleIterate,
    PicardResult,
    RejectedIterate,
    solve_step,
)
from .predictors import predict

__all__ = [
    "ACCELERATORS",
    "IQNILS",
    "Accelerator",
    "Aitken",
    "ConstantRelaxation",
    "make_accelerator",
    "CONVERGENCE",
    "QUANTITY_SETS",
    "Criterion",
    "make_criterion",
    "CouplingOptions",
    "coupling_options",
    "MAX_ADMISSIBLE_HALVINGS",
    "MAX_BACKTRACKS",
    "CouplingDivergence",
    "Evaluation",
    "InadmissibleIterate",
    "PicardResult",
    "RejectedIterate",
    "solve_step",
    "predict",
]
