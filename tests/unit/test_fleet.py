"""A fleet: one planner's roots per env, the combined episodes file, the process list."""

from __future__ import annotations

import csv
from pathlib import Path

from deploy.fleet_episodes import FleetEpisodes, actor_episodes_name
from deploy.supervisor import Supervisor, instance_ids
from services.planner.roots import Roots
from shared.config import build
from shared.messages import Observation


def obs(env: str, seq: int, episode: int = 0, step: int | None = None,
        action: int | None = 1, done: bool = False) -> Observation:
    return Observation(run="r", env_id=env, seq=seq, episode=episode,
                       step=seq if step is None else step, state=[float(seq), 0.0],
                       last_action=action, terminated=done)


def test_each_env_has_its_own_root_and_history() -> None:
    roots = Roots(history_len=2)
    roots.observe(obs("env0", 0, action=None), now=0.0)
    roots.observe(obs("env1", 0, action=None), now=0.1)
    pair, reward = roots.observe(obs("env0", 1, action=3), now=0.2)
    assert pair is not None and pair[1] == 3 and pair[0].tolist() == [0.0, 0.0]
    assert reward == (0, 0.0)  # env0's episode 0 is global episode 0
    roots.observe(obs("env1", 1, action=2), now=0.3)
    assert sorted(roots.by_env) == ["env0", "env1"]
    assert roots.by_env["env0"].obs.seq == 1 and roots.by_env["env1"].obs.seq == 1
    assert roots.by_env["env0"].history[-1] == 3 and roots.by_env["env1"].history[-1] == 2
    # An older observation of env0 arriving late does not move its root back.
    roots.observe(obs("env0", 0, action=None), now=0.4)
    assert roots.by_env["env0"].obs.seq == 1


def test_episodes_of_envs_get_one_global_numbering() -> None:
    roots = Roots(0)
    assert roots.episode("env1", 0) == 0
    assert roots.episode("env0", 0) == 1
    assert roots.episode("env1", 0) == 0
    assert roots.episode("env1", 1) == 2


def test_budgeted_plans_each_root_once_its_step_is_learned_longest_waiting_first() -> None:
    roots = Roots(0)
    roots.observe(obs("env0", 0, action=None), now=0.0)
    roots.observe(obs("env1", 0, action=None), now=0.0)
    roots.observe(obs("env1", 1), now=1.0)  # env1 reached seq 1 by a step
    roots.observe(obs("env0", 1), now=2.0)
    # The model learned env0's step but not env1's: only env0 is due.
    due = roots.due({"env0": 1, "env1": 0}, 1, cover_wait_s=5.0, now=2.5)
    assert due is not None and due[0].env_id == "env0" and due[1] is True
    assert roots.due({"env0": 1, "env1": 0}, 1, cover_wait_s=5.0, now=2.6) is None
    # After the cover wait env1 goes ahead on the model there is, marked not covered...
    due = roots.due({"env0": 1, "env1": 0}, 1, cover_wait_s=5.0, now=6.5)
    assert due is not None and due[0].env_id == "env1" and due[1] is False
    # ...and is planned again when its step is learned.
    due = roots.due({"env0": 1, "env1": 1}, 1, cover_wait_s=5.0, now=6.6)
    assert due is not None and due[0].env_id == "env1" and due[1] is True
    # Both waiting and both learned: the one that waited longer goes first.
    roots.observe(obs("env1", 2), now=7.0)
    roots.observe(obs("env0", 2), now=8.0)
    due = roots.due({"env0": 2, "env1": 2}, 2, cover_wait_s=5.0, now=9.0)
    assert due is not None and due[0].env_id == "env1"


def test_terminal_roots_are_not_planned() -> None:
    roots = Roots(0)
    roots.observe(obs("env0", 0, action=None), now=0.0)
    roots.observe(obs("env0", 1, done=True), now=1.0)
    assert roots.live() == [] and roots.next_in_turn() is None
    assert roots.due({"env0": 1}, 1, cover_wait_s=0.0, now=9.0) is None


def write_actor_rows(run_dir: Path, actor: str, rows: list[tuple[float, int]]) -> None:
    path = run_dir / actor_episodes_name(actor)
    total = 0
    with path.open("w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["episode", "reward", "steps", "wall_s", "terminal", "total_steps"])
        for i, (reward, steps) in enumerate(rows, start=1):
            total += steps
            w.writerow([i, reward, steps, 0.5, 1, total])


def combined(run_dir: Path) -> list[dict[str, str]]:
    with (run_dir / "episodes.csv").open() as fh:
        return list(csv.DictReader(fh))


def test_fleet_episodes_number_the_fleet_and_count_its_experiences(tmp_path: Path) -> None:
    fleet = FleetEpisodes(tmp_path, ["actor0", "actor1"])
    assert fleet.merge() == 0
    write_actor_rows(tmp_path, "actor0", [(-10, 30)])
    write_actor_rows(tmp_path, "actor1", [(-5, 20), (3, 7)])
    assert fleet.merge() == 3
    write_actor_rows(tmp_path, "actor0", [(-10, 30), (1, 9)])
    assert fleet.merge() == 1
    rows = combined(tmp_path)
    assert [r["episode"] for r in rows] == ["1", "2", "3", "4"]
    assert [r["total_steps"] for r in rows] == ["30", "50", "57", "66"]
    assert [(r["actor"], r["actor_episode"]) for r in rows] == [
        ("actor0", "1"), ("actor1", "1"), ("actor1", "2"), ("actor0", "2")]
    # Resumed: the combined file says how far each actor's rows were merged.
    again = FleetEpisodes(tmp_path, ["actor0", "actor1"])
    assert (again.rows, again.total_steps) == (4, 66)
    assert again.merge() == 0
    write_actor_rows(tmp_path, "actor1", [(-5, 20), (3, 7), (2, 4)])
    assert again.merge() == 1 and combined(tmp_path)[-1]["total_steps"] == "70"


def test_instance_ids_number_the_stem() -> None:
    assert instance_ids("actor0", 1) == ["actor0"]
    assert instance_ids("actor0", 3) == ["actor0", "actor1", "actor2"]
    assert instance_ids("robot", 2) == ["robot0", "robot1"]


def test_supervisor_starts_a_fleet_with_its_own_ids_and_seeds(tmp_path: Path) -> None:
    config = build({"run": {"agent": "rmax", "actors": 3, "planners": 2, "seed": 4},
                    "env": {"seed": 4}, "actor": {"seed": 4}, "planner": {"seed": 4},
                    "learner": {"agent": "rmax"}}, "test")
    children = {c.name: c for c in Supervisor._children(config, tmp_path)}
    assert sorted(children) == sorted(["router", "env0", "env1", "env2", "learner",
                                       "planner0", "planner1", "actor0", "actor1", "actor2"])

    def flag(name: str, key: str) -> str:
        command = children[name].command
        return command[command.index(key) + 1]

    assert [flag(f"actor{i}", "--env-id") for i in range(3)] == ["env0", "env1", "env2"]
    assert len({flag(f"env{i}", "--seed") for i in range(3)}) == 3
    assert len({flag(f"actor{i}", "--seed") for i in range(3)}) == 3
    assert [flag(f"planner{j}", "--seed") for j in range(2)] == ["4", "5"]
    assert flag("env2", "--episodes-file") == "episodes-actor2.csv"
    # One of each: the commands name no ids, as before fleets.
    single = Supervisor._children(build({}, "test"), tmp_path)
    assert [c.name for c in single] == ["router", "env", "learner", "planner", "actor"]
    assert all("--id" not in c.command for c in single)
