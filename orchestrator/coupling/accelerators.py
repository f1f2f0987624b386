"""Accelerators of the interface fixed point ``x = H(x)``: one class per method, built by name.

Every accelerator has the :class:`Accelerator` shape: ``begin_step()``,
``next_iterate(x, x_tilde)``, ``end_step()`` and ``state()``/``load_state()`` for checkpoints.
The residual is ``r = x~ - x``.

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
"""

from __future__ import annotations

import logging
from typing import TYPE_CHECKING, Protocol

import numpy as np

if TYPE_CHECKING:
    from .options import CouplingOptions

log = logging.getLogger(__name__)


class Accelerator(Protocol):
    """What :func:`orchestrator.coupling.solve_step` needs of an accelerator."""

    def begin_step(self) -> None: ...

    def next_iterate(self, x: np.ndarray, x_tilde: np.ndarray) -> np.ndarray: ...

    def end_step(self) -> None: ...

    def state(self) -> dict[str, np.ndarray]: ...

    def load_state(self, state: dict[str, np.ndarray]) -> None: ...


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


def make_accelerator(options: CouplingOptions) -> Accelerator:
    """The accelerator object for ``options.method``."""
    return ACCELERATORS[options.method](options)

