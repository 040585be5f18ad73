"""The MCP solver on the payload game's own MCP: the instances that separate the methods, warm starts, budgets."""

from __future__ import annotations

import shutil

import numpy as np
import pytest

from experts.mcp import MCPSolver, MCPStatus, SolverConfig
from tests.experts.mcp.test_solver import METHODS, TOL, assert_solution

GAME_OPTIONS = SolverConfig(codegen=False)


def _cold_game(index: int) -> tuple[object, np.ndarray]:
    from experts.game.structure import build_game
    from hrc_env.scenarios import random_scenario

    structure = build_game(10, 3, 10)
    rng = np.random.default_rng([0, index])  # the seeds of scripts/bench_expert.py
    scenario = random_scenario(rng)
    alpha, beta = rng.uniform(0.05, 0.95, 2)
    p = structure.parameters(scenario.initial_state(), scenario.targets(3.0), scenario.obstacles, alpha, beta)
    return structure, p


@pytest.fixture(scope="module")
def game_solvers() -> dict[str, MCPSolver]:
    from experts.game.structure import build_game

    problem = build_game(10, 3, 10).problem
    return {method: MCPSolver(problem, SolverConfig(codegen=False, method=method)) for method in METHODS}


@pytest.mark.parametrize(
    "index",
    [3, 13, 87, 130, 233],  # cold failures of the semismooth method; 130: LICQ fails (a speed disc implied by
)  # three saturated acceleration discs); 233 needs the proximal retry
def test_cold_game_instances_that_semismooth_newton_fails(index: int, game_solvers: dict[str, MCPSolver]) -> None:
    structure, p = _cold_game(index)
    z0 = structure.initial_guess(p)  # type: ignore[attr-defined]
    assert not game_solvers["semismooth"].solve(p, z0, warm=False).converged
    result = game_solvers["auto"].solve(p, z0, warm=False)
    assert_solution(result)
    bounded = np.isfinite(structure.problem.lower)  # type: ignore[attr-defined]  # slack and inequality multipliers
    assert np.all(result.z[bounded] >= -1e-12)


def test_game_warm_start_is_cheaper_than_cold_and_agrees(game_solvers: dict[str, MCPSolver]) -> None:
    structure, p = _cold_game(1)
    solver = game_solvers["auto"]
    cold = solver.solve(p, structure.initial_guess(p), warm=False)  # type: ignore[attr-defined]
    assert_solution(cold)
    again = solver.solve(p, cold.z, warm=True)
    assert_solution(again)
    assert again.iterations == 0
    nudged = solver.solve(p, cold.z + 1e-6, warm=True)
    assert_solution(nudged)
    assert nudged.iterations <= 5 < cold.iterations
    np.testing.assert_allclose(nudged.primal, cold.primal, atol=1e-5)
    interior = game_solvers["interior"].solve(p, structure.initial_guess(p))  # type: ignore[attr-defined]
    assert_solution(interior)
    np.testing.assert_allclose(interior.primal, cold.primal, atol=1e-5)  # the same equilibrium (same path)


def test_capped_warm_semismooth_hands_over_to_the_interior_point(game_solvers: dict[str, MCPSolver]) -> None:
    """``warm_semismooth_iter``: a warm start that semismooth Newton cannot finish goes on by the interior point."""
    structure, p = _cold_game(3)  # semismooth Newton fails from this guess (see above)
    z0 = structure.initial_guess(p)  # type: ignore[attr-defined]
    problem = structure.problem  # type: ignore[attr-defined]
    capped = MCPSolver(problem, SolverConfig(codegen=False, warm_semismooth_iter=2)).solve(p, z0, warm=True)
    assert_solution(capped)
    interior = game_solvers["interior"].solve(p, z0)
    assert_solution(interior)
    # the interior phase starts from the same guess, so it follows the interior point's own path
    np.testing.assert_allclose(capped.primal, interior.primal, atol=1e-6)
    assert interior.iterations + 2 <= capped.iterations <= interior.iterations + 3  # (+1 if the polish ran)


def test_cold_semismooth_iter_zero_starts_with_the_interior_point(game_solvers: dict[str, MCPSolver]) -> None:
    """``cold_semismooth_iter=0``: no semismooth attempt first, so a cold ``auto`` solve is the interior point's."""
    structure, p = _cold_game(1)
    z0 = structure.initial_guess(p)  # type: ignore[attr-defined]
    problem = structure.problem  # type: ignore[attr-defined]
    direct = MCPSolver(problem, SolverConfig(codegen=False, cold_semismooth_iter=0)).solve(p, z0, warm=False)
    interior = game_solvers["interior"].solve(p, z0)
    assert_solution(direct)
    assert direct.iterations == interior.iterations
    np.testing.assert_array_equal(direct.z, interior.z)
    leading = game_solvers["auto"].solve(p, z0, warm=False)  # the default tries 25 semismooth iterations first
    assert_solution(leading)
    assert leading.iterations != direct.iterations


def test_game_cold_solve_is_deterministic(game_solvers: dict[str, MCPSolver]) -> None:
    structure, p = _cold_game(3)
    z0 = structure.initial_guess(p)  # type: ignore[attr-defined]
    a, b = game_solvers["auto"].solve(p, z0, warm=False), game_solvers["auto"].solve(p, z0, warm=False)
    assert np.array_equal(a.z, b.z) and a.iterations == b.iterations and a.status is b.status


