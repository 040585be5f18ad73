"""The torch-free numpy export: parity with the eager model, margin folding, metadata checks, bad input."""

import numpy as np
import pytest
import torch

from tests.training.test_policy import META
from training.deploy import load_controller, save_deployment
from training.deploy.numpy import NumpyPolicy, export_numpy, load_numpy, numpy_policy
from training.policy import MLPPolicy, PolicyConfig


def make_policy(activation: str, margin: float = 0.0, geometry: bool = False) -> MLPPolicy:
    torch.manual_seed(0)
    config = PolicyConfig(hidden=(32, 16), activation=activation, geometry=geometry)
    policy = MLPPolicy(28, config, META, obstacle_margin=margin)
    policy.set_normalization(np.random.default_rng(0).normal(5.0, 3.0, size=(200, 28)))
    return policy.eval()


@pytest.mark.parametrize(
    ("activation", "geometry"), [("tanh", False), ("relu", False), ("elu", False), ("silu", False), ("tanh", True)]
)
def test_numpy_export_matches_the_eager_model(tmp_path, activation, geometry):
    policy = make_policy(activation, margin=0.05, geometry=geometry)
    obs = np.random.default_rng(2).normal(3.0, 4.0, size=(64, 28)).astype(np.float32)
    obs[:, [16, 20, 24]] = np.array([1.0, 1.0, 0.0])  # 0/1 presence flags, as the env emits: the margin matters
    with torch.no_grad():
        eager = policy(torch.from_numpy(obs)).numpy()
    deployed = load_numpy(export_numpy(policy, tmp_path / "policy.npz"))
    np.testing.assert_allclose(np.stack([deployed.act(o) for o in obs]), eager, atol=1e-5)
    np.testing.assert_allclose(deployed.act_batch(obs), eager, atol=1e-5)
    assert deployed.meta["train_seeds"] == [[0, 10]] and deployed.meta["obstacle_margin"] == 0.05
    unmargined = MLPPolicy(28, policy.config, META)
    unmargined.load_state_dict(policy.state_dict())  # the same weights and statistics, δ = 0
    assert np.abs(numpy_policy(unmargined).act_batch(obs) - eager).max() > 1e-4  # the margin was folded in


def test_save_deployment_writes_every_format_and_they_agree(tmp_path):
    policy = make_policy("tanh")
    save_deployment(policy, tmp_path)
    obs = np.random.default_rng(3).normal(3.0, 4.0, size=28).astype(np.float32)
    actions = [load_controller(tmp_path / name).act(obs) for name in ("policy.pt", "policy.ts", "policy.npz")]
    np.testing.assert_allclose(actions[1], actions[0], atol=1e-5)
    np.testing.assert_allclose(actions[2], actions[0], atol=1e-5)
    assert np.linalg.norm(actions[2]) < 1.0
    with pytest.raises(ValueError, match="built in"):
        load_controller(tmp_path / "policy.npz", obstacle_margin=0.1)


def test_numpy_export_checks_env_and_observation_size(tmp_path):
    policy = make_policy("tanh")
    policy.meta["env_id"] = "hrc_env/OtherTask-v0"
    path = export_numpy(policy, tmp_path / "v1.npz")
    with pytest.raises(ValueError, match="OtherTask-v0"):
        load_numpy(path)
    good = export_numpy(make_policy("tanh"), tmp_path / "v0.npz")
    with pytest.raises(ValueError, match="24"):
        load_numpy(good, obs_dim=24)
    with pytest.raises(ValueError, match=r"shape \(28,\)"):
        load_numpy(good).act(np.zeros(24))
    with pytest.raises(ValueError, match="28"):
        load_numpy(good).act_batch(np.zeros((3, 24)))


def test_missing_foreign_and_malformed_exports(tmp_path):
    with pytest.raises(FileNotFoundError, match="no numpy export"):
        load_numpy(tmp_path / "none.npz")
    junk = tmp_path / "junk.npz"
    junk.write_bytes(b"not an archive")
    with pytest.raises(ValueError, match=r"junk\.npz: not a readable hrc-policy-npz-v2 export"):
        load_numpy(junk)
    with pytest.raises(ValueError, match="activation"):
        NumpyPolicy([(np.zeros((2, 3)), np.zeros(2))], "gelu")
    with pytest.raises(ValueError, match="layer 1"):
        NumpyPolicy([(np.zeros((4, 3)), np.zeros(4)), (np.zeros((2, 5)), np.zeros(2))], "tanh")
    with pytest.raises(ValueError, match="2 outputs"):
        NumpyPolicy([(np.zeros((3, 3)), np.zeros(3))], "tanh")


@pytest.mark.parametrize(("name", "loss", "formats"), [("bc_mixed", "mixed", 4), ("bc_deep", "mixed", 4)])
def test_the_shipped_policies_load_in_every_format_and_run_behind_the_filter(name, loss, formats):
    """``results/imitation/{bc_deep,bc_mixed}`` (the shipped networks) load in every format and agree."""
    from pathlib import Path

    import gymnasium as gym

    from experts.safety import SafetyFilter
    from hrc_env import ENV_ID

    folder = Path(__file__).resolve().parents[3] / "results" / "imitation" / name
    names = ("policy.pt", "policy.ts", "policy.npz", "policy.onnx")[:formats]
    if "policy.onnx" in names:
        pytest.importorskip("onnxruntime", reason="the [onnx] extra (installed with [test]) is missing")
    controllers = [load_controller(folder / n) for n in names]
    assert controllers[0].meta["train_seeds"] == [[0, 6000]] and controllers[0].meta["bc"]["loss_space"] == loss
    env = gym.make(ENV_ID, scenario=2, human="goal_seeking")
    obs, _ = env.reset(seed=0)
    robot = SafetyFilter(controllers[2])
    for _ in range(20):
        actions = [c.act(obs) for c in controllers]
        np.testing.assert_allclose(actions[1], actions[0], atol=1e-6)
        for action in actions[2:]:
            np.testing.assert_allclose(action, actions[0], atol=1e-5)
        obs, _, terminated, truncated, _ = env.step(robot.act(obs).astype(np.float32))
        if terminated or truncated:
            break
