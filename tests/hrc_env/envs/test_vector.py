"""Native vector envs of v1: equal to the single env step for step, Gymnasium's autoreset, sampling, validation."""

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.vector import AutoresetMode, SyncVectorEnv
from scipy import stats

from hrc_env import ScenarioSampler, TaskConfig, dynamics, payload_carry_v1, random_scenario
from hrc_env.config import RewardV1Config
from hrc_env.envs.v1 import METRICS, PayloadCarryRobotEnvV1
from hrc_env.envs.vector import PayloadCarryVectorEnv
from hrc_env.humans import GoalSeekingHuman, VirtualTargetHuman
from hrc_env.registration import ENV_ID_V1
from hrc_env.sampling import sample_scenarios

B = 6
HUMANS = {"goal_seeking": GoalSeekingHuman, "virtual_target": lambda: VirtualTargetHuman(noise_std=0.0)}


def assert_infos_equal(got, want, path="infos"):
    """Batched infos (Gymnasium's dict of arrays with ``_key`` masks, nested) are equal."""
    assert set(got) == set(want), (path, sorted(set(got) ^ set(want)))
    for key, value in want.items():
        if isinstance(value, dict):
            assert_infos_equal(got[key], value, f"{path}[{key}]")
        elif value.dtype == object:
            for g, w in zip(got[key], value, strict=True):
                assert (g is None) == (w is None), (path, key)
                if w is not None:
                    np.testing.assert_allclose(g, w, atol=1e-5, err_msg=f"{path}[{key}]")
        elif key.startswith("_") or value.dtype == bool:
            np.testing.assert_array_equal(got[key], value, err_msg=f"{path}[{key}]")
        else:
            np.testing.assert_allclose(got[key], value, rtol=1e-6, atol=1e-6, err_msg=f"{path}[{key}]")


@pytest.mark.parametrize("mode", [AutoresetMode.NEXT_STEP, AutoresetMode.SAME_STEP])
@pytest.mark.parametrize("human", ["goal_seeking", "virtual_target"])
def test_equal_to_sync_vector_env_of_single_envs_over_many_episodes(mode, human):
    """Fixed scenario, fixed weights, deterministic human: every episode is the single env's, autoresets included."""
    kwargs = {"scenario": 2, "config": TaskConfig(terminate_on_collision=True)}
    vec = PayloadCarryVectorEnv(B, human=HUMANS[human]() if human == "virtual_target" else human,
                                autoreset_mode=mode, **kwargs)  # fmt: skip
    sync = SyncVectorEnv(
        [lambda: PayloadCarryRobotEnvV1(human=HUMANS[human](), **kwargs) for _ in range(B)], autoreset_mode=mode
    )
    obs, info = vec.reset(seed=7)
    sync_obs, sync_info = sync.reset(seed=7)
    np.testing.assert_allclose(obs, sync_obs, atol=1e-5)
    assert_infos_equal(info, sync_info)
    rng = np.random.default_rng(0)
    ended = 0
    for _ in range(60):
        actions = rng.uniform(-0.6, 0.6, (B, 2)).astype(np.float32)
        got, want = vec.step(actions), sync.step(actions)
        np.testing.assert_allclose(got[0], want[0], atol=1e-5)
        np.testing.assert_allclose(got[1], want[1], rtol=1e-6, atol=1e-6)
        np.testing.assert_array_equal(got[2], want[2])
        np.testing.assert_array_equal(got[3], want[3])
        assert_infos_equal(got[4], want[4])
        ended += int((got[2] | got[3]).sum())
    assert ended >= 2 * B  # several episodes per sub-env: the autoresets were compared too


