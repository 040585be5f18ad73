"""Generate expert demonstrations as a Minari dataset: a thin wrapper of ``hrc dataset``.

    python scripts/generate_dataset.py --episodes 400 --workers 2
    python scripts/generate_dataset.py --scaling 20   # expert steps/s per worker with 1 and 2 workers

``--scaling N`` times the same N episodes with 1 and with 2 worker processes (each into a throwaway work
directory and dataset) and prints a Markdown table of the throughput and the speed-up. Steps per CPU-second
(the workers' own CPU time) is the per-core rate independent of other load; the wall rates are not.
"""

from __future__ import annotations

import os
import sys
import tempfile
import time

from training.cli import main
from training.dataset import DatasetConfig, generate
from training.episodes import EpisodeDistribution


def scaling(episodes: int) -> None:
    """Time the same ``episodes`` with 1 and 2 workers; print a Markdown table (with the load average)."""
    rows = []
    for workers in (1, 2):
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
        rows.append((workers, report, report["steps"] / wall, load, os.getloadavg()[0]))
    print(
        "| workers | expert steps | steps/s per worker (wall) | steps per CPU-s | steps/s total (wall, incl. start-up) "
        "| speed-up | load avg (1 min) before/after |"
    )
    print("|---|---|---|---|---|---|---|")
    for workers, report, total, before, after in rows:
        print(
            f"| {workers} | {report['steps']} | {report['steps_per_s_per_worker']:.0f} "
            f"| {report['steps_per_cpu_s']:.0f} | {total:.0f} | {total / rows[0][2]:.2f}× "
            f"| {before:.2f} / {after:.2f} |"
        )


if __name__ == "__main__":
    if len(sys.argv) == 3 and sys.argv[1] == "--scaling":
        scaling(int(sys.argv[2]))
    else:
        sys.exit(main(["dataset", *sys.argv[1:]]))
