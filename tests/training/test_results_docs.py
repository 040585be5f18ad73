"""The results tables in README.md and results/ state what the stored evaluations measured."""

from __future__ import annotations

import json
import re
from pathlib import Path

import pytest

from training.rl import report

ROOT = Path(__file__).resolve().parents[2]
IMITATION = ROOT / "results" / "imitation"
RL = ROOT / "results" / "rl"


def _table(text: str, header: str) -> dict[str, list[str]]:
    """The rows of the markdown table whose header line starts with ``header``, by their first cell."""
    block = text[text.index(header) :]
    rows = {}
    for line in block.splitlines()[2:]:
        if not line.startswith("|"):
            break
        cells = [c.strip() for c in line.strip("|").split("|")]
        rows[cells[0].strip("*`")] = cells[1:]
    return rows


def test_imitation_table_matches_the_stored_evaluation():
    stored = json.loads((IMITATION / "evaluation_test600.json").read_text())
    assert stored["seeds"] == [1_000_000, 1_000_600]
    summary = stored["summary"]
    rows = _table((IMITATION / "evaluation.md").read_text(), "| controller | success [%] (95 % CI) | collision")
    assert set(rows) == set(summary)
    for name, cells in rows.items():
        s = summary[name]
        assert s["episodes"] == 600
        success = re.fullmatch(r"([\d.]+) \(([\d.]+)–([\d.]+)\)", cells[0])
        assert success is not None, cells[0]
        assert [float(x) for x in success.groups()] == [
            round(100 * s[k], 1) for k in ("success", "success_low", "success_high")
        ], name
        assert float(cells[3]) == round(100 * s["reached_goal"], 1), name
        assert float(cells[4]) == round(s["mean_distance_error"], 4), name


def test_readme_paired_counts_match_the_stored_evaluation():
    stored = json.loads((IMITATION / "evaluation_test600.json").read_text())
    text = " ".join((ROOT / "README.md").read_text().split())
    mixed = stored["paired_with_expert"]["bc_mixed+filter"]["reached_goal"]
    deep = stored["paired_with_expert"]["bc_deep+filter"]["reached_goal"]
    assert f"{mixed['only_it']} episodes only it finishes, {mixed['only_expert']} only the expert" in text
    assert f"p = {mixed['p_value']:.2f}" in text
    assert f"exactly the expert's goal rate ({deep['only_it']} / {deep['only_expert']})" in text
    summary = stored["summary"]
    ratio = summary["bc_mixed+filter"]["reached_goal"] / summary["expert"]["reached_goal"]
    assert f"reaches {round(100 * ratio)} % of the expert's goal rate" in text


def test_readme_rl_table_is_the_stored_rl_evaluation():
    table = report.markdown(report.ordered(report.method_rows(report.merged(RL)["summary"])))
    assert table in (ROOT / "README.md").read_text()


def test_rl_results_page_is_generated_from_the_files_next_to_it():
    text = (RL / "README.md").read_text()
    assert report.GENERATED in text
    assert text.split(report.GENERATED)[1].strip() == report.page(RL).strip()


def test_readme_rl_findings_quote_the_table():
    text = (ROOT / "README.md").read_text()
    table = report.markdown(report.ordered(report.method_rows(report.merged(RL)["summary"])))
    start = text.index(table) + len(table)
    findings = text[start : text.index("* **With 0–2 obstacles", start)]
    # the 20 M-step runs are not in the table: test_the_longer_scratch_runs_are_their_evaluation checks them
    findings = re.sub(r"to 20 M steps, all three seeds reach it in [\d.–]+ %", "", " ".join(findings.split()))
    # so is the evaluation on the current code: test_the_readme_quotes_the_current_code_evaluation
    findings = re.sub(r"on the current code the expert reaches .*? its goal rate", "", findings)
    findings = re.sub(r"behind the safety filter it reaches [\d.]+ % / [\d.]+ %", "", findings)
    quoted = re.findall(r"(\d+\.\d) %", findings)
    assert len(quoted) >= 4
    for number in quoted:
        assert re.search(rf"\| {re.escape(number)}( \(| \|)", table), number


def _eval_rows(path: Path) -> list[dict[str, str]]:
    """The rows of a PPO log (``log.csv``) that carry a deterministic evaluation."""
    import csv

    with path.open() as handle:
        return [row for row in csv.DictReader(handle) if row["eval_goal_reached"] not in ("", "nan")]


def _lever_row(name: str, cells: list[str]) -> tuple[dict[str, str], dict[str, str]]:
    """Check a lever table's ``steps``, ``goal start → end`` and ``safe start → end`` cells (``cells[1:4]``)
    against the run's log; returns its first and last evaluation rows."""
    log = _eval_rows(RL / "levers" / f"{name}.csv")
    first, last = log[0], log[-1]
    assert cells[1] == f"{int(last['steps']) / 1e6:.2f} M", name
    assert cells[2] == f"{float(first['eval_goal_reached']):.3f} → {float(last['eval_goal_reached']):.3f}", name
    assert cells[3] == f"{float(first['eval_safe']):.3f} → {float(last['eval_safe']):.3f}", name
    return first, last


def test_rl_lever_table_matches_the_run_logs():
    rows = _table((RL / "README.md").read_text(), "| run | success bonus | steps |")
    assert set(rows) == {"noise4_bonus10", "noise4_bonus150", "noise4_bonus150_40m", "noise4_bonus300", "noise4_bc10"}
    for name, cells in rows.items():
        _, last = _lever_row(name, cells)
        assert round(float(last["log_std"])) == -4, name  # the runs kept the small noise they started with
    shipped = _eval_rows(RL / "bc_ppo" / "seed0.csv")[-1]
    text = " ".join((RL / "README.md").read_text().split())
    assert f"goal {float(shipped['eval_goal_reached']):.3f} and safe {float(shipped['eval_safe']):.3f}" in text


def test_rl_lever_held_out_table_matches_its_evaluation():
    stored = json.loads((RL / "levers" / "evaluation.json").read_text())
    assert stored["seeds"] == [1_000_000, 1_000_600]
    text = (RL / "README.md").read_text()
    rows = _table(text, "| controller | success [%] | goal [%] | mean distance error [m] |")
    names = {"GNE expert": "expert", **{n: n for n in ("noise4_bonus150", "noise4_bonus150_40m", "noise4_bonus300",
                                                       "noise4_bc10")}}  # fmt: skip
    assert set(rows) == set(names)
    for label, name in names.items():
        s = stored["summary"][name]
        assert rows[label] == [f"{100 * s['success']:.1f}", f"{100 * s['reached_goal']:.1f}",
                               f"{s['mean_distance_error']:.4f}"], label  # fmt: skip
    paired = stored["paired_with_expert"]["noise4_bonus300"]
    flat = " ".join(text.split())
    for key in ("success", "reached_goal"):
        ratio = stored["summary"]["noise4_bonus300"][key] / stored["summary"]["expert"][key]
        assert f"{ratio:.2f}× the expert" in flat or f"{ratio:.2f}× its goal rate" in flat, key
        assert f"({paired[key]['only_it']} / {paired[key]['only_expert']})" in flat or (
            f"(only it / only the expert {paired[key]['only_it']} / {paired[key]['only_expert']})" in flat
        ), key


def test_rl_partner_tables_match_their_logs_and_evaluation():
    import csv

    text = (RL / "README.md").read_text()
    runs = _table(text, "| run | starts from | steps |")
    assert set(runs) == {"h2_from_bcset", "h2_from_b300"}
    for name, cells in runs.items():
        log = _eval_rows(RL / "partner" / f"{name}.csv")
        assert cells[1] == f"{int(log[-1]['steps']) / 1e6:.2f} M", name
        assert cells[2] == f"{float(log[0]['eval_goal_reached']):.3f} → {float(log[-1]['eval_goal_reached']):.3f}"
        assert cells[3] == f"{float(log[0]['eval_safe']):.3f} → {float(log[-1]['eval_safe']):.3f}", name
    stored = json.loads((RL / "partner" / "evaluation.json").read_text())
    with (RL / "partner" / "episodes.csv").open() as handle:
        episodes = list(csv.DictReader(handle))
    rows = _table(text, "| controller | success [%] | goal [%] | mean distance error [m] | game human")
    names = {"GNE expert": "expert", "h2_from_bcset": "h2_from_bcset", "h2_from_b300": "h2_from_b300"}
    assert set(rows) == set(names)
    for label, name in names.items():
        s = stored["summary"][name]
        cells = [f"{100 * s['success']:.1f}", f"{100 * s['reached_goal']:.1f}", f"{s['mean_distance_error']:.4f}"]
        for human in ("expert", "virtual_target"):
            mine = [e for e in episodes if e["controller"] == name and e["human"] == human]
            rates = [100 * sum(float(e[k]) for e in mine) / len(mine) for k in ("success", "reached_goal")]
            cells.append(f"{rates[0]:.1f} / {rates[1]:.1f}")
        assert rows[label] == cells, label
    flat = " ".join(text.split())
    paired = stored["paired_with_expert"]["h2_from_bcset"]
    assert f"(only it / only the expert {paired['success']['only_it']} / {paired['success']['only_expert']})" in flat
    assert f"({paired['reached_goal']['only_it']} / {paired['reached_goal']['only_expert']})" in flat
    for key in ("success", "reached_goal"):
        ratio = stored["summary"]["h2_from_bcset"][key] / stored["summary"]["expert"][key]
        assert f"{ratio:.2f}×" in flat, key


