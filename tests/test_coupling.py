"""Picard acceleration on fixed-point problems whose solution is known.

The model problem H(x) = A x + b mimics the cavity's Dirichlet-Neumann coupling: the fluid
pushes back on the wall far harder than the wall's own compliance (strongly negative
eigenvalues of dH/dx), so plain Picard diverges (the incompressibility / added-mass
dilemma) and only the accelerations can converge.
"""

import numpy as np
import pytest

from orchestrator.coupling import (
    CouplingDivergence,
    CouplingOptions,
    Evaluation,
    make_accelerator,
    predict,
    solve_step,
)
from orchestrator.coupling.accelerators import qr2_filter

N = 12


def stiff_matrix(seed=0, lam_max=40.0):
    """A random symmetric dH/dx with eigenvalues -lam_max..-0.2, and a right-hand side."""
    rng = np.random.default_rng(seed)
    q, _ = np.linalg.qr(rng.normal(size=(N, N)))
    return -(q * np.geomspace(0.2, lam_max, N)) @ q.T, rng.normal(size=N)


def stiff_problem(seed=0, lam_max=40.0):
    a, b = stiff_matrix(seed, lam_max)
    return (lambda x: a @ x + b), np.linalg.solve(np.eye(N) - a, b)


def run(method, operator, x0, **kw):
    opts = CouplingOptions(method=method, **kw)
    return solve_step(operator, x0, make_accelerator(opts), opts)


def test_plain_picard_diverges_on_the_stiff_problem_and_says_so():
    """Relaxation 0.5 cannot damp eigenvalue -40: divergence reported with its history."""
    H, _ = stiff_problem()
    with pytest.raises(CouplingDivergence, match="relative residuals per iteration"):
        run("constant", H, np.zeros(N), relaxation=0.5, max_iterations=200)


def test_iqn_ils_solves_a_linear_problem_in_at_most_n_plus_2_iterations():
    """On a linear map IQN-ILS is a Krylov method: exact after <= N+1 secant updates."""
    H, x_star = stiff_problem()
    res = run("iqn-ils", H, np.zeros(N), tolerance=1e-10, reuse_steps=0)
    assert res.iterations <= N + 2
    np.testing.assert_allclose(res.x, x_star, rtol=1e-8)


def test_iqn_ils_reuse_of_past_steps_cuts_iterations():
    """Same Jacobian, new right-hand sides: with columns reused, later steps need <= 3 its."""
    rng = np.random.default_rng(1)
    a = -np.diag(np.geomspace(0.2, 40.0, N))
    opts = CouplingOptions(method="iqn-ils", tolerance=1e-10, reuse_steps=4)
    acc = make_accelerator(opts)
    counts = []
    for step in range(4):
        b = rng.normal(size=N)
        res = solve_step(lambda x: a @ x + b, np.zeros(N), acc, opts)
        np.testing.assert_allclose(res.x, np.linalg.solve(np.eye(N) - a, b), rtol=1e-8)
        counts.append(res.iterations)
    assert counts[0] >= N and max(counts[1:]) <= 3


def test_aitken_solves_a_scalar_dominated_problem():
    """Aitken is the secant method along r: on H(x) = -k x + b it converges in 3 iterations."""
    b = np.linspace(1, 2, N)
    res = run("aitken", lambda x: -30.0 * x + b, np.zeros(N), tolerance=1e-12)
    assert res.iterations <= 3
    np.testing.assert_allclose(res.x, b / 31.0, rtol=1e-10)


def test_all_methods_agree_on_a_contractive_nonlinear_problem():
    """Each method converges to the same fixed point within its tolerance."""
    H = lambda x: 0.5 * np.cos(x) - 0.3 * x
    sols = [
        run(m, H, np.zeros(N), tolerance=1e-9, relaxation=0.7).x for m in ("constant", "aitken", "iqn-ils")
    ]
    for s in sols[1:]:
        np.testing.assert_allclose(s, sols[0], rtol=1e-7)


def test_qr2_filter_drops_dependent_columns_and_factorises_the_rest():
    """Newest first: 2v and v + 1e-14 add no direction to v and go; the kept columns
    factorise as Q R with orthonormal Q (to round-off, 1e-14)."""
    rng = np.random.default_rng(3)
    v, u = np.arange(1.0, N + 1), rng.normal(size=N)
    V = np.column_stack([v, 2 * v, u, v + 1e-14])
    keep, Q, R = qr2_filter(V, 1e-3, 50)
    assert keep.tolist() == [0, 2]
    np.testing.assert_allclose(Q @ R, V[:, keep], atol=1e-14 * np.abs(V).max())
    np.testing.assert_allclose(Q.T @ Q, np.eye(2), atol=1e-14)


