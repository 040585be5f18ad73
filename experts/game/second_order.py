r"""Second-order check of an equilibrium: is each player's plan a strict local minimum of its own problem?

A converged MCP solution is a KKT point of both players' problems; the obstacle rows and the band's lower side
are nonconvex, so a KKT point can be a saddle of a player's problem (an interior-point method has no curvature
safeguard and may end there). For player ``i`` with its own variables ``y_i`` (the other player's plan frozen)
the second-order sufficient condition (Nocedal & Wright, *Numerical Optimization*, Thm. 12.6) asks

    Zᵀ ∇²_{y_i y_i} L_i Z ≻ 0,      Z a basis of the null space of the strongly active constraint gradients,

with ``L_i = J_i − μ_iᵀ h_i − λ_iᵀ g_i − (w_i ⊙ σ)ᵀ g``: the dynamics rows, the private and shared rows with a
positive multiplier and the slack bounds with a positive dual. Weakly active rows (zero multiplier) are left
free, which makes the test stronger than needed, never weaker. A positive least eigenvalue for both players
means the solution is a local generalized Nash equilibrium (each plan a strict local best response).

The dynamics rows ``h_i`` are linear in the plan, so ``Z = Z₀N``: ``Z₀`` spans the null space of ``∂h_i`` (computed
once and kept while ``∂h_i`` is unchanged, i.e. for a fixed ``dt``) and ``N`` that of the other active rows
times ``Z₀``, a matrix with ``dim Z₀`` columns instead of the plan's. Both bases are orthonormal, so the
eigenvalues equal those of any orthonormal basis of the same null space.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass
from typing import Protocol

import casadi as ca
import numpy as np

from experts.game.model import MODEL_OUTPUTS
from experts.game.structure import GameStructure, build_game
from experts.mcp.kernels import Kernel


class GameSolution(Protocol):
    """What the check reads of an :class:`experts.game.solve.GameSolution`.

    This module must not import :mod:`experts.game.solve`, since :func:`~experts.game.solve.solve_game` runs
    the check itself.
    """

    @property
    def structure(self) -> GameStructure:
        """The game's structure."""

    @property
    def z(self) -> np.ndarray:
        """The MCP vector."""

    @property
    def parameters(self) -> np.ndarray:
        """The parameter vector."""


@dataclass(frozen=True)
class SecondOrderResult:
    """The reduced-Hessian test of :func:`second_order` for both players.

    Attributes:
        min_eigenvalue: Least eigenvalue of each player's reduced Hessian (``inf`` if the null space is empty).
        null_dimension: Dimension of each player's null space.
        tolerance: The eigenvalue a player must exceed.
    """

    min_eigenvalue: tuple[float, float]
    null_dimension: tuple[int, int]
    tolerance: float

    @property
    def local_equilibrium(self) -> bool:
        """Both reduced Hessians are positive definite: each plan is a strict local best response."""
        return all(value > self.tolerance for value in self.min_eigenvalue)


def _own(structure: GameStructure, player: int) -> tuple[np.ndarray, np.ndarray]:
    """Player ``player``'s entries of the primal vector and, among them, the bounded ones (the slacks)."""
    lay = structure.z_layout
    names = ["x1", "v1", "a1"] if player == 1 else ["x2", "v2", "a2", "s"]
    if player == 2 and structure.soft_obstacles:
        names.append("t")
    own = np.concatenate([np.arange(structure.n_primal)[lay.slice(name)] for name in names])
    bounded = np.isfinite(structure.problem.lower[own])
    return own, bounded


