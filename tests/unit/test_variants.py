"""Agent variants of an experiment: NAME:KEY=VALUE, keys found in the learner's or the
planner's options, values checked by their options classes."""

from __future__ import annotations

import pytest

from rtmba.experiment import Experiment, build_parser
from rtmba.variants import parse_variant
from shared.options import OptionError


def test_keys_go_to_the_part_that_has_them() -> None:
    v = parse_variant("gp-rmax:exploration=none:max_sweeps=50")
    assert v.agent == "gp-rmax"
    assert v.learner == (("exploration", "none"),)
    assert v.planner == (("max_sweeps", "50"),)
    assert v.run_args() == ["--learner-opt", "exploration=none", "--planner-opt",
                            "max_sweeps=50"]
    assert parse_variant("rmax").run_args() == []


@pytest.mark.parametrize(("text", "why"), [
    ("gp-rmax:exploration", "not KEY=VALUE"),
    ("gp-rmax:explorashun=none", "not one of"),
    ("gp-rmax:exploration=sometimes", "exploration"),
    ("gp-rmax:max_points=0", "max_points"),
    ("gp-rmax:robot.kernel=ard", "prefix"),
    ("qlearning:planner.max_states=5", "runs no planner"),
    ("nosuchagent", "unknown agent"),
])
def test_bad_variants_say_why(text: str, why: str) -> None:
    with pytest.raises(OptionError, match=why):
        parse_variant(text)


def test_an_experiment_cell_runs_the_variant(tmp_path) -> None:  # type: ignore[no-untyped-def]
    args = build_parser().parse_args([
        "--agents", "gp-rmax,gp-rmax:exploration=grid", "--envs", "mountaincar",
        "--episodes", "2", "--seeds", "1", "--out", str(tmp_path)])
    exp = Experiment(args)
    commands = {c.agent: exp.command(c) for c in exp.cells}
    plain, grid = commands["gp-rmax"], commands["gp-rmax:exploration=grid"]
    assert plain[plain.index("--agent") + 1] == grid[grid.index("--agent") + 1] == "gp-rmax"
    assert "--learner-opt" not in plain
    assert grid[grid.index("--learner-opt") + 1] == "exploration=grid"
