"""The second-order check: closed-loop equilibria are strict local best responses, and a saddle is caught."""

from __future__ import annotations

import dataclasses

import casadi as ca
import numpy as np
import pytest
import scipy.linalg

from experts.expert import GNEExpert
from experts.game import solve_game
from experts.game.oracles import unilateral_deviation
from experts.game.second_order import second_order
from hrc_env import payload_carry_v0
from hrc_env.scenarios import random_scenario
from tests.experts.game.test_game import _instance, _solve


@pytest.fixture(scope="module")
def closed_loop_sample() -> list:
    """Every 12th converged solve of scenario 2 at α = 0.05 and 0.5, both players driven by the expert."""
    solutions = []
    for alpha in (0.05, 0.5):
        env = payload_carry_v0.parallel_env(scenario=2, alpha=alpha)
        expert = GNEExpert.paper("both")
        obs, _ = env.reset(seed=0)
        step = 0
        while env.agents:
            actions = expert.act(obs["robot"])
            if step % 12 == 0 and expert.solution is not None and expert.solution.converged:
                solutions.append(expert.solution)
            obs, *_ = env.step({"human": actions[0], "robot": actions[1]})
            step += 1
    assert len(solutions) >= 12
    return solutions


def test_closed_loop_equilibria_pass_the_second_order_check_and_the_deviation_oracle(closed_loop_sample) -> None:
    for solution in closed_loop_sample:
        result = second_order(solution)
        assert result.local_equilibrium, result
        for player in (1, 2):  # where the curvature says "local best response", no deviation pays
            dev = unilateral_deviation(solution.structure, solution.z, solution.parameters, player)
            assert dev.improvement <= 1e-8, (player, dev.improvement)


def test_a_large_multiplier_on_the_nonconvex_band_row_is_a_saddle() -> None:
    """Inflating the band's lower-side multiplier gives each player's Lagrangian −2σ curvature along the rotation of
    the payload (the constraint ‖x_1 − x_2‖² ≥ (d − ε)² bounds a nonconvex set): the check must see it."""
    inst = _instance(6, n_obstacles=1)
    sol = _solve(inst, beta=inst["beta"])
    assert second_order(sol).local_equilibrium
    lay = sol.structure.z_layout
    z = np.array(sol.z)
    band = lay.get(z, "band")
    band[:, 0] = 1e4  # the lower rows, at every step
    z[lay.slice("band")] = band.ravel()
    saddle = dataclasses.replace(sol, z=z)
    result = second_order(saddle)
    assert not result.local_equilibrium and min(result.min_eigenvalue) < -1.0


def _cold_instance(index: int) -> tuple:
    """Instance ``index`` of ``scripts/bench_expert.py``'s cold-start set (seed 0)."""
    rng = np.random.default_rng([0, index])
    scenario = random_scenario(rng)
    alpha, beta = rng.uniform(0.05, 0.95, 2)
    return scenario.initial_state(), scenario.targets(3.0), scenario.obstacles, float(alpha), float(beta)


@pytest.mark.parametrize("index", [61, 344])
def test_the_safeguard_replaces_a_cold_saddle_by_a_local_equilibrium(index: int) -> None:
    """Two of the 12 cold instances (of 1024) whose default solve ends at a saddle of the robot's problem."""
    plain = solve_game(*_cold_instance(index), max_obstacles=3, second_order=False)
    assert plain.converged and plain.local_equilibrium is None
    check = second_order(plain)
    assert not check.local_equilibrium and check.min_eigenvalue[1] < 0  # the robot's plan is a saddle ...
    assert unilateral_deviation(plain.structure, plain.z, plain.parameters, 2).improvement > 1e-4  # ... it can gain
    safe = solve_game(*_cold_instance(index), max_obstacles=3)  # cold: checked by default
    assert safe.converged and safe.local_equilibrium is True and second_order(safe).local_equilibrium
    for player in (1, 2):
        assert unilateral_deviation(safe.structure, safe.z, safe.parameters, player).improvement <= 1e-8
    assert safe.iterations > plain.iterations  # the retry's iterations are counted


