"""Extremes of the 3D coupled run: each ends in a result or a clear diagnosis.

The safeguards first (no OpenFOAM run): the side-wall closure measure, the coupling's
closure limit and its dropping of stale quasi-Newton columns, the harmonic fluid-mesh
motion and the folded-cell check. Then short coupled runs on the draft mesh at the
extremes: cavity side walls closing (A/H = -0.02), 8 and 12 steps per cycle, Re ~ 1,
matrix nu = 0.4999, omega*mu = 0.1 pi Pa. The runs at omega*mu = 1000 pi Pa (where the
exit closes), over four decades of omega*mu with Sigma, and at 144 steps per cycle are
marked slow; bench/extremes.py runs the whole list."""

import json
import math

import numpy as np
import pytest

from foam_case.mesh import corner_jacobians
from orchestrator.coupling import CouplingOptions, InadmissibleIterate, make_accelerator, solve_step
from orchestrator.models.driver import CLOSURE_LIMIT, RunFailed
from orchestrator.models.fsi import openfoam_run
from orchestrator.models.solid_cell import SolidCell
from orchestrator.outputs.history import read_history
from orchestrator.outputs.layout import HISTORY_FILE
from orchestrator.outputs.summary import cycle_figures
from orchestrator.problem.mesh import LEVELS, build_meshes
from orchestrator.problem.scene import load_scene
from orchestrator.problem.time_schemes import history_rates

#: The runs below need pimpleFoam; the safeguards are pure Python (no marker).
openfoam = pytest.mark.openfoam

SETTINGS = [
    # trilinear elements: these test the coupling with OpenFOAM (6x cheaper solves); the
    # default quadratic solid with OpenFOAM: test_fsi.py::test_the_default_quadratic_solid_*
    "numerics.tube_element=hex1",
    "numerics.matrix_element=hex1",
    "numerics.mesh=draft",
    "numerics.steps_per_cycle=24",
    "numerics.cycles=0.25",
    "numerics.vtu_interval=0",
]
#: The reference point's omega*mu is 90 pi Pa (mu = 4.5 Pa s at omega = 20 pi rad/s).
MU_OMEGA_MU_1000PI = "fluid.mu=50.0"


def scene(*extra):
    return load_scene("cases/default.toml", SETTINGS + list(extra))


def read(out):
    return read_history(out / HISTORY_FILE)


def summary(out):
    return json.loads((out / "summary.json").read_text())


# --------------------------------------------------------------------------- safeguards


@pytest.fixture(scope="module")
def draft_cell():
    s = scene()
    return SolidCell(s, build_meshes(s.geometry, "draft"))


def test_side_wall_nodes_are_the_whole_side_wall_at_every_z(draft_cell):
    """Side-wall nodes: y = 0 up to the corner (side + 1 nodes) in every z layer, all at
    the half gap x = a (slot)."""
    m, lv = draft_cell.meshes, LEVELS["draft"]
    pts = m.solid.points[m.solid_interface_nodes[draft_cell.side_wall]]
    assert len(pts) == (lv.side + 1) * (lv.z + 1)
    np.testing.assert_allclose(pts[:, 0], m.section.half_gap, rtol=1e-12)
    assert np.unique(pts[:, 2]).size == lv.z + 1
    assert pts[:, 1].min() == 0.0
    assert pts[:, 1].max() == pytest.approx(m.section.cavity_half_height, rel=1e-12)


