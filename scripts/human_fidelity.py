"""How well the learned humans stand in for the game human (:func:`training.human.partner_outcomes`).

Each robot (the game expert's, and any ``--policy``) runs with the game human and with each shipped learned
human on the same episodes; ``results/human/fidelity.md`` and ``.json`` hold the table.

Usage::

    python scripts/human_fidelity.py [--episodes 100] [--policy NAME=PATH ...] [--human NAME=PATH ...] [--out DIR]
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from hrc_env.humans import LearnedHuman, LearnedHumanV2, LearnedHumanV3
from hrc_env.registration import ENV_ID
from training.deploy import load_controller
from training.human import FIDELITY_SEED, fidelity_markdown, partner_outcomes


def main() -> None:
    """Run every pair, print and write the table."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--episodes", type=int, default=100)
    parser.add_argument("--policy", nargs="*", default=[], help="NAME=PATH of a robot policy")
    parser.add_argument("--human", nargs="*", default=[], help="NAME=PATH of a further learned human's network")
    parser.add_argument("--out", type=Path, default=Path("results/human"))
    args = parser.parse_args()
    robots = {"GNE expert": None}
    for item in args.policy:
        name, _, path = item.partition("=")
        robots[name] = load_controller(path, env_id=ENV_ID)
    humans = {"game": None, "learned": LearnedHuman(), "learned_v2": LearnedHumanV2(), "learned_v3": LearnedHumanV3()}
    for item in args.human:
        name, _, path = item.partition("=")
        humans[name] = LearnedHuman(path)
    seeds = range(FIDELITY_SEED, FIDELITY_SEED + args.episodes)
    rows = partner_outcomes(humans, robots, seeds)
    command = " ".join(["python scripts/human_fidelity.py", f"--episodes {args.episodes}",
                        *(["--policy", *args.policy] if args.policy else []),
                        *(["--human", *args.human] if args.human else [])])  # fmt: skip
    text = f"Output of `{command}` (seeds {seeds.start}–{seeds.stop - 1}).\n\n{fidelity_markdown(rows)}"
    print(text)
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "fidelity.md").write_text(text)
    (args.out / "fidelity.json").write_text(json.dumps({"command": command, "rows": rows}, indent=1) + "\n")


if __name__ == "__main__":
    main()
