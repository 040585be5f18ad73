"""Micro-benchmark of :class:`experts.mcp.solver.MCPSolver` on a synthetic two-player receding-horizon game.

The problem mimics the project's game MCP (it does not import ``experts.game.structure``): two players with planar
double-integrator trajectories over ``N`` steps, speed and acceleration discs as squared-norm
inequalities, a shared payload distance band relaxed by a robot slack ``s ≥ 0`` and obstacle clearance at
sampled payload points; the KKT conditions of both players are stacked into one MCP (non-normalised:
each player has its own multipliers of the shared constraints). Cold solves start from the solver's
default ``z0``; warm solves run a closed loop — apply the first input, shift primal and dual by one step,
re-solve — exactly like the receding-horizon expert.

Usage::

    python scripts/bench_mcp.py --instances 200 --warm-steps 20
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import casadi as ca
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from experts.mcp import MCPProblem, MCPResult, MCPSolver, RowKind, SolverConfig


@dataclass(frozen=True)
class GameSpec:
    """Size and physics of the synthetic game (defaults follow ``hrc_env.config.TaskConfig``)."""

    horizon: int = 10
    dt: float = 0.1
    length: float = 3.0
    band: float = 0.05
    v_max: tuple[float, float] = (1.5, 3.0)
    a_max: tuple[float, float] = (5.0, 25.0)
    lambda_a: float = 0.1
    lambda_s: float = 1e3
    n_obstacles: int = 3
    n_samples: int = 1


@dataclass(frozen=True)
class GameLayout:
    """Index bookkeeping of the game MCP (``z = [primal_h, primal_r, slack, duals...]``)."""

    spec: GameSpec
    problem: MCPProblem
    n_player: int
    """Primal entries per player: ``N`` stacked ``(px, py, vx, vy, ax, ay)``."""


def _player_lagrangian_blocks(spec: GameSpec, states, inputs, x0, target, who):  # type: ignore[no-untyped-def]
    """Cost, dynamics residuals and private inequalities of one player."""
    cost, dyn, ineq = 0, [], []
    pos, vel = x0[:2], x0[2:]
    for k in range(spec.horizon):
        acc = inputs[k]
        nxt_pos, nxt_vel = pos + spec.dt * vel + 0.5 * spec.dt**2 * acc, vel + spec.dt * acc
        dyn += [states[k][:2] - nxt_pos, states[k][2:] - nxt_vel]
        pos, vel = states[k][:2], states[k][2:]
        cost += ca.sumsqr(pos - target) + spec.lambda_a * ca.sumsqr(acc)
        ineq += [spec.v_max[who] ** 2 - ca.sumsqr(vel), spec.a_max[who] ** 2 - ca.sumsqr(acc)]
    return cost, ca.vertcat(*dyn), ca.vertcat(*ineq)


def build_game(spec: GameSpec = GameSpec()) -> GameLayout:
    """Build the KKT MCP of the synthetic game.

    Parameters ``p = [x0_h (4), x0_r (4), target_h (2), target_r (2), obstacles (3K: cx, cy, r)]``.
    """
    N, K = spec.horizon, spec.n_obstacles
    p = ca.SX.sym("p", 12 + 3 * K)
    prim = [ca.SX.sym(f"w{i}", 6 * N) for i in range(2)]
    slack = ca.SX.sym("s", N)
    states = [[w[6 * k : 6 * k + 4] for k in range(N)] for w in prim]
    inputs = [[w[6 * k + 4 : 6 * k + 6] for k in range(N)] for w in prim]
    blocks = [
        _player_lagrangian_blocks(spec, states[i], inputs[i], p[4 * i : 4 * i + 4], p[8 + 2 * i : 10 + 2 * i], i)
        for i in range(2)
    ]
    shared = []
    for k in range(N):
        xh, xr = states[0][k][:2], states[1][k][:2]
        r2 = ca.sumsqr(xh - xr)
        shared += [r2 - (spec.length - spec.band) ** 2 + slack[k], (spec.length + spec.band) ** 2 + slack[k] - r2]
        for j in range(K):
            centre, radius = p[12 + 3 * j : 14 + 3 * j], p[14 + 3 * j]
            for c in np.linspace(0.0, 1.0, spec.n_samples + 1):
                shared.append(ca.sumsqr(c * xh + (1 - c) * xr - centre) - radius**2)
    g_shared = ca.vertcat(*shared)
    mu = [ca.SX.sym(f"mu{i}", blocks[i][1].shape[0]) for i in range(2)]
    lam = [ca.SX.sym(f"lam{i}", blocks[i][2].shape[0]) for i in range(2)]
    gam = [ca.SX.sym(f"gam{i}", g_shared.shape[0]) for i in range(2)]
    rows, kinds = [], []
    for i in range(2):
        cost = blocks[i][0] + (spec.lambda_s * ca.sumsqr(slack) if i == 1 else 0)
        lagr = cost - ca.dot(mu[i], blocks[i][1]) - ca.dot(lam[i], blocks[i][2]) - ca.dot(gam[i], g_shared)
        rows.append(ca.gradient(lagr, prim[i]))
        kinds += [RowKind.STATIONARITY] * prim[i].shape[0]
        if i == 1:
            rows.append(ca.gradient(lagr, slack))
            kinds += [RowKind.COMPLEMENTARITY] * N
    for i in range(2):
        rows += [blocks[i][1], blocks[i][2], g_shared]
        kinds += [RowKind.EQUALITY] * mu[i].shape[0]
        kinds += [RowKind.COMPLEMENTARITY] * (lam[i].shape[0] + gam[i].shape[0])
    z = ca.vertcat(prim[0], prim[1], slack, mu[0], lam[0], gam[0], mu[1], lam[1], gam[1])
    n_primal = 12 * N + N
    kind_arr = np.array(kinds)
    lower = np.where(kind_arr == RowKind.COMPLEMENTARITY, 0.0, -np.inf)
    problem = MCPProblem(
        z=z,
        p=p,
        F=ca.vertcat(*rows),
        lower=lower,
        upper=np.full(z.shape[0], np.inf),
        row_kind=kind_arr,
        n_primal=n_primal,
    )
    return GameLayout(spec=spec, problem=problem, n_player=6 * N)


def sample_parameters(rng: np.random.Generator, spec: GameSpec = GameSpec()) -> np.ndarray:
    """A random feasible scenario: both at rest on the band, obstacles near the route, clear of both poses."""
    d = spec.length
    human = rng.uniform(-3.0, 3.0, 2)
    heading0, direction, heading_f = rng.uniform(-math.pi, math.pi, 3)
    robot = human + d * np.array([math.cos(heading0), math.sin(heading0)])
    target_h = human + rng.uniform(4.0, 10.0) * np.array([math.cos(direction), math.sin(direction)])
    target_r = target_h + d * np.array([math.cos(heading_f), math.sin(heading_f)])
    obstacles = np.tile([1e3, 1e3, 0.1], spec.n_obstacles)  # far away: inactive
    start_mid, goal_mid = 0.5 * (human + robot), 0.5 * (target_h + target_r)
    for j in range(int(rng.integers(0, spec.n_obstacles + 1))):
        while True:
            centre = start_mid + rng.uniform(0.2, 0.8) * (goal_mid - start_mid) + rng.normal(0.0, 1.0, 2)
            radius = rng.uniform(0.3, 0.8)
            if min(_segment_clearance(a, b, centre) for a, b in ((human, robot), (target_h, target_r))) > radius + 0.3:
                obstacles[3 * j : 3 * j + 3] = (*centre, radius)
                break
    return np.r_[human, 0.0, 0.0, robot, 0.0, 0.0, target_h, target_r, obstacles]


def _segment_clearance(a: np.ndarray, b: np.ndarray, point: np.ndarray) -> float:
    t = np.clip(np.dot(point - a, b - a) / np.dot(b - a, b - a), 0.0, 1.0)
    return float(np.linalg.norm(a + t * (b - a) - point))


def initial_guess(layout: GameLayout, p: np.ndarray) -> np.ndarray:
    """Both players hold their start position at rest; multipliers zero (what a cold expert would pass)."""
    z = np.zeros(layout.problem.n)
    N = layout.spec.horizon
    for i in range(2):
        block = np.zeros((N, 6))
        block[:, :2] = p[4 * i : 4 * i + 2]
        z[i * 6 * N : (i + 1) * 6 * N] = block.ravel()
    return z


def shift(layout: GameLayout, z: np.ndarray) -> np.ndarray:
    """Receding-horizon warm start: every per-step block moves one step earlier, the last is repeated."""
    spec, out, start = layout.spec, z.copy(), 0
    N, per_shared = spec.horizon, 2 + spec.n_obstacles * (spec.n_samples + 1)
    sizes = [6, 6, 1, 4, 2, per_shared, 4, 2, per_shared]  # entries per step of each block of z, in order
    for m in sizes:
        block = z[start : start + N * m].reshape(N, m)
        out[start : start + N * m] = np.vstack([block[1:], block[-1:]]).ravel()
        start += N * m
    return out


def advance(layout: GameLayout, p: np.ndarray, z: np.ndarray) -> np.ndarray:
    """Parameters of the next receding-horizon step: both players move to their planned first state."""
    nxt, n = p.copy(), layout.n_player
    nxt[0:4], nxt[4:8] = z[0:4], z[n : n + 4]
    return nxt


@dataclass
class BenchStats:
    """Times [ms], iterations and successes of one kind of solve."""

    times: list[float]
    iterations: list[int]
    successes: int = 0

    def row(self, label: str) -> str:
        """One Markdown table row."""
        t, it = np.array(self.times), np.array(self.iterations)
        rate = 100.0 * self.successes / max(len(t), 1)
        return (
            f"| {label} | {len(t)} | {rate:.1f} % | {np.median(t):.3f} | {np.percentile(t, 95):.3f} | "
            f"{np.median(it):.0f} | {np.percentile(it, 95):.0f} |"
        )


def _record(stats: BenchStats, result: MCPResult) -> None:
    stats.times.append(1e3 * result.solve_time)
    stats.iterations.append(result.iterations)
    stats.successes += int(result.converged)


def run_benchmark(
    solver: MCPSolver, layout: GameLayout, instances: int, warm_steps: int, seed: int = 0
) -> dict[str, BenchStats]:
    """Cold solves (zeros and hold-position guesses) and a closed loop of warm solves per instance."""
    rng = np.random.default_rng(seed)
    stats = {key: BenchStats([], []) for key in ("cold, z0 = default", "cold, z0 = hold", "warm (shifted)")}
    for _ in range(instances):
        p = sample_parameters(rng, layout.spec)
        _record(stats["cold, z0 = default"], solver.solve(p))
        result = solver.solve(p, initial_guess(layout, p))
        _record(stats["cold, z0 = hold"], result)
        for _ in range(warm_steps):
            if not result.converged:
                break
            p = advance(layout, p, result.z)
            result = solver.solve(p, shift(layout, result.z))
            _record(stats["warm (shifted)"], result)
    return stats


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--instances", type=int, default=200, help="random scenarios (cold solves)")
    parser.add_argument("--warm-steps", type=int, default=20, help="closed-loop warm solves per scenario")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--no-codegen", action="store_true", help="interpret the CasADi kernels")
    args = parser.parse_args(argv)
    layout = build_game()
    start = time.perf_counter()
    solver = MCPSolver(layout.problem, SolverConfig(codegen=not args.no_codegen))
    build = time.perf_counter() - start
    nnz = int(ca.jacobian(layout.problem.F, layout.problem.z).nnz())
    print(
        f"n = {layout.problem.n} (primal {layout.problem.n_primal}), Jacobian nnz = {nnz}, "
        f"build {build:.2f} s, compiled = {solver.compiled}\n"
    )
    stats = run_benchmark(solver, layout, args.instances, args.warm_steps, args.seed)
    print("| solve | count | success | median ms | p95 ms | median iters | p95 iters |")
    print("|---|---|---|---|---|---|---|")
    for label, value in stats.items():
        print(value.row(label))


if __name__ == "__main__":
    main()
