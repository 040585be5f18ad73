"""Learning curves: logs read back, seeds summarised on a common grid, a figure drawn."""

from __future__ import annotations

import csv

import numpy as np
import pytest

from training.rl.curves import curve, plot_curves, read_log


def write(path, rows):
    with path.open("w", newline="") as handle:
        writer = csv.DictWriter(handle, fieldnames=list(rows[0]))
        writer.writeheader()
        writer.writerows(rows)
    return path


def test_curves_average_seeds_on_a_common_grid_and_skip_missing_points(tmp_path):
    a = write(tmp_path / "a.csv", [{"steps": s, "eval_safe": v} for s, v in ((100, 0.0), (200, ""), (300, 1.0))])
    b = write(tmp_path / "b.csv", [{"steps": s, "eval_safe": 0.5} for s in (100, 200, 300, 400)])
    logs = [read_log(a), read_log(b)]
    assert np.isnan(logs[0]["eval_safe"][1])
    c = curve(logs, "eval_safe", points=3)
    np.testing.assert_allclose(c["steps"], [100, 200, 300])  # up to the shortest run
    np.testing.assert_allclose(c["mean"], [0.25, 0.5, 0.75])
    np.testing.assert_allclose(c["low"], [0.0, 0.5, 0.5])
    np.testing.assert_allclose(c["high"], [0.5, 0.5, 1.0])
    with pytest.raises(ValueError, match="no run logs"):
        curve([read_log(a)], "episode_safe")
    figure = plot_curves({"method": logs}, [("eval_safe", "safe")], tmp_path / "fig.png")
    assert figure.stat().st_size > 5_000
