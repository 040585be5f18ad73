"""``hrc dagger``: DAgger, the expert labelling the states the learner visits.

Iteration 0 is behaviour cloning on the demonstrations (or a given checkpoint). Iteration ``i ≥ 1`` rolls out
the current policy mixed with the expert (each step executes the expert's action with probability
``β_mix,i = beta_mix · decay^(i−1)``, a decaying schedule), the expert labels every visited state from the
exact env state (one warm-started game solve per step, shared with the expert human when there is one),
the labels are aggregated with everything so far, and the policy is retrained (warm-started from the
previous one, normalisation kept). Rollouts and evaluations run the exported policy, so with an obstacle
margin (``--obstacle-margin``, :mod:`training.policy`) the learner visits the states of the margined policy it
will be deployed as, while its labels stay the expert's for the true obstacles. After each iteration the
policy is evaluated in closed loop on a fixed validation seed range next to the expert, and a row goes to
``dagger.csv``.

Every iteration lives in ``OUT/iterN/`` (``policy.pt``, ``policy.ts``, rollout and evaluation shards), and
each piece is skipped when already there, so a killed run resumes where it stopped. Rollout seeds
(``seed + i·episodes + k``) and evaluation seeds are disjoint from each other and from the default training
and test ranges.
"""

from __future__ import annotations

import csv
import json
import math
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any

from experts.experiment.runner import RunnerConfig
from experts.safety import SafetyFilterConfig
from training.bc import BCConfig, train_bc
from training.data import Demonstrations
from training.dataset import DEFAULT_DATASET_ID
from training.episodes import EpisodeDistribution
from training.evaluate import EXPERT, run_controllers, summarize
from training.labels import LabelConfig, label_rollouts
from training.policy import AnyPolicy, PolicyConfig, load_policy


@dataclass(frozen=True)
class DaggerRunConfig:
    """What ``hrc dagger`` starts from and where it writes (the schedule is :class:`DaggerConfig`)."""

    dataset: str = DEFAULT_DATASET_ID
    """Minari dataset id or directory of the initial demonstrations."""
    root: str | None = None
    """Minari datasets directory; ``None`` is ``$MINARI_DATASETS_PATH``."""
    init: str | None = None
    """Start from this checkpoint (``.pt``) instead of training behaviour cloning first."""
    out: str = "results/dagger"
    """Output folder: one ``iterN/`` per iteration and ``dagger.csv``."""
    safety_filter: bool = False
    """Roll out and validate the learner behind the safety filter (the expert's labels stay unfiltered)."""