def test_the_shipped_robot_is_the_run_the_results_name():
    from training import load_pretrained

    robot = load_pretrained("robot", env_id="hrc_env/PayloadCarry-v1")
    # the uniform soup of six continuations of soup4 (the section on final approaches beside learned_v3); the
    # rest of the metadata is its first member's
    text = " ".join((RL / "README.md").read_text().split())
    assert "`soup_v3a6` (`v3a_s1`–`v3a_s6`)" in text
    assert '`soup_v3a6`, the validation\'s pick, ships as `training.load_pretrained("robot")`' in text
    assert robot.meta["trained_by"] == "training.soup"
    members = {m["path"].removesuffix(".pt"): m["weight"] for m in robot.meta["soup"]}
    assert members == {f"v3a_s{k}": pytest.approx(1 / 6) for k in range(1, 7)}
    assert next(iter(members)) == "v3a_s1"
    log = _eval_rows(RL / "soup" / "approach_v3" / "v3a_s1.csv")
    assert robot.meta["rl"]["update"] * robot.meta["rl"]["num_envs"] * robot.meta["rl"]["rollout_steps"] == int(
        log[-1]["steps"]
    )
    assert robot.meta["rl_env"]["humans"] == [["virtual_target", 0.5], ["learned_v3", 0.5]]
    assert robot.meta["rl_env"]["approach_share"] == 0.25 and robot.meta["rl"]["seed"] == 1
    assert robot.meta["rl_env"]["success_bonus"] == 300.0 and robot.meta["rl"]["init_log_std"] == -4.0
    safe = load_pretrained("robot-safe", env_id="hrc_env/PayloadCarry-v1")
    assert safe.meta["rl"]["steps"] == int(_eval_rows(RL / "bc_ppo" / "seed0.csv")[-1]["steps"])


def test_the_fidelity_page_is_its_stored_rows():
    from training.human import fidelity_markdown

    stored = json.loads((ROOT / "results" / "human" / "fidelity.json").read_text())
    text = (ROOT / "results" / "human" / "fidelity.md").read_text()
    assert f"`{stored['command']}`" in text and fidelity_markdown(stored["rows"]) in text
    humans = {row["human"] for row in stored["rows"]}
    assert humans == {"game", "learned", "learned_v2", "learned_v3"}  # the shipped humans and the game human


def test_the_label_tables_are_their_files():
    import csv

    text = (RL / "README.md").read_text()
    stored = json.loads((RL / "labels" / "outcomes.json").read_text())
    outcomes = (RL / "labels" / "outcomes.md").read_text()
    from training.labels import outcomes_markdown

    assert outcomes.endswith(outcomes_markdown(stored["rows"])) and outcomes_markdown(stored["rows"]) in text
    runs = _table(text, "| run | starts from | labels | steps |")
    assert set(runs) == {"h2_labels_x3", "h2_labels_x8", "bc_labels_ppo", "bc_big_labels_ppo"}
    for name, cells in runs.items():
        log = _eval_rows(RL / "labels" / f"{name}.csv")
        assert cells[2] == f"{int(log[-1]['steps']) / 1e6:.2f} M", name
        assert cells[3] == f"{float(log[0]['eval_goal_reached']):.3f} → {float(log[-1]['eval_goal_reached']):.3f}"
        assert cells[4] == f"{float(log[0]['eval_safe']):.3f} → {float(log[-1]['eval_safe']):.3f}", name
    evaluation = json.loads((RL / "labels" / "evaluation.json").read_text())
    partner = json.loads((RL / "partner" / "evaluation.json").read_text())
    assert (evaluation["seeds"], evaluation["distribution"]) == (partner["seeds"], partner["distribution"])
    with (RL / "labels" / "episodes.csv").open() as handle:
        episodes = list(csv.DictReader(handle))
    rows = _table(text[text.index("## Expert labels") :], "| controller | success [%] | goal [%] | mean distance")
    names = {"GNE expert": "expert", "bc_labels_ppo": "bc_labels_ppo", "bc_big_labels_ppo": "bc_big_labels_ppo"}
    assert set(rows) == set(names)
    for label, name in names.items():
        s = evaluation["summary"][name]
        cells = [f"{100 * s['success']:.1f}", f"{100 * s['reached_goal']:.1f}", f"{s['mean_distance_error']:.4f}"]
        for human in ("expert", "virtual_target"):
            mine = [e for e in episodes if e["controller"] == name and e["human"] == human]
            rates = [100 * sum(float(e[k]) for e in mine) / len(mine) for k in ("success", "reached_goal")]
            cells.append(f"{rates[0]:.1f} / {rates[1]:.1f}")
        assert rows[label] == cells, label
    flat = " ".join(text.split())
    big = evaluation["summary"]["bc_big_labels_ppo"]
    ratios = [big[k] / evaluation["summary"]["expert"][k] for k in ("success", "reached_goal")]
    assert f"({ratios[0]:.2f}× the expert's success and {ratios[1]:.2f}× its goal" in flat
    bc = stored["rows"]["bc_labels"]
    assert f"{bc['action_error']:.3f} of the expert's" in flat and f"collides in {100 * bc['collided']:.0f} %" in flat


def test_the_margin_label_table_is_its_evaluation():
    import csv

    from experts.experiment.stats import mcnemar_exact

    text = (RL / "README.md").read_text()
    evaluation = json.loads((RL / "labels" / "margin.json").read_text())
    partner = json.loads((RL / "partner" / "evaluation.json").read_text())
    assert (evaluation["seeds"], evaluation["distribution"]) == (partner["seeds"], partner["distribution"])
    with (RL / "labels" / "margin_episodes.csv").open() as handle:
        episodes = list(csv.DictReader(handle))
    success = {}
    for e in episodes:
        success.setdefault(e["controller"], {})[int(e["seed"])] = float(e["success"]) > 0.5
    seeds = sorted(success["h2_from_bcset"])
    rows = _table(text[text.index("### Labels from an expert with an obstacle margin") :], "| controller | margin [m]")
    names = {"GNE expert": "expert", "h2_from_bcset": "h2_from_bcset", "m05_r3": "m05_r3", "m10_r3": "m10_r3",
             "m10_r3_s1": "m10_r3_s1", "m10_r3_s2": "m10_r3_s2", "m10_r3_s3": "m10_r3_s3"}  # fmt: skip
    assert set(rows) == set(names)
    for label, name in names.items():
        s = evaluation["summary"][name]
        cells = [f"{100 * s['success']:.1f}", f"{100 * s['reached_goal']:.1f}"]
        for human in ("expert", "virtual_target"):
            mine = [e for e in episodes if e["controller"] == name and e["human"] == human]
            rates = [100 * sum(float(e[k]) for e in mine) / len(mine) for k in ("success", "reached_goal")]
            cells.append(f"{rates[0]:.1f} / {rates[1]:.1f}")
        if name not in ("expert", "h2_from_bcset"):
            test = mcnemar_exact([success[name][k] for k in seeds], [success["h2_from_bcset"][k] for k in seeds])
            cells.append(f"{test.only_first} / {test.only_second} (p = {test.p_value:.3f})")
        else:
            cells.append("–")
        assert rows[label][2:] == cells, label
    summary, flat = evaluation["summary"], " ".join(text.split())
    ratio = summary["m10_r3"]["success"] / summary["expert"]["success"]
    assert f"{ratio:.2f}× the expert's success" in flat
    runs = [summary[name] for name in ("m10_r3", "m10_r3_s1", "m10_r3_s2", "m10_r3_s3")]
    means = [sum(run[key] for run in runs) / len(runs) for key in ("success", "reached_goal")]
    expert = [summary["expert"][key] for key in ("success", "reached_goal")]
    assert f"reaches {100 * means[0]:.1f} % / {100 * means[1]:.1f} %, {means[0] / expert[0]:.2f}× the expert's" in flat
    assert f"and {means[1] / expert[1]:.2f}× its goal rate" in flat


