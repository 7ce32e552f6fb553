"""A sharded learner through the whole system: two learner processes train halves of
TEXPLORE's Light World model on every experience, the planner plans on their parts
combined."""

from __future__ import annotations

from pathlib import Path

import pytest

from tests.integration.conftest import Processes, read_episodes, read_json, rtmba_cmd


@pytest.mark.slow
def test_two_learner_shards_learn_and_the_planner_loads_combined_models(
        processes: Processes, tmp_path: Path) -> None:
    run_dir = tmp_path / "run"
    log = tmp_path / "supervisor.log"
    proc = processes.start(
        rtmba_cmd("run", "--env", "lightworld", "--agent", "texplore", "--learner-shards", "2",
                  "--episodes", "2", "--max-steps", "40", "--rollouts", "10", "--seed", "1",
                  "--run-dir", str(run_dir), "--timeout", "120", "--quiet"),
        log=log,
    )
    assert proc.wait(timeout=150) == 0, log.read_text()[-3000:]
    metrics = read_json(run_dir / "metrics.json")
    steps = sum(int(r["steps"]) for r in read_episodes(run_dir))
    assert steps == 80 == metrics["experiences"]["sent"]
    learners = metrics["learners"]
    assert sorted(learners) == ["learner0", "learner1"]
    for shard in learners.values():
        assert shard["learned"] == steps  # every shard learns every experience
        assert shard["model_versions"] > 1
    planner = metrics["planner"]
    # Budgeted: every experience made both shards publish a part of the same data, and
    # each such pair became one model the planner loaded.
    assert planner["combine_ms"]["n"] >= steps
    assert planner["models_loaded"] >= steps
    assert "rejected" not in planner, planner.get("rejected")