@dataclass(frozen=True)
class DaggerConfig:
    """DAgger schedule.

    Attributes:
        iterations: DAgger iterations after the initial behaviour cloning, in ``[1, 1000]``.
        episodes: Learner rollouts per iteration, in ``[1, 10⁶]``.
        beta_mix: Probability of executing the expert's action at iteration 1, in ``[0, 1]``.
        decay: Factor of ``beta_mix`` per further iteration, in ``[0, 1]``.
        rollout_seed: First rollout seed (iteration ``i`` uses ``rollout_seed + (i−1)·episodes ..``).
        eval_episodes: Closed-loop validation episodes per iteration, in ``[0, 10⁶]`` (0: none).
        eval_seed: First validation seed.
        episodes_per_shard: Episodes per parallel job.
        retrain_epochs: Epochs of each retraining (the BC config's ``epochs`` for the initial BC).
        repeat: How many times each labelled learner state is aggregated, in ``[1, 1000]`` (the learner's states
            are otherwise a few percent of a large demonstration set, and most of its loss).
        distribution: Where the rollouts and validation episodes come from.
        safety_filter: Roll the learner out behind :class:`experts.safety.SafetyFilter` with these settings, and
            validate it so (``None``: bare). The expert labels the states of the deployed controller, which
            reach the obstacle boundaries a bare learner collides at; the labels are the expert's, unfiltered.
    """

    iterations: int = 4
    episodes: int = 50
    beta_mix: float = 0.5
    decay: float = 0.5
    rollout_seed: int = 5_000_000
    eval_episodes: int = 50
    eval_seed: int = 6_000_000
    episodes_per_shard: int = 10
    retrain_epochs: int = 100
    repeat: int = 1
    distribution: EpisodeDistribution = field(default_factory=EpisodeDistribution)
    safety_filter: SafetyFilterConfig | None = None

    def __post_init__(self) -> None:
        for name, low, high in (
            ("iterations", 1, 1000),
            ("episodes", 1, 10**6),
            ("eval_episodes", 0, 10**6),
            ("episodes_per_shard", 1, 10**6),
            ("retrain_epochs", 1, 10**5),
            ("repeat", 1, 1000),
            ("rollout_seed", 0, 2**62),
            ("eval_seed", 0, 2**62),
        ):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or not low <= value <= high:
                raise ValueError(f"{name} must be an integer in [{low}, {high}], got {value!r}")
        for name in ("beta_mix", "decay"):
            value = getattr(self, name)
            if not (math.isfinite(value) and 0 <= value <= 1):
                raise ValueError(f"{name} must be in [0, 1], got {value!r}")
        rollouts = range(self.rollout_seed, self.rollout_seed + self.iterations * self.episodes)
        evaluation = range(self.eval_seed, self.eval_seed + self.eval_episodes)
        if rollouts.start < evaluation.stop and evaluation.start < rollouts.stop:
            raise ValueError(f"eval_seed: validation seeds {evaluation} overlap the rollout seeds {rollouts}")

    def mix(self, iteration: int) -> float:
        """``β_mix`` of DAgger iteration ``iteration ≥ 1``."""
        return self.beta_mix * self.decay ** (iteration - 1)

    def seeds(self, iteration: int) -> range:
        """Rollout seeds of iteration ``iteration ≥ 1``."""
        start = self.rollout_seed + (iteration - 1) * self.episodes
        return range(start, start + self.episodes)


def _evaluate(path: str, config: DaggerConfig, expert_dir: Path, here: Path, jobs: dict[str, Any]) -> dict[str, Any]:
    """Closed-loop metrics of the policy of one iteration and of the expert (computed once) on the validation seeds."""
    seeds = range(config.eval_seed, config.eval_seed + config.eval_episodes)
    shared = {"distribution": config.distribution, "seeds": seeds, "tag": "val",
              "episodes_per_shard": config.episodes_per_shard, **jobs}  # fmt: skip
    expert = run_controllers({EXPERT: EXPERT}, store_dir=expert_dir, **shared)[EXPERT]
    safety = {"policy": config.safety_filter.to_dict()} if config.safety_filter else None
    policy = run_controllers({"policy": path}, store_dir=here / "eval", safety=safety, **shared)["policy"]
    return {EXPERT: summarize(expert), "policy": summarize(policy)}


