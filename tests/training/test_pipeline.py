"""A tiny end-to-end run through the CLI: dataset → train → dagger → evaluate (and the scenario-3 table)."""

import csv
import json

import numpy as np
import pytest

from experts.experiment.runner import ResultStore
from training.cli import main
from training.data import Demonstrations
from training.dataset import shared_runner
from training.deploy import load_controller
from training.episodes import EpisodeDistribution
from training.evaluate import check_held_out, evaluate_shard, expert_controller, summarize, wilson_interval
from training.policy import load_policy


def test_tiny_end_to_end(tmp_path, capsys):
    root, out = tmp_path / "minari", tmp_path / "out"
    common = ["--max-steps", "10", "--obstacles", "0", "1"]
    backend = ["--backend", "serial"]
    assert (
        main(
            [
                "dataset",
                "--dataset-id",
                "hrc/test/e2e-v0",
                "--episodes",
                "4",
                "--episodes-per-shard",
                "2",
                "--root",
                str(root),
                "--work-dir",
                str(out / "work"),
                *common,
                *backend,
            ]
        )
        == 0
    )
    assert (
        main(
            [
                "train",
                "--dataset",
                "hrc/test/e2e-v0",
                "--root",
                str(root),
                "--out",
                str(out / "bc"),
                "--epochs",
                "3",
                "--hidden",
                "16",
                "16",
                "--geometry",
                "--val-fraction",
                "0.25",
            ]
        )
        == 0
    )
    bc = load_policy(out / "bc" / "policy.pt")
    assert bc.meta["train_seeds"] == [[0, 4]] and bc.config.hidden == (16, 16) and bc.config.geometry
    assert (out / "bc" / "policy.npz").is_file() and (out / "bc" / "policy.ts").is_file()
    assert (
        main(
            [
                "dagger",
                "--dataset",
                "hrc/test/e2e-v0",
                "--root",
                str(root),
                "--out",
                str(out / "dagger"),
                "--init",
                str(out / "bc" / "policy.pt"),
                "--iterations",
                "1",
                "--episodes",
                "2",
                "--eval-episodes",
                "2",
                "--retrain-epochs",
                "2",
                "--obstacle-margin",
                "0.03",
                "--repeat",
                "2",
                "--hidden",
                "16",
                "16",
                *common,
                *backend,
            ]
        )
        == 0
    )
    rows = list(csv.DictReader((out / "dagger" / "dagger.csv").read_text().splitlines()))
    assert [int(r["iteration"]) for r in rows] == [0, 1] and float(rows[1]["beta_mix"]) == 0.5
    # the learner's states were labelled and added, each twice (--repeat 2)
    store = ResultStore(out / "dagger" / "iter1" / "rollouts")
    records = [record for key in store.finished() for record in store.load(key)]
    labelled = len(Demonstrations.from_records(records, {}))
    assert labelled > 0 and int(rows[1]["samples"]) - int(rows[0]["samples"]) == 2 * labelled
    # each iteration's policy is evaluated afresh (its own shard store), the expert once
    assert (out / "dagger" / "iter0" / "eval").is_dir() and (out / "dagger" / "iter1" / "eval").is_dir()
    assert len(list((out / "dagger" / "eval_expert").glob("*.pkl"))) == 1
    final = load_policy(out / "dagger" / "iter1" / "policy.pt")
    assert [5_000_000, 5_000_002] in final.meta["train_seeds"] and final.meta["trained_by"] == "dagger-1"
    # the margin of the run is deployed by every iteration's exports (and so by its rollouts and evaluations)
    assert final.obstacle_margin == 0.03 and load_policy(out / "dagger" / "iter0" / "policy.pt").obstacle_margin == 0.03
    assert load_controller(out / "dagger" / "iter1" / "policy.ts").meta["obstacle_margin"] == 0.03
    assert (
        main(
            [
                "evaluate",
                "--policy",
                f"bc={out / 'bc' / 'policy.ts'}",
                f"dagger={out / 'dagger' / 'iter1' / 'policy.pt'}",
                "--episodes",
                "2",
                "--out",
                str(out / "eval"),
                "--scenario3",
                "--scenario3-runs",
                "1",
                *common,
                *backend,
            ]
        )
        == 0
    )
    summary = json.loads((out / "eval" / "summary.json").read_text())
    assert set(summary["summary"]) == {"expert", "bc", "dagger"} and summary["seeds"] == [1_000_000, 1_000_002]
    assert len(summary["scenario3"]) == 3 * 4
    text = (out / "eval" / "summary.md").read_text()
    assert "Held-out seeds 1000000..1000001" in text and "| dagger |" in text and "time/action" in text
    from experts.experiment.version import machine_label

    assert summary["machine"] == machine_label() and f"on {machine_label()}." in text  # where time/action ran
    episodes = list(csv.DictReader((out / "eval" / "episodes.csv").read_text().splitlines()))
    by = {(r["controller"], r["seed"]): r for r in episodes}
    assert by[("expert", "1000000")]["alpha"] == by[("bc", "1000000")]["alpha"]  # same held-out episodes
    # the paired McNemar counts are the discordant episodes of the per-episode rows
    for key in ("success", "reached_goal"):
        mine = [float(by[("bc", s)][key]) for s in ("1000000", "1000001")]
        theirs = [float(by[("expert", s)][key]) for s in ("1000000", "1000001")]
        paired = summary["paired_with_expert"]["bc"][key]
        assert paired["episodes"] == 2 and paired["only_it"] == sum(m > t for m, t in zip(mine, theirs, strict=True))
        assert paired["only_expert"] == sum(m < t for m, t in zip(mine, theirs, strict=True))
        assert 0.0 < paired["p_value"] <= 1.0
    assert "exact McNemar" in text and "goal reached" in text
    # how each episode ended, from the rows' final state, counted per controller and human model
    for name in ("expert", "bc", "dagger"):
        counted, mine = summary["outcomes"][name], [by[(name, s)] for s in ("1000000", "1000001")]
        assert sum(sum(c.values()) for c in counted.values()) == 2 and set(counted) == {r["human"] for r in mine}
        assert sum(c["goal"] for c in counted.values()) == sum(float(r["reached_goal"]) for r in mine)
    assert "How the episodes ended" in text and "| stalled short |" in text
    # a margin sweep: every checkpoint once per margin, on the same episodes
    sweep = ["evaluate", "--episodes", "1", "--out", str(out / "sweep"), *common, *backend, "--policy"]
    checkpoint = f"d={out / 'dagger' / 'iter1' / 'policy.pt'}"
    teachers = ["--teacher-margin", "0.1", "--teacher-obstacles", "soft"]
    assert main([*sweep, checkpoint, "--obstacle-margin", "0", "0.05", *teachers]) == 0
    summary = json.loads((out / "sweep" / "summary.json").read_text())
    assert set(summary["summary"]) == {"expert", "d_m0", "d_m0.05", "expert_m0.1", "expert@soft"}
    assert main([*sweep, str(out / "bc" / "policy.ts"), "--obstacle-margin", "0.05"]) == 2  # a user error
    assert "needs .pt checkpoints" in capsys.readouterr().err
    # the safety filter: every controller also runs filtered, under its own name; margins carry over
    filtered = ["evaluate", "--episodes", "1", "--out", str(out / "filtered"), *common, *backend, "--policy"]
    options = ["--obstacle-margin", "0.05", "--safety-filter", "--filter-horizon", "1", "--baseline"]
    assert main([*filtered, checkpoint, *options]) == 0
    summary = json.loads((out / "filtered" / "summary.json").read_text())
    names = {"expert", "d_m0.05", "formation"}
    assert set(summary["summary"]) == names | {f"{name}+filter" for name in names}
    rows = list(csv.DictReader((out / "filtered" / "episodes.csv").read_text().splitlines()))
    counts = {r["controller"]: int(r["filter_projected"]) + int(r["filter_infeasible"]) for r in rows}
    assert counts["expert"] == counts["d_m0.05"] == counts["formation"] == 0  # unfiltered ones are not touched


