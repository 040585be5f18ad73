"""Benchmark of the game expert's MCP solver: cold-start robustness and closed-loop warm-start speed vs IPOPT.

(a) Robustness: ``--instances`` random feasible scenarios (``hrc_env.scenarios.random_scenario``, 0–3
obstacles, K = 3 slots), α and β uniform in [0.05, 0.95], each solved cold (``GameStructure.initial_guess``), with
``solve_game``'s obstacle screening (the default: the game of the obstacles within reach) and, in the same run,
without it (all three slots, the absent ones masked);
instance ``i`` draws everything from ``numpy.random.default_rng([seed, i])``, so a failure is reproduced from
its seed pair. Success = natural-residual ∞-norm ≤ 1e-6.

(b) Speed: the receding-horizon expert (``GNEExpert.paper("both")``, the hard game without a deadline) drives both
players of scenario ``--scenario`` at ``--alpha``. Every step's game (parameters, warm start) is recorded; after
the run each recorded game is re-solved ``--repeats`` times with the MCP solver from the same warm start (and, as
the expert does, the pivot order of the previous step's solve), once with its sparse LU (``experts.mcp.lu``, the
default) and once with CasADi's code-generated sparse QR (``linear_solver="qr"``), and the weighted-sum NLP
(``experts.game.oracles.weighted_nlp``, valid since β = α) is solved by IPOPT from the same state, warm-started
the same way: its own previous solution shifted by one step, primal and dual
(``warm_start_init_point``). Times are wall-clock medians over the repeats.

Usage::

    python scripts/bench_expert.py [--instances 1024] [--seed 0] [--scenario 2] [--alpha 0.05] [--skip-cold]
        [--linear-solver lu]   # the cold table with another linear solver (qr: CasADi's sparse QR)
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
import time
from pathlib import Path
from typing import Any

import casadi as ca
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import experts.expert as expert_module
from experts.experiment.version import machine_label
from experts.expert import GNEExpert
from experts.game import build_game, game_solver, solve_game
from experts.game.oracles import IPOPT_OPTIONS, MODEL_OUTPUTS, weighted_nlp
from experts.game.screening import relevant_obstacles
from experts.game.solve import prepare
from experts.mcp import MCPSolver, SolverConfig
from hrc_env import payload_carry_v0
from hrc_env.config import TaskConfig
from hrc_env.rollout import rollout_parallel
from hrc_env.scenarios import random_scenario

TOL = 1e-6


# ============================================================================================ (a) robustness
def cold_instance(seed: int, index: int) -> tuple[Any, float, float]:
    """The scenario and (α, β) of instance ``index`` of a run with ``seed``."""
    rng = np.random.default_rng([seed, index])
    scenario = random_scenario(rng)
    alpha, beta = rng.uniform(0.05, 0.95, 2)
    return scenario, float(alpha), float(beta)


def robustness(instances: int, seed: int, linear_solver: str = "lu", screen: bool = True) -> dict[str, Any]:
    """Solve every instance cold; success rate, failures with their seeds, times, iterations and solved slots.

    ``screen``: ``solve_game``'s obstacle screening (the default); the slots solved are the obstacles it keeps.
    """
    config = SolverConfig(linear_solver=linear_solver)
    prepare(build_game(10, 3, 10).key, config)  # build (and compile) the solvers and the second-order checks first
    times, iterations, failures, slots = [], [], [], []
    task = TaskConfig()
    for index in range(instances):
        scenario, alpha, beta = cold_instance(seed, index)
        x0, obstacles = scenario.initial_state(), np.asarray(scenario.obstacles).reshape(-1, 3)
        kept = relevant_obstacles(x0, obstacles, task.dt, np.array(task.v_max), 10, 10)
        slots.append(int(kept.sum()) if screen else 3)
        solution = solve_game(
            scenario.initial_state(),
            scenario.targets(3.0),
            scenario.obstacles,
            alpha,
            beta,
            max_obstacles=3,
            solver=config,
            screen_obstacles=screen,
        )
        times.append(solution.solve_time)
        iterations.append(solution.iterations)
        if not (solution.converged and solution.residual <= TOL):
            failures.append(
                {"seed": [seed, index], "obstacles": len(scenario.obstacles), "alpha": alpha, "beta": beta,
                 "status": solution.status.value, "residual": solution.residual}
            )  # fmt: skip
    return {"instances": instances, "failures": failures, "times": np.array(times), "iterations": np.array(iterations),
            "slots": np.array(slots)}  # fmt: skip


# ============================================================================================ (b) speed
def record_closed_loop(scenario: int, alpha: float, seed: int = 0) -> tuple[list[dict[str, Any]], Any, Any]:
    """Run the expert in closed loop and record each step's first solve (parameters and warm start)."""
    records: list[dict[str, Any]] = []
    original = expert_module.solve_game

    def recording(*args: Any, **kwargs: Any) -> Any:
        solution = original(*args, **kwargs)
        records.append({"p": solution.parameters, "warm": kwargs.get("warm_start"), "solution": solution})
        return solution

    expert = GNEExpert.paper("both")
    expert_module.solve_game = recording  # type: ignore[assignment]
    try:
        env = payload_carry_v0.parallel_env(scenario=scenario, alpha=alpha)
        _, metrics = rollout_parallel(env, expert.policies(), seed=seed)
    finally:
        expert_module.solve_game = original  # type: ignore[assignment]
    return records, metrics, expert.stats


