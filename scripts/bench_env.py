"""Benchmark: environment step time against mpe2's simple_spread_v3 (N=3, continuous actions), same run.

Usage::

    python scripts/bench_env.py [--steps 20000] [--repeats 5]

Both environments run 100-step episodes with pre-sampled random actions (failures are made non-terminal in
ours so that episodes are as long as mpe2's); resets are included in the timing, amortised over the episode.
The result is printed as a Markdown table with the ratio to mpe2, which is what the README quotes.
"""

from __future__ import annotations

import argparse
import platform
import time
import warnings

import numpy as np

from hrc_env import TaskConfig, payload_carry_v0
from hrc_env.envs.robot import PayloadCarryRobotEnv
from hrc_env.humans import GoalSeekingHuman


def time_parallel(env, steps: int, seed: int = 0) -> float:
    """Mean seconds per ``step`` of a PettingZoo parallel env under random actions (resets included)."""
    rng = np.random.default_rng(seed)
    env.reset(seed=seed)
    agents = list(env.possible_agents)
    shapes = {a: env.action_space(a).shape for a in agents}
    low = {a: env.action_space(a).low for a in agents}
    high = {a: env.action_space(a).high for a in agents}
    actions = [{a: rng.uniform(low[a], high[a], shapes[a]).astype(np.float32) for a in agents} for _ in range(1000)]
    start = time.perf_counter()
    for k in range(steps):
        env.step(actions[k % 1000])
        if not env.agents:
            env.reset()
    return (time.perf_counter() - start) / steps


def time_gym(env, steps: int, seed: int = 0) -> float:
    """Mean seconds per ``step`` of a Gymnasium env under random actions (resets included)."""
    rng = np.random.default_rng(seed)
    env.reset(seed=seed)
    actions = rng.uniform(-1, 1, (1000, 2)).astype(np.float32)
    start = time.perf_counter()
    for k in range(steps):
        _, _, term, trunc, _ = env.step(actions[k % 1000])
        if term or trunc:
            env.reset()
    return (time.perf_counter() - start) / steps


def main() -> None:
    """Run the comparison and print a Markdown table."""
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--steps", type=int, default=20000)
    parser.add_argument("--repeats", type=int, default=5)
    args = parser.parse_args()
    from mpe2 import simple_spread_v3

    config = TaskConfig(terminate_on_collision=False, terminate_on_drop=False)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        mpe = simple_spread_v3.parallel_env(N=3, continuous_actions=True, max_cycles=100)
    ours = payload_carry_v0.parallel_env(scenario=None, config=config)
    gym_env = PayloadCarryRobotEnv(scenario=None, config=config, human=GoalSeekingHuman())
    results: dict[str, list[float]] = {"mpe2 simple_spread_v3 (parallel)": [], "payload_carry_v0 (parallel)": [],
                                       "PayloadCarry-v0 (gym, goal-seeking human)": []}  # fmt: skip
    for r in range(args.repeats):  # interleaved so that machine noise hits all three alike
        results["mpe2 simple_spread_v3 (parallel)"].append(time_parallel(mpe, args.steps, r))
        results["payload_carry_v0 (parallel)"].append(time_parallel(ours, args.steps, r))
        results["PayloadCarry-v0 (gym, goal-seeking human)"].append(time_gym(gym_env, args.steps, r))
    baseline = float(np.median(results["mpe2 simple_spread_v3 (parallel)"]))
    print(f"{platform.processor() or platform.machine()}, Python {platform.python_version()}, "
          f"{args.steps} steps x {args.repeats} repeats, medians\n")  # fmt: skip
    print("| environment | µs / step | speed-up vs mpe2 |")
    print("|---|---:|---:|")
    for name, values in results.items():
        median = float(np.median(values))
        print(f"| {name} | {median * 1e6:.1f} | {baseline / median:.1f}× |")


if __name__ == "__main__":
    main()
