"""Online responsibility estimation: the sensitivity, the filter, the adaptive expert in closed loop."""

from __future__ import annotations

import numpy as np
import pytest

from experts.expert import GNEExpert
from experts.game import solve_game
from experts.mcp import SolverConfig
from experts.reproduction import adaptive
from experts.reproduction.montecarlo import episode_config, run_seed
from experts.responsibility import EstimatorConfig, ResponsibilityEstimator, human_acceleration_sensitivity
from hrc_env.config import HUMAN
from hrc_env.envs.robot import PayloadCarryRobotEnv
from hrc_env.humans import GoalSeekingHuman, SwitchingHuman, VirtualTargetHuman
from tests.experts.game.test_game import _instance

CONFIG = episode_config()
TIGHT = SolverConfig(tol=1e-10)


@pytest.mark.parametrize("seed", [1, 2, 6, 9])
def test_sensitivity_matches_central_differences_of_the_equilibrium(seed: int) -> None:
    """∂a_1(0)/∂(α, β) by the implicit function theorem against re-solving at α ± h and β ± h."""
    inst = _instance(seed, n_obstacles=1 + seed % 3)
    args = (inst["x0"], inst["targets"], inst["obstacles"])
    a, b, h = inst["alpha"], inst["beta"], 1e-5
    sol = solve_game(*args, a, b, max_obstacles=3, solver=TIGHT)
    assert sol.converged
    sensitivity = human_acceleration_sensitivity(sol)
    assert sensitivity is not None and sensitivity.shape == (2, 2)
    columns = []
    for da, db in ((h, 0.0), (0.0, h)):
        up = solve_game(*args, a + da, b + db, max_obstacles=3, solver=TIGHT, warm_start=sol)
        down = solve_game(*args, a - da, b - db, max_obstacles=3, solver=TIGHT, warm_start=sol)
        columns.append((up.accelerations[0, 0] - down.accelerations[0, 0]) / (2 * h))
    reference = np.array(columns).T
    assert np.abs(sensitivity).max() > 0.1  # an informative instance (the band is active)
    assert np.allclose(sensitivity, reference, rtol=1e-4, atol=1e-4)


@pytest.mark.parametrize(("scenario", "true", "nominal"), [(1, 0.1, 0.5), (2, 0.3, 0.05)])
def test_the_estimate_recovers_a_known_alpha_from_a_game_human(scenario: int, true: float, nominal: float) -> None:
    """The human is the game's own human side at ``true``; the robot is told ``nominal`` and estimates."""
    result = adaptive.run_cooperative_estimate(scenario, true, nominal, None, CONFIG, max_steps=40)
    estimates = result["estimates"]
    assert estimates[0, 0] == pytest.approx(nominal)  # it starts from the observation's weight
    assert abs(estimates[-1, 0] - true) < 0.01 and estimates[-1, 1] == pytest.approx(estimates[-1, 0])  # tied
    settle = adaptive.settling_step(estimates, true)
    assert settle is not None and settle <= 20  # within 2 s
    # no needless takeover: the human does the share of effort the game with the true α gives it
    assert adaptive.effort_share(result["trajectory"]) == pytest.approx(adaptive.effort_share(result["reference"]),
                                                                        abs=0.02)  # fmt: skip


