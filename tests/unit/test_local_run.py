"""``rtmba run --local``: the agent in one process, writing a bus run's run directory."""

from __future__ import annotations

import csv
import json
import tomllib
from pathlib import Path

import pytest

from rtmba.cli import main
from rtmba.runs import read_run_dir
from shared.experience_log import read_log


def _run(tmp_path: Path, *flags: str, name: str = "run") -> Path:
    run_dir = tmp_path / name
    assert main(["run", "--local", "--quiet", "--run-dir", str(run_dir), *flags]) == 0
    return run_dir


def test_a_step_budget_ends_the_run_and_the_cap_closes_episodes(tmp_path: Path) -> None:
    d = _run(tmp_path, "--env", "tworooms", "--agent", "texplore", "--planner", "uct",
             "--steps", "120", "--rollouts", "5", "--max-steps", "30", "--seed", "4")
    with (d / "episodes.csv").open() as fh:
        rows = list(csv.DictReader(fh))
    assert int(rows[-1]["total_steps"]) == 120 and len(rows) >= 4  # cut at 30 steps each
    assert all(int(r["steps"]) <= 30 for r in rows)
    log = read_log(next(d.glob("state/actor-*/experiences.log")))
    assert len(log) == 120
    # Each episode's return is the sum of its logged rewards; steps count up from 0.
    done = 0
    for row in rows:
        n = int(row["steps"])
        part = log[done:done + n]
        assert [r["step"] for r in part] == list(range(n))
        assert float(row["reward"]) == pytest.approx(sum(r["r"] for r in part))
        done += n
    metrics = json.loads((d / "metrics.json").read_text())
    assert metrics["mode"] == "local" and metrics["run"]["steps"] == 120
    learner = metrics["learner"]
    assert learner["learned"] - learner["seed_experiences"] == 120
    assert metrics["planner"]["plans"] == 120
    assert metrics["planner"]["updates"] == 5 * 120  # K rollouts from every root


def test_its_config_holds_every_option_and_plot_reads_it_like_a_bus_run(tmp_path: Path
                                                                         ) -> None:
    d = _run(tmp_path, "--env", "fourrooms", "--agent", "texplore", "--steps", "40",
             "--rollouts", "3", "--seed", "1", "--planner-opt", "exploration=vanir",
             "--learner-opt", "joint=true")
    conf = tomllib.loads((d / "config.toml").read_text())
    # The resolved options, defaults included: a resumed or repeated run reads the same.
    assert conf["learner"]["options"]["n_trees"] == 5 and conf["learner"]["options"]["joint"]
    assert conf["planner"]["algorithm"] == "uct"
    assert conf["planner"]["options"]["variance"] == 1.0
    assert conf["planner"]["options"]["novelty"] == 3.0
    run = read_run_dir(d)
    assert run is not None and (run.agent, run.env, run.seed) == ("texplore", "fourrooms", 1)
    assert run.mode == "K 3, VANIR, joint" and run.variant == "v1n3"


def test_the_same_seed_gives_the_same_run(tmp_path: Path) -> None:
    flags = ["--env", "taxi", "--agent", "texplore", "--steps", "150", "--rollouts", "10",
             "--seed", "3", "--planner-opt", "max_depth=20"]
    a, b = _run(tmp_path, *flags, name="a"), _run(tmp_path, *flags, name="b")
    rewards = [[r["r"] for r in read_log(next(d.glob("state/actor-*/experiences.log")))]
               for d in (a, b)]
    assert rewards[0] == rewards[1] and len(rewards[0]) == 150


@pytest.mark.parametrize(("flags", "said"), [
    (["--agent", "texplore", "--planner-opt", "ee_unsure=true"],
     "--planner value_iteration"),
    (["--agent", "texplore", "--learner-opt", "n_tres=3"], "did you mean 'n_trees'"),
    (["--agent", "texplore", "--learner-opt", "variance=1"], "planner.options"),
    (["--agent", "rmax", "--planner-opt", "exploration=ee"], "TEXPLORE forest"),
    (["--agent", "texplre"], "did you mean 'texplore'"),
    (["--agent", "qlearning", "--planner", "uct"], "runs no planner"),
    (["--agent", "rmax", "--planner", "uct"], "cannot plan on rmax's tabular model"),
    (["--agent", "texplore", "--learner-opt", "history=1"], "must be equal"),
    (["--agent", "texplore", "--set", "actor.rate_hzz=3"], "did you mean 'rate_hz'"),
    (["--agent", "texplore", "--set", "bus.mode=peer"], "SECTION one of"),
    (["--agent", "rmax", "--actors", "3"], "3 actors and 1 planners need the bus"),
    (["--agent", "texplore", "--planners", "2"], "1 actors and 2 planners need the bus"),
    (["--agent", "rmax", "--set", "run.actors=0"], "actors"),
])
def test_bad_options_are_refused_before_anything_runs(tmp_path: Path, capsys, flags,
                                                      said) -> None:
    run_dir = tmp_path / "never"
    code = main(["run", "--local", "--env", "taxi", "--steps", "5", "--run-dir", str(run_dir),
                 *flags])
    assert code == 2
    assert said in capsys.readouterr().err
    assert not run_dir.exists()
