"""Reproduce the paper: ``python scripts/reproduce_paper.py [options]`` is ``hrc reproduce [options]``.

Examples:
    python scripts/reproduce_paper.py                       # scenarios 1-3, 200 runs per alpha
    python scripts/reproduce_paper.py --parts all           # plus significance, responsibility, sensitivity
    python scripts/reproduce_paper.py --runs 4 --max-steps 25 --out /tmp/smoke
"""

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))  # run from a checkout without installing

from training.cli import main

if __name__ == "__main__":
    sys.exit(main(["reproduce", *sys.argv[1:]]))