def test_teacher_margin_reaches_the_expert_that_drives_and_labels(monkeypatch):
    """``expert:δ`` controllers and ``--expert-margin`` distributions run a GNEExpert with obstacle margin δ."""
    from training import evaluate

    distribution = EpisodeDistribution(obstacles=(1, 1), max_steps=2, expert_margin=0.05)
    used = []

    def recording_runner(d):
        runner = shared_runner(d)
        used.append(runner.expert.margin)
        return runner

    monkeypatch.setattr(evaluate, "shared_runner", recording_runner)
    for controller in ("expert", expert_controller(0.1), expert_controller(0.0)):
        assert evaluate_shard(controller, distribution, range(3, 4))[0]["seed"] == 3
    # "expert" is the distribution's expert; "expert:δ" overrides its margin, δ = 0 included
    assert used == [0.05, 0.1, 0.0]
    assert expert_controller(0.0) == "expert:0.0"


def test_expert_obstacles_reach_the_expert_that_drives_and_labels(monkeypatch):
    """``expert@soft`` controllers and ``expert_obstacles`` distributions run a GNEExpert with that formulation."""
    from training import evaluate

    distribution = EpisodeDistribution(obstacles=(1, 1), max_steps=2)
    used = []

    def recording_runner(d):
        runner = shared_runner(d)
        used.append(runner.expert.obstacles)
        return runner

    monkeypatch.setattr(evaluate, "shared_runner", recording_runner)
    for controller in ("expert", "expert@soft", "expert@fallback"):
        assert evaluate_shard(controller, distribution, range(3, 4))[0]["seed"] == 3
    assert used == ["hard", "soft", "fallback"]
    # a hard distribution describes itself as before (dataset and checkpoint fingerprints stay valid)
    assert "expert_obstacles" not in distribution.to_dict()
    assert EpisodeDistribution(expert_obstacles="soft").to_dict()["expert_obstacles"] == "soft"
    with pytest.raises(ValueError, match="expert_obstacles must be one of"):
        EpisodeDistribution(expert_obstacles="elastic")
    with pytest.raises(ValueError, match="teacher_obstacles must be drawn from"):
        evaluate.EvaluateConfig(teacher_obstacles=("hard",))


