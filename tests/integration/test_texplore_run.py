"""TEXPLORE through the whole system, in both timing modes.

The budgeted runs with UCT and with value iteration are conftest.py's ``local_and_bus``
bus runs (test_local_matches_bus.py compares them with the same runs in one process)."""

from __future__ import annotations

import subprocess
from pathlib import Path

import pytest

from tests.integration.conftest import (
    LocalAndBus,
    Processes,
    read_episodes,
    read_json,
    rtmba_cmd,
    run_clis,
)


def _checked(metrics: dict, rows: list[dict[str, str]], episodes: int) -> dict:
    """A finished run's metrics, with the checks every TEXPLORE run passes; ``steps`` added."""
    assert len(rows) == episodes
    steps = sum(int(r["steps"]) for r in rows)
    assert metrics["experiences"]["sent"] == steps == metrics["experiences"]["learned"]
    assert metrics["learner"]["model_versions"] > 1
    metrics["steps"] = steps
    return metrics


def _bus_run(local_and_bus: LocalAndBus, case: str) -> dict:
    """The budgeted bus run of a ``local_and_bus`` pair (20 episodes), once both of the
    pair have ended (the next test may be a real-time one)."""
    pair = local_and_bus(case)
    for run in pair.values():
        run.wait()
    return _checked(pair["bus"].metrics(), read_episodes(pair["bus"].run_dir), 20)


def _run(processes: Processes, tmp_path: Path, *timing: str, uct: bool = True) -> dict:
    run_dir = tmp_path / "run"
    log = tmp_path / "supervisor.log"
    # UCT named: on Taxi's discrete states the default planner is value iteration.
    planner = ["--planner", "uct"] if uct else []
    proc = processes.start(
        rtmba_cmd("run", "--env", "taxi", "--agent", "texplore", *planner, "--episodes", "2",
                  "--max-steps", "60", "--seed", "1", "--run-dir", str(run_dir),
                  "--timeout", "150", "--quiet", *timing),
        log=log,
    )
    assert proc.wait(timeout=180) == 0, log.read_text()[-3000:]
    return _checked(read_json(run_dir / "metrics.json"), read_episodes(run_dir), 2)


@pytest.mark.slow
def test_texplore_budgeted(local_and_bus: LocalAndBus) -> None:
    metrics = _bus_run(local_and_bus, "texplore-uct")  # --rollouts 20
    # Budgeted: the learner absorbed each experience before the next action.
    assert metrics["learner"]["model_versions"] >= metrics["steps"]
    # Every action waited for 20 rollouts from its own state on the newest model.
    assert metrics["planner"]["updates"] >= 20 * metrics["actor"]["ticks"]
    assert metrics["actor"].get("budget_timeouts", 0) == 0
    assert metrics["actor"]["fallback_actions"] == 0


@pytest.mark.slow
def test_texplore_real_time(processes: Processes, tmp_path: Path) -> None:
    metrics = _run(processes, tmp_path, "--rate", "20")
    actor = metrics["actor"]
    assert actor["deadline_misses"] <= 2, actor
    # Real time: updates are batches of whatever arrived, never one behind the other.
    assert metrics["learner"]["updates"] <= metrics["steps"], metrics["learner"]
    # The planner planned between ticks; most actions came from its values.
    assert metrics["planner"]["updates"] > 10 * actor["actions"], metrics["planner"]
    assert actor["fallback_actions"] < 0.2 * actor["actions"], actor


@pytest.mark.slow
def test_a_bounded_planner_table_forgets_and_the_run_goes_on(processes: Processes,
                                                             tmp_path: Path) -> None:
    # Fuel World has 40,000 states; a table of 4 x (depth 200 + 1) fills within a few steps.
    config = tmp_path / "small_table.toml"
    config.write_text("[planner.options]\nmax_states = 804\n")
    run_dir = tmp_path / "run"
    log = tmp_path / "supervisor.log"
    proc = processes.start(
        rtmba_cmd("run", "--config", str(config), "--env", "fuelworld", "--agent", "texplore",
                  "--episodes", "1", "--max-steps", "40", "--rollouts", "50", "--seed", "2",
                  "--run-dir", str(run_dir), "--timeout", "150", "--quiet"),
        log=log,
    )
    assert proc.wait(timeout=180) == 0, log.read_text()[-3000:]
    assert len(read_episodes(run_dir)) == 1
    planner = read_json(run_dir / "metrics.json")["planner"]
    assert planner["evicted_states"] > 0, planner
    assert 0 < planner["table_states"] <= 804, planner
    assert planner["updates"] >= 50


