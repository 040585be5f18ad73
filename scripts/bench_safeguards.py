"""Benchmark of the game solver's two safeguards: the infeasibility test and the second-order check.

(a) Cold starts: the ``--instances`` random feasible instances of ``scripts/bench_expert.py`` (same seeds), each
solved by :func:`experts.game.solve_game` without the second-order check (``second_order=False``) and with it
(the default for a cold start). Reported: convergence, solves the infeasibility test stopped (false alarms, since
every instance is feasible), saddles of a player's problem without the check, local equilibria with it, and
times.

(b) Closed loop: ``--runs`` scenario-3 episodes per α of the paper's expert (hard obstacles, the infeasibility
test off, :data:`experts.expert.EXPERT_SOLVER`), recording every solve (state, warm start). Each recorded solve
is solved again with the test on (``SolverConfig(max_iter=300)``, the expert's budget). Reported: the status
pairs (test off → on), and for the solves that fail without the test the iterations and time with and without
it.

Usage::

    python scripts/bench_safeguards.py [--instances 1024] [--runs 6] [--alphas 0.3 0.5]
                                       [--out results/bench_safeguards.md]
"""

from __future__ import annotations

import argparse
import collections
import dataclasses
import sys
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import experts.expert as expert_module
from experts.experiment.version import machine_label
from experts.game import ObstacleSlack, build_game, game_solver, solve_game
from experts.game.second_order import second_order
from experts.game.solve import CURVATURE_RETRY
from experts.mcp import SolverConfig
from experts.reproduction.montecarlo import Condition, episode_config, run_scenario3, run_seed
from hrc_env.scenarios import random_scenario


def cold(instances: int, seed: int = 0) -> dict[str, Any]:
    """Every cold instance without and with the second-order check."""
    counts: collections.Counter = collections.Counter()
    plain_times, safe_times = [], []
    # build (and compile) every solver the loop can use, and the check's kernels, before timing
    key = build_game(10, 3, 10).key
    game_solver(key)
    game_solver(key, dataclasses.replace(SolverConfig(), **CURVATURE_RETRY))  # type: ignore[arg-type]
    for index in range(instances):
        rng = np.random.default_rng([seed, index])  # the instances of scripts/bench_expert.py
        scenario = random_scenario(rng)
        alpha, beta = rng.uniform(0.05, 0.95, 2)
        args = (scenario.initial_state(), scenario.targets(3.0), scenario.obstacles, float(alpha), float(beta))
        plain = solve_game(*args, max_obstacles=3, second_order=False)
        if index == 0:
            second_order(plain)  # builds the check's kernels
        safe = solve_game(*args, max_obstacles=3)
        plain_times.append(plain.solve_time)
        safe_times.append(safe.solve_time)
        counts["converged"] += plain.converged
        counts["infeasible"] += plain.status.value == "infeasible"
        counts["saddle"] += plain.converged and not second_order(plain).local_equilibrium
        counts["safe_converged"] += safe.converged
        counts["safe_local"] += bool(safe.local_equilibrium)
    return {"instances": instances, **counts, "plain_times": np.array(plain_times), "safe_times": np.array(safe_times)}


def closed_loop(runs: int, alphas: list[float]) -> dict[str, Any]:
    """Record the paper's expert's solves on scenario 3, then solve each again with the infeasibility test."""
    records: list[dict[str, Any]] = []
    original = expert_module.solve_game

    def recording(*args: Any, **kwargs: Any) -> Any:
        solution = original(*args, **kwargs)
        records.append({"args": args, "kwargs": kwargs, "solution": solution})
        return solution

    expert_module.solve_game = recording
    try:
        config = episode_config()
        for alpha in alphas:
            for run in range(runs):
                run_scenario3(Condition(alpha=alpha, beta=alpha), run, run_seed(1, alpha, run), config)
    finally:
        expert_module.solve_game = original
    tested = SolverConfig(max_iter=300)
    pairs: collections.Counter = collections.Counter()
    failing: dict[str, list[float]] = {"off_iterations": [], "on_iterations": [], "off_time": [], "on_time": []}
    certified = 0  # failing solves whose soft game needs slack: the hard game has no solution nearby
    for record in records:
        off = record["solution"]
        on = original(*record["args"], **{**record["kwargs"], "solver": tested})
        pairs[(off.status.value, on.status.value)] += 1
        if not off.converged:
            failing["off_iterations"].append(off.iterations)
            failing["on_iterations"].append(on.iterations)
            failing["off_time"].append(off.solve_time)
            failing["on_time"].append(on.solve_time)
            cold_soft = {**record["kwargs"], "obstacle_slack": ObstacleSlack(), "warm_start": None}
            soft = original(*record["args"], **cold_soft)
            certified += bool(soft.converged and soft.obstacle_slack.max(initial=0.0) > 1e-6)
    return {"runs": runs, "alphas": alphas, "solves": len(records), "pairs": pairs, "certified": certified,
            **{k: np.array(v) for k, v in failing.items()}}  # fmt: skip


