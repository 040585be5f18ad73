r"""Soft obstacle constraints: the robot's obstacle slack, an exact penalty (docs/formulation.md §2).

The hard game asks every sampled payload point to clear every obstacle at every step. When the measured state
makes that impossible (the human has already pushed the payload into the disc, or the warm start is far from
any feasible plan) the hard game has no solution and the solver fails. The soft game gives the robot one
slack ``t(j, k) ≥ 0`` per obstacle ``j`` and step ``k``, added to the ``n_p + 1`` scaled clearance rows of that
obstacle and step (units: metres of penetration, as the rows are scaled by ``2r``), and charges it in the
robot's cost

    J_2 += λ_o Σ_{j,k} t(j, k) + λ_o2 Σ_{j,k} t(j, k)².

The robot's stationarity in ``t`` is the complementarity ``0 ≤ t ⊥ λ_o + 2 λ_o2 t − Σ_r w_2,r σ_r ≥ 0``, the sum
running over the rows ``r`` of obstacle ``j`` at step ``k`` and ``w_2 = 1 − β`` being the robot's weight.

**Exactness** (the exact-penalty theorem, e.g. Nocedal & Wright, *Numerical Optimization*, Thm. 17.3, applied
to the robot's problem with the human's plan fixed). A solution of the hard game is a solution of the soft
game with ``t = 0`` if and only if its multipliers satisfy the *multiplier bound*

    max_{j,k} Σ_r w_2,r σ_r ≤ λ_o,

and a soft solution with ``t = 0`` is a hard solution. So on feasible instances the two agree whenever the
slope ``λ_o`` exceeds the bound; a soft solution with ``t > 0`` is the least-violation plan (in the
``λ_o``-weighted sense) where the hard game has no nearby solution. :func:`penalty_ratio` measures the bound
against the slope at run time; near 1 the penalty is no longer exact and ``λ_o`` should grow.

The quadratic term keeps the robot's problem strongly convex in ``t`` (a unique slack, a regular Newton
matrix); it does not change exactness, since at ``t = 0`` its gradient is zero.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from hrc_env.config import check_positive


@dataclass(frozen=True)
class ObstacleSlack:
    """Weights of the soft obstacle constraint (see the module docstring).

    Attributes:
        weight: ``λ_o``, the slope of the exact L1 penalty, per metre of penetration and step, in
            ``(0, inf)``. It must exceed the robot's largest obstacle-multiplier sum for the soft game to equal
            the hard one on feasible instances. The default exceeds the sums of converged closed-loop scenario-3
            steps (about 10²–2·10⁴); far larger sums appear only as the hard game approaches infeasibility.
        quadratic: ``λ_o2``, the weight of ``t²`` per square metre and step, in ``(0, inf)``.
        warn_ratio: :func:`experts.game.solve.solve_game` warns when :func:`penalty_ratio` of a converged
            solution reaches this fraction, in ``(0, 1]``.
    """

    weight: float = 1e5
    quadratic: float = 1e3
    warn_ratio: float = 0.5

    def __post_init__(self) -> None:
        check_positive("weight", self.weight)
        check_positive("quadratic", self.quadratic)
        if not (isinstance(self.warn_ratio, float | int) and 0.0 < self.warn_ratio <= 1.0):
            raise ValueError(f"warn_ratio must be in (0, 1], got {self.warn_ratio!r}")


def multiplier_bound(sigma: np.ndarray, robot_weights: np.ndarray) -> float:
    """``max_{j,k} Σ_r w_2,r σ_r``, the robot's largest obstacle-multiplier sum per obstacle and step.

    Args:
        sigma: Obstacle multipliers ``(K, N, n_p+1)`` (:meth:`GameStructure.multipliers`).
        robot_weights: The robot's weights of the same rows, same shape.
    """
    if sigma.size == 0:
        return 0.0
    return float(np.max((np.asarray(robot_weights) * np.asarray(sigma)).sum(axis=-1)))


def penalty_ratio(sigma: np.ndarray, robot_weights: np.ndarray, slack: ObstacleSlack) -> float:
    """The multiplier bound over the slope ``λ_o``: below 1 the penalty is exact (see the module docstring)."""
    return multiplier_bound(sigma, robot_weights) / slack.weight
