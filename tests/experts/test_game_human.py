"""The game human as a batched human: the single env's game human per sub-env, resets, statistics, pickling."""

import pickle

import numpy as np
import pytest

from experts.expert import GNEExpert
from experts.game import build_game
from experts.game_human import GameHuman
from hrc_env.envs.v1 import PayloadCarryRobotEnvV1
from hrc_env.envs.vector import PayloadCarryVectorEnv
from hrc_env.humans import MixedHuman, PolicyHuman

B = 3


def _actions(step: int) -> np.ndarray:
    """Robot actions that differ between sub-envs, so that their games differ."""
    return np.stack([np.array([np.cos(0.3 * step + i), np.sin(0.2 * step - i)]) * 0.4 for i in range(B)])


def test_each_sub_env_is_the_single_env_with_the_game_human():
    """Sub-env i, driven by its own expert, is the single env with a ``GNEExpert.paper("human")`` seeded s + i."""
    kwargs = {"scenario": 3, "alpha": (0.05, 0.5)}
    vec = PayloadCarryVectorEnv(B, human=GameHuman(), **kwargs)
    singles = [PayloadCarryRobotEnvV1(human=PolicyHuman(GNEExpert.paper("human")), **kwargs) for _ in range(B)]
    obs, _ = vec.reset(seed=40)
    for i, env in enumerate(singles):
        np.testing.assert_allclose(obs[i], env.reset(seed=40 + i)[0], atol=1e-6)
    live = np.ones(B, dtype=bool)
    for step in range(25):
        actions = _actions(step)
        obs, rewards, terms, truncs, info = vec.step(actions)
        for i in np.flatnonzero(live):
            o, r, term, trunc, single_info = singles[i].step(actions[i])
            np.testing.assert_allclose(info["human_action"][i], single_info["human_action"], atol=1e-9)
            np.testing.assert_allclose(obs[i], o, atol=1e-5)
            assert rewards[i] == pytest.approx(r, rel=1e-6, abs=1e-6) and (terms[i], truncs[i]) == (term, trunc)
            live[i] = not (term or trunc)
    moved = np.abs(info["human_action"]).sum(axis=1)
    assert np.all(moved > 0)  # the game human acts: the comparison was not of zeros


def test_a_reset_forgets_only_its_sub_envs_warm_start_and_keeps_the_counts():
    human = GameHuman()
    env = PayloadCarryVectorEnv(B, human=human, scenario=2)
    env.reset(seed=0)
    for _ in range(4):
        _, _, terms, truncs, _ = env.step(np.zeros((B, 2)))  # a still robot: no sub-env ends
        assert not np.any(terms | truncs)
    assert all(expert.solution is not None for expert in human.experts)
    before = human.stats()
    assert before["steps"] == 4 * B and before["solves"] >= before["steps"]
    mask = np.array([True, False, True])
    human.reset_batch(mask)
    assert [expert.solution is None for expert in human.experts] == mask.tolist()
    assert human.experts[0].stats.solve_times == [] and human.experts[1].stats.solve_times != []
    assert human.stats() == before  # cleared lists, kept totals


def test_a_pickled_env_with_the_game_human_continues_identically():
    """Training checkpoints pickle the env: the experts' warm starts must survive it."""
    env = PayloadCarryVectorEnv(B, human=MixedHuman([(GameHuman(), 2.0), ("virtual_target", 1.0)]), scenario=3)
    env.reset(seed=5)
    for step in range(3):
        env.step(_actions(step))
    copy = pickle.loads(pickle.dumps(env))
    for step in range(3, 15):
        got, want = copy.step(_actions(step)), env.step(_actions(step))
        np.testing.assert_array_equal(got[0], want[0])
        np.testing.assert_array_equal(got[1], want[1])


def _rollout(human, steps, env=None, start=0):
    if env is None:
        env = PayloadCarryVectorEnv(4, human=human, scenario=3)
        env.reset(seed=11)
    return env, [env.step(np.full((4, 2), 0.2 * np.sin(0.4 * step)))[:2] for step in range(start, start + steps)]


