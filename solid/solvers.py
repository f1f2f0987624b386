"""Newton solvers: quasi-static with load increments, implicit dynamics.

Dirichlet conditions are applied by elimination: the unknowns are the free
dofs; a prescribed increment ``dD`` enters the right-hand side through the
coupling block, ``K_ff du_f = -(r_f + K_fD dD)``.

Follower pressure has a load stiffness that is unsymmetric in general (it is
symmetric only for closed surfaces or pressure-free edges). Option
``follower_stiffness``:

* ``"symmetric"`` (default): add ``(K_p + K_p^T)/2``; keeps the symmetric
  indefinite solver (PARDISO mtype -2); Newton then converges linearly at a
  rate set by the skew part, which is small when the pressure is small
  compared with the stiffness (the FSI case);
* ``"full"``: add ``K_p``; unsymmetric pattern and solver (PARDISO mtype 11);
  quadratic convergence;
* ``"none"``: ignore it (converges while p << stiffness).
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Literal

import numpy as np
import scipy.sparse as sp

from .linalg import DofPattern, LinearSolver
from .loads import Loads
from .model import SolidModel
from .state import SolidState

__all__ = ["NewtonOptions", "DynamicOptions", "SolveInfo", "StaticSolver", "DynamicSolver"]

log = logging.getLogger(__name__)

LoadCombo = list[tuple[float, Loads]]


@dataclass(frozen=True)
class NewtonOptions:
    """Newton, line-search, increment and linear-solver settings.

    Parameters
    ----------
    rtol, atol : float
        Converged when ``||r_free|| <= rtol * scale + atol`` (N), ``scale`` the
        larger of ``||f_int||`` and ``||f_ext||``.
    utol : float
        ... or when the last Newton correction ``||du|| <= utol * ||u||`` (the
        residual of nearly incompressible regions has a round-off floor).
    max_iterations : int
        Newton iterations per increment before the increment is cut.
    line_search : bool
        Backtracking on ``||r_free||`` (halving, Armijo factor 1e-4).
    max_backtracks : int
    modified : bool
        Modified Newton: keep the factorized tangent (also across increments,
        time steps and coupling iterations) while the residual contracts by at
        least ``refactor_ratio`` per iteration; refactor otherwise.
    refactor_ratio : float
    increments : int
        Initial number of load increments per solve/step.
    max_cuts : int
        Static: total number of increment halvings allowed per solve; dynamic:
        depth of recursive time-step halving.
    follower_stiffness : {"symmetric", "full", "none"}
    linear_solver : {"auto", "pardiso", "scipy"}
    raise_on_failure : bool
        Raise :class:`RuntimeError` instead of returning ``info.converged = False``.
    """

    rtol: float = 1e-8
    atol: float = 1e-12
    utol: float = 1e-10
    max_iterations: int = 25
    line_search: bool = True
    max_backtracks: int = 8
    modified: bool = False
    refactor_ratio: float = 0.3
    increments: int = 1
    max_cuts: int = 10
    follower_stiffness: Literal["symmetric", "full", "none"] = "symmetric"
    linear_solver: Literal["auto", "pardiso", "scipy"] = "auto"
    raise_on_failure: bool = False

    def __post_init__(self) -> None:
        checks = [
            ("rtol", self.rtol, self.rtol > 0, "rtol > 0"),
            ("atol", self.atol, self.atol >= 0, "atol >= 0"),
            ("utol", self.utol, self.utol >= 0, "utol >= 0"),
            ("max_iterations", self.max_iterations, self.max_iterations >= 1, ">= 1"),
            ("max_backtracks", self.max_backtracks, self.max_backtracks >= 0, ">= 0"),
            ("refactor_ratio", self.refactor_ratio, 0 < self.refactor_ratio < 1, "0 < ratio < 1"),
            ("increments", self.increments, self.increments >= 1, ">= 1"),
            ("max_cuts", self.max_cuts, self.max_cuts >= 0, ">= 0"),
            (
                "follower_stiffness",
                self.follower_stiffness,
                self.follower_stiffness in ("symmetric", "full", "none"),
                "'symmetric', 'full', 'none'",
            ),
            (
                "linear_solver",
                self.linear_solver,
                self.linear_solver in ("auto", "pardiso", "scipy"),
                "'auto', 'pardiso', 'scipy'",
            ),
        ]
        for name, value, ok, valid in checks:
            if not ok:
                raise ValueError(f"NewtonOptions.{name} = {value!r} is invalid; valid: {valid}")


@dataclass(frozen=True)
class DynamicOptions:
    """Time integration: generalized-alpha (Chung-Hulbert) with spectral radius ``rho_inf`` in [0, 1].

    ``method="newmark"`` is the average-acceleration Newmark rule (beta=1/4,
    gamma=1/2, no numerical damping), independent of ``rho_inf``.
    """

    method: Literal["newmark", "generalized_alpha"] = "newmark"
    rho_inf: float = 1.0

    def __post_init__(self) -> None:
        if self.method not in ("newmark", "generalized_alpha"):
            raise ValueError(
                f"DynamicOptions.method = {self.method!r}; valid: 'newmark', 'generalized_alpha'"
            )
        if not 0.0 <= self.rho_inf <= 1.0:
            raise ValueError(f"DynamicOptions.rho_inf = {self.rho_inf!r}; valid: 0 <= rho_inf <= 1")

    def coefficients(self) -> tuple[float, float, float, float]:
        """(alpha_m, alpha_f, beta, gamma)."""
        if self.method == "newmark":
            return 0.0, 0.0, 0.25, 0.5
        r = self.rho_inf
        am, af = (2 * r - 1) / (r + 1), r / (r + 1)
        return am, af, 0.25 * (1 - am + af) ** 2, 0.5 - am + af


@dataclass
class SolveInfo:
    """What a solve or a time step did. Times in s."""

    converged: bool = True
    load_factor: float = 0.0  #: fraction of the increment reached (1 when converged)
    increments: int = 0
    cuts: int = 0
    iterations: list[int] = field(default_factory=list)  #: Newton iterations per increment
    residuals: list[list[float]] = field(default_factory=list)  #: ||r_free|| history per increment, N
    n_factorizations: int = 0
    n_assemblies: int = 0  #: kernel calls (with or without tangent), incl. line-search trials
    t_assembly: float = 0.0
    t_factorization: float = 0.0
    t_solve: float = 0.0
    t_total: float = 0.0
    message: str = ""

    @property
    def total_iterations(self) -> int:
        return int(sum(self.iterations))


@dataclass
class _Sys:
    r: np.ndarray
    ff: np.ndarray | None
    fd: np.ndarray | None
    valid: bool
    scale: float


def _combo(c0: LoadCombo, c1: LoadCombo, s: float) -> LoadCombo:
    """Linear interpolation ``(1-s) c0 + s c1`` of two load combinations."""
    out = [((1 - s) * w, L) for w, L in c0 if (1 - s) * w != 0]
    out += [(s * w, L) for w, L in c1 if s * w != 0]
    return out


def _as_combo(loads: Loads | None) -> LoadCombo:
    return [] if loads is None else [(1.0, loads)]


class _Engine:
    """Shared machinery: pattern, linear solver, assembly, Newton iteration."""

    def __init__(self, model: SolidModel, fixed_dofs: np.ndarray, options: NewtonOptions) -> None:
        self.model = model
        self.options = options
        fixed_dofs = np.asarray(fixed_dofs)
        self.pattern = DofPattern(
            model.edofs,
            model.ndof,
            fixed_dofs,
            symmetric=options.follower_stiffness != "full",
            inactive=np.setdiff1d(model.constrained_dofs, fixed_dofs),
        )
        self.lin = LinearSolver(symmetric=self.pattern.symmetric, backend=options.linear_solver)
        self._factor_tag: object = None  # identifies what the stored factor belongs to
        self._fd_matrix: sp.csr_matrix | None = None
        # the last kernel call's (u, f_int, valid): a coupled run's next solve starts where the
        # last one ended, under other loads, and needs the same internal forces first
        self._last_forces: tuple[np.ndarray, np.ndarray, bool] | None = None

    @property
    def fixed(self) -> np.ndarray:
        return self.pattern.fixed

    @property
    def free(self) -> np.ndarray:
        return self.pattern.free

    def assemble(
        self, u_eval: np.ndarray, combo: LoadCombo, tangent: bool, info: SolveInfo, k_coef: float = 1.0
    ) -> tuple[np.ndarray, np.ndarray | None, np.ndarray | None, bool, float]:
        """``f_int - f_ext`` at ``u_eval`` and ``k_coef * (K_int + K_load)`` block data."""
        t0 = time.perf_counter()
        m = self.model
        last = self._last_forces
        if not tangent and last is not None and np.array_equal(last[0], u_eval):
            f_int, valid, Ke = last[1], last[2], None
        else:
            res = m.kernel(u_eval, tangent)
            f_int, valid, Ke = res.f_int, res.valid, res.Ke
            self._last_forces = (u_eval.copy(), f_int, valid)
            info.n_assemblies += 1
        x = m.points + u_eval.reshape(-1, 3)
        f_ext = np.zeros(m.ndof)
        blocks = []
        for w, L in combo:
            f, b = L.external_force(m.ndof, x, tangent and self.options.follower_stiffness != "none")
            f_ext += w * f
            blocks += [(fs, w * K) for fs, K in b]
        ff = fd = None
        if tangent and valid:
            ff, fd = self.pattern.element_scatter(Ke)
            for fs, K in blocks:
                if self.pattern.symmetric:
                    K = 0.5 * (K + K.transpose(0, 2, 1))
                dff, dfd = self.pattern.cached_scatter(fs, fs.dofs)(K)
                ff += dff
                fd += dfd
            if k_coef != 1.0:
                ff *= k_coef
                fd *= k_coef
        info.t_assembly += time.perf_counter() - t0
        scale = max(float(np.linalg.norm(f_int)), float(np.linalg.norm(f_ext)))
        return f_int - f_ext, ff, fd, valid, scale

    def _factorize(self, s: _Sys, tag: object, info: SolveInfo) -> None:
        t0, n0 = self.lin.t_factor, self.lin.n_factor
        self.lin.factorize(self.pattern.ff.matrix(s.ff))
        self._fd_matrix = self.pattern.fd.matrix(s.fd)
        self._factor_tag = tag
        info.t_factorization += self.lin.t_factor - t0
        info.n_factorizations += self.lin.n_factor - n0

    def newton(
        self,
        u0: np.ndarray,
        uD: np.ndarray,
        system: Callable[[np.ndarray, bool], _Sys],
        info: SolveInfo,
        tag: object,
    ) -> tuple[bool, np.ndarray]:
        """Newton iteration from ``u0`` (flat) to equilibrium with ``u[fixed] = uD``.

        ``tag`` identifies the tangent's meaning (e.g. the time step); a stored
        factorization is only reused by modified Newton under the same tag.
        """
        o = self.options
        fixed, free = self.fixed, self.free
        u = u0.copy()
        modified = o.modified
        reuse = modified and self.lin.factorized and self._factor_tag == tag
        s = system(u, not reuse)
        hist: list[float] = []
        info.residuals.append(hist)
        if not s.valid:
            info.iterations.append(0)
            return False, u0
        step = np.inf
        # A fresh tangent is assembled when the next iteration needs it, not when it is found
        # wanting: a solve that converges first never uses it (nor does the next solve).
        fresh = False
        for it in range(o.max_iterations + 1):
            dD = uD - u[fixed]
            res = float(np.linalg.norm(s.r[free]))
            hist.append(res)
            small = res <= o.rtol * s.scale + o.atol or step <= o.utol * np.linalg.norm(u)
            if small and not np.any(dD):
                info.iterations.append(it)
                return True, u
            if it == o.max_iterations or not np.isfinite(res):
                break
            if s.ff is None and (fresh or not (modified and self.lin.factorized and self._factor_tag == tag)):
                s = system(u, True)
                fresh = False
            moved_from_fresh = s.ff is not None and bool(np.any(dD))
            if s.ff is not None:
                self._factorize(s, tag, info)
            rhs = -s.r[free]
            if np.any(dD):
                rhs -= self._fd_matrix @ dD
            t0 = self.lin.t_solve
            du = np.zeros_like(u)
            du[free] = self.lin.solve(rhs)
            du[fixed] = dD
            info.t_solve += self.lin.t_solve - t0
            alpha, accepted = 1.0, None
            for _ in range(o.max_backtracks + 1):
                # residual only: the tangent is assembled when a further iteration needs it
                # (none does after the last, and a converged solve ends there)
                trial = system(u + alpha * du, False)
                if trial.valid:
                    rt = float(np.linalg.norm(trial.r[free]))
                    if (
                        not o.line_search
                        or np.any(dD)
                        or rt <= (1 - 1e-4 * alpha) * res
                        or rt <= o.rtol * trial.scale + o.atol
                    ):
                        accepted = trial
                        break
                if not o.line_search and trial.valid:
                    break
                alpha *= 0.5
            if accepted is None:
                if modified and s.ff is None:  # stale factor: retry once with a fresh tangent
                    s = system(u, True)
                    continue
                log.debug("line search failed at iteration %d (residual %.3e)", it, res)
                break
            u = u + alpha * du
            step = alpha * float(np.linalg.norm(du))
            s = accepted
            if modified and moved_from_fresh:
                # The tangent at the start served the prescribed step; one at its end serves
                # the rest of the solve (and the later ones under the same tag) much better.
                fresh = True
            # The step that moves the prescribed dofs changes the problem, so its residual says
            # nothing about the stale tangent: judge the contraction from the next step on.
            elif modified and s.ff is None and res > 0 and not np.any(dD):
                rt = float(np.linalg.norm(s.r[free]))
                if rt > o.refactor_ratio * res:
                    fresh = True  # poor contraction
        info.iterations.append(len(hist) - 1)
        return False, u0


class StaticSolver:
    """Quasi-static Newton solver with automatic load increments.

    Parameters
    ----------
    model : SolidModel
    fixed_dofs : (d,) int
        Prescribed dofs (``3 * node + component``); their values are given per solve.
    options : NewtonOptions
    """

    def __init__(
        self, model: SolidModel, fixed_dofs: np.ndarray, options: NewtonOptions = NewtonOptions()
    ) -> None:
        self.model = model
        self.options = options
        self.engine = _Engine(model, fixed_dofs, options)

    @property
    def fixed_dofs(self) -> np.ndarray:
        return self.engine.fixed

    def solve(
        self,
        state: SolidState,
        fixed_values: np.ndarray | None = None,
        loads: Loads | None = None,
        *,
        start_loads: Loads | None = None,
        t: float | None = None,
        factor_tag: object = "static",
        guess: np.ndarray | None = None,
    ) -> tuple[SolidState, SolveInfo]:
        """Equilibrium under ``loads`` with ``u[fixed_dofs] = fixed_values`` (m).

        The increments interpolate linearly from the state's prescribed values and
        ``start_loads`` (the loads ``state`` is in equilibrium with; default none)
        to the targets. If a new time ``t`` (s) is given, ``v`` and ``a`` are set by backward
        differences over ``t - state.t`` (wall velocity for the fluid in a quasi-static
        sequence); otherwise they are kept. Modified Newton reuses a stored factorization only
        from a solve with the same ``factor_tag`` (e.g. the start time of a step: the step's
        later solves reuse it, the next step factors a fresh tangent, so a run resumed at a
        step repeats the straight run's solves). On failure the increment is halved up to
        ``max_cuts`` times; a failed solve returns the last converged state with
        ``info.converged = False`` and ``info.load_factor < 1``.

        ``guess`` (m, any shape of ``3 n`` values, its prescribed dofs at ``fixed_values``)
        is a start for Newton under the full loads, e.g. the last coupling iterate of the same
        step: the equilibrium is path-independent, so it changes the answer only within the
        tolerance. If Newton fails from it, the solve starts over from ``state``.
        """
        t_start = time.perf_counter()
        o, eng = self.options, self.engine
        info = SolveInfo()
        u = state.u.ravel().copy()
        uD0 = u[eng.fixed].copy()
        uD1 = uD0 if fixed_values is None else np.asarray(fixed_values, dtype=np.float64).ravel()
        if uD1.shape != uD0.shape:
            raise ValueError(f"fixed_values must have {len(uD0)} entries (one per fixed dof)")
        c0, c1 = _as_combo(start_loads), _as_combo(loads)
        done, ds = 0.0, 1.0 / o.increments
        if guess is not None:
            g = np.asarray(guess, dtype=np.float64).ravel()
            if g.shape != u.shape or not np.allclose(g[eng.fixed], uD1, rtol=0, atol=1e-14):
                raise ValueError("guess must have 3 n values with its prescribed dofs at fixed_values")

            def full(uu: np.ndarray, tangent: bool) -> _Sys:
                return _Sys(*eng.assemble(uu, c1, tangent, info))

            ok, u_new = eng.newton(g, uD1, full, info, tag=factor_tag)
            info.increments += 1
            if ok:
                u, done = u_new, 1.0
            else:
                log.info("Newton from the guess failed; solving from the start state")
        while done < 1.0:
            s_to = min(1.0, done + ds)
            combo = _combo(c0, c1, s_to)

            def system(uu: np.ndarray, tangent: bool, combo=combo) -> _Sys:
                return _Sys(*eng.assemble(uu, combo, tangent, info))

            ok, u_new = eng.newton(u, uD0 + s_to * (uD1 - uD0), system, info, tag=factor_tag)
            info.increments += 1
            if ok:
                u, done = u_new, s_to
                if info.iterations[-1] <= 4:
                    ds = min(2 * ds, 1.0)
                continue
            info.cuts += 1
            if info.cuts > o.max_cuts:
                info.converged = False
                info.message = (
                    f"no convergence after {o.max_cuts} cuts; reached load factor {done:.4g} "
                    f"(residuals of last attempt: {info.residuals[-1][-3:]})"
                )
                break
            ds *= 0.5
            log.info("static increment cut to %.4g (load factor %.4g)", ds, done)
        info.load_factor = done
        info.t_total = time.perf_counter() - t_start
        if not info.converged:
            log.warning("StaticSolver: %s", info.message)
            if o.raise_on_failure:
                raise RuntimeError(info.message)
        u = self.model.nodal(u)  # a mixed mesh's constrained nodes, which Newton does not move
        if t is None or t == state.t:
            return state.replace(u=u), info
        dt = t - state.t  # quasi-static sequence: backward-difference velocity and acceleration
        v = (u - state.u) / dt
        return state.replace(u=u, v=v, a=(v - state.v) / dt, t=t), info

    def linear_response(
        self,
        state: SolidState,
        d_fixed: np.ndarray,
        loads: Loads | None = None,
        *,
        factor_tag: object = "static",
    ) -> np.ndarray:
        """The first-order change of the equilibrium ``state`` (under ``loads``) per unit
        change ``d_fixed`` of the prescribed values: ``du`` (n, 3) with ``du[fixed] = d_fixed``
        and ``K_ff du_f = -K_fD d_fixed``, the tangent at ``state``. One assembly and one
        factorization, stored under ``factor_tag`` (modified Newton's next solve under that
        tag starts from it); e.g. a derivative with respect to a prescribed strain.
        """
        eng, info = self.engine, SolveInfo()
        d = np.asarray(d_fixed, dtype=np.float64).ravel()
        if d.shape != (len(eng.fixed),):
            raise ValueError(f"d_fixed must have {len(eng.fixed)} entries (one per fixed dof)")
        s = _Sys(*eng.assemble(state.u.ravel(), _as_combo(loads), True, info))
        if not s.valid:
            raise ValueError("linear_response: the state has inverted elements")
        eng._factorize(s, factor_tag, info)
        du = np.zeros(self.model.ndof)
        du[eng.free] = eng.lin.solve(-(eng._fd_matrix @ d))
        du[eng.fixed] = d
        return self.model.nodal(du)


class DynamicSolver:
    """Implicit dynamics (Newmark average acceleration or generalized-alpha), consistent mass.

    Parameters
    ----------
    model : SolidModel
        Densities come from the region materials (``rho``, kg/m^3).
    fixed_dofs : (d,) int
    options : NewtonOptions
    scheme : DynamicOptions
    """

    def __init__(
        self,
        model: SolidModel,
        fixed_dofs: np.ndarray,
        options: NewtonOptions = NewtonOptions(),
        scheme: DynamicOptions = DynamicOptions(),
    ) -> None:
        self.model = model
        self.options = options
        self.scheme = scheme
        self.engine = _Engine(model, fixed_dofs, options)
        Me = model.element_mass()
        self._m_ff, self._m_fd = self.engine.pattern.element_scatter(Me)
        n = model.edofs.shape[1]
        rows = np.repeat(model.edofs, n, axis=1).ravel()
        cols = np.tile(model.edofs, (1, n)).ravel()
        self.mass = sp.csr_matrix((Me.ravel(), (rows, cols)), shape=(model.ndof, model.ndof))

    @property
    def fixed_dofs(self) -> np.ndarray:
        return self.engine.fixed

    def initial_acceleration(self, state: SolidState, loads: Loads | None = None) -> SolidState:
        """State with ``a`` from ``M a = f_ext - f_int`` (prescribed dofs keep their acceleration)."""
        eng = self.engine
        info = SolveInfo()
        r = eng.assemble(state.u.ravel(), _as_combo(loads), False, info)[0]
        a = state.a.ravel().copy()
        lin = LinearSolver(symmetric=eng.pattern.symmetric, backend=self.options.linear_solver)
        lin.factorize(eng.pattern.ff.matrix(self._m_ff))
        rhs = -r[eng.free] - eng.pattern.fd.matrix(self._m_fd) @ a[eng.fixed]
        a[eng.free] = lin.solve(rhs)
        lin.release()
        return state.replace(a=self.model.nodal(a))

    def _kinematics(self, u, un, vn, an, dt):
        am, af, beta, gamma = self.scheme.coefficients()
        a1 = (u - un - dt * vn) / (beta * dt * dt) - (0.5 / beta - 1) * an
        v1 = vn + dt * ((1 - gamma) * an + gamma * a1)
        return v1, a1

    def step(
        self,
        state: SolidState,
        dt: float,
        fixed_values: np.ndarray | None = None,
        loads: Loads | None = None,
        *,
        start_loads: Loads | None = None,
        guess: np.ndarray | None = None,
    ) -> tuple[SolidState, SolveInfo]:
        """Advance ``state`` by ``dt`` (s) to ``u[fixed] = fixed_values`` and ``loads`` at ``t + dt``.

        ``start_loads`` are the loads at ``t`` (used by generalized-alpha at
        ``t + (1 - alpha_f) dt`` and for sub-steps); default: ``loads``. A step
        whose Newton iteration fails is split into halves (``max_cuts`` levels).
        ``guess`` (m, ``3 n`` values) starts Newton at ``t + dt`` instead of ``u(t)``,
        e.g. the last coupling iterate of the same step (its prescribed dofs are
        overwritten by ``fixed_values``).
        """
        if not dt > 0:
            raise ValueError(f"dt = {dt!r}; valid: dt > 0")
        t_start = time.perf_counter()
        info = SolveInfo()
        u0 = state.u.ravel()
        uD0 = u0[self.fixed_dofs]
        uD1 = uD0 if fixed_values is None else np.asarray(fixed_values, dtype=np.float64).ravel()
        c1 = _as_combo(loads)
        c0 = c1 if start_loads is None else _as_combo(start_loads)
        start = None if guess is None else np.asarray(guess, dtype=np.float64).ravel().copy()
        if start is not None:
            if start.shape != u0.shape:
                raise ValueError(f"guess must have {len(u0)} values (3 per node)")
            start[self.fixed_dofs] = uD1
        out = self._advance(state, dt, uD0, uD1, c0, c1, info, 0, start)
        info.t_total = time.perf_counter() - t_start
        if out is None:
            info.converged = False
            info.message = f"time step {dt:.4g} s failed after {self.options.max_cuts} halvings"
            log.warning("DynamicSolver: %s", info.message)
            if self.options.raise_on_failure:
                raise RuntimeError(info.message)
            return state, info
        info.load_factor = 1.0
        return out, info

    def _advance(self, state, dt, uD0, uD1, c0, c1, info, depth, start=None):
        am, af, beta, gamma = self.scheme.coefficients()
        un, vn, an = state.u.ravel(), state.v.ravel(), state.a.ravel()
        combo = _combo(c0, c1, 1 - af)
        eng = self.engine
        m_coef = (1 - am) / (beta * dt * dt)

        def system(u: np.ndarray, tangent: bool) -> _Sys:
            v1, a1 = self._kinematics(u, un, vn, an, dt)
            ua = (1 - af) * u + af * un
            aa = (1 - am) * a1 + am * an
            r, ff, fd, valid, scale = eng.assemble(ua, combo, tangent, info, k_coef=1 - af)
            inertia = self.mass @ aa
            if ff is not None:
                ff = ff + m_coef * self._m_ff
                fd = fd + m_coef * self._m_fd
            return _Sys(r + inertia, ff, fd, valid, max(scale, float(np.linalg.norm(inertia))))

        ok, u1 = eng.newton(un if start is None else start, uD1, system, info, tag=("dynamic", dt))
        info.increments += 1
        if ok:
            v1, a1 = self._kinematics(u1, un, vn, an, dt)
            nodal = self.model.nodal
            return state.replace(u=nodal(u1), v=nodal(v1), a=nodal(a1), t=state.t + dt)
        info.cuts += 1
        if depth >= self.options.max_cuts:
            return None
        log.info("time step cut to %.4g s at t = %.6g s", dt / 2, state.t)
        cm = _combo(c0, c1, 0.5)
        uDm = 0.5 * (uD0 + uD1)
        mid = self._advance(state, dt / 2, uD0, uDm, c0, cm, info, depth + 1)
        if mid is None:
            return None
        return self._advance(mid, dt / 2, uDm, uD1, cm, c1, info, depth + 1)
