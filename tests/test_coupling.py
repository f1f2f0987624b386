"""Picard acceleration on fixed-point problems whose solution is known.

The model problem H(x) = A x + b mimics the cavity's Dirichlet-Neumann coupling: the fluid
pushes back on the wall far harder than the wall's own compliance (strongly negative
eigenvalues of dH/dx), so plain Picard diverges (the incompressibility / added-mass
dilemma) and only the accelerations can converge.
"""

import numpy as np
import pytest

from orchestrator.coupling import (CouplingDivergence, CouplingOptions, IQNILS, make_accelerator,
                                   predict, solve_step)

N = 12


def stiff_problem(seed=0, lam_max=40.0):
    rng = np.random.default_rng(seed)
    q, _ = np.linalg.qr(rng.normal(size=(N, N)))
    lam = np.geomspace(0.2, lam_max, N)
    a = -(q * lam) @ q.T
    b = rng.normal(size=N)
    x_star = np.linalg.solve(np.eye(N) - a, b)
    return (lambda x: a @ x + b), x_star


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
    sols = [run(m, H, np.zeros(N), tolerance=1e-9, relaxation=0.7).x
            for m in ("constant", "aitken", "iqn-ils")]
    for s in sols[1:]:
        np.testing.assert_allclose(s, sols[0], rtol=1e-7)


def test_qr_filter_drops_dependent_columns():
    """Duplicate secant columns would make the least squares singular: the filter drops them."""
    acc = IQNILS(CouplingOptions(method="iqn-ils"))
    acc.begin_step()
    v = np.arange(1.0, N + 1)
    acc.v_cols, acc.w_cols = [v, 2 * v, v + 1e-14], [v, v, v]
    V, W = acc._columns()
    assert V.shape[1] == 1 and W.shape[1] == 1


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


def test_options_are_checked():
    with pytest.raises(ValueError, match="coupling method"):
        CouplingOptions(method="newton")
    with pytest.raises(ValueError, match="relaxation"):
        CouplingOptions(relaxation=1.5)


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
