"""Numbers in the docstrings are checked against the code, so the docs stay true."""

import re

import numpy as np

from hrc_env import RewardConfig, TaskConfig, observation, payload_carry_v0
from hrc_env.observation import observation_size, state_size


def _table_rows(doc: str) -> list[list[str]]:
    rules = [i for i, line in enumerate(doc.splitlines()) if line.startswith("=" * 11)]
    body = doc.splitlines()[rules[1] + 1 : rules[2]]  # between the header rule and the closing rule
    return [re.split(r"\s{2,}", line.strip()) for line in body if line.strip()]


def test_observation_table_covers_every_index_once():
    K = 2
    covered: list[int] = []
    for index, *_ in _table_rows(observation.__doc__):
        for raw in index.split(","):
            part = raw.strip()
            if "j" in part:  # one entry per obstacle slot
                base = int(part.split("+")[0])
                covered += [base + 4 * j for j in range(K)]
            elif "K" in part:
                covered.append(int(part.split("+")[0]) + 4 * K)
            else:
                covered.append(int(part))
    assert sorted(covered) == list(range(observation_size(K)))


def test_sizes_in_the_docs():
    assert observation_size(3) == 28 and "16 + 4K" in observation.__doc__
    assert state_size(3) == 27 and "15 + 4K" in observation.__doc__
    assert "so 28 entries" in payload_carry_v0.__doc__
    env = payload_carry_v0.parallel_env()
    assert env.observation_space("robot").shape == (28,) and env.state_space.shape == (27,)


def _number(pattern: str, text: str) -> float:
    match = re.search(pattern, text)
    assert match, pattern
    return float(match.group(1))


def test_reward_and_episode_defaults_in_the_env_docstring():
    doc, rew, cfg = " ".join(payload_carry_v0.__doc__.split()), RewardConfig(), TaskConfig()
    assert _number(r"``band_penalty`` \(default ([\d.e+]+)\)", doc) == rew.band_penalty
    assert _number(r"``collision_penalty`` \(default ([\d.e+]+)\)", doc) == rew.collision_penalty
    assert _number(r"``drop_penalty`` \(default ([\d.e+]+)\)", doc) == rew.drop_penalty
    assert _number(r"λ_a = ([\d.e+]+),", doc) == cfg.cost.lambda_a
    assert _number(r"λ_s = ([\d.e+]+)\)", doc) == cfg.cost.lambda_s
    assert _number(r"``goal_tolerance`` \(([\d.]+) m\)", doc) == cfg.goal_tolerance
    assert _number(r"max_cycles\)`` steps \(default (\d+)\)", doc) == cfg.max_steps
    assert np.isclose(cfg.drop_distance, 10 * cfg.band_tolerance) and "default 10·ε" in doc