def test_the_annealed_scratch_run_is_its_log():
    log = _eval_rows(RL / "levers" / "scratch_anneal.csv")
    flat = " ".join((RL / "README.md").read_text().split())
    assert f"{int(log[-1]['steps']) / 1e6:.0f} M steps" in flat and float(log[-1]["log_std"]) == -4.0
    goal, safe = float(log[-1]["eval_goal_reached"]), float(log[-1]["eval_safe"])
    assert f"end at goal {goal:.3f} and safe {safe:.3f}" in flat


def test_the_seeds_of_the_shipped_recipe_are_their_evaluation():
    stored = json.loads((RL / "partner" / "seeds.json").read_text())
    partner = json.loads((RL / "partner" / "evaluation.json").read_text())
    summary = stored["summary"]
    timing = ("time_per_action", "time_per_action_max")  # wall times: the machine's, not the episodes'
    again, before = summary["h2_s0"], partner["summary"]["h2_from_bcset"]
    assert {k: v for k, v in again.items() if k not in timing} == {k: v for k, v in before.items() if k not in timing}
    flat = " ".join((RL / "README.md").read_text().split())
    for seed in (1, 2):
        s = summary[f"h2_s{seed}"]
        assert f"{100 * s['success']:.1f} % / {100 * s['reached_goal']:.1f} %" in flat
        assert len(_eval_rows(RL / "partner" / f"h2_s{seed}.csv")) > 0
    means = [sum(summary[f"h2_s{k}"][key] for k in range(3)) / 3 for key in ("success", "reached_goal")]
    expert = summary["expert"]
    assert f"{100 * means[0]:.1f} % / {100 * means[1]:.1f} %, {means[0] / expert['success']:.2f}×" in flat
    assert f"{means[1] / expert['reached_goal']:.2f}× its goal rate" in flat


def test_the_game_partner_tables_are_their_logs_and_evaluation():
    import csv
    import statistics

    from experts.experiment.stats import mcnemar_exact

    text = (RL / "README.md").read_text()
    section = text[text.index("## The game human as the training partner") :]
    runs = _table(section, "| run | partners")
    assert set(runs) == set(GAME_RUNS)
    speeds = {}
    for name, cells in runs.items():
        with (RL / "game" / f"{name}.csv").open() as handle:
            log = list(csv.DictReader(handle))
        evaluated = [row for row in log if row["eval_goal_reached"] not in ("", "nan")]
        speeds[name] = statistics.median(float(row["fps"]) for row in log)
        assert cells[0] == GAME_RUNS[name], name
        assert cells[1] == f"{int(log[-1]['steps']) / 1e6:.2f} M" and cells[2] == f"{speeds[name]:,.0f}", name
        for cell, key in zip(cells[3:], ("eval_goal_reached", "eval_safe"), strict=True):
            assert cell == f"{float(evaluated[0][key]):.3f} → {float(evaluated[-1][key]):.3f}", name
    stored = json.loads((RL / "game" / "evaluation.json").read_text())
    partner = json.loads((RL / "partner" / "evaluation.json").read_text())
    assert (stored["seeds"], stored["distribution"]) == (partner["seeds"], partner["distribution"])
    with (RL / "game" / "episodes.csv").open() as handle:
        episodes = list(csv.DictReader(handle))
    with (RL / "partner" / "episodes.csv").open() as handle:
        h2 = [e for e in csv.DictReader(handle) if e["controller"] == "h2_from_bcset"]
    reference = {key: {int(e["seed"]): float(e[key]) > 0.5 for e in h2} for key in ("success", "reached_goal")}
    rows = _table(section, "| controller | success [%]")
    labels = {"GNE expert": "expert", "h2_from_bcset (the start)": "h2_from_bcset", **{n: n for n in GAME_RUNS}}
    assert set(rows) == set(labels)
    for label, name in labels.items():
        mine = h2 if name == "h2_from_bcset" else [e for e in episodes if e["controller"] == name]
        summary = (partner if name == "h2_from_bcset" else stored)["summary"][name]
        cells = [f"{100 * summary['success']:.1f}", f"{100 * summary['reached_goal']:.1f}"]
        for human in ("expert", "virtual_target"):
            half = [e for e in mine if e["human"] == human]
            cells.append(" / ".join(f"{100 * sum(float(e[k]) for e in half) / len(half):.1f}"
                                    for k in ("success", "reached_goal")))  # fmt: skip
        if name in GAME_RUNS:
            by_seed = {int(e["seed"]): e for e in mine}
            for key, ref in reference.items():
                seeds = sorted(ref)
                test = mcnemar_exact([float(by_seed[k][key]) > 0.5 for k in seeds], [ref[k] for k in seeds])
                p = f"{test.p_value:.3f}" if test.p_value >= 1e-3 else f"{test.p_value:.1e}"
                cells.append(f"{test.only_first} / {test.only_second} (p = {p})")
        else:
            cells += ["–", "–"]
        assert rows[label] == cells, label
    flat = " ".join(section.split())
    ratios = sorted(speeds["ctrl25"] / speeds[name] for name in GAME_RUNS if name != "ctrl25")
    assert f"{ratios[0]:.0f}–{ratios[-1]:.0f} times slower" in flat

    def span(values):
        return f"{min(values):.1f}–{max(values):.1f}"

    overall = [[float(rows[n][k]) for n in GAME_RUNS] for k in (0, 1)]
    game_half = [[float(rows[n][2].split(" / ")[k]) for n in GAME_RUNS] for k in (0, 1)]
    assert f"at {span(overall[0])} % success and {span(overall[1])} % goal" in flat
    assert f"game human at {span(game_half[0])} % and {span(game_half[1])} %" in flat
    start = 100 * partner["summary"]["h2_from_bcset"]["reached_goal"]
    assert f"lose {span([start - g for g in overall[1]])} points of goal rate" in flat


GAME_RUNS = {
    "game25": "game 0.25, learned_v2 0.25, virtual_target 0.5",
    "game50": "game 0.5, virtual_target 0.5",
    "ctrl25": "learned_v2 0.5, virtual_target 0.5",
}
"""The runs of the game-partner section and their ``--humans`` mixes."""


def test_the_outcome_section_is_its_stored_rows():
    import csv

    from training.outcomes import outcome, outcome_markdown

    text = (RL / "README.md").read_text()
    with (RL / "outcomes" / "episodes.csv").open() as handle:
        episodes = list(csv.DictReader(handle))
    stored = json.loads((RL / "outcomes" / "evaluation.json").read_text())
    assert stored["seeds"] == [1_000_000, 1_000_600]
    rows = {name: [e for e in episodes if e["controller"] == name] for name in ("expert", "h2_from_bcset")}
    assert all(len(r) == 600 for r in rows.values())
    assert outcome_markdown(rows) in text
    for name, mine in rows.items():  # the rows are the evaluation's: its rates and its outcome counts
        s = stored["summary"][name]
        assert sum(float(e["reached_goal"]) for e in mine) == round(600 * s["reached_goal"])
        assert sum(float(e["success"]) for e in mine) == round(600 * s["success"])
        for human, counts in stored["outcomes"][name].items():
            assert sum(outcome(e) == "goal" for e in mine if e["human"] == human) == counts["goal"]
        assert f"{100 * s['success']:.1f} % / {100 * s['reached_goal']:.1f} %" in " ".join(text.split())
    seeds = {(e["controller"], e["seed"]): e for e in episodes}
    after = [outcome(seeds[("h2_from_bcset", e["seed"])]) for e in rows["expert"]
             if e["human"] == "expert" and outcome(e) == "goal"]  # fmt: skip
    flat = " ".join(text.split())
    assert (f"Of the {len(after)} episodes the expert finishes there, `h2_from_bcset` finishes {after.count('goal')} "
            f"and collides in {after.count('collision')}.") in flat  # fmt: skip
    near, far = after.count("stalled short") + after.count("arriving"), after.count("stuck") + after.count("slow")
    assert f"within 0.5 m of the goal in {near} ({after.count('stalled short')} of them at rest" in flat
    assert f"farther away in {far}, and drops the payload in {after.count('drop')}." in flat
    goals = {name: sum(outcome(e) == "goal" for e in mine) for name, mine in rows.items()}
    bound = goals["h2_from_bcset"] + near
    assert (f"Were those {near} near-goal episodes finished too, the network would reach the goal in {bound} of "
            f"the 600 episodes, {100 * bound / 600:.1f} %, {bound / goals['expert']:.2f}× the expert's "
            f"{100 * goals['expert'] / 600:.1f} %") in flat  # fmt: skip
    stuck = [e for e in rows["expert"] if outcome(e) == "stuck"]
    assert f"({sum(e['n_obstacles'] == '3' for e in stuck)} of its {len(stuck)} such episodes)" in flat


