"""The policy: unit-disc output, normalisation stored, TorchScript parity, checkpoints and their checks."""

import numpy as np
import pytest
import torch

from hrc_env import ENV_ID
from training.deploy import load_controller
from training.deploy.torchscript import TorchPolicy, export_torchscript, load_torchscript
from training.policy import (
    MLPPolicy,
    PolicyConfig,
    disc_squash,
    feature_index,
    load_policy,
    save_policy,
    segment_features,
)

META = {"env_id": ENV_ID, "env_version": 0, "train_seeds": [[0, 10]], "alpha_range": [0.05, 0.5]}


def make_policy(seed: int = 0) -> MLPPolicy:
    torch.manual_seed(seed)
    policy = MLPPolicy(28, PolicyConfig(hidden=(32, 16)), META)
    rng = np.random.default_rng(seed)
    policy.set_normalization(rng.normal(5.0, 3.0, size=(200, 28)))
    return policy.eval()


def test_actions_stay_inside_the_unit_disc():
    policy = make_policy()
    obs = torch.as_tensor(np.random.default_rng(1).normal(0, 1e3, size=(500, 28)), dtype=torch.float32)
    with torch.no_grad():
        norms = policy(obs).norm(dim=-1)
    assert float(norms.max()) < 1.0
    z = torch.tensor([[1e4, -1e4], [0.0, 0.0], [1e-3, 0.0]])
    squashed = disc_squash(z)
    assert float(squashed.norm(dim=-1).max()) <= 1.0 and float(squashed[0].norm()) > 0.999
    torch.testing.assert_close(squashed[2], z[2], rtol=1e-5, atol=1e-8)  # identity-like near 0


def test_excluded_features_do_not_matter():
    policy = make_policy()
    assert feature_index(28, ("own_position", "time_left")) == list(range(2, 27))
    obs = torch.randn(28)
    moved = obs.clone()
    moved[0] += 100.0
    moved[27] = 0.3
    with torch.no_grad():
        torch.testing.assert_close(policy(obs), policy(moved))


def test_torchscript_matches_the_eager_model(tmp_path):
    policy = make_policy()
    path = export_torchscript(policy, tmp_path / "policy.ts")
    deployed = load_torchscript(path)
    obs = np.random.default_rng(2).normal(3.0, 4.0, size=(64, 28)).astype(np.float32)
    with torch.no_grad():
        eager = policy(torch.from_numpy(obs)).numpy()
    np.testing.assert_allclose(deployed.act_batch(obs), eager, atol=1e-5)
    np.testing.assert_allclose(np.stack([deployed.act(o) for o in obs]), eager, atol=1e-5)
    assert deployed.meta["train_seeds"] == [[0, 10]]
    eager_wrapper = TorchPolicy(policy, 28)
    np.testing.assert_allclose(eager_wrapper.act(obs[0]), eager[0], atol=1e-6)


def test_act_reuses_its_input_buffer_without_aliasing_results(tmp_path):
    # act() copies each observation into one preallocated tensor: returned actions must not share it, float64
    # input must be cast, and a wrong shape must still be refused.
    policy = make_policy()
    deployed = load_torchscript(export_torchscript(policy, tmp_path / "policy.ts"))
    obs = np.random.default_rng(3).normal(3.0, 4.0, size=(2, 28))
    first = deployed.act(obs[0])
    second = deployed.act(obs[1])
    with torch.no_grad():
        eager = policy(torch.from_numpy(obs.astype(np.float32))).numpy()
    np.testing.assert_allclose(np.stack([first, second]), eager, atol=1e-5)
    assert first.dtype == np.float64 and not np.allclose(first, second)
    with pytest.raises(ValueError, match=r"\(28,\)"):
        deployed.act(obs[0][:27])


def test_checkpoint_round_trip_keeps_weights_and_normalisation(tmp_path):
    policy = make_policy()
    path = save_policy(policy, tmp_path / "p.pt")
    loaded = load_policy(path)
    obs = torch.randn(8, 28) * 5
    with torch.no_grad():
        torch.testing.assert_close(loaded(obs), policy(obs))
    torch.testing.assert_close(loaded.mean, policy.mean)
    assert loaded.meta["alpha_range"] == [0.05, 0.5] and loaded.config == policy.config
    np.testing.assert_allclose(load_controller(path).act(obs[0].numpy()), policy(obs[0]).detach().numpy(), atol=1e-5)


def test_policy_of_another_env_version_is_refused(tmp_path):
    policy = make_policy()
    policy.meta["env_id"] = "hrc_env/OtherTask-v0"
    path = save_policy(policy, tmp_path / "v1.pt")
    with pytest.raises(ValueError, match="OtherTask-v0"):
        load_policy(path)
    with pytest.raises(ValueError, match="OtherTask-v0"):
        load_torchscript(export_torchscript(policy, tmp_path / "v1.ts"))


