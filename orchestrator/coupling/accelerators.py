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
  last ``reuse_steps`` time steps are reused, newest first; a column that adds no new
  direction is dropped by the QR2 filter (:func:`qr2_filter`: judged by its own norm, so
  the small secant columns near convergence are kept; measured on preCICE's elastic tube,
  a threshold relative to the whole matrix dropped them and the run failed in window 8),
  at most ``max_columns`` of them. Reused columns describe the interface Jacobian of
  earlier states; when an estimate made with them makes the residual grow by more than
  ``reuse_reset_factor`` and they predict the newest secant pair (its output change from
  its residual change) worse than the step's own columns alone -- worse than no
  information in the directions the step has not seen -- they are dropped. Measured: at
  12 steps per cycle the columns of the loading phase sent the unloading steps' residual
  from 0.16 to 1.7 and on to divergence (QR1 filter); on the elastic tube dropping them
  on any growth threw away good history (QR1: failure in window 20; QR2 with factor 1
  and this test: divergence in window 53); factor 10 never drops them there. On a
  switch of Jacobian (tests/test_extremes.py) factor 1 drops the stale columns (14
  iterations for the first new step, as a fresh start), factor 10 keeps them (16).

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

    def end_step(self, x: np.ndarray, x_tilde: np.ndarray) -> None:
        """The step converged at ``x`` with output ``x_tilde`` (not passed to next_iterate)."""
        ...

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

    def end_step(self, x: np.ndarray, x_tilde: np.ndarray) -> None:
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