def test_the_mixed_demonstration_loss_run_is_its_log():
    log = _eval_rows(RL / "levers" / "h2_mixed.csv")
    first, last = log[0], log[-1]
    text = " ".join((RL / "README.md").read_text().split())
    assert f"{int(last['steps']) / 1e6:.2f} M steps of its recipe with that loss" in text
    goal = f"goal {float(first['eval_goal_reached']):.3f} → {float(last['eval_goal_reached']):.3f}"
    safe = f"safe {float(first['eval_safe']):.3f} → {float(last['eval_safe']):.3f}"
    assert f"{goal}, {safe}" in text
    assert float(last["eval_safe"]) < float(first["eval_safe"])  # the finding the page states


def test_the_partner_aware_critic_table_is_its_logs():
    rows = _table((RL / "README.md").read_text(), "| run | critic reads | steps |")
    assert set(rows) == {"critic_partner", "critic_control"}
    ends = {}
    for name, cells in rows.items():
        first, last = _lever_row(name, cells)
        assert float(last["eval_goal_reached"]) < float(first["eval_goal_reached"]), name  # "both end below"
        ends[name] = float(last["eval_goal_reached"])
    text = " ".join((RL / "README.md").read_text().split())
    gap = ends["critic_partner"] - ends["critic_control"]
    assert f"ends {gap:.3f} above its control" in text and 0 < gap < 0.029  # "less than one standard error"


def test_the_deployment_margin_table_is_its_evaluation():
    import csv

    from training.outcomes import outcome

    stored = json.loads((RL / "outcomes" / "margin.json").read_text())
    assert stored["seeds"] == [1_000_000, 1_000_600]
    with (RL / "outcomes" / "margin_episodes.csv").open() as handle:
        episodes = list(csv.DictReader(handle))
    with (RL / "outcomes" / "episodes.csv").open() as handle:
        plain = {e["seed"]: e for e in csv.DictReader(handle) if e["controller"] == "h2_from_bcset"}
    rows = _table((RL / "README.md").read_text(), "| margin [m] | success [%] | goal [%] | game human")
    assert set(rows) == {"0.03", "0.06"}
    for margin, cells in rows.items():
        name = f"h2_m{margin}"
        mine = [e for e in episodes if e["controller"] == name]
        s = stored["summary"][name]
        assert len(mine) == 600 and cells[:2] == [f"{100 * s['success']:.1f}", f"{100 * s['reached_goal']:.1f}"]
        game = [e for e in mine if e["human"] == "expert"]
        assert cells[2] == (f"{sum(outcome(e) == 'goal' for e in game)} / "
                            f"{sum(outcome(e) == 'collision' for e in game)}")  # fmt: skip
        only = sum(float(e["success"]) > float(plain[e["seed"]]["success"]) for e in mine)
        without = sum(float(e["success"]) < float(plain[e["seed"]]["success"]) for e in mine)
        assert cells[3] == f"{only} / {without}", margin
    expert = stored["summary"]["expert"]
    best = max(stored["summary"][f"h2_m{m}"]["success"] for m in rows) / expert["success"]
    goal = max(stored["summary"][f"h2_m{m}"]["reached_goal"] for m in rows) / expert["reached_goal"]
    flat = " ".join((RL / "README.md").read_text().split())
    assert f"{best:.2f}× the expert's success at best, and at most {goal:.2f}× its goal rate" in flat


def _split(episodes: list[dict[str, str]], name: str) -> list[str]:
    """``success / goal [%]`` cells of controller ``name`` beside the game human, then the virtual-target one."""
    cells = []
    for human in ("expert", "virtual_target"):
        mine = [e for e in episodes if e["controller"] == name and e["human"] == human]
        rates = [100 * sum(float(e[k]) for e in mine) / len(mine) for k in ("success", "reached_goal")]
        cells.append(f"{rates[0]:.1f} / {rates[1]:.1f}")
    return cells


def _versus(episodes: list[dict[str, str]], name: str, base: str, key: str) -> tuple[int, int, float]:
    """Episodes where ``name`` alone, and ``base`` alone, has ``key``; the exact McNemar p."""
    import numpy as np

    from experts.experiment.stats import mcnemar_exact

    mine = {e["seed"]: float(e[key]) for e in episodes if e["controller"] == name}
    theirs = {e["seed"]: float(e[key]) for e in episodes if e["controller"] == base}
    seeds = sorted(mine)
    assert seeds == sorted(theirs) and len(seeds) == 600
    test = mcnemar_exact(*(np.array([d[s] > 0.5 for s in seeds]) for d in (mine, theirs)))
    return test.only_first, test.only_second, test.p_value


def test_the_soup_tables_are_their_evaluations():
    import csv

    text = (RL / "README.md").read_text()
    flat = " ".join(text.split())
    soup = RL / "soup"
    validation = {**json.loads((soup / "validation.json").read_text())["summary"],
                  **json.loads((soup / "validation_more.json").read_text())["summary"]}  # fmt: skip
    with (soup / "validation_episodes.csv").open() as handle:
        episodes = list(csv.DictReader(handle))
    rows = _table(text, "| virtual-target human: success / goal [%] | min ratio |")
    names = {"GNE expert": "expert", "h2_from_bcset": "h2", "soup4": "soup4", "soup3c": "soup3c", "ext2": "ext2"}
    assert set(rows) == set(names)
    expert = validation["expert"]
    ratios = {}
    for label, name in names.items():
        s = validation[name]
        ratio = min(s["success"] / expert["success"], s["reached_goal"] / expert["reached_goal"])
        ratios[name] = ratio
        cells = [f"{100 * s['success']:.1f}", f"{100 * s['reached_goal']:.1f}", *_split(episodes, name)]
        assert rows[label] == [*cells, "–" if name == "expert" else f"{ratio:.3f}"], label
    assert max((r, n) for n, r in ratios.items() if n != "expert")[1] == "soup4"  # the validation's pick
    only, only_h2, p = _versus(episodes, "soup4", "h2", "reached_goal")
    assert f"reaches the goal in {only} episodes that `h2_from_bcset` does not and misses it in {only_h2}" in flat
    assert f"(p = {p:.3f}, exact McNemar test)" in flat
    stored = json.loads((soup / "evaluation.json").read_text())
    assert stored["seeds"] == [1_000_000, 1_000_600]
    with (soup / "episodes.csv").open() as handle:
        held = list(csv.DictReader(handle))
    rows = _table(text, "| controller | success [%] | goal [%] | mean distance error [m] | game human: success / goal "
                        "[%] | virtual-target human: success / goal [%] | vs `h2_from_bcset`")  # fmt: skip
    assert set(rows) == {"GNE expert", "h2_from_bcset", "soup4", "soup3c"}
    for label, cells in rows.items():
        name = "expert" if label == "GNE expert" else label
        s = stored["summary"][name]
        head = [f"{100 * s['success']:.1f}", f"{100 * s['reached_goal']:.1f}", f"{s['mean_distance_error']:.4f}"]
        tail = ["–", "–"]
        if name in ("soup4", "soup3c"):
            tail = ["{} / {} (p = {:.3f})".format(*_versus(held, name, "h2_from_bcset", k))
                    for k in ("success", "reached_goal")]  # fmt: skip
        assert cells == [*head, *_split(held, name), *tail], label
    summary = stored["summary"]
    for name, words in (("soup4", "reaches {:.2f}× the expert's success and {:.2f}× its goal rate"),
                        ("h2_from_bcset", "against {:.2f}× and {:.2f}× for `h2_from_bcset`")):  # fmt: skip
        s = summary[name]
        assert words.format(s["success"] / summary["expert"]["success"],
                            s["reached_goal"] / summary["expert"]["reached_goal"]) in flat, name  # fmt: skip
    members = _table(text, "| member | what it is | log |")
    assert set(members) == {"h2_from_bcset", "anneal7", "critic_control", "critic_partner"}
    anneal = _eval_rows(soup / "anneal7.csv")
    assert int(anneal[-1]["steps"]) == 9_994_240 and round(float(anneal[-1]["log_std"])) == -7