def test_mismatched_observation_dimension_is_refused(tmp_path):
    policy = make_policy()
    path = save_policy(policy, tmp_path / "p.pt")
    with pytest.raises(ValueError, match="24"):
        load_policy(path, obs_dim=24)
    with pytest.raises(ValueError, match=r"shape \(28,\)"):
        load_controller(path).act(np.zeros(24))
    with pytest.raises(ValueError, match="28"):
        load_controller(path).act_batch(np.zeros((3, 24)))


def test_missing_or_foreign_files(tmp_path):
    with pytest.raises(FileNotFoundError, match="no checkpoint"):
        load_policy(tmp_path / "none.pt")
    junk = tmp_path / "junk.pt"
    junk.write_bytes(b"not a checkpoint")
    with pytest.raises(ValueError, match=r"junk\.pt: not a readable hrc-policy-v2 policy checkpoint"):
        load_policy(junk)


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"hidden": ()}, "hidden"),
        ({"hidden": (0,)}, "hidden"),
        ({"activation": "gelu"}, "activation"),
        ({"exclude": ("alpha",)}, "exclude"),
    ],
)
def test_bad_policy_config(kwargs, match):
    with pytest.raises(ValueError, match=match):
        PolicyConfig(**kwargs)


def test_obstacle_margin_is_a_radius_inflation_folded_into_deployment(tmp_path):
    policy = make_policy()
    obs = torch.as_tensor(np.random.default_rng(3).normal(0.0, 1.0, size=(16, 28)), dtype=torch.float32)
    obs[:, [16, 20, 24]] = torch.tensor([1.0, 1.0, 0.0])  # obstacles 0 and 1 present, slot 2 absent
    obs[:, 15:27:4] = torch.tensor([0.5, 0.4, 0.0])
    inflated = obs.clone()
    inflated[:, [15, 19]] += 0.05  # present radii only
    margined = MLPPolicy(28, policy.config, META, obstacle_margin=0.05)
    margined.load_state_dict(policy.state_dict())
    margined.eval()
    with torch.no_grad():
        expected = policy(inflated)
        torch.testing.assert_close(margined(obs), expected)
        assert not torch.allclose(margined(obs), policy(obs), atol=1e-4)  # the margin changes the action
        torch.testing.assert_close(margined.deployable()(obs), expected, atol=1e-5, rtol=1e-5)
    # stored in the checkpoint, built into the TorchScript export, overridable from a checkpoint only
    path = save_policy(margined, tmp_path / "m.pt")
    assert load_policy(path).obstacle_margin == 0.05 and load_policy(path, obstacle_margin=0.0).obstacle_margin == 0
    ts = load_controller(export_torchscript(load_policy(path), tmp_path / "m.ts"))
    np.testing.assert_allclose(ts.act_batch(obs.numpy()), expected.numpy(), atol=1e-5)
    assert ts.meta["obstacle_margin"] == 0.05
    plain = load_controller(path, obstacle_margin=0.0)
    np.testing.assert_allclose(plain.act(obs[0].numpy()), policy(obs[0]).detach().numpy(), atol=1e-5)
    with pytest.raises(ValueError, match="built in"):
        load_controller(tmp_path / "m.ts", obstacle_margin=0.0)
    with pytest.raises(ValueError, match="obstacle_margin"):
        MLPPolicy(28, obstacle_margin=-0.1)


def test_segment_features_closed_form():
    """Robot at the origin, partner at (2, 0): the payload is the segment [0, 2] of the x axis."""
    obs = torch.zeros(28)
    obs[4:6] = torch.tensor([2.0, 0.0])
    obs[13:17] = torch.tensor([1.0, 1.5, 0.5, 1.0])  # above the middle: clearance 1.5 − 0.5, t = 0.5, unit (0, 1)
    obs[17:21] = torch.tensor([-3.0, 0.0, 1.0, 1.0])  # behind the robot: closest point t = 0, clearance 3 − 1
    obs[21:25] = torch.tensor([0.0, 0.0, 0.0, 0.0])  # absent: all zero
    f = segment_features(obs, 3)
    torch.testing.assert_close(f[:3], torch.tensor([1.0, 2.0, 0.0]), atol=1e-4, rtol=0)
    torch.testing.assert_close(f[3:6], torch.tensor([0.5, 0.0, 0.0]))
    torch.testing.assert_close(f[6:], torch.tensor([0.0, 1.0, -1.0, 0.0, 0.0, 0.0]), atol=1e-4, rtol=0)


