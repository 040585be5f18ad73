"""Generate expert demonstrations as a Minari dataset: a thin wrapper of ``hrc dataset``.

    python scripts/generate_dataset.py --episodes 400 --workers 2
    python scripts/generate_dataset.py --scaling 20   # expert steps/s per worker with 1 and 2 workers

``--scaling N`` times the same N episodes with 1 and with 2 worker processes (each into a throwaway work
directory and dataset) and prints a Markdown table of the throughput and the speed-up.
"""

from __future__ import annotations

import sys
import tempfile
import time

from hrc_env.cli import main
from training.dataset import DatasetConfig, generate
from training.episodes import EpisodeDistribution


def scaling(episodes: int) -> None:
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
            start = time.perf_counter()
            report = generate(config, f"{tmp}/work", workers=workers, progress=False, root=f"{tmp}/root")
            wall = time.perf_counter() - start
        rows.append((workers, report["steps"], report["steps_per_s_per_worker"], report["steps"] / wall))
    print("| workers | expert steps | steps/s per worker | steps/s total (wall, incl. start-up) | speed-up |")
    print("|---|---|---|---|---|")
    for workers, steps, per_worker, total in rows:
        print(f"| {workers} | {steps} | {per_worker:.0f} | {total:.0f} | {total / rows[0][3]:.2f}× |")


if __name__ == "__main__":
    if len(sys.argv) == 3 and sys.argv[1] == "--scaling":
        scaling(int(sys.argv[2]))
    else:
        sys.exit(main(["dataset", *sys.argv[1:]]))
