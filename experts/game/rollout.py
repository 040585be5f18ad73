"""The plan of an unconverged iterate, made consistent: what a late step of the expert can still apply.

A solve stopped by its deadline leaves an iterate whose parts disagree: the positions need not follow from the
accelerations (an interior point meets the dynamics only as it converges), multipliers may have the wrong sign,
and the slacks need not cover their rows. Only its plan matters to the step, and only the accelerations of a plan
are applied. :func:`consistent_plan` keeps them, clipped to the acceleration limits, and rebuilds the rest from
them, with the one model of :mod:`hrc_env.dynamics`:

* positions and velocities: the exact rollout from the measured state ``x0``, where an input would take a player
  past its speed limit replaced by the one that reaches the limit in the direction of the velocity it would
  reach (the limit the env applies too). The replacement is no larger: the projection onto the speed disc,
  which holds the present velocity, is non-expansive, so it keeps the acceleration limit;
* the band slack ``s``: the least that satisfies both band rows at every step (the band is soft in every game);
* a soft game's obstacle slack ``t``: the least that satisfies every sampled row of its obstacle and step.

The result is a plan of the step's game if, in the hard game, it also keeps the payload clear of every obstacle
present: every scaled row (the rows of :mod:`experts.game.model`, in metres) at least ``−tol``, the speed and
acceleration rows too (they can fail only by round-off, or from a measured state past a limit). Otherwise there is
none: the iterate plans through an obstacle the hard game does not let it enter. In the soft game every finite
iterate has a plan. :func:`soft_view` reads a hard iterate as one of the soft game (the same plan, the robot's
obstacle slack still to be set), whose consistent plan then pays for the penetration instead.
"""

from __future__ import annotations

import dataclasses
from typing import TYPE_CHECKING

import numpy as np

from hrc_env import dynamics

if TYPE_CHECKING:
    from experts.game.slack import ObstacleSlack
    from experts.game.solve import GameSolution


def consistent_plan(solution: GameSolution, tol: float) -> GameSolution | None:
    """The plan of ``solution``'s accelerations, or ``None`` if it breaks a constraint (the module docstring).

    Args:
        solution: A solve's result (converged or not), with its parameters and structure.
        tol: The largest violation of a scaled constraint row [m] that still counts as satisfied, ``≥ 0``.

    Returns:
        ``solution`` with its trajectories, slacks, primal ``z`` and :attr:`~GameSolution.feasibility` (the
        largest violation of the rebuilt plan's rows, at most ``tol``) replaced, multipliers kept; ``None``
        if its accelerations are not finite or the rebuilt plan violates a hard obstacle row (or a limit) by
        more than ``tol``.

    Raises:
        ValueError: ``tol`` is negative or not finite.
    """
    if not (np.isfinite(tol) and tol >= 0):
        raise ValueError(f"tol must be in [0, inf) metres, got {tol!r}")
    structure, p = solution.structure, solution.parameters
    if not np.all(np.isfinite(solution.accelerations)):
        return None
    pl = structure.p_layout
    x0, dt = pl.get(p, "x0"), float(pl.get(p, "dt")[0])
    d, eps = float(pl.get(p, "d")[0]), float(pl.get(p, "eps")[0])
    v_max, a_max = pl.get(p, "v_max"), pl.get(p, "a_max")
    accelerations = dynamics.project_to_disc(solution.accelerations, a_max[:, None])
    positions, velocities = _rollout(x0, accelerations, dt, v_max)
    limits = [dynamics.speed_constraint(velocities[i, 1:], float(v_max[i])) / (2 * v_max[i]) for i in (0, 1)]
    limits += [dynamics.acceleration_constraint(accelerations[i], float(a_max[i])) / (2 * a_max[i]) for i in (0, 1)]
    speed = np.stack(limits)
    if speed.min(initial=np.inf) < -tol:
        return None
    human, robot = positions[0, 1:], positions[1, 1:]
    band = dynamics.band_violation(human, robot, d, eps)
    clearance = _clearance(structure.segment_samples, pl.get(p, "obstacles"), pl.get(p, "mask"), human, robot)
    violation = max(0.0, -float(speed.min(initial=0.0)))
    if structure.soft_obstacles:
        obstacle_slack = np.maximum(-clearance.min(axis=-1, initial=np.inf), 0.0)
    elif clearance.min(initial=np.inf) < -tol:
        return None
    else:
        obstacle_slack = np.zeros((structure.n_obstacles, structure.horizon))
        violation = max(violation, -float(clearance.min(initial=0.0)))
    z = np.array(solution.z, dtype=float)
    zl = structure.z_layout
    for i in (0, 1):
        z[zl.slice(f"x{i + 1}")] = positions[i, 1:].ravel()
        z[zl.slice(f"v{i + 1}")] = velocities[i, 1:].ravel()
        z[zl.slice(f"a{i + 1}")] = accelerations[i].ravel()
    z[zl.slice("s")] = band
    if structure.soft_obstacles:
        z[zl.slice("t")] = obstacle_slack.ravel()
    z.setflags(write=False)
    return dataclasses.replace(
        solution, positions=positions, velocities=velocities, accelerations=accelerations, slack=band,
        obstacle_slack=obstacle_slack, z=z, feasibility=violation,
    )  # fmt: skip