def test_the_continued_soup_table_is_its_evaluation():
    import csv

    text = (RL / "README.md").read_text()
    folder = RL / "soup" / "continued"
    stored = json.loads((folder / "validation.json").read_text())
    assert stored["seeds"] == [7_000_000, 7_000_600]
    with (folder / "validation_episodes.csv").open() as handle:
        episodes = list(csv.DictReader(handle))
    header = "| virtual-target human: success / goal [%] | stalled short, game human | min ratio |"
    rows = _table(text, "| controller | success [%] | goal [%] | game human: success / goal [%] " + header)
    summary, outcomes = stored["summary"], stored["outcomes"]
    expert = summary["expert"]
    assert set(rows) == {"GNE expert", "soup4", "c1", "c2", "c3", "a5", "s_c3", "s_c4", "s_all5"}
    ratios = {}
    for label, cells in rows.items():
        name = "expert" if label == "GNE expert" else label
        s = summary[name]
        ratios[name] = min(s["success"] / expert["success"], s["reached_goal"] / expert["reached_goal"])
        stalled = str(outcomes[name]["expert"]["stalled short"])
        ratio = "–" if name == "expert" else f"{ratios[name]:.3f}"
        head = [f"{100 * s['success']:.1f}", f"{100 * s['reached_goal']:.1f}"]
        assert cells == [*head, *_split(episodes, name), stalled, ratio], label
    assert max((r, n) for n, r in ratios.items() if n != "expert")[1] == "soup4"  # the shipped network stays
    for run, steps in (("c1", 5_996_544), ("c2", 5_996_544), ("c3", 5_996_544), ("a5", 9_994_240)):
        assert int(_eval_rows(folder / f"{run}.csv")[-1]["steps"]) == steps, run
    assert round(float(_eval_rows(folder / "a5.csv")[-1]["log_std"])) == -7  # the annealed one


def test_the_final_approach_table_is_its_evaluation_and_the_controls():
    import csv

    text = (RL / "README.md").read_text()
    sources = {}
    approach = RL / "approach"
    for folder, stem in ((RL / "soup" / "continued", "validation"), (approach, "validation"),
                         (approach, "validation_share10")):  # fmt: skip
        stored = json.loads((folder / f"{stem}.json").read_text())
        assert stored["seeds"] == [7_000_000, 7_000_600]
        with (folder / f"{stem}_episodes.csv").open() as handle:
            episodes = list(csv.DictReader(handle))
        for name in stored["summary"]:
            sources.setdefault(name, (stored, episodes))  # the expert from the first: the same episodes
    header = "| final approaches | success [%] | goal [%] | game human: success / goal [%] | virtual-target"
    rows = _table(text, "| controller " + header)
    assert set(rows) == {"GNE expert", "soup4", "c1", "c2", "c3", "a25_s1", "a25_s2", "a25_s3", "a25_s4", "n3", "n4",
                         "n5", "a10_s1", "a10_s2", "m3"}  # fmt: skip
    expert = sources["expert"][0]["summary"]["expert"]
    ratios = {}
    for label, cells in rows.items():
        name = "expert" if label == "GNE expert" else label
        stored, episodes = sources[name]
        s = stored["summary"][name]
        ratios[name] = min(s["success"] / expert["success"], s["reached_goal"] / expert["reached_goal"])
        share = {"expert": "–", "soup4": "–", "c1": "0", "c2": "0", "c3": "0", "a10_s1": "0.1", "a10_s2": "0.1",
                 "m3": "0.1"}.get(name, "0.25")  # fmt: skip
        assert cells == [share, f"{100 * s['success']:.1f}", f"{100 * s['reached_goal']:.1f}",
                         *_split(episodes, name), str(stored["outcomes"][name]["expert"]["stalled short"]),
                         "–" if name == "expert" else f"{ratios[name]:.3f}"], label  # fmt: skip
    assert max((r, n) for n, r in ratios.items() if n != "expert")[1] == "n4"  # the validation's pick
    for run in ("a25_s1", "a25_s2", "a25_s3", "a25_s4", "a10_s1", "a10_s2"):
        assert int(_eval_rows(RL / "approach" / f"{run}.csv")[-1]["steps"]) == 5_996_544, run
    start = sources["soup4"][0]["summary"]["soup4"]
    above = {n for n in ratios if all(sources[n][0]["summary"][n][k] > start[k] for k in ("success", "reached_goal"))}
    assert above == {"expert", "m3"}  # m3: the one candidate above soup4 on both


def test_the_final_approach_held_out_table_is_its_evaluation():
    import csv

    text = (RL / "README.md").read_text()
    flat = " ".join(text.split())
    runs = {}
    for stem in ("", "_m3"):
        stored = json.loads((RL / "approach" / f"evaluation{stem}.json").read_text())
        assert stored["seeds"] == [1_000_000, 1_000_600]
        with (RL / "approach" / f"episodes{stem}.csv").open() as handle:
            runs[stem] = (stored, list(csv.DictReader(handle)))
    rows = _table(text, "| controller | success [%] | goal [%] | mean distance error [m] | game human: success / goal "
                        "[%] | virtual-target human: success / goal [%] | stalled short | min ratio |")  # fmt: skip
    assert set(rows) == {"GNE expert", "soup4", "n4", "m3"}
    for key in ("success", "reached_goal", "mean_distance_error"):  # soup4's episodes are the same in both runs
        assert runs[""][0]["summary"]["soup4"][key] == runs["_m3"][0]["summary"]["soup4"][key], key
    for label, cells in rows.items():
        name = "expert" if label == "GNE expert" else label
        stored, episodes = runs["_m3" if name == "m3" else ""]
        summary, expert = stored["summary"], stored["summary"]["expert"]
        s = summary[name]
        ratio = min(s["success"] / expert["success"], s["reached_goal"] / expert["reached_goal"])
        head = [f"{100 * s['success']:.1f}", f"{100 * s['reached_goal']:.1f}", f"{s['mean_distance_error']:.4f}"]
        assert cells == [*head, *_split(episodes, name), str(stored["outcomes"][name]["expert"]["stalled short"]),
                         "–" if name == "expert" else f"{ratio:.3f}"], label  # fmt: skip
    episodes = runs[""][1]
    goal, success = (_versus(episodes, "n4", "soup4", key) for key in ("reached_goal", "success"))
    assert (f"reaches the goal in {goal[0]} episodes that `soup4` does not and misses it in {goal[1]} that it reaches "
            f"(p = {goal[2]:.3f}, exact McNemar test), but it succeeds in {success[0]} that `soup4` does not and fails "
            f"in {success[1]} that it passes (p = {success[2]:.3f})") in flat  # fmt: skip
    goal, success = (_versus(runs["_m3"][1], "m3", "soup4", key) for key in ("reached_goal", "success"))
    assert (f"reaches the goal in {goal[0]} / {goal[1]} episodes (p = {goal[2]:.3f}) and succeeds in "
            f"{success[0]} / {success[1]} (p = {success[2]:.3f})") in flat  # fmt: skip


def _rows(text: str, header: str) -> list[list[str]]:
    """Every row of the markdown table whose header line starts with ``header`` (first cell included)."""
    block = text[text.index(header) :]
    rows = []
    for line in block.splitlines()[2:]:
        if not line.startswith("|"):
            break
        rows.append([c.strip() for c in line.strip("|").split("|")])
    return rows


def _first_above(path: Path, column: str, level: float) -> str:
    """The steps [M] of the first evaluation of a log with ``column ≥ level`` ("never" if none)."""
    steps = [int(r["steps"]) for r in _eval_rows(path) if float(r[column]) >= level]
    return f"{steps[0] / 1e6:.2f} M" if steps else "never"


