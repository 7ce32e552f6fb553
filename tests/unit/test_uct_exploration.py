"""TEXPLORE's Boltzmann, sampled (Bayesian-DP-like) and optimistic (BOSS-like) explorations.

The forest by hand: one feature x in 0..10, two actions, two trees per output, each tree a
single leaf (so it ignores state and action). Tree 0 moves x by +1 and pays 0; tree 1 moves
x by -1 and pays 1. With gamma 0.5, lambda 1 (Monte Carlo backups) and depth 20, a model
paying r every step is worth r (1 - 0.5^20) / (1 - 0.5), about 2 r.
"""

from __future__ import annotations

import tomllib
from pathlib import Path

import numpy as np
import pytest

from deploy.config_check import _apply_real_action_rule
from rtmba.cli import main
from services.planner.tree_models import draw_trees, one_tree_per_output
from services.planner.uct import Exploration, UCTPlanner
from services.planner.uct_core import RealActionRule, UCTOptions
from shared.choice import explore
from shared.config import ConfigError
from shared.description import EnvSpec, FeatureSpec
from shared.forest.format import ForestSnapshot

SPEC = EnvSpec(name="line", num_actions=2, features=(FeatureSpec(name="x", min=0, max=10),),
               reward_min=0.0, reward_max=1.0, stochastic=False, episodic=False)
FEATURE, REWARD = 0, 1  # the outputs
WORTH_ONE = (1 - 0.5**20) / (1 - 0.5)  # a reward of 1 every step, discounted, 20 steps


def _forest(tree_root: list[list[int]] | None = None) -> ForestSnapshot:
    i32 = np.int32
    return ForestSnapshot(
        dim=1, num_actions=2, history=0, n_trees=2, relative=1, episodic=0, num_experiences=0,
        lows=np.array([0.0]), highs=np.array([10.0]), output_tol=np.array([0.5, 1e-6]),
        tree_root=np.array(tree_root or [[0, 1], [2, 3]], i32),
        node_feature=np.zeros(4, i32), node_kind=np.zeros(4, np.int8),
        node_threshold=np.zeros(4), node_true=np.full(4, -1, i32),
        node_false=np.full(4, -1, i32), node_leaf=np.arange(4, dtype=i32),
        leaf_start=np.arange(5, dtype=np.int64),
        # leaves: tree 0's change, tree 1's change, tree 0's reward, tree 1's reward
        leaf_values=np.array([1.0, -1.0, 0.0, 1.0]), leaf_probs=np.ones(4),
        visit_states=np.zeros((0, 1)), visit_start=np.zeros(3, np.int64))


def _planner(model: str, seed: int = 1) -> UCTPlanner:
    planner = UCTPlanner(SPEC, gamma=0.5, lam=1.0, max_depth=20, seed=seed,
                         exploration=Exploration(model=model))
    planner.set_model(_forest(), 1)
    return planner


def _reached(planner: UCTPlanner, x: int) -> bool:
    return planner.rollouts_from([float(x)]) > 0 or bool(planner.counts([float(x)])[1] > 1)


# -- Boltzmann ------------------------------------------------------------------------------


def test_boltzmann_defaults_to_temperature_0_2_and_is_the_actors_rule() -> None:
    opts = UCTOptions(exploration="boltzmann")
    assert opts.temperature == 0.2
    assert opts.real_action_rule() == RealActionRule("boltzmann", 0.0, 0.2)
    assert UCTOptions(exploration="boltzmann", temperature=1.5).real_action_rule() == \
        RealActionRule("boltzmann", 0.0, 1.5)
    assert UCTOptions(exploration="epsilon").real_action_rule() == \
        RealActionRule("epsilon", 0.1, 0.2)
    # Greedy and the explorations inside the planner leave the real action greedy.
    for kind in ("greedy", "vanir", "sampled", "optimistic"):
        opts = UCTOptions(exploration=kind)  # type: ignore[arg-type]
        assert opts.real_action_rule() is None and opts.temperature is None


def test_boltzmann_draws_actions_in_proportion_to_exp_q_over_temperature() -> None:
    q = np.array([0.0, 0.1, 0.3])
    rule = UCTOptions(exploration="boltzmann").real_action_rule()
    assert rule is not None
    # exp(q / 0.2) = 1, e^0.5, e^1.5; over their sum 7.1304: 0.1402, 0.2312, 0.6285.
    expected = np.array([0.1402, 0.2312, 0.6285])
    n = 20_000
    rng = np.random.default_rng(7)
    counts = np.bincount([explore(q, rng, rule.exploration, rule.epsilon, rule.tau)
                          for _ in range(n)], minlength=3)
    bound = 4 * np.sqrt(n * expected * (1 - expected))  # four binomial standard deviations
    assert np.all(np.abs(counts - n * expected) < bound)


