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
"""

from __future__ import annotations

import functools
from dataclasses import dataclass
from typing import Protocol

import casadi as ca
import numpy as np
import scipy.linalg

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
    """``(z, p) → (∇²L_i, ∂h_i, ∂g_i, ∂g, g_i, g)`` with respect to player ``player``'s own variables."""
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
               ca.jacobian(model["g"], y), model[f"g{player}"], model["g"]]  # fmt: skip
    return ca.Function(f"second_order_{player}", [z, p], [ca.densify(o) for o in outputs])


@functools.lru_cache(maxsize=64)
def _evaluator(key: tuple[int, int, int, bool], player: int) -> tuple[Kernel, np.ndarray, np.ndarray, list]:
    """:func:`_functions` bound to preallocated inputs (no DM conversion per call) and its output shapes."""
    fun = _functions(key, player)
    z, p = np.zeros(fun.nnz_in(0)), np.zeros(fun.nnz_in(1))
    return Kernel(fun, [z, p]), z, p, [fun.size_out(i) for i in range(fun.n_out())]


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


def _evaluate(key: tuple[int, int, int, bool], player: int, z: np.ndarray, p: np.ndarray) -> list[np.ndarray]:
    """The dense outputs of :func:`_functions` at ``(z, p)``."""
    kernel, z_in, p_in, shapes = _evaluator(key, player)
    z_in[:], p_in[:] = z, p
    if not kernel():
        raise FloatingPointError("the second-order kernel failed to evaluate")
    return [out.reshape(shape, order="F").copy() for out, shape in zip(kernel.out, shapes, strict=True)]


def _null_space(A: np.ndarray, n: int) -> np.ndarray:
    """An orthonormal basis of ``{d ∈ ℝⁿ : A d = 0}`` by a column-pivoted QR of ``Aᵀ`` (cheaper than an SVD)."""
    if A.shape[0] == 0:
        return np.eye(n)
    q, r, _ = scipy.linalg.qr(A.T, mode="full", pivoting=True, check_finite=False)
    diagonal = np.abs(np.diag(r))
    rank = int(np.sum(diagonal > 1e-10 * max(1.0, diagonal.max(initial=0.0))))
    return q[:, rank:]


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
        hessian, dh, dg_own, dg, _, _ = _evaluate(s.key, player, z, p)
        lam = lay.get(z, f"lam{player}").ravel()
        weights = p[s.p_layout.slice(f"w{player}")]
        rows = [dh, dg_own[lam > active], dg[weights * sigma > active]]
        own, bounded = _own(s, player)
        # a slack at its bound with a positive dual (∂L_2/∂s > 0) is fixed: its unit row joins the active set
        fixed = np.flatnonzero(bounded & (z[own] <= active) & (F[own] > active))
        unit = np.zeros((fixed.size, own.size))
        unit[np.arange(fixed.size), fixed] = 1.0
        basis = _null_space(np.vstack([*rows, unit]), own.size)
        dimensions.append(basis.shape[1])
        if basis.shape[1] == 0:
            eigenvalues.append(float("inf"))
            continue
        reduced = basis.T @ hessian @ basis
        eigenvalues.append(float(np.linalg.eigvalsh(0.5 * (reduced + reduced.T)).min()))
    return SecondOrderResult((eigenvalues[0], eigenvalues[1]), (dimensions[0], dimensions[1]), tolerance)
