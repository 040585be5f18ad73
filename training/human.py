"""The game expert's human side distilled into a small network: :class:`hrc_env.humans.LearnedHuman`.

Training an RL robot against the game's human side is slow (one game solve per step); against the scripted
humans it never meets a human that negotiates. The learned human closes the gap: a small MLP on the human's
observation, cloned from the game human's actions (:class:`experts.expert.GNEExpert` with ``players="both"``,
whose human action is the human's first input of the equilibrium).

Data: closed-loop episodes of :class:`~training.episodes.EpisodeDistribution` with the game human, in which the
robot is the expert or, in a fraction ``learner_fraction`` of the episodes, a learned robot mixed with the
expert (``beta_mix``: the probability per step of executing the expert's action), so the human also sees the
states a learned robot leads it into. With ``human`` (DAgger for the human, :class:`DaggerHuman`) a learned
human drives the human instead, the game human taking over at random steps, so the data also holds the states a
learned human drifts into, labelled with what the game human would do there. Only steps whose solve converged
are labels. Generation runs in shards
through :func:`experts.experiment.runner.run_jobs` (resumable, any backend, results independent of it).

Training is behaviour cloning (:func:`training.bc.train_bc`) on the human's observations; the folded network
is written in :mod:`hrc_env.networks`' format, which :class:`~hrc_env.humans.LearnedHuman` reads without torch.
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from experts.experiment.runner import Job, ResultStore, RunnerConfig, run_jobs
from hrc_env.config import check_range
from hrc_env.humans import LEARNED_HUMAN, HumanModel, LearnedHuman
from hrc_env.networks import save_mlp
from hrc_env.registration import ENV_ID
from training.bc import BCConfig, train_bc
from training.data import Demonstrations
from training.dataset import default_work_dir, shared_runner
from training.episodes import STATUS, EpisodeDistribution
from training.labels import cached_controller
from training.policy import PolicyConfig

DEFAULT_LEARNER = str(Path(__file__).resolve().parents[1] / "results" / "imitation" / "bc_mixed" / "policy.npz")
"""The learned robot of the learner episodes: the shipped ``bc_mixed`` network."""


@dataclass(frozen=True)
class HumanDistillConfig:
    """What ``hrc distill-human`` generates and where it writes (the network and BC settings are separate)."""

    episodes: int = 1200
    """Closed-loop episodes of data, in [1, 10⁶]."""
    seed: int = 7_000_000
    """First episode seed, in [0, inf): a range of its own, apart from the robot's training and test seeds."""
    episodes_per_shard: int = 20
    """Episodes per parallel job, in [1, 10⁶]."""
    learner_fraction: float = 0.5
    """Fraction of the episodes whose robot is the learned robot (mixed with the expert), in [0, 1]."""
    learner: str = DEFAULT_LEARNER
    """The learned robot: a policy file (``.pt``, ``.ts``, ``.npz`` or ``.onnx``)."""
    beta_mix: float = 0.3
    """In learner episodes, the probability per step of executing the expert's robot action, in [0, 1]."""
    human: str | None = None
    """DAgger for the human: a learned human's network file (``hrc_env.networks``) that drives the human of every
    episode at the steps it is not the game human's turn (``human_mix``); the labels stay the game human's
    actions at the states visited. ``None``: the game human drives."""
    human_mix: float = 0.5
    """With ``human``, the probability per step of executing the game human's action instead, in [0, 1]."""
    aggregate: tuple[str, ...] = ()
    """Work folders of earlier distillations whose data is added to this run's (DAgger's aggregation of every
    iteration's data)."""
    out: str = str(LEARNED_HUMAN)
    """The network file to write (the shipped one by default)."""
    work_dir: str | None = None
    """Working folder: the shard store (resumable) and the BC run; ``None`` is ``$HRC_WORK_DIR/distill_human``
    (``HRC_WORK_DIR`` defaults to ``~/.cache/hrc_game/datasets``)."""

    def __post_init__(self) -> None:
        for name, low, high in (("episodes", 1, 10**6), ("episodes_per_shard", 1, 10**6), ("seed", 0, 2**62)):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or not low <= value <= high:
                raise ValueError(f"{name} must be an integer in [{low}, {high}], got {value!r}")
        check_range("learner_fraction", self.learner_fraction, 0.0, 1.0, closed=True)
        check_range("beta_mix", self.beta_mix, 0.0, 1.0, closed=True)
        check_range("human_mix", self.human_mix, 0.0, 1.0, closed=True)
        if self.human is not None and not Path(self.human).is_file():
            raise FileNotFoundError(f"human: no network file at {self.human}")
        for folder in self.aggregate:
            if not any((Path(folder) / "shards").glob("*.pkl")):
                raise FileNotFoundError(f"aggregate: no distillation data in {folder} (its shards/ folder is empty)")
        if self.learner_fraction > 0 and not Path(self.learner).is_file():
            raise FileNotFoundError(f"learner: no policy file at {self.learner}")

    @property
    def work(self) -> Path:
        """The working folder."""
        return Path(self.work_dir) if self.work_dir else default_work_dir("distill_human")

    def shards(self) -> list[range]:
        """The seed blocks, one per job."""
        seeds, n = range(self.seed, self.seed + self.episodes), self.episodes_per_shard
        return [seeds[i : i + n] for i in range(0, self.episodes, n)]


