r"""Benchmark: the environments' step and reset rates against named baselines, measured in one run.

Usage::

    OMP_NUM_THREADS=1 python scripts/bench_env.py [--steps 20000] [--batch 1024] [--repeats 5] \\
        [--out results/bench_env.md]

Three tables, each with ratios to a baseline measured in the same run (repeats interleaved, so that machine
noise hits every row alike; medians reported):

1. Single envs with 100-step episodes (failures non-terminal, so episodes are as long as mpe2's), random
   actions, resets amortised: against mpe2's ``simple_spread_v3`` (N=3, continuous actions).
2. Vector envs of B sub-environments under random actions, resets included: against Gymnasium's native
   ``CartPole-v1`` vector env (``vectorization_mode="vector_entry_point"``). "all-in" rows use the default
   config, where random actions drop the payload within a few steps, so resets are a large part of the
   work: what RL training sees. The single ``hrc_env/PayloadCarry-v1`` env and ``SyncVectorEnv`` of 8 of
   them are the rows the native vector env replaces.
3. Resets of the single envs with random scenarios.

Everything runs on one core: the thread-count variables are set before numpy is imported, and the table
reports process CPU time over wall time (about 1.0 when one core did the work).
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse  # noqa: E402 -- after the thread settings, which numpy reads at import
import platform  # noqa: E402
import time  # noqa: E402
import warnings  # noqa: E402
from collections.abc import Callable  # noqa: E402
from pathlib import Path  # noqa: E402

import gymnasium as gym  # noqa: E402
import numpy as np  # noqa: E402

from experts.experiment.version import machine_label  # noqa: E402
from hrc_env import TaskConfig, payload_carry_v0, payload_carry_v1  # noqa: E402
from hrc_env.envs.robot import PayloadCarryRobotEnv  # noqa: E402
from hrc_env.envs.v1 import PayloadCarryRobotEnvV1  # noqa: E402
from hrc_env.humans import GoalSeekingHuman  # noqa: E402
from hrc_env.registration import ENV_ID_V1  # noqa: E402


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


def time_vector(env, batches: int, seed: int = 0) -> float:
    """Mean seconds per sub-environment step of a Gymnasium vector env (autoreset included)."""
    env.reset(seed=seed)
    env.action_space.seed(seed)
    actions = [env.action_space.sample() for _ in range(50)]
    start = time.perf_counter()
    for k in range(batches):
        env.step(actions[k % 50])
    return (time.perf_counter() - start) / (batches * env.num_envs)


def time_vector_parallel(env, batches: int, seed: int = 0) -> float:
    """Mean seconds per sub-environment step of the batched two-agent env (both agents act)."""
    env.reset(seed=seed)
    rng = np.random.default_rng(seed)
    actions = [{a: rng.uniform(-1, 1, (env.num_envs, 2)) for a in env.possible_agents} for _ in range(50)]
    start = time.perf_counter()
    for k in range(batches):
        env.step(actions[k % 50])
    return (time.perf_counter() - start) / (batches * env.num_envs)


def time_resets(env, resets: int, seed: int = 0) -> float:
    """Mean seconds per ``reset()`` (random scenarios; the first, seeded reset is not timed)."""
    env.reset(seed=seed)
    start = time.perf_counter()
    for _ in range(resets):
        env.reset()
    return (time.perf_counter() - start) / resets


def episode_length(env, steps: int, seed: int = 0) -> float:
    """Mean episode length of a Gymnasium env under random actions [steps]."""
    rng = np.random.default_rng(seed)
    env.reset(seed=seed)
    episodes = 0
    for _ in range(steps):
        _, _, term, trunc, _ = env.step(rng.uniform(-1, 1, 2).astype(np.float32))
        if term or trunc:
            episodes += 1
            env.reset()
    return steps / max(episodes, 1)


def measure(rows: dict[str, Callable[[int], float]], repeats: int) -> dict[str, float]:
    """Median seconds of each row over ``repeats`` interleaved rounds."""
    values: dict[str, list[float]] = {name: [] for name in rows}
    for r in range(repeats):
        for name, run in rows.items():
            values[name].append(run(r))
    return {name: float(np.median(v)) for name, v in values.items()}


def table(title: str, results: dict[str, float], baseline: str, unit: str) -> list[str]:
    """A Markdown table of one block: µs per step and steps per second, with the ratio to ``baseline``."""
    base = results[baseline]
    lines = [f"### {title}", "", f"| environment | µs / {unit} | {unit}s / s | vs {baseline} |", "|---|---:|---:|---:|"]
    for name, seconds in results.items():
        lines.append(f"| {name} | {seconds * 1e6:.2f} | {1 / seconds:,.0f} | {base / seconds:.3g}× |")
    return [*lines, ""]


def main() -> None:
    """Run the three blocks and print (and optionally write) the Markdown report."""
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--steps", type=int, default=20000, help="steps per single-env measurement")
    parser.add_argument("--batch", type=int, default=1024, help="sub-environments B of the vector envs")
    parser.add_argument("--batches", type=int, default=300, help="vector steps per measurement")
    parser.add_argument("--resets", type=int, default=5000, help="resets per reset measurement")
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--out", type=Path, default=None, help="also write the report here")
    args = parser.parse_args()
    from mpe2 import simple_spread_v3

    wall, cpu = time.perf_counter(), time.process_time()
    long = TaskConfig(terminate_on_collision=False, terminate_on_drop=False)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        mpe = simple_spread_v3.parallel_env(N=3, continuous_actions=True, max_cycles=100)
    par_v0, par_v1 = payload_carry_v0.parallel_env(config=long), payload_carry_v1.parallel_env(config=long)
    gym_long_v0 = PayloadCarryRobotEnv(config=long, human=GoalSeekingHuman())
    gym_long_v1 = PayloadCarryRobotEnvV1(config=long, human=GoalSeekingHuman())
    single = {
        "mpe2 simple_spread_v3 (parallel)": lambda r: time_parallel(mpe, args.steps, r),
        "payload_carry_v0 (parallel)": lambda r: time_parallel(par_v0, args.steps, r),
        "payload_carry_v1 (parallel)": lambda r: time_parallel(par_v1, args.steps, r),
        "PayloadCarry-v0 (gym, goal-seeking human)": lambda r: time_gym(gym_long_v0, args.steps, r),
        "PayloadCarry-v1 (gym, goal-seeking human)": lambda r: time_gym(gym_long_v1, args.steps, r),
    }
    B = args.batch
    cartpole = gym.make_vec("CartPole-v1", num_envs=B, vectorization_mode="vector_entry_point")
    vector_all_in = gym.make_vec(ENV_ID_V1, num_envs=B, vectorization_mode="vector_entry_point")
    vector_long = gym.make_vec(ENV_ID_V1, num_envs=B, vectorization_mode="vector_entry_point", config=long)
    two_agents = payload_carry_v1.vector_parallel_env(num_envs=B)
    sync = gym.make_vec(ENV_ID_V1, num_envs=8, vectorization_mode="sync")
    gym_v1 = PayloadCarryRobotEnvV1()
    gym_v0 = PayloadCarryRobotEnv()
    vector = {
        f"CartPole-v1 vector env (B = {B})": lambda r: time_vector(cartpole, args.batches * 4, r),
        f"PayloadCarry-v1 vector env, all-in (B = {B})": lambda r: time_vector(vector_all_in, args.batches, r),
        f"PayloadCarry-v1 vector env, 100-step episodes (B = {B})": lambda r: time_vector(vector_long, args.batches, r),
        f"payload_carry_v1 batched two-agent env, all-in (B = {B})": lambda r: time_vector_parallel(
            two_agents, args.batches, r
        ),
        "PayloadCarry-v1 SyncVectorEnv × 8, all-in": lambda r: time_vector(sync, args.steps // 8, r),
        "PayloadCarry-v1 single env, all-in": lambda r: time_gym(gym_v1, args.steps, r),
        "PayloadCarry-v0 single env, all-in": lambda r: time_gym(gym_v0, args.steps, r),
    }
    resets = {
        "PayloadCarry-v0 reset, random scenario (random_scenario)": lambda r: time_resets(gym_v0, args.resets, r),
        "PayloadCarry-v1 reset, random scenario (sample_scenarios)": lambda r: time_resets(gym_v1, args.resets, r),
    }
    single_results = measure(single, args.repeats)
    vector_results = measure(vector, args.repeats)
    reset_results = measure(resets, args.repeats)
    lengths = {name: episode_length(env, args.steps) for name, env in (("v0", gym_v0), ("v1", gym_v1))}
    wall, cpu = time.perf_counter() - wall, time.process_time() - cpu
    load = os.getloadavg()
    threads = ", ".join(f"{v}={os.environ[v]}" for v in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"))
    lines = [
        "# Environment benchmark",
        "",
        "Generated by `scripts/bench_env.py`; do not edit by hand.",
        "",
        f"* Command: `OMP_NUM_THREADS=1 python scripts/bench_env.py --steps {args.steps} --batch {B} "
        f"--batches {args.batches} --resets {args.resets} --repeats {args.repeats}`",
        f"* Machine: {machine_label()}, Python "
        f"{platform.python_version()}, numpy {np.__version__}, gymnasium {gym.__version__}",
        f"* One core: {threads}; process CPU time / wall time over the run = {cpu / wall:.2f}",
        f"* Load average (1, 5, 15 min) at the end: {load[0]:.2f}, {load[1]:.2f}, {load[2]:.2f}",
        f"* Medians of {args.repeats} interleaved repeats. Mean episode length under random actions, default "
        f"config: v0 {lengths['v0']:.1f} steps, v1 {lengths['v1']:.1f} steps.",
        "",
        *table("Single envs, 100-step episodes (failures non-terminal)", single_results,
               "mpe2 simple_spread_v3 (parallel)", "step"),
        *table(f"Vector envs, random actions, resets included (B = {B}; µs per sub-env step)", vector_results,
               f"CartPole-v1 vector env (B = {B})", "step"),
        *table("Resets of the single env with random scenarios", reset_results,
               "PayloadCarry-v0 reset, random scenario (random_scenario)", "reset"),
    ]  # fmt: skip
    report = "\n".join(lines)
    print(report)
    if args.out is not None:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(report)


if __name__ == "__main__":
    main()
