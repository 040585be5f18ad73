"""hrc reproduce: metrics on hand-made trajectories, seeds, resumption, and a smoke run of the command."""

import csv
import json

import numpy as np
import pytest

from experts.experiment.runner import ResultStore
from experts.reproduction import montecarlo, reproduce
from experts.reproduction.montecarlo import (
    Condition,
    episode_config,
    run_seed,
    scenario3_jobs,
    summarize,
    trajectory_metrics,
)
from experts.reproduction.reproduce import ReproduceConfig, Reproduction
from hrc_env.metrics import Trajectory, episode_metrics
from training.cli import main

CONFIG = episode_config()
TIMING = (
    "wall_time",
    "cpu_time",
    "solver_solve_time_median",
    "solver_step_time_median",
    "solver_step_time_p99",
    "solver_step_time_max",
)


def _untimed(rows):
    return [{k: v for k, v in r.items() if k not in TIMING} for r in rows]


def _trajectory(positions, accelerations=None, obstacles=None, dt=0.1):
    positions = np.asarray(positions, dtype=float)
    T = positions.shape[0] - 1
    accelerations = np.zeros((T, 2, 2)) if accelerations is None else np.asarray(accelerations, dtype=float)
    return Trajectory(
        dt=dt, positions=positions, velocities=np.zeros_like(positions), accelerations=accelerations,
        targets=np.array([[8.0, 2.0], [8.0, 5.0]]), obstacles=np.zeros((0, 3)) if obstacles is None else obstacles,
        payload_length=3.0,
    )  # fmt: skip


def test_metrics_of_a_hand_made_run():
    # Human moves 1 m in +x per step, robot stays 3 + e_k away in +y with e = 0, +0.1, -0.2 (k = 0, 1, 2).
    p = np.array([[[0, 0], [0, 3.0]], [[1, 0], [1, 3.1]], [[2, 0], [2, 2.8]]])
    a = np.array([[[3.0, 4.0], [0.0, 0.0]], [[0.0, 0.0], [6.0, 8.0]]])
    m = trajectory_metrics(_trajectory(p, a), CONFIG)
    assert m["mean_distance_error"] == pytest.approx((0.1 + 0.2) / 2)  # k = 1..T, not the initial state
    assert m["max_distance_error"] == pytest.approx(0.2)
    assert m["human_effort"] == pytest.approx((5 + 0) / 2) and m["robot_effort"] == pytest.approx((0 + 10) / 2)
    assert m["robot_effort_ms"] == pytest.approx((0 + 100) / 2)
    assert m["human_path_length"] == pytest.approx(2.0)
    assert m["robot_path_length"] == pytest.approx(np.hypot(1, 0.1) + np.hypot(1, 0.3))
    assert m["final_time"] == pytest.approx(0.2) and m["steps"] == 2
    assert m["final_distance_error"] == pytest.approx(0.2)
    assert m["collision_free"] == 1.0 and m["dropped"] == 0.0 and m["success"] == 1.0 and m["kept"] == 1.0
    assert m["reached_goal"] == 0.0


def test_drop_and_penetration_flags():
    # Drop: |error| = 0.6 > 10 eps = 0.5 at the last state.
    p = np.array([[[0, 0], [0, 3.0]], [[0, 0], [0, 3.6]]])
    m = trajectory_metrics(_trajectory(p), CONFIG)
    assert m["dropped"] == 1.0 and m["kept"] == 0.0 and m["success"] == 0.0 and m["collision_free"] == 1.0
    assert "dropped" not in episode_metrics(_trajectory(p))  # backward compatible without a threshold
    # Penetration: the segment (0,0)-(0,3) passes 0.2 m from the centre of a disc of radius 0.5 at (0.2, 1.5).
    p = np.array([[[-2, 0], [-2, 3.0]], [[0, 0], [0, 3.0]], [[2, 0], [2, 3.0]]])
    m = trajectory_metrics(_trajectory(p, obstacles=np.array([[0.2, 1.5, 0.5]])), CONFIG)
    assert m["collision_free"] == 0.0 and m["success"] == 0.0 and m["dropped"] == 0.0
    assert m["min_clearance"] == pytest.approx(-0.3)


def test_summary_intervals_bracket_the_estimates():
    rng = np.random.default_rng(0)
    rows = []
    for run in range(30):
        rows.append({"success": float(rng.random() < 0.7), "collision_free": 1.0, "kept": 1.0, "dropped": 0.0,
                     "mean_distance_error": rng.random(), "max_distance_error": rng.random(),
                     "robot_effort": rng.normal(4, 1), "robot_effort_ms": 20.0, "steps": 100.0, "final_time": 10.0,
                     "wall_time": 1.0, "cpu_time": 1.0, "run": run,
                     **{f"solver_{c}": 1.0 for c in montecarlo.SOLVER_COUNTS}})  # fmt: skip
    s = summarize(rows)
    assert s["runs"] == 30 and s["success"]["count"] == sum(r["success"] for r in rows)
    for key in ("success", "mean_distance_error", "max_distance_error", "robot_effort", "robot_effort_std"):
        assert s[key]["low"] <= s[key]["value"] <= s[key]["high"], key
    effort = np.array([r["robot_effort"] for r in rows])
    assert s["robot_effort"]["value"] == pytest.approx(effort.mean())
    assert s["robot_effort_std"]["value"] == pytest.approx(effort.std(ddof=1))
    assert s["effort_std_pooled"] == pytest.approx(np.sqrt(20.0 - effort.mean() ** 2))


