"""Benchmark of the expert's real-time behaviour in closed loop, per obstacle formulation, deadline and late answer.

Every episode runs serially in this process (start it on an otherwise idle machine). Two sets of episodes:
scenario 3 at every α, the reproduction's runs (``hrc reproduce``, same seeds;
:func:`experts.reproduction.formulations.realtime`), and the first ``--heldout`` held-out episodes of ``hrc
evaluate`` (:mod:`training.realtime`). For each obstacle formulation (``hard``, ``soft``, ``fallback``) and
deadline (none; ``--deadline`` with a late step answered by the plan of its iterate; the same, answered by the previous
plan) it reports the wall time of every ``act()`` (median, p99, max), the steps the expert could not answer, the
deadline hits and the late steps an iterate answered, the drops and the successes; a probe of the scheduler's stalls
runs before and after the episodes (:mod:`experts.experiment.stalls`).

Usage::

    python scripts/bench_realtime.py [--runs 20] [--alphas 0.05 0.1 0.3 0.5] [--deadline 0.02] [--heldout 100]
                                     [--formulations hard soft fallback] [--settings none iterate plan]
                                     [--stall-probe 30] [--out FILE]
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from experts.experiment.stalls import probe_stalls
from experts.experiment.version import machine_label
from experts.expert import OBSTACLE_FORMULATIONS, GNEExpert
from experts.reproduction.formulations import realtime, realtime_markdown
from experts.reproduction.montecarlo import Condition, episode_config
from training.evaluate import DEFAULT_EVAL_SEED
from training.realtime import realtime_heldout, realtime_heldout_markdown

SETTINGS = {"none": None, "iterate": True, "plan": False}
"""The deadline settings: none, or ``--deadline`` with a late step answered by the plan of its iterate
(``anytime=True``, the expert's default) or by the previous plan (``anytime=False``)."""


def main() -> None:
    """Parse the options, run the episodes, print (and write) the table."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=20, help="episodes per cell")
    parser.add_argument("--alphas", type=float, nargs="+", default=[0.05, 0.1, 0.3, 0.5])
    parser.add_argument("--deadline", type=float, default=0.02, help="the deadline column [s]")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--max-steps", type=int, default=None)
    parser.add_argument("--heldout", type=int, default=100,
                        help="also run this many held-out episodes of hrc evaluate (0: none)")  # fmt: skip
    parser.add_argument("--formulations", nargs="+", choices=OBSTACLE_FORMULATIONS, default=list(OBSTACLE_FORMULATIONS),
                        help="the obstacle formulations to run (default: all)")  # fmt: skip
    parser.add_argument("--settings", nargs="+", choices=tuple(SETTINGS), default=list(SETTINGS),
                        help="none: no deadline; iterate / plan: --deadline, a late step answered by the plan of "
                             "its iterate / by the previous plan (default: all three)")  # fmt: skip
    parser.add_argument(
        "--stall-probe",
        type=float,
        default=30.0,
        help="seconds of the scheduler-stall probe before and after the episodes (0: none)",
    )
    parser.add_argument("--out", type=Path, default=None, help="also write the Markdown table here")
    args = parser.parse_args()
    config = episode_config()
    formulations = [f for f in OBSTACLE_FORMULATIONS if f in args.formulations]
    for formulation in formulations:  # build and compile (or load) every solver before timing
        GNEExpert("robot", config=config, obstacles=formulation).build()
    names = [name for name in SETTINGS if name in args.settings]
    settings = [(None if SETTINGS[name] is None else args.deadline, SETTINGS[name] is not False) for name in names]
    before = probe_stalls(args.stall_probe) if args.stall_probe else None
    conditions = [Condition(a, a, 1.0, f, d, anytime=anytime) for a in args.alphas for f in formulations
                  for d, anytime in settings]  # fmt: skip
    rows = realtime(conditions, args.runs, args.seed, config, args.max_steps)
    alphas = " ".join(f"{a:g}" for a in args.alphas)
    command = (f"python scripts/bench_realtime.py --runs {args.runs} --alphas {alphas} "
               f"--deadline {args.deadline:g} --seed {args.seed} --heldout {args.heldout}"
               + ("" if args.max_steps is None else f" --max-steps {args.max_steps}")
               + ("" if formulations == list(OBSTACLE_FORMULATIONS) else f" --formulations {' '.join(formulations)}")
               + ("" if len(names) == len(SETTINGS) else f" --settings {' '.join(names)}")
               + ("" if args.stall_probe == 30.0 else f" --stall-probe {args.stall_probe:g}"))  # fmt: skip
    text = (f"Closed-loop scenario 3, {args.runs} runs per cell, seed {args.seed}, one process on "
            f"{machine_label()} (`{command}`). With a deadline the expert solves each episode's first step before "
            "the loop, without the budget (`GNEExpert.prime`): the act() times are those of the steps after it, "
            "the other columns count every step. A late step's answer (an iterate's plan, the previous plan or "
            "braking) passes the safety filter (`GNEExpert(late_filter=True)`, `experts.deadline.LateFilter`)."
            f"\n\n{realtime_markdown(rows)}")  # fmt: skip
    if args.heldout:
        seeds = range(DEFAULT_EVAL_SEED, DEFAULT_EVAL_SEED + args.heldout)
        held = realtime_heldout([(f, d, a) for f in formulations for d, a in settings], seeds)
        text += (f"\n## Held-out episodes\n\nThe first {args.heldout} held-out episodes of `hrc evaluate "
                 f"--obstacles 0 3` (seeds {seeds.start}–{seeds.stop - 1}: 0–3 obstacles, the game human or the "
                 "virtual-target human), the expert driving the robot as there (`training.realtime`), in the "
                 f"same process.\n\n{realtime_heldout_markdown(held)}")  # fmt: skip
    if before is not None:
        after = probe_stalls(args.stall_probe)
        text += (f"\n## Scheduler stalls\n\nA loop that only reads the clock, in the same process "
                 f"(`experts.experiment.stalls`): {before.describe()} before the episodes, {after.describe()} after "
                 "them. A step that runs into such a stall takes that much longer, whatever its budget.\n")  # fmt: skip
    print(text)
    if args.out is not None:
        args.out.write_text(text)


if __name__ == "__main__":
    main()
