"""The action-noise probe of :mod:`training.rl.noise`."""

from __future__ import annotations

from pathlib import Path

import pytest

from training.policy import load_policy
from training.rl.noise import OUTCOMES, markdown, noise_sensitivity, noisy_rollout

POLICY = Path(__file__).resolve().parents[3] / "results" / "imitation" / "bc_mixed" / "policy.pt"


@pytest.fixture(scope="module")
def policy():  # type: ignore[no-untyped-def]
    return load_policy(POLICY)


def test_same_seed_same_rates_and_heavy_noise_ruins_the_carry(policy) -> None:  # type: ignore[no-untyped-def]
    clean, again, heavy = noise_sensitivity(policy, [0.0, 0.0, 10.0], episodes=32, seed=0)
    assert clean == again  # the same episodes and no noise: the same outcomes
    assert clean["goal_reached"] > 0 and clean["safe"] > heavy["safe"]
    assert heavy["goal_reached"] == 0.0  # random saturated actions never deliver the payload
    for row in (clean, heavy):
        assert set(row) == {"std", *OUTCOMES} and all(0.0 <= row[key] <= 1.0 for key in OUTCOMES)
        assert row["safe"] + row["collision"] + row["dropped"] >= 1.0 - 1e-12  # every episode is one of them
    table = markdown([clean, heavy])
    assert "| 0.000 | – |" in table and "| 10.000 | 2.3 |" in table


@pytest.mark.parametrize(("kwargs", "match"), [({"std": -0.1}, "std"), ({"std": 11.0}, "std"),
                                               ({"std": 0.1, "episodes": 0}, "episodes")])  # fmt: skip
def test_bad_arguments_name_the_field(policy, kwargs: dict, match: str) -> None:  # type: ignore[no-untyped-def]
    with pytest.raises(ValueError, match=match):
        noisy_rollout(policy, **kwargs)