def test_closure_is_the_largest_gap_fraction_closed_anywhere_on_the_side_wall(draft_cell):
    """With the symmetry plane x = 0 between the side walls, a node at x0 moved by u_x
    closes the gap to the opposite wall by -u_x / x0. The worst node is found anywhere on
    the wall (here at mid-height, mid-length: the probes at y = 0 would miss it), with its
    y and z; motion of the cavity end (x < a at the top) does not count."""
    m = draft_cell.meshes
    pts = m.solid.points[m.solid_interface_nodes]
    a, h, length = m.section.half_gap, m.section.cavity_half_height, m.z[-1]
    u = np.zeros_like(pts)
    # a bulge: closure 0.6 sin(pi y / h) sin(pi z / L) on the side wall
    side = draft_cell.side_wall
    shape = np.sin(np.pi * pts[side, 1] / h) * np.sin(np.pi * pts[side, 2] / length)
    u[side, 0] = -0.6 * shape * a
    end = np.setdiff1d(np.arange(len(pts)), side)
    u[end, 0] = -0.9 * pts[end, 0]  # the end wall moves towards x = 0: ignored
    c = draft_cell.side_wall_closure(u)
    k = int(np.argmax(shape))
    assert c.value == pytest.approx(0.6 * shape[k], rel=1e-12)
    assert (c.y, c.z) == (pts[side[k], 1], pts[side[k], 2])
    assert 0 < c.y < h and 0 < c.z < length
    assert "z = " in c.where(length) and "y = " in c.where(length)
    u[side[k], 0] = np.nan
    assert math.isinf(draft_cell.side_wall_closure(u).value)  # non-finite: never admissible


def _assert_within_the_tolerance(x, x_star, tolerance):
    """The stopping test's own bound for a linear fixed point x = A x + b with A symmetric and
    its eigenvalues lam <= 0: the step returns x~ = H(x), and x~ - x* = A (I - A)^-1 (x~ - x)
    with |lam / (1 - lam)| < 1, so |x~ - x*| < |r| <= tolerance |x~|."""
    assert np.linalg.norm(x - x_star) <= tolerance * np.linalg.norm(x)


def _limited(limit=1.0):
    seen = []

    def admissible(x):
        return None if np.max(x) < limit else f"max(x) = {np.max(x):.3g} >= {limit}"

    return seen, admissible


def test_an_overshooting_estimate_is_held_back_before_the_operator_sees_it():
    """x = -3 x + 3.2 has its fixed point at 0.8, inside the limit max(x) < 1; relaxation 1
    sends the second iterate to 3.2. It is halved towards the last evaluated iterate until
    admissible, never evaluated, and the iteration still converges to 0.8."""
    seen, admissible = _limited()

    def H(x):
        seen.append(x.copy())
        return -3.0 * x + 3.2

    opts = CouplingOptions(method="iqn-ils", tolerance=1e-10, relaxation=1.0, reuse_steps=0)
    res = solve_step(H, np.zeros(3), make_accelerator(opts), opts, admissible)
    _assert_within_the_tolerance(res.x, np.full(3, 0.8), opts.tolerance)  # measured 2.8e-16
    assert max(float(np.max(x)) for x in seen) < 1.0


def test_a_fixed_point_past_the_limit_stops_the_step_after_three_refused_estimates():
    """x = -3 x + 4.8 has its fixed point at 1.2, past the limit: the quasi-Newton
    estimates keep landing there; after inadmissible_strikes = 3 refused estimates in a row
    the step stops with InadmissibleIterate (which the run turns into status "closed"),
    and the operator never saw an iterate at the limit."""
    seen, admissible = _limited()

    def H(x):
        seen.append(x.copy())
        return -3.0 * x + 4.8

    opts = CouplingOptions(method="iqn-ils", tolerance=1e-10, relaxation=1.0, reuse_steps=0)
    with pytest.raises(InadmissibleIterate, match="inadmissible in 3 iterations in a row") as err:
        solve_step(H, np.zeros(3), make_accelerator(opts), opts, admissible)
    assert "max(x) =" in err.value.reason
    assert max(float(np.max(x)) for x in seen) < 1.0
    with pytest.raises(InadmissibleIterate, match="first iterate"):
        solve_step(H, np.full(3, 1.5), make_accelerator(opts), opts, admissible)


def _stiff(seed, lam_max, n=12):
    rng = np.random.default_rng(seed)
    q, _ = np.linalg.qr(rng.normal(size=(n, n)))
    return -(q * np.geomspace(0.2, lam_max, n)) @ q.T