def test_worker_processes_give_the_same_episodes_and_keep_their_state_through_pickling_and_resizing():
    """The games are deterministic, so where they are solved must not matter; the workers own the warm starts."""
    serial, want = _rollout(GameHuman(), 16)
    human = GameHuman(workers=2)
    env, got = _rollout(human, 8)
    assert len(human._processes) == 2 and [len(b.experts) for b in human.blocks] == [2, 2]
    copy = pickle.loads(pickle.dumps(env))  # fetched from the workers; the copy starts its own
    human.set_workers(3)  # re-split mid-episode, state kept
    _, rest = _rollout(None, 8, env, start=8)
    _, copy_rest = _rollout(None, 8, copy, start=8)
    for (o, r), (o2, r2) in zip(want, got + rest, strict=True):
        np.testing.assert_array_equal(o, o2)
        np.testing.assert_array_equal(r, r2)
    for (o, _), (o2, _) in zip(want[8:], copy_rest, strict=True):
        np.testing.assert_array_equal(o, o2)
    assert human.stats() == serial.human.stats() and len(human._processes) == 3
    human.close()
    assert human._processes == [] and human.stats() == serial.human.stats()  # still usable in this process
    copy.human.close()


def test_an_error_in_a_worker_is_raised_in_the_parent():
    human = GameHuman(workers=2)
    env = PayloadCarryVectorEnv(2, human=human, scenario=1)
    env.reset(seed=0)
    with pytest.raises(ValueError, match=r"obs must have shape \(28,\)") as raised:
        human.act_batch(np.zeros((2, 5)), np.random.default_rng(0))
    assert "in the game-human worker" in "".join(raised.value.__notes__)  # with the worker's traceback
    _, _, _, _, info = env.step(np.zeros((2, 2)))  # the workers still answer
    assert np.all(np.abs(info["human_action"]).sum(axis=1) > 0)
    human.close()


def test_a_dead_worker_is_an_error_that_stops_the_others_and_a_new_bind_recovers():
    human = GameHuman(workers=2)
    env = PayloadCarryVectorEnv(2, human=human, scenario=1)
    env.reset(seed=0)
    first, second = human._processes
    first.kill()
    first.join()
    with pytest.raises(RuntimeError, match="game-human worker stopped"):
        env.step(np.zeros((2, 2)))
    assert human._processes == [] and not second.is_alive()
    with pytest.raises(RuntimeError, match="bind it again"):
        env.step(np.zeros((2, 2)))
    human.bind(2, env.config)
    env.reset(seed=0)
    env.step(np.zeros((2, 2)))
    env.close()  # the vector env closes its human: the workers end
    assert human._processes == []


def test_a_block_without_sub_envs_starts_no_worker():
    human = GameHuman(workers=2)
    env = PayloadCarryVectorEnv(2, human=MixedHuman([(human, 0.01), ("virtual_target", 1.0)]), scenario=1)
    env.reset(seed=0)
    env.step(np.zeros((2, 2)))
    assert human.num_envs == 0 and human._processes == [] and human.stats()["steps"] == 0


def test_a_game_structure_pickles_as_its_cached_self():
    structure = build_game(10, 2, 10)
    assert pickle.loads(pickle.dumps(structure)) is structure


def test_bad_input_is_named():
    with pytest.raises(ValueError, match="players"):
        GameHuman(players="robot")
    for workers in (-1, 257, 1.5, True):
        with pytest.raises(ValueError, match=r"workers must be an integer in \[0, 256\]"):
            GameHuman(workers=workers)
    human = GameHuman()
    PayloadCarryVectorEnv(2, human=human, scenario=1)
    with pytest.raises(ValueError, match="obs must hold 2"):
        human.act_batch(np.zeros((3, 40)), np.random.default_rng(0))