def test_separate_weights_and_a_silent_measurement_leave_the_estimate_alone() -> None:
    estimator = ResponsibilityEstimator(EstimatorConfig(tied=False, estimate_beta=False, process_std=0.0))
    estimator.reset(0.3, 0.4)
    inst = _instance(6, n_obstacles=1)
    sol = solve_game(inst["x0"], inst["targets"], inst["obstacles"], 0.3, 0.4, max_obstacles=3)
    before = estimator.covariance.copy()
    assert estimator.update(sol.accelerations[0, 0], sol)  # exactly the prediction: no innovation
    assert estimator.estimate == pytest.approx((0.3, 0.4))
    assert estimator.covariance[1, 1] == 0.0 and estimator.covariance[0, 0] < before[0, 0]  # α learnt, β fixed
    assert estimator.std[1] == 0.0 and estimator.updates == 1


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"measurement_std": 0.0}, "measurement_std"),
        ({"prior_std": -1.0}, "prior_std"),
        ({"process_std": -0.1}, "process_std"),
        ({"bounds": (0.0, 0.5)}, "bounds"),
        ({"bounds": (0.6, 0.5)}, "bounds"),
        ({"estimate_alpha": False, "estimate_beta": False}, "cannot both be False"),
        ({"tied": True, "estimate_beta": False}, "tied needs"),
    ],
)
def test_bad_estimator_settings_name_the_field(kwargs: dict, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        EstimatorConfig(**kwargs)


def test_bad_estimator_input_is_a_clear_error() -> None:
    estimator = ResponsibilityEstimator()
    with pytest.raises(ValueError, match="alpha must be in"):
        estimator.reset(1.5, 0.5)
    estimator.reset(0.5, 0.5)
    inst = _instance(6, n_obstacles=1)
    sol = solve_game(inst["x0"], inst["targets"], inst["obstacles"], 0.5, max_obstacles=3)
    for bad in ([1.0], [np.nan, 0.0], "fast"):
        with pytest.raises(ValueError, match="measured must be a finite"):
            estimator.update(bad, sol)  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="adapt=True needs players='robot'"):
        GNEExpert("both", adapt=True)
    with pytest.raises(TypeError, match="estimator must be an EstimatorConfig"):
        GNEExpert("robot", adapt=True, estimator={"tied": True})  # type: ignore[arg-type]


@pytest.mark.parametrize("human", ["virtual_target", "goal_seeking", "switching"])
def test_the_adaptive_expert_never_raises_in_closed_loop(human: str) -> None:
    models = {
        "virtual_target": VirtualTargetHuman(noise_std=CONFIG.a_max[HUMAN] / 5.0),
        "goal_seeking": GoalSeekingHuman(),
        "switching": SwitchingHuman(GoalSeekingHuman(), VirtualTargetHuman(), 0.3),
    }
    env = PayloadCarryRobotEnv(scenario=3, config=CONFIG, human=models[human], alpha=0.5, beta=0.5)
    expert = GNEExpert.paper("robot", CONFIG, adapt=True)
    obs, _ = env.reset(seed=run_seed(0, 0.5, 3))
    assert expert.responsibility_estimate is None
    done = False
    while not done:
        action = expert.act(obs)
        assert np.all(np.isfinite(action))
        obs, _, terminated, truncated, _ = env.step(action)
        done = terminated or truncated
    alpha, beta = expert.responsibility_estimate
    assert 0.02 <= alpha <= 0.98 and alpha == beta
    assert len(expert.stats.estimates) == expert.stats.steps
    expert.reset()
    assert expert.responsibility_estimate is None  # a new episode starts from the nominal weights again


def test_switching_human_changes_model_at_the_fraction() -> None:
    class Constant(GoalSeekingHuman):
        def __init__(self, value: float) -> None:
            self.value = value

        def act(self, obs: np.ndarray) -> np.ndarray:
            return np.full(2, self.value)

    human = SwitchingHuman(Constant(1.0), Constant(-1.0), 0.25)
    obs = np.zeros(16 + 4 * 3)
    obs[-1] = 0.8  # 80 % of the episode left: before the switch
    assert human.act(obs)[0] == 1.0
    obs[-1] = 0.7
    assert human.act(obs)[0] == -1.0
    with pytest.raises(ValueError, match="switch must be in"):
        SwitchingHuman(GoalSeekingHuman(), GoalSeekingHuman(), 1.0)
    with pytest.raises(ValueError, match="first must be a HumanModel"):
        SwitchingHuman(object(), GoalSeekingHuman())  # type: ignore[arg-type]


def test_a_cautious_robot_plays_below_the_estimate_until_the_evidence_is_in() -> None:
    cautious, plain = (
        ResponsibilityEstimator(EstimatorConfig(caution=1.0)),
        ResponsibilityEstimator(EstimatorConfig(caution=0.0)),
    )
    for estimator in (cautious, plain):
        estimator.reset(0.5, 0.5)
    assert plain.played == plain.estimate == pytest.approx((0.5, 0.5))
    alpha, beta = cautious.played
    assert alpha == beta < 0.1  # one prior std (3 in logit) below 0.5
    cautious.covariance = cautious.covariance * 1e-6  # a confident estimate: the played weights meet it
    assert cautious.played == pytest.approx(cautious.estimate, abs=2e-3)
    with pytest.raises(ValueError, match="caution"):
        EstimatorConfig(caution=-1.0)
