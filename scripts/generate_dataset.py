"""Generate expert demonstrations as a Minari dataset: a thin wrapper of ``hrc dataset``.

    python scripts/generate_dataset.py --episodes 400 --workers 2
    python scripts/generate_dataset.py --scaling 20   # expert steps/s per worker with 1 and 2 workers
    python scripts/generate_dataset.py --scaling 20 --warm-cap 0   # and 1 worker without the warm cap

``--scaling N`` times the same N episodes with 1 and with 2 worker processes (each into a throwaway work
directory and dataset) and prints a Markdown table of the throughput and the speed-up. Steps per CPU-second
(the workers' own CPU time) is the per-core rate independent of other load; the wall rates are not.
``--warm-cap K`` adds a row of the same episodes on 1 worker (in this process) with the expert's warm semismooth
phase capped at K iterations instead of :data:`experts.expert.EXPERT_SOLVER`'s (0: no cap), then the default
again, to compare with on equal terms (both rows reuse the solvers the first row built). Every row counts the
steps whose first solve failed and those answered by a fallback.
"""

from __future__ import annotations

import dataclasses
import os
import sys
import tempfile
import time

from training.cli import main
from training.dataset import DatasetConfig, generate
from training.episodes import EpisodeDistribution


def _timed(episodes: int, workers: int) -> tuple[dict, float, float, float]:
    """The report of generating the benchmark's ``episodes`` on ``workers``, its wall rate and the load before/after."""
    with tempfile.TemporaryDirectory() as tmp:
        config = DatasetConfig(
            dataset_id="hrc/bench/scaling-v0",
            episodes=episodes,
            seed=8_000_000,
            episodes_per_shard=max(1, episodes // 8),
            distribution=EpisodeDistribution(),
        )
        load = os.getloadavg()[0]
        start = time.perf_counter()
        report = generate(config, f"{tmp}/work", workers=workers, progress=False, root=f"{tmp}/root")
        wall = time.perf_counter() - start
    return report, report["steps"] / wall, load, os.getloadavg()[0]


def scaling(episodes: int, warm_cap: int | None = None) -> None:
    """Time the same ``episodes`` with 1 and 2 workers (and 1 with ``warm_cap``); print a Markdown table."""
    rows = [(str(workers), *_timed(episodes, workers)) for workers in (1, 2)]
    if warm_cap is not None:
        import experts.expert

        default = experts.expert.EXPERT_SOLVER
        experts.expert.EXPERT_SOLVER = dataclasses.replace(default, warm_semismooth_iter=warm_cap)
        try:  # one worker runs in this process, so its experts take the patched default
            rows.append((f"1, warm cap {warm_cap}", *_timed(episodes, 1)))
        finally:
            experts.expert.EXPERT_SOLVER = default
        # the same process again with the default: its solvers were built by the first row, as the patched row's
        rows.append(("1, again", *_timed(episodes, 1)))
    print(
        "| workers | expert steps | steps/s per worker (wall) | steps per CPU-s | steps/s total (wall, incl. start-up) "
        "| speed-up | failed first solves / fallbacks | load avg (1 min) before/after |"
    )
    print("|---|---|---|---|---|---|---|---|")
    for workers, report, total, before, after in rows:
        print(
            f"| {workers} | {report['steps']} | {report['steps_per_s_per_worker']:.0f} "
            f"| {report['steps_per_cpu_s']:.0f} | {total:.0f} | {total / rows[0][2]:.2f}× "
            f"| {report['failed_steps']} / {report['fallback_steps']} | {before:.2f} / {after:.2f} |"
        )


if __name__ == "__main__":
    if len(sys.argv) in (3, 5) and sys.argv[1] == "--scaling":
        cap = int(sys.argv[4]) if len(sys.argv) == 5 and sys.argv[3] == "--warm-cap" else None
        if len(sys.argv) == 5 and cap is None:
            sys.exit("usage: generate_dataset.py --scaling N [--warm-cap K]")
        scaling(int(sys.argv[2]), cap)
    else:
        sys.exit(main(["dataset", *sys.argv[1:]]))