def test_only_cold_solves_are_checked_by_default() -> None:
    inst = _cold_instance(5)
    cold = solve_game(*inst, max_obstacles=3)
    assert cold.converged and cold.local_equilibrium is True
    assert solve_game(*inst, max_obstacles=3, warm_start=cold).local_equilibrium is None
    assert solve_game(*inst, max_obstacles=3, warm_start=cold, second_order=True).local_equilibrium is True
    assert solve_game(*inst, max_obstacles=3, second_order=False).local_equilibrium is None


def _reference_min_eigenvalue(solution, player: int, active: float = 1e-7) -> tuple[float, int]:
    """The least reduced eigenvalue from the null space of the whole active stack (dynamics included) by SVD,
    with the derivatives from CasADi's own evaluation (not the check's buffers)."""
    from experts.game.second_order import _functions, _own

    s = solution.structure
    z, p = np.asarray(solution.z), solution.parameters
    lay = s.z_layout
    F = s.residual_vector(z, p)
    hessian, dh, dg_own, dg = (np.array(ca.DM(out).full()) for out in _functions(s.key, player)(z, p))
    sigma = np.concatenate([lay.get(z, "band").ravel(), lay.get(z, "obstacle").ravel()])
    lam = lay.get(z, f"lam{player}").ravel()
    weights = p[s.p_layout.slice(f"w{player}")]
    own, bounded = _own(s, player)
    fixed = [i for i in np.flatnonzero(bounded) if z[own[i]] <= active and F[own[i]] > active]
    stack = np.vstack([dh, dg_own[lam > active], dg[weights * sigma > active], np.eye(len(own))[fixed]])
    basis = scipy.linalg.null_space(stack, rcond=1e-10)
    if basis.shape[1] == 0:
        return float("inf"), 0
    return float(np.linalg.eigvalsh(basis.T @ hessian @ basis).min()), basis.shape[1]


@pytest.mark.parametrize("dt", [0.1, 0.05, 0.2])
def test_the_check_equals_a_reference_on_the_whole_active_stack(dt: float) -> None:
    """The check eliminates the linear dynamics first, with a basis it keeps while dt is unchanged; on cold solves
    it must give the null space and the least eigenvalue of a plain SVD of all active rows at once, also when dt
    changes from one solve to the next under the same structure."""
    for index in range(0, 40, 3):
        for step in (dt, 0.1):  # alternate: the kept basis must follow dt
            solution = solve_game(*_cold_instance(index), max_obstacles=3, second_order=False, dt=step)
            result = second_order(solution)
            for player in (1, 2):
                eigenvalue, dimension = _reference_min_eigenvalue(solution, player)
                assert result.null_dimension[player - 1] == dimension
                assert abs(result.min_eigenvalue[player - 1] - eigenvalue) <= 1e-9 * max(1.0, abs(eigenvalue))


def test_the_null_space_takes_the_qr_when_the_rows_are_independent_and_the_svd_when_they_are_not() -> None:
    from experts.game.second_order import _null_space

    rng = np.random.default_rng(0)
    A = rng.standard_normal((13, 30))
    basis = _null_space(A, 30)
    reference = scipy.linalg.null_space(A)
    assert basis.shape == (30, 17)
    np.testing.assert_allclose(basis.T @ basis, np.eye(17), atol=1e-12)
    np.testing.assert_allclose(A @ basis, 0.0, atol=1e-12)
    # the same space: the projectors agree
    np.testing.assert_allclose(basis @ basis.T, reference @ reference.T, atol=1e-12)
    # a repeated row (rank 13 of 14 rows): the QR's last pivot vanishes, the SVD finds the 17-dimensional space
    repeated = np.vstack([A, A[4]])
    basis = _null_space(repeated, 30)
    assert basis.shape == (30, 17)
    np.testing.assert_allclose(repeated @ basis, 0.0, atol=1e-12)