def test_stale_reused_columns_are_dropped_when_they_make_the_residual_grow():
    """Three steps with one interface Jacobian, then three with another (as loading turns
    to unloading): dropping the old steps' columns once they make the residual grow and
    predict worse than the step's own, the first new step converges in <= 16 iterations
    (as a fresh start: 14) and the next in <= 3. (With the old QR1 filter and the columns
    kept it did not converge in 100 iterations; with the QR2 filter, which keeps the
    newest columns first, it does: 16 iterations measured.)"""
    a1, a2 = _stiff(0, 40.0), _stiff(5, 400.0)
    rng = np.random.default_rng(2)
    rhs = [rng.normal(size=12) for _ in range(6)]

    def iterations(factor):
        opts = CouplingOptions(
            method="iqn-ils", tolerance=1e-8, reuse_steps=8, reuse_reset_factor=factor, max_iterations=100
        )
        acc = make_accelerator(opts)
        out = []
        for k, b in enumerate(rhs):
            a = a1 if k < 3 else a2
            res = solve_step(lambda x: a @ x + b, np.zeros(12), acc, opts)
            _assert_within_the_tolerance(res.x, np.linalg.solve(np.eye(12) - a, b), opts.tolerance)
            out.append(res.iterations)
        return out

    counts = iterations(1.0)
    assert counts[3] <= 16 and max(counts[4:]) <= 3


def test_an_inadmissible_estimate_from_reused_columns_is_remade_without_them():
    """The same switch of Jacobian with the residual-growth reset switched off: the first
    estimate of the new step, made with the old columns, lands outside the admissible set
    max|x| < 2 max|x*|. It is re-made from the step's own columns instead of being halved
    or counted against the step, and the step converges in <= 16 iterations without the
    operator ever seeing an iterate outside the set."""
    a1, a2 = _stiff(0, 40.0), _stiff(5, 400.0)
    rng = np.random.default_rng(2)
    opts = CouplingOptions(
        method="iqn-ils", tolerance=1e-8, reuse_steps=8, reuse_reset_factor=1e12, max_iterations=100
    )
    acc = make_accelerator(opts)
    for _ in range(3):
        b = rng.normal(size=12)
        solve_step(lambda x: a1 @ x + b, np.zeros(12), acc, opts)
    b = rng.normal(size=12)
    x_star = np.linalg.solve(np.eye(12) - a2, b)
    limit = 2.0 * np.abs(x_star).max()
    seen = []

    def H(x):
        seen.append(np.abs(x).max())
        return a2 @ x + b

    res = solve_step(H, np.zeros(12), acc, opts, lambda x: None if np.abs(x).max() < limit else "outside")
    _assert_within_the_tolerance(res.x, x_star, opts.tolerance)
    assert res.iterations <= 16 and max(seen) < limit
    assert len(acc.past) == 1  # the old steps' columns are gone, this step's are kept


@pytest.fixture(scope="module")
def draft_runner(tmp_path_factory):
    from foam_case.case import write_case
    from foam_case.mesh import HexMesh
    from foam_case.runner import FoamRunner
    from orchestrator.coupling.mesh_motion import HarmonicExtension
    from orchestrator.models.foam_fluid import fluid_config

    s = scene()
    m = build_meshes(s.geometry, "draft")
    mesh = HexMesh(m.fluid.points, m.fluid.cells, m.fluid.patches)
    case = write_case(tmp_path_factory.mktemp("motion") / "fluid", mesh, fluid_config(s))
    return FoamRunner(case, mesh_motion=HarmonicExtension.for_case(mesh, case.config)), m


def test_harmonic_mesh_motion_shrinks_a_closing_gap_evenly(draft_runner):
    """Wall displacement u = (-c x, -e y, 0) (a gap closing evenly, the cavity shortening):
    the extension is the same linear field at every point to 1e-9 of its size, so at
    c = 0.95 every cell corner keeps (1 - c)(1 - e) of its Jacobian (nothing folds before
    the closure limit)."""
    runner, m = draft_runner
    pts = m.fluid.points
    c, e = 0.95, 0.02

    def field(p):
        return np.column_stack([-c * p[:, 0], -e * p[:, 1], np.zeros(len(p))])

    u = runner.mesh_motion(field(pts[runner.wall_point_ids]))
    assert np.abs(u - field(pts)).max() < 1e-9 * np.abs(field(pts)).max()
    ratio = corner_jacobians(pts + u, m.fluid.cells) / corner_jacobians(pts, m.fluid.cells)
    np.testing.assert_allclose(ratio, (1 - c) * (1 - e), rtol=1e-11)  # a linear solve: measured 1.6e-13