def test_seeds_depend_on_value_and_run_only():
    assert run_seed(0, 0.05, 3) == run_seed(0, 0.05, 3)
    seeds = {run_seed(s, a, r) for s in (0, 1) for a in (0.05, 0.1) for r in range(50)}
    assert len(seeds) == 200
    jobs = scenario3_jobs([Condition(0.1, 0.1), Condition(0.05, 0.05)], 3, 0, CONFIG)
    reordered = scenario3_jobs([Condition(0.05, 0.05), Condition(0.1, 0.1)], 3, 0, CONFIG)
    assert {j.key: j.kwargs["seed"] for j in jobs} == {j.key: j.kwargs["seed"] for j in reordered}
    # beta and noise share the draws of their alpha (paired comparisons), keys stay distinct
    other = scenario3_jobs([Condition(0.1, 0.5, 2.0)], 3, 0, CONFIG)
    assert [j.kwargs["seed"] for j in other] == [j.kwargs["seed"] for j in jobs[:3]]
    assert not {j.key for j in other} & {j.key for j in jobs}


def test_config_validation_names_the_field():
    for kwargs, field in (({"runs": 0}, "runs"), ({"alphas": (0.05, 1.2)}, "alphas"), ({"beta": 0.0}, "beta"),
                          ({"parts": ("4",)}, "parts"), ({"runs": 10, "significance_runs": 5}, "significance_runs"),
                          ({"workers": 0}, "workers"), ({"seed": -1}, "seed")):  # fmt: skip
        with pytest.raises(ValueError, match=field):
            ReproduceConfig(**kwargs)
    with pytest.raises(ValueError, match="noise_scale"):
        Condition(0.1, 0.1, -1.0)
    with pytest.raises(ValueError, match="anytime must be a bool"):
        Condition(0.1, 0.1, anytime="no")
    # a late step answered by the previous plan is its own cell (its own result files)
    assert Condition(0.1, 0.1, deadline=0.02, anytime=False).name == "a0.1_b0.1_n1_dl0.02_replay"
    assert Condition(0.1, 0.1, deadline=0.02).name == "a0.1_b0.1_n1_dl0.02"


def test_resume_computes_only_missing_runs_and_matches(tmp_path, monkeypatch):
    calls = []

    def counting(**kwargs):
        calls.append((kwargs["condition"].alpha, kwargs["run"]))
        return montecarlo.run_scenario3(**kwargs)

    monkeypatch.setattr(reproduce, "run_scenario3", counting)
    cfg = ReproduceConfig(runs=3, alphas=(0.05, 0.5), out=str(tmp_path), max_steps=4, backend="serial", progress=False)
    rows, _ = Reproduction(cfg).scenario3([cfg.condition(a) for a in cfg.alphas], cfg.runs, "t")
    assert len(calls) == 6
    store = ResultStore(tmp_path / "store")
    keys = store.finished()
    assert len(keys) == 6
    # "Interrupt": two runs never finished; the rest keep their files untouched.
    for key in keys[1:3]:
        store.path(key).unlink()
    stamps = {k: store.path(k).stat().st_mtime_ns for k in keys if store.done(k)}
    calls.clear()
    again, timing = Reproduction(cfg).scenario3([cfg.condition(a) for a in cfg.alphas], cfg.runs, "t")
    assert len(calls) == 2 and timing["computed"] == 2 and timing["total"] == 6
    assert {k: store.path(k).stat().st_mtime_ns for k in stamps} == stamps
    assert store.finished() == keys
    assert _untimed(again) == _untimed(rows)  # the recomputed runs are the same runs
    assert len({(r["alpha"], r["run"]) for r in again}) == 6


def test_worker_count_does_not_change_results(tmp_path):
    conditions = [Condition(0.1, 0.1)]
    out = {}
    for workers, backend in ((1, "serial"), (2, "process")):
        cfg = ReproduceConfig(runs=2, alphas=(0.1,), out=str(tmp_path / backend), max_steps=3, backend=backend,
                              workers=workers, progress=False)  # fmt: skip
        rows, _ = Reproduction(cfg).scenario3(conditions, 2, "t")
        out[backend] = _untimed(rows)
    assert out["serial"] == out["process"]


