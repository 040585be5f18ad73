"""Goal and safety rates of a policy under Gaussian action noise (:mod:`training.rl.noise`).

Usage::

    python scripts/rl_noise.py --policy /tmp/hrc/bc_set/policy.pt [--stds 0 0.018 0.05 0.135] [--episodes 512]
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from training.policy import load_policy
from training.rl.noise import markdown, noise_sensitivity


def main() -> None:
    """Print the table."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--policy", required=True, help="a policy checkpoint (.pt)")
    parser.add_argument("--stds", type=float, nargs="+", default=[0.0, 0.018, 0.05, 0.135])
    parser.add_argument("--episodes", type=int, default=512)
    parser.add_argument("--seed", type=int, default=123)
    args = parser.parse_args()
    policy = load_policy(args.policy)
    rows = noise_sensitivity(policy, args.stds, episodes=args.episodes, seed=args.seed)
    print(f"`python scripts/rl_noise.py --policy {args.policy} --episodes {args.episodes} --seed {args.seed}`\n")
    print(markdown(rows))


if __name__ == "__main__":
    main()