def test_qr2_filter_keeps_a_small_new_column_that_adds_a_direction():
    """Near convergence the newest secant column is tiny: 1e-6 of the others. Its
    orthogonal part is 0.6 of its own norm, so QR2 keeps it (a threshold relative to the
    whole matrix, eps |R|_2 with eps = 1e-3, would drop it: 1e-6 < 1e-3 |R|_2)."""
    rng = np.random.default_rng(4)
    big = rng.normal(size=(N, 3))
    small = 1e-6 * (0.8 * big[:, 0] / np.linalg.norm(big[:, 0]) + 0.6 * np.eye(N)[:, 0])
    keep = qr2_filter(np.column_stack([small, big]), 1e-3, 50)[0]
    assert 0 in keep.tolist()
    assert np.linalg.norm(small) < 1e-3 * np.linalg.norm(np.column_stack([small, big]), 2)


def test_qr2_filter_uses_at_most_max_columns_and_never_more_than_the_rows():
    rng = np.random.default_rng(5)
    V = rng.normal(size=(N, 3 * N))
    assert qr2_filter(V, 1e-3, 50)[0].size == N  # N independent directions at most
    assert qr2_filter(V, 1e-3, 5)[0].tolist() == [0, 1, 2, 3, 4]  # the newest five


def test_reused_columns_are_dropped_only_when_they_predict_worse_than_none():
    """Reused columns from x~ = A1 x + b (eigenvalues -40..-0.2) give the output change of a
    residual change as w = A1 (A1 - I)^-1 v, a factor 0.17..0.98 per eigenvector. On a
    secant pair of A1 itself they are exact (kept); on one of a different but like
    Jacobian (eigenvalues -400..-0.2) they are off by 27-49 % (measured), still better than
    no columns (100 %): kept. On one of x~ = 0.5 x (factor -1: the sign of the response
    reversed) they are worse than none: dropped."""
    rng = np.random.default_rng(6)
    a1, _ = stiff_matrix(0, 40.0)
    a_like, _ = stiff_matrix(5, 400.0)
    opts = CouplingOptions(method="iqn-ils", tolerance=1e-10, reuse_steps=4)
    acc = make_accelerator(opts)
    b = rng.normal(size=N)
    solve_step(lambda x: a1 @ x + b, np.zeros(N), acc, opts)
    acc.begin_step()
    for _ in range(3):
        dx = rng.normal(size=N)
        for a, hurt in ((a1, False), (a_like, False), (0.5 * np.eye(N), True)):
            # x~ = a x + b: a step dx changes x~ by a dx and r = x~ - x by (a - I) dx
            assert acc._reused_columns_hurt((a - np.eye(N)) @ dx, a @ dx) is hurt


def test_quasi_newton_history_round_trips_through_a_checkpoint():
    H, x_star = stiff_problem()
    opts = CouplingOptions(method="iqn-ils", tolerance=1e-10)
    acc = make_accelerator(opts)
    solve_step(H, np.zeros(N), acc, opts)
    restored = make_accelerator(opts)
    restored.load_state({k: v.copy() for k, v in acc.state().items()})
    a = solve_step(H, np.ones(N), acc, opts)
    b = solve_step(H, np.ones(N), restored, opts)
    assert a.iterations == b.iterations
    np.testing.assert_array_equal(a.x, b.x)


@pytest.mark.parametrize("order", [0, 1, 2])
def test_predictor_is_exact_for_polynomials_of_its_order(order):
    steps = [np.full(3, float(k) ** order) for k in range(4)]
    np.testing.assert_allclose(predict(steps[:3], order), steps[3])


def test_options_are_checked_with_one_line_errors_naming_the_key_and_range():
    from orchestrator.problem.fields import SceneError

    cases = [
        (dict(method="newton"), "coupling.method = 'newton' is not one of constant, aitken"),
        (dict(relaxation=1.5), r"coupling.relaxation = 1.5 is outside the valid range \(0, 1\]"),
        (dict(predictor_order=3), r"coupling.predictor_order = 3 .*\[0, 2\]"),
        (dict(filter_limit=1.0), r"coupling.filter_limit = 1.0 is outside .*\(0, 1\)"),
        (dict(convergence="absolute"), "coupling.absolute_tolerance = 0 must be > 0"),
        (dict(converge_on="pressure"), "coupling.converge_on = 'pressure' is not one of"),
    ]
    for kwargs, message in cases:
        with pytest.raises(SceneError, match=message) as err:
            CouplingOptions(**kwargs)
        assert "\n" not in str(err.value)


def _pressure_operator(a=-3.0, b=4.0, k=2.0):
    """x~ = a x + b, reporting p = k x: p's change lags x's residual by one iteration."""
    return lambda x: Evaluation(a * x + b, {"pressure": k * x})


