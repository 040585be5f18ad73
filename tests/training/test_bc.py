"""Behaviour cloning: it learns, it is seeded, it resumes exactly, and bad input fails clearly."""

import itertools
import math

import numpy as np
import pytest
import torch

from hrc_env import ENV_ID
from training.bc import BCConfig, label_weights, symlog_actions, train_bc
from training.data import Demonstrations
from training.episodes import STATUS
from training.policy import PolicyConfig


def small_bc(**overrides: object) -> BCConfig:
    """The plain-MSE, 256-batch configuration these small synthetic problems are sized for."""
    return BCConfig(**{"batch_size": 256, "loss_space": "action", "loss_scale": 0.05, **overrides})  # type: ignore[arg-type]


def synthetic(n_episodes: int = 20, steps: int = 30, seed: int = 0) -> Demonstrations:
    """Labels are a smooth function of the (relative) observation entries, inside the unit disc."""
    rng = np.random.default_rng(seed)
    obs = rng.normal(0.0, 2.0, size=(n_episodes * steps, 28)).astype(np.float32)
    z = np.stack([obs[:, 8] - 0.5 * obs[:, 6], obs[:, 9] - 0.5 * obs[:, 7]], axis=1)
    r = np.linalg.norm(z, axis=1, keepdims=True) + 1e-9
    actions = (z * np.tanh(r) / r).astype(np.float32)
    episodes = np.repeat(np.arange(n_episodes), steps)
    status = np.zeros(len(obs), dtype=np.int8)
    status[::17] = STATUS["unrecovered"]
    meta = {"env_id": ENV_ID, "env_version": 0, "seeds": [[0, n_episodes]], "alpha_range": [0.05, 0.5]}
    return Demonstrations(obs, actions, episodes, status, meta)


def test_bc_learns_and_keeps_the_best_checkpoint(tmp_path):
    demos = synthetic()
    result = train_bc(demos, config=small_bc(epochs=40, lr=3e-3, patience=40), out_dir=tmp_path, progress=False)
    losses = [row["val_loss"] for row in result.history]
    assert result.best_loss == min(losses) and result.best_loss < 0.2 * losses[0]
    assert (tmp_path / "policy.pt").exists() and (tmp_path / "policy.ts").exists()
    assert (tmp_path / "log.csv").read_text().count("\n") == len(result.history) + 1
    assert result.policy.meta["train_seeds"] == [[0, 20]] and result.policy.meta["env_id"] == ENV_ID


def test_same_seed_same_weights_and_resume_is_exact(tmp_path):
    demos = synthetic(n_episodes=8)
    config = small_bc(epochs=6, patience=100, seed=3)
    straight = train_bc(demos, config=config, out_dir=tmp_path / "a", progress=False).policy
    again = train_bc(demos, config=config, progress=False).policy
    for p, q in zip(straight.parameters(), again.parameters(), strict=True):
        torch.testing.assert_close(p, q, rtol=0, atol=0)
    # an interrupted run (3 epochs), resumed to 6, ends where the straight run did
    train_bc(demos, config=small_bc(epochs=3, patience=100, seed=3), out_dir=tmp_path / "b", progress=False)
    resumed = train_bc(demos, config=config, out_dir=tmp_path / "b", resume=True, progress=False)
    assert len(resumed.history) == 6
    for p, q in zip(straight.parameters(), resumed.policy.parameters(), strict=True):
        torch.testing.assert_close(p, q, rtol=0, atol=0)


def test_plateau_decays_the_learning_rate_and_resumes_exactly(tmp_path):
    demos = synthetic(n_episodes=8)
    # lr 0.2 overshoots: the validation loss stalls and the plateau schedule must halve the rate, repeatedly
    config = small_bc(epochs=8, patience=100, seed=1, lr=0.2, lr_patience=1, lr_factor=0.5)
    straight = train_bc(demos, config=config, progress=False)
    rates = [row["lr"] for row in straight.history]
    assert rates[0] == 0.2 and min(rates) <= 0.05 and all(b <= a for a, b in itertools.pairwise(rates))
    constant = train_bc(demos, config=small_bc(epochs=8, patience=100, seed=1, lr=0.2, lr_patience=0), progress=False)
    assert {row["lr"] for row in constant.history} == {0.2}
    # interrupted after 5 epochs (mid-plateau), resumed to 8
    train_bc(demos, config=BCConfig(**{**config.__dict__, "epochs": 5}), out_dir=tmp_path, progress=False)
    resumed = train_bc(demos, config=config, out_dir=tmp_path, resume=True, progress=False)
    assert [row["lr"] for row in resumed.history] == rates  # the scheduler state came back with last.pt
    for p, q in zip(straight.policy.parameters(), resumed.policy.parameters(), strict=True):
        torch.testing.assert_close(p, q, rtol=0, atol=0)