def _ms(values: np.ndarray, q: float) -> str:
    return f"{1e3 * float(np.percentile(values, q)):.1f}" if values.size else "–"


def _it(values: np.ndarray) -> str:
    return f"{np.median(values):.0f} | {values.max()}" if values.size else "– | –"


def markdown(a: dict[str, Any], b: dict[str, Any], command: str) -> str:
    """The results page."""
    n = a["instances"]
    lines = [
        f"Output of `{command}` (one process; machine: {machine_label()}).",
        "",
        "## (a) Cold starts: the second-order check",
        "",
        f"{n} random feasible instances (0–3 obstacles, α, β uniform in [0.05, 0.95]), the set of "
        "`scripts/bench_expert.py`.",
        "",
        "| solve | converged | stopped as infeasible | saddles of a player's problem | local equilibria | "
        "time median [ms] | time max [ms] |",
        "|---|---|---|---|---|---|---|",
        f"| without the check | {a['converged']} / {n} | {a['infeasible']} | {a['saddle']} | "
        f"{a['converged'] - a['saddle']} | {_ms(a['plain_times'], 50)} | {_ms(a['plain_times'], 100)} |",
        f"| with the check (default) | {a['safe_converged']} / {n} | {a['infeasible']} | {n - a['safe_local']} | "
        f"{a['safe_local']} | {_ms(a['safe_times'], 50)} | {_ms(a['safe_times'], 100)} |",
        "",
        "## (b) Closed loop: the infeasibility test",
        "",
        f"Scenario 3, {b['runs']} runs per α ∈ {b['alphas']}, the paper's expert: {b['solves']} solves, each solved "
        "again from the same warm start with the test on.",
        "",
        "| without the test | with it | solves |",
        "|---|---|---|",
    ]
    lines += [f"| {off} | {on} | {count} |" for (off, on), count in sorted(b["pairs"].items())]
    lines += [
        "",
        f"Solves that fail without the test: {b['off_iterations'].size}; the soft game "
        "(`ObstacleSlack()`, same state, cold start) needs a positive slack, which certifies that the hard game "
        f"has no solution nearby, for {b['certified']} of them.",
        "",
        "| | iterations median | iterations max | time median [ms] | time max [ms] |",
        "|---|---|---|---|---|",
        f"| without the test | {_it(b['off_iterations'])} | {_ms(b['off_time'], 50)} | {_ms(b['off_time'], 100)} |",
        f"| with it | {_it(b['on_iterations'])} | {_ms(b['on_time'], 50)} | {_ms(b['on_time'], 100)} |",
        "",
    ]
    return "\n".join(lines)


def main() -> None:
    """Run both parts and write the page."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--instances", type=int, default=1024)
    parser.add_argument("--runs", type=int, default=6)
    parser.add_argument("--alphas", type=float, nargs="+", default=[0.3, 0.5])
    parser.add_argument("--out", default="results/bench_safeguards.md")
    args = parser.parse_args()
    alphas = " ".join(str(a) for a in args.alphas)
    command = f"python scripts/bench_safeguards.py --instances {args.instances} --runs {args.runs} --alphas {alphas}"
    page = markdown(cold(args.instances), closed_loop(args.runs, args.alphas), command)
    Path(args.out).write_text(page)
    print(page)


if __name__ == "__main__":
    main()