def test_a_criterion_on_all_quantities_also_waits_for_the_reported_pressure():
    """With relaxation 1 and no columns yet, iteration 1 is Picard (x = 0 -> 4); the
    secant step of iteration 2 lands on the linear map's fixed point 1, evaluated in
    iteration 3, where x's residual is 0. p then changed by 2 |1 - 4| since iteration 2:
    the "all" test needs iteration 4 (p unchanged)."""
    H = _pressure_operator()
    counts = {}
    for on in ("interface", "all"):
        opts = CouplingOptions(
            tolerance=1e-10, relaxation=1.0, converge_on=on, convergence="relative", reuse_steps=0
        )
        res = solve_step(H, np.zeros(3), make_accelerator(opts), opts)
        np.testing.assert_allclose(res.x, 1.0, rtol=1e-12)
        np.testing.assert_allclose(res.quantities["pressure"], 2.0, rtol=1e-12)
        counts[on] = res.iterations
    assert counts == {"interface": 3, "all": 4}


def test_the_absolute_criterion_reads_the_interface_residual_norm():
    """x~ = 0.5 x + 1 from 0 with constant relaxation 1 (Picard): |r_k| = sqrt(3) 2^-(k-1);
    absolute 1e-3 holds first at k = 12 (|r| = 8.5e-4), relative 1e-3 (|r| / |x~| with
    |x~| ~ 2 sqrt(3)) at k = 10 (|r| = 3.38e-3 <= 3.46e-3)."""
    H = lambda x: 0.5 * x + 1.0
    its = {}
    for conv in ("absolute", "relative"):
        opts = CouplingOptions(
            method="constant", relaxation=1.0, convergence=conv, tolerance=1e-3, absolute_tolerance=1e-3
        )
        its[conv] = solve_step(H, np.zeros(3), make_accelerator(opts), opts).iterations
    assert its == {"absolute": 12, "relative": 10}


def test_a_size_floor_stops_a_step_near_a_zero_of_the_load_at_the_runs_accuracy():
    """x~ = 0.5 x + b + noise, the fixed point 2b ~ 1e-5 small beside the run's scale 1e-2,
    the operator's answer jittering by 1e-8 (a fluid converged to its own tolerance):
    relative to |x~| alone 1e-4 asks for 2e-9, below the jitter, and the step does not
    converge in 30 iterations; relative to max(|x~|, 1e-2) it converges in 3 (Picard then
    the secant step) to within 1e-6 of the fixed point: the run's tolerance x its scale."""
    rng = np.random.default_rng(3)
    b = 0.5e-5 * np.ones(4)
    H = lambda x: 0.5 * x + b + 1e-8 * rng.standard_normal(4)
    opts = CouplingOptions(tolerance=1e-4, convergence="relative", max_iterations=30, reuse_steps=0)
    with pytest.raises(CouplingDivergence, match="no convergence"):
        solve_step(H, np.zeros(4), make_accelerator(opts), opts)
    res = solve_step(H, np.zeros(4), make_accelerator(opts), opts, size_floor=1e-2)
    assert res.iterations == 3 and res.residuals[-1] <= 1e-4
    assert np.linalg.norm(res.x - 2 * b) <= 1e-6


def test_a_non_finite_reported_quantity_stops_the_step():
    H = lambda x: Evaluation(-x + 1.0, {"pressure": np.full(3, np.nan)})
    opts = CouplingOptions()
    with pytest.raises(CouplingDivergence, match="non-finite"):
        solve_step(H, np.zeros(3), make_accelerator(opts), opts)


def test_a_rejected_iterate_is_halved_towards_the_last_good_one():
    """An operator that cannot take |x| > 2 (as inverted fluid cells) makes the iteration
    backtrack (x = 4 -> 2); it still converges to the fixed point x* = 1."""
    from orchestrator.coupling import RejectedIterate

    rejected = []

    def H(x):
        if np.abs(x).max() > 2.0:
            rejected.append(x.copy())
            raise RejectedIterate("too far")
        return -3.0 * x + 4.0

    opts = CouplingOptions(method="iqn-ils", tolerance=1e-10, relaxation=1.0)
    res = solve_step(H, np.zeros(3), make_accelerator(opts), opts)
    np.testing.assert_allclose(res.x, 1.0, rtol=1e-9)
    assert len(rejected) == 1 and np.allclose(rejected[0], 4.0)


def test_a_rejected_first_iterate_is_a_divergence():
    from orchestrator.coupling import RejectedIterate

    def H(x):
        raise RejectedIterate("inverted cells")

    opts = CouplingOptions()
    with pytest.raises(CouplingDivergence, match="iterate 1 rejected"):
        solve_step(H, np.zeros(2), make_accelerator(opts), opts)