@pytest.mark.parametrize("human", ["goal_seeking", "virtual_target"])
@pytest.mark.parametrize("clearance", [0.0, 1.0], ids=["v1", "clearance_cost"])
def test_sub_env_i_is_the_single_env_seeded_with_seed_plus_i(human, clearance):
    """With weight ranges the seeded reset draws sub-env i's weights as the single env with seed s + i does.

    With a clearance cost (a 3 m margin, so that scenario 3's obstacles exercise it) the rewards agree too.
    """
    reward = RewardV1Config(clearance_weight=clearance, clearance_margin=3.0)
    kwargs = {"scenario": 3, "alpha": (0.05, 0.9), "beta": (0.1, 0.6), "reward": reward}
    vec = gym.make_vec(ENV_ID_V1, num_envs=B, vectorization_mode="vector_entry_point", human=HUMANS[human](), **kwargs)
    singles = [PayloadCarryRobotEnvV1(human=HUMANS[human](), **kwargs) for _ in range(B)]
    obs, _ = vec.reset(seed=100)
    for i, env in enumerate(singles):
        np.testing.assert_allclose(obs[i], env.reset(seed=100 + i)[0], atol=1e-6)
    assert len(set(obs[:, -3].tolist())) == B  # the weights differ between sub-envs
    live, exercised = np.ones(B, dtype=bool), False
    rng = np.random.default_rng(1)
    for _ in range(40):
        actions = rng.uniform(-0.3, 0.3, (B, 2)).astype(np.float32)
        obs, rewards, terms, truncs, _ = vec.step(actions)
        for i in np.flatnonzero(live):
            o, r, term, trunc, info = singles[i].step(actions[i])
            exercised |= info["min_clearance"] < 3.0
            np.testing.assert_allclose(obs[i], o, atol=1e-5)
            assert rewards[i] == pytest.approx(r, rel=1e-6, abs=1e-6) and (terms[i], truncs[i]) == (term, trunc)
            live[i] = not (term or trunc)
    assert exercised
    vec.close()


def _episode_starts(env_obs_batches):
    """Start-goal distance, obstacle count and start clearance of the robot's first observations."""
    rows = np.concatenate(env_obs_batches).astype(float)
    start_goal = np.hypot(rows[:, 8], rows[:, 9])  # own target − own position (the robot's)
    slots = rows[:, 13:25].reshape(-1, 3, 4)  # relative centre x, y, radius, present
    count = slots[:, :, 3].sum(axis=1)
    human = rows[:, 4:6]  # relative to the robot, which sits at the origin of the relative frame
    gaps = dynamics.segment_clearance(human[:, None], np.zeros((1, 1, 2)), slots[:, :, :2], slots[:, :, 2])
    clearance = np.where(slots[:, :, 3] > 0.5, gaps, np.inf).min(axis=1)
    return start_goal, count, clearance[np.isfinite(clearance)]


def test_random_scenarios_match_the_single_envs_distribution():
    vec = PayloadCarryVectorEnv(256, human="goal_seeking")
    batches = [vec.reset(seed=s)[0] for s in range(8)]  # 2048 first episodes
    single = PayloadCarryRobotEnvV1(human="goal_seeking")
    rows = [single.reset(seed=10_000)[0][None]] + [single.reset()[0][None] for _ in range(2047)]
    v0 = [random_scenario(np.random.default_rng(s)) for s in range(1500)]
    distance_v, count_v, clearance_v = _episode_starts(batches)
    distance_s, count_s, clearance_s = _episode_starts(rows)
    assert stats.ks_2samp(distance_v, distance_s).pvalue > 1e-3
    assert stats.ks_2samp(clearance_v, clearance_s).pvalue > 1e-3 and clearance_v.min() > 0.3 - 1e-5
    table = [np.bincount(count_v.astype(int), minlength=4), np.bincount(count_s.astype(int), minlength=4)]
    assert stats.chi2_contingency(table).pvalue > 1e-3
    # Start and goal clearance of the sampler against v0's random_scenario (same distribution, other stream).
    batch = sample_scenarios(np.random.default_rng(0), 1500)

    def clearances(starts, goals, obstacles, counts):
        out = []
        for s, g, o, n in zip(starts, goals, obstacles, counts, strict=True):
            for pose in (s, g):
                if n:
                    out.append(dynamics.segment_clearance(pose[0], pose[1], o[:n, :2], o[:n, 2]).min())
        return np.array(out)

    new = clearances(batch.x0[:, :, :2], batch.targets, batch.obstacles, batch.n_obstacles)
    old = clearances(
        [s.initial_state()[:, :2] for s in v0], [s.targets(3.0) for s in v0], [s.obstacles for s in v0],
        [s.n_obstacles for s in v0],
    )  # fmt: skip
    assert stats.ks_2samp(new, old).pvalue > 1e-3
    travel_old = [np.linalg.norm(s.human_target - s.human_start[:2]) for s in v0]
    travel_new = np.linalg.norm(batch.human_target - batch.x0[:, 0, :2], axis=1)
    assert stats.ks_2samp(travel_new, travel_old).pvalue > 1e-3
    assert new.min() >= 0.3  # the sampler's margin


