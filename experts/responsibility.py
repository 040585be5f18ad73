r"""Online estimation of the human's share of responsibility (α, β) from its observed motion (docs/adaptive.md).

**Model.** The human is a noisy player of the game: at step ``k`` its measured acceleration is

    a_1^meas(k) = a_1^*(x(k); θ)(0) + ε(k),     ε(k) ~ N(0, σ_a² I),     θ = (α, β),

the first acceleration of the human's side of the equilibrium the robot solves at the measured state ``x(k)``
with the weights ``θ``, plus white noise. The weights follow a random walk in logit coordinates
``φ = logit θ`` (``φ(k+1) = φ(k) + η(k)``, ``η ~ N(0, q² I)``), which keeps them in (0, 1) and lets the
estimate follow a human who changes its behaviour.

**Filter.** An extended Kalman filter on ``φ``. The measurement function is linearised at the current estimate
by the implicit function theorem instead of one solve per candidate weight: at a solution ``z*`` of the MCP
``F(z; θ) ⊥ z ≥ l`` with the active set held fixed, the basic variables ``B`` (free ones and bounded ones off
their bound) satisfy ``F_B(z; θ) = 0``, so

    ∂z_B/∂θ = −(∂F_B/∂z_B)⁻¹ ∂F_B/∂θ,

and the measurement Jacobian is the rows of the human's first acceleration, times ``dθ/dφ = θ(1 − θ)``. One
sparse QR factorisation per step in compiled code (:class:`_Sensitivity`); the solve itself is the robot's own,
which it needs to act anyway.

**Where it fails.** ``∂a_1/∂α`` is nonzero only while the band constraint is active, ``∂a_1/∂β`` only while an
obstacle constraint is; when neither is, the measurement carries no information and the estimate (and its
variance, which grows by ``q²`` per step) drifts only with the prior. A human who is not a game player at all
(the virtual-target human) has no true θ: the estimate is then the θ whose equilibrium best explains its motion
locally, which is what the robot needs in order to predict it. The linearisation is exact only for small
changes of θ within one active set.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass, field

import casadi as ca
import numpy as np

from experts.game import GameSolution, build_game
from experts.game.structure import GameStructure
from experts.mcp.kernels import Kernel, compile_kernels
from experts.mcp.problem import SolverConfig
from experts.mcp.semismooth import reformulate
from hrc_env.config import check_positive, check_range


@dataclass(frozen=True)
class EstimatorConfig:
    """Settings of :class:`ResponsibilityEstimator`.

    Attributes:
        measurement_std: ``σ_a``, the std of the human's acceleration around the game's prediction, per axis
            [m/s²], in ``(0, inf)``; the default is the scenario-3 human's noise ``a_max/5`` for the human's
            ``a_max = 5``. A noise-free game human is followed faster with a smaller value.
        prior_std: Std of the initial logit of each weight around the nominal one, in ``(0, inf)``; wide by
            default, since the nominal weight is only a guess about the human.
        process_std: ``q``, the std of the logit's random walk per step, in ``[0, inf)``; it sets how fast the
            estimate follows a change of behaviour.
        bounds: ``(low, high)``: the estimate is clipped to this sub-interval of (0, 1) before it is played.
        estimate_alpha: Estimate α (else keep the nominal one).
        estimate_beta: Estimate β (else keep the nominal one).
        tied: Estimate one weight ``θ = α = β`` (the paper's β = α; the default): the band, active most of the
            time, then informs the obstacle weight too, which its own short active phases barely do. It starts
            from the mean of the nominal logits. ``False`` estimates α and β separately.
        caution: The robot plays the weights this many standard deviations (in logit) below the estimate, in
            ``[0, 5]``: while the estimate is uncertain it takes over the human's share, and as the evidence that
            the human shares the work grows, the weights it plays approach the estimate. ``0`` plays the
            estimate itself. The default 1 was chosen on scenario-3 seeds apart from the reported ones (base
            seed 1, 40 runs at nominal α = 0.5: 31 successes against 27 with 0; 2 gave 31 too).
    """

    measurement_std: float = 1.0
    prior_std: float = 3.0
    process_std: float = 0.05
    bounds: tuple[float, float] = (0.02, 0.98)
    estimate_alpha: bool = True
    estimate_beta: bool = True
    tied: bool = True
    caution: float = 1.0

    def __post_init__(self) -> None:
        check_positive("measurement_std", self.measurement_std)
        check_positive("prior_std", self.prior_std)
        check_range("process_std", self.process_std, 0.0, 10.0, closed=True)
        check_range("caution", self.caution, 0.0, 5.0, closed=True)
        low, high = self.bounds
        if not 0.0 < low < high < 1.0:
            raise ValueError(f"bounds must satisfy 0 < low < high < 1, got {self.bounds!r}")
        if not (self.estimate_alpha or self.estimate_beta):
            raise ValueError("estimate_alpha and estimate_beta cannot both be False")
        if self.tied and not (self.estimate_alpha and self.estimate_beta):
            raise ValueError("tied needs estimate_alpha and estimate_beta (set tied=False to estimate one)")


# ============================================================================================ sensitivity
class _Sensitivity:
    """``∂a_1(0)/∂θ`` of one structure as one compiled kernel: a solve with the semismooth Newton matrix.

    At a solution with strict complementarity the Newton matrix ``H = D_a + D_b ∇F`` of the Fischer–Burmeister
    reformulation (:mod:`experts.mcp.semismooth`) has the rows ``λ∇F_i`` on basic bounded variables, ``λe_i`` on
    variables at their bound and ``∇F_i`` on free ones, so ``H dz = −D_b ∂F/∂θ`` is exactly the implicit-function
    system of the module docstring (the variables at their bound get ``dz_i = 0``). It is factorised by CasADi's
    sparse QR inside compiled code, at about the cost of a Newton step. θ = (α, β) enters through the row weights:
    ``w_1 = α`` on the band rows and β on the obstacle rows, ``w_2 = 1 − w_1``.
    """

    def __init__(self, structure: GameStructure) -> None:
        s = structure
        z, p = s.problem.z, s.problem.p
        lay = s.p_layout
        dF_dw1 = ca.jacobian(s.problem.F, p[lay.slice("w1")])
        dF_dw2 = ca.jacobian(s.problem.F, p[lay.slice("w2")])
        rows = np.zeros((s.n_shared, 2))
        rows[: 2 * s.horizon, 0] = 1.0
        rows[2 * s.horizon :, 1] = 1.0
        dtheta = ca.mtimes(dF_dw1 - dF_dw2, ca.DM(rows))
        _, da, db = reformulate(s.problem, SolverConfig().penalty)
        H = ca.diag(da) + ca.mtimes(ca.diag(db), ca.jacobian(s.problem.F, z))
        a1 = [int(i) for i in s.z_layout.index("a1")[0]]  # a_1(0), x and y
        zm, pm = ca.MX.sym("z", s.n), ca.MX.sym("p", lay.size)
        system = ca.Function("sensitivity_system", [z, p], [H, ca.mtimes(ca.diag(db), dtheta)])
        H_m, rhs_m = system(zm, pm)
        dz = -ca.solve(H_m, rhs_m, "qr")
        fun = ca.Function("game_sensitivity", [zm, pm], [ca.densify(dz[a1, :])])
        funs = compile_kernels({"sensitivity": fun}, None) or {"sensitivity": fun}
        self._z, self._p = np.zeros(s.n), np.zeros(lay.size)
        self._kernel = Kernel(funs["sensitivity"], [self._z, self._p])

    def human_acceleration(self, solution: GameSolution) -> np.ndarray | None:
        """``∂a_1(0)/∂(α, β)`` ``(2, 2)`` at ``solution`` (``None`` if the system is singular or not finite)."""
        self._z[:], self._p[:] = solution.z, solution.parameters
        if not self._kernel():
            return None
        out = self._kernel.out[0].reshape(2, 2).T.copy()  # column-major (2 rows of a_1, 2 columns of θ)
        return out if np.all(np.isfinite(out)) else None


@functools.lru_cache(maxsize=64)
def _sensitivity(key: tuple[int, int, int, bool]) -> _Sensitivity:
    return _Sensitivity(build_game(*key))


def human_acceleration_sensitivity(solution: GameSolution) -> np.ndarray | None:
    """``∂a_1(0)/∂(α, β)``, ``(2, 2)``, at a converged solution (``None`` if the basic system is singular).

    See the module docstring (implicit function theorem with the active set fixed).
    """
    return _sensitivity(solution.structure.key).human_acceleration(solution)


# ============================================================================================ the filter
@dataclass
class ResponsibilityEstimator:
    """Extended Kalman filter on ``logit(α, β)`` (see the module docstring).

    Args:
        config: The filter's settings.

    Attributes:
        mean: The logit estimate ``(2,)``.
        covariance: Its covariance ``(2, 2)``.
        updates: Measurements used so far.
        skipped: Measurements that carried no usable linearisation (singular basic system).
    """

    config: EstimatorConfig = field(default_factory=EstimatorConfig)
    mean: np.ndarray = field(default_factory=lambda: np.zeros(2))
    covariance: np.ndarray = field(default_factory=lambda: np.eye(2))
    updates: int = 0
    skipped: int = 0

    def reset(self, alpha: float, beta: float) -> None:
        """Start from the nominal weights with the prior variance."""
        for name, value in (("alpha", alpha), ("beta", beta)):
            check_range(name, value, 0.0, 1.0)
        self.mean = _logit(np.array([alpha, beta], dtype=float))
        if self.config.tied:
            self.mean[:] = self.mean.mean()
        self.covariance = self.config.prior_std**2 * self._shape()
        self.updates = self.skipped = 0

    def _active(self) -> np.ndarray:
        return np.array([self.config.estimate_alpha, self.config.estimate_beta], dtype=float)

    def _shape(self) -> np.ndarray:
        """The covariance shape of one unit of uncertainty: diagonal, or rank one for a tied weight."""
        active = self._active()
        return np.outer(active, active) if self.config.tied else np.diag(active)

    @property
    def estimate(self) -> tuple[float, float]:
        """``(α̂, β̂)``, clipped to :attr:`EstimatorConfig.bounds`."""
        low, high = self.config.bounds
        alpha, beta = np.clip(_sigmoid(self.mean), low, high)
        return float(alpha), float(beta)

    @property
    def played(self) -> tuple[float, float]:
        """The weights the robot plays: ``caution`` standard deviations below the estimate in logit, clipped."""
        low, high = self.config.bounds
        shifted = self.mean - self.config.caution * np.sqrt(np.maximum(np.diag(self.covariance), 0.0))
        alpha, beta = np.clip(_sigmoid(shifted), low, high)
        return float(alpha), float(beta)

    @property
    def std(self) -> tuple[float, float]:
        """Std of ``(α̂, β̂)`` by the delta method (``θ(1 − θ)·std(logit θ)``)."""
        theta = _sigmoid(self.mean)
        out = theta * (1 - theta) * np.sqrt(np.maximum(np.diag(self.covariance), 0.0))
        return float(out[0]), float(out[1])

    def update(self, measured: np.ndarray, solution: GameSolution) -> bool:
        """One predict-and-correct step with the human's measured acceleration ``(2,)`` [m/s²].

        Args:
            measured: The human's acceleration over the step that followed ``solution``'s state.
            solution: The converged game the robot played at that state, with the current estimate.

        Returns:
            Whether the measurement was used.

        Raises:
            ValueError: ``measured`` is not a finite ``(2,)`` array.
        """
        try:
            y = np.asarray(measured, dtype=float)
        except (TypeError, ValueError):
            y = np.full(1, np.nan)
        if y.shape != (2,) or not np.all(np.isfinite(y)):
            raise ValueError(f"measured must be a finite (2,) acceleration, got {measured!r}")
        q = self.config.process_std
        self.covariance = self.covariance + q * q * self._shape()
        if not solution.converged:
            self.skipped += 1
            return False
        sensitivity = human_acceleration_sensitivity(solution)
        if sensitivity is None:
            self.skipped += 1
            return False
        theta = _sigmoid(self.mean)
        H = sensitivity * (theta * (1 - theta) * self._active())[None, :]  # ∂a/∂φ
        # the solve was played at other weights than the estimate (caution): carry its prediction over to the
        # estimate along the sensitivity
        lay, N = solution.structure.p_layout, solution.structure.horizon
        w1 = solution.parameters[lay.slice("w1")]
        played = np.array([w1[0], w1[2 * N] if w1.size > 2 * N else w1[0]])
        predicted = solution.accelerations[0, 0] + sensitivity @ ((theta - played) * self._active())
        S = H @ self.covariance @ H.T + self.config.measurement_std**2 * np.eye(2)
        gain = self.covariance @ H.T @ np.linalg.inv(S)
        self.mean = self.mean + gain @ (y - predicted)
        if self.config.tied:  # equal in exact arithmetic (rank-one covariance); keep them bit-equal
            self.mean[:] = self.mean.mean()
        self.covariance = (np.eye(2) - gain @ H) @ self.covariance
        self.covariance = 0.5 * (self.covariance + self.covariance.T)
        self.updates += 1
        return True


def _logit(theta: np.ndarray) -> np.ndarray:
    return np.log(theta) - np.log1p(-theta)


def _sigmoid(phi: np.ndarray) -> np.ndarray:
    return 1.0 / (1.0 + np.exp(-np.clip(phi, -50.0, 50.0)))


__all__ = ["EstimatorConfig", "ResponsibilityEstimator", "human_acceleration_sensitivity"]
