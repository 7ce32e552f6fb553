"""A TEXPLORE forest written out as a table, and value iteration on it."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from services.agents import make_planner
from services.env.registry import make_env
from services.learner.texplore import TexploreModel
from services.planner.forest_table import check_tabulable, tabulate
from services.planner.vi_core import ValueIterationOptions
from shared.config import PlannerConfig
from shared.forest import inference
from shared.options import as_table, parse
from shared.snapshots.tabular import TabularModel
from shared.transition import Transition


def _random_taxi_model(steps: int, seed: int, deterministic: bool = False) -> tuple:
    env = make_env("taxi", {"deterministic": "true"} if deterministic else None, seed)
    model = TexploreModel(env.spec, seed=seed)
    rng = np.random.default_rng(seed)
    s, _ = env.reset(seed=seed)
    batch = []
    for _ in range(steps):
        a = int(rng.integers(env.spec.num_actions))
        s2, r, term, _, _ = env.step(a)
        batch.append(Transition(s, a, float(r), s2, bool(term), False))
        s = env.reset()[0] if term else s2
    model.add_batch(batch)
    return env, model.snapshot()


def _product(pred, spec) -> dict[tuple, float]:
    """The joint next-state distribution computed independently of the module."""
    lows = [f.min for f in spec.features]
    highs = [f.max for f in spec.features]
    joint: dict[tuple, float] = {}
    per_feature = [list(zip(np.clip(np.rint(v), lo, hi), p, strict=True))
                   for v, p, lo, hi in zip(pred.values, pred.probs, lows, highs, strict=True)]
    for combo in itertools.product(*per_feature):
        key = tuple(float(v) for v, _ in combo)
        joint[key] = joint.get(key, 0.0) + float(np.prod([p for _, p in combo]))
    return joint


@pytest.fixture(scope="module")
def taxi() -> tuple:
    return _random_taxi_model(600, seed=3)


def test_each_row_is_the_forests_prediction_and_the_table_is_a_valid_model(taxi) -> None:
    env, snap = taxi
    table = tabulate(snap, env.spec, snap.visit_states, max_states=10_000)
    model = table.model
    # Probabilities, terminals and indices pass the tabular model's own checks.
    TabularModel.from_dict(model.to_dict())
    assert table.clipped == 0
    rng = np.random.default_rng(0)
    for row in rng.choice(model.num_states, size=12, replace=False):
        s = model.states[row]
        for a in range(env.spec.num_actions):
            pred = inference.predict(snap, s, a)
            assert model.reward[row, a] == pytest.approx(pred.reward)
            assert model.terminal[row, a] == pytest.approx(pred.term_prob)
            want = {k: p * (1.0 - pred.term_prob) for k, p in _product(pred, env.spec).items()}
            mask = (model.trans_src == row) & (model.trans_action == a)
            got = {tuple(model.states[d]): p for d, p in
                   zip(model.trans_dst[mask], model.trans_prob[mask], strict=True)}
            for k, p in want.items():
                assert got.get(k, 0.0) == pytest.approx(p, abs=1e-5), (s, a, k)
            assert set(got) <= set(want)


def test_the_table_starts_with_its_seeds_in_order_and_is_closed(taxi) -> None:
    env, snap = taxi
    seeds = np.array([[2, 2, 1, 0], [0, 0, 4, 3], [2, 2, 1, 0], [4, 4, 0, 1]], dtype=float)
    model = tabulate(snap, env.spec, seeds, max_states=10_000).model
    np.testing.assert_array_equal(model.states[:3], seeds[[0, 1, 3]])
    assert model.trans_dst.max() < model.num_states
    # Every listed state has a row for every action: the table is closed under the model.
    assert model.known.all() and model.known.shape == (model.num_states, 6)


def test_max_states_bounds_the_table_and_says_how_much_it_clipped(taxi) -> None:
    env, snap = taxi
    table = tabulate(snap, env.spec, snap.visit_states[:3], max_states=5)
    assert table.model.num_states == 5
    assert table.clipped > 0
    TabularModel.from_dict(table.model.to_dict())  # still a closed, valid model


def test_continuous_features_and_histories_are_refused_with_the_way_out() -> None:
    continuous = make_env("mountaincar", None, 1).spec
    with pytest.raises(ValueError, match="bins=N"):
        check_tabulable(continuous, 0)
    binned = make_env("mountaincar", {"bins": "10"}, 1).spec
    check_tabulable(binned, 0)
    with pytest.raises(ValueError, match="history"):
        check_tabulable(binned, 2)


def _vi(raw: dict) -> ValueIterationOptions:
    return parse(ValueIterationOptions, raw, "planner.options", "value_iteration")


def test_value_iteration_options_are_checked() -> None:
    assert as_table(_vi({})) == {"max_states": 20_000, "exploration": "greedy",
                                 "ee_visits": 0, "ee_noop": 0.0, "ee_unsure": False}
    ee = _vi({"exploration": "ee", "ee_reward": -1, "max_states": 50})
    assert (ee.ee_visits, ee.ee_noop, ee.ee_reward, ee.max_states) == (1, 0.5, -1.0, 50)
    with pytest.raises(ValueError, match="unknown option for value_iteration"):
        _vi({"rollouts": 3})
    with pytest.raises(ValueError, match="max_states: 0 must be at least 1"):
        _vi({"max_states": 0})
    with pytest.raises(ValueError, match="vanir"):
        _vi({"exploration": "vanir"})
    with pytest.raises(ValueError, match=r"ee_noop: 1.5 must be at most 1"):
        _vi({"ee_noop": 1.5})
    with pytest.raises(ValueError, match="is not a number"):
        _vi({"ee_reward": "high"})
    with pytest.raises(ValueError, match='ee_unsure .* needs exploration = "ee"'):
        _vi({"ee_unsure": True})
    assert _vi({"exploration": "ee", "ee_unsure": "true"}).ee_unsure is True


def test_r_max_models_refuse_the_forests_exploration_options() -> None:
    from shared.snapshots.tabular import TabularModel

    spec = make_env("taxi", None, 1).spec
    core = make_planner(spec, PlannerConfig(algorithm="value_iteration",
                                                  options={"exploration": "ee"}))
    with pytest.raises(ValueError, match="R-Max"):
        core.load_model(TabularModel.empty(4, 6).to_dict())


def test_explicit_exploration_raises_untried_no_ops_only(taxi) -> None:
    from services.planner.forest_table import explore

    env, snap = taxi
    model = tabulate(snap, env.spec, snap.visit_states, max_states=10_000).model
    out, _ = explore(model, snap, ee_visits=1, ee_reward=-0.5, ee_noop=0.5, exact_k=None)
    tried = np.zeros(model.known.shape, dtype=bool)
    for a in range(6):
        for q in range(snap.visit_start[a], snap.visit_start[a + 1]):
            tried[model.index_of(snap.visit_states[q]), a] = True
    stay = np.zeros(model.known.shape)
    loop = model.trans_src == model.trans_dst
    np.add.at(stay, (model.trans_src[loop], model.trans_action[loop]), model.trans_prob[loop])
    stay /= 1.0 - model.terminal
    raised = out.reward > model.reward
    assert raised.any()
    # Raised: exactly the untried pairs the model says stay put, and only up to -0.5.
    np.testing.assert_array_equal(raised, ~tried & (stay >= 0.5) & (model.reward < -0.5))
    assert np.all(out.reward[raised] == -0.5)
    np.testing.assert_array_equal(out.terminal, model.terminal)
    TabularModel.from_dict(out.to_dict())


def test_exact_k_blends_what_was_seen_and_keeps_rows_distributions(taxi) -> None:
    from services.planner.forest_table import explore

    env, snap = taxi
    model = tabulate(snap, env.spec, snap.visit_states, max_states=10_000).model
    out, _ = explore(model, snap, ee_visits=0, ee_reward=0.0, ee_noop=0.0, exact_k=1.0)
    TabularModel.from_dict(out.to_dict())  # terminal + successors still sum to 1
    a = 4  # pickup: seen -10 or -1 where it was taken
    q = snap.visit_start[a]
    row = model.index_of(snap.visit_states[q])
    n = float(snap.visit_counts[q])
    seen = float(snap.visit_rewards[q]) / n
    w = n / (n + 1.0)
    assert out.reward[row, a] == pytest.approx(w * seen + (1 - w) * model.reward[row, a])
    never = ~np.isin(np.arange(model.num_states),
                     [model.index_of(v) for v in snap.visit_states])
    np.testing.assert_array_equal(out.reward[never], model.reward[never])


def test_the_core_solves_the_forest_to_its_bellman_fixed_point(taxi) -> None:
    env, snap = taxi
    gamma = 0.9
    core = make_planner(env.spec, PlannerConfig(algorithm="value_iteration", gamma=gamma,
                                                      tolerance=1e-6))
    core.load_model(snap.to_dict())
    root = np.array([1.0, 3.0, 2.0, 0.0])
    rows = core.step(root, True, True, 1.0)
    assert rows is not None and rows.full and rows.complete
    q = {tuple(s): row for s, row in zip(rows.states, rows.q, strict=True)}
    assert tuple(root) in q
    # Check the root's values against the forest's own predictions, not the table's.
    for a in range(env.spec.num_actions):
        pred = inference.predict(snap, root, a)
        future = sum(p * q[k].max() for k, p in _product(pred, env.spec).items())
        want = pred.reward + gamma * (1.0 - pred.term_prob) * future
        assert q[tuple(root)][a] == pytest.approx(want, abs=1e-3)
    assert core.table_stats()["table_states"] == len(q)
    # A new model: solved again; an unchanged one with a known root: nothing to send.
    assert core.step(root, False, False, 1.0) is None
    core.load_model(snap.to_dict())
    assert core.step(root, False, True, 1.0).full


@pytest.mark.slow
def test_value_iteration_on_a_learning_forest_delivers_every_passenger() -> None:
    """Deterministic Taxi, the forests first shown every state and action once, then
    learning online as the agent acts on value iteration's greedy action. (Bagged trees
    still get a few pairs wrong, e.g. a putdown one landmark off; the agent acts, sees
    the -10, and the next table has it right.)"""
    from services.env.taxi import LANDMARKS

    env = make_env("taxi", {"deterministic": "true"}, 5)
    model = TexploreModel(env.spec, seed=5)
    batch = []
    for r, c, p, d in itertools.product(range(5), range(5), range(5), range(4)):
        if p == d:
            continue
        for a in range(6):
            s = np.array([r, c, p, d], dtype=float)
            env.set_state(s)
            s2, rew, term, _, _ = env.step(a)
            batch.append(Transition(s, a, float(rew), s2, bool(term), False))
    model.add_batch(batch)
    core = make_planner(env.spec, PlannerConfig(algorithm="value_iteration",
                                                      gamma=0.99))
    core.load_model(model.snapshot().to_dict())
    rng = np.random.default_rng(1)
    for _ in range(5):
        s, _ = env.reset(seed=int(rng.integers(1 << 30)))
        r0, c0 = int(s[0]), int(s[1])
        pr, pc = LANDMARKS[int(s[2])]
        dr, dc = LANDMARKS[int(s[3])]
        # Manhattan distances bound the optimal length from below (walls only add).
        shortest = abs(r0 - pr) + abs(c0 - pc) + abs(pr - dr) + abs(pc - dc) + 2
        steps = 0
        while steps < 60:
            steps += 1
            core.step(s, True, False, 1.0)
            a = int(np.argmax(core.q_values(s)))
            s2, rew, term, _, _ = env.step(a)
            model.add(Transition(s, a, float(rew), s2, bool(term), False))
            core.load_model(model.snapshot().to_dict())
            s = s2
            if term:
                break
        assert term and rew == 20.0, (r0, c0, pr, pc, dr, dc)
        assert steps <= shortest + 12


def _taxi_snapshot_from(pairs: list[tuple[tuple[int, ...], int]]):
    """A forest learned from these (state, action) pairs on deterministic Taxi."""
    env = make_env("taxi", {"deterministic": "true"}, 1)
    model = TexploreModel(env.spec, seed=1)
    batch = []
    for state, action in pairs:
        env.set_state(state)
        s2, r, term, _, _ = env.step(action)
        batch.append(Transition(np.array(state, float), action, float(r), s2, bool(term),
                                False))
    model.add_batch(batch)
    return env.spec, model.snapshot()


TAXI_GRID = np.array(list(itertools.product(range(5), range(5), range(5), range(4))), float)


def test_untried_pairs_whose_reward_the_trees_split_on_get_the_floor() -> None:
    from services.planner.forest_table import explore, unsure_reward

    spec, snap = _taxi_snapshot_from([((4, 0, 0, 1), 4)]
                                     + [((r, c, 0, 1), 4) for r in range(4) for c in range(5)]
                                     + [((r, c, 0, 1), 0) for r in range(4) for c in range(5)])
    table = tabulate(snap, spec, TAXI_GRID, max_states=10_000).model
    unsure = unsure_reward(table.reward, snap)
    pickup = 4
    inside = (table.reward[:, pickup] > -10 + 0.9) & (table.reward[:, pickup] < -1 - 0.9)
    np.testing.assert_array_equal(unsure[:, pickup], inside)
    assert inside.any()
    assert not unsure[:, 0].any()  # moves always gave -1: nothing to be unsure of
    _, counted = explore(table, snap, 1, -0.5, 0.5, None)
    plain, _ = explore(table, snap, 1, -0.5, 0.5, None)
    out, _ = explore(table, snap, 1, -0.5, 0.5, None, ee_unsure=True)
    untried = counted[:, pickup] < 1
    # Untried and split: raised to the floor whatever the model says it changes.
    np.testing.assert_array_equal(out.reward[untried & inside, pickup], -0.5)
    rest = ~(untried & inside)
    np.testing.assert_array_equal(out.reward[rest, pickup], plain.reward[rest, pickup])
