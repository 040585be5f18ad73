"""A non-game baseline controller of the robot.

:class:`FormationRobot` keeps the payload length while turning the payload towards its final heading. It knows
nothing about obstacles; it is the reference that shows what the game expert (``experts.GNEExpert``) adds.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from hrc_env.config import ROBOT, TaskConfig, check_positive


@dataclass
class FormationRobot:
    """Robot baseline on the robot's observation: a PD law on the payload formation.

    The desired robot position is ``x_h + d·(cos θ*, sin θ*)`` where ``θ*`` turns the current payload heading
    towards the final heading by ``turn_gain`` of the remaining angle per step; the desired velocity is the
    human's. ``a = ω²(p* − p) + 2ζω(v* − v)``, clipped to ``a_max``.

    Attributes:
        config: The task configuration (payload length, limits).
        omega: Natural frequency of the PD law [rad/s].
        zeta: Damping ratio [-].
        turn_gain: Fraction of the heading error removed per step [-].
    """

    config: TaskConfig
    omega: float = 8.0
    zeta: float = 1.0
    turn_gain: float = 0.05

    def __post_init__(self) -> None:
        check_positive("omega", self.omega)
        check_positive("zeta", self.zeta)
        check_positive("turn_gain", self.turn_gain)

    def act(self, obs: np.ndarray) -> np.ndarray:
        """Normalized robot acceleration for the robot observation ``obs``."""
        o = [float(v) for v in obs[:12]]
        hx, hy = o[0] + o[4], o[1] + o[5]
        heading = math.atan2(-o[5], -o[4])
        goal = math.atan2(o[9] - o[11], o[8] - o[10])
        error = math.atan2(math.sin(goal - heading), math.cos(goal - heading))
        target = heading + self.turn_gain * error
        d = self.config.payload_length
        ex, ey = hx + d * math.cos(target) - o[0], hy + d * math.sin(target) - o[1]
        w2, damping = self.omega**2, 2 * self.zeta * self.omega
        ax, ay = w2 * ex + damping * o[6], w2 * ey + damping * o[7]
        a_max = self.config.a_max[ROBOT]
        norm = math.hypot(ax, ay)
        scale = min(1.0, a_max / norm) if norm > 0 else 0.0
        return np.array([ax * scale, ay * scale]) / a_max