class DaggerHuman(HumanModel):
    """A learned human that the game human takes over at random steps, recording the game human's every action.

    At each step the game human (which shares the runner's expert, so its action costs no extra solve) is asked
    for its action, which becomes the label; with probability ``mix`` it is executed, otherwise the learned
    human's is (DAgger, Ross et al. 2011, with the game human as the expert).

    Args:
        learned: The learned human.
        game: The game human.
        mix: Probability per step of executing the game human's action, in [0, 1].
        rng: The generator of those draws.
    """

    def __init__(self, learned: HumanModel, game: HumanModel, mix: float, rng: np.random.Generator) -> None:
        self.learned, self.game, self.mix, self.mix_rng = learned, game, mix, rng
        self.labels: list[np.ndarray] = []

    def reset(self, rng: np.random.Generator | None = None, config: Any = None) -> None:
        """Start an episode: both humans, and no labels yet."""
        super().reset(rng, config)
        self.learned.reset(rng, config)
        self.game.reset(rng, config)
        self.labels = []

    def act(self, obs: np.ndarray) -> np.ndarray:
        """The executed action; the game human's is appended to :attr:`labels`."""
        label = np.asarray(self.game.act(obs), dtype=float)
        self.labels.append(label)
        return label if self.mix_rng.random() < self.mix else np.asarray(self.learned.act(obs), dtype=float)


def human_shard(
    distribution: EpisodeDistribution,
    seeds: range,
    learner: str,
    learner_fraction: float,
    beta_mix: float,
    human: str | None = None,
    human_mix: float = 0.5,
) -> dict[str, np.ndarray]:
    """Human observations, the game human's actions and their solver status for the episodes of ``seeds``."""
    runner = shared_runner(distribution)
    rows: dict[str, list[np.ndarray]] = {"observations": [], "actions": [], "episodes": [], "status": []}
    for seed in seeds:
        spec = distribution.draw(seed)
        rng = np.random.default_rng([seed, 1])
        robot = cached_controller(learner) if rng.random() < learner_fraction else None
        mix = beta_mix if robot is not None else 0.0
        dagger = None
        if human is not None:
            dagger = DaggerHuman(LearnedHuman(human), runner.game_human, human_mix, np.random.default_rng([seed, 2]))
        record = runner.run(spec, robot, label=True, beta_mix=mix, mix_rng=rng, record_human=True, human=dagger)
        assert record.human_observations is not None  # recorded on request
        rows["observations"].append(record.human_observations)
        rows["actions"].append(record.human_actions if dagger is None else np.asarray(dagger.labels, np.float32))
        rows["episodes"].append(np.full(record.steps, seed, dtype=np.int64))
        rows["status"].append(record.solver_status)
    return {key: np.concatenate(values) for key, values in rows.items()}


