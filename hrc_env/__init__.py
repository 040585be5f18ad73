"""Payload-carrying human-robot task: model, scenarios, PettingZoo and Gymnasium environments."""

from hrc_env.config import AGENTS, HUMAN, ROBOT, CostConfig, RewardConfig, RewardV1Config, TaskConfig
from hrc_env.registration import ENV_ID, ENV_ID_V1, register_envs
from hrc_env.scenarios import Scenario, ScenarioSampler, paper_scenario, random_scenario

register_envs()

__all__ = [
    "AGENTS",
    "ENV_ID",
    "ENV_ID_V1",
    "HUMAN",
    "ROBOT",
    "CostConfig",
    "RewardConfig",
    "RewardV1Config",
    "Scenario",
    "ScenarioSampler",
    "TaskConfig",
    "paper_scenario",
    "random_scenario",
    "register_envs",
]
