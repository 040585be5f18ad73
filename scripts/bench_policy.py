"""Inference speed of the learned policy against the expert's solve, measured in the same run.

Single-observation latency (TorchScript on one thread, through the raw module and through the numpy
``act(obs)``; the torch-free numpy export; each of them behind the safety filter of :mod:`experts.safety`),
batched throughput (TorchScript and the numpy export), and the expert's time per action (its receding-horizon
solve, on the same machine, in this process) over closed-loop episodes; prints a Markdown table for the README.

The policy is an MLP or a set policy (:class:`training.set_policy.SetPolicy`), measured alike. Every timing runs
on robot observations of closed-loop episodes of the policy itself (cycled to the number of calls, resampled to
a batch): an MLP's cost does not depend on the values, a set policy's does (on how many obstacles are present,
and its presence flags must be 0 or 1, as the env writes them). For a set policy the numpy ``act(obs)`` is also
timed by the number of obstacles present.

Timings are the best of ``--repeats`` blocks (the machine may be shared: the minimum is the least disturbed
estimate of the code's own cost); the expert's are medians over all its steps. The numpy export's batches use
the BLAS threads numpy was started with (``OPENBLAS_NUM_THREADS``; the table names them).

    python scripts/bench_policy.py --policy results/bc/policy.pt
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time
from collections.abc import Callable
from functools import partial
from pathlib import Path
from typing import Any

import numpy as np
import torch

from experts.experiment.version import machine_label
from experts.safety import SafetyFilter
from hrc_env.observation import N_FIXED, OBSTACLE_FIELDS, obstacle_count
from training.deploy.native import native_policy
from training.deploy.numpy import numpy_policy
from training.deploy.torchscript import TorchPolicy, script
from training.episodes import EpisodeDistribution, EpisodeRunner
from training.policy import AnyPolicy, MLPPolicy, PolicyConfig, load_policy


def per_call(fn: Callable[[], object], calls: int, repeats: int) -> float:
    """Best-of-``repeats`` mean seconds per call of ``fn``."""
    for _ in range(min(calls, 1000)):
        fn()  # warm-up (TorchScript profiles and optimises on the first calls)
    best = float("inf")
    for _ in range(repeats):
        start = time.perf_counter()
        for _ in range(calls):
            fn()
        best = min(best, (time.perf_counter() - start) / calls)
    return best


def expert_times(episodes: int, seed: int, obstacles: tuple[int, int] = (0, 2)) -> tuple[np.ndarray, int]:
    """The expert's per-step solve times over closed-loop episodes (all solves of a step summed)."""
    runner = EpisodeRunner(EpisodeDistribution(obstacles=obstacles))
    times = [runner.run(runner.distribution.draw(seed + k)).act_time for k in range(episodes)]
    runner.close()
    return np.concatenate(times), episodes


def closed_loop_observations(
    controller: Any, episodes: int, seed: int, obstacles: tuple[int, int] = (0, 2)
) -> np.ndarray:
    """Robot observations of ``controller``'s own episodes (the evaluation's scenarios, virtual-target human)."""
    runner = EpisodeRunner(EpisodeDistribution(obstacles=obstacles, humans=(("virtual_target", 1.0),)))
    spec = runner.distribution.draw
    obs = [runner.run(spec(seed + k), controller, label=False).observations[:-1] for k in range(episodes)]
    runner.close()
    return np.concatenate(obs)


def per_obs(fn: Callable[[Any], object], items: list[Any], calls: int, repeats: int) -> float:
    """Best-of-``repeats`` mean seconds per call of ``fn(item)``, ``items`` cycled to ``calls`` calls per block."""
    sequence = [items[i % len(items)] for i in range(calls)]
    for item in sequence[:1000]:
        fn(item)  # warm-up (TorchScript profiles and optimises on the first calls)
    best = float("inf")
    for _ in range(repeats):
        start = time.perf_counter()
        for item in sequence:
            fn(item)
        best = min(best, (time.perf_counter() - start) / calls)
    return best


def describe(policy: AnyPolicy) -> str:
    """``MLP 128×128 (tanh)`` or ``set policy, encoder 64, head 128×128 (tanh)``."""
    hidden = "×".join(str(h) for h in policy.config.hidden)
    if policy.config.is_set:
        encoder = "×".join(str(h) for h in policy.config.encoder)
        return f"set policy, encoder {encoder}, head {hidden} ({policy.config.activation})"
    return f"MLP {hidden} ({policy.config.activation})"


def obstacles_present(observations: np.ndarray) -> np.ndarray:
    """The number of present obstacles of each observation ``(B, 16 + 4K)``."""
    flags = slice(N_FIXED + 3, N_FIXED + OBSTACLE_FIELDS * obstacle_count(observations.shape[1]), OBSTACLE_FIELDS)
    return observations[:, flags].sum(axis=1).astype(int)


