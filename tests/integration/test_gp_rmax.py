"""GP-RMAX through the real services on Mountain Car: over the bus budgeted and in one
process (``--local``), which must give the bus's episodes, and in real time, where the
actor interpolates the planner's grid policy at its own rate."""

from __future__ import annotations

import sys
from pathlib import Path

import pytest

from tests.integration.conftest import Processes, read_json
from tests.integration.test_model_learners import episodes, run

EPISODES = 3


def experiment(out: Path, *mode: str, max_steps: int = 150) -> list[str]:
    return [sys.executable, "-m", "rtmba.experiment", "--agents", "gp-rmax",
            "--envs", "mountaincar", "--seeds", "2", "--episodes", str(EPISODES),
            "--max-steps", str(max_steps), "--timeout", "300", "--progress-every", "5",
            "--out", str(out), *mode]


@pytest.mark.slow
def test_budgeted_on_the_bus_and_in_one_process_alike(processes: Processes,
                                                      tmp_path: Path) -> None:
    bus, local = tmp_path / "bus", tmp_path / "local"
    run(processes, experiment(bus, "--rollouts", "1"), tmp_path / "bus.log")
    run(processes, experiment(local, "--rollouts", "1", "--local"), tmp_path / "local.log")
    cell = Path("mountaincar") / "gp-rmax" / "seed2"
    services = {s["name"] for s in read_json(bus / cell / "services.json")}
    assert services == {"router", "env", "learner", "planner", "actor"}
    metrics = read_json(bus / cell / "metrics.json")
    on_bus = episodes(bus / cell)
    assert len(on_bus) == EPISODES
    # every step learned, after the env's seed experiences (Mountain Car gives the goal's)
    assert metrics["experiences"]["learned"] == sum(k for _, k in on_bus) + \
        metrics["learner"].get("seed_experiences", 0)
    assert metrics["actor"]["fallback_actions"] == 0
    assert metrics["actor"].get("budget_timeouts", 0) == 0
    assert on_bus == episodes(local / cell)


@pytest.mark.slow
def test_real_time_keeps_the_rate(processes: Processes, tmp_path: Path) -> None:
    out = tmp_path / "rt"
    run(processes, experiment(out, "--rate", "20"), tmp_path / "rt.log")
    cell = out / "mountaincar" / "gp-rmax" / "seed2"
    actor = read_json(cell / "metrics.json")["actor"]
    steps = sum(k for _, k in episodes(cell))
    assert len(episodes(cell)) == EPISODES
    assert actor.get("deadline_misses", 0) == 0, actor
    # the actor acted on the planner's interpolated values, not on fallbacks
    assert actor["fallback_actions"] < steps / 10, actor
