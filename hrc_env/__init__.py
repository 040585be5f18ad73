"""Payload-carrying human-robot task: model, scenarios, PettingZoo and Gymnasium environments."""

from hrc_env.config import AGENTS, HUMAN, ROBOT, CostConfig, RewardConfig, TaskConfig
from hrc_env.registration import ENV_ID, register_envs
from hrc_env.scenarios import Scenario, ScenarioSampler, paper_scenario, random_scenario

register_envs()

__all__ = [
    "AGENTS",
    "ENV_ID",
    "HUMAN",
    "ROBOT",
    "CostConfig",
    "RewardConfig",
    "Scenario",
    "ScenarioSampler",
    "TaskConfig",
    "paper_scenario",
    "random_scenario",
    "register_envs",
]