def _warm_ipopt(structure: Any) -> ca.Function:
    """The weighted-sum NLP of ``experts.game.oracles`` with IPOPT's primal-dual warm start switched on."""
    w, p, alpha = ca.SX.sym("w", structure.n_primal), ca.SX.sym("p", structure.p_layout.size), ca.SX.sym("alpha")
    m = dict(zip(MODEL_OUTPUTS, structure.model(w, p), strict=True))
    g = ca.vertcat(m["h1"], m["h2"], m["g1"], m["g2"], m["g"])
    nlp = {"x": w, "p": ca.vertcat(p, alpha), "f": m["J1"] / alpha + m["J2"] / (1 - alpha), "g": g}
    options = {**IPOPT_OPTIONS, "ipopt.tol": 1e-8, "ipopt.acceptable_tol": 1e-8, "ipopt.warm_start_init_point": "yes",
               "ipopt.warm_start_bound_push": 1e-9, "ipopt.warm_start_mult_bound_push": 1e-9,
               "ipopt.mu_init": 1e-6}  # fmt: skip
    return ca.nlpsol("weighted_nlp_warm", "ipopt", nlp, options)


def _shift_blocks(vector: np.ndarray, blocks: list[tuple[int, int, int]]) -> np.ndarray:
    """Shift each ``(offset, steps, width)`` time-major block by one step, repeating the last."""
    out = vector.copy()
    for offset, steps, width in blocks:
        block = vector[offset : offset + steps * width].reshape(steps, width)
        out[offset : offset + steps * width] = np.vstack([block[1:], block[-1:]]).ravel()
    return out


def speed(records: list[dict[str, Any]], alpha: float, repeats: int) -> dict[str, np.ndarray]:
    """Re-solve each recorded warm step with the MCP solver and IPOPT (same states, same kind of warm start)."""
    structure = records[0]["solution"].structure  # the expert sizes the game to the obstacles present
    solver = game_solver(structure.key)
    qr = MCPSolver(solver.problem, dataclasses.replace(solver.config, linear_solver="qr"))
    reference = weighted_nlp(*structure.key)
    ipopt = _warm_ipopt(structure)
    N = structure.horizon
    primal_blocks = [(structure.z_layout.offsets[name][0], N, 2) for name in ("x1", "v1", "a1", "x2", "v2", "a2")]
    primal_blocks.append((structure.z_layout.offsets["s"][0], N, 1))
    n_g = reference.bounds["lbg"].size
    # lam_g order: h1 (N×4), h2 (N×4), g1 (2×N: speed, accel), g2, g (band N×2, obstacles K×N×(n_p+1))
    samples = structure.segment_samples + 1
    dual_blocks = [(0, N, 4), (4 * N, N, 4), *[(8 * N + j * N, N, 1) for j in range(4)], (12 * N, N, 2)]
    dual_blocks += [(14 * N + j * N * samples, N, samples) for j in range(structure.n_obstacles)]
    mcp_times, qr_times, ipopt_times, mcp_iterations, ipopt_iterations, cold_times = [], [], [], [], [], []
    w_prev = lam_prev = None
    pivots = None  # the expert hands each solve's pivot order to the next step's
    for record in records:
        p = record["p"]
        if record["warm"] is None:
            w_prev = lam_prev = None
            cold_times.append(record["solution"].solve_time)
        else:
            for times, mcp in ((mcp_times, solver), (qr_times, qr)):
                best = np.inf
                for _ in range(repeats):
                    result = mcp.solve(p, record["warm"], warm=True, pivots=pivots)
                    best = min(best, result.solve_time) if result.converged else best
                times.append(best)
            mcp_iterations.append(result.iterations)
        if w_prev is None:
            w0, lam0 = structure.initial_guess(p)[: structure.n_primal], np.zeros(n_g)
        else:
            w0 = np.array(record["warm"][: structure.n_primal]) if record["warm"] is not None else w_prev
            lam0 = _shift_blocks(lam_prev, dual_blocks) if lam_prev is not None else np.zeros(n_g)
        elapsed = []
        for _ in range(repeats):
            start = time.perf_counter()
            out = ipopt(x0=w0, p=np.r_[p, alpha], lam_g0=lam0, **reference.bounds)
            elapsed.append(time.perf_counter() - start)
        stats = ipopt.stats()
        if record["warm"] is not None:
            ipopt_times.append(min(elapsed))
            ipopt_iterations.append(stats["iter_count"])
        pivots = record["solution"].pivots
        w_sol, lam_sol = np.asarray(out["x"]).ravel(), np.asarray(out["lam_g"]).ravel()
        w_prev = structure.shift(np.r_[w_sol, np.zeros(structure.n - structure.n_primal)], 0.1)[: structure.n_primal]
        lam_prev = lam_sol
    return {
        "mcp": np.array(mcp_times), "qr": np.array(qr_times), "ipopt": np.array(ipopt_times),
        "mcp_iterations": np.array(mcp_iterations),
        "ipopt_iterations": np.array(ipopt_iterations), "cold": np.array(cold_times),
    }  # fmt: skip


