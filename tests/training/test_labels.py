"""``hrc label``: a controller's rollouts with the expert's labels, stored resumably, read back as demonstrations."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from experts.experiment.runner import RunnerConfig
from training.cli import main
from training.episodes import STATUS, EpisodeDistribution
from training.labels import LabelConfig, label_rollouts, load_labels
from training.rl.run import PPORunConfig, demonstrations

POLICY = str(Path(__file__).resolve().parents[2] / "results" / "imitation" / "bc_mixed" / "policy.npz")
SHORT = EpisodeDistribution(obstacles=(0, 1), humans=(("expert", 1.0),), max_steps=5)
SERIAL = RunnerConfig(backend="serial")


@pytest.mark.parametrize(
    ("field", "value", "match"),
    [("episodes", 0, "episodes must be an integer in"), ("beta_mix", 1.5, "beta_mix must be in"),
     ("episodes_per_shard", 0, "episodes_per_shard must be"), ("seed", -1, "seed must be")],
)  # fmt: skip
def test_bad_settings_name_the_field(field, value, match):
    with pytest.raises(ValueError, match=match):
        LabelConfig(POLICY, **{field: value})


def test_a_missing_policy_is_reported():
    with pytest.raises(FileNotFoundError, match="policy: no policy export"):
        LabelConfig("/nonexistent/policy.npz")


def test_labels_are_the_experts_actions_on_the_controllers_states(tmp_path):
    config = LabelConfig(POLICY, str(tmp_path / "labels"), episodes=3, seed=11, episodes_per_shard=2)
    assert [list(s) for s in config.shards()] == [[11, 12], [13]]
    records = label_rollouts(config, SHORT, SERIAL, progress=False)
    assert [r.spec.seed for r in records] == [11, 12, 13]
    # the controller drove: with beta_mix 0 the expert's action was never the executed one
    assert not any(r.expert_executed.any() for r in records)
    demos = load_labels(config.out)
    labelled = [(r, np.isfinite(r.expert_actions).all(axis=1) & (r.solver_status != STATUS["none"])) for r in records]
    assert len(demos) == sum(int(keep.sum()) for _, keep in labelled) > 0
    np.testing.assert_array_equal(demos.actions, np.concatenate([r.expert_actions[k] for r, k in labelled]))
    np.testing.assert_array_equal(demos.observations, np.concatenate([r.observations[:-1][k] for r, k in labelled]))
    assert demos.meta["seeds"] == [[11, 14]]


def test_a_label_folder_resumes_and_refuses_other_settings(tmp_path):
    config = LabelConfig(POLICY, str(tmp_path / "labels"), episodes=2, seed=3, episodes_per_shard=1)
    label_rollouts(config, SHORT, SERIAL, progress=False)
    shard = Path(config.out) / "rollouts" / "rollout00000.pkl"
    stamp = shard.stat().st_mtime_ns
    more = LabelConfig(POLICY, config.out, episodes=3, seed=3, episodes_per_shard=1)  # more episodes: resumes
    assert [r.spec.seed for r in label_rollouts(more, SHORT, SERIAL, progress=False)] == [3, 4, 5]
    assert shard.stat().st_mtime_ns == stamp
    other = LabelConfig(POLICY, config.out, episodes=2, seed=3, beta_mix=0.5, episodes_per_shard=1)
    with pytest.raises(ValueError, match="other settings"):
        label_rollouts(other, SHORT, SERIAL, progress=False)


def test_an_empty_folder_has_no_labels(tmp_path):
    with pytest.raises(FileNotFoundError, match="no labelled rollouts"):
        load_labels(tmp_path)


def test_ppo_demonstrations_add_the_labelled_states_repeated(tmp_path):
    config = LabelConfig(POLICY, str(tmp_path / "labels"), episodes=2, seed=7, episodes_per_shard=2)
    label_rollouts(config, SHORT, SERIAL, progress=False)
    converged = load_labels(config.out).filter("converged")
    demos = demonstrations(PPORunConfig(labels=(config.out,), labels_repeat=3))
    assert demos is not None and len(demos.actions) == 3 * len(converged) > 0
    np.testing.assert_array_equal(demos.actions[: len(converged)], converged.actions)
    assert demonstrations(PPORunConfig()) is None
    with pytest.raises(ValueError, match="labels_repeat must be"):
        PPORunConfig(labels=(config.out,), labels_repeat=0)
    with pytest.raises(FileNotFoundError, match="labels: no folder"):
        PPORunConfig(labels=(str(tmp_path / "missing"),))


def test_the_cli_labels_a_tiny_budget(tmp_path, capsys):
    out = tmp_path / "cli"
    argv = ["label", POLICY, "--out", str(out), "--episodes", "1", "--max-steps", "4", "--obstacles", "0", "0",
            "--humans", "virtual_target=1", "--backend", "serial"]  # fmt: skip
    assert main(argv) == 0
    assert "1 episodes" in capsys.readouterr().out and len(load_labels(out)) > 0


def test_hrc_ppo_takes_label_folders(tmp_path):
    from training.cli import build_parser
    from training.cli.args import build

    argv = ["--labels", str(tmp_path), str(tmp_path), "--labels-repeat", "4"]
    run = build(PPORunConfig, build_parser("ppo", argv).parse_args(argv))
    assert run.labels == (str(tmp_path), str(tmp_path)) and run.labels_repeat == 4


def test_outcomes_are_the_episodes_rates_and_the_distance_to_the_labels(tmp_path):
    from training.labels import load_records, outcomes, outcomes_markdown

    config = LabelConfig(POLICY, str(tmp_path / "labels"), episodes=2, seed=21, episodes_per_shard=1)
    label_rollouts(config, SHORT, SERIAL, progress=False)
    records = load_records(config.out)
    row = outcomes(records)
    assert row["episodes"] == 2 and row["success"] == np.mean([r.metrics["success"] for r in records])
    gaps = np.concatenate([np.linalg.norm(r.actions - r.expert_actions, axis=1) for r in records])
    gaps = gaps[np.isfinite(gaps)]
    assert gaps.size > 0 and row["action_error"] == pytest.approx(gaps.mean())
    assert row["action_error_p90"] == pytest.approx(np.percentile(gaps, 90))
    line = outcomes_markdown({"net": row}).splitlines()[2]
    assert line.startswith("| net | 2 | ") and f"{row['action_error']:.3f} / {row['action_error_p90']:.3f}" in line


def test_hrc_train_adds_label_folders(tmp_path):
    from training.bc import TrainConfig
    from training.labels import with_labels

    config = LabelConfig(POLICY, str(tmp_path / "labels"), episodes=1, seed=31)
    label_rollouts(config, SHORT, SERIAL, progress=False)
    labelled = load_labels(config.out)
    both = with_labels(labelled, (config.out,), 2)
    assert both is not None and len(both) == 3 * len(labelled)
    assert with_labels(None, (), 1) is None
    assert TrainConfig(labels=(config.out,), labels_repeat=5).labels_repeat == 5
    with pytest.raises(ValueError, match="labels_repeat must be"):
        TrainConfig(labels_repeat=1001)