def _claim(config: HumanDistillConfig, distribution: EpisodeDistribution) -> None:
    """Record what the shards of ``config.work`` are made of, or refuse a work folder made of something else.

    The shards are stored by index, so a folder must only ever be resumed with the settings that wrote it
    (more episodes are fine: they add shards).
    """
    settings = {key: value for key, value in asdict(config).items() if key not in ("episodes", "aggregate", "out",
                                                                                      "work_dir")}  # fmt: skip
    settings["distribution"] = distribution.to_dict()
    try:
        ResultStore(config.work).claim(settings, "data.json")
    except ValueError:
        raise ValueError(
            f"work_dir: {config.work} holds data made with other settings ({config.work / 'data.json'}); use another "
            "work_dir"
        ) from None


def human_demonstrations(
    config: HumanDistillConfig, distribution: EpisodeDistribution, runner: RunnerConfig | None = None
) -> Demonstrations:
    """Generate (or resume) the data; only the game human's converged actions are labels."""
    jobs = [
        Job(f"shard{i:06d}", {"distribution": distribution, "seeds": seeds, "learner": config.learner,
                              "learner_fraction": config.learner_fraction, "beta_mix": config.beta_mix,
                              "human": config.human, "human_mix": config.human_mix})
        for i, seeds in enumerate(config.shards())
    ]  # fmt: skip
    _claim(config, distribution)
    store = ResultStore(config.work / "shards")
    results = run_jobs(human_shard, jobs, store, progress="game-human episodes", **(runner or RunnerConfig()).kwargs())
    parts = [results[key] for key in sorted(results)]
    for folder in config.aggregate:
        earlier = ResultStore(Path(folder) / "shards")
        parts += [earlier.load(key) for key in earlier.finished()]
    data = {key: np.concatenate([p[key] for p in parts]) for key in parts[0]}
    keep = data["status"] == STATUS["converged"]
    meta = {
        "env_id": ENV_ID,
        "max_obstacles": distribution.config.max_obstacles,
        "seeds": [[config.seed, config.seed + config.episodes]],
        "alpha_range": list(distribution.alpha_range),
        "sources": ["game human (GNEExpert players='both')"],
        "aggregated": list(config.aggregate),
    }
    return Demonstrations(
        data["observations"][keep], data["actions"][keep], data["episodes"][keep], data["status"][keep], meta
    )


HUMAN_DISTRIBUTION = EpisodeDistribution(obstacles=(0, 3), humans=(("expert", 1.0),))
"""The episodes of the data: 0–3 obstacles, α ∈ [0.05, 0.5], always the game human."""
HUMAN_NETWORK = PolicyConfig(hidden=(64, 64), activation="tanh")
"""A small network: it runs for every sub-environment of a vectorized env at every step."""
HUMAN_BC = BCConfig(epochs=300, patience=30, lr_patience=8)
"""The BC settings of the shipped human (the robot's recipe, fewer epochs for the smaller data)."""


@dataclass(frozen=True)
class DistillResult:
    """What :func:`distill_human` produced."""

    path: Path
    samples: int
    best_val_loss: float
    meta: dict[str, Any] = field(default_factory=dict)