def test_same_seed_same_batch_with_random_scenarios_and_noisy_humans():
    def run(seed):
        env = PayloadCarryVectorEnv(16, alpha=(0.05, 0.5))
        out = [env.reset(seed=seed)[0]]
        rng = np.random.default_rng(0)
        for _ in range(30):
            obs, rewards, *_ = env.step(rng.uniform(-1, 1, (16, 2)))
            out += [obs, rewards[:, None].astype(np.float32)]
        return np.concatenate(out, axis=1)

    np.testing.assert_array_equal(run(5), run(5))
    assert not np.array_equal(run(5), run(6))


def test_metadata_spaces_and_make_vec():
    env = gym.make_vec(ENV_ID_V1, num_envs=4, vectorization_mode="vector_entry_point", autoreset_mode="SameStep")
    assert env.metadata["autoreset_mode"] is AutoresetMode.SAME_STEP
    assert set(env.metadata["autoreset_modes"]) == {AutoresetMode.NEXT_STEP, AutoresetMode.SAME_STEP}
    assert env.observation_space.shape == (4, 28) and env.action_space.shape == (4, 2)
    obs, info = env.reset(seed=0)
    assert env.observation_space.contains(obs) and info["_t"].all()
    obs, rewards, terms, truncs, info = env.step(env.action_space.sample())
    assert obs.dtype == np.float32 and rewards.shape == terms.shape == truncs.shape == (4,)
    assert PayloadCarryVectorEnv.metadata["autoreset_mode"] is AutoresetMode.NEXT_STEP


def test_metrics_where_episodes_end():
    env = PayloadCarryVectorEnv(8, scenario=1, human="goal_seeking")
    env.reset(seed=0)
    away = np.tile([[1.0, -1.0]], (8, 1))
    away[:4] = 0.0  # half the robots stay: they are not done when the others drop
    for _ in range(10):
        _, _, terms, _, info = env.step(away)
        if terms.any():
            break
    assert terms[4:].all() and not terms[:4].any()
    np.testing.assert_array_equal(info["_metrics"], terms)
    assert set(info["metrics"]) == set(METRICS) | {"_" + k for k in METRICS}
    assert (info["metrics"]["dropped"][4:] == 1.0).all() and (info["metrics"]["dropped"][:4] == 0.0).all()
    _, rewards, terms, _, info = env.step(away)  # NEXT_STEP: the dropped ones start over
    assert (rewards[4:] == 0.0).all() and not terms[4:].any() and (info["t"][4:] == 0).all()
    assert not info["_human_action"][4:].any() and info["_human_action"][:4].all()


