"""The batched two-agent API of payload_carry_v1: PettingZoo's conventions, equality with the parallel env."""

import numpy as np
import pytest
from gymnasium.vector import AutoresetMode

from hrc_env import payload_carry_v1

B = 5


def test_pettingzoo_conventions():
    env = payload_carry_v1.vector_parallel_env(num_envs=B, scenario=2)
    single = payload_carry_v1.parallel_env(scenario=2)
    assert env.possible_agents == single.possible_agents == ["human", "robot"] and env.agents == env.possible_agents
    for agent in env.possible_agents:
        assert env.single_observation_space(agent) == single.observation_space(agent)
        assert env.single_action_space(agent) == single.action_space(agent)
        assert env.observation_space(agent).shape == (B, 28) and env.action_space(agent).shape == (B, 2)
    obs, infos = env.reset(seed=0)
    assert set(obs) == set(infos) == set(env.possible_agents)
    for agent in env.possible_agents:
        assert env.observation_space(agent).contains(obs[agent])
    out = env.step({agent: env.action_space(agent).sample() for agent in env.agents})
    for part in out:
        assert set(part) == set(env.possible_agents)
    assert out[1]["robot"].shape == out[2]["robot"].shape == (B,)
    assert env.metadata["name"] == "payload_carry_v1_vector"


@pytest.mark.parametrize("mode", [AutoresetMode.NEXT_STEP, AutoresetMode.SAME_STEP])
def test_each_sub_env_is_the_parallel_env(mode):
    env = payload_carry_v1.vector_parallel_env(num_envs=B, scenario=3, alpha=(0.05, 0.6), autoreset_mode=mode)
    singles = [payload_carry_v1.parallel_env(scenario=3, alpha=(0.05, 0.6)) for _ in range(B)]
    obs, _ = env.reset(seed=20)
    for i, single in enumerate(singles):
        one, _ = single.reset(seed=20 + i)
        for agent in one:
            np.testing.assert_allclose(obs[agent][i], one[agent], atol=1e-6)
    rng = np.random.default_rng(2)
    ended = np.zeros(B, dtype=bool)
    for _ in range(40):
        actions = {agent: rng.uniform(-0.5, 0.5, (B, 2)) for agent in env.agents}
        obs, rewards, terms, truncs, infos = env.step(actions)
        for i in np.flatnonzero(~ended):
            one, r, term, trunc, info = singles[i].step({agent: actions[agent][i] for agent in env.agents})
            done = term["robot"] or trunc["robot"]
            for agent in env.possible_agents:
                seen = infos[agent]["final_obs"][i] if done and mode is AutoresetMode.SAME_STEP else obs[agent][i]
                np.testing.assert_allclose(seen, one[agent], atol=1e-5)
                assert rewards[agent][i] == pytest.approx(r[agent], rel=1e-6, abs=1e-6)
                assert (terms[agent][i], truncs[agent][i]) == (term[agent], trunc[agent])
                where = infos[agent]["final_info"] if done and mode is AutoresetMode.SAME_STEP else infos[agent]
                assert where["stage_cost"][i] == pytest.approx(info[agent]["stage_cost"], rel=1e-9)
                if done:
                    for key, value in info[agent]["metrics"].items():
                        assert where["metrics"][key][i] == pytest.approx(value, rel=1e-9, abs=1e-12)
            ended[i] = done
    assert ended.all()


def test_missing_agent_applies_zero_and_bad_actions_raise():
    a = payload_carry_v1.vector_parallel_env(num_envs=2, scenario=1)
    b = payload_carry_v1.vector_parallel_env(num_envs=2, scenario=1)
    with pytest.raises(RuntimeError, match="before reset"):
        a.step({})
    a.reset(seed=0)
    b.reset(seed=0)
    u = np.full((2, 2), 0.3)
    got = a.step({"robot": u})[0]
    want = b.step({"robot": u, "human": np.zeros((2, 2))})[0]
    np.testing.assert_array_equal(got["human"], want["human"])
    with pytest.raises(ValueError, match=r"unknown \['pilot'\]"):
        a.step({"pilot": u})
    with pytest.raises(ValueError, match=r"actions\[human\] must have shape \(2, 2\)"):
        a.step({"human": np.zeros(3)})
    with pytest.raises(ValueError, match=r"actions\[robot\] must be finite"):
        a.step({"robot": np.full((2, 2), np.inf)})
