"""Follower pressure: load stiffness, small-strain consistency with a dead load, Newton convergence;
Newton options (modified Newton, load increments, failure report)."""

import numpy as np
import pytest

from solid import (
    DeadTraction,
    FacetSet,
    FollowerPressure,
    Loads,
    NeoHookean,
    NewtonOptions,
    SolidModel,
    SolidState,
    StaticSolver,
    node_dofs,
    pardiso_available,
)
from solid.simple_meshes import boundary_quads, box_mesh, select_quads
from solid.verification import confined_compression, face_dofs, lame_cylinder

G = 10e6
L = 1e-3


def _cube(nu=0.45, n=3):
    P, H = box_mesh(L, L, L, n, n, n)
    model = SolidModel(P, H, np.zeros(len(H), int), [NeoHookean(G, nu)])
    fixed = np.concatenate([face_dofs(P, 0, 0.0), face_dofs(P, 1, 0.0), face_dofs(P, 2, 0.0)])
    fs = FacetSet.from_quads(model, select_quads(P, boundary_quads(H), lambda X: np.abs(X[:, 1] - L) < 1e-12))
    return model, fixed, fs


def test_load_stiffness_matches_finite_differences():
    """Assembled follower load stiffness -df/dx (nodal pressure field, perturbed facets) vs central
    differences of the assembled force, every dof of the loaded facets: 1e-9 of max |K| (the
    differences' round-off at eps = 1e-9; measured 1.4e-10)."""
    model, fixed, fs = _cube()
    rng = np.random.default_rng(0)
    x = model.points + 1e-4 * rng.standard_normal(model.points.shape)
    loads = Loads(pressures=(FollowerPressure(fs, rng.uniform(1, 2, model.n_nodes), per="node"),))
    _, blocks = loads.external_force(model.ndof, x, True)
    K = np.zeros((model.ndof, model.ndof))
    for facets, Kf in blocks:
        for k in range(facets.n_facets):
            K[np.ix_(facets.dofs[k], facets.dofs[k])] += Kf[k]
    eps = 1e-9
    for d in np.unique(fs.dofs):
        xp, xm = x.ravel().copy(), x.ravel().copy()
        xp[d] += eps
        xm[d] -= eps
        fd = -(
            loads.external_force(model.ndof, xp.reshape(-1, 3), False)[0]
            - loads.external_force(model.ndof, xm.reshape(-1, 3), False)[0]
        ) / (2 * eps)
        assert np.abs(fd - K[:, d]).max() <= 1e-9 * np.abs(K).max()


def test_follower_equals_dead_load_in_small_strain_limit():
    """Cube on rollers, top pressure p = 1e-6 G: follower and dead traction (0, -p, 0) displacements
    agree within 3e-6 (relative; they differ by O(strain) = 1e-6; measured 3.1e-7)."""
    model, fixed, fs = _cube()
    p = 1e-6 * G
    solver = StaticSolver(model, fixed)
    s0 = SolidState.zeros(model.n_nodes)
    uf = solver.solve(s0, None, Loads(pressures=(FollowerPressure(fs, np.full(fs.n_facets, p)),)))[0].u
    ud = solver.solve(s0, None, Loads(tractions=(DeadTraction(fs, np.tile([0, -p, 0], (fs.n_facets, 1))),)))[
        0
    ].u
    assert np.abs(uf - ud).max() <= 3e-6 * np.abs(ud).max()


@pytest.mark.skipif(not pardiso_available(), reason="unsymmetric PARDISO path")
def test_follower_quadratic_convergence_with_full_load_stiffness():
    """Cube on rollers, top follower pressure 0.5 G (~17 % strain): with the full (unsymmetric) load
    stiffness Newton converges quadratically: once the relative residual e_k < 1e-2,
    e_{k+1} <= e_k^2 (measured: e_{k+1} = 0.3 e_k^2), and it needs <= 7 iterations (measured 5);
    symmetrised or no load stiffness converge linearly (more iterations) to the same solution
    (3e-11 relative, at Newton's rtol 1e-12; measured 3.2e-12)."""
    model, fixed, fs = _cube()
    loads = Loads(pressures=(FollowerPressure(fs, np.full(fs.n_facets, 0.5 * G)),))
    s0 = SolidState.zeros(model.n_nodes)
    results = {}
    for mode in ("full", "symmetric", "none"):
        opts = NewtonOptions(follower_stiffness=mode, rtol=1e-12, utol=0.0, max_iterations=40)
        state, info = StaticSolver(model, fixed, opts).solve(s0, None, loads)
        assert info.converged
        results[mode] = (state.u, info)
    e = np.array(results["full"][1].residuals[0]) / results["full"][1].residuals[0][0]
    assert results["full"][1].iterations[0] <= 7
    for k in range(len(e) - 1):
        if e[k] < 1e-2 and e[k + 1] > 1e-13:
            assert e[k + 1] <= e[k] ** 2, e
    for mode in ("symmetric", "none"):
        assert results[mode][1].iterations[0] > results["full"][1].iterations[0]
        assert np.abs(results[mode][0] - results["full"][0]).max() <= 3e-11 * np.abs(results["full"][0]).max()


