"""The set policy: invariant to the order of the obstacle slots, any number of slots, exports that agree."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from hrc_env import ENV_ID, TaskConfig, payload_carry_v0
from hrc_env.observation import N_FIXED, observation_size
from training.deploy import load_controller, save_deployment
from training.policy import PolicyConfig, load_policy, make_policy
from training.set_policy import SetPolicy

CONFIG = PolicyConfig(hidden=(32, 32), encoder=(16,))
META = {"env_id": ENV_ID, "env_version": 0, "train_seeds": [[0, 10]], "alpha_range": [0.05, 0.5]}


def observations(max_obstacles: int = 3, episodes: int = 3, seed: int = 0) -> np.ndarray:
    """Robot observations of short random episodes with up to ``max_obstacles`` obstacles."""
    env = payload_carry_v0.parallel_env(config=TaskConfig(max_obstacles=max_obstacles, terminate_on_drop=False))
    rng = np.random.default_rng(seed)
    out = []
    for i in range(episodes):
        obs, _ = env.reset(seed=seed + i)
        for _ in range(10):
            out.append(obs["robot"])
            if not env.agents:
                break
            obs, *_ = env.step({a: rng.uniform(-1, 1, 2) for a in env.agents})
    return np.array(out, dtype=np.float32)


def trained_like(seed: int = 0) -> SetPolicy:
    torch.manual_seed(seed)
    policy = make_policy(observation_size(3), CONFIG, META)
    assert isinstance(policy, SetPolicy)
    policy.set_normalization(observations())
    return policy.eval()


def permute_slots(obs: np.ndarray, order: list[int]) -> np.ndarray:
    K = len(order)
    out = obs.copy()
    block = obs[..., N_FIXED : N_FIXED + 4 * K].reshape(*obs.shape[:-1], K, 4)
    out[..., N_FIXED : N_FIXED + 4 * K] = block[..., order, :].reshape(*obs.shape[:-1], 4 * K)
    return out


def test_the_output_does_not_depend_on_the_order_of_the_obstacle_slots():
    policy, obs = trained_like(), torch.as_tensor(observations())
    base = policy(obs)
    for order in ([2, 1, 0], [1, 0, 2], [0, 2, 1]):
        torch.testing.assert_close(policy(torch.as_tensor(permute_slots(obs.numpy(), order))), base)
    assert torch.all(torch.linalg.norm(base, dim=-1) <= 1.0)


def test_one_network_takes_any_number_of_slots():
    """Empty extra slots change nothing; an observation with more slots than in training runs."""
    policy = trained_like()
    obs3 = observations(3)
    padded = np.concatenate([obs3[:, : N_FIXED + 12], np.zeros((len(obs3), 8), np.float32), obs3[:, -3:]], axis=1)
    torch.testing.assert_close(policy(torch.as_tensor(padded)), policy(torch.as_tensor(obs3)))
    five = torch.as_tensor(observations(5))
    assert policy(five).shape == (len(five), 2) and torch.all(torch.isfinite(policy(five)))


def test_the_margin_acts_like_larger_obstacles():
    policy = trained_like()
    obs = observations()
    wider = obs.copy()
    for j in range(3):
        k = N_FIXED + 4 * j
        wider[:, k + 2] += 0.1 * wider[:, k + 3]
    policy.obstacle_margin = 0.1
    margined = policy(torch.as_tensor(obs))
    policy.obstacle_margin = 0.0
    torch.testing.assert_close(margined, policy(torch.as_tensor(wider)))


def test_checkpoint_and_exports_agree(tmp_path):
    policy = trained_like()
    obs = observations()
    expected = policy(torch.as_tensor(obs)).detach().numpy()
    path = save_deployment(policy, tmp_path)
    again = load_policy(path)
    assert isinstance(again, SetPolicy) and again.config == CONFIG
    np.testing.assert_allclose(again(torch.as_tensor(obs)).detach().numpy(), expected, atol=1e-6)
    for name in ("policy.pt", "policy.ts"):
        controller = load_controller(tmp_path / name)
        np.testing.assert_allclose(np.array([controller.act(o) for o in obs]), expected, atol=1e-5)
        np.testing.assert_allclose(controller.act_batch(obs), expected, atol=1e-5)
    five = observations(5)
    ts = load_controller(tmp_path / "policy.ts")
    np.testing.assert_allclose(ts.act_batch(five), policy(torch.as_tensor(five)).detach().numpy(), atol=1e-5)


def test_a_set_config_refuses_the_mlp_geometry_flag():
    with pytest.raises(ValueError, match="geometry must be False with an encoder"):
        PolicyConfig(encoder=(16,), geometry=True)


def test_the_numpy_export_agrees_and_takes_any_number_of_slots(tmp_path):
    policy = trained_like(1)
    save_deployment(policy, tmp_path)
    numpy_runtime = load_controller(tmp_path / "policy.npz")
    for obs in (observations(3), observations(5), observations(0)):
        expected = policy(torch.as_tensor(obs)).detach().numpy()
        np.testing.assert_allclose(numpy_runtime.act_batch(obs), expected, atol=1e-5)
        np.testing.assert_allclose(numpy_runtime.act(obs[0]), expected[0], atol=1e-5)
    with pytest.raises(ValueError, match=r"obs must have shape \(16 \+ 4K"):
        numpy_runtime.act(np.zeros(27, np.float32))


def test_the_onnx_export_agrees(tmp_path):
    pytest.importorskip("onnxruntime")
    from training.deploy.onnx import export_onnx, load_onnx

    policy = trained_like(2)
    onnx = load_onnx(export_onnx(policy, tmp_path / "policy.onnx"))
    obs = observations(3)
    np.testing.assert_allclose(onnx.act_batch(obs), policy(torch.as_tensor(obs)).detach().numpy(), atol=1e-5)


def with_absent_and_shuffled_slots(obs: np.ndarray, seed: int = 0) -> np.ndarray:
    """``obs``, the same with the slots of each observation shuffled, and with random slots marked absent.

    The env lists present slots first; the shuffled and thinned copies are not in that order, and their absent
    slots keep their numbers (the presence flag alone must switch a slot off).
    """
    K = (obs.shape[1] - N_FIXED - 3) // 4
    if K == 0:
        return obs
    rng = np.random.default_rng(seed)
    shuffled = np.stack([permute_slots(o, list(rng.permutation(K))) for o in obs])
    thinned = np.concatenate([obs, shuffled])
    flags = thinned[:, N_FIXED + 3 : N_FIXED + 4 * K : 4]
    flags[rng.random(flags.shape) < 0.4] = 0.0
    out = np.concatenate([obs, shuffled, thinned])
    return out[rng.permutation(len(out))]  # mixed slot counts: the batch path sorts them


RUNTIME_CONFIGS = [
    CONFIG,
    PolicyConfig(hidden=(24,), encoder=(16, 8), activation="elu"),
    PolicyConfig(hidden=(16, 16), encoder=(8,), activation="silu"),
    PolicyConfig(hidden=(16, 16, 16), encoder=(12,), activation="relu", exclude=("time_left",)),
]
"""Architectures every runtime is checked on: several encoder depths, every activation, an excluded feature."""


@pytest.mark.parametrize("config", RUNTIME_CONFIGS)
@pytest.mark.parametrize("margin", [0.0, 0.1])
def test_the_numpy_single_and_batch_paths_agree_with_torch(config, margin):
    """``act`` (Python-float geometry) and ``act_batch`` (sorted by slot count, feature-major), K = 0, 3, 5."""
    from training.deploy.numpy import numpy_policy

    torch.manual_seed(4)
    policy = make_policy(observation_size(3), config, META, obstacle_margin=margin)
    policy.set_normalization(observations())
    runtime = numpy_policy(policy.eval())
    for K in (0, 3, 5):
        obs = with_absent_and_shuffled_slots(observations(K, episodes=4), seed=K)
        expected = policy(torch.as_tensor(obs)).detach().numpy()
        np.testing.assert_allclose(runtime.act_batch(obs), expected, atol=1e-5)
        np.testing.assert_allclose(np.array([runtime.act(o) for o in obs]), expected, atol=1e-5)
        np.testing.assert_allclose(np.concatenate([runtime.act_batch(o[None]) for o in obs]), expected, atol=1e-5)
        present_first = observations(K, episodes=4)  # the env's slot order: the batch path's gather-free case
        expected = policy(torch.as_tensor(present_first)).detach().numpy()
        np.testing.assert_allclose(runtime.act_batch(present_first), expected, atol=1e-5)


def test_the_numpy_batch_path_agrees_across_chunks(monkeypatch):
    """A batch longer than a chunk (buffers reused, each chunk sorted on its own) gives the same actions."""
    from training.deploy import numpy_set
    from training.deploy.numpy import numpy_policy

    policy = trained_like(3)
    runtime = numpy_policy(policy)
    obs = with_absent_and_shuffled_slots(observations(3, episodes=6))
    expected = policy(torch.as_tensor(obs)).detach().numpy()
    monkeypatch.setattr(numpy_set, "CHUNK", 7)
    np.testing.assert_allclose(runtime.act_batch(obs), expected, atol=1e-5)
    np.testing.assert_allclose(runtime.act_batch(obs[:5]), expected[:5], atol=1e-5)  # smaller after larger
    assert runtime.act_batch(obs[:0]).shape == (0, 2)


def test_the_numpy_runtime_matches_torch_for_presence_flags_other_than_0_and_1():
    """Fractional flags (never produced by the env) take the literal masked computation, in both entry points."""
    from training.deploy.numpy import numpy_policy

    policy = trained_like(5)
    runtime = numpy_policy(policy)
    obs = observations(3)
    obs[::2, N_FIXED + 3] = 0.5
    obs[1::4, N_FIXED + 7] = 0.25
    expected = policy(torch.as_tensor(obs)).detach().numpy()
    np.testing.assert_allclose(runtime.act_batch(obs), expected, atol=1e-5)
    np.testing.assert_allclose(np.array([runtime.act(o) for o in obs]), expected, atol=1e-5)


def test_the_numpy_runtime_pickles_with_working_buffers():
    """A pickled (or deep-copied) runtime rebuilds its buffers and their views, and acts as the original."""
    import copy
    import pickle

    from training.deploy.numpy import numpy_policy

    runtime = numpy_policy(trained_like(6))
    obs = with_absent_and_shuffled_slots(observations(3))
    expected = runtime.act_batch(obs)
    for again in (pickle.loads(pickle.dumps(runtime)), copy.deepcopy(runtime)):
        np.testing.assert_allclose(again.act_batch(obs), expected, atol=1e-6)
        np.testing.assert_allclose(np.array([again.act(o) for o in obs]), expected, atol=1e-5)
        assert again.meta == runtime.meta
