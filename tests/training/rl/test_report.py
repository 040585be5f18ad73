"""The RL table groups seeds by method and reports their mean and range; the page renders from its files."""

from __future__ import annotations

import json

import numpy as np
import pytest

from training.rl import report


def _summary(success, goal, error=0.05, time=1e-5):
    return {"success": success, "reached_goal": goal, "mean_distance_error": error, "time_per_action": time}


def test_seeds_group_by_method_and_other_names_stand_alone():
    names = ["expert", "ppo_s0", "ppo_s1", "bc_set", "ppo_s2", "my_s_model", "ppo_s0+filter", "bc_set+filter"]
    assert report.group(names) == {
        "expert": ["expert"],
        "ppo": ["ppo_s0", "ppo_s1", "ppo_s2"],
        "bc_set": ["bc_set"],
        "my_s_model": ["my_s_model"],
        "ppo+filter": ["ppo_s0+filter"],
        "bc_set+filter": ["bc_set+filter"],
    }
    rows = [{"method": m} for m in ("zzz", "ppo+filter", "bc_set", "ppo", "expert+filter", "expert")]
    assert [r["method"] for r in report.ordered(rows)] == [
        "expert",
        "expert+filter",
        "bc_set",
        "ppo",
        "ppo+filter",
        "zzz",
    ]
    assert report.label("bc_ppo+filter") == "BC → PPO fine-tuning + filter"


def test_method_rows_give_the_mean_and_range_over_seeds():
    summary = {
        "expert": _summary(0.8, 0.5, time=2e-3),
        "ppo_s0": _summary(0.2, 0.1, time=3e-5),
        "ppo_s1": _summary(0.4, 0.0, time=1e-5),
        "ppo_s2": _summary(0.3, 0.2, time=2e-5),
    }
    rows = {r["method"]: r for r in report.method_rows(summary)}
    assert rows["ppo"]["seeds"] == 3
    assert rows["ppo"]["success"] == pytest.approx((30.0, 20.0, 40.0))
    assert rows["ppo"]["reached_goal"] == pytest.approx((10.0, 0.0, 20.0))
    assert rows["ppo"]["time_per_action"] == 2e-5  # the median seed
    table = report.markdown(list(rows.values()))
    assert (
        "| CleanRL-style PPO (`hrc ppo`) | 3 | 30.0 (20.0–40.0) | 10.0 (0.0–20.0) | 0.0500 (0.0500–0.0500) | 20.0 µs |"
        in table
    )
    assert "| GNE expert | 1 | 80.0 | 50.0 | 0.0500 | 2.00 ms |" in table


def test_wall_time_reads_both_log_kinds():
    sb3 = {"steps": np.array([100.0, 200.0]), "wall": np.array([1.0, 2.5])}
    ppo = {"steps": np.array([100.0, 200.0]), "fps": np.array([50.0, 100.0])}
    assert report.wall_time(sb3) == 2.5
    assert report.wall_time(ppo) == pytest.approx(2.0 + 1.0)
    rows = report.training_rows({"ppo": [ppo, ppo], "sb3": [sb3]})
    assert rows[0]["steps_per_s"] == pytest.approx(200 / 3.0)


def test_a_file_without_a_summary_is_refused(tmp_path):
    path = tmp_path / "evaluation.json"
    path.write_text("{}")
    with pytest.raises(ValueError, match="not an evaluation summary"):
        report.load_summary(path)


def test_the_page_renders_from_its_files_and_keeps_the_hand_written_text(tmp_path):
    evaluation = {
        "seeds": [1000, 1010],
        "distribution": {"obstacles": [0, 3]},
        "summary": {"expert": _summary(0.8, 0.5), "ppo_s0": _summary(0.1, 0.0), "ppo_s1": _summary(0.3, 0.1)},
        "paired_with_expert": {
            name: {k: {"only_it": 1, "only_expert": 7, "p_value": 0.07} for k in ("success", "reached_goal")}
            for name in ("ppo_s0", "ppo_s1")
        },
    }
    (tmp_path / "evaluation.json").write_text(json.dumps(evaluation))
    (tmp_path / "ppo").mkdir()
    for seed in (0, 1):
        (tmp_path / "ppo" / f"seed{seed}.csv").write_text("steps,fps\n10,5\n20,10\n")
    (tmp_path / "README.md").write_text("# RL\n\nwritten by hand\n")
    report.write_page(tmp_path)
    text = (tmp_path / "README.md").read_text()
    assert text.startswith("# RL\n\nwritten by hand\n")
    assert "held-out seeds 1000–1009" in text and "0–3 obstacles" in text
    assert "| CleanRL-style PPO (`hrc ppo`) | 2 | 20.0 (10.0–30.0) |" in text
    assert "| ppo_s0 | 1 / 7 (0.07) | 1 / 7 (0.07) |" in text
    assert "| CleanRL-style PPO (`hrc ppo`) | 2 | 0.00 M | 0.1 min | 7 |" in text
    report.write_page(tmp_path)  # idempotent: the generated part is replaced, not appended
    assert (tmp_path / "README.md").read_text() == text


