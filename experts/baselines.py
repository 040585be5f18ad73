"""A non-game baseline controller of the robot.

:class:`FormationRobot` keeps the payload length while turning the payload towards its final heading. It knows
nothing about obstacles; it is the reference that shows what the game expert (``experts.GNEExpert``) adds.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from hrc_env.config import ROBOT, TaskConfig, check_positive
from hrc_env.observation import OWN_POSITION, OWN_TARGET, PARTNER_POSITION, PARTNER_TARGET, PARTNER_VELOCITY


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
        px, py = (float(v) for v in obs[OWN_POSITION])
        rx, ry = (float(v) for v in obs[PARTNER_POSITION])  # the human, relative
        wx, wy = (float(v) for v in obs[PARTNER_VELOCITY])
        tx, ty = (float(v) for v in obs[OWN_TARGET])
        sx, sy = (float(v) for v in obs[PARTNER_TARGET])
        hx, hy = px + rx, py + ry
        heading = math.atan2(-ry, -rx)
        goal = math.atan2(ty - sy, tx - sx)
        error = math.atan2(math.sin(goal - heading), math.cos(goal - heading))
        target = heading + self.turn_gain * error
        d = self.config.payload_length
        ex, ey = hx + d * math.cos(target) - px, hy + d * math.sin(target) - py
        w2, damping = self.omega**2, 2 * self.zeta * self.omega
        ax, ay = w2 * ex + damping * wx, w2 * ey + damping * wy
        a_max = self.config.a_max[ROBOT]
        norm = math.hypot(ax, ay)
        scale = min(1.0, a_max / norm) if norm > 0 else 0.0
        return np.array([ax * scale, ay * scale]) / a_max
