"""The in-process TEXPLORE runner: its run directories read like a bus run's."""

from __future__ import annotations

import json
from pathlib import Path

from rtmba.plots import read_run_dir
from rtmba.texplore_inprocess import RunConfig, main, run
from services.env.registry import make_env


def test_a_short_run_counts_every_step_and_closes_its_episodes() -> None:
    cfg = RunConfig(steps=120, rollouts=5, max_steps_per_episode=30)
    res = run(make_env("tworooms", None, 4), cfg, 4)
    assert len(res.rewards) == 120
    assert sum(res.lengths) <= 120 and len(res.lengths) >= 3  # the 30-step cap closes them
    assert len(res.returns) == len(res.terminals) == len(res.ends_s) == len(res.lengths)
    assert res.ends_s == sorted(res.ends_s)
    done = 0
    for ret, n in zip(res.returns, res.lengths, strict=True):
        assert ret == sum(res.rewards[done:done + n])
        done += n


def test_out_writes_run_dirs_that_plot_and_summary_read(tmp_path: Path, capsys) -> None:
    main(["--env", "tworooms", "--env-opt", "delay=1", "--history", "1", "--steps", "150",
          "--rollouts", "5", "--max-steps", "40", "--seeds", "2", "3", "--out", str(tmp_path)])
    for seed in (2, 3):
        d = tmp_path / f"seed{seed}"
        got = read_run_dir(d)
        assert got is not None
        assert (got.agent, got.env, got.seed) == ("texplore", "tworooms", seed)
        # Named by its settings, history included, as a bus run with them would be.
        assert got.variant == "delay1-hist1" and got.mode == "K 5"
        result = json.loads((d / "result.json").read_text())
        assert len(result["rewards"]) == 150
        assert got.rewards == result["returns"] and len(got.rewards) >= 3
        assert sum(got.steps) <= 150
        assert all(w >= 0 for w in got.wall_s)  # each episode's own duration
    last = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert len(last["cumulative"]) == 2


def test_run_dirs_name_their_exploration_and_joint_effects(tmp_path: Path) -> None:
    main(["--env", "fourrooms", "--steps", "40", "--rollouts", "3", "--seeds", "1",
          "--variance", "1", "--novelty", "3", "--joint", "--out", str(tmp_path)])
    got = read_run_dir(tmp_path / "seed1")
    assert got is not None and got.mode == "K 3, VANIR, joint" and got.variant == "v1n3"


def test_value_iteration_only_flags_are_refused_with_uct(capsys) -> None:
    import pytest

    with pytest.raises(SystemExit) as exc:
        main(["--steps", "5", "--ee-unsure"])
    assert exc.value.code == 2
    assert "--planner value_iteration" in capsys.readouterr().err
