"""Benchmark of the Newton systems' linear solver: the project's sparse LU against CasADi's code-generated sparse QR.

The matrices are the semismooth Newton matrices ``H + δI_B`` of the payload game (``experts.mcp.semismooth``):

- **closed loop:** scenario 2 at α = β = 0.05 driven by ``GNEExpert.paper("both")`` (n = 380); for every warm step the
  matrix at the warm start and the matrix at the step's solution (the first and the last system of a solve);
- **closed loop, across steps:** the same run; the matrix at the previous step's solution and the matrix at this
  step's warm start (the pivot order the expert hands from one solve to the next);
- **random:** ``--instances`` cold instances of ``scripts/bench_expert.py`` with three obstacle slots (n = 600);
  the matrix at the solution and the matrix at the solution of the same instance with α and β raised by 0.01
  (solved warm from the first).

For each pair (first, second) it times, best of ``--repeats``:

- ``factor``: the LU factorisation of ``first`` from scratch with its solve (what every solve's first Newton
  iteration pays);
- ``refactor``: the LU of ``second`` refactorised with the pivots of ``first`` (what later iterations pay; a
  rejected refactorisation falls back to a factorisation, and the time includes it);
- ``qr``: CasADi's sparse QR solve of ``second`` (the plugin the solver used before, compiled the same way).

It reports the medians, their ratios, how often a refactorisation was rejected, the fill and the largest normwise
backward error ``‖Ax − b‖∞ / (‖A‖∞‖x‖∞)`` of each solver (random right-hand sides). Usage::

    python scripts/bench_linear.py [--instances 200] [--repeats 20]
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path
from typing import Any

import casadi as ca
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from bench_expert import cold_instance, record_closed_loop  # type: ignore[import-not-found]

from experts.experiment.version import machine_label
from experts.game import build_game, game_solver, solve_game
from experts.mcp.kernels import Kernel, compile_kernels
from experts.mcp.lu import PluginSolver, SparseLU, load_library
from experts.mcp.semismooth import build_semismooth_functions


class Systems:
    """The Newton matrix of one game structure at any ``(z, p)``, with an LU and a QR bound to it."""

    def __init__(self, key: tuple[int, int, int, bool]) -> None:
        solver = game_solver(key)
        self.problem, n = solver.problem, solver.problem.n
        funs = build_semismooth_functions(self.problem, solver.config, "qr")
        wanted = {"newton_system": funs["newton_system"], "newton_system_linsol": funs["newton_system_linsol"]}
        compiled = compile_kernels(wanted, None) or wanted
        self.z, self.p, self.reg = np.zeros(n), np.zeros(self.problem.n_param), np.array([solver.config.regularization])
        self.system = Kernel(compiled["newton_system"], [self.z, self.p, self.reg])
        self.values, self.rhs = np.zeros(len(self.system.out[0])), np.zeros(n)
        library = load_library()
        if library is None:
            raise SystemExit("gcc is needed for the sparse LU")
        self.pattern = compiled["newton_system"].sparsity_out(0)
        self.lu = SparseLU(self.pattern, self.values, self.rhs, library)
        self.qr_rhs = np.zeros(n)
        self.qr = PluginSolver(compiled["newton_system_linsol"], self.values, self.qr_rhs)

    def matrix(self, z: np.ndarray, p: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(values of H + δI_B, Φ)`` at ``(z, p)``."""
        self.z[:], self.p[:] = z, p
        self.system()
        return self.system.out[0].copy(), self.system.out[1].copy()

    def dense(self, values: np.ndarray) -> np.ndarray:
        """The matrix with nonzeros ``values`` as a dense array."""
        return np.asarray(ca.DM(self.pattern, values).full())


def _best(fun: Any, repeats: int, *args: Any) -> float:
    """Best of ``repeats`` wall times of ``fun(*args)``, each of which returns the time it measured itself."""
    return min(fun(*args) for _ in range(repeats))


def _factor(systems: Systems, first: np.ndarray) -> float:
    systems.values[:] = first
    systems.lu.reset()
    systems.rhs[:] = 1.0
    start = time.perf_counter()
    systems.lu.solve()
    return time.perf_counter() - start


def _refactor(systems: Systems, first: np.ndarray, second: np.ndarray, rhs: np.ndarray) -> float:
    _factor(systems, first)  # the pivots of `first`
    systems.values[:] = second
    systems.rhs[:] = rhs
    start = time.perf_counter()
    systems.lu.solve()
    return time.perf_counter() - start


def _qr(systems: Systems, second: np.ndarray, rhs: np.ndarray) -> float:
    systems.values[:] = second
    systems.qr_rhs[:] = rhs
    start = time.perf_counter()
    systems.qr.solve()
    return time.perf_counter() - start


