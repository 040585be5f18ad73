"""The situations of the expert's steps: one fixed obstacle order, and when two decoded situations are one step.

:class:`~experts.expert.GNEExpert` solves each step from a :class:`~hrc_env.observation.Situation` rebuilt from an
observation. Two agents' observations of one step decode to the same situation up to float32 rounding, but with
the obstacles in another order; these functions make the step's game and its warm start independent of who
observed it.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from hrc_env.observation import Situation

__all__ = ["canonical", "same_step"]


def canonical(situation: Situation) -> Situation:
    """The situation with its obstacles in one fixed order: by centre x, then centre y, then radius.

    Each agent's observation lists the obstacles nearest first (:mod:`hrc_env.observation`), so the order differs
    between the two agents of a step and changes along an episode as the observer moves. The game's slots are
    ordered, and its solution warm-starts the next step slot by slot: in the observation's order a re-ranking would
    hand each obstacle another's multipliers and slacks, and the two agents' views of one step would not be the
    same step (:func:`same_step`). The key is rounded to 1 mm, far coarser than the float32 rounding of the
    observation, so a step's obstacles keep their order however they are observed.
    """
    obstacles = situation.obstacles
    if len(obstacles) < 2:
        return situation
    key = np.round(obstacles, 3)
    order = np.lexsort((key[:, 2], key[:, 1], key[:, 0]))
    if np.array_equal(order, np.arange(len(order))):
        return situation
    return dataclasses.replace(situation, obstacles=obstacles[order])


def same_step(a: Situation, b: Situation, tol: float = 1e-4) -> bool:
    """Whether two decoded situations are the same step (observations are float32, so not bit-equal)."""
    return (
        a.obstacles.shape == b.obstacles.shape
        and abs(a.time_left - b.time_left) < 1e-6
        and abs(a.alpha - b.alpha) < 1e-6
        and abs(a.beta - b.beta) < 1e-6
        and bool(np.all(np.abs(a.x0 - b.x0) < tol))
        and bool(np.all(np.abs(a.targets - b.targets) < tol))
        and bool(np.all(np.abs(a.obstacles - b.obstacles) < tol))
    )
