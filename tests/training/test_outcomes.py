"""The outcome of an episode from its flags and final state, and the counts and table of ``hrc evaluate``."""

import pytest

from training.outcomes import NEAR, OUTCOMES, REST, has_final_state, outcome, outcome_counts, outcome_markdown


def row(goal=0.0, collided=0.0, dropped=0.0, gaps=(1.0, 1.0), speeds=(1.0, 1.0), human="expert"):
    return {"reached_goal": goal, "collided": collided, "dropped": dropped, "human": human,
            "human_final_gap": gaps[0], "robot_final_gap": gaps[1],
            "human_final_speed": speeds[0], "robot_final_speed": speeds[1]}  # fmt: skip


@pytest.mark.parametrize(
    ("fields", "expected"),
    [
        ({"goal": 1.0, "gaps": (0.01, 0.02)}, "goal"),
        ({"collided": 1.0}, "collision"),
        ({"collided": 1.0, "dropped": 1.0}, "collision"),  # the flags come first, in table order
        ({"dropped": 1.0, "gaps": (0.1, 0.1), "speeds": (0.0, 0.0)}, "drop"),
        ({"gaps": (0.0, 0.08), "speeds": (0.0, 0.01)}, "stalled short"),
        ({"gaps": (0.0, NEAR), "speeds": (REST, 0.0)}, "stalled short"),  # both thresholds are inclusive
        ({"gaps": (0.0, 0.3), "speeds": (0.0, 0.4)}, "arriving"),
        ({"gaps": (NEAR + 0.01, 0.0), "speeds": (0.0, 0.0)}, "stuck"),  # either player far is far
        ({"gaps": (3.0, 6.0), "speeds": (0.0, REST + 0.01)}, "slow"),
    ],
)
def test_outcome_of_a_row(fields, expected):
    assert outcome(row(**fields)) == expected


def test_counts_by_human_and_the_table():
    rows = [row(goal=1.0), row(gaps=(0.0, 0.1), speeds=(0.0, 0.0)), row(collided=1.0, human="virtual_target")]
    counts = outcome_counts(rows, "human")
    assert counts["expert"] == {**dict.fromkeys(OUTCOMES, 0), "goal": 1, "stalled short": 1}
    assert counts["virtual_target"]["collision"] == 1 and sum(counts["virtual_target"].values()) == 1
    assert outcome_counts(rows)["all"]["goal"] == 1
    text = outcome_markdown({"net": rows})
    assert "| net | expert | 1 | 0 | 0 | 1 | 0 | 0 | 0 | 2 |" in text
    assert "| net | virtual_target | 0 | 1 | 0 | 0 | 0 | 0 | 0 | 1 |" in text


def test_rows_without_the_final_state_are_told_apart():
    old = {k: v for k, v in row().items() if not k.endswith(("_gap", "_speed"))}
    assert has_final_state([row()]) and not has_final_state([row(), old]) and not has_final_state([])
    assert not has_final_state([{**row(), "robot_final_gap": ""}])  # a column of the CSV union left empty
    with pytest.raises(KeyError):
        outcome(old)


def test_the_docs_state_the_thresholds():
    from pathlib import Path

    text = (Path(__file__).resolve().parents[2] / "docs" / "rl.md").read_text()
    assert f"within {NEAR:g} m of their targets and at rest (below {REST:g} m/s)" in text
    assert f"one farther than {NEAR:g} m, both at rest" in text
    assert all(f"| {name} |" in text for name in OUTCOMES[3:])