def test_the_scratch_final_approach_table_is_its_evaluation():
    import csv

    stored = json.loads((RL / "scratch" / "evaluation.json").read_text())
    assert stored["seeds"] == [1_000_000, 1_000_600]
    summary, outcomes = stored["summary"], stored["outcomes"]
    text = (RL / "README.md").read_text()
    rows = _rows(text, "| method | seed | success [%] | goal [%] | game human: goal / collision / drop |")
    assert [(r[0], r[1]) for r in rows] == [(m, str(k)) for m in ("ppo_long", "ppo_approach") for k in range(3)]
    for method, seed, success, goal, game, virtual in rows:
        name = f"{method}_s{seed}"
        assert float(success) == round(100 * summary[name]["success"], 1), name
        assert float(goal) == round(100 * summary[name]["reached_goal"], 1), name
        for cell, human in ((game, "expert"), (virtual, "virtual_target")):
            o = outcomes[name][human]
            assert cell == f"{o['goal']} / {o['collision']} / {o['drop']}", name
    flat = " ".join(text.split())

    def stats(method: str, key: str) -> tuple[float, float, float]:
        values = [100 * summary[f"{method}_s{k}"][key] for k in range(3)]
        return sum(values) / 3, min(values), max(values)

    (g0, lo0, hi0), (g1, lo1, hi1) = stats("ppo_long", "reached_goal"), stats("ppo_approach", "reached_goal")
    assert f"from {g0:.1f} % ({lo0:.1f}–{hi0:.1f} % over the seeds) to {g1:.1f} % ({lo1:.1f}–{hi1:.1f} %)" in flat
    s0, s1 = stats("ppo_long", "success")[0], stats("ppo_approach", "success")[0]
    assert f"(success {s1:.1f} % against {s0:.1f} %)" in flat
    first = {m: [_first_above(RL / m / f"seed{k}.csv", "eval_goal_reached", 0.05) for k in range(3)]
             for m in ("ppo_long", "ppo_approach")}  # fmt: skip
    a, c = first["ppo_approach"], first["ppo_long"]
    assert a[2] == c[1] == c[2] == "never"
    assert f"first reached 5 % after {a[0]} steps for seed 0 and {a[1]} for seed 1, and never for seed 2" in flat
    assert f"(the controls: {c[0]} for seed 0, never for seeds 1 and 2)" in flat
    # the controls' first obstacle-free stretch of the curriculum, 1–2 M steps
    goal, safe = [], []
    for k in range(3):
        with (RL / "ppo_long" / f"seed{k}.csv").open() as handle:
            stage = [r for r in csv.DictReader(handle) if 1_000_000 <= int(r["steps"]) <= 2_000_000]
        goal.append(sum(float(r["episode_goal_reached"]) for r in stage) / len(stage))
        safe.append(sum(float(r["episode_safe"]) for r in stage) / len(stage))
    assert f"safe in {100 * min(safe):.0f}–{100 * max(safe):.0f} % of their training episodes" in flat
    assert f"reach the goal in only {100 * min(goal):.1f}–{100 * max(goal):.1f} %" in flat


def test_the_reverse_curriculum_table_is_its_log():
    import csv

    text = (RL / "README.md").read_text()
    rows = _table(text, "| run | curriculum | steps | goal start → end |")
    assert set(rows) == {"reverse"}
    cells = rows["reverse"]
    _lever_row("reverse", cells)
    with (RL / "levers" / "reverse.csv").open() as handle:
        log = list(csv.DictReader(handle))

    def at(steps: float) -> dict[str, str]:
        return min(log, key=lambda r: abs(int(r["steps"]) - steps))

    marks = (1.5e6, 4.5e6, 7.0e6)
    assert cells[4] == " / ".join(f"{float(at(t)['episode_goal_reached']):.2f}" for t in marks)
    assert cells[5] == " / ".join(f"{float(at(t)['episode_dropped']):.2f}" for t in marks)
    flat = " ".join(text.split())
    lengths = [float(at(t)["episode_steps"]) for t in (1.5e6, 7.0e6)]
    assert f"last {lengths[0]:.1f} steps on average at 1.5 M steps and {lengths[1]:.1f} at 7.0 M" in flat
    assert int(log[-1]["steps"]) < 7_200_000  # stopped at 7 M of its 12 M steps


def test_the_longer_scratch_runs_are_their_evaluation():
    stored = json.loads((RL / "scratch" / "evaluation_20m.json").read_text())
    earlier = json.loads((RL / "scratch" / "evaluation.json").read_text())
    assert stored["seeds"] == earlier["seeds"] == [1_000_000, 1_000_600]
    assert stored["summary"]["expert"]["reached_goal"] == earlier["summary"]["expert"]["reached_goal"]
    text = (RL / "README.md").read_text()
    section = text[text.index("Longer runs let the later seeds take off too.") :]
    rows = _rows(section, "| method | seed | success [%] | goal [%] | game human: goal / collision / drop |")
    assert [r[1] for r in rows] == ["0", "1", "2"]
    goals, successes, late = [], [], []
    for method, seed, success, goal, game, virtual in rows:
        assert method == "ppo_approach, 20 M steps"
        s, o = stored["summary"][f"ppo_approach20_s{seed}"], stored["outcomes"][f"ppo_approach20_s{seed}"]
        assert (float(success), float(goal)) == (round(100 * s["success"], 1), round(100 * s["reached_goal"], 1))
        for cell, human in ((game, "expert"), (virtual, "virtual_target")):
            assert cell == f"{o[human]['goal']} / {o[human]['collision']} / {o[human]['drop']}"
        goals.append(goal)
        successes.append(success)
        log = _eval_rows(RL / "scratch" / f"approach20_s{seed}.csv")
        assert int(log[-1]["steps"]) > 19_900_000 and float(log[-1]["log_std"]) == -3.0
        late.extend(float(r["eval_goal_reached"]) for r in log if int(r["steps"]) >= 15_000_000)
    before = [f"{100 * earlier['summary'][f'ppo_approach_s{k}']['reached_goal']:.1f}" for k in (0, 1, 2)]
    flat = " ".join(section.split())
    assert (f"goal in {goals[0]} %, {goals[1]} % and {goals[2]} % of the episodes, against {before[0]} %, "
            f"{before[1]} % and {before[2]} % after 12 M steps") in flat  # fmt: skip
    assert f"({successes[0]} %, {successes[1]} % and {successes[2]} % success)" in flat
    assert f"from 15 M steps on reach the goal in {100 * min(late):.0f}–{100 * max(late):.0f} % of their" in flat
    readme = " ".join((ROOT / "README.md").read_text().split())
    assert f"to 20 M steps, all three seeds reach it in {min(goals, key=float)}–{max(goals, key=float)} %" in readme


def test_the_current_code_section_is_its_evaluation():
    """The shipped networks on the current code: the summary, the ratios and the table by obstacle count."""
    import csv

    text = (RL / "README.md").read_text()
    flat = " ".join(text.split())
    stored = json.loads((RL / "current" / "summary.json").read_text())
    assert stored["seeds"] == [1_000_000, 1_000_600] and stored["distribution"]["obstacles"] == [0, 3]
    rows = _table(text, "| on the current code | success [%] | goal [%] | mean distance error [m] |")
    names = {"GNE expert": "expert", 'robot` (`load_pretrained("robot")`, the soup)': "robot",
             "robot-safe` (`bc_ppo_s0`)": "robot_safe"}  # fmt: skip
    assert set(rows) == set(names)
    for label, name in names.items():
        s = stored["summary"][name]
        assert rows[label] == [f"{100 * s['success']:.1f}", f"{100 * s['reached_goal']:.1f}",
                               f"{s['mean_distance_error']:.4f}"]  # fmt: skip
    expert, robot = stored["summary"]["expert"], stored["summary"]["robot"]
    ratios = (robot["success"] / expert["success"], robot["reached_goal"] / expert["reached_goal"])
    assert f"reaches {ratios[0]:.2f}× the expert's success and {ratios[1]:.2f}× its goal rate" in flat
    with (RL / "current" / "episodes.csv").open() as handle:
        episodes = list(csv.DictReader(handle))
    counts: dict[tuple[str, str, int], list[int]] = {}
    for e in episodes:
        cell = counts.setdefault((e["controller"], e["human"], int(e["n_obstacles"])), [0, 0, 0])
        cell[0] += 1
        cell[1] += float(e["success"]) == 1
        cell[2] += float(e["reached_goal"]) == 1
    for name in names.values():  # the episodes are the summary's
        assert sum(c[1] for k, c in counts.items() if k[0] == name) == round(600 * stored["summary"][name]["success"])
    table = _table(text, "| controller | human | 0 obstacles | 1 | 2 | 3 |")
    assert len(table) == 3  # one row per first cell: the game human's rows are checked below in full
    lines = [line for line in text.splitlines() if line.startswith(("| GNE expert | ", "| `robot")) and " of " in line]
    short = {"GNE expert": "expert", "robot": "robot", "robot-safe": "robot_safe"}
    assert len(lines) == 6
    for line in lines:
        cells = [c.strip().strip("`") for c in line.strip("|").split("|")]
        name, human = short[cells[0]], {"game": "expert", "virtual-target": "virtual_target"}[cells[1]]
        for n, cell in enumerate(cells[2:]):
            total, successes, goals = counts[(name, human, n)]
            assert cell == f"{successes} / {goals} of {total}"
    r3, e3 = counts[("robot", "expert", 3)], counts[("expert", "expert", 3)]
    assert (f"with three it succeeds in {r3[1]} of {r3[0]} episodes and reaches the goal in {r3[2]}, where the "
            f"expert succeeds in all {e3[1]} and reaches it in {e3[2]}") in flat  # fmt: skip
    assert e3[1] == e3[0]