def test_the_planners_rule_sets_the_actor_unless_the_actor_was_told_otherwise() -> None:
    actor: dict[str, object] = {"exploration": "greedy"}
    _apply_real_action_rule(actor, UCTOptions(exploration="boltzmann", temperature=0.5))
    assert actor == {"exploration": "boltzmann", "epsilon": 0.0, "tau": 0.5}
    untouched: dict[str, object] = {"exploration": "greedy"}
    _apply_real_action_rule(untouched, UCTOptions(exploration="vanir"))
    assert untouched == {"exploration": "greedy"}
    with pytest.raises(ConfigError, match="actor.exploration is epsilon"):
        _apply_real_action_rule({"exploration": "epsilon"}, UCTOptions(exploration="boltzmann"))


def test_a_local_run_with_boltzmann_exploration_records_it_for_the_actor(tmp_path: Path
                                                                         ) -> None:
    run_dir = tmp_path / "run"
    assert main(["run", "--local", "--quiet", "--run-dir", str(run_dir), "--env", "tworooms",
                 "--agent", "texplore", "--steps", "20", "--rollouts", "2", "--seed", "3",
                 "--planner-opt", "exploration=boltzmann"]) == 0
    conf = tomllib.loads((run_dir / "config.toml").read_text())
    assert conf["actor"]["exploration"] == "boltzmann" and conf["actor"]["tau"] == 0.2
    assert conf["planner"]["options"]["temperature"] == 0.2


# -- sampled (Bayesian-DP-like) ---------------------------------------------------------------


def test_draws_are_keyed_by_seed_and_episode() -> None:
    assert np.array_equal(draw_trees(3, 5, 4, 5), draw_trees(3, 5, 4, 5))
    draws = {tuple(draw_trees(3, e, 4, 5)) for e in range(10)}
    assert len(draws) > 1 and all(0 <= k < 5 for d in draws for k in d)


def test_one_tree_per_output_keeps_the_drawn_tree_or_the_next_with_data() -> None:
    forest = _forest([[0, 1], [-1, 3]]).arrays()  # the reward's tree 0 has no data
    kept = one_tree_per_output(forest, np.array([1, 0]))
    assert kept.c45_root.tolist() == [[-1, 1], [-1, 3]]
    kept = one_tree_per_output(forest, np.array([0, 1]))
    assert kept.c45_root.tolist() == [[0, -1], [-1, 3]]


def test_sampled_plans_on_one_tree_per_output_for_the_whole_episode() -> None:
    planner = _planner("sampled")
    seen: set[tuple[int, ...]] = set()
    for episode in range(8):
        planner.begin_episode(episode)
        trees = planner.sampled_trees
        assert trees is not None
        planner.set_model(_forest(), 10 + episode)  # a new model mid-episode: same trees
        assert planner.sampled_trees is not None
        assert planner.sampled_trees.tolist() == trees.tolist()
        planner.plan([5.0], max_rollouts=300)
        # The reward tree drawn pays 0 (tree 0) or 1 (tree 1) every step.
        assert planner.q_values([5.0]) == pytest.approx([WORTH_ONE * trees[REWARD]] * 2,
                                                        abs=1e-3)
        seen.add(tuple(trees.tolist()))
    assert len(seen) > 1  # a new episode draws again


def test_sampled_rollouts_follow_the_drawn_feature_tree() -> None:
    planner = _planner("sampled", seed=1)
    episode = next(e for e in range(20) if draw_trees(1, e, 2, 2)[FEATURE] == 0)
    planner.begin_episode(episode)
    planner.plan([5.0], max_rollouts=50)
    assert _reached(planner, 6) and not _reached(planner, 4)  # tree 0: x + 1
    episode = next(e for e in range(20) if draw_trees(1, e, 2, 2)[FEATURE] == 1)
    planner.begin_episode(episode)
    planner.plan([5.0], max_rollouts=50)
    assert _reached(planner, 4)  # tree 1: x - 1


# -- optimistic (BOSS-like) -------------------------------------------------------------------


def test_optimistic_takes_the_tree_worth_the_most_at_every_step() -> None:
    # Tree 1's step is worth 1 + 0.5 V(x - 1) >= 1, tree 0's 0 + 0.5 V(x + 1) <= 1 (V <= 2,
    # a new state's value ~0): every step follows tree 1, paying 1 and moving left.
    planner = _planner("optimistic")
    planner.plan([5.0], max_rollouts=300)
    assert planner.q_values([5.0]) == pytest.approx([WORTH_ONE] * 2, abs=1e-3)
    assert _reached(planner, 4) and not any(_reached(planner, x) for x in range(6, 11))


def test_the_average_model_pays_the_trees_mean() -> None:
    planner = _planner("average")
    planner.plan([5.0], max_rollouts=300)
    assert planner.q_values([5.0]) == pytest.approx([0.5 * WORTH_ONE] * 2, abs=1e-3)
    assert _reached(planner, 4) and _reached(planner, 6)


def test_uct_options_name_the_model() -> None:
    assert UCTOptions(exploration="sampled").exploration_rule().model == "sampled"
    assert UCTOptions(exploration="optimistic").exploration_rule().model == "optimistic"
    assert UCTOptions(exploration="vanir").exploration_rule().model == "average"
    with pytest.raises(ValueError, match="model must be one of"):
        Exploration(model="best")