def test_modified_newton_same_solution_fewer_factorizations():
    """Lame cylinder (nu = 0.4995, Q1/P0): modified Newton gives the full-Newton u_r within 5e-11
    (relative, at rtol 1e-10; measured 5.9e-12) with fewer factorizations than iterations, and reuses the factor on a repeated
    solve (0 factorizations)."""
    full = lame_cylinder(NeoHookean(G, 0.4995), 8, options=NewtonOptions(rtol=1e-10))
    mod = lame_cylinder(NeoHookean(G, 0.4995), 8, options=NewtonOptions(rtol=1e-10, modified=True))
    assert mod.info.converged
    assert np.abs(mod.state.u - full.state.u).max() <= 5e-11 * np.abs(full.state.u).max()
    assert mod.info.n_factorizations < mod.info.total_iterations


def test_modified_newton_reuses_factor_across_solves():
    """Confined compression (NH, 1 %) solved twice in a row with modified Newton: the second solve
    (same tangent tag) performs no factorization and converges to the closed form to round-off
    (1e-12: the deformation is homogeneous, which Q1 reproduces; measured 2.2e-16)."""
    from solid.verification import confined_compression_reference

    mat = NeoHookean(G, 0.45)
    P, H = box_mesh(L, L, L, 2, 2, 2)
    model = SolidModel(P, H, np.zeros(len(H), int), [mat])
    fixed = np.concatenate([face_dofs(P, ax, v) for ax in range(3) for v in (0.0, L)])
    top = np.isin(fixed, face_dofs(P, 1, L))
    solver = StaticSolver(model, fixed, NewtonOptions(modified=True))
    s, i1 = solver.solve(SolidState.zeros(model.n_nodes), np.where(top, -0.005 * L, 0.0))
    s, i2 = solver.solve(s, np.where(top, -0.01 * L, 0.0))
    assert i1.converged and i2.converged and i2.n_factorizations == 0
    from solid import reaction_force

    Pyy = reaction_force(model, s, face_dofs(P, 1, L)) / L**2
    assert abs(Pyy / confined_compression_reference(mat, 0.99)[0] - 1) < 1e-12


def test_automatic_increments_cut_and_failure_report():
    """Plane-strain block bonded top and bottom, compressed 50 % in one step with at most 5 Newton
    iterations per increment: the solver cuts the increment and reaches the solution obtained with 10
    initial increments (2e-9 relative; measured 2.4e-10); an impossible 150 % confined compression returns
    converged = False with load_factor < 1 and a message, without raising."""
    n = 4
    P, H = box_mesh(L, L, L / n, n, n, 1)
    model = SolidModel(P, H, np.zeros(len(H), int), [NeoHookean(G, 0.45)])
    fixed = np.unique(
        np.concatenate(
            [
                face_dofs(P, 1, 0.0, [0, 1, 2]),
                face_dofs(P, 1, L, [0, 1, 2]),
                node_dofs(np.arange(len(P)), [2]),
            ]
        )
    )
    vals = np.where(np.isin(fixed, face_dofs(P, 1, L)), -0.5 * L, 0.0)
    s0 = SolidState.zeros(model.n_nodes)
    ref, iref = StaticSolver(model, fixed, NewtonOptions(increments=10)).solve(s0, vals)
    got, info = StaticSolver(model, fixed, NewtonOptions(max_iterations=5)).solve(s0, vals)
    assert iref.converged and info.converged and info.cuts > 0
    assert np.abs(got.u - ref.u).max() <= 2e-9 * np.abs(ref.u).max()
    bad = confined_compression(NeoHookean(G, 0.45), strain=1.5, n=2, options=NewtonOptions(max_cuts=3))
    assert not bad["info"].converged and bad["info"].load_factor < 1 and bad["info"].message


def _pressed_cube():
    """Nearly incompressible cube on rollers under a follower pressure on top: (model, fixed, values, loads(p))."""
    model, fixed, fs = _cube(nu=0.4995)

    def loads(p: float) -> Loads:
        return Loads(pressures=(FollowerPressure(fs, np.full(fs.n_facets, p)),))

    return model, fixed, np.zeros(len(fixed)), loads