def per_item(fn: Callable[..., object], items: list[tuple], repeats: int) -> float:
    """Best-of-``repeats`` mean seconds per call of ``fn(*item)`` over ``items`` in order (one warm-up pass)."""
    for item in items:
        fn(*item)
    best = float("inf")
    for _ in range(repeats):
        start = time.perf_counter()
        for item in items:
            fn(*item)
        best = min(best, (time.perf_counter() - start) / len(items))
    return best


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--policy", default=None, help="checkpoint (.pt); default: a fresh policy of --hidden")
    parser.add_argument("--hidden", type=int, nargs="+", default=[128, 128], help="widths of the fresh policy")
    parser.add_argument("--no-expert", action="store_true", help="skip the expert's timing (policy speed only)")
    parser.add_argument("--calls", type=int, default=20000)
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--batches", type=int, nargs="+", default=[1024, 4096, 8192, 65536])
    parser.add_argument("--expert-episodes", type=int, default=5)
    parser.add_argument("--filter-episodes", type=int, default=30, help="closed-loop episodes timing the filter")
    parser.add_argument("--seed", type=int, default=7_000_000)
    parser.add_argument(
        "--obstacles",
        type=int,
        nargs=2,
        default=[0, 2],
        metavar=("MIN", "MAX"),
        help="obstacle count of the closed-loop episodes (policy and expert)",
    )
    args = parser.parse_args()

    torch.set_num_threads(1)
    if args.policy:
        policy = load_policy(args.policy)
    else:
        torch.manual_seed(0)
        policy = MLPPolicy(28, PolicyConfig(hidden=tuple(args.hidden)))
        policy.set_normalization(np.random.default_rng(0).normal(size=(1000, 28)))
    policy.eval()
    scripted = script(policy)
    wrapper = TorchPolicy(scripted, policy.obs_dim)
    numpy_wrapper = numpy_policy(policy)
    # The filter's cost depends on how near the obstacles are, a set policy's on how many are present: every
    # timing runs on the policy's own episodes.
    observations = closed_loop_observations(
        numpy_wrapper, args.filter_episodes, args.seed + 100_000, tuple(args.obstacles)
    )
    observations = np.ascontiguousarray(observations, dtype=np.float32)
    singles = list(observations)
    rows, latency = latency_rows(policy, scripted, wrapper, numpy_wrapper, singles, args)
    act, numpy_act, forward = latency["act"], latency["numpy_act"], latency["forward"]
    shield = SafetyFilter(numpy_wrapper)
    actions = [numpy_wrapper.act(o) for o in observations]
    pairs = list(zip(observations, actions, strict=True))
    filter_only = per_item(shield.filter, pairs, args.repeats)
    shield.stats.total.update(steps=0, projected=0, infeasible=0)
    numpy_filtered = per_item(shield.act, [(o,) for o in singles], args.repeats)
    total = shield.stats.total
    changed = 100 * (total["projected"] + total["infeasible"]) / max(total["steps"], 1)
    torch_filtered = per_item(SafetyFilter(wrapper).act, [(o,) for o in singles], args.repeats)
    rows += [
        (
            f"safety filter alone (H = {shield.config.horizon}), {len(pairs)} closed-loop observations, "
            f"{changed:.1f} % of the actions changed",
            f"{1e6 * filter_only:.1f} µs",
        ),
        ("numpy export `act(obs)` behind the safety filter", f"{1e6 * numpy_filtered:.1f} µs"),
        ("TorchScript `act(obs)` behind the safety filter", f"{1e6 * torch_filtered:.1f} µs"),
    ]
    rows += batch_rows(scripted, numpy_wrapper, observations, args)
    counts = np.bincount(obstacles_present(observations))
    print(
        f"Machine: {machine_label()}.\n"
        f"Policy {describe(policy)}, torch {torch.__version__}, load average {os.getloadavg()}\n"
        f"{len(observations)} closed-loop observations of {obstacle_count(observations.shape[1])} obstacle slots; "
        f"obstacles present: {', '.join(f'{n}: {c}' for n, c in enumerate(counts) if c)}\n"
    )
    if args.no_expert:
        _table(rows)
        return
    times, episodes = expert_times(args.expert_episodes, args.seed, tuple(args.obstacles))
    median, mean = float(np.median(times)), float(np.mean(times))
    rows += [
        (f"expert solve per action, median ({times.size} steps, {episodes} episodes)", f"{1e6 * median:.0f} µs"),
        ("expert solve per action, mean", f"{1e6 * mean:.0f} µs"),
        ("speed-up of TorchScript `act(obs)` over the expert (median)", f"{median / act:.0f}×"),
        ("speed-up of TorchScript `act(obs)` over the expert (mean)", f"{mean / act:.0f}×"),
        ("speed-up of numpy `act(obs)` over the expert (median)", f"{median / numpy_act:.0f}×"),
        *(
            [("speed-up of C `act(obs)` over the expert (median)", f"{median / latency['native_act']:.0f}×")]
            if latency["native_act"]
            else []
        ),
        ("speed-up of numpy `act(obs)` + safety filter over the expert (median)", f"{median / numpy_filtered:.0f}×"),
        ("speed-up of numpy `act(obs)` + safety filter over the expert (mean)", f"{mean / numpy_filtered:.0f}×"),
        (
            "speed-up of TorchScript `act(obs)` + safety filter over the expert (median)",
            f"{median / torch_filtered:.0f}×",
        ),
        ("speed-up of TorchScript forward over the expert (median)", f"{median / forward:.0f}×"),
    ]
    _table(rows)


