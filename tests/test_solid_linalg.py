"""The sparse direct solver: Cholesky while the tangent is positive definite, Bunch-Kaufman
after, and the same solutions either way."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.sparse as sp

from solid.linalg import LinearSolver, pardiso_available

pytestmark = pytest.mark.skipif(not pardiso_available(), reason="pypardiso not importable")


def _laplacian(n: int, shift: float) -> sp.csr_matrix:
    """Upper triangle of the 1D Dirichlet Laplacian minus ``shift`` I: positive definite for
    shift < its smallest eigenvalue 2 - 2 cos(pi / (n + 1)), indefinite above."""
    main = np.full(n, 2.0 - shift)
    return sp.csr_matrix(sp.diags([main, -np.ones(n - 1)], [0, 1]))


def _full(upper: sp.csr_matrix) -> sp.csr_matrix:
    return (upper + sp.triu(upper, k=1).T).tocsr()


def test_a_positive_definite_matrix_is_factored_by_cholesky_to_round_off():
    A = _laplacian(200, 0.0)
    b = np.linspace(1.0, 2.0, 200)
    lin = LinearSolver(symmetric=True, backend="pardiso")
    lin.factorize(A)
    assert lin.mtype == 2
    assert np.linalg.norm(_full(A) @ lin.solve(b) - b) <= 1e-10 * np.linalg.norm(b)


def test_a_solve_is_one_substitution_without_iterative_refinement():
    """MKL's default refines every solve twice (three substitutions); the solver refines only
    after perturbed pivots. Unrefined, the residual stays within round-off of a backward
    stable solve: condition number 1.6e4 x machine epsilon = 3.6e-12 (measured 1.1e-12)."""
    A = _laplacian(200, 0.0)
    b = np.linspace(1.0, 2.0, 200)
    lin = LinearSolver(symmetric=True, backend="pardiso")
    lin.factorize(A)
    x = lin.solve(b)
    assert lin.refinement_steps == 0
    assert np.linalg.norm(_full(A) @ x - b) <= 3.6e-12 * np.linalg.norm(b)


def test_a_right_hand_side_of_another_dtype_is_solved_as_float64():
    """PARDISO takes the buffer as float64 whatever its dtype; an int8 or int64 vector (an
    int8 zero vector is what scipy's LinearOperator probes a matvec with) gives the float
    solution, to round-off, instead of reading past the array."""
    A = _laplacian(200, 0.0)
    lin = LinearSolver(symmetric=True, backend="pardiso")
    lin.factorize(A)
    ones = np.ones(200)
    ref = lin.solve(ones)
    np.testing.assert_array_equal(lin.solve(np.zeros(200, dtype=np.int8)), np.zeros(200))
    np.testing.assert_allclose(
        lin.solve(np.ones(200, dtype=np.int64)), ref, rtol=0, atol=1e-15 * np.abs(ref).max()
    )


def test_an_indefinite_matrix_gets_the_indefinite_factorization_and_the_next_definite_one_cholesky():
    """Shifted past its third eigenvalue, the matrix has three negative ones: Cholesky fails,
    the solver factors it as symmetric indefinite and solves it to round-off (relative
    1e-10 with condition number ~1e3 here). The next, definite, matrix of the same pattern
    gets Cholesky again with the identical solution a fresh solver gives (the choice depends
    on the matrix alone, so a resumed run repeats the straight run's arithmetic)."""
    n = 200
    shift = 2 - 2 * np.cos(3.5 * np.pi / (n + 1))
    b = np.linspace(1.0, 2.0, n)
    lin = LinearSolver(symmetric=True, backend="pardiso")
    lin.factorize(_laplacian(n, shift))
    assert lin.mtype == -2
    x = lin.solve(b)
    assert np.linalg.norm(_full(_laplacian(n, shift)) @ x - b) <= 1e-10 * np.linalg.norm(b)
    lin.factorize(_laplacian(n, 0.0))
    assert lin.mtype == 2
    fresh = LinearSolver(symmetric=True, backend="pardiso")
    fresh.factorize(_laplacian(n, 0.0))
    np.testing.assert_array_equal(lin.solve(b), fresh.solve(b))