def test_oversized_actions_are_projected_and_bad_ones_rejected():
    a = PayloadCarryVectorEnv(2, scenario=1, human="goal_seeking")
    b = PayloadCarryVectorEnv(2, scenario=1, human="goal_seeking")
    with pytest.raises(RuntimeError, match="before reset"):
        a.step(np.zeros((2, 2)))
    a.reset(seed=0)
    b.reset(seed=0)
    np.testing.assert_array_equal(a.step(np.array([[3.0, 4.0], [0.0, -9.0]]))[0], b.step([[0.6, 0.8], [0, -1]])[0])
    np.testing.assert_allclose(a.core.a[1, :, 0], [15.0, 20.0])  # (0.6, 0.8) · a_max = 25
    with pytest.raises(ValueError, match=r"actions must have shape \(2, 2\).*got \(2,\)"):
        a.step(np.zeros(2))
    with pytest.raises(ValueError, match=r"actions must be finite.*sub-env 1"):
        a.step(np.array([[0.0, 0.0], [np.nan, 0.0]]))


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"num_envs": 0}, r"num_envs must be an integer in \[1, inf\), got 0"),
        ({"num_envs": 2.5}, r"num_envs must be an integer"),
        ({"autoreset_mode": "Disabled"}, r"autoreset_mode must be one of \['NextStep', 'SameStep'\]"),
        ({"scenario": lambda rng: None}, r"scenario must be a Scenario, 1, 2, 3, a ScenarioSampler or None"),
        ({"human": object()}, r"human must be a BatchHuman"),
        ({"max_cycles": 0}, r"max_cycles must be an integer in \[1, inf\), got 0"),
        ({"render_mode": "rgb_array"}, r"render_mode must be None"),
        ({"config": {}}, r"config must be a TaskConfig, got dict"),
        ({"reward": 1.0}, r"reward must be a RewardV1Config or None, got float"),
        ({"alpha": 1.5}, r"alpha must be in \(0.0, 1.0\), got 1.5"),
    ],
)
def test_bad_constructor_arguments(kwargs, match):
    with pytest.raises(ValueError, match=match):
        PayloadCarryVectorEnv(**{"num_envs": 2, **kwargs})


def test_batched_humans_agree_with_the_single_ones():
    env = payload_carry_v1.parallel_env(scenario=ScenarioSampler(n_obstacles=2))
    rows = []
    for seed in range(30):
        obs, _ = env.reset(seed=seed)
        for _ in range(int(seed % 7)):
            obs, *_ = env.step({a: np.random.default_rng(seed).uniform(-0.2, 0.2, 2) for a in env.agents})
            if not env.agents:
                break
        rows.append(obs["human"])
    batch = np.array(rows)
    batch[:, -1] = np.linspace(0.0, 1.0, len(rows))  # both phases of the virtual target
    for make in HUMANS.values():
        human = make()
        human.reset(np.random.default_rng(0), TaskConfig())
        one = np.array([human.act(row) for row in batch])
        np.testing.assert_allclose(human.act_batch(batch, np.random.default_rng(0)), one, rtol=1e-9, atol=1e-12)


def test_sample_scenarios_are_valid_and_seeded():
    config = TaskConfig()
    batch = sample_scenarios(np.random.default_rng(3), 64, oversample=1)
    for i in range(len(batch)):
        batch.scenario(i).validate(config)
    again = sample_scenarios(np.random.default_rng(3), 64, oversample=1)
    np.testing.assert_array_equal(batch.obstacles, again.obstacles)
    with pytest.raises(ValueError, match="n and oversample"):
        sample_scenarios(np.random.default_rng(0), 0)
    with pytest.raises(RuntimeError, match="margin"):
        sample_scenarios(np.random.default_rng(0), 4, ScenarioSampler(n_obstacles=3, margin=50.0))