def test_the_filtered_evaluation_adds_its_filter_rows_only_on_the_same_episodes(tmp_path):
    base = {"seeds": [0, 10], "distribution": {"obstacles": [0, 3]}, "paired_with_expert": {}}
    bare = {**base, "summary": {"expert": _summary(0.8, 0.5), "bc_s0": _summary(0.4, 0.3)}}
    filtered = {**base, "summary": {"expert": _summary(0.1, 0.1), "bc_s0+filter": _summary(0.9, 0.4)}}
    (tmp_path / "evaluation.json").write_text(json.dumps(bare))
    (tmp_path / "evaluation_filter.json").write_text(json.dumps(filtered))
    summary = report.merged(tmp_path)["summary"]
    assert summary["expert"]["success"] == 0.8  # the bare run's rows stay
    assert summary["bc_s0+filter"]["success"] == 0.9
    other = {**filtered, "seeds": [10, 20]}
    (tmp_path / "evaluation_filter.json").write_text(json.dumps(other))
    with pytest.raises(ValueError, match="not on the seeds"):
        report.merged(tmp_path)


def test_a_later_evaluation_adds_its_runs_but_not_its_expert(tmp_path):
    base = {"seeds": [0, 10], "distribution": {"obstacles": [0, 3]}, "paired_with_expert": {}}
    (tmp_path / "evaluation.json").write_text(json.dumps({**base, "summary": {"expert": _summary(0.8, 0.5)}}))
    (tmp_path / "partner").mkdir()
    later = {**base, "summary": {"expert": _summary(0.7, 0.4), "h2_from_b300": _summary(0.6, 0.4),
                                 "h2_from_bcset": _summary(0.6, 0.4)}}  # fmt: skip
    (tmp_path / "partner" / "evaluation.json").write_text(json.dumps(later))
    seeds = {
        **base,
        "summary": {"expert": _summary(0.7, 0.4), "h2_s0": _summary(0.6, 0.4), "h2_s1": _summary(0.5, 0.3)},
    }
    (tmp_path / "partner" / "seeds.json").write_text(json.dumps(seeds))
    summary = report.merged(tmp_path)["summary"]
    assert summary["expert"]["success"] == 0.8 and summary["h2_from_b300"]["success"] == 0.6
    # the listed controllers of the partner evaluation, and every run of the seeds (its seed 0 not twice)
    assert set(summary) == {"expert", "h2_from_b300", "h2_s0", "h2_s1"}
    (tmp_path / "partner" / "evaluation.json").write_text(json.dumps({**later, "seeds": [5, 15]}))
    with pytest.raises(ValueError, match=r"partner/evaluation\.json is not on the seeds"):
        report.merged(tmp_path)


def test_the_page_has_the_run_with_more_slots_than_in_training(tmp_path):
    base = {"seeds": [0, 10], "paired_with_expert": {}}
    bare = {**base, "distribution": {"obstacles": [0, 3]}, "summary": {"expert": _summary(0.8, 0.5)}}
    slots = {
        **base,
        "distribution": {"obstacles": [4, 5], "config": "TaskConfig(dt=0.1, max_obstacles=5)"},
        "summary": {"expert": _summary(0.6, 0.4), "bc_set": _summary(0.3, 0.2)},
    }
    (tmp_path / "evaluation.json").write_text(json.dumps(bare))
    text = report.page(tmp_path)
    assert "More obstacles than in training" not in text
    (tmp_path / "evaluation_slots.json").write_text(json.dumps(slots))
    text = report.page(tmp_path)
    assert "4–5 obstacles on a task with 5 obstacle slots" in text
    assert "| BC, set encoder (bc_set) | 1 | 30.0 | 20.0 |" in text
