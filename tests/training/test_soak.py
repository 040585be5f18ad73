"""Soak: long runs of the env and the expert keep their memory flat (``-m slow``; the leak detector itself runs
always).

Two measures, each after a warm-up (caches, compiled solvers and the allocator's arenas settle) and a garbage
collection, then again at the end: the resident set size from ``/proc/self/statm`` (the peak RSS of ``resource``
elsewhere), which sees native leaks (CasADi, numpy buffers) but not memory reused from the heap the warm-up freed,
and the Python allocations traced by ``tracemalloc``, which see every Python and numpy object kept alive. Keeping
every observation dict of the env soak grows the RSS by about 70 MiB; keeping every expert solution grows the
traced memory by about 9 MiB but the RSS by only 0.5 MiB (the expert's build freed more than that), so the expert
soak checks both.
"""

import gc
import os
import resource
import tracemalloc
from collections.abc import Callable

import numpy as np
import pytest

RSS_BOUND = 4 * 2**20
"""Largest RSS growth [bytes] a soak accepts after its warm-up."""
TRACED_BOUND = 2**20
"""Largest growth of the traced Python allocations [bytes] a soak accepts after its warm-up."""


def rss() -> int:
    """The resident set size of this process [bytes] (the peak, where there is no ``/proc``)."""
    try:
        with open("/proc/self/statm") as handle:
            return int(handle.read().split()[1]) * os.sysconf("SC_PAGE_SIZE")
    except OSError:
        return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024


def growth(step: Callable[[], object], calls: int, warmup: int, *, trace: bool = True) -> tuple[int, int]:
    """Growth of the RSS and of the traced allocations [bytes] over ``calls`` calls of ``step`` after ``warmup``.

    ``trace=False`` skips ``tracemalloc`` (which slows Python code down about fourfold) and reports 0 for it.
    """
    for _ in range(warmup):
        step()
    gc.collect()
    if trace:
        tracemalloc.start()
    start_rss, start_traced = rss(), tracemalloc.get_traced_memory()[0]
    try:
        for _ in range(calls):
            step()
        gc.collect()
        return rss() - start_rss, tracemalloc.get_traced_memory()[0] - start_traced
    finally:
        tracemalloc.stop()


def check(grown: tuple[int, int], what: str) -> None:
    rss_growth, traced = grown
    assert rss_growth < RSS_BOUND, f"RSS grew by {rss_growth / 2**20:.2f} MiB over {what}"
    assert traced < TRACED_BOUND, f"traced allocations grew by {traced / 2**20:.2f} MiB over {what}"


PROBE = """
import sys
sys.path.insert(0, {root!r})
from tests.training.test_soak import RSS_BOUND, TRACED_BOUND, check, growth
kept = []
rss_growth, traced = growth(lambda: kept.append(bytearray(1000)), 10_000, 100)  # 10 MB kept
assert rss_growth > 2 * RSS_BOUND and traced > 8 * TRACED_BOUND, (rss_growth, traced)
check(growth(lambda: bytearray(1000), 10_000, 100), "the same allocations, freed")
"""


def test_the_measurement_sees_a_leak_and_no_leak():
    """In a fresh process: inside the test session the heap freed by earlier tests can hide a small leak's RSS."""
    import subprocess
    import sys
    from pathlib import Path

    root = str(Path(__file__).resolve().parents[2])
    subprocess.run([sys.executable, "-c", PROBE.format(root=root)], check=True, timeout=120)


@pytest.mark.slow
def test_100k_env_steps_with_random_actions_and_resets_keep_memory_flat():
    from hrc_env import payload_carry_v0

    env = payload_carry_v0.parallel_env()
    rng = np.random.default_rng(0)
    episodes = [0]
    env.reset(seed=0)

    def step() -> None:
        actions = {agent: rng.uniform(-1.0, 1.0, size=2).astype(np.float32) for agent in env.agents}
        _, _, terminations, truncations, _ = env.step(actions)
        if not env.agents or any(terminations.values()) or any(truncations.values()):
            episodes[0] += 1
            env.reset(seed=episodes[0])

    grown = growth(step, 90_000, 10_000, trace=False)  # no freed heap to hide in: the RSS alone sees a leak
    assert episodes[0] > 100  # many resets, not one long episode
    check(grown, "9e4 steps")


@pytest.mark.slow
def test_1000_expert_solves_keep_memory_flat():
    import gymnasium as gym

    from experts import GNEExpert
    from hrc_env import ENV_ID

    env = gym.make(ENV_ID, scenario=3, human="goal_seeking")
    expert = GNEExpert.paper("robot")
    episodes = [0]
    obs, _ = env.reset(seed=0)
    state = [obs]

    def solve() -> None:
        action = expert.act(state[0])
        state[0], _, terminated, truncated, _ = env.step(action.astype(np.float32))
        if terminated or truncated:
            episodes[0] += 1
            expert.reset()
            expert.stats.clear()  # per-solve statistics grow by design; the episode runner clears them too
            state[0], _ = env.reset(seed=episodes[0])

    grown = growth(solve, 900, 100)
    assert expert.stats.steps > 0 and episodes[0] >= 1
    check(grown, "900 solves")