def test_the_filtered_rows_of_the_current_code_section_are_its_evaluation():
    """The shipped networks behind the safety filter: each row, its ratios and paired tests, and the sentence."""
    text = (RL / "README.md").read_text()
    stored = json.loads((RL / "current" / "summary.json").read_text())
    summary, paired = stored["summary"], stored["paired_with_expert"]
    expert = summary["expert"]
    rows = _table(text, "| behind the safety filter | success [%] | goal [%] |")
    names = {"GNE expert + filter": "expert+filter", "robot` + filter": "robot+filter",
             "robot-safe` + filter": "robot_safe+filter"}  # fmt: skip
    assert set(rows) == set(names)
    for label, name in names.items():
        s, p = summary[name], paired[name]
        cells = [
            f"{100 * s['success']:.1f}",
            f"{100 * s['reached_goal']:.1f}",
            f"{s['success'] / expert['success']:.2f}× / {s['reached_goal'] / expert['reached_goal']:.2f}×",
        ]
        cells += [f"{p[k]['only_it']} / {p[k]['only_expert']} (p = {p[k]['p_value']:.2g})"
                  for k in ("success", "reached_goal")]  # fmt: skip
        assert rows[label] == cells
    robot = summary["robot+filter"]
    flat = " ".join(text.split())
    assert (
        f"Behind the filter the shipped network succeeds in {100 * robot['success']:.1f} % of the episodes, "
        f"{robot['success'] / expert['success']:.2f}× the bare expert, and reaches the goal in "
        f"{100 * robot['reached_goal']:.1f} %, {robot['reached_goal'] / expert['reached_goal']:.2f}×"
    ) in flat
    assert paired["robot+filter"]["reached_goal"]["p_value"] > 0.05  # "within noise"


def test_the_readme_quotes_the_current_code_evaluation():
    stored = json.loads((RL / "current" / "summary.json").read_text())["summary"]
    expert, robot = stored["expert"], stored["robot"]
    flat = " ".join((ROOT / "README.md").read_text().split())
    assert (f"the expert reaches {100 * expert['success']:.1f} % / {100 * expert['reached_goal']:.1f} % and "
            f"`load_pretrained(\"robot\")` {100 * robot['success']:.1f} % / {100 * robot['reached_goal']:.1f} %, "
            f"{robot['success'] / expert['success']:.2f}× the expert's success and "
            f"{robot['reached_goal'] / expert['reached_goal']:.2f}× its goal rate") in flat  # fmt: skip
    shielded = stored["robot+filter"]
    assert (f"behind the safety filter it reaches {100 * shielded['success']:.1f} % / "
            f"{100 * shielded['reached_goal']:.1f} %, {shielded['success'] / expert['success']:.2f}× and "
            f"{shielded['reached_goal'] / expert['reached_goal']:.2f}×") in flat  # fmt: skip


def test_the_learned_v3_partner_table_is_its_evaluation():
    text = (RL / "README.md").read_text()
    folder = RL / "soup" / "partner_v3"
    runs, *more = (json.loads((folder / f"{name}.json").read_text())
                   for name in ("validation", "validation_soups", "validation_seeds"))  # fmt: skip
    same = ("success", "reached_goal", "mean_distance_error")  # one expert on the same episodes, timed each time
    for stored in (runs, *more):
        assert stored["seeds"] == [7_000_000, 7_000_600] and stored["distribution"]["obstacles"] == [0, 3]
        assert all(runs["summary"]["expert"][k] == stored["summary"]["expert"][k] for k in same)
    summary = {k: v for stored in (*more, runs) for k, v in stored["summary"].items()}
    outcomes = {k: v for stored in (*more, runs) for k, v in stored["outcomes"].items()}
    expert = summary["expert"]
    rows = _table(text, "| controller, validation | success [%] | goal [%] | game human: goal / collision / stalled")
    assert set(rows) == {"GNE expert", "soup4", "v2", "v3", "soup_v3", "soup_v23", "soup_v3x3", "soup_v3x4"}
    ratios = {}
    for label, cells in rows.items():
        name = "expert" if label == "GNE expert" else label
        s, o = summary[name], outcomes[name]["expert"]
        ratios[name] = min(s["success"] / expert["success"], s["reached_goal"] / expert["reached_goal"])
        ratio = "–" if name == "expert" else f"{ratios[name]:.3f}"
        assert cells == [f"{100 * s['success']:.1f}", f"{100 * s['reached_goal']:.1f}",
                         f"{o['goal']} / {o['collision']} / {o['stalled short']}", ratio], label  # fmt: skip
    assert max((r, n) for n, r in ratios.items() if n != "expert")[1] == "soup4"  # the shipped network stays
    for run in ("v2_s1", "v3_s1", "v3_s2", "v3_s3"):
        assert int(_eval_rows(folder / f"{run}.csv")[-1]["steps"]) == 5_996_544, run