def distill_human(
    config: HumanDistillConfig,
    distribution: EpisodeDistribution = HUMAN_DISTRIBUTION,
    network: PolicyConfig = HUMAN_NETWORK,
    bc: BCConfig = HUMAN_BC,
    runner: RunnerConfig | None = None,
) -> DistillResult:
    """Generate the data, clone the game human and write the network (:func:`hrc_env.networks.save_mlp`)."""
    from training.deploy.numpy import numpy_policy

    if network.is_set:
        raise ValueError(f"network: the learned human is an MLP, so encoder must be empty, got {network.encoder!r}")
    demos = human_demonstrations(config, distribution, runner)
    # one BC folder per architecture: a resumed run must not load another network's checkpoint
    folder = "-".join(["mlp", "x".join(map(str, network.hidden)), network.activation, *network.exclude,
                       *(["geometry"] if network.geometry else [])])  # fmt: skip
    result = train_bc(
        demos, policy_config=network, config=bc, out_dir=config.work / "bc" / folder, resume=True,
        meta={"trained_by": "distill-human", "bc": asdict(bc)},
    )  # fmt: skip
    deployed = numpy_policy(result.policy)
    meta = {
        "model": "game human (GNEExpert players='both'), distilled",
        "samples": len(demos),
        "best_val_loss": result.best_loss,
        "distill": asdict(config),
        "distribution": json.loads(json.dumps(distribution.to_dict(), default=str)),
        "network": asdict(network),
        "code_version": result.policy.meta.get("code_version"),
    }
    path = save_mlp(config.out, deployed.layers, deployed.activation, meta, geometry=deployed.geometry)
    return DistillResult(path, len(demos), result.best_loss, meta)


# ============================================================================================ fidelity
FIDELITY_DISTRIBUTION = EpisodeDistribution(obstacles=(0, 3), humans=(("expert", 1.0),))
"""The episodes of :func:`partner_outcomes`: the data's distribution (0–3 obstacles, α ∈ [0.05, 0.5])."""
FIDELITY_SEED = 8_000_000
"""First episode seed of the fidelity measurement: a range apart from the data's and the evaluations'."""
OUTCOMES = ("success", "reached_goal", "collided", "dropped")
"""The episode outcomes :func:`partner_outcomes` counts."""


def partner_outcomes(
    humans: dict[str, Any],
    robots: dict[str, Any],
    seeds: range,
    distribution: EpisodeDistribution = FIDELITY_DISTRIBUTION,
) -> list[dict[str, Any]]:
    """Every robot with every human on the same episodes: how well a learned human stands in for the game human.

    A learned human is faithful when a robot does as well with it as with the game human; an RL robot trained
    against it then learns to cooperate with a partner like the game human.

    Args:
        humans: Name → a :class:`~hrc_env.humans.HumanModel`, or ``None`` for the game human itself.
        robots: Name → an ``act(obs)`` policy, or ``None`` for the game expert's robot.
        seeds: The episodes (:meth:`EpisodeDistribution.draw`).
        distribution: Where the episodes come from.

    Returns:
        One row per (robot, human): ``robot``, ``human``, ``episodes`` and the count of each of :data:`OUTCOMES`.
    """
    runner = shared_runner(distribution)
    rows = []
    for robot_name, robot in robots.items():
        for human_name, human in humans.items():
            counts = dict.fromkeys(OUTCOMES, 0)
            for seed in seeds:
                metrics = runner.run(distribution.draw(seed), robot, label=False, human=human).metrics
                for key in OUTCOMES:
                    counts[key] += int(metrics[key] > 0.5)
            rows.append({"robot": robot_name, "human": human_name, "episodes": len(seeds), **counts})
    return rows


def fidelity_markdown(rows: list[dict[str, Any]]) -> str:
    """The table of :func:`partner_outcomes`: rates in %, with each robot's rate relative to its game-human row."""
    game = {r["robot"]: r for r in rows if r["human"] == "game"}
    lines = ["| robot | human | episodes | success [%] | goal reached [%] | collision [%] | dropped [%] "
             "| success / goal vs the game human |", "|---|---|---|---|---|---|---|---|"]  # fmt: skip
    for r in rows:
        rates = [f"{100 * r[key] / r['episodes']:.1f}" for key in OUTCOMES]
        reference = game.get(r["robot"])
        ratio = "–"
        if reference is not None and r["human"] != "game" and reference["success"] and reference["reached_goal"]:
            ratio = (f"{r['success'] / reference['success']:.2f}× / "
                     f"{r['reached_goal'] / reference['reached_goal']:.2f}×")  # fmt: skip
        lines.append(f"| {r['robot']} | {r['human']} | {r['episodes']} | " + " | ".join(rates) + f" | {ratio} |")
    return "\n".join(lines) + "\n"