def test_split_is_by_episode_and_filters_apply():
    demos = synthetic(n_episodes=10)
    train, val = demos.split(0.2, seed=0)
    assert not set(train.episodes) & set(val.episodes) and len(set(val.episodes)) == 2
    assert len(demos.filter("no_unrecovered")) == len(demos) - int((demos.status == STATUS["unrecovered"]).sum())


def test_each_label_filter_keeps_its_status_codes():
    demos = synthetic(n_episodes=2, steps=len(STATUS) - 1)
    demos.status[:] = [code for name, code in STATUS.items() if name != "none"] * 2
    kept = {mode: sorted(set(demos.filter(mode).status.tolist())) for mode in ("all", "no_unrecovered", "converged")}
    # an iterate's plan (a deadline's, or the soft game's after its solves failed) is what the expert did, but not a
    # converged solve
    assert kept == {"all": [0, 1, 2, 3, 4, 5], "no_unrecovered": [0, 1, 2, 4, 5], "converged": [0, 1]}


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"epochs": 0}, "epochs"),
        ({"lr": 2.0}, "lr"),
        ({"lr_patience": -1}, "lr_patience"),
        ({"lr_factor": 1.0}, "lr_factor"),
        ({"obstacle_margin": -0.01}, "obstacle_margin"),
        ({"val_fraction": 1.0}, "val_fraction"),
        ({"label_filter": "some"}, "label_filter"),
        ({"device": "tpu"}, "device"),
        ({"action_weight": -1.0}, "action_weight"),
        ({"loss_space": "huber"}, "loss_space"),
        ({"loss_scale": 0.0}, "loss_scale"),
        ({"loss_scale": 2.0}, "loss_scale"),
    ],
)
def test_bad_bc_config(kwargs, match):
    with pytest.raises(ValueError, match=match):
        BCConfig(**kwargs)


def test_unavailable_cuda_is_a_clear_error():
    if torch.cuda.is_available():
        pytest.skip("CUDA is available here")
    with pytest.raises(ValueError, match="not available"):
        train_bc(synthetic(n_episodes=2), config=small_bc(epochs=1, device="cuda"), progress=False)


def test_mismatched_observations_are_refused():
    demos = synthetic(n_episodes=4)
    other = Demonstrations(demos.observations[:, :24], demos.actions, demos.episodes, demos.status, demos.meta)
    with pytest.raises(ValueError, match="dimensions differ"):
        demos.concat(other)
    policy = train_bc(demos, config=small_bc(epochs=1), progress=False).policy
    with pytest.raises(ValueError, match="observation entries"):
        train_bc(other, config=small_bc(epochs=1), init=policy, progress=False)


def test_planar_augmentation_is_a_symmetry_of_the_labels():
    from training.symmetry import PlanarAugmentation, planar_pairs

    assert planar_pairs(28)[-1] == (21, 22)
    demos = synthetic(n_episodes=2)
    x, y = torch.as_tensor(demos.observations), torch.as_tensor(demos.actions)
    xr, yr = PlanarAugmentation(28)(x, y, torch.Generator().manual_seed(0))
    # the synthetic labels are an equivariant function of planar entries 6..9: they must transform alike
    z = torch.stack([xr[:, 8] - 0.5 * xr[:, 6], xr[:, 9] - 0.5 * xr[:, 7]], dim=1)
    r = z.norm(dim=1, keepdim=True)
    torch.testing.assert_close(yr, z * torch.tanh(r) / r, atol=1e-5, rtol=1e-4)
    torch.testing.assert_close(xr[:, 12], x[:, 12])  # scalars untouched
    torch.testing.assert_close(xr[:, 4:6].norm(dim=1), x[:, 4:6].norm(dim=1))  # lengths kept
    assert not torch.allclose(xr[:, 4:6], x[:, 4:6])


def test_repeat_over_weights_a_source_and_keeps_episodes_whole():
    from training.dagger import DaggerConfig

    demos = synthetic(n_episodes=6, steps=5)
    tripled = demos.repeat(3)
    assert len(tripled) == 3 * len(demos) and demos.repeat(1) is demos
    np.testing.assert_array_equal(tripled.actions[len(demos) : 2 * len(demos)], demos.actions)
    train, val = tripled.split(0.34, seed=0)
    assert not set(train.episodes) & set(val.episodes)  # copies of an episode never straddle the split
    assert len(val) == 3 * 5 * len(set(val.episodes))
    with pytest.raises(ValueError, match="times"):
        demos.repeat(0)
    with pytest.raises(ValueError, match="repeat"):
        DaggerConfig(repeat=0)


