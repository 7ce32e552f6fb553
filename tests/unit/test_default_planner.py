"""TEXPLORE's planner and relations when the user sets nothing: chosen from the env's
description, and only then."""

from __future__ import annotations

from pathlib import Path

import pytest

from services.agents import resolve
from services.env.registry import make_env
from services.learner.texplore_agent import TexploreAgent, TexploreOptions
from services.planner.forest_planner import enumerable_states
from shared.config import load
from shared.description import EnvSpec, FeatureSpec


def _config(tmp_path: Path, text: str = ""):
    path = tmp_path / "c.toml"
    path.write_text("[learner]\nagent = 'texplore'\n" + text)
    return load(path)


def _spec(*features: FeatureSpec) -> EnvSpec:
    return EnvSpec(name="t", num_actions=2, features=features, reward_min=-1, reward_max=0)


def test_enumerable_states_is_the_product_of_the_discrete_ranges() -> None:
    spec = _spec(FeatureSpec(name="x", min=0, max=4), FeatureSpec(name="y", min=-2, max=2),
                 FeatureSpec(name="p", min=0, max=3))
    assert enumerable_states(spec) == 5 * 5 * 4
    assert enumerable_states(_spec(FeatureSpec(name="v", min=0, max=1, discrete=False))) is None


@pytest.mark.parametrize("env", ["taxi", "tworooms", "fourrooms"])
def test_small_discrete_envs_get_value_iteration_with_explicit_exploration(
        tmp_path: Path, env: str) -> None:
    resolved = resolve(_config(tmp_path), make_env(env, None, 0).spec)
    assert resolved.planner == "value_iteration"
    assert resolved.planner_options.exploration == "ee"
    assert resolved.planner_options.ee_visits == 1
    assert "discrete states" in resolved.planner_why


@pytest.mark.parametrize("env", ["fuelworld", "mountaincar", "carvel"])
def test_large_or_continuous_envs_keep_uct(tmp_path: Path, env: str) -> None:
    resolved = resolve(_config(tmp_path), make_env(env, None, 0).spec)
    assert resolved.planner == "uct"
    assert resolved.planner_why == ""


def test_a_large_discrete_env_without_step_costs_explores_with_vanir_on_a_joint_model(
        tmp_path: Path) -> None:
    resolved = resolve(_config(tmp_path), make_env("lightworld", None, 0).spec)
    assert resolved.planner == "uct"
    assert resolved.planner_options.exploration == "vanir"
    assert (resolved.planner_options.variance, resolved.planner_options.novelty) == (1.0, 3.0)
    assert resolved.learner_options.joint is True
    assert "no negative reward" in resolved.planner_why
    # The same space with a step cost keeps greedy UCT on the factored model.
    wide = [FeatureSpec(name=f"f{i}", min=0, max=9) for i in range(5)]
    costly = resolve(_config(tmp_path), _spec(*wide))
    assert costly.planner_options.exploration == "greedy"
    assert costly.learner_options.joint is False
    free = resolve(_config(tmp_path), EnvSpec(name="t", num_actions=2, features=tuple(wide),
                                              reward_min=0, reward_max=1))
    assert free.planner_options.exploration == "vanir" and free.learner_options.joint


def test_the_users_learner_options_win_over_the_chosen_ones(tmp_path: Path) -> None:
    spec = make_env("lightworld", None, 0).spec
    factored = resolve(_config(tmp_path, "options = { joint = false }\n"), spec)
    assert factored.learner_options.joint is False
    assert factored.planner_options.exploration == "vanir"
    greedy = resolve(_config(tmp_path, "[planner.options]\nexploration = 'greedy'\n"), spec)
    assert greedy.learner_options.joint is False and greedy.planner_why == ""


def test_a_planner_option_or_a_named_planner_or_a_history_keeps_the_agents_own(
        tmp_path: Path) -> None:
    spec = make_env("taxi", None, 0).spec
    vanir = _config(tmp_path, "[planner.options]\nexploration = 'vanir'\n")
    assert resolve(vanir, spec).planner == "uct"
    assert resolve(_config(tmp_path), spec, "uct").planner == "uct"
    history = _config(tmp_path, "options = { history = 1 }\n"
                                "[planner.options]\nhistory = 1\n")
    assert resolve(history, spec).planner == "uct"
    # A named value iteration starts from its own defaults, not the chosen presets.
    named = resolve(_config(tmp_path), spec, "value_iteration")
    assert named.planner_options.exploration == "greedy"


def test_relations_are_used_when_the_env_declares_objects() -> None:
    taxi = make_env("taxi", None, 0).spec
    rooms = make_env("tworooms", None, 0).spec
    assert TexploreAgent(taxi, TexploreOptions()).model.n_relations > 0
    assert TexploreAgent(rooms, TexploreOptions()).model.n_relations == 0
    assert TexploreAgent(taxi, TexploreOptions(relations=False)).model.n_relations == 0