def soft_view(solution: GameSolution, slack: ObstacleSlack) -> GameSolution:
    """A hard game's solution (or iterate) as one of the soft game with the slack weights ``slack``.

    Its ``z`` is embedded in the soft structure with zero obstacle slack (:meth:`GameStructure.embed`), its
    parameters gain ``λ_o, λ_o2``; a soft solution is returned as it is.
    """
    from experts.game.structure import build_game

    hard = solution.structure
    if hard.soft_obstacles:
        return solution
    soft = build_game(hard.horizon, hard.n_obstacles, hard.segment_samples, soft_obstacles=True)
    z = soft.embed(solution.z, hard)
    z.setflags(write=False)
    return dataclasses.replace(
        solution, structure=soft, z=z, parameters=np.r_[solution.parameters, slack.weight, slack.quadratic],
        obstacle_slack=np.zeros((hard.n_obstacles, hard.horizon)), multipliers=soft.multipliers(z),
    )  # fmt: skip


def _rollout(x0: np.ndarray, accelerations: np.ndarray, dt: float, v_max: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Positions and velocities ``(2, N+1, 2)`` of both players from ``x0 (2, 4)`` under ``accelerations``.

    An input that would pass a speed limit is replaced in ``accelerations`` (in place) by the one that reaches it.
    """
    horizon = accelerations.shape[1]
    positions, velocities = np.empty((2, horizon + 1, 2)), np.empty((2, horizon + 1, 2))
    positions[:, 0], velocities[:, 0] = x0[:, :2], x0[:, 2:]
    for k in range(horizon):
        position, velocity = positions[:, k], velocities[:, k]
        positions[:, k + 1], velocities[:, k + 1] = dynamics.step(position, velocity, accelerations[:, k], dt)
        limited = dynamics.project_to_disc(velocities[:, k + 1], v_max)
        if not np.array_equal(limited, velocities[:, k + 1]):  # rare: step again with the input that reaches it
            accelerations[:, k] = (limited - velocity) / dt
            positions[:, k + 1], velocities[:, k + 1] = dynamics.step(position, velocity, accelerations[:, k], dt)
    return positions, velocities


def _clearance(
    samples: int, obstacles: np.ndarray, mask: np.ndarray, human: np.ndarray, robot: np.ndarray
) -> np.ndarray:
    """The scaled clearance rows ``(K, N, n_p+1)`` of the present obstacles [m] (absent slots: ``+inf``)."""
    rows = np.full((len(obstacles), len(human), samples + 1), np.inf)
    for j, (cx, cy, radius) in enumerate(obstacles):
        if mask[j] > 0.5:
            clearance = dynamics.sampled_clearance(human, robot, np.array([cx, cy]), radius, samples)
            rows[j] = clearance / (2 * radius)
    return rows
