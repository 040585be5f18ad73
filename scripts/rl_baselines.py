"""Run the RL baselines for several seeds and collect their learning curves (a thin wrapper of ``hrc``).

    python scripts/rl_baselines.py --methods ppo sb3_ppo --seeds 0 1 2 --out /tmp/rl --results results/rl \
        --init results/imitation/bc_set/policy.pt --dataset hrc/payload-carry/expert4000k3-v0

With ``--evaluation`` (an ``hrc evaluate`` summary of the runs) it also writes the results page
(:func:`training.rl.report.write_page`). Each run resumes where it stopped; the methods and their settings are
:data:`training.rl.baselines.BASELINES`.
"""

from __future__ import annotations

import argparse
import shutil
from pathlib import Path

from training.rl.baselines import BASELINES, collect, run_baselines, stored_runs
from training.rl.report import write_page


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--methods", nargs="+", choices=sorted(BASELINES), default=sorted(BASELINES))
    parser.add_argument("--seeds", nargs="+", type=int, default=[0, 1, 2])
    parser.add_argument("--out", default="/tmp/hrc/rl", help="the runs (resumable)")
    parser.add_argument("--results", default="results/rl", help="where the logs and the curves go")
    parser.add_argument("--init", default="", help="the cloned network of bc_ppo (.pt)")
    parser.add_argument("--dataset", default="", help="the demonstrations of bc_ppo (Minari id)")
    parser.add_argument("--evaluation", help="an hrc evaluate summary.json of the runs, for the results page")
    parser.add_argument("--collect-only", action="store_true", help="collect the stored runs, run nothing")
    args = parser.parse_args()
    if args.collect_only:
        runs = stored_runs(args.methods, args.seeds, args.out)
    else:
        runs = run_baselines(args.methods, args.seeds, args.out, init=args.init, dataset=args.dataset)
    print(f"curves: {collect(runs, args.results)}")
    if args.evaluation:
        shutil.copyfile(args.evaluation, Path(args.results) / "evaluation.json")
    if (Path(args.results) / "evaluation.json").exists():
        print(f"page: {write_page(args.results)}")


if __name__ == "__main__":
    main()