# ============================================================================================ output
def _ms(values: np.ndarray, q: float) -> str:
    return f"{1e3 * float(np.percentile(values, q)):.2f}" if values.size else "–"


def robustness_table(result: dict[str, Any]) -> str:
    """Markdown table of (a)."""
    n, failures = result["instances"], result["failures"]
    times, its = result["times"], result["iterations"]
    lines = [
        "| instances | converged | rate | time median [ms] | time p95 [ms] | time max [ms] | iterations median / p95 |",
        "|---|---|---|---|---|---|---|",
        f"| {n} | {n - len(failures)} | {100 * (n - len(failures)) / n:.2f} % | {_ms(times, 50)} | {_ms(times, 95)} "
        f"| {_ms(times, 100)} | {np.median(its):.0f} / {np.percentile(its, 95):.0f} |",
    ]
    slots = result["slots"]
    if np.any(slots < 3):
        lines += ["", "| slots solved | instances | time median [ms] | iterations median |", "|---|---|---|---|"]
        for k in np.unique(slots):
            m = slots == k
            lines.append(f"| {k} | {int(m.sum())} | {_ms(times[m], 50)} | {np.median(its[m]):.0f} |")
    if failures:
        lines += ["", "| seed | obstacles | α | β | status | residual |", "|---|---|---|---|---|---|"]
        for f in failures:
            lines.append(
                f"| {f['seed']} | {f['obstacles']} | {f['alpha']:.3f} | {f['beta']:.3f} | {f['status']} "
                f"| {f['residual']:.2e} |"
            )
    return "\n".join(lines)


def speed_table(result: dict[str, np.ndarray], scenario: int, alpha: float) -> str:
    """Markdown table of (b)."""
    mcp, qr, ipopt = result["mcp"], result["qr"], result["ipopt"]
    lines = [
        f"Scenario {scenario}, α = β = {alpha}: {mcp.size} warm steps (cold solves: {result['cold'].size}, "
        f"median {_ms(result['cold'], 50)} ms)",
        "",
        "| solver | median [ms] | p95 [ms] | p99 [ms] | max [ms] | iterations median |",
        "|---|---|---|---|---|---|",
        f"| MCP (auto, warm) | {_ms(mcp, 50)} | {_ms(mcp, 95)} | {_ms(mcp, 99)} | {_ms(mcp, 100)} "
        f"| {np.median(result['mcp_iterations']):.0f} |",
        f"| MCP with CasADi's sparse QR (warm) | {_ms(qr, 50)} | {_ms(qr, 95)} | {_ms(qr, 99)} | {_ms(qr, 100)} "
        f"| {np.median(result['mcp_iterations']):.0f} |",
        f"| IPOPT weighted NLP (warm) | {_ms(ipopt, 50)} | {_ms(ipopt, 95)} | {_ms(ipopt, 99)} | {_ms(ipopt, 100)} "
        f"| {np.median(result['ipopt_iterations']):.0f} |",
        "",
        f"Median ratio IPOPT / MCP: {np.median(ipopt) / np.median(mcp):.1f}×; per-step ratio median "
        f"{np.median(ipopt / mcp):.1f}×. Median ratio QR / LU: {np.median(qr) / np.median(mcp):.2f}×; per-step "
        f"ratio median {np.median(qr / mcp):.2f}×.",
    ]
    return "\n".join(lines)


def main() -> None:
    """Parse the flags, run (a) and (b), print Markdown."""
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--instances", type=int, default=1024)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--scenario", type=int, default=2)
    parser.add_argument("--alpha", type=float, default=0.05)
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--skip-cold", action="store_true")
    parser.add_argument("--skip-speed", action="store_true")
    parser.add_argument("--linear-solver", default="lu", help="linear solver of the cold table (lu or qr)")
    args = parser.parse_args()
    print(f"Machine: {machine_label()}.\n")
    if not args.skip_cold:
        print(f"## Cold-start robustness (linear solver: {args.linear_solver})\n")
        print(robustness_table(robustness(args.instances, args.seed, args.linear_solver)))
        print(f"\n## Cold-start robustness (linear solver: {args.linear_solver}), without the obstacle screening\n")
        print(robustness_table(robustness(args.instances, args.seed, args.linear_solver, screen=False)))
    if not args.skip_speed:
        records, metrics, stats = record_closed_loop(args.scenario, args.alpha)
        print("\n## Closed-loop warm-start speed\n")
        print(speed_table(speed(records, args.alpha, args.repeats), args.scenario, args.alpha))
        summary = stats.summary()
        print(f"\nClosed loop: reached goal {metrics['reached_goal']:.0f}, steps {summary['steps']}, failures "
              f"{summary['failures']}, cold restarts {summary['cold_restarts']}, fallbacks {summary['fallbacks']}, "
              f"unrecovered {summary['unrecovered']}.")  # fmt: skip


if __name__ == "__main__":
    main()
