"""Options generated from config dataclasses: names, types, defaults, help from field docs, presets."""

from __future__ import annotations

import argparse
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

import pytest

from training.bc import PRESETS, BCConfig
from training.cli import build_parser
from training.cli.args import add_config, build, field_docs
from training.deploy import load_controller
from training.policy import PolicyConfig


@dataclass(frozen=True)
class Example:
    """An example config.

    Attributes:
        listed: Documented in the class docstring,
            over two lines.
    """

    listed: int = 3
    count: int = 2
    """How many [-], in [1, 10]."""
    rate: float | None = None
    """A rate [1/s]; ``None`` means none."""
    mode: Literal["a", "b"] = "a"
    """The mode."""
    pair: tuple[float, float] = (0.0, 1.0)
    """A (low, high) pair [m]."""
    maybe_pair: tuple[float, float] | None = None
    """An optional pair."""
    values: tuple[float, ...] = ()
    """Any number of values."""
    mix: tuple[tuple[str, float], ...] = (("x", 1.0),)
    """NAME=WEIGHT items."""
    flag: bool = False
    """A switch."""

    def __post_init__(self) -> None:
        if not 1 <= self.count <= 10:
            raise ValueError(f"count must be in [1, 10], got {self.count!r}")


def parse(argv: list[str], defaults: dict | None = None) -> Example:
    parser = argparse.ArgumentParser()
    added = add_config(parser, Example, defaults=defaults)
    assert added == ["listed", "count", "rate", "mode", "pair", "maybe_pair", "values", "mix", "flag"]
    return build(Example, parser.parse_args(argv))


def test_field_docs_come_from_attribute_docstrings_and_the_attributes_section():
    docs = field_docs(Example)
    assert docs["count"] == "How many [-], in [1, 10]."
    assert docs["listed"] == "Documented in the class docstring, over two lines."
    assert docs["rate"] == "A rate [1/s]; None means none."  # reStructuredText literals stripped


def test_defaults_types_and_conversions():
    assert parse([]) == Example()
    config = parse(["--count", "4", "--rate", "2.5", "--mode", "b", "--pair", "1", "2", "--values", "1", "2", "3",
                    "--mix", "p=0.25", "q", "--flag", "--maybe-pair", "3", "4"])  # fmt: skip
    assert config == Example(3, 4, 2.5, "b", (1.0, 2.0), (3.0, 4.0), (1.0, 2.0, 3.0), (("p", 0.25), ("q", 1.0)), True)
    assert parse(["--rate", "none", "--maybe-pair", "none", "--no-flag"]).rate is None


@pytest.mark.parametrize(
    "argv", [["--count", "x"], ["--mode", "c"], ["--pair", "1"], ["--maybe-pair", "1", "2", "3"], ["--mix", "=2"]]
)
def test_malformed_values_are_argparse_errors(argv):
    with pytest.raises(SystemExit):
        parse(argv)


def test_the_config_validates_what_the_parser_cannot():
    with pytest.raises(ValueError, match=r"count must be in \[1, 10\], got 11"):
        parse(["--count", "11"])


def test_a_preset_sets_defaults_and_options_still_override():
    assert parse([], defaults={"count": 7}).count == 7
    assert parse(["--count", "5"], defaults={"count": 7}).count == 5
    args = build_parser("train", ["--preset", "bc_deep"]).parse_args(["--preset", "bc_deep", "--epochs", "5"])
    assert build(PolicyConfig, args).hidden == (256, 256, 256) and build(BCConfig, args).epochs == 5


def test_the_defaults_are_the_shipped_recipe():
    """``hrc train`` without options trains ``bc_mixed``; each preset is what its shipped network was trained with."""
    assert PRESETS["bc_mixed"] == {
        key: value for key, value in {**vars(PolicyConfig()), **vars(BCConfig())}.items() if key in PRESETS["bc_mixed"]
    }
    for name, preset in PRESETS.items():
        meta = load_controller(Path(__file__).resolve().parents[3] / "results" / "imitation" / name / "policy.npz").meta
        for key, value in preset.items():
            if key in meta["bc"]:
                assert meta["bc"][key] == value, (name, key)


@pytest.mark.parametrize("command", ["dataset", "dagger", "evaluate"])
def test_the_episode_options_set_the_obstacle_slots_of_the_task(command):
    from training.cli.dataset import build_distribution

    parser = build_parser(command, [])
    extra = ["--dataset", "x", "--init", "y.pt"] if command == "dagger" else []
    args = parser.parse_args([*extra, "--max-obstacles", "5", "--obstacles", "4", "5"])
    distribution = build_distribution(args)
    assert distribution.config.max_obstacles == 5 and distribution.obstacles == (4, 5)
    assert build_distribution(parser.parse_args(extra)).config.max_obstacles == 3
    with pytest.raises(ValueError, match=r"config\.max_obstacles=3"):
        build_distribution(parser.parse_args([*extra, "--obstacles", "4", "5"]))
