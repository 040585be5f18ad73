"""The RL baselines of the results page: which runs, with which settings, and their learning curves.

:data:`BASELINES` names each method by the ``hrc`` command line of one seed; :func:`run_baselines` runs every
method for every seed (each run resumes where it stopped, so an interrupted sweep continues), and
:func:`collect` copies the runs' logs into ``results/rl/<method>/seed<k>.csv`` and draws the curves
(``results/rl/curves.png``). ``scripts/rl_baselines.py`` is the command-line wrapper.
"""

from __future__ import annotations

import json
import shutil
from collections.abc import Callable, Sequence
from pathlib import Path

from training.rl.curves import plot_curves, read_log

SCRATCH_LONG = ["--total-steps", "12000000", "--curriculum-steps", "8000000", "--success-bonus", "300", "--humans",
                "virtual_target=0.5", "learned_v2=0.5", "--final-log-std", "-3", "--threads", "1"]  # fmt: skip
"""The longer scratch recipe: 12 M steps (an 8 M-step curriculum), the goal bonus 300, the ``learned_v2`` partner,
the exploration noise annealed from e⁻¹ to e⁻³."""

BASELINES: dict[str, list[str]] = {
    "ppo": ["ppo", "--preset", "scratch"],
    "ppo_long": ["ppo", "--preset", "scratch", *SCRATCH_LONG],
    "ppo_approach": ["ppo", "--preset", "scratch", *SCRATCH_LONG, "--approach-share", "0.25"],
    "bc_ppo": ["ppo", "--preset", "finetune", "--init", "{init}", "--dataset", "{dataset}"],
    "sb3_ppo": ["sb3", "--algo", "ppo", "--total-steps", "1000000", "--shaping-gamma", "1.0"],
    "sb3_sac": ["sb3", "--algo", "sac", "--total-steps", "100000", "--num-envs", "16", "--shaping-gamma", "1.0"],
    "marl": ["sb3", "--algo", "marl", "--total-steps", "2000000", "--shaping-gamma", "1.0"],
}
"""Method → the ``hrc`` arguments of one seed (``--seed`` and ``--out`` are added; ``{init}`` and ``{dataset}``
are the cloned network and the demonstrations of :func:`run_baselines`)."""

CURVE_KEYS = (
    ("episode_safe", "safe (training episodes)"),
    ("episode_goal_reached", "goal reached (training)"),
    ("eval_safe", "safe (deterministic evaluation)"),
    ("eval_goal_reached", "goal reached (evaluation)"),
)
"""The panels of the curves figure (column, title)."""


def argv(method: str, seed: int, out: Path, init: str, dataset: str) -> list[str]:
    """The ``hrc`` arguments of one run."""
    if method not in BASELINES:
        raise ValueError(f"method must be one of {sorted(BASELINES)}, got {method!r}")
    words = [w.format(init=init, dataset=dataset) for w in BASELINES[method]]
    return [*words, "--seed", str(seed), "--out", str(out / method / f"seed{seed}")]


def run_baselines(
    methods: Sequence[str],
    seeds: Sequence[int],
    out: str | Path,
    *,
    init: str = "",
    dataset: str = "",
    main: Callable[[list[str]], int] | None = None,
) -> dict[str, list[Path]]:
    """Run (or resume) every method for every seed; returns the run folders by method."""
    if main is None:
        from training.cli import main as cli_main

        main = cli_main
    out = Path(out)
    runs: dict[str, list[Path]] = {}
    for method in methods:
        for seed in seeds:
            words = argv(method, seed, out, init, dataset)
            if main(words) != 0:
                raise RuntimeError(f"hrc {' '.join(words)} failed")
            runs.setdefault(method, []).append(out / method / f"seed{seed}")
    return runs


def collect(runs: dict[str, list[Path]], results: str | Path) -> Path:
    """Copy each run's ``log.csv`` to ``<results>/<method>/seed<k>.csv`` and draw ``<results>/curves.png``.

    The figure has every method whose logs are in ``results`` (:func:`training.rl.report.read_runs`), not only
    those collected now, so that collecting one method keeps the others' curves.

    With ``marl`` runs, also write ``<results>/responsibility.json``: scenario 2 at α = 0.05 and 0.5 with the GNE
    expert and each seed's parameter-sharing policy (:mod:`training.rl.responsibility`).
    """
    results = Path(results)
    logs = {}
    for method, folders in runs.items():
        (results / method).mkdir(parents=True, exist_ok=True)
        for folder in folders:
            shutil.copyfile(folder / "log.csv", results / method / f"{folder.name}.csv")
        logs[method] = [read_log(folder / "log.csv") for folder in folders]
    if runs.get("marl"):
        from training.rl.responsibility import responsibility_rows

        rows = responsibility_rows(None)
        for folder in runs["marl"]:
            rows += [{**r, "controller": f"MARL {folder.name}"} for r in responsibility_rows(folder / "model.zip")[2:]]
        (results / "responsibility.json").write_text(json.dumps(rows, indent=1) + "\n")
    from training.rl.report import read_runs

    return plot_curves({**read_runs(results), **logs}, CURVE_KEYS, results / "curves.png")


def stored_runs(methods: Sequence[str], seeds: Sequence[int], out: str | Path) -> dict[str, list[Path]]:
    """The run folders of :func:`run_baselines` that hold a log, without running anything."""
    out = Path(out)
    runs = {m: [out / m / f"seed{s}" for s in seeds if (out / m / f"seed{s}" / "log.csv").exists()] for m in methods}
    return {m: folders for m, folders in runs.items() if folders}
