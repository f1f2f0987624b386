"""External benchmark of the accelerators: preCICE's elastic-tube-1d tutorial, our solvers.

The case (precice/tutorials, ``elastic-tube-1d``; Degroote, Bruggeman, Haelterman and
Vierendeels, Comput. Struct. 2008): a flexible tube of length L = 10 with N = 100 cells,
fluid density 1, inlet velocity ``10 + 3 sin(10 pi t)``, initial area a0 = 1 (radius
1/sqrt(pi)), E = 10000, time step 0.01, 100 windows (everything dimensionless).

Fluid (:class:`TubeFluid`, written here from the published equations): quasi-1D
incompressible flow in the tube, unknowns velocity u and pressure p at the N + 1 nodes;
implicit Euler in time; momentum
``d(a u)/dt + d(a u u)/dx + a dp/dx = 0`` and continuity ``da/dt + d(a u)/dx = 0`` on a
collocated grid (the tutorial's central fluxes with the convected velocity taken upwind,
no pressure stabilisation); prescribed inlet velocity, linearly extrapolated inlet
pressure and outlet velocity, non-reflecting outlet pressure
``p_N = 2 (c^2 - (sqrt(c^2 - p_N^old / 2) - (u_N - u_N^old) / 4)^2)``, wave speed
``c^2 = E / (2 r0)``. The nonlinear system is solved by Newton to a relative residual
1e-10 (as the tutorial); a Newton failure gives a non-finite state, as there.
Solid (:func:`ring_area`): the algebraic ring law ``a = a0 / (1 - p / (2 c^2))^2``.

Mapping onto our fixed point. preCICE couples the two serial-implicitly (fluid first) and
accelerates only the cross-section area that the solid sends back. Our ``solve_step``
iterates ``x = H(x)`` on the interface quantity: here ``x`` is the area at the 101 nodes,
``H`` runs the fluid with the wall at ``x`` and then the ring law under its pressure, and
returns the solid's area ``x~`` -- the same iteration, with the accelerator applied to
the same data. The fluid's pressure is reported to the convergence test as an extra
quantity (:class:`orchestrator.coupling.Evaluation`), so the tutorial's test, relative
1e-5 on area and on pressure (``coupling.convergence = relative``, ``converge_on =
all``), is ours too. As in preCICE, a converged window keeps the fluid state of its last
fluid run and the solid's last area, and the first iterate of a window is the last
area (extrapolation order 0) unless a configuration says otherwise.

Configurations (rows of the table):

- ``defaults``: every coupling option at our default, the tutorial's convergence test;
- ``precice``: the tutorial's settings (initial relaxation 0.01, 50 columns, 8 reused
  windows, QR2 filter 1e-3, predictor order 0);
- ``precice-no-reset``: the same without dropping reused columns.

Reference (preCICE v2, tutorials commit 174d2db6, Python participants): 857 iterations
in 100 windows, 8.57 per window, 20 in the first. With ``--reference DIR`` (the
tutorial's reference-results, ``fluid-python_solid-python``) the outlet pressure is
compared with its watchpoint too.

    python3 bench/elastic_tube.py [--windows 100] [--configs defaults precice ...]
                                  [--reference DIR]

Prints a table; writes bench/results/elastic_tube.{csv,json}.
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
from scipy import sparse
from scipy.sparse.linalg import spsolve

RESULTS = Path(__file__).parent / "results"

# The tutorial's set-up (dimensionless).
LENGTH, CELLS, DT, WINDOWS = 10.0, 100, 0.01, 100
R0 = 1.0 / math.sqrt(math.pi)
A0 = math.pi * R0**2
E = 10000.0
C2 = E / (2.0 * R0)  # squared wave speed
#: preCICE's published run: total iterations, windows, iterations in the first window.
PRECICE = {"iterations": 857, "windows": 100, "first": 20}


def inlet_velocity(t: float) -> float:
    """The tutorial's inlet velocity 10 + 3 sin(10 pi t)."""
    return 10.0 + 3.0 * math.sin(10.0 * math.pi * t)


def ring_area(p: np.ndarray) -> np.ndarray:
    """The ring law: the area under pressure ``p`` (reference pressure 0)."""
    return A0 / (1.0 - p / (2.0 * C2)) ** 2


@dataclass
class FluidState:
    """Velocity, pressure and area at the nodes at the start of a window."""

    u: np.ndarray
    p: np.ndarray
    a: np.ndarray