def test_action_weight_fits_the_rare_large_labels_better():
    """κ > 0 trades error on the many small labels for error on the few large ones (what the closed loop needs)."""
    rng = np.random.default_rng(0)
    obs = rng.normal(0.0, 1.0, size=(3000, 28)).astype(np.float32)
    actions = np.stack([0.05 * np.tanh(obs[:, 8]), 0.05 * np.tanh(obs[:, 10])], axis=1).astype(np.float32)
    large = obs[:, 9] > 2.0  # about 2 % of the labels
    actions[large] = np.array([0.9, 0.0], dtype=np.float32)
    demos = Demonstrations(obs, actions, np.arange(3000) // 30, np.zeros(3000, np.int8), synthetic().meta)
    errors = {}
    for kappa in (0.0, 50.0):
        config = small_bc(epochs=15, lr=3e-3, val_fraction=0.0, augment=False, action_weight=kappa)
        policy = train_bc(demos, policy_config=PolicyConfig(hidden=(8,)), config=config, progress=False).policy
        with torch.no_grad():
            pred = policy(torch.as_tensor(obs)).numpy()
        errors[kappa] = (((pred - actions) ** 2).sum(1)[large].mean(), ((pred - actions) ** 2).sum(1)[~large].mean())
    assert errors[50.0][0] < 0.5 * errors[0.0][0]  # the large labels are fit much better ...
    assert errors[50.0][1] > errors[0.0][1]  # ... at some cost on the small ones
    w, scale = label_weights(torch.as_tensor(actions), 50.0)
    assert abs(float(w.mean()) - 1.0) < 1e-5 and scale > 1.0


def test_symlog_map_is_radial_monotone_and_equivariant():
    c = 0.05
    a = torch.tensor([[0.6, 0.8], [1e-4, 0.0], [0.0, 0.02], [0.3, -0.1]])
    t = symlog_actions(a, c)
    assert torch.allclose(t[0].norm(), torch.tensor(1.0), atol=1e-6)  # the unit circle stays put
    np.testing.assert_allclose(t[1, 0].item(), 1e-4 / (c * np.log1p(1 / c)), rtol=1e-3)  # linear near 0
    assert torch.allclose(t / t.norm(dim=1, keepdim=True), a / a.norm(dim=1, keepdim=True), atol=1e-6)  # radial
    radii = torch.linspace(0.0, 1.0, 50)[:, None] * torch.tensor([[1.0, 0.0]])
    assert bool((symlog_actions(radii, c)[:, 0].diff() > 0).all())  # monotone
    rotation = torch.tensor([[0.0, -1.0], [1.0, 0.0]])
    assert torch.allclose(symlog_actions(a @ rotation.T, c), t @ rotation.T, atol=1e-6)


def test_symlog_loss_fits_the_small_labels_better():
    """Near the goal the labels are ~0.01: plain MSE learns them as zero, the symlog loss does not."""
    rng = np.random.default_rng(1)
    obs = rng.normal(0.0, 1.0, size=(3000, 28)).astype(np.float32)
    actions = np.stack([0.01 * np.tanh(obs[:, 8]), 0.01 * np.tanh(obs[:, 10])], axis=1).astype(np.float32)
    large = obs[:, 9] > 1.0  # about 16 % large labels set the scale of plain MSE
    actions[large] = np.array([0.8, 0.0], dtype=np.float32)
    demos = Demonstrations(obs, actions, np.arange(3000) // 30, np.zeros(3000, np.int8), synthetic().meta)
    relative = {}
    for space in ("action", "symlog"):
        config = small_bc(epochs=30, lr=3e-3, val_fraction=0.0, augment=False, loss_space=space)
        policy = train_bc(demos, policy_config=PolicyConfig(hidden=(32,)), config=config, progress=False).policy
        with torch.no_grad():
            pred = policy(torch.as_tensor(obs)).numpy()
        small = ~large
        relative[space] = float(np.linalg.norm(pred[small] - actions[small]) / np.linalg.norm(actions[small]))
    assert relative["symlog"] < 0.6 * relative["action"], relative
    # the loss geometry behind it: the same 0.005 error costs far more on a 0.01 label than on a 0.8 one
    error = torch.tensor([[0.005, 0.0]])
    cost = {
        size: float(((symlog_actions(label + error, 0.05) - symlog_actions(label, 0.05)) ** 2).sum())
        for size, label in (("small", torch.tensor([[0.01, 0.0]])), ("large", torch.tensor([[0.8, 0.0]])))
    }
    assert cost["small"] > 100 * cost["large"]


def test_mixed_loss_is_the_sum_of_both_and_keeps_the_large_labels():
    """``mixed`` = plain squared error + symlog squared error: small labels as symlog, large ones as MSE."""
    from training.bc import action_error

    pred, label = torch.tensor([[0.3, -0.2], [0.01, 0.0]]), torch.tensor([[0.5, 0.1], [0.02, 0.01]])
    total = action_error("mixed", 0.02)(pred, label)
    symlog = ((symlog_actions(pred, 0.02) - symlog_actions(label, 0.02)) ** 2).sum(-1)
    assert torch.allclose(action_error("symlog", 0.02)(pred, label), symlog, atol=1e-7)
    assert torch.allclose(total, ((pred - label) ** 2).sum(-1) + symlog, atol=1e-7)

    rng = np.random.default_rng(2)
    obs = rng.normal(0.0, 1.0, size=(3000, 28)).astype(np.float32)
    actions = np.stack([0.01 * np.tanh(obs[:, 8]), 0.01 * np.tanh(obs[:, 10])], axis=1).astype(np.float32)
    large = obs[:, 9] > 1.0  # large labels that vary with the state, like the corrections near obstacles
    actions[large, 0] = 0.5 + 0.3 * np.tanh(obs[large, 11])
    actions[large, 1] = 0.0
    demos = Demonstrations(obs, actions, np.arange(3000) // 30, np.zeros(3000, np.int8), synthetic().meta)
    errors = {}
    for space in ("action", "symlog", "mixed"):
        config = small_bc(epochs=30, lr=3e-3, val_fraction=0.0, augment=False, loss_space=space, loss_scale=0.02)
        policy = train_bc(demos, policy_config=PolicyConfig(hidden=(32, 32)), config=config, progress=False).policy
        with torch.no_grad():
            pred = policy(torch.as_tensor(obs)).numpy()
        errors[space] = [
            float(np.linalg.norm(pred[m] - actions[m]) / np.linalg.norm(actions[m])) for m in (large, ~large)
        ]
    assert errors["mixed"][0] < 0.9 * errors["symlog"][0], errors  # the large labels: better than symlog alone
    assert errors["mixed"][1] < 0.7 * errors["action"][1], errors  # the small ones: far better than MSE


def test_calibrated_loss_weights_by_the_prediction_and_learns_the_conditional_mean():
    """``calibrated``: the symlog emphasis at the stop-gradient prediction, unbiased where labels are noisy.

    Labels whose size is noisy given the state (the expert's depend on its warm start, which the observation
    does not hold) pull the symlog and mixed losses below their conditional mean (Jensen: the map is concave
    in ‖a‖), so the network under-reacts; a weight that depends on the input only keeps the mean.
    """
    from training.bc import action_error

    scale = 0.02
    pred = torch.tensor([[0.3, -0.2], [0.01, 0.0]], requires_grad=True)
    label = torch.tensor([[0.5, 0.1], [0.02, 0.01]])
    loss = action_error("calibrated", scale)(pred, label)
    norm = torch.linalg.vector_norm(pred.detach(), dim=-1)
    weight = 1.0 + (1.0 / (math.log1p(1.0 / scale) * (scale + norm))) ** 2
    assert torch.allclose(loss, weight * ((pred.detach() - label) ** 2).sum(-1), atol=1e-6)
    loss.sum().backward()  # the weight is held fixed: the gradient is that of a weighted least squares
    assert pred.grad is not None
    assert torch.allclose(pred.grad, 2 * weight[:, None] * (pred.detach() - label), atol=1e-5)

    rng = np.random.default_rng(3)
    obs = rng.normal(0.0, 1.0, size=(4000, 28)).astype(np.float32)
    mean = 0.3 + 0.2 * np.tanh(obs[:, 8])
    noise = rng.choice([0.4, 1.6], size=4000)  # mean 1: the label's size is noisy around its conditional mean
    actions = np.stack([mean * noise, np.zeros(4000)], axis=1).astype(np.float32)
    demos = Demonstrations(obs, actions, np.arange(4000) // 40, np.zeros(4000, np.int8), synthetic().meta)
    ratio = {}
    for space in ("mixed", "calibrated"):
        config = small_bc(epochs=25, lr=3e-3, val_fraction=0.0, augment=False, loss_space=space, loss_scale=scale)
        policy = train_bc(demos, policy_config=PolicyConfig(hidden=(32, 32)), config=config, progress=False).policy
        with torch.no_grad():
            ratio[space] = float(policy(torch.as_tensor(obs)).numpy()[:, 0].mean() / mean.mean())
    assert abs(ratio["calibrated"] - 1.0) < 0.06, ratio
    assert ratio["mixed"] < 0.95, ratio  # the bias the calibrated loss removes (0.91 here)


@pytest.mark.parametrize(("space", "scale", "match"), [("huber", 0.02, "loss space"), ("mixed", 0.0, "loss scale"),
                                                       ("mixed", float("nan"), "loss scale")])  # fmt: skip
def test_a_bad_loss_space_or_scale_is_a_clear_error(space, scale, match):
    from training.bc import action_error

    with pytest.raises(ValueError, match=match):
        action_error(space, scale)