def test_the_learned_v3_approach_tables_are_their_evaluations():
    import csv

    text = (RL / "README.md").read_text()
    flat = " ".join(text.split())
    folder = RL / "soup" / "approach_v3"
    names = (
        "validation",
        "validation_seeds",
        "validation_more",
        "validation_weights",
        "validation_mix",
        "validation_eight",
    )
    stored = [json.loads((folder / f"{name}.json").read_text()) for name in names]
    stored.append(json.loads((RL / "soup" / "partner_v3" / "validation.json").read_text()))  # soup4's row
    same = ("success", "reached_goal", "mean_distance_error")  # one expert on the same episodes, timed each time
    for run in stored:
        assert run["seeds"] == [7_000_000, 7_000_600] and run["distribution"]["obstacles"] == [0, 3]
        assert all(stored[0]["summary"]["expert"][k] == run["summary"]["expert"][k] for k in same)
    summary = {k: v for run in reversed(stored) for k, v in run["summary"].items()}
    outcomes = {k: v for run in reversed(stored) for k, v in run["outcomes"].items()}

    def cells(name: str, source: dict, outcome: dict, expert: dict) -> list[str]:
        s, o = source[name], outcome[name]["expert"]
        ratio = min(s["success"] / expert["success"], s["reached_goal"] / expert["reached_goal"])
        shown = "–" if name == "expert" else f"{ratio:.3f}"
        return [f"{100 * s['success']:.1f}", f"{100 * s['reached_goal']:.1f}",
                f"{o['goal']} / {o['collision']} / {o['stalled short']}", shown]  # fmt: skip

    rows = _table(text, "| candidate | success [%] | goal [%] | game human: goal / collision / stalled short |")
    runs = {f"v3a_s{k}" for k in range(1, 7)} | {"v3aw_s1", "v3aw_s2"}
    soups = {"soup_v3a3", "soup_v3a4", "soup_v3a5", "soup_v3a6", "soup_v3a8", "soup_w2", "soup_v3a4w2", "soup_mix9"}
    assert set(rows) == {"GNE expert", "soup4"} | runs | soups
    for label, row in rows.items():
        name = "expert" if label == "GNE expert" else label
        assert row == cells(name, summary, outcomes, summary["expert"]), label
    ratio = {n: float(rows[n][3]) for n in rows if n != "GNE expert"}
    assert max(ratio, key=ratio.get) == "soup_v3a6"  # the validation's pick, shipped
    for run in runs | {"v3a_s7", "v3a_s8"}:  # the last two only in soup_v3a8
        assert int(_eval_rows(folder / f"{run}.csv")[-1]["steps"]) == 5_996_544, run

    held = json.loads((folder / "evaluation.json").read_text())
    current = json.loads((RL / "current" / "summary.json").read_text())
    for run in (held, current):
        assert run["seeds"] == [1_000_000, 1_000_600]
        assert all(held["summary"]["expert"][k] == current["summary"]["expert"][k] for k in same)
    episodes = []
    sources = ((folder / "episodes.csv", ("soup4", "soup_v3a4")), (RL / "current" / "episodes.csv", ("robot",)))
    for path, keep in sources:
        with path.open() as handle:
            episodes += [e for e in csv.DictReader(handle) if e["controller"] in keep]
    summary = {**held["summary"], "robot": current["summary"]["robot"]}
    outcomes = {**held["outcomes"], "robot": current["outcomes"]["robot"]}
    expert = summary["expert"]
    rows = _table(text, "| held out | success [%] | goal [%] | game human: goal / collision / stalled short |")
    assert set(rows) == {"GNE expert", "soup4", "soup_v3a4", "robot (soup_v3a6)"}
    paired = {}
    for label, row in rows.items():
        name = {"GNE expert": "expert", "robot (soup_v3a6)": "robot"}.get(label, label)
        assert row[:4] == cells(name, summary, outcomes, expert), label
        if name in ("expert", "soup4"):
            assert row[4:] == ["–", "–"], label
            continue
        paired[name] = {key: _versus(episodes, name, "soup4", key) for key in ("success", "reached_goal")}
        for cell, key in zip(row[4:], ("success", "reached_goal"), strict=True):
            first, second, p = paired[name][key]
            assert cell == f"{first} / {second} (p = {p:.3f})", (label, key)
    goal, success = paired["robot"]["reached_goal"], paired["robot"]["success"]
    assert (f"reaches the goal in {goal[0]} episodes that `soup4` does not and misses it in {goal[1]} that it reaches "
            f"(p = {goal[2]:.3f}, exact McNemar test); it succeeds in {success[0]} that `soup4` does not and fails "
            f"in {success[1]} that it passes (p = {success[2]:.3f})") in flat  # fmt: skip
    r, s4 = (summary[n]["success"] / expert["success"] for n in ("robot", "soup4"))
    g, g4 = (summary[n]["reached_goal"] / expert["reached_goal"] for n in ("robot", "soup4"))
    assert (f"That is {r:.2f}× the expert's success and {g:.2f}× its goal rate, against `soup4`'s "
            f"{s4:.2f}× and {g4:.2f}×") in flat  # fmt: skip
    assert (
        f"stalls beside the game human fall from {outcomes['soup4']['expert']['stalled short']} to "
        f"{outcomes['robot']['expert']['stalled short']}"
    ) in flat
    assert (
        f"collisions beside the game human ({outcomes['robot']['expert']['collision']} against the expert's "
        f"{outcomes['expert']['expert']['collision']})"
    ) in flat
    margins = [json.loads((folder / f"{name}.json").read_text()) for name in ("validation_margin", "evaluation_margin")]
    shipped = ((stored[2], "soup_v3a6"), (current, "robot"))  # validation_more.json and current/
    rows = _table(text, "| obstacle margin δ [m] | validation: success / goal [%] |")
    assert set(rows) == {"0 (shipped)", "0.015", "0.03"}
    for label, row in rows.items():
        sources = shipped if label == "0 (shipped)" else tuple((run, f"robotm_m{label}") for run in margins)
        for (run, _), reference in zip(sources, (stored[0], current), strict=True):
            assert run["seeds"] == reference["seeds"]
            assert all(run["summary"]["expert"][k] == reference["summary"]["expert"][k] for k in same)
        held, h = sources[1]
        rates = [
            f"{100 * r['summary'][n]['success']:.1f} / {100 * r['summary'][n]['reached_goal']:.1f}" for r, n in sources
        ]
        assert row == [*rates, str(held["outcomes"][h]["expert"]["collision"])], label


def test_the_safety_levers_table_is_its_evaluations():
    """Clearance cost and shield distillation: every row from the validation files, every run a full one."""
    text = (RL / "README.md").read_text()
    folder = RL / "safety"
    files = [RL / "soup" / "approach_v3" / "validation.json"]
    files += [folder / f"{name}.json" for name in ("validation", "validation_shield", "validation_soup")]
    files.append(RL / "soup" / "approach_v3" / "validation_more.json")  # the shipped soup_v3a6
    stored = [json.loads(path.read_text()) for path in files]
    same = ("success", "reached_goal", "mean_distance_error")
    for run in stored:
        assert run["seeds"] == [7_000_000, 7_000_600] and run["distribution"]["obstacles"] == [0, 3]
        assert all(stored[0]["summary"]["expert"][k] == run["summary"]["expert"][k] for k in same)
    summary = {k: v for run in stored for k, v in run["summary"].items()}
    outcomes = {k: v for run in stored for k, v in run["outcomes"].items()}
    expert = summary["expert"]
    rows = _table(text, "| safety lever | success [%] | goal [%] | game human: goal / collision / stalled short |")
    runs = {"c03_s1", "c1_s1", "sh02_s1", "sh1_s1", "sh1_s2", "sh1_s3"}
    assert set(rows) == {"GNE expert", "v3a_s1", "soup_sh3", "soup_mixsh9"} | runs
    for label, row in rows.items():
        name = "expert" if label == "GNE expert" else label
        s, o = summary[name], outcomes[name]["expert"]
        ratio = min(s["success"] / expert["success"], s["reached_goal"] / expert["reached_goal"])
        assert row == [f"{100 * s['success']:.1f}", f"{100 * s['reached_goal']:.1f}",
                       f"{o['goal']} / {o['collision']} / {o['stalled short']}",
                       "–" if name == "expert" else f"{ratio:.3f}"], label  # fmt: skip
    for run in runs:
        assert int(_eval_rows(folder / f"{run}.csv")[-1]["steps"]) == 5_996_544, run
    ratio = {n: float(r[3]) for n, r in rows.items() if n != "GNE expert"}
    shipped = summary["soup_v3a6"]
    shipped_ratio = min(shipped["success"] / expert["success"], shipped["reached_goal"] / expert["reached_goal"])
    best = max(ratio, key=ratio.get)
    assert best == "soup_mixsh9" and ratio[best] > shipped_ratio
    flat = " ".join(text.split())
    assert f"largest min ratio, {ratio[best]:.3f} against the shipped soup's {shipped_ratio:.3f}" in flat
    collisions = outcomes["soup_mixsh9"]["expert"]["collision"], outcomes["soup_v3a6"]["expert"]["collision"]
    assert f"with {collisions[0]} collisions beside the game human against its {collisions[1]}" in flat


def test_the_safety_soups_held_out_numbers_are_its_evaluation():
    import csv

    flat = " ".join((RL / "README.md").read_text().split())
    held = json.loads((RL / "safety" / "evaluation.json").read_text())
    current = json.loads((RL / "current" / "summary.json").read_text())
    assert held["seeds"] == [1_000_000, 1_000_600]
    same = ("success", "reached_goal", "mean_distance_error")  # the same episodes; the timings differ
    assert all(held["summary"]["robot"][k] == current["summary"]["robot"][k] for k in same)
    episodes = []
    for path, keep in ((RL / "safety" / "episodes.csv", "soup_mixsh9"), (RL / "current" / "episodes.csv", "robot")):
        with path.open() as handle:
            episodes += [e for e in csv.DictReader(handle) if e["controller"] == keep]
    mix, robot = held["summary"]["soup_mixsh9"], held["summary"]["robot"]
    success = _versus(episodes, "soup_mixsh9", "robot", "success")
    goal = _versus(episodes, "soup_mixsh9", "robot", "reached_goal")
    assert (
        f"`soup_mixsh9` reaches {100 * mix['success']:.1f} % / {100 * mix['reached_goal']:.1f} %, against the "
        f"shipped soup's {100 * robot['success']:.1f} % / {100 * robot['reached_goal']:.1f} %: it succeeds in "
        f"{success[0]} episodes the shipped soup fails and fails in {success[1]} it passes (p = {success[2]:.3f}), "
        f"and reaches the goal in {goal[0]} it misses and misses {goal[1]} it reaches (p = {goal[2]:.3f})"
    ) in flat
    assert (
        f"leads on the validation episodes and not held out ({100 * mix['success']:.1f} % / "
        f"{100 * mix['reached_goal']:.1f} % against {100 * robot['success']:.1f} % / "
        f"{100 * robot['reached_goal']:.1f} %)"
    ) in flat  # the finding's bullet
    collisions = [held["outcomes"][n]["expert"]["collision"] for n in ("soup_mixsh9", "robot")]
    assert f"Beside the game human it collides {collisions[0]} times, against {collisions[1]}." in flat