class TubeFluid:
    """The quasi-1D tube flow of the module docstring, one implicit Euler step at a time."""

    def __init__(
        self, cells: int = CELLS, length: float = LENGTH, newton_tol: float = 1e-10, newton_max: int = 100
    ):
        self.n = cells
        self.dx = length / cells
        self.newton_tol, self.newton_max = newton_tol, newton_max

    def initial(self) -> FluidState:
        """Uniform area a0, velocity 10 (inlet at t = 0), pressure 0."""
        m = self.n + 1
        return FluidState(np.full(m, inlet_velocity(0.0)), np.zeros(m), np.full(m, A0))

    def _residual_and_jacobian(self, q, old: FluidState, a, dt, u_in):
        """R(q) and the sparse dR/dq, q = (u_0..u_N, p_0..p_N)."""
        n, k = self.n, self.n + 1
        u, p = q[:k], q[k:]
        R = np.zeros(2 * k)
        rows: list = []
        cols: list = []
        vals: list = []

        def add(r, c, v):
            r, c, v = np.broadcast_arrays(r, c, v)
            rows.append(r.ravel())
            cols.append(c.ravel())
            vals.append(np.asarray(v, float).ravel())

        i = np.arange(1, n)
        am, ap = a[i - 1] + a[i], a[i] + a[i + 1]
        c = self.dx / dt
        # momentum at interior nodes (rows i)
        R[i] = (
            (old.u[i] * old.a[i] - u[i] * a[i]) * c
            + 0.25 * (am * u[i - 1] * (u[i - 1] + u[i]) - ap * u[i] * (u[i] + u[i + 1]))
            + 0.25 * (am * (p[i - 1] - p[i]) + ap * (p[i] - p[i + 1]))
        )
        add(i, i - 1, 0.25 * am * (2.0 * u[i - 1] + u[i]))
        add(i, i, -a[i] * c + 0.25 * (am * u[i - 1] - ap * (2.0 * u[i] + u[i + 1])))
        add(i, i + 1, -0.25 * ap * u[i])
        add(i, k + i - 1, 0.25 * am)
        add(i, k + i, 0.25 * (ap - am))
        add(i, k + i + 1, -0.25 * ap)
        # continuity at interior nodes (rows k + i)
        R[k + i] = (old.a[i] - a[i]) * c + 0.25 * (am * (u[i - 1] + u[i]) - ap * (u[i] + u[i + 1]))
        add(k + i, i - 1, 0.25 * am)
        add(k + i, i, 0.25 * (am - ap))
        add(k + i, i + 1, -0.25 * ap)
        # inlet: velocity prescribed, pressure extrapolated linearly
        R[0] = u_in - u[0]
        add(0, 0, -1.0)
        R[k] = -p[0] + 2.0 * p[1] - p[2]
        add(k, [k, k + 1, k + 2], [-1.0, 2.0, -1.0])
        # outlet: velocity extrapolated linearly, non-reflecting pressure
        R[n] = -u[n] + 2.0 * u[n - 1] - u[n - 2]
        add(n, [n - 2, n - 1, n], [-1.0, 2.0, -1.0])
        s = math.sqrt(C2 - old.p[n] / 2.0) - (u[n] - old.u[n]) / 4.0
        R[2 * k - 1] = -p[n] + 2.0 * (C2 - s * s)
        add(2 * k - 1, [n, 2 * k - 1], [s, -1.0])
        J = sparse.csc_matrix(
            (np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))), shape=(2 * k, 2 * k)
        )
        return R, J

    def step(self, old: FluidState, a: np.ndarray, dt: float, t_next: float) -> tuple[np.ndarray, np.ndarray]:
        """Velocity and pressure at ``t_next`` with the wall area ``a`` there.

        Newton from the old state; non-finite arrays if it fails (as the tutorial).
        """
        k = self.n + 1
        q = np.concatenate([old.u, old.p])
        u_in = inlet_velocity(t_next)
        for it in range(self.newton_max + 1):
            R, J = self._residual_and_jacobian(q, old, a, dt, u_in)
            if it > 0 and np.linalg.norm(R) <= self.newton_tol * np.linalg.norm(q):
                return q[:k], q[k:]
            if it == self.newton_max or not np.all(np.isfinite(R)):
                break
            dq = spsolve(J, R)
            if not np.all(np.isfinite(dq)):
                break
            q = q - dq
        nan = np.full(k, np.nan)
        return nan, nan.copy()


