"""Closed-loop outcomes and imitation error of controllers from their labelled rollouts (``hrc label`` folders).

Each folder holds one controller's episodes with the expert's label at every step (:func:`training.labels.outcomes`);
the table goes to ``OUT/outcomes.md`` and ``.json``.

Usage::

    python scripts/label_outcomes.py --folder NAME=DIR ... [--note TEXT] [--out DIR]
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from training.labels import load_records, outcomes, outcomes_markdown


def main() -> None:
    """Summarise every folder, print and write the table."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--folder", nargs="+", required=True, help="NAME=DIR of an `hrc label` output")
    parser.add_argument("--note", default="", help="what the episodes are (printed above the table)")
    parser.add_argument("--out", type=Path, default=Path("results/rl/labels"))
    args = parser.parse_args()
    rows, seeds = {}, {}
    for item in args.folder:
        name, _, folder = item.partition("=")
        records = load_records(folder)
        rows[name] = outcomes(records)
        seeds[name] = [min(r.spec.seed for r in records), max(r.spec.seed for r in records) + 1]
    text = (f"{args.note}\n\n" if args.note else "") + outcomes_markdown(rows)
    print(text)
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "outcomes.md").write_text(text)
    stored = {"note": args.note, "seeds": seeds, "rows": rows}
    (args.out / "outcomes.json").write_text(json.dumps(stored, indent=1) + "\n")


if __name__ == "__main__":
    main()