@pytest.mark.slow
def test_texplore_planned_by_value_iteration_in_both_modes(processes: Processes,
                                                           tmp_path: Path,
                                                           local_and_bus: LocalAndBus) -> None:
    config = tmp_path / "vi.toml"
    config.write_text('[planner]\nalgorithm = "value_iteration"\n\n[planner.options]\n'
                      'exploration = "ee"\nee_reward = -0.5\n')
    real_time = _run(processes, tmp_path, "--config", str(config), "--rate", "20", uct=False)
    budgeted = _bus_run(local_and_bus, "texplore-vi")  # the same options, --rollouts 1
    for metrics in (real_time, budgeted):
        planner, actor = metrics["planner"], metrics["actor"]
        # The forest written out over Taxi's states it reaches, solved once per model.
        assert 0 < planner["table_states"] <= 500, planner
        assert planner["clipped_successors"] == 0
        assert planner["updates"] > 1, planner  # solved again as the model grew
        assert actor["fallback_actions"] < 0.2 * actor["actions"], actor
    assert budgeted["actor"].get("budget_timeouts", 0) == 0, budgeted["actor"]


@pytest.mark.slow
def test_joint_effects_through_the_whole_system(processes: Processes, tmp_path: Path) -> None:
    config = tmp_path / "joint.toml"
    config.write_text("[learner.options]\njoint = true\n")
    metrics = _run(processes, tmp_path, "--config", str(config), "--rollouts", "50")
    assert metrics["planner"]["updates"] >= 50 * metrics["actor"]["ticks"]
    assert metrics["actor"]["fallback_actions"] == 0


REFUSED = [
    ("texplore", "mountaincar", '[planner]\nalgorithm = "value_iteration"\n', "bins=N"),
    ("texplore", "taxi", '[planner]\nalgorithm = "value_iteration"\n\n[planner.options]\n'
     'rollouts = 5\n', "unknown option for value_iteration"),
    ("rmax", "taxi", '[planner.options]\nexploration = "ee"\n', "R-Max"),
    # A named planner: the real state, not the bins a default run would see it through.
    ("texplore", "mountaincar", '[planner]\nalgorithm = "uct"\n\n[learner.options]\n'
     'joint = true\n', "bins=N"),
    ("texplore", "taxi", '[learner.options]\nleaf_shrink = -1\n', "leaf_shrink"),
]


@pytest.fixture(scope="module")
def refusals(tmp_path_factory: pytest.TempPathFactory
             ) -> dict[tuple[str, ...], tuple[subprocess.CompletedProcess[str], Path]]:
    """Every case of REFUSED, all at once (each is refused before anything starts):
    case -> (the finished command, the run directory it was given)."""
    root = tmp_path_factory.mktemp("refused")
    argvs, run_dirs = [], []
    for i, (agent, env, config, _said) in enumerate(REFUSED):
        path = root / f"case{i}.toml"
        path.write_text(config)
        run_dirs.append(root / f"run{i}")
        argvs.append(["run", "--config", str(path), "--env", env, "--agent", agent,
                      "--episodes", "1", "--run-dir", str(run_dirs[-1]), "--quiet"])
    return {case: (result, run_dir)
            for case, result, run_dir in zip(REFUSED, run_clis(*argvs), run_dirs, strict=True)}


@pytest.mark.parametrize("agent, env, config, said", REFUSED)
def test_settings_the_agent_cannot_use_are_refused_before_starting(
        refusals: dict[tuple[str, ...], tuple[subprocess.CompletedProcess[str], Path]],
        agent: str, env: str, config: str, said: str) -> None:
    result, run_dir = refusals[(agent, env, config, said)]
    assert result.returncode == 2
    assert said in result.stdout + result.stderr
    assert not run_dir.exists()