def test_a_wall_that_would_invert_the_mesh_is_refused_before_openfoam_runs(draft_runner):
    """Harmonic mesh motion knows the new mesh before the fluid runs: a wall pushed 20 %
    past the symmetry plane (closure 1.2) raises NegativeCellVolumeError saying that
    OpenFOAM was not run, and no time step was written."""
    from foam_case.errors import NegativeCellVolumeError

    runner, m = draft_runner
    wall = m.fluid.points[runner.wall_point_ids]
    d = np.column_stack([-1.2 * wall[:, 0], np.zeros(len(wall)), np.zeros(len(wall))])
    with pytest.raises(NegativeCellVolumeError, match=r"OpenFOAM not run"):
        runner.step(0.0, 1e-3, d)
    assert runner.pending_time_name is None
    assert not list((runner.case_dir / "logs").glob("*.log"))


def test_a_folded_cell_corner_is_an_inverted_cell(draft_runner):
    """A corner pushed through the plane of its three neighbours (30 % past their mean)
    leaves the cell with 0.675 of its volume, so a volume check passes it, but the corner
    is folded: inverted_corners finds it (and the runner raises NegativeCellVolumeError,
    as for a negative volume)."""
    from foam_case.mesh import cell_volumes
    from foam_case.runner import inverted_corners

    _, m = draft_runner
    pts = m.fluid.points.copy()
    assert inverted_corners(pts, m.fluid.cells).size == 0
    cell = m.fluid.cells[5]
    pts[cell[0]] += 1.3 * (pts[cell[[1, 3, 4]]].mean(axis=0) - pts[cell[0]])
    ratio = cell_volumes(pts, m.fluid.cells[[5]])[0] / cell_volumes(m.fluid.points, m.fluid.cells[[5]])[0]
    assert ratio == pytest.approx(0.675, rel=1e-12)  # exact geometry: measured 5e-16
    assert 5 in inverted_corners(pts, m.fluid.cells)


# --------------------------------------------------------------------------- runs


#: Balances of the short runs below, a few times the worst measured on the draft mesh:
#: work 2.6e-4 (8 steps per cycle; 1.3e-4 at 12, <= 5.5e-5 in the quarter cycles), exit
#: flow against volume loss 1.9e-5 of the peak flow (12 steps) with the solid's Newton from
#: each step's start, 1.24e-4 from the previous coupling iterate: the interface converged
#: to 1e-4 of its size allows a volume-rate error of about 2e-4 x steps per cycle / 2 pi
#: (3.8e-4 at 12 steps) on top of the fluid's floor (test_fsi.MASS_BALANCE); loop-area
#: energy balance 1.1e-4 of the input (8 steps).
WORK_BALANCE, FLOW_BALANCE, LOOP_BALANCE = 1e-3, 5e-4, 5e-4
#: The slow runs were not re-measured when the bounds above were tightened: their old bounds.
SLOW_BALANCES = dict(work=0.03, flow=0.01)


def _finished_with_balances(out, s, work=WORK_BALANCE, flow=FLOW_BALANCE):
    """Status finished, every step written; boundary work on the solid = stored energy +
    work on the fluid (trapezoidal sums, quasi-static solid) within ``work`` of it; exit
    flow = cavity volume loss rate (in the time scheme's own differences) within ``flow`` of
    the peak flow."""
    assert summary(out)["status"] == "finished"
    h = read(out)
    assert len(h["step"]) == s.n_steps + 1
    w_top = s.model_volume * np.sum(0.5 * (h["stress_avg"][1:] + h["stress_avg"][:-1]) * np.diff(h["strain"]))
    assert h["strain_energy"][-1] + h["fluid_work"][-1] == pytest.approx(w_top, rel=work)
    loss = -history_rates(s.numerics.time_scheme, h["cavity_volume"], s.time_step)
    q = h["exit_flow_rate"][1:]
    assert np.max(np.abs(q - loss)) < flow * np.max(np.abs(q))
    return h


