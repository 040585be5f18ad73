"""The sparse LU of the Newton systems (experts.mcp.lu): accuracy, refactorisation, pivot changes, failures."""

from __future__ import annotations

import shutil

import casadi as ca
import numpy as np
import pytest

from experts.mcp.lu import PluginSolver, SparseLU, column_order, load_library, plugin_function

pytestmark = pytest.mark.skipif(shutil.which("gcc") is None, reason="gcc not available")


def kkt_like(rng: np.random.Generator, n_primal: int = 30, n_dual: int = 20) -> np.ndarray:
    """An unsymmetric saddle-point matrix ``[[Q, Gᵀ], [D G, E]]`` whose dual block has zeros on the diagonal.

    Like the Newton matrices of a game's KKT system: no static pivot order on the diagonal exists.
    """
    Q = np.diag(rng.uniform(0.5, 2.0, n_primal)) + 0.2 * rng.standard_normal((n_primal, n_primal))
    Q[rng.random((n_primal, n_primal)) < 0.85] = 0.0
    np.fill_diagonal(Q, rng.uniform(0.5, 2.0, n_primal))
    G = rng.standard_normal((n_dual, n_primal))
    G[rng.random(G.shape) < 0.85] = 0.0
    G[np.arange(n_dual), rng.choice(n_primal, n_dual, replace=False)] = 1.0  # full row rank
    D = np.diag(rng.uniform(0.2, 1.0, n_dual))
    E = np.diag(np.where(rng.random(n_dual) < 0.5, 0.0, rng.uniform(0.1, 1.0, n_dual)))
    return np.block([[Q, G.T], [D @ G, E]])


def bound(matrix: np.ndarray) -> tuple[SparseLU, np.ndarray, np.ndarray, ca.Sparsity]:
    """A SparseLU over the pattern of ``matrix`` (plus the diagonal), with its bound arrays filled."""
    pattern = ca.sparsify(ca.DM(matrix)).sparsity() + ca.Sparsity.diag(matrix.shape[0])
    values, rhs = np.zeros(pattern.nnz()), np.zeros(matrix.shape[0])
    library = load_library()
    assert library is not None
    lu = SparseLU(pattern, values, rhs, library)
    set_values(values, pattern, matrix)
    return lu, values, rhs, pattern


def set_values(values: np.ndarray, pattern: ca.Sparsity, matrix: np.ndarray) -> None:
    values[:] = np.asarray(ca.DM(ca.project(ca.DM(matrix), pattern)).nonzeros())


def test_solves_an_unsymmetric_saddle_point_system() -> None:
    rng = np.random.default_rng(0)
    matrix = kkt_like(rng)
    lu, _, rhs, _ = bound(matrix)
    b = rng.standard_normal(matrix.shape[0])
    rhs[:] = b
    assert lu.solve()
    np.testing.assert_allclose(matrix @ rhs, b, atol=1e-12 * np.abs(b).max())
    np.testing.assert_allclose(rhs, np.linalg.solve(matrix, b), rtol=1e-9, atol=1e-12)
    assert lu.counts["factor"] == 1 and lu.counts["refactor"] == 0


