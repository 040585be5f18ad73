"""Smoke runs of the ``hrc`` command on tiny budgets."""

import csv

import numpy as np
import pytest

from hrc_env.metrics import load_trajectory
from training.cli import main


def test_simulate_formation_writes_trajectories_figure_and_table(tmp_path):
    assert main(["simulate", "--scenario", "2", "--controller", "formation", "--alpha", "0.05", "0.5",
                 "--max-steps", "8", "--out", str(tmp_path)]) == 0  # fmt: skip
    assert (tmp_path / "scenario2.png").stat().st_size > 10_000
    run = load_trajectory(tmp_path / "scenario2_alpha0.05.npz")
    assert run.steps == 8 and run.label == "α = 0.05"
    np.testing.assert_allclose(run.positions[0, 0], [-1.5, 6.5])
    with open(tmp_path / "scenario2_metrics.csv") as handle:
        rows = list(csv.DictReader(handle))
    assert [float(r["alpha"]) for r in rows] == [0.05, 0.5]
    assert float(rows[0]["steps"]) == 8


def test_simulate_video(tmp_path):
    main(["simulate", "--scenario", "3", "--controller", "formation", "--alpha", "0.1", "--max-steps", "4",
          "--out", str(tmp_path), "--video"])  # fmt: skip
    import imageio.v3 as iio

    frames = iio.imread(tmp_path / "scenario3_alpha0.1.mp4")
    assert frames.shape[0] == 5 and frames.shape[-1] == 3


def test_simulate_game_expert_tiny_budget(tmp_path):
    """The README's main command, on a 3-step budget."""
    assert main(["simulate", "--scenario", "2", "--alpha", "0.05", "--max-steps", "3", "--out", str(tmp_path)]) == 0
    with open(tmp_path / "scenario2_metrics.csv") as handle:
        row = next(csv.DictReader(handle))
    assert row["controller"] == "game" and float(row["solver_steps"]) == 3
    assert float(row["solver_unrecovered"]) == 0 and (tmp_path / "scenario2.png").exists()


def test_simulate_soft_adaptive_expert_tiny_budget(tmp_path):
    args = ["simulate", "--scenario", "3", "--alpha", "0.5", "--obstacles", "soft", "--adapt", "--max-steps", "4",
            "--out", str(tmp_path)]  # fmt: skip
    assert main(args) == 0
    with open(tmp_path / "scenario3_metrics.csv") as handle:
        row = next(csv.DictReader(handle))
    assert float(row["solver_soft_steps"]) == float(row["solver_steps"]) == 4
    assert main(["simulate", "--scenario", "2", "--adapt", "--out", str(tmp_path / "never")]) == 2


def test_user_errors_print_one_line_and_exit_2(tmp_path, capsys):
    out = tmp_path / "never"
    assert main(["simulate", "--alpha", "2", "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert err.strip() == "hrc simulate: error: alpha must be in (0.0, 1.0), got 2.0"
    assert not out.exists()  # nothing is written before the config is valid
    with pytest.raises(SystemExit) as bad_choice:
        main(["simulate", "--scenario", "7"])
    assert bad_choice.value.code == 2
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("hrc simulate: error: argument --scenario: invalid choice")


def test_no_or_unknown_command_prints_usage_and_exits_2(capsys):
    for argv in ([], ["fly"]):
        with pytest.raises(SystemExit) as exit_:
            main(argv)
        assert exit_.value.code == 2
        err = capsys.readouterr().err
        assert "usage: hrc" in err and "error:" in err
    assert main(["--help"]) == 0 and "simulate" in capsys.readouterr().out


def test_debug_shows_the_traceback(capsys):
    assert main(["simulate", "--alpha", "2", "--debug"]) == 2
    assert "Traceback" in capsys.readouterr().err