def latency_rows(
    policy: AnyPolicy,
    scripted: Any,
    wrapper: TorchPolicy,
    numpy_wrapper: Any,
    singles: list[np.ndarray],
    args: argparse.Namespace,
) -> tuple[list[tuple[str, str]], dict[str, float]]:
    """Single-observation rows (eager, TorchScript, numpy, ONNX) on ``singles``, and the seconds per call."""
    tensors = [torch.from_numpy(o) for o in singles]
    with torch.no_grad():
        eager = per_obs(policy, tensors, args.calls // 4, args.repeats)
        forward = per_obs(scripted, tensors, args.calls, args.repeats)
    act = per_obs(wrapper.act, singles, args.calls, args.repeats)
    numpy_act = per_obs(numpy_wrapper.act, singles, args.calls, args.repeats)
    rows = [
        ("eager torch forward, 1 obs, 1 thread", f"{1e6 * eager:.1f} µs"),
        ("TorchScript forward, 1 obs, 1 thread", f"{1e6 * forward:.1f} µs"),
        ("TorchScript `act(obs)` numpy → numpy, 1 thread", f"{1e6 * act:.1f} µs"),
        ("numpy export `act(obs)` (`policy.npz`, float32, no torch)", f"{1e6 * numpy_act:.1f} µs"),
    ]
    if policy.config.is_set:  # its cost grows with the obstacles present (each goes through the encoder)
        present = obstacles_present(np.array(singles))
        for count in np.unique(present):
            subset = [o for o, n in zip(singles, present, strict=True) if n == count]
            seconds = per_obs(numpy_wrapper.act, subset, args.calls, args.repeats)
            label = f"numpy export `act(obs)`, the {len(subset)} observations with {count} obstacle(s) present"
            rows.append((label, f"{1e6 * seconds:.1f} µs"))
    native_act = None
    try:
        native = native_policy(numpy_wrapper)
    except RuntimeError:  # no gcc: the C export is left out
        native = None
    if native is not None:
        native_act = per_obs(native.act, singles, args.calls, args.repeats)
        rows.append(("C export `act(obs)` (`policy.c`, gcc, float32, through ctypes)", f"{1e6 * native_act:.1f} µs"))
    rows += onnx_rows(policy, singles, args)
    return rows, {"act": act, "numpy_act": numpy_act, "forward": forward, "native_act": native_act}


def batch_rows(
    scripted: Any, numpy_wrapper: Any, observations: np.ndarray, args: argparse.Namespace
) -> list[tuple[str, str]]:
    """Batched throughput of the numpy export and of TorchScript, on observations resampled to each batch size."""
    rng = np.random.default_rng(2)
    batches = {b: observations[rng.integers(0, len(observations), b)] for b in args.batches}
    blas = os.environ.get("OPENBLAS_NUM_THREADS", "numpy's default")
    rows = []
    for batch, xb in batches.items():
        seconds = per_call(partial(numpy_wrapper.act_batch, xb), max(3, 200_000 // batch), args.repeats)
        label = f"numpy export `act_batch`, batch {batch}, BLAS threads: {blas}"
        rows.append((label, f"{batch / seconds / 1e6:.2f} M actions/s"))
    for threads in sorted({1, torch.get_num_threads(), os.cpu_count() or 1}):
        torch.set_num_threads(threads)
        for batch, xb in batches.items():
            with torch.no_grad():
                seconds = per_call(partial(scripted, torch.from_numpy(xb)), max(3, 200_000 // batch), args.repeats)
            rows.append((f"TorchScript batch {batch}, {threads} thread(s)", f"{batch / seconds / 1e6:.2f} M actions/s"))
    torch.set_num_threads(1)
    return rows


def onnx_rows(policy: AnyPolicy, singles: list[np.ndarray], args: argparse.Namespace) -> list[tuple[str, str]]:
    """ONNX Runtime latency of the ``.onnx`` export (1 intra-op thread), when the ``[onnx]`` extra is installed."""
    try:
        from training.deploy.onnx import export_onnx, load_onnx

        with tempfile.TemporaryDirectory() as folder:
            onnx_policy = load_onnx(export_onnx(policy, Path(folder) / "policy.onnx"))
    except ImportError:
        return [("ONNX Runtime `act(obs)`", "not installed (the [onnx] extra)")]
    seconds = per_obs(onnx_policy.act, singles, args.calls, args.repeats)
    return [("ONNX Runtime `act(obs)` (`policy.onnx`), 1 thread", f"{1e6 * seconds:.1f} µs")]


def _table(rows: list[tuple[str, str]]) -> None:
    print("| measurement | value |\n|---|---|")
    for name, value in rows:
        print(f"| {name} | {value} |")


if __name__ == "__main__":
    main()
