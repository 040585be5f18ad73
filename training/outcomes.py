"""How closed-loop episodes end: the goal, a collision, a drop, or one of four ways of running out of time.

``success`` and ``reached_goal`` say whether an episode went well, not why it did not. An episode that runs out of
time (10 s) ended in one of four states, told apart by where the players were at its last state
(:func:`hrc_env.metrics.final_state`):

* **stalled short**: both within :data:`NEAR` of their targets and at rest (below :data:`REST`), so the controller
  stopped a few centimetres short of the goal tolerance (0.05 m) and stayed there;
* **arriving**: within :data:`NEAR` but still moving: too slow on the last metres;
* **stuck**: farther, at rest: a deadlock, typically in front of an obstacle;
* **slow**: farther and moving.

:func:`outcome` classifies one evaluation row (``hrc evaluate``'s ``episodes.csv``), :func:`outcome_counts` counts
a controller's rows, optionally by human model, and :func:`outcome_markdown` writes the table ``hrc evaluate``
adds to its summary.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

OUTCOMES = ("goal", "collision", "drop", "stalled short", "arriving", "stuck", "slow")
"""The outcomes of :func:`outcome`, in table order."""
NEAR = 0.5
"""Distance to its target [m] under which a player that ran out of time counts as near its goal."""
REST = 0.1
"""Speed [m/s] under which a player counts as at rest."""
FINAL_STATE = ("human_final_gap", "robot_final_gap", "human_final_speed", "robot_final_speed")
"""The row fields :func:`outcome` needs beyond the episode flags (:func:`hrc_env.metrics.final_state`)."""


def outcome(row: Mapping[str, Any]) -> str:
    """The outcome of one episode row (see the module docstring), one of :data:`OUTCOMES`.

    Raises:
        KeyError: the row lacks ``reached_goal``, ``collided``, ``dropped`` or a field of :data:`FINAL_STATE`
            (rows stored before those existed).
    """
    if float(row["reached_goal"]):
        return "goal"
    if float(row["collided"]):
        return "collision"
    if float(row["dropped"]):
        return "drop"
    near = max(float(row["human_final_gap"]), float(row["robot_final_gap"])) <= NEAR
    rest = max(float(row["human_final_speed"]), float(row["robot_final_speed"])) <= REST
    if near:
        return "stalled short" if rest else "arriving"
    return "stuck" if rest else "slow"


def has_final_state(rows: Sequence[Mapping[str, Any]]) -> bool:
    """Whether every row holds the fields :func:`outcome` needs."""
    return bool(rows) and all(all(row.get(key, "") != "" for key in FINAL_STATE) for row in rows)


def outcome_counts(rows: Sequence[Mapping[str, Any]], by: str | None = None) -> dict[str, dict[str, int]]:
    """``{group: {outcome: count}}`` over ``rows``; the groups are the values of field ``by`` (``None``: one, "all")."""
    counts: dict[str, dict[str, int]] = {}
    for row in rows:
        group = "all" if by is None else str(row[by])
        entry = counts.setdefault(group, dict.fromkeys(OUTCOMES, 0))
        entry[outcome(row)] += 1
    return counts


def outcome_markdown(rows: Mapping[str, Sequence[Mapping[str, Any]]], by: str | None = "human") -> str:
    """One line per controller (and value of ``by``): the count of every outcome, then the episodes."""
    head = ("controller", *([] if by is None else [by]), *OUTCOMES, "episodes")
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for name, controller_rows in rows.items():
        for group, counts in sorted(outcome_counts(controller_rows, by).items()):
            cells = (name, *([] if by is None else [group]), *(str(counts[o]) for o in OUTCOMES),
                     str(sum(counts.values())))  # fmt: skip
            lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"
