"""The situations of the expert's steps: the fixed obstacle order and the same-step test."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from experts.situations import canonical, same_step
from hrc_env.observation import Situation


@pytest.mark.parametrize("order", [(0, 1, 2), (2, 0, 1), (1, 2, 0), (2, 1, 0)])
def test_canonical_orders_the_obstacles_whatever_their_order_and_float32_rounding(order):
    obstacles = np.array([[1.0, 2.0, 0.5], [1.0, -3.0, 0.4], [-2.0, 0.5, 0.6]])
    x0, targets = np.zeros((2, 4)), np.ones((2, 2))
    seen = obstacles[list(order)].astype(np.float32).astype(float) + 1e-7  # as an observation delivers them
    result = canonical(Situation(x0, targets, seen, 0.3, 0.3, 1.0))
    assert np.allclose(result.obstacles, obstacles[[2, 1, 0]], atol=1e-6)  # by centre x, then centre y


def _situation() -> Situation:
    obstacles = np.array([[1.0, 2.0, 0.5], [-2.0, 0.5, 0.6]])
    x0 = np.array([[0.0, 0.0, 0.5, 0.0], [3.0, 0.0, 0.5, 0.0]])
    return Situation(x0, np.array([[5.0, 0.0], [8.0, 0.0]]), obstacles, 0.3, 0.3, 0.8)


def test_a_situation_observed_in_float32_is_the_same_step() -> None:
    a = _situation()
    rounded = Situation(*(np.asarray(v, np.float32).astype(float) if isinstance(v, np.ndarray) else v
                          for v in (a.x0, a.targets, a.obstacles, a.alpha, a.beta, a.time_left)))  # fmt: skip
    assert same_step(a, rounded) and same_step(a, a)


@pytest.mark.parametrize(
    "change",
    [
        {"time_left": 0.7},
        {"alpha": 0.31},
        {"x0": np.array([[0.0, 0.0, 0.5, 0.0], [3.001, 0.0, 0.5, 0.0]])},
        {"obstacles": np.array([[1.0, 2.0, 0.5]])},
    ],
)
def test_another_time_weight_state_or_obstacle_count_is_another_step(change: dict) -> None:
    a = _situation()
    assert not same_step(a, dataclasses.replace(a, **change))
