"""A fleet on the bus: several env+actor pairs feeding one learner, one planner serving
each actor's state; and several planners searching the same states (root-parallel)."""

from __future__ import annotations

import csv
from pathlib import Path

from tests.integration.conftest import Processes, read_json, rtmba_cmd


def rows(path: Path) -> list[dict[str, str]]:
    with path.open() as fh:
        return [r for r in csv.DictReader(fh) if r.get("total_steps")]


def test_three_actors_feed_one_learner_and_each_gets_its_own_plans(
        processes: Processes, tmp_path: Path) -> None:
    run_dir = tmp_path / "run"
    proc = processes.start(rtmba_cmd(
        "run", "--env", "taxi", "--agent", "rmax", "--actors", "3", "--episodes", "9",
        "--rollouts", "1", "--seed", "2", "--max-steps", "300", "--run-dir", str(run_dir),
        "--timeout", "240"), log=tmp_path / "supervisor.log")
    assert proc.wait(timeout=260) == 0, (tmp_path / "supervisor.log").read_text()[-3000:]
    combined = rows(run_dir / "episodes.csv")
    assert len(combined) >= 9
    per_actor = {a: rows(run_dir / f"episodes-{a}.csv") for a in ("actor0", "actor1", "actor2")}
    assert all(per_actor.values()), "every actor finished episodes of its own"
    # The combined file holds each actor's episodes in its own order, counting the fleet's
    # experience as it goes.
    for actor, own in per_actor.items():
        mine = [r for r in combined if r["actor"] == actor]
        assert [r["actor_episode"] for r in mine] == [r["episode"] for r in own[:len(mine)]]
    steps = [int(r["steps"]) for r in combined]
    assert [int(r["total_steps"]) for r in combined] == [sum(steps[:i + 1])
                                                         for i in range(len(steps))]
    # Different seeds: the actors' first episodes are not the same episode.
    assert len({(own[0]["reward"], own[0]["steps"]) for own in per_actor.values()}) > 1

    metrics = read_json(run_dir / "metrics.json")
    assert metrics["experiences"]["sent"] == metrics["experiences"]["learned"]
    assert metrics["experiences"]["sent"] >= sum(steps)
    actors = metrics["actors"]
    assert sorted(actors) == ["actor0", "actor1", "actor2"]
    for actor, values in actors.items():
        assert values["actions"] > 0, actor
        # Budgeted: every action waited for a plan made for that actor's own state.
        assert values.get("fallback_actions", 0) == 0, actor
        assert values.get("budget_timeouts", 0) == 0, actor
    assert sorted(metrics["envs"]) == ["env0", "env1", "env2"]
    for name in ("env0", "env1", "env2", "actor0", "actor1", "actor2", "learner", "planner"):
        assert metrics["services"][name]["restarts"] == 0
        assert (run_dir / "logs" / f"{name}.log").exists()


def test_two_planners_search_the_same_root_and_the_actor_combines_them(
        processes: Processes, tmp_path: Path) -> None:
    run_dir = tmp_path / "run"
    proc = processes.start(rtmba_cmd(
        "run", "--env", "taxi", "--agent", "texplore", "--planner", "uct", "--planners", "2",
        "--episodes", "2", "--max-steps", "60", "--rollouts", "40", "--seed", "1",
        "--run-dir", str(run_dir), "--timeout", "240"), log=tmp_path / "supervisor.log")
    assert proc.wait(timeout=260) == 0, (tmp_path / "supervisor.log").read_text()[-3000:]
    metrics = read_json(run_dir / "metrics.json")
    planners = metrics["planners"]
    assert sorted(planners) == ["planner0", "planner1"]
    assert all(p["policies_published"] > 0 for p in planners.values())
    actor = metrics["actor"]
    assert actor.get("root_parallel_rows", 0) > 0
    # (A planner slower to start than the other may cost the first action a budget
    # timeout: the actor waits for the rollouts of both.)
    assert actor.get("fallback_actions", 0) == 0


def test_a_stopped_fleet_resumes_each_actor_where_it_was(processes: Processes,
                                                         tmp_path: Path) -> None:
    run_dir = tmp_path / "run"
    first = processes.start(rtmba_cmd(
        "run", "--env", "taxi", "--agent", "rmax", "--actors", "2", "--episodes", "4",
        "--rollouts", "1", "--seed", "5", "--max-steps", "200", "--run-dir", str(run_dir),
        "--timeout", "200"), log=tmp_path / "first.log")
    assert first.wait(timeout=220) == 0, (tmp_path / "first.log").read_text()[-3000:]
    before = rows(run_dir / "episodes.csv")
    learned_before = read_json(run_dir / "metrics.json")["experiences"]["learned"]
    second = processes.start(rtmba_cmd(
        "run", "--resume", str(run_dir), "--episodes", str(len(before) + 4), "--timeout",
        "200"), log=tmp_path / "second.log")
    assert second.wait(timeout=220) == 0, (tmp_path / "second.log").read_text()[-3000:]
    after = rows(run_dir / "episodes.csv")
    assert len(after) >= len(before) + 4
    assert after[:len(before)] == before  # nothing merged twice, nothing rewritten
    assert [int(r["episode"]) for r in after] == list(range(1, len(after) + 1))
    for actor in ("actor0", "actor1"):
        own = rows(run_dir / f"episodes-{actor}.csv")
        assert [int(r["episode"]) for r in own] == list(range(1, len(own) + 1))
        merged = [int(r["actor_episode"]) for r in after if r["actor"] == actor]
        assert merged == sorted(merged) and len(set(merged)) == len(merged)
    assert read_json(run_dir / "metrics.json")["experiences"]["learned"] > learned_before
