"""The ``act(obs)`` protocol shared by every controller of the project.

Human models, the game expert, the safety filter and the learned policies all map one agent's observation
(:mod:`hrc_env.observation`) to a normalized action in the unit disc; anything with such an ``act`` plugs in
wherever a controller is expected. A controller that keeps state across the steps of an episode (a warm
start, a filter's counters) also has ``reset()``, which the rollouts call before every episode.
"""

from __future__ import annotations

import math
from typing import Any, Protocol, runtime_checkable

import numpy as np


@runtime_checkable
class Policy(Protocol):
    """Anything that maps an observation to a normalized action: experts, learned policies, human models."""

    def act(self, obs: np.ndarray) -> np.ndarray:
        """The normalized action for ``obs``."""
        ...


def reset_if_stateful(controller: object) -> None:
    """Call ``controller.reset()`` if it has one (the start of an episode)."""
    reset = getattr(controller, "reset", None)
    if callable(reset):
        reset()


def parse_action(agent: str, u: Any) -> tuple[float, float]:
    """One agent's normalized action as two finite floats (what every environment and filter accepts).

    A numpy float array of shape ``(2,)`` takes a fast path; anything else array-like of two real numbers is
    converted. The action is not projected here: its norm may exceed 1 (the environment projects it).

    Raises:
        TypeError: ``u`` is not two numbers (``None``, a string, a dict, non-numeric entries).
        ValueError: ``u`` does not have shape ``(2,)``, or an entry is NaN or infinite.
    """
    if type(u) is np.ndarray and u.shape == (2,) and u.dtype.kind == "f":  # the common case, kept cheap
        ux, uy = float(u[0]), float(u[1])
    else:
        if u is None or isinstance(u, (str, bytes, dict)):
            raise TypeError(f"actions[{agent}] must be 2 numbers (a normalized acceleration), got {u!r}")
        array = np.asarray(u)
        if array.dtype.kind not in "biuf" or array.dtype.kind == "b":
            raise TypeError(f"actions[{agent}] must be 2 numbers (a normalized acceleration), got {u!r}")
        if array.shape != (2,):
            raise ValueError(f"actions[{agent}] must have shape (2,), got shape {array.shape}")
        ux, uy = float(array[0]), float(array[1])
    if not (math.isfinite(ux) and math.isfinite(uy)):
        raise ValueError(f"actions[{agent}] must be finite, got ({ux}, {uy})")
    return ux, uy