def measure(systems: Systems, pairs: list[tuple[np.ndarray, ...]], repeats: int) -> dict[str, Any]:
    """Time factor, refactor and QR on each ``(first values, second values)`` with a random right-hand side."""
    times: dict[str, list[float]] = {"factor": [], "refactor": [], "qr": []}
    rejected, residual, fills = 0, {"lu": 0.0, "qr": 0.0}, []
    rng = np.random.default_rng(0)
    for first, second in pairs:
        rhs = rng.standard_normal(systems.problem.n)
        times["factor"].append(_best(_factor, repeats, systems, first))
        fills.append(systems.lu.fill)
        before = systems.lu.counts["factor"]
        times["refactor"].append(_best(_refactor, repeats, systems, first, second, rhs))
        rejected += systems.lu.counts["factor"] - before > repeats  # factorisations beyond those of `first`
        times["qr"].append(_best(_qr, repeats, systems, second, rhs))
        matrix = systems.dense(second)
        for name, solution in (("lu", systems.rhs), ("qr", systems.qr_rhs)):
            error = np.abs(matrix @ solution - rhs).max() / (np.abs(matrix).sum(1).max() * np.abs(solution).max())
            residual[name] = max(residual[name], float(error))
    return {"times": {k: np.array(v) for k, v in times.items()}, "rejected": rejected, "pairs": len(pairs),
            "fill": int(np.median(fills)), "residual": residual}  # fmt: skip


def closed_loop_pairs(
    systems: Systems, records: list[dict[str, Any]], *, across: bool = False
) -> list[tuple[np.ndarray, ...]]:
    """(matrix at the warm start, matrix at the solution) of every warm step.

    With ``across``: (matrix at the previous step's solution, matrix at this step's warm start).
    """
    pairs = []
    for previous, record in zip([None, *records[:-1]], records, strict=True):
        if record["warm"] is None:
            continue
        warm, _ = systems.matrix(np.asarray(record["warm"]), record["p"])
        if across:
            last, _ = systems.matrix(previous["solution"].z, previous["p"])  # type: ignore[index]
            pairs.append((last, warm))
        else:
            pairs.append((warm, systems.matrix(record["solution"].z, record["p"])[0]))
    return pairs


def random_pairs(systems: Systems, instances: int) -> list[tuple[np.ndarray, ...]]:
    """(matrix at the solution, matrix at the solution with α, β + 0.01) of the instances where both converge."""
    pairs = []
    for index in range(instances):
        scenario, alpha, beta = cold_instance(0, index)
        args = (scenario.initial_state(), scenario.targets(3.0), scenario.obstacles)
        solution = solve_game(*args, alpha, beta, max_obstacles=3, second_order=False)
        nearby = solve_game(*args, alpha + 0.01, beta + 0.01, max_obstacles=3, warm_start=solution)
        if solution.converged and nearby.converged:
            first, _ = systems.matrix(solution.z, solution.parameters)
            second, _ = systems.matrix(nearby.z, nearby.parameters)
            pairs.append((first, second))
    return pairs


def table(rows: list[tuple[str, int, dict[str, Any]]]) -> str:
    """Markdown table of the measurements."""
    lines = [
        "| matrices | n | pairs | fill of L + U | LU factor [µs] | LU refactor [µs] | QR [µs] "
        "| QR / refactor | QR / factor | refactor rejected | largest backward error LU / QR |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for name, n, m in rows:
        t = {k: 1e6 * float(np.median(v)) for k, v in m["times"].items()}
        lines.append(
            f"| {name} | {n} | {m['pairs']} | {m['fill']} | {t['factor']:.1f} | {t['refactor']:.1f} | {t['qr']:.1f} "
            f"| {t['qr'] / t['refactor']:.2f}× | {t['qr'] / t['factor']:.2f}× | {m['rejected']} "
            f"| {m['residual']['lu']:.1e} / {m['residual']['qr']:.1e} |"
        )
    return "\n".join(lines)


def main() -> None:
    """Parse the flags, measure both sets, print Markdown."""
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--instances", type=int, default=200)
    parser.add_argument("--repeats", type=int, default=20)
    args = parser.parse_args()
    records, _, _ = record_closed_loop(2, 0.05)
    rows = []
    for name, key, pairs_of in (
        ("closed loop, scenario 2", records[0]["solution"].structure.key, lambda s: closed_loop_pairs(s, records)),
        (
            "closed loop, across steps",
            records[0]["solution"].structure.key,
            lambda s: closed_loop_pairs(s, records, across=True),
        ),
        ("random instances, 3 obstacle slots", build_game(10, 3, 10).key, lambda s: random_pairs(s, args.instances)),
    ):
        systems = Systems(key)
        rows.append((name, systems.problem.n, measure(systems, pairs_of(systems), args.repeats)))
    print(f"Machine: {machine_label()}.\n")
    print(table(rows))


if __name__ == "__main__":
    main()