def run(options, windows: int = WINDOWS, fluid: TubeFluid | None = None) -> dict:
    """Couple fluid and ring law for ``windows`` windows with ``options``.

    Returns the iterations per converged window, the outlet pressure per window, and the
    error text if a window failed (the run stops there).
    """
    from orchestrator.coupling import (
        CouplingDivergence,
        Evaluation,
        make_accelerator,
        predict,
        solve_step,
    )

    fluid = fluid or TubeFluid()
    state = fluid.initial()
    acc = make_accelerator(options)
    iterations: list[int] = []
    outlet_p: list[float] = []
    previous = [state.a.copy()]
    error = ""
    for w in range(windows):
        t_next = (w + 1) * DT
        trial: dict = {}

        def operator(a: np.ndarray, state=state, t_next=t_next, trial=trial) -> Evaluation:
            u, p = fluid.step(state, a, DT, t_next)
            trial.update(u=u, p=p)
            return Evaluation(ring_area(p), {"pressure": p})

        try:
            res = solve_step(operator, predict(previous, options.predictor_order), acc, options)
        except CouplingDivergence as exc:
            error = f"window {w + 1}: {str(exc).split(';')[0]}"
            break
        iterations.append(res.iterations)
        state = FluidState(trial["u"], trial["p"], res.x)
        previous = (previous + [res.x])[-3:]
        outlet_p.append(float(trial["p"][-1]))
    return {"iterations": iterations, "outlet_pressure": outlet_p, "error": error}


def configurations(names: list[str]) -> dict:
    """The options of each named configuration (see the module docstring)."""
    from orchestrator.coupling import CouplingOptions

    test = dict(convergence="relative", converge_on="all", tolerance=1e-5)
    precice = CouplingOptions(
        **test, relaxation=0.01, max_columns=50, reuse_steps=8, filter_limit=1e-3, predictor_order=0
    )
    table = {
        "defaults": CouplingOptions(**test),
        "precice": precice,
        "precice-no-reset": replace(precice, reuse_reset_factor=1e300),
    }
    unknown = [n for n in names if n not in table]
    if unknown:
        raise SystemExit(f"--configs: {', '.join(unknown)} not among {', '.join(table)}")
    return {n: table[n] for n in names}


def reference_outlet_pressure(directory: Path) -> np.ndarray | None:
    """Outlet pressure per window from the tutorial's watchpoint log, if given."""
    logs = sorted(Path(directory).glob("*Fluid-watchpoint-outlet.log"))
    logs = [f for f in logs if "python" in f.name] or logs
    if not logs:
        return None
    rows = np.loadtxt(logs[0], skiprows=1)
    return rows[:, 4]


def summarise(name: str, out: dict, windows: int, seconds: float, ref_p: np.ndarray | None) -> dict:
    its = out["iterations"]
    row = {
        "config": name,
        "windows": f"{len(its)}/{windows}",
        "total": sum(its),
        "per_window": sum(its) / len(its) if its else math.nan,
        "first": its[0] if its else math.nan,
        "max": max(its) if its else math.nan,
        "seconds": seconds,
        "error": out["error"],
    }
    if ref_p is not None and its:
        m = min(len(its), len(ref_p))
        ours = np.asarray(out["outlet_pressure"][:m])
        row["outlet_p_diff"] = float(np.max(np.abs(ours - ref_p[:m])) / np.max(np.abs(ref_p[:m])))
    return row


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--windows", type=int, default=WINDOWS, help="coupling windows (1..100)")
    ap.add_argument("--configs", nargs="+", default=["defaults", "precice", "precice-no-reset"])
    ap.add_argument("--reference", type=Path, help="directory with the tutorial's logs")
    args = ap.parse_args(argv)
    if not 1 <= args.windows <= WINDOWS:
        raise SystemExit(f"--windows = {args.windows} must be in [1, {WINDOWS}]")
    from _common import merge_json, print_table, write_csv

    # bench/solid.py would shadow the `solid` package: drop bench/ from the import path.
    sys.path[:] = [p for p in sys.path if Path(p or ".").resolve() != Path(__file__).parent.resolve()]

    ref_p = reference_outlet_pressure(args.reference) if args.reference else None
    rows = [
        {
            "config": "preCICE (published)",
            "windows": f"{PRECICE['windows']}/100",
            "total": PRECICE["iterations"],
            "per_window": PRECICE["iterations"] / PRECICE["windows"],
            "first": PRECICE["first"],
        }
    ]
    for name, options in configurations(args.configs).items():
        t0 = time.perf_counter()
        out = run(options, args.windows)
        rows.append(summarise(name, out, args.windows, time.perf_counter() - t0, ref_p))
        rows[-1]["per_window_list"] = out["iterations"]
    cols = ["config", "windows", "total", "per_window", "first", "max", "seconds"]
    if ref_p is not None:
        cols.append("outlet_p_diff")
    print_table(rows, cols + ["error"])
    RESULTS.mkdir(exist_ok=True)
    write_csv(RESULTS / "elastic_tube.csv", rows, cols + ["error"])
    merge_json(RESULTS / "elastic_tube.json", rows, key=lambda r: r["config"])
    return 0


if __name__ == "__main__":
    sys.exit(main())
