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
import math
from typing import TYPE_CHECKING

import numpy as np

from hrc_env import dynamics

if TYPE_CHECKING:
    from experts.game.slack import ObstacleSlack
    from experts.game.solve import GameSolution


def consistent_plan(solution: GameSolution, tol: float, slack: ObstacleSlack | None = None) -> GameSolution | None:
    """The plan of ``solution``'s accelerations, or ``None`` if it breaks a constraint (the module docstring).

    Args:
        solution: A solve's result (converged or not), with its parameters and structure.
        tol: The largest violation of a scaled constraint row [m] that still counts as satisfied, ``≥ 0``.
        slack: For a hard game's ``solution`` whose plan enters an obstacle: read it as the soft game's with these
            weights (:func:`soft_view`), whose plan pays for the penetration, instead of returning ``None``. It is
            ``consistent_plan(soft_view(solution, slack), tol)`` with the rollout of the hard attempt reused.

    Returns:
        ``solution`` with its trajectories, slacks, primal ``z`` and :attr:`~GameSolution.feasibility` (the
        largest violation of the rebuilt plan's rows, at most ``tol``) replaced, multipliers kept; ``None``
        if its accelerations are not finite or the rebuilt plan violates a hard obstacle row (or a limit) by
        more than ``tol``.

    Raises:
        ValueError: ``tol`` is negative or not finite.
    """
    return consistent_plans(solution, solution.accelerations[None], tol, slack)[0]


def consistent_plans(
    solution: GameSolution, accelerations: np.ndarray, tol: float, slack: ObstacleSlack | None = None
) -> list[GameSolution | None]:
    """:func:`consistent_plan` of several input sequences in ``solution``'s game, each in place of its own.

    One pass of array operations rebuilds them all (a late step of the expert compares its iterate's plan with
    the previous plan's remainder: both are rolled out from the same state, at the cost of one).

    Args:
        solution: A solve's result: the game, its parameters (the measured state) and the multipliers kept.
        accelerations: ``(B, 2, N, 2)`` input sequences [m/s²].
        tol: As :func:`consistent_plan`.
        slack: As :func:`consistent_plan`, for each sequence.

    Returns:
        The ``B`` plans (``None`` where :func:`consistent_plan` gives none).

    Raises:
        ValueError: ``tol`` is negative or not finite, or ``accelerations`` has the wrong shape.
    """
    if not (np.isfinite(tol) and tol >= 0):
        raise ValueError(f"tol must be in [0, inf) metres, got {tol!r}")
    structure, p = solution.structure, solution.parameters
    shape = (2, structure.horizon, 2)
    accelerations = np.asarray(accelerations, dtype=float)
    if accelerations.ndim != 4 or accelerations.shape[1:] != shape:
        raise ValueError(f"accelerations must have shape (B, {', '.join(map(str, shape))}), got {accelerations.shape}")
    pl = structure.p_layout
    x0, dt = pl.get(p, "x0"), float(pl.get(p, "dt")[0])
    d, eps = float(pl.get(p, "d")[0]), float(pl.get(p, "eps")[0])
    v_max, a_max = pl.get(p, "v_max")[:, None], pl.get(p, "a_max")[:, None]
    finite = np.isfinite(accelerations).all(axis=(1, 2, 3))
    accelerations = dynamics.project_to_disc(np.where(finite[:, None, None, None], accelerations, 0.0), a_max)
    positions, velocities = _rollout(x0, accelerations, dt, v_max[:, 0])
    # the scaled speed and acceleration rows of both players, (B, 2, 2N)
    speed = np.concatenate((dynamics.speed_constraint(velocities[:, :, 1:], v_max) / (2 * v_max),
                            dynamics.acceleration_constraint(accelerations, a_max) / (2 * a_max)), axis=-1)  # fmt: skip
    speed = speed.min(axis=(1, 2))
    human, robot = positions[:, 0, 1:], positions[:, 1, 1:]
    band = dynamics.band_violation(human, robot, d, eps)
    clearance = _clearance(structure.segment_samples, pl.get(p, "obstacles"), pl.get(p, "mask"), human, robot)
    deepest = clearance.min(axis=(1, 2, 3), initial=np.inf)
    soft: GameSolution | None = None  # the soft view, built only for a plan that enters an obstacle (~0.2 ms)
    plans: list[GameSolution | None] = []
    for b in range(len(accelerations)):
        if not finite[b] or speed[b] < -tol:
            plans.append(None)
            continue
        game = solution
        if slack is not None and not structure.soft_obstacles and deepest[b] < -tol:
            game = soft = soft_view(solution, slack) if soft is None else soft
        violation = max(0.0, -float(min(speed[b], 0.0)))
        if game.structure.soft_obstacles:
            obstacle_slack = np.maximum(-clearance[b].min(axis=-1, initial=np.inf), 0.0)
        elif deepest[b] < -tol:
            plans.append(None)
            continue
        else:
            obstacle_slack = np.zeros((structure.n_obstacles, structure.horizon))
            violation = max(violation, -float(min(deepest[b], 0.0)))
        plans.append(_plan(game, positions[b], velocities[b], accelerations[b], band[b], obstacle_slack, violation))
    return plans