def test_refactorises_nearby_matrices_and_refactors_when_the_pivots_fail() -> None:
    rng = np.random.default_rng(1)
    matrix = kkt_like(rng)
    lu, values, rhs, pattern = bound(matrix)
    rhs[:] = 1.0
    assert lu.solve()
    for k in range(5):  # small relative perturbations keep the pivot order
        nearby = matrix * (1.0 + 1e-3 * rng.standard_normal(matrix.shape))
        set_values(values, pattern, nearby)
        b = rng.standard_normal(matrix.shape[0])
        rhs[:] = b
        assert lu.solve()
        np.testing.assert_allclose(nearby @ rhs, b, atol=1e-11 * np.abs(b).max())
        assert lu.counts == {"factor": 1, "refactor": k + 1, "refine": lu.counts["refine"]}
    # zero a pivot of the current order (a diagonal entry the factorisation kept): the refactorisation must
    # reject it and the solve still be exact
    changed = matrix.copy()
    changed[: matrix.shape[0] // 2, : matrix.shape[0] // 2] *= 1e-12
    set_values(values, pattern, changed)
    b = rng.standard_normal(matrix.shape[0])
    rhs[:] = b
    assert lu.solve()
    np.testing.assert_allclose(rhs, np.linalg.solve(changed, b), rtol=1e-7, atol=1e-10)
    assert lu.counts["factor"] == 2


def test_reset_gives_a_fresh_factorisation_with_the_same_solution() -> None:
    rng = np.random.default_rng(2)
    matrix = kkt_like(rng)
    lu, values, rhs, pattern = bound(matrix)
    b = rng.standard_normal(matrix.shape[0])
    rhs[:] = b
    assert lu.solve()
    first = rhs.copy()
    set_values(values, pattern, matrix * 1.01)
    rhs[:] = b
    assert lu.solve()
    set_values(values, pattern, matrix)
    lu.reset()
    rhs[:] = b
    assert lu.solve()
    np.testing.assert_array_equal(rhs, first)  # bitwise: a reset solve does not depend on earlier solves
    assert lu.counts["factor"] == 2


def test_grows_its_factors_beyond_the_initial_capacity() -> None:
    rng = np.random.default_rng(3)
    n = 120
    matrix = np.where(rng.random((n, n)) < 0.12, rng.standard_normal((n, n)), 0.0) + 4.0 * np.eye(n)
    lu, _, rhs, pattern = bound(matrix)
    b = rng.standard_normal(n)
    rhs[:] = b
    assert lu.solve()
    assert lu.fill > 4 * pattern.nnz() + 2 * n  # more than the first allocation
    np.testing.assert_allclose(matrix @ rhs, b, atol=1e-10 * np.abs(b).max())


def test_explicit_zeros_in_the_pattern_are_exact_in_factorisation_and_refactorisation() -> None:
    """Rows of inactive constraints keep their pattern but only their diagonal is nonzero: the eliminations skip
    the zeros. Rows turn inactive from one matrix to the next (entries become exact zeros) while the pivots hold
    (accepted refactorisations), and every solution must be the dense one's."""
    rng = np.random.default_rng(0)
    matrix = kkt_like(rng, 30, 20)
    full = ca.sparsify(ca.DM(matrix)).sparsity() + ca.Sparsity.diag(50)
    values, rhs = np.zeros(full.nnz()), np.zeros(50)
    library = load_library()
    assert library is not None
    lu = SparseLU(full, values, rhs, library)
    candidates = rng.permutation(np.arange(30, 50))
    for inactive in (candidates[:0], candidates[:3], candidates[:6], candidates[:9]):
        current = matrix.copy()
        current[inactive, :] = 0.0  # unit rows
        current[inactive, inactive] = 1.0
        set_values(values, full, current)
        b = rng.standard_normal(50)
        b[rng.choice(50, 10, replace=False)] = 0.0  # zeros in the right-hand side as well
        rhs[:] = b
        assert lu.solve()
        np.testing.assert_allclose(rhs, np.linalg.solve(current, b), rtol=1e-9, atol=1e-12)
    assert lu.counts["factor"] == 1 and lu.counts["refactor"] == 3  # the refactorisations were used


@pytest.mark.parametrize("bad", [np.nan, np.inf])
@pytest.mark.parametrize("refactorise", [False, True])
def test_a_non_finite_entry_fails_even_where_it_meets_only_zeros(bad: float, refactorise: bool) -> None:
    """In an upper-triangular matrix the entry above the diagonal multiplies a zero of the solution: the
    eliminations never form NaN from it, so the solver must refuse the matrix itself."""
    matrix = np.array([[1.0, 2.0], [0.0, 1.0]])
    lu, values, rhs, pattern = bound(matrix)
    rhs[:] = (5.0, 0.0)
    assert lu.solve() and np.allclose(rhs, (5.0, 0.0))
    if not refactorise:
        lu.reset()
    matrix[0, 1] = bad
    set_values(values, pattern, matrix)
    rhs[:] = (5.0, 0.0)
    assert not lu.solve()
    matrix[0, 1] = 2.0
    set_values(values, pattern, matrix)
    rhs[:] = (5.0, 1.0)
    assert lu.solve() and np.allclose(rhs, (3.0, 1.0))  # a finite matrix solves again


@pytest.mark.parametrize("kind", ["structural", "numerical", "nan"])
def test_singular_or_nan_matrices_fail_with_false(kind: str) -> None:
    rng = np.random.default_rng(4)
    matrix = kkt_like(rng, 10, 5)
    if kind == "structural":
        matrix[:, 3] = 0.0
        matrix[3, :] = 0.0
    elif kind == "numerical":
        matrix[:, 4] = matrix[:, 2]
    lu, values, rhs, pattern = bound(matrix)
    if kind == "structural":  # the column's only entry is its (zero) diagonal, which bound() adds to the pattern
        assert pattern.colind()[4] - pattern.colind()[3] == 1
    if kind == "nan":
        values[0] = np.nan
    rhs[:] = 1.0
    assert not lu.solve()


def test_column_order_is_a_permutation() -> None:
    pattern = ca.sparsify(ca.DM(kkt_like(np.random.default_rng(5)))).sparsity()
    order = column_order(pattern)
    assert sorted(order.tolist()) == list(range(pattern.size1()))


def test_invalid_arguments_are_rejected() -> None:
    library = load_library()
    assert library is not None
    square = ca.Sparsity.dense(3, 3)
    with pytest.raises(ValueError, match="sparsity must be square"):
        SparseLU(ca.Sparsity.dense(3, 2), np.zeros(6), np.zeros(3), library)
    with pytest.raises(ValueError, match="values must have shape"):
        SparseLU(square, np.zeros(8), np.zeros(3), library)
    with pytest.raises(ValueError, match="pivot_tol must be in"):
        SparseLU(square, np.zeros(9), np.zeros(3), library, pivot_tol=0.0)
    with pytest.raises(ValueError, match="static_tol must be in"):
        SparseLU(square, np.zeros(9), np.zeros(3), library, static_tol=0.5)
    with pytest.raises(ValueError, match="accept must be in"):
        SparseLU(square, np.zeros(9), np.zeros(3), library, accept=1.0)


def test_the_plugin_fallback_solves_the_same_system() -> None:
    rng = np.random.default_rng(6)
    matrix = kkt_like(rng)
    lu, values, rhs, pattern = bound(matrix)
    b = rng.standard_normal(matrix.shape[0])
    rhs[:] = b
    assert lu.solve()
    plugin_rhs = b.copy()
    plugin = PluginSolver(plugin_function("test_linsol", pattern, "qr"), values, plugin_rhs)
    assert plugin.solve()
    np.testing.assert_allclose(plugin_rhs, rhs, rtol=1e-9, atol=1e-12)


def test_pivots_carry_over_to_another_solver_of_the_same_pattern() -> None:
    rng = np.random.default_rng(7)
    matrix = kkt_like(rng)
    lu, _, rhs, pattern = bound(matrix)
    rhs[:] = 1.0
    assert lu.solve()
    pivots = lu.pivots()
    assert pivots is not None and all(not array.flags.writeable for array in pivots.arrays)
    other, other_values, other_rhs, _ = bound(matrix * (1.0 + 1e-3 * rng.standard_normal(matrix.shape)))
    assert other.load(pivots)
    b = rng.standard_normal(matrix.shape[0])
    other_rhs[:] = b
    assert other.solve()
    assert other.counts["factor"] == 0 and other.counts["refactor"] == 1  # no factorisation of its own
    np.testing.assert_allclose(systems_matrix(other_values, pattern) @ other_rhs, b, atol=1e-11 * np.abs(b).max())
    # pivots of another pattern are refused, and the next solve factorises
    small, _, small_rhs, _ = bound(kkt_like(rng, 10, 5))
    assert not small.load(pivots)
    small_rhs[:] = 1.0
    assert small.solve() and small.counts["factor"] == 1


def systems_matrix(values: np.ndarray, pattern: ca.Sparsity) -> np.ndarray:
    """The dense matrix of ``values`` in ``pattern``."""
    return np.asarray(ca.DM(pattern, values).full())