@pytest.mark.skipif(shutil.which("gcc") is None, reason="gcc not available")
def test_production_game_solver_is_compiled_and_converges_cold_and_warm() -> None:
    """The default options (compiled kernels, on-disk cache): the path the expert runs, cold then warm."""
    from experts.game import game_solver, solve_game
    from hrc_env.scenarios import random_scenario

    rng = np.random.default_rng([0, 3])
    scenario = random_scenario(rng)
    alpha, beta = rng.uniform(0.05, 0.95, 2)
    targets = scenario.targets(3.0)
    cold = solve_game(scenario.initial_state(), targets, scenario.obstacles, alpha, beta, max_obstacles=3)
    assert game_solver(cold.structure.key).compiled
    for solution in (cold, solve_game(
        np.concatenate([cold.positions[:, 1], cold.velocities[:, 1]], axis=1), targets, scenario.obstacles, alpha,
        beta, max_obstacles=3, warm_start=cold.shifted(),
    )):  # fmt: skip
        assert solution.converged and solution.residual <= TOL
        assert solution.stationarity <= 10 * TOL and solution.feasibility <= 10 * TOL
        assert solution.complementarity <= 10 * TOL


@pytest.mark.skipif(shutil.which("gcc") is None, reason="gcc not available")
def test_cold_solves_refactorise_with_the_structures_cold_pivots() -> None:
    """The pivots of a fixed cold start save the first factorisation of other cold starts, at the same solution."""
    from experts.game import game_solver
    from experts.game.solve import cold_pivots

    solved = 0
    for index in range(6):
        structure, p = _cold_game(index)
        solver = game_solver(structure.key)
        pivots = cold_pivots(structure.key)
        assert pivots is not None and pivots is cold_pivots(structure.key)  # computed once per structure
        linear, start = solver._semismooth_newton.linear, structure.initial_guess(p)
        before = linear.counts["factor"]
        fresh = solver.solve(p, start)
        between = linear.counts["factor"]
        reused = solver.solve(p, start, pivots=pivots)
        after = linear.counts["factor"]
        assert fresh.converged and reused.converged
        if fresh.iterations == reused.iterations <= 25:  # semismooth Newton alone: the first factorisation saved
            assert after - between == between - before - 1, (index, before, between, after)
            solved += 1
        np.testing.assert_allclose(reused.z[: structure.n_primal], fresh.z[: structure.n_primal], atol=1e-7)
    assert solved >= 3
    assert cold_pivots(structure.key, SolverConfig(codegen=False)) is None  # no sparse LU without gcc builds


@pytest.mark.slow
def test_cold_robustness_on_200_random_games(game_solvers: dict[str, MCPSolver]) -> None:
    failures = []
    for index in range(200):
        structure, p = _cold_game(index)
        result = game_solvers["auto"].solve(p, structure.initial_guess(p), warm=False)  # type: ignore[attr-defined]
        if not result.converged:
            failures.append(index)
    assert len(failures) <= 1, failures


def test_a_time_limit_stops_the_solve_with_a_status(game_solvers: dict[str, MCPSolver]) -> None:
    structure, p = _cold_game(233)  # needs the proximal retry: hundreds of iterations
    z0 = structure.initial_guess(p)  # type: ignore[attr-defined]
    unlimited = game_solvers["auto"].solve(p, z0, warm=False)
    limited = game_solvers["auto"].solve(p, z0, warm=False, time_limit=1e-4)
    assert limited.status is MCPStatus.TIME_LIMIT and not limited.converged
    assert limited.iterations < unlimited.iterations
    assert np.all(np.isfinite(limited.z))
    ample = game_solvers["auto"].solve(p, z0, warm=False, time_limit=60.0)
    assert ample.converged and ample.iterations == unlimited.iterations  # a generous limit changes nothing


@pytest.mark.parametrize("bad", [0.0, -1.0, float("inf"), float("nan"), True, "1"])
def test_time_limit_must_be_positive_and_finite(bad: object, game_solvers: dict[str, MCPSolver]) -> None:
    _, p = _cold_game(1)
    with pytest.raises(ValueError, match="time_limit must be in \\(0, inf\\)"):
        game_solvers["auto"].solve(p, time_limit=bad)  # type: ignore[arg-type]


def test_a_failed_polish_hands_over_to_semismooth_newton_before_the_interior_point_resumes(
    game_solvers: dict[str, MCPSolver],
) -> None:
    """Instance 19: the interior point reaches ``ip_switch`` and the polish fails. Five semismooth iterations from
    its iterate then finish, where the resumed interior point runs its whole budget; both end at the same
    equilibrium."""
    structure, p = _cold_game(19)
    z0 = structure.initial_guess(p)  # type: ignore[attr-defined]
    problem = structure.problem  # type: ignore[attr-defined]
    resumed = MCPSolver(problem, SolverConfig(codegen=False, ip_handover_iter=0)).solve(p, z0, warm=False)
    handed = game_solvers["auto"].solve(p, z0, warm=False)
    assert_solution(resumed)
    assert_solution(handed)
    assert handed.iterations + 100 <= resumed.iterations
    np.testing.assert_allclose(handed.primal, resumed.primal, atol=1e-5)
    with pytest.raises(ValueError, match="ip_handover_iter"):
        SolverConfig(ip_handover_iter=-1)