def test_evaluation_store_keys_follow_the_checkpoint_bytes(tmp_path):
    """A policy retrained into the same path must not be served the old policy's stored episodes."""
    from training.evaluate import _fingerprint

    distribution = EpisodeDistribution()
    checkpoint = tmp_path / "policy.pt"
    checkpoint.write_bytes(b"first")
    first = _fingerprint(str(checkpoint), distribution, None)
    assert _fingerprint(str(checkpoint), distribution, None) == first  # stable: resumable
    checkpoint.write_bytes(b"second")
    assert _fingerprint(str(checkpoint), distribution, None) != first
    assert _fingerprint("expert", distribution, None) != _fingerprint("expert", distribution, None, {"margin": 0.03})


def test_evaluation_store_digest_covers_what_an_episode_runs_through():
    """The digest's training sources are closed under their ``training`` imports, and leave BC/DAgger out."""
    import re

    from experts.experiment.version import ROOT, source_files
    from training.evaluate import ROLLOUT_SOURCES

    covered = {path.relative_to(ROOT).as_posix() for path in source_files(ROLLOUT_SOURCES)}
    for path in source_files(ROLLOUT_SOURCES):
        for module in re.findall(r"from (training(?:\.\w+)+) import", path.read_text()):
            as_file, as_package = module.replace(".", "/") + ".py", module.replace(".", "/") + "/__init__.py"
            assert as_file in covered or as_package in covered, (path, module)
    assert "training/bc.py" not in covered and "training/dagger.py" not in covered


def test_overlapping_evaluation_seeds_are_refused():
    check_held_out({"train_seeds": [[0, 100]]}, range(100, 200), "p")
    with pytest.raises(ValueError, match="overlap"):
        check_held_out(
            {
                "train_seeds": [[0, 100]],
            },
            range(50, 60),
            "p",
        )


def test_wilson_interval_and_summary():
    low, high = wilson_interval(190, 200)
    assert 0.90 < low < 0.95 < high < 0.98
    assert wilson_interval(0, 10)[0] == 0.0 and wilson_interval(10, 10)[1] == pytest.approx(1.0)
    rows = [
        {
            "success": s,
            "collided": 0.0,
            "dropped": 1.0 - s,
            "reached_goal": s,
            "mean_distance_error": 0.01,
            "max_distance_error": 0.05,
            "robot_effort": 2.0,
            "steps": 10.0,
            "act_time_sum": 1e-3,
            "act_time_max": 2e-4,
            "human": "expert",
        }
        for s in (1.0, 1.0, 0.0, 1.0)
    ]
    s = summarize(rows)
    assert s["success"] == 0.75 and s["drop"] == 0.25 and np.isclose(s["time_per_action"], 1e-4)


def test_dagger_refuses_labels_from_another_teacher(tiny_dataset, minari_root, tmp_path):
    """A δ-teacher dataset extended with δ'-labels would mix two experts: refused before any work."""
    from training.dagger import DaggerConfig, run_dagger
    from training.data import load_demonstrations

    config, _ = tiny_dataset
    demos = load_demonstrations(config.dataset_id, root=minari_root)
    assert demos.meta["expert_margin"] == 0.0  # read from the dataset's generator config
    dagger = DaggerConfig(distribution=EpisodeDistribution(expert_margin=0.1))
    with pytest.raises(ValueError, match="expert_margin"):
        run_dagger(demos, dagger, tmp_path / "dagger")
    assert not (tmp_path / "dagger").exists()


def test_dagger_rollouts_run_behind_the_filter_and_keep_the_experts_labels(monkeypatch):
    """``DaggerConfig.safety_filter`` reaches the rollouts; the labels stay the expert's, unfiltered."""
    from experts.safety import SafetyFilter, SafetyFilterConfig
    from training import labels

    class Reckless:  # pushes at the nearest obstacle: the filter must act
        def act(self, obs):
            toward = obs[13:15]
            return toward / max(float(np.linalg.norm(toward)), 1e-9)

    monkeypatch.setattr(labels, "cached_controller", lambda path: Reckless())
    distribution = EpisodeDistribution(obstacles=(1, 1), max_steps=15, humans=(("virtual_target", 1.0),))
    seen = []
    original = SafetyFilter.filter

    def spy(self, obs, action):
        out = original(self, obs, action)
        seen.append(self.last_status)
        return out

    monkeypatch.setattr(SafetyFilter, "filter", spy)
    settings = SafetyFilterConfig().to_dict()
    filtered = labels.rollout_shard("unused", distribution, range(3, 5), 0.0, safety=settings)
    bare = labels.rollout_shard("unused", distribution, range(3, 5), 0.0)
    assert len(seen) == sum(r.steps for r in filtered) and any(status != 0 for status in seen)
    # the executed actions differ from the learner's where the filter acted; the labels are the expert's
    assert any(not np.allclose(f.actions[: b.steps], b.actions[: f.steps]) for f, b in zip(filtered, bare, strict=True))
    for record in filtered:
        assert np.isfinite(record.expert_actions).all()