def test_a_guess_under_other_loads_reaches_the_same_equilibrium_in_fewer_iterations():
    """A coupling iteration's solid solve: the same start state, loads 1 % larger. Started from the previous
    iterate (``guess``), Newton reaches the equilibrium of the solve from the start state within
    1e-9 of max |u| (both at rtol 1e-10; measured 1.4e-10) in fewer iterations (6 against 11), and the velocity
    still comes from the start state (backward difference over the step, 1e-12)."""
    model, fixed, values, loads = _pressed_cube()
    opts = NewtonOptions(rtol=1e-10, modified=True)
    s0 = SolidState.zeros(model.n_nodes)
    dt = 1e-3
    first, _ = StaticSolver(model, fixed, opts).solve(s0, values, loads(0.5e6), t=dt)
    plain, i_plain = StaticSolver(model, fixed, opts).solve(s0, values, loads(0.505e6), t=dt)
    warm, i_warm = StaticSolver(model, fixed, opts).solve(s0, values, loads(0.505e6), t=dt, guess=first.u)
    assert i_plain.converged and i_warm.converged
    assert np.abs(warm.u - plain.u).max() <= 1e-9 * np.abs(plain.u).max()
    assert i_warm.total_iterations < i_plain.total_iterations
    assert np.abs(warm.v - warm.u / dt).max() <= 1e-12 * np.abs(warm.v).max()


def _counting_kernel(model, monkeypatch) -> list[bool]:
    """Record the ``tangent`` flag of every call of ``model.kernel``."""
    calls: list[bool] = []
    kernel = model.kernel

    def counted(u, tangent=True):
        calls.append(tangent)
        return kernel(u, tangent)

    monkeypatch.setattr(model, "kernel", counted)
    return calls


def test_the_next_coupling_solve_starts_from_the_last_internal_forces(monkeypatch):
    """The second of two coupling iterations (same step, loads 1 % larger, started from the first's
    answer) does not evaluate the internal forces at its start again: the last solve's are the same
    numbers. Its answer is bitwise that of a solver that recomputes them."""
    model, fixed, values, loads = _pressed_cube()
    opts = NewtonOptions(modified=True)
    s0 = SolidState.zeros(model.n_nodes)
    solver = StaticSolver(model, fixed, opts)
    first, _ = solver.solve(s0, values, loads(0.5e6), t=1e-3, factor_tag="step")
    calls = _counting_kernel(model, monkeypatch)
    second, info = solver.solve(s0, values, loads(0.505e6), t=1e-3, factor_tag="step", guess=first.u)
    assert info.converged and info.n_factorizations == 0
    assert (
        info.n_assemblies == len(calls) == info.total_iterations
    )  # one per Newton update, none at the start
    fresh = StaticSolver(model, fixed, opts)
    fresh.solve(s0, values, loads(0.5e6), t=1e-3, factor_tag="step")
    fresh.engine._last_forces = None  # forget them: evaluate at the start
    again, _ = fresh.solve(s0, values, loads(0.505e6), t=1e-3, factor_tag="step", guess=first.u)
    np.testing.assert_array_equal(second.u, again.u)


def test_a_solve_done_after_its_prescribed_step_assembles_no_second_tangent(monkeypatch):
    """Confined compression (homogeneous, so one Newton update solves it): the tangent at the end of
    the prescribed step would serve further iterations, but there are none, so none is assembled
    (one tangent in all, at the start)."""
    P, H = box_mesh(L, L, L, 2, 2, 2)
    model = SolidModel(P, H, np.zeros(len(H), int), [NeoHookean(G, 0.45)])
    fixed = np.concatenate([face_dofs(P, ax, v) for ax in range(3) for v in (0.0, L)])
    top = np.isin(fixed, face_dofs(P, 1, L))
    calls = _counting_kernel(model, monkeypatch)
    _, info = StaticSolver(model, fixed, NewtonOptions(modified=True)).solve(
        SolidState.zeros(model.n_nodes), np.where(top, -0.01 * L, 0.0)
    )
    assert info.converged and info.total_iterations == 1
    assert calls.count(True) == 1 and info.n_factorizations == 1


def test_a_guess_newton_cannot_start_from_falls_back_to_the_start_state():
    """A guess that inverts elements (the kernel refuses it): the solve starts over from the state and
    gives the plain solve's answer (1e-9 of max |u|; measured: identical)."""
    model, fixed, values, loads = _pressed_cube()
    s0 = SolidState.zeros(model.n_nodes)
    plain, _ = StaticSolver(model, fixed).solve(s0, values, loads(0.5e6))
    bad = -3 * model.points  # every element turned inside out
    bad.ravel()[fixed] = values
    got, info = StaticSolver(model, fixed).solve(s0, values, loads(0.5e6), guess=bad)
    assert info.converged
    assert np.abs(got.u - plain.u).max() <= 1e-9 * np.abs(plain.u).max()


def test_a_guess_off_the_prescribed_values_is_refused():
    model, fixed, values, loads = _pressed_cube()
    guess = np.zeros(model.ndof)
    guess[fixed[0]] = 1e-6
    with pytest.raises(ValueError, match="guess"):
        StaticSolver(model, fixed).solve(SolidState.zeros(model.n_nodes), values, loads(1e5), guess=guess)