@functools.lru_cache(maxsize=64)
def _functions(key: tuple[int, int, int, bool], player: int) -> ca.Function:
    """``(z, p) → (∇²L_i, ∂h_i, ∂g_i, ∂g)`` with respect to player ``player``'s own variables, sparse."""
    s = build_game(*key)
    z, p = s.problem.z, s.problem.p
    w = z[: s.n_primal]
    model = dict(zip(MODEL_OUTPUTS, s.model(w, p), strict=True))
    lay, pl = s.z_layout, s.p_layout
    own, _ = _own(s, player)
    y = z[[int(i) for i in own]]
    mu = z[lay.slice(f"mu{player}")]
    lam = z[lay.slice(f"lam{player}")]
    sigma = ca.vertcat(z[lay.slice("band")], z[lay.slice("obstacle")])
    weights = p[pl.slice(f"w{player}")]
    lagrangian = (model[f"J{player}"] - ca.dot(mu, model[f"h{player}"]) - ca.dot(lam, model[f"g{player}"])
                  - ca.dot(weights * sigma, model["g"]))  # fmt: skip
    hessian = ca.hessian(lagrangian, y)[0]
    outputs = [hessian, ca.jacobian(model[f"h{player}"], y), ca.jacobian(model[f"g{player}"], y),
               ca.jacobian(model["g"], y)]  # fmt: skip
    return ca.Function(f"second_order_{player}", [z, p], outputs)


class _Evaluator:
    """:func:`_functions` of one player bound to preallocated inputs, its sparse outputs scattered into dense arrays.

    The scatter writes only the nonzeros (their positions are fixed), so a call costs the kernel and a few
    microseconds, not the ~20 000 zeros of a densified constraint Jacobian. The null-space basis of the dynamics
    rows, which are linear in the plan, is kept for as long as their Jacobian is unchanged.
    """

    def __init__(self, key: tuple[int, int, int, bool], player: int) -> None:
        fun = _functions(key, player)
        self.z, self.p = np.zeros(fun.nnz_in(0)), np.zeros(fun.nnz_in(1))
        self.kernel = Kernel(fun, [self.z, self.p])
        self.dense = [np.zeros(fun.size_out(i)) for i in range(fun.n_out())]
        self._flat = []
        for i, dense in enumerate(self.dense):
            sparsity = fun.sparsity_out(i)
            rows, cols = np.asarray(sparsity.row()), np.asarray(sparsity.get_col())
            self._flat.append(rows * dense.shape[1] + cols)
        structure = build_game(*key)
        own, bounded = _own(structure, player)
        self.own, self.bounded = own, np.flatnonzero(bounded)
        self._dynamics: tuple[np.ndarray, np.ndarray] | None = None

    def __call__(self, z: np.ndarray, p: np.ndarray) -> list[np.ndarray]:
        """The dense ``(∇²L_i, ∂h_i, ∂g_i, ∂g)`` at ``(z, p)`` (views of buffers the next call overwrites)."""
        self.z[:], self.p[:] = z, p
        if not self.kernel():
            raise FloatingPointError("the second-order kernel failed to evaluate")
        for dense, flat, values in zip(self.dense, self._flat, self.kernel.out, strict=True):
            dense.ravel()[flat] = values
        return self.dense

    def dynamics_basis(self, dh: np.ndarray) -> np.ndarray:
        """An orthonormal basis of the null space of the dynamics Jacobian ``dh`` (reused while it is unchanged)."""
        if self._dynamics is None or not np.array_equal(self._dynamics[0], dh):
            self._dynamics = (dh.copy(), _null_space(dh, dh.shape[1]))
        return self._dynamics[1]


@functools.lru_cache(maxsize=64)
def _evaluator(key: tuple[int, int, int, bool], player: int) -> _Evaluator:
    """The :class:`_Evaluator` of structure ``key`` and player ``player`` (built once)."""
    return _Evaluator(key, player)


@functools.lru_cache(maxsize=64)
def _residual(key: tuple[int, int, int, bool]) -> tuple[Kernel, np.ndarray, np.ndarray]:
    """``F(z; p)`` of structure ``key`` bound to preallocated inputs (a DM round trip costs ~0.15 ms)."""
    fun = build_game(*key).residual_function
    z, p = np.zeros(fun.nnz_in(0)), np.zeros(fun.nnz_in(1))
    return Kernel(fun, [z, p]), z, p


