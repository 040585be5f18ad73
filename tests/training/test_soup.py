"""Model soups: the weighted mean of the parameters, one normalisation, named errors, the CLI and its exports."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch

from training.cli import main
from training.deploy import load_controller
from training.policy import PolicyConfig, load_policy, make_policy, save_policy
from training.soup import SoupConfig, soup

from .test_set_policy import META, observations, trained_like


def _members(tmp_path: Path, n: int = 3) -> list[Path]:
    """``n`` fine-tunings of one network: the same normalisation, parameters moved apart."""
    paths = []
    for k in range(n):
        policy = trained_like(0)
        with torch.no_grad():
            generator = torch.Generator().manual_seed(k)
            for parameter in policy.parameters():
                parameter.add_(0.1 * torch.randn(parameter.shape, generator=generator))
        paths.append(save_policy(policy, tmp_path / f"member{k}.pt"))
    return paths


def test_the_soup_is_the_weighted_mean_of_the_parameters(tmp_path) -> None:
    paths = _members(tmp_path)
    members = [load_policy(p) for p in paths]
    for weights, shares in (((), [1 / 3] * 3), ((3.0, 1.0, 0.0), [0.75, 0.25, 0.0])):
        averaged = soup(paths, weights)
        for name, parameter in averaged.named_parameters():
            expected = sum(s * dict(m.named_parameters())[name].detach() for s, m in zip(shares, members, strict=True))
            torch.testing.assert_close(parameter.detach(), expected, rtol=0, atol=1e-6)
        for name, buffer in averaged.named_buffers():  # the normalisation is the members' own
            assert torch.equal(buffer, dict(members[0].named_buffers())[name])
        assert [m["weight"] for m in averaged.meta["soup"]] == pytest.approx(shares)
        assert [m["path"] for m in averaged.meta["soup"]] == [str(p) for p in paths]
    # a soup of one network with itself is that network
    same = soup([paths[0], paths[0]])
    for a, b in zip(same.parameters(), members[0].parameters(), strict=True):
        torch.testing.assert_close(a, b, rtol=0, atol=1e-7)


def test_members_of_another_network_are_refused_by_name(tmp_path) -> None:
    paths = _members(tmp_path, 2)
    other = trained_like(1)
    other.set_normalization(observations(seed=5))  # another normalisation
    save_policy(other, tmp_path / "other.pt")
    with pytest.raises(ValueError, match="normalisation buffer"):
        soup([paths[0], tmp_path / "other.pt"])
    wider = make_policy(other.obs_dim, PolicyConfig(hidden=(16, 16), encoder=(16,)), META)
    save_policy(wider, tmp_path / "wider.pt")
    with pytest.raises(ValueError, match="config"):
        soup([paths[0], tmp_path / "wider.pt"])
    with pytest.raises(ValueError, match="at least 2"):
        soup(paths[:1])
    for bad, match in (((1.0,), "one weight per policy"), ((1.0, -1.0), ">= 0"), ((0.0, 0.0), "more than 0")):
        with pytest.raises(ValueError, match=match):
            soup(paths, bad)
        with pytest.raises(ValueError, match=match):
            SoupConfig(policies=tuple(map(str, paths)), weights=bad)
    with pytest.raises(FileNotFoundError, match="policies: no checkpoint"):
        SoupConfig(policies=(str(paths[0]), str(tmp_path / "missing.pt")))


def test_hrc_soup_writes_the_checkpoint_and_exports_that_agree(tmp_path) -> None:
    paths = _members(tmp_path, 2)
    out = tmp_path / "soup"
    assert main(["soup", *map(str, paths), "--weights", "1", "3", "--out", str(out)]) == 0
    expected = soup(paths, (1.0, 3.0))
    written = load_policy(out / "policy.pt")
    for a, b in zip(written.parameters(), expected.parameters(), strict=True):
        assert torch.equal(a, b)
    obs = observations(seed=9)
    with torch.no_grad():
        reference = written(torch.as_tensor(obs)).numpy()
    for export in ("policy.npz", "policy.ts"):
        np.testing.assert_allclose(load_controller(out / export).act_batch(obs), reference, atol=1e-5)
    assert main(["soup", str(paths[0]), "--out", str(tmp_path / "x")]) == 2  # one policy: a one-line user error