def run_dagger(
    demos: Demonstrations,
    config: DaggerConfig,
    out_dir: str | Path,
    *,
    policy_config: PolicyConfig | None = None,
    bc_config: BCConfig | None = None,
    init: str | Path | None = None,
    backend: str = "process",
    workers: int | None = None,
    address: str | None = None,
    progress: bool = True,
) -> list[dict[str, Any]]:
    """Run (or resume) DAgger; returns one row of closed-loop metrics per iteration (0 = BC).

    Args:
        demos: The expert demonstrations (iteration 0's data).
        config: The schedule.
        out_dir: Where the iterations live.
        policy_config: Architecture of the initial policy.
        bc_config: Training hyper-parameters (``epochs`` for the initial BC; ``retrain_epochs`` after).
        init: A checkpoint to start from instead of training the initial BC.
        backend: Job backend of rollouts and evaluations.
        workers: Processes.
        address: Ray address.
        progress: Progress bars.

    Raises:
        ValueError: the demonstrations' teacher margin differs from ``config.distribution.expert_margin``.
    """
    teacher = float(demos.meta.get("expert_margin", 0.0))
    if teacher != config.distribution.expert_margin:
        raise ValueError(
            f"expert_margin: the demonstrations' teacher had obstacle margin {teacher} m, the DAgger labels would "
            f"use {config.distribution.expert_margin} m; pass --expert-margin {teacher:g} (or use other data)"
        )
    out = Path(out_dir)
    bc_config = bc_config or BCConfig()
    jobs = {"backend": backend, "workers": workers, "address": address, "progress": progress}
    data, rows = demos, []
    policy: AnyPolicy | None = None
    for iteration in range(config.iterations + 1):
        here = out / f"iter{iteration}"
        if iteration > 0:
            assert policy is not None
            previous = str((out / f"iter{iteration - 1}" / "policy.ts").resolve())
            seeds = config.seeds(iteration)
            labels = LabelConfig(previous, str(here), len(seeds), seeds.start, config.mix(iteration),
                                 config.episodes_per_shard)  # fmt: skip
            safety = config.safety_filter.to_dict() if config.safety_filter else None
            runner = RunnerConfig(backend, workers, address)  # type: ignore[arg-type]  # checked by RunnerConfig
            records = label_rollouts(labels, config.distribution, runner, safety, progress)
            meta = {"seeds": [[seeds.start, seeds.stop]], "sources": [f"dagger-iter{iteration}"]}
            data = data.concat(Demonstrations.from_records(records, meta).repeat(config.repeat))
        policy = _train(iteration, data, policy, here, config, policy_config, bc_config, init, progress)
        row: dict[str, Any] = {
            "iteration": iteration,
            "beta_mix": config.mix(iteration) if iteration else 1.0,
            "samples": len(data),
        }
        if config.eval_episodes:
            summary = _evaluate(str((here / "policy.ts").resolve()), config, out / "eval_expert", here, jobs)
            row.update({f"policy_{k}": v for k, v in summary["policy"].items()})
            row.update({f"expert_{k}": v for k, v in summary[EXPERT].items()})
        rows.append(row)
        _write(out / "dagger.csv", rows)
    return rows


def _train(
    iteration: int,
    data: Demonstrations,
    previous: AnyPolicy | None,
    here: Path,
    config: DaggerConfig,
    policy_config: PolicyConfig | None,
    bc_config: BCConfig,
    init: str | Path | None,
    progress: bool,
) -> AnyPolicy:
    """The policy of ``iteration``: loaded if finished, else trained (and saved to ``here``)."""
    if (here / "policy.ts").exists() and (here / "done").exists():
        return load_policy(here / "policy.pt")
    if iteration == 0 and init is not None:
        # the whole run deploys with the BC config's obstacle margin, the initial policy included
        policy = load_policy(init, obstacle_margin=bc_config.obstacle_margin)
        here.mkdir(parents=True, exist_ok=True)
        from training.deploy import save_deployment

        save_deployment(policy, here)
    else:
        cfg = bc_config if iteration == 0 else replace(bc_config, epochs=config.retrain_epochs)
        meta = {
            "trained_by": "bc" if iteration == 0 else f"dagger-{iteration}",
            "bc": asdict(cfg),
            "dagger": json.loads(json.dumps(asdict(config), default=str)),
        }
        policy = train_bc(
            data,
            policy_config=policy_config,
            config=cfg,
            out_dir=here,
            init=previous,
            meta=meta,
            resume=True,
            progress=progress,
        ).policy
    (here / "done").write_text("ok\n")
    return policy


def _write(path: Path, rows: list[dict[str, Any]]) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    fields = list(dict.fromkeys(k for row in rows for k in row))
    with open(path, "w", newline="") as handle:
        writer = csv.DictWriter(handle, fieldnames=fields)
        writer.writeheader()
        writer.writerows(rows)