def prepare(key: tuple[int, int, int, bool]) -> None:
    """Build the check's kernels of structure ``key`` for both players (otherwise built on first use)."""
    for player in (1, 2):
        _evaluator(key, player)
    _residual(key)


def _null_space(A: np.ndarray, n: int) -> np.ndarray:
    """An orthonormal basis of ``{d ∈ ℝⁿ : A d = 0}``.

    When the QR factorisation ``Aᵀ = QR`` shows ``A`` of full row rank with room to spare (every ``|r_jj|`` above
    10⁻⁶ of the largest), the trailing columns of ``Q``; otherwise the SVD of ``A``, with the rank
    ``#{σ > 10⁻¹⁰·max(1, σ_max)}``. The QR is half the SVD's time on these sizes; either basis spans the same
    space, so the reduced Hessian's eigenvalues do not depend on the choice.
    """
    m = A.shape[0]
    if m == 0:
        return np.eye(n)
    if m < n:
        q, r = np.linalg.qr(A.T, mode="complete")
        diagonal = np.abs(np.diagonal(r))
        if diagonal.min() > 1e-6 * max(1.0, diagonal.max()):
            return q[:, m:]
    _, singular, vt = np.linalg.svd(A, full_matrices=True)
    rank = int(np.sum(singular > 1e-10 * max(1.0, singular.max(initial=0.0))))
    return vt[rank:].T


def second_order(solution: GameSolution, tolerance: float = 1e-8, active: float = 1e-7) -> SecondOrderResult:
    """The second-order sufficient condition of both players at ``solution`` (see the module docstring).

    Args:
        solution: A (converged) solution of :func:`experts.game.solve_game`.
        tolerance: The least eigenvalue each reduced Hessian must exceed.
        active: A constraint is strongly active when its multiplier exceeds this.
    """
    s = solution.structure
    z, p = np.asarray(solution.z), solution.parameters
    lay = s.z_layout
    sigma = np.concatenate([lay.get(z, "band").ravel(), lay.get(z, "obstacle").ravel()])
    kernel, z_in, p_in = _residual(s.key)
    z_in[:], p_in[:] = z, p
    if not kernel():
        raise FloatingPointError("the residual kernel failed to evaluate")
    F = kernel.out[0]
    eigenvalues, dimensions = [], []
    for player in (1, 2):
        evaluator = _evaluator(s.key, player)
        hessian, dh, dg_own, dg = evaluator(z, p)
        lam = lay.get(z, f"lam{player}").ravel()
        weights = p[s.p_layout.slice(f"w{player}")]
        # the plans that satisfy the (linear) dynamics are Z₀u; the other active rows then act on u
        dynamics = evaluator.dynamics_basis(dh)
        bounded = evaluator.bounded
        # a slack at its bound with a positive dual (∂L_2/∂s > 0) is fixed: its unit row joins the active set
        fixed = bounded[(z[evaluator.own[bounded]] <= active) & (F[evaluator.own[bounded]] > active)]
        # a fixed variable's unit row times Z₀ is Z₀'s row
        reduced_rows = np.vstack([dg_own[lam > active] @ dynamics, dg[weights * sigma > active] @ dynamics,
                                  dynamics[fixed]])  # fmt: skip
        inner = _null_space(reduced_rows, dynamics.shape[1])
        dimensions.append(inner.shape[1])
        if inner.shape[1] == 0:
            eigenvalues.append(float("inf"))
            continue
        basis = dynamics @ inner
        reduced = basis.T @ hessian @ basis
        eigenvalues.append(float(np.linalg.eigvalsh(0.5 * (reduced + reduced.T)).min()))
    return SecondOrderResult((eigenvalues[0], eigenvalues[1]), (dimensions[0], dimensions[1]), tolerance)
