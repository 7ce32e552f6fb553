"""A budgeted run gives the same episodes in one process (``--local``) as on the bus.

Same seed, same flags: the env's episodes, every reward and every step count, and the
actions the actor took (its experience log) must be identical, for TEXPLORE with UCT and
with value iteration on its forest (R-Max: tests/integration/test_rmax_taxi_run.py).
"""

from __future__ import annotations

from pathlib import Path

import pytest

from shared.experience_log import read_log
from tests.integration.conftest import Processes, read_episodes, read_json, rtmba_cmd

CASES = {
    "texplore-uct": ["--agent", "texplore", "--rollouts", "20", "--planner-opt", "max_depth=20",
                     "--max-steps", "60"],
    "texplore-vi": ["--agent", "texplore", "--planner", "value_iteration", "--rollouts", "1",
                    "--planner-opt", "exploration=ee", "--max-steps", "15"],
}


def actions(run_dir: Path) -> list[int]:
    return [r["a"] for r in read_log(next(run_dir.glob("state/actor-*/experiences.log")))]


@pytest.mark.slow
@pytest.mark.parametrize("case", sorted(CASES))
def test_local_and_bus_runs_are_identical(case: str, processes: Processes,
                                          tmp_path: Path) -> None:
    flags = ["--env", "taxi", "--env-opt", "deterministic=true", "--episodes", "20",
             "--seed", "5", "--quiet", "--timeout", "500", *CASES[case]]
    runs = {}
    for mode in ("bus", "local"):
        run_dir = tmp_path / mode
        extra = ["--local"] if mode == "local" else []
        proc = processes.start(rtmba_cmd("run", *flags, *extra, "--run-dir", str(run_dir)),
                               log=tmp_path / f"{mode}.log")
        assert proc.wait(timeout=560) == 0, (tmp_path / f"{mode}.log").read_text()[-3000:]
        runs[mode] = run_dir
    episodes = {m: [(r["reward"], r["steps"]) for r in read_episodes(d)]
                for m, d in runs.items()}
    assert len(episodes["bus"]) == 20
    assert episodes["local"] == episodes["bus"]
    assert actions(runs["local"]) == actions(runs["bus"])
    bus = read_json(runs["bus"] / "metrics.json")
    # On the bus every step was planned once, on the model that held the step into it.
    assert bus["planner"].get("plans_without_newest_model", 0) == 0
    assert bus["actor"]["fallback_actions"] == 0
    local = read_json(runs["local"] / "metrics.json")
    print(f"{case}: {sum(int(s) for _, s in episodes['bus'])} steps; bus {bus['run']['wall_s']} s, "
          f"local {local['run']['wall_s']} s")