def _plan(
    solution: GameSolution, positions: np.ndarray, velocities: np.ndarray, accelerations: np.ndarray, band: np.ndarray,
    obstacle_slack: np.ndarray, violation: float,
) -> GameSolution:  # fmt: skip
    """``solution`` with the rebuilt trajectories and slacks, in its ``z`` too (multipliers kept)."""
    structure = solution.structure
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
    """Positions and velocities ``(B, 2, N+1, 2)`` of both players from ``x0 (2, 4)`` under ``accelerations``.

    ``accelerations`` is ``(B, 2, N, 2)``; an input that would pass a speed limit is replaced in it (in place) by
    the one that reaches it. Velocities and positions are running sums in the order :func:`hrc_env.dynamics.step`
    adds, so the same floats; only from a step whose speed would pass its limit (rare: the game keeps its plans
    within them) are the steps taken one by one, since a replaced input changes every later state.
    """
    batch, _, horizon, _ = accelerations.shape
    velocities = np.empty((batch, 2, horizon + 1, 2))
    velocities[:, :, 0], velocities[:, :, 1:] = x0[:, 2:], dt * accelerations
    np.cumsum(velocities, axis=2, out=velocities)
    # x_{k+1} = (x_k + dt·v_k) + ½dt²·a_k, as dynamics.step adds: one running sum over x_0, dt·v_0, ½dt²·a_0, …
    terms = np.empty((batch, 2, 2 * horizon + 1, 2))
    terms[:, :, 0], terms[:, :, 1::2] = x0[:, :2], dt * velocities[:, :, :-1]
    terms[:, :, 2::2] = (0.5 * dt * dt) * accelerations
    positions = np.cumsum(terms, axis=2)[:, :, ::2]
    # dynamics.project_to_disc changes a velocity exactly when this ratio is below 1
    vx, vy = velocities[:, :, 1:, 0], velocities[:, :, 1:, 1]
    passing = v_max[:, None] / np.maximum(np.sqrt(vx * vx + vy * vy), 1e-300) < 1.0  # (B, 2, N)
    for b in np.flatnonzero(passing.any(axis=(1, 2))):
        first = int(np.argmax(passing[b].any(axis=0)))
        _limited_steps(positions[b], velocities[b], accelerations[b], dt, v_max.ravel().tolist(), first)
    return positions, velocities


def _limited_steps(
    positions: np.ndarray, velocities: np.ndarray, inputs: np.ndarray, dt: float, v_max: list[float], first: int
) -> None:
    """Both players' steps from ``first`` on, an input past a speed limit replaced (the arrays in place).

    The inputs of a step that would pass either limit are replaced by those that reach the projected velocities:
    :func:`hrc_env.dynamics.step` and :func:`~hrc_env.dynamics.project_to_disc` of both players, in scalar
    arithmetic: the same operations in the same order (so the same floats) without array calls per step.
    """
    half = 0.5 * dt * dt
    state = [[*positions[i, first].tolist(), *velocities[i, first].tolist()] for i in (0, 1)]
    for k in range(first, inputs.shape[1]):
        step = [inputs[i, k].tolist() for i in (0, 1)]
        ahead = [(v[2] + dt * a[0], v[3] + dt * a[1]) for v, a in zip(state, step, strict=True)]
        scales = [
            min(1.0, limit / max(math.sqrt(x * x + y * y), 1e-300)) for (x, y), limit in zip(ahead, v_max, strict=True)
        ]
        limited = [(x * c, y * c) for (x, y), c in zip(ahead, scales, strict=True)]
        if limited != ahead:  # step again with the inputs that reach the limits
            step = [[(lx - v[2]) / dt, (ly - v[3]) / dt] for (lx, ly), v in zip(limited, state, strict=True)]
            inputs[:, k] = step
            ahead = [(v[2] + dt * a[0], v[3] + dt * a[1]) for v, a in zip(state, step, strict=True)]
        state = [[v[0] + dt * v[2] + half * a[0], v[1] + dt * v[3] + half * a[1], *n]
                 for v, a, n in zip(state, step, ahead, strict=True)]  # fmt: skip
        positions[:, k + 1] = [v[:2] for v in state]
        velocities[:, k + 1] = [v[2:] for v in state]


def _clearance(
    samples: int, obstacles: np.ndarray, mask: np.ndarray, human: np.ndarray, robot: np.ndarray
) -> np.ndarray:
    """The scaled clearance rows ``(B, K, N, n_p+1)`` of the present obstacles [m] (absent slots: ``+inf``).

    ``human`` and ``robot`` are ``(B, N, 2)`` positions.
    """
    present = mask[:, None, None] > 0.5
    rows = dynamics.sampled_clearance(human[:, None], robot[:, None], obstacles[:, None, :2], obstacles[:, 2, None],
                                      samples)  # fmt: skip
    scale = np.where(present, 2 * obstacles[:, 2, None, None], 1.0)  # an absent slot's radius may be 0
    return np.where(present, rows / scale, np.inf)