def test_a_batched_network_drives_the_humans():
    """Anything with act_batch(obs) plugs in as the human (a distilled network will); reset_batch sees the masks."""

    class Network:
        def __init__(self):
            self.resets = []

        def act_batch(self, obs):
            assert obs.shape == (4, 28)
            return np.tile([0.5, 0.0], (obs.shape[0], 1))

        def reset_batch(self, mask):
            self.resets.append(mask.copy())

    network = Network()
    env = PayloadCarryVectorEnv(4, scenario=1, human=network)
    env.reset(seed=0)
    away = np.tile([[-1.0, -1.0]], (4, 1))
    away[0] = 0.0
    for _ in range(8):
        _, _, _, _, info = env.step(away)
    np.testing.assert_allclose(info["human_action"][info["_human_action"]], [[0.5, 0.0]] * info["_human_action"].sum())
    assert network.resets[0].all() and len(network.resets) >= 2 and not network.resets[1][0]


def test_vector_rewards_are_within_the_documented_bound():
    from hrc_env.config import RewardV1Config

    config = TaskConfig(terminate_on_collision=False, terminate_on_drop=False)
    env = PayloadCarryVectorEnv(64, config=config, alpha=(0.05, 0.9), max_cycles=40)
    env.reset(seed=1)
    bound = RewardV1Config().reward_bound(config, 40)
    cost = RewardV1Config().step_cost_bound(config)
    rng = np.random.default_rng(1)
    for _ in range(80):
        _, rewards, *_, info = env.step(rng.uniform(-3, 3, (64, 2)))
        failed = info["collision"] | info["dropped"]
        assert np.abs(rewards).max() <= bound + 1e-9 and (rewards[~failed] >= -cost - 1e-9).all()
    assert rewards.min() < -cost  # failures were penalised too


def test_partial_reset_with_a_mask():
    env = PayloadCarryVectorEnv(4, scenario=1, human="goal_seeking")
    mask = np.array([True, False, True, False])
    with pytest.raises(ValueError, match="needs a first full reset"):
        env.reset(options={"reset_mask": mask})
    env.reset(seed=0)
    for _ in range(3):
        obs, *_ = env.step(np.full((4, 2), 0.2))
    again, info = env.reset(options={"reset_mask": mask})
    first, _ = PayloadCarryVectorEnv(4, scenario=1, human="goal_seeking").reset(seed=0)
    np.testing.assert_array_equal(again[mask], first[mask])  # fixed scenario: the masked ones start over
    np.testing.assert_array_equal(again[~mask], obs[~mask])  # the others carry on
    np.testing.assert_array_equal(info["_t"], mask)
    with pytest.raises(ValueError, match=r"bool numpy array of shape \(4,\)"):
        env.reset(options={"reset_mask": [True, False, True, False]})
    with pytest.raises(ValueError, match="at least one True"):
        env.reset(options={"reset_mask": np.zeros(4, dtype=bool)})


def test_a_mixed_human_splits_the_batch_by_weight_and_each_block_follows_its_model():
    from hrc_env.humans import GoalSeekingHuman, MixedHuman, VirtualTargetHuman

    mixed = MixedHuman([("goal_seeking", 1.0), (VirtualTargetHuman(noise_std=0.0), 3.0)])
    env = PayloadCarryVectorEnv(num_envs=10, scenario=2, human=mixed)
    env.reset(seed=0)
    assert [len(b) for b in mixed.blocks] == [3, 7]  # 2.5 / 7.5, the larger remainder rounds up
    human_obs = env.core.obs[0].T
    actions = mixed.act_batch(human_obs, np.random.default_rng(0))
    single = GoalSeekingHuman()
    single.reset(None, env.config)
    np.testing.assert_allclose(actions[0], single.act(human_obs[0]), atol=1e-12)
    with pytest.raises(ValueError, match="weights"):
        MixedHuman([("goal_seeking", -1.0)])


def test_set_scenarios_changes_the_episodes_that_start_next():
    from hrc_env.scenarios import ScenarioSampler

    env = PayloadCarryVectorEnv(num_envs=64, scenario=ScenarioSampler(max_count=0), human="goal_seeking")
    env.reset(seed=0)
    assert not env.core.present.any()
    env.set_scenarios(ScenarioSampler(n_obstacles=2))
    env.reset(seed=1)
    assert np.all(env.core.present.sum(axis=0) == 2)