def qr2_filter(V: np.ndarray, limit: float, max_columns: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Keep the columns of ``V`` (newest first) that add a direction to the newer ones.

    Column ``j`` is orthogonalised against the kept newer columns (Gram-Schmidt, twice, for
    round-off); it is dropped when what is left is below ``limit`` times its own norm
    (preCICE's "QR2" filter: a small new secant column is judged by its own size, not by
    the matrix's). At most ``max_columns`` columns, and never more than ``V`` has rows.

    Returns
    -------
    keep : int array
        Indices of the kept columns, in order.
    Q, R : ndarray
        ``V[:, keep] = Q R``, ``Q`` with orthonormal columns, ``R`` upper triangular.
    """
    n, m_all = V.shape
    cap = min(max_columns, n, m_all)
    Q = np.zeros((n, cap))
    R = np.zeros((cap, cap))
    keep: list[int] = []
    for j in range(m_all):
        m = len(keep)
        if m == cap:
            break
        v = V[:, j]
        size = float(np.linalg.norm(v))
        if size == 0.0:
            continue
        h = Q[:, :m].T @ v
        w = v - Q[:, :m] @ h
        h2 = Q[:, :m].T @ w
        w -= Q[:, :m] @ h2
        rest = float(np.linalg.norm(w))
        if rest < limit * size:
            continue
        Q[:, m] = w / rest
        R[:m, m] = h + h2
        R[m, m] = rest
        keep.append(j)
    m = len(keep)
    return np.asarray(keep, dtype=int), Q[:, :m], R[:m, :m]


def _least_squares_step(
    V: np.ndarray, W: np.ndarray, r: np.ndarray, options: CouplingOptions
) -> np.ndarray | None:
    """``W c`` with ``c = argmin |V c + r|`` over the QR2-filtered columns; None if none."""
    keep, Q, R = qr2_filter(V, options.filter_limit, options.max_columns)
    if keep.size == 0:
        return None
    c = np.linalg.solve(R, -(Q.T @ r)) if keep.size > 1 else -(Q.T @ r) / R[0, 0]
    return W[:, keep] @ c


class IQNILS:
    """Interface quasi-Newton, inverse Jacobian by least squares, with reuse and QR2 filter."""

    def __init__(self, options: CouplingOptions):
        self.options = options
        self.past: list[tuple[np.ndarray, np.ndarray]] = []  # (V, W) of finished steps

    def begin_step(self) -> None:
        self.v_cols: list[np.ndarray] = []
        self.w_cols: list[np.ndarray] = []
        self.r_prev: np.ndarray | None = None
        self.xt_prev: np.ndarray | None = None
        self.used_past = False  # whether the last estimate used reused columns

    def _stack(self, reused: bool) -> tuple[np.ndarray, np.ndarray] | None:
        """Newest-first V, W of this step (and with ``reused``, of the reused steps)."""
        past = reversed(self.past) if reused else ()
        pairs = [(V.T, W.T) for V, W in past]
        v = self.v_cols[::-1] + [c for Vt, _ in pairs for c in Vt]
        w = self.w_cols[::-1] + [c for _, Wt in pairs for c in Wt]
        if not v:
            return None
        return np.column_stack(v), np.column_stack(w)

    def _correction(self, r: np.ndarray, reused: bool) -> np.ndarray | None:
        cols = self._stack(reused)
        return None if cols is None else _least_squares_step(*cols, r, self.options)

    def _reused_columns_hurt(self, v: np.ndarray, w: np.ndarray) -> bool:
        """Whether the reused columns predict the newest secant pair (residual change ``v``,
        output change ``w``) worse than this step's own columns alone."""

        def error(reused: bool) -> float:
            dw = self._correction(-v, reused)
            return float(np.linalg.norm(w - (0.0 if dw is None else dw)))

        return error(True) > error(False)

    def next_iterate(self, x, x_tilde):
        r = x_tilde - x
        if self.r_prev is not None:
            v, w = r - self.r_prev, x_tilde - self.xt_prev
            growth = float(np.linalg.norm(r)) / max(float(np.linalg.norm(self.r_prev)), 1e-300)
            if (
                self.used_past
                and growth > self.options.reuse_reset_factor
                and self._reused_columns_hurt(v, w)
            ):
                log.info(
                    "IQN-ILS: the reused columns of %d past steps made the residual grow "
                    "%.3gx and predict worse than the step's own: dropping them",
                    len(self.past),
                    growth,
                )
                self.past = []
            self.v_cols.append(v)
            self.w_cols.append(w)
        self.r_prev, self.xt_prev = r, x_tilde
        return self._estimate()

    def _estimate(self) -> np.ndarray:
        """The next iterate from the last residual and every usable column."""
        assert self.r_prev is not None and self.xt_prev is not None, "no iterate evaluated yet"
        dx = self._correction(self.r_prev, reused=True)
        self.used_past = bool(self.past) and dx is not None
        if dx is None:
            return self.xt_prev - self.r_prev + self.options.relaxation * self.r_prev
        return self.xt_prev + dx

    def discard_reused(self) -> np.ndarray | None:
        """Re-make the last estimate without the reused columns (dropped for good).

        Returns the new estimate, or None if the last estimate used none.
        """
        if not self.used_past:
            return None
        log.info(
            "IQN-ILS: the estimate made with the reused columns of %d past steps is "
            "inadmissible: dropping them",
            len(self.past),
        )
        self.past = []
        return self._estimate()

    def end_step(self, x: np.ndarray, x_tilde: np.ndarray) -> None:
        """Keep the step's columns, the converged iteration's secant pair included (the
        closest to the solution), for the next ``reuse_steps`` steps."""
        if self.r_prev is not None:
            self.v_cols.append((x_tilde - x) - self.r_prev)
            self.w_cols.append(x_tilde - self.xt_prev)
        if self.v_cols and self.options.reuse_steps > 0:
            self.past.append((np.column_stack(self.v_cols), np.column_stack(self.w_cols)))
            self.past = self.past[-self.options.reuse_steps :]

    def state(self) -> dict[str, np.ndarray]:
        out = {}
        for i, (V, W) in enumerate(self.past):
            out[f"V{i}"], out[f"W{i}"] = V, W
        return out

    def load_state(self, state: dict[str, np.ndarray]) -> None:
        n = len([k for k in state if k.startswith("V")])
        self.past = [(np.asarray(state[f"V{i}"]), np.asarray(state[f"W{i}"])) for i in range(n)]


ACCELERATORS: dict[str, type] = {"constant": ConstantRelaxation, "aitken": Aitken, "iqn-ils": IQNILS}


def make_accelerator(options: CouplingOptions) -> Accelerator:
    """The accelerator object for ``options.method``."""
    return ACCELERATORS[options.method](options)