@openfoam
def test_closing_cavity_stops_as_closed_before_the_fluid_mesh_sees_the_limit(tmp_path):
    """A/H = -0.02 (1.6 times the reference amplitude): the side walls close first at the
    exit, where the fluid pressure is 0 (measured at y = 0: 2, 8, 17, 29, 43, 59, 76, 89 %
    after steps 1-8 of 24 per cycle; the coupling's estimates of step 9, omega t = 3 pi / 4,
    reach 97 %). The run stops with status "closed" and a message saying where (at the
    exit, z and y) and when (omega t, step) the side walls reach 95 % closure and that
    contact is not modelled; no wall at or past the limit was ever handed to the fluid
    (checked on every fluid run), no fluid mesh inverted, the finished steps and
    summary.json stay."""
    s = scene("loading.amplitude_ratio=-0.02", "numerics.cycles=0.5")
    run = openfoam_run(s, tmp_path)
    sent = []
    fluid_step = run.fluid.step

    def watched(t_n, dt, wall):
        sent.append(run.solid.side_wall_closure(wall).value)
        return fluid_step(t_n, dt, wall)

    run.fluid.step = watched
    with pytest.raises(RunFailed) as err:
        run.run(progress=False)
    msg = str(err.value)
    assert msg.startswith("cavity side walls at the exit (z = 10 mm, y = ")
    assert "reach 95 % closure at omega t = " in msg and "contact is not modelled" in msg
    assert "volume" not in msg and "logs:" in msg
    assert max(sent) < CLOSURE_LIMIT
    out = summary(tmp_path)
    assert out["status"] == "closed" and out["reason"].startswith("cavity side walls")
    at = out["closed_at"]
    assert at["z"] == pytest.approx(s.geometry.tube_half_length) and at["step"] == out["steps"] + 1
    assert at["omega_t"] == pytest.approx(at["step"] * s.loading.omega * s.time_step)
    h = read(tmp_path)
    assert h["step"].tolist() == list(range(out["steps"] + 1)) and out["steps"] >= 6
    assert 0.8 < out["closure_max"] < CLOSURE_LIMIT  # the accepted steps


@openfoam
@pytest.mark.parametrize("steps", [8, 12])
def test_few_steps_per_cycle_run_through_the_unloading(tmp_path, steps):
    """8 and 12 steps per cycle over one cycle. (12 used to fail in the first unloading
    steps: the IQN-ILS columns reused from the loading steps sent the estimates past the
    symmetry plane (closure 124 %) and the fluid mesh folded.) Finished, balances hold,
    0 < Sigma < 1 and the loop-area energy balance is within LOOP_BALANCE of the input."""
    s = scene(f"numerics.steps_per_cycle={steps}", "numerics.cycles=1.0")
    openfoam_run(s, tmp_path).run(progress=False)
    h = _finished_with_balances(tmp_path, s)
    fig = cycle_figures(s, h)
    assert 0.0 < fig["efficiency"] < 1.0
    assert abs(fig["energy_balance_error"]) < LOOP_BALANCE


@openfoam
def test_reynolds_number_one(tmp_path):
    """omega = 200 pi rad/s, mu = 0.03 Pa s: Re = rho |A| omega H / mu = 1.0, ten times the
    reference's largest (fluid inertia no longer negligible, the solid still quasi-static).
    A quarter cycle finishes with the balances (the work on the fluid now includes its
    kinetic energy)."""
    s = scene("loading.omega=628.3185307179587", "fluid.mu=0.03")
    from orchestrator.problem.pi_groups import pi_groups

    assert pi_groups(s).reynolds == pytest.approx(1.0, rel=0.03)
    openfoam_run(s, tmp_path).run(progress=False)
    _finished_with_balances(tmp_path, s)


@openfoam
def test_nearly_incompressible_matrix(tmp_path):
    """Matrix nu = 0.4999 (bulk/shear modulus 5000): a quarter cycle finishes with the
    balances; the matrix elements keep their volume within 0.1 % (measured 2.6e-4)."""
    s = scene("matrix.nu=0.4999")
    openfoam_run(s, tmp_path).run(progress=False)
    h = _finished_with_balances(tmp_path, s)
    assert np.nanmin(h["j_min_matrix"]) > 0.999 and np.nanmax(h["j_max_matrix"]) < 1.001


