"""TEXPLORE's planner and relations when the user sets nothing: chosen from the env's
description, and only then."""

from __future__ import annotations

from pathlib import Path

import pytest

from deploy.config_check import checked
from services.agents import resolve
from services.env.registry import make_env
from services.learner.texplore_agent import TexploreAgent, TexploreOptions
from services.planner.forest_planner import binned_cells, ends_at_goal, enumerable_states
from shared.config import load
from shared.description import EnvSpec, FeatureSpec, RewardModel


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


@pytest.mark.parametrize("env", ["fuelworld", "carvel", "cartpole", "pendulum", "acrobot",
                                 "bicycle"])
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


@pytest.mark.parametrize("env", ["mountaincar", "puddleworld"])
def test_a_small_continuous_state_with_a_goal_is_seen_through_bins(tmp_path: Path,
                                                                   env: str) -> None:
    resolved = resolve(_config(tmp_path), make_env(env, None, 0).spec)
    assert resolved.planner == "uct"
    assert resolved.planner_options.exploration == "greedy"
    assert resolved.learner_options.leaf_shrink == 2.0
    assert resolved.env_presets == {"bins": "10", "bin_align": "zero"}
    assert "100 cells" in resolved.planner_why


def test_the_binned_cells_bound_and_an_end_that_is_no_goal_keep_the_real_state(
        tmp_path: Path) -> None:
    def spec(d: int, reward: str = "where(y[0] >= 1, 0, -1)", terminal: str = "y[0] >= 1",
             **kw) -> EnvSpec:
        return EnvSpec(name="t", num_actions=2, reward_min=-1, reward_max=0, **kw,
                       reward_model=RewardModel(reward=reward, terminal=terminal),
                       features=tuple(FeatureSpec(name=f"x{i}", min=-1, max=1, discrete=False)
                                      for i in range(d)))
    assert binned_cells(spec(3)) == 1_000
    assert resolve(_config(tmp_path), spec(3)).env_presets
    assert not resolve(_config(tmp_path), spec(4)).env_presets
    assert resolve(_config(tmp_path), spec(2, reward_continuous=True)).env_presets
    undeclared = EnvSpec(name="t", num_actions=2, reward_min=-1, reward_max=0, features=(
        FeatureSpec(name="x", min=-1, max=1, discrete=False),))
    assert not resolve(_config(tmp_path), undeclared).env_presets
    # An end that is a failure (the worst reward) is no goal; nor is a model never ending.
    falls = spec(2, reward="where(abs(y[0]) > 0.5, -1, 0)", terminal="abs(y[0]) > 0.5")
    assert ends_at_goal(spec(2)) and not ends_at_goal(falls)
    assert not resolve(_config(tmp_path), falls).env_presets
    assert not ends_at_goal(spec(2, terminal="0"))
    assert binned_cells(_spec(FeatureSpec(name="x", min=0, max=4))) is None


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


def test_a_run_config_sees_the_env_through_the_chosen_bins_unless_the_user_chose(
        tmp_path: Path) -> None:
    config, why = checked(_config(tmp_path, "[env]\nname = 'mountaincar'\n"), None)
    assert config.env.options == {"bins": "10", "bin_align": "zero"}
    assert config.learner.options["leaf_shrink"] == 2.0 and "cells" in why
    # The user's own bins stand, whole: no zero alignment is added to them; the defaults
    # still follow the env's own description (a continuous task with a goal), not value
    # iteration's rule for small discrete spaces.
    own, why = checked(_config(tmp_path, "[env]\nname = 'mountaincar'\n"
                                         "options = { bins = '6' }\n"), None)
    assert own.env.options == {"bins": "6"}
    assert own.planner.algorithm == "uct" and own.learner.options["leaf_shrink"] == 2.0
    assert "cells" in why
    taxi, why = checked(_config(tmp_path, "[env]\nname = 'taxi'\n"), None)
    assert taxi.env.options == {} and "discrete states" in why