def test_reproduce_smoke(tmp_path):
    """The command end to end at 4 runs per α on short episodes: files, schema, recomputation, intervals."""
    args = ["reproduce", "--runs", "4", "--max-steps", "25", "--samples", "2", "--out", str(tmp_path), "--no-progress",
            "--parts", "1", "2", "3"]  # fmt: skip
    assert main(args) == 0
    for name in ("scenario1.png", "scenario2.png", "scenario2_alpha0.05_vs_0.5.png", "scenario3_samples.png",
                 "scenario3_metrics.png"):  # fmt: skip
        assert (tmp_path / name).stat().st_size > 10_000, name
    with open(tmp_path / "scenario3_runs.csv") as handle:
        rows = list(csv.DictReader(handle))
    assert len(rows) == 16 and len({(r["alpha"], r["run"]) for r in rows}) == 16
    required = {"alpha", "beta", "noise_scale", "run", "seed", "success", "collision_free", "dropped", "kept",
                "mean_distance_error", "max_distance_error", "robot_effort", "solver_failures",
                "solver_fallbacks"}  # fmt: skip
    assert required <= set(rows[0])
    # Every metric in the CSV is recomputed from the stored trajectory.
    store = ResultStore(tmp_path / "store")
    cfg = ReproduceConfig(runs=4, max_steps=25, out=str(tmp_path))
    jobs = scenario3_jobs([cfg.condition(a) for a in cfg.alphas], 4, 0, cfg.task, 25)
    assert len(jobs) == len(rows)
    for job, row in zip(jobs, rows, strict=True):
        result = store.load(job.key)
        assert int(row["seed"]) == result["seed"] == job.kwargs["seed"]
        for key, value in trajectory_metrics(result["trajectory"], cfg.task).items():
            assert float(row[key]) == pytest.approx(value, rel=1e-9, abs=1e-12), key
    with open(tmp_path / "scenario3_summary.csv") as handle:
        summary = list(csv.DictReader(handle))
    assert [float(s["alpha"]) for s in summary] == list(cfg.alphas)
    for s in summary:
        for key in ("success", "collision_free", "kept", "mean_distance_error", "max_distance_error", "robot_effort",
                    "robot_effort_std"):  # fmt: skip
            assert float(s[f"{key}_low"]) <= float(s[key]) <= float(s[f"{key}_high"]), key
        mine = [r for r in rows if float(r["alpha"]) == float(s["alpha"])]
        assert float(s["success"]) == pytest.approx(np.mean([float(r["success"]) for r in mine]))
    table = (tmp_path / "scenario3_table.md").read_text()
    assert "| | paper | 75 | 73 | 71.5 | 59.5 |" in table
    with open(tmp_path / "scenario1_table.csv") as handle:
        assert [float(r["alpha"]) for r in csv.DictReader(handle)] == list(cfg.alphas)
    manifest = json.loads((tmp_path / "manifest.json").read_text())
    assert set(manifest["parts"]) == {"1", "2", "3"} and manifest["code"]["source_sha256"]


@pytest.mark.slow
def test_reproduce_studies_smoke(tmp_path):
    args = ["reproduce", "--runs", "2", "--significance-runs", "3", "--study-runs", "2", "--max-steps", "20",
            "--out", str(tmp_path), "--no-progress", "--parts", "significance", "responsibility",
            "sensitivity"]  # fmt: skip
    assert main(args) == 0
    assert "Cochran–Armitage" in (tmp_path / "significance.md").read_text()
    assert "β varies" in (tmp_path / "responsibility.md").read_text()
    assert "noise × 2" in (tmp_path / "sensitivity.md").read_text()


def test_reproduce_soft_part_smoke(tmp_path):
    args = ["reproduce", "--runs", "2", "--max-steps", "8", "--alphas", "0.05", "--out", str(tmp_path),
            "--no-progress", "--parts", "soft", "--workers", "1"]  # fmt: skip
    assert main(args) == 0
    text = (tmp_path / "soft.md").read_text()
    for name in ("| 0.05 | 0.05 | hard |", "| 0.05 | 0.05 | soft |", "| 0.05 | 0.05 | fallback |"):
        assert name in text
    rows = (tmp_path / "soft_runs.csv").read_text().splitlines()
    assert len(rows) == 1 + 3 * 2 and "penetration_depth" in rows[0] and "obstacles" in rows[0]


def test_reproduce_adaptive_part_smoke(tmp_path):
    args = ["reproduce", "--runs", "1", "--max-steps", "8", "--alphas", "0.05", "--out", str(tmp_path),
            "--no-progress", "--parts", "adaptive", "--workers", "1"]  # fmt: skip
    assert main(args) == 0
    text = (tmp_path / "adaptive.md").read_text()
    assert "| 0.05 | fixed |" in text and "| 0.05 | adaptive |" in text and "switch" in text
    assert (tmp_path / "adaptive_estimates.png").stat().st_size > 1000
    rows = (tmp_path / "adaptive_runs.csv").read_text().splitlines()
    assert len(rows) == 1 + 2 and "adapt" in rows[0]


@pytest.mark.parametrize("deadline", [None, 0.02])
def test_a_real_time_scenario3_run_primes_its_first_step(deadline):
    """With a deadline the first step is solved before the loop (GNEExpert.prime): the solver counts it, the
    step times do not."""
    condition = montecarlo.Condition(0.5, 0.5, 1.0, "fallback", deadline)
    run = montecarlo.run_scenario3(condition, 0, 0, montecarlo.episode_config(), max_steps=3)
    primed = deadline is not None
    assert len(run["step_times"]) == 3 - primed and run["solver"]["solver_steps"] == 3