def test_geometry_policy_is_equivariant_in_its_features_and_deploys_with_its_margin(tmp_path):
    from training.symmetry import PlanarAugmentation

    torch.manual_seed(0)
    policy = MLPPolicy(28, PolicyConfig(hidden=(32, 16), geometry=True), META)
    rng = np.random.default_rng(0)
    obs = torch.as_tensor(rng.normal(0.0, 2.0, size=(64, 28)), dtype=torch.float32)
    obs[:, [16, 20, 24]] = torch.tensor([1.0, 1.0, 0.0])
    obs[:, 15:27:4] = torch.tensor([0.5, 0.4, 0.0])
    policy.set_normalization(obs.numpy())
    # the geometry of a rotated and mirrored observation is the same scalars and the transformed vectors
    turned, _ = PlanarAugmentation(28)(obs, torch.zeros(64, 2), torch.Generator().manual_seed(1))
    f, g = segment_features(obs, 3), segment_features(turned, 3)
    torch.testing.assert_close(f[:, :6], g[:, :6], atol=1e-4, rtol=1e-4)
    # each row's transform M (a rotation after an optional mirror) from two of its planar vectors
    before = torch.stack([obs[:, 4:6], obs[:, 8:10]], dim=-1)
    after = torch.stack([turned[:, 4:6], turned[:, 8:10]], dim=-1)
    transform = after @ torch.linalg.inv(before)
    units = f[:, 6:].reshape(64, 3, 2, 1)
    expected_units = (transform.unsqueeze(1) @ units).reshape(64, 6)
    torch.testing.assert_close(g[:, 6:], expected_units, atol=1e-3, rtol=1e-3)
    assert float(f[:, 6:8].norm(dim=-1).min()) > 0.99  # present slots have unit directions
    policy.obstacle_margin = 0.05
    with torch.no_grad():
        inflated = obs.clone()
        inflated[:, [15, 19]] += 0.05
        expected = MLPPolicy(28, policy.config, META)
        expected.load_state_dict(policy.state_dict())
        reference = expected.eval()(inflated)
        torch.testing.assert_close(policy.eval()(obs), reference)
        torch.testing.assert_close(policy.deployable()(obs), reference, atol=1e-5, rtol=1e-5)
    path = save_policy(policy, tmp_path / "g.pt")
    assert load_policy(path).config.geometry is True
    ts = load_controller(export_torchscript(load_policy(path), tmp_path / "g.ts"))
    np.testing.assert_allclose(ts.act_batch(obs.numpy()), reference.numpy(), atol=1e-5)
    np.testing.assert_allclose(ts.act(obs[0].numpy()), reference[0].numpy(), atol=1e-5)


def test_the_torchscript_literal_slice_is_the_partner_position():
    # segment_features indexes obs[..., 4:6] literally (TorchScript compiles no slice constants)
    from hrc_env.observation import PARTNER_POSITION

    assert slice(4, 6) == PARTNER_POSITION


def test_a_v0_policy_acts_in_v1_which_observes_alike(tmp_path):
    path = save_policy(make_policy(), tmp_path / "v0.pt")
    assert load_policy(path, env_id="hrc_env/PayloadCarry-v1").meta["env_id"] == ENV_ID
    controller = load_controller(path, env_id="hrc_env/PayloadCarry-v1")
    assert controller.act(np.zeros(28, np.float32)).shape == (2,)


def _v1_observations(driver, count: int = 200) -> np.ndarray:
    """Robot observations of PayloadCarry-v1 (0-3 obstacles) in closed loop with ``driver``."""
    import gymnasium as gym

    from hrc_env.registration import register_envs

    register_envs()
    env = gym.make("hrc_env/PayloadCarry-v1")
    obs, _ = env.reset(seed=5)
    out = []
    for step in range(count):
        out.append(obs)
        obs, _, terminated, truncated, _ = env.step(driver.act(obs))
        if terminated or truncated or step % 20 == 19:  # many short episodes: many obstacle counts
            obs, _ = env.reset(seed=6 + step)
    env.close()
    return np.asarray(out, dtype=np.float32)


def test_a_shipped_set_export_reads_back_into_torch() -> None:
    """``load_policy`` of a set policy's ``.npz`` is the torch network of the export: the same actions (float32
    round-off), the same arrays when exported again, and its metadata and margin."""
    from hrc_env.observation import N_FIXED, OBSTACLE_FIELDS, obstacle_count
    from training.deploy.numpy import numpy_policy
    from training.deploy.numpy_set import set_arrays
    from training.pretrained import HERE, PRETRAINED
    from training.set_policy import SetPolicy

    path = HERE / PRETRAINED["robot"][0]
    shipped = load_controller(path)
    policy = load_policy(path)
    assert isinstance(policy, SetPolicy) and not policy.training
    obs = _v1_observations(shipped)
    flags = slice(N_FIXED + 3, N_FIXED + OBSTACLE_FIELDS * obstacle_count(obs.shape[1]), OBSTACLE_FIELDS)
    assert len(np.unique(obs[:, flags].sum(axis=1))) > 2  # the episodes have different obstacle counts
    with torch.no_grad():
        ours = policy(torch.as_tensor(obs)).numpy()
    np.testing.assert_allclose(ours, shipped.act_batch(obs), atol=1e-6)
    again, _ = set_arrays(numpy_policy(policy))
    for name, array in set_arrays(shipped)[0].items():
        assert np.array_equal(again[name], array), name
    assert policy.meta["trained_by"] == "training.soup" and policy.obstacle_margin == shipped.margin
    assert load_policy(path, obstacle_margin=0.05).obstacle_margin == 0.05
    with pytest.raises(ValueError, match="an MLP's"):
        load_policy(HERE / PRETRAINED["robot-bc"][0])