@openfoam
def test_smallest_omega_mu(tmp_path):
    """omega*mu = 0.1 pi Pa (mu = 0.005 Pa s at omega = 20 pi rad/s, 900 times below the
    reference): a quarter cycle finishes with the balances. (The large end, 1000 pi Pa,
    closes the cavity: the slow test below.)"""
    s = scene("fluid.mu=0.005")
    openfoam_run(s, tmp_path).run(progress=False)
    _finished_with_balances(tmp_path, s)


# --------------------------------------------------------------------------- slow


@openfoam
@pytest.mark.slow
def test_sigma_over_four_decades_of_omega_mu(tmp_path):
    """1.25 cycles at omega*mu = 0.1 pi, pi, 10 pi, 100 pi Pa: each finishes with the
    balances, 0 <= Sigma <= 1 and the loop-area energy balance within 3 % of the input.
    At the low end the fluid is a small viscous perturbation of the elastic cell, so Sigma
    grows in proportion to omega*mu: Sigma(pi) / Sigma(0.1 pi) = 10 within 5 % (measured
    on the draft mesh: Sigma = 8.4e-4, 8.3e-3, 0.080, 0.545)."""
    sigma = []
    for mu in (0.005, 0.05, 0.5, 5.0):
        s = scene(f"fluid.mu={mu}", "numerics.cycles=1.25")
        openfoam_run(s, tmp_path / str(mu)).run(progress=False)
        fig = cycle_figures(s, _finished_with_balances(tmp_path / str(mu), s, **SLOW_BALANCES))
        assert 0.0 <= fig["efficiency"] <= 1.0
        assert abs(fig["energy_balance_error"]) < 0.03
        sigma.append(fig["efficiency"])
    assert sigma[1] / sigma[0] == pytest.approx(10.0, rel=0.05)
    assert sigma == sorted(sigma)


@openfoam
@pytest.mark.slow
@pytest.mark.parametrize("amplitude", [-0.0125, -0.02, -0.03, -0.05])
def test_at_omega_mu_1000pi_the_exit_closes_in_the_loading_half(tmp_path, amplitude):
    """omega*mu = 1000 pi Pa (mu = 50 Pa s): the fluid holds the walls open at mid-length
    and the matrix it displaces closes them at the exit (pressure 0) before the load peaks,
    even at the reference amplitude (measured on the draft mesh: step 10, 7, 5, 4 of 24
    for A/H = -0.0125, -0.02, -0.03, -0.05). Status closed with where and when, never a
    fluid failure, and no wall at the limit handed to the fluid."""
    s = scene(f"loading.amplitude_ratio={amplitude}", MU_OMEGA_MU_1000PI, "numerics.cycles=0.5")
    with pytest.raises(RunFailed, match="cavity side walls at the exit") as err:
        openfoam_run(s, tmp_path).run(progress=False)
    assert "contact is not modelled" in str(err.value)
    out = summary(tmp_path)
    assert out["status"] == "closed" and out["closure_max"] < CLOSURE_LIMIT
    assert out["closed_at"]["omega_t"] < math.pi


@openfoam
@pytest.mark.slow
def test_many_steps_per_cycle(tmp_path):
    """144 steps per cycle over 1.25 cycles: finished, balances, loop-area energy balance
    within 3 %; Sigma converges in the time step at least at first order (the fluid's
    implicit Euler): |Sigma(12) - Sigma(144)| >= 2 |Sigma(24) - Sigma(144)| (measured on
    the draft mesh: Sigma = 0.472, 0.511, 0.534 at 12, 24, 144 steps: ratio 2.7)."""
    sigma = {}
    for steps in (144, 24, 12):
        s = scene(f"numerics.steps_per_cycle={steps}", "numerics.cycles=1.25")
        openfoam_run(s, tmp_path / str(steps)).run(progress=False)
        fig = cycle_figures(s, _finished_with_balances(tmp_path / str(steps), s, **SLOW_BALANCES))
        assert abs(fig["energy_balance_error"]) < 0.03
        sigma[steps] = fig["efficiency"]
    assert abs(sigma[12] - sigma[144]) >= 2.0 * abs(sigma[24] - sigma[144])
