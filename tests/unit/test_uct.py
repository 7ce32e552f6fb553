"""UCT: convergence to value iteration on a tiny exact model, count capping, path updates."""

from __future__ import annotations

import numpy as np
import pytest

from services.learner.texplore import TexploreModel
from services.planner.uct import UCTPlanner, choose_action
from shared.description import EnvSpec, FeatureSpec
from shared.transition import Transition

GAMMA = 0.9

# Chain 0..3. Action 0: left (x - 1, floor 0), reward 0; at x = 0 it ends the task with +2.
# Action 1: right with 0.8 (else stay), reward 0; at x = 3 it stays and earns +1.
SPEC = EnvSpec(name="chain", num_actions=2, features=(FeatureSpec(name="x", min=0, max=3),),
               reward_min=0.0, reward_max=2.0, stochastic=True, episodic=True)


def _exact_model() -> TexploreModel:
    model = TexploreModel(SPEC, n_trees=1, skip_prob=0.0, bag_prob=1.0, seed=0)
    data = []
    for x in range(4):
        s = np.array([float(x)])
        if x == 0:
            data += [Transition(s, 0, 2.0, s, True)] * 10
        else:
            data += [Transition(s, 0, 0.0, s - 1, False)] * 10
        if x == 3:
            data += [Transition(s, 1, 1.0, s, False)] * 10
        else:
            data += [Transition(s, 1, 0.0, s + 1, False)] * 8
            data += [Transition(s, 1, 0.0, s, False)] * 2
    order = np.random.default_rng(0).permutation(len(data))
    model.add_batch([data[i] for i in order])
    return model


def _true_mdp() -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """R[s, a], T[s, a] (termination), P[s, a, s']."""
    r = np.zeros((4, 2))
    t = np.zeros((4, 2))
    p = np.zeros((4, 2, 4))
    for x in range(4):
        if x == 0:
            r[x, 0], t[x, 0] = 2.0, 1.0
            p[x, 0, 0] = 1.0
        else:
            p[x, 0, x - 1] = 1.0
        if x == 3:
            r[x, 1] = 1.0
            p[x, 1, 3] = 1.0
        else:
            p[x, 1, x + 1], p[x, 1, x] = 0.8, 0.2
    return r, t, p


def _value_iteration(r, t, p, gamma) -> np.ndarray:
    q = np.zeros_like(r)
    for _ in range(2000):
        v = q.max(axis=1)
        q_new = r + gamma * (1 - t) * (p @ v)
        if np.abs(q_new - q).max() < 1e-10:
            break
        q = q_new
    return q


def test_exact_model_is_exact() -> None:
    model = _exact_model()
    r, t, p = _true_mdp()
    for x in range(4):
        for a in range(2):
            pred = model.predict([x], a)
            assert pred.reward == pytest.approx(r[x, a])
            assert pred.term_prob == pytest.approx(t[x, a])
            got = np.zeros(4)
            got[pred.values[0].astype(int)] = pred.probs[0]
            assert got == pytest.approx(p[x, a])


@pytest.mark.parametrize("lam", [0.0, 0.1])
def test_uct_converges_to_value_iteration(lam: float) -> None:
    q_star = _value_iteration(*_true_mdp(), GAMMA)
    planner = UCTPlanner(SPEC, gamma=GAMMA, lam=lam, max_depth=60, seed=1)
    planner.set_model(_exact_model().snapshot(), 1)
    for x in range(4):
        planner.plan([x], max_rollouts=6000)
    for x in range(4):
        q = planner.q_values([x])
        assert int(np.argmax(q)) == int(np.argmax(q_star[x])), (x, q, q_star[x])
        if lam == 0.0:
            assert q == pytest.approx(q_star[x], rel=0.05, abs=0.1)


def test_counts_are_capped_on_model_change() -> None:
    planner = UCTPlanner(SPEC, gamma=GAMMA, max_depth=20, seed=0)
    model = _exact_model()
    planner.set_model(model.snapshot(), 1)
    planner.plan([1], max_rollouts=500)
    nsa, ns = planner.counts([1])
    assert nsa.max() > 10 and ns > 20
    planner.set_model(model.snapshot(), 1)  # same version: nothing changes
    assert planner.counts([1])[1] == ns
    q_before = planner.q_values([1])
    planner.set_model(model.snapshot(), 2)
    nsa2, ns2 = planner.counts([1])
    assert nsa2.max() <= 10 and ns2 <= 10 * SPEC.num_actions
    assert np.array_equal(nsa2, np.minimum(nsa, 10))
    assert np.array_equal(planner.q_values([1]), q_before)  # values persist


def test_a_repeated_state_is_updated_once_per_rollout() -> None:
    # With no data the model predicts a self-transition: every rollout stays in one state.
    planner = UCTPlanner(SPEC, gamma=GAMMA, max_depth=50, seed=0)
    planner.set_model(TexploreModel(SPEC).snapshot(), 0)
    for k in range(1, 4):
        assert planner.plan([2], max_rollouts=1) == 1
        nsa, ns = planner.counts([2])
        assert nsa.sum() == SPEC.num_actions + k  # counts start at 1
        assert ns == 1 + k
    assert planner.num_states == 1
    assert planner.simulated_steps == 3 * 50
    assert planner.rollouts_from([2]) == 3


def test_deadline_planning() -> None:
    import time

    planner = UCTPlanner(SPEC, gamma=GAMMA, max_depth=30, seed=0)
    planner.set_model(_exact_model(), None)
    n = planner.plan([0], deadline_s=time.perf_counter() + 0.05)
    assert n > 0 and planner.rollouts_from([0]) == n


def test_choose_action() -> None:
    rng = np.random.default_rng(0)
    q = np.array([0.0, 2.0, 1.0])
    assert all(choose_action(q, rng) == 1 for _ in range(50))
    picks = np.bincount([choose_action(q, rng, epsilon=1.0) for _ in range(3000)], minlength=3)
    assert picks.min() > 850


def test_explicit_exploration_is_optimistic_about_untried_pairs_only() -> None:
    from services.planner.uct import Exploration

    # The right action (1) was never taken at x = 1; everything else is known.
    full = _exact_model()
    model = TexploreModel(SPEC, n_trees=1, skip_prob=0.0, bag_prob=1.0, seed=0)
    model.add_batch([Transition(s, a, r, s2, t) for s, a, r, s2, t in zip(
        full._raw["s"], full._raw["a"], full._raw["r"], full._raw["s2"],  # noqa: SLF001
        full._raw["terminal"], strict=True) if not (s[0] == 1 and a == 1)])  # noqa: SLF001
    snap = model.snapshot()
    greedy = UCTPlanner(SPEC, gamma=GAMMA, max_depth=40, seed=1)
    ee = UCTPlanner(SPEC, gamma=GAMMA, max_depth=40, seed=1,
                    exploration=Exploration(ee_visits=1, ee_reward=20.0))
    rmax = UCTPlanner(SPEC, gamma=GAMMA, max_depth=40, seed=1,
                      exploration=Exploration(ee_visits=1, ee_terminal=True))
    # The model predicts that moving right from x = 1 changes x: not a no-op, no optimism.
    noop = UCTPlanner(SPEC, gamma=GAMMA, max_depth=40, seed=1,
                      exploration=Exploration(ee_visits=1, ee_reward=20.0, ee_noop=0.5))
    for p in (greedy, ee, rmax, noop):
        p.set_model(snap, 1)
        p.plan([1], max_rollouts=3000)
    assert ee.q_values([1])[1] >= 20.0 > greedy.q_values([1])[1]
    assert noop.q_values([1])[1] < 20.0
    assert int(np.argmax(ee.q_values([1]))) == 1
    # R-Max style: the untried pair is worth reward max / (1 - gamma) and ends the rollout.
    assert rmax.q_values([1])[1] == pytest.approx(SPEC.reward_max / (1 - GAMMA), rel=0.02)
    # A pair tried fewer than ee_visits = 20 times is optimistic too; one tried more is not.
    many = UCTPlanner(SPEC, gamma=GAMMA, max_depth=40, seed=1,
                      exploration=Exploration(ee_visits=20, ee_reward=5.0))
    many.set_model(snap, 1)
    many.plan([2], max_rollouts=2000)
    assert many.q_values([2]).min() >= 5.0  # x = 2: 10 tries each, fewer than 20


def test_explicit_exploration_can_be_kept_to_states_visited_for_real() -> None:
    from services.planner.uct import Exploration

    # x = 3 was never visited, and right was never taken at x = 1; the forest still
    # predicts right from x = 2 reaches x = 3, a state only the model has seen.
    full = _exact_model()
    model = TexploreModel(SPEC, n_trees=1, skip_prob=0.0, bag_prob=1.0, seed=0)
    model.add_batch([Transition(s, a, r, s2, t) for s, a, r, s2, t in zip(
        full._raw["s"], full._raw["a"], full._raw["r"], full._raw["s2"],  # noqa: SLF001
        full._raw["terminal"], strict=True)  # noqa: SLF001
        if s[0] != 3 and not (s[0] == 1 and a == 1)])
    snap = model.snapshot()
    anywhere = UCTPlanner(SPEC, gamma=GAMMA, max_depth=40, seed=1,
                          exploration=Exploration(ee_visits=1, ee_reward=20.0))
    known = UCTPlanner(SPEC, gamma=GAMMA, max_depth=40, seed=1,
                       exploration=Exploration(ee_visits=1, ee_reward=20.0, ee_known=True))
    for p in (anywhere, known):
        p.set_model(snap, 1)
        p.plan([2], max_rollouts=3000)
    # Optimism in the model's x = 3 pulls right from x = 2; kept to real states, it does not.
    assert anywhere.q_values([2])[1] > 10.0
    assert known.q_values([2])[1] < 5.0
    # An untried pair in a visited state stays optimistic ...
    known.plan([1], max_rollouts=3000)
    assert known.q_values([1])[1] >= 20.0
    # ... and so does one in the state the agent stands in, visited or not.
    # (right there is a self-loop the model believes untried: worth 20 / (1 - gamma)).
    known.plan([3], max_rollouts=3000)
    assert known.q_values([3]).max() > 0.5 * 20.0 / (1 - GAMMA)


def test_vanir_bonuses_can_be_kept_to_states_visited_for_real() -> None:
    from services.planner.uct import Exploration

    full = _exact_model()
    model = TexploreModel(SPEC, n_trees=1, skip_prob=0.0, bag_prob=1.0, seed=0)
    model.add_batch([Transition(s, a, r, s2, t) for s, a, r, s2, t in zip(
        full._raw["s"], full._raw["a"], full._raw["r"], full._raw["s2"],  # noqa: SLF001
        full._raw["terminal"], strict=True) if s[0] != 3])  # noqa: SLF001
    snap = model.snapshot()
    q = {}
    for known in (False, True):
        p = UCTPlanner(SPEC, gamma=GAMMA, max_depth=40, seed=1,
                       exploration=Exploration(novelty=30.0, vanir_known=known))
        p.set_model(snap, 1)
        p.plan([2], max_rollouts=3000)
        q[known] = p.q_values([2])
    # x = 3, a third of the range from every visited state, is novel; right from x = 2
    # leads there in the model only. Kept to real states, the novelty pulls no more.
    assert q[False][1] > q[True][1] + 10.0


# Three actions: left, right (as in SPEC) and wait, which certainly changes nothing.
WAIT_SPEC = EnvSpec(name="chain-wait", num_actions=3, features=SPEC.features,
                    reward_min=0.0, reward_max=2.0, stochastic=True, episodic=True)


def test_an_action_certain_to_change_nothing_is_worth_its_reward_plus_gamma_v() -> None:
    full = _exact_model()
    model = TexploreModel(WAIT_SPEC, n_trees=1, skip_prob=0.0, bag_prob=1.0, seed=0)
    data = [Transition(s, a, r, s2, t) for s, a, r, s2, t in zip(
        full._raw["s"], full._raw["a"], full._raw["r"], full._raw["s2"],  # noqa: SLF001
        full._raw["terminal"], strict=True)]  # noqa: SLF001
    data += [Transition(np.array([float(x)]), 2, 0.0, np.array([float(x)]), False)
             for x in range(4) for _ in range(10)]
    model.add_batch(data)
    planner = UCTPlanner(WAIT_SPEC, gamma=GAMMA, max_depth=40, seed=3, exact_stays=True)
    rollouts_only = UCTPlanner(WAIT_SPEC, gamma=GAMMA, max_depth=40, seed=3)
    planner.set_model(model.snapshot(), 1)
    rollouts_only.set_model(model.snapshot(), 1)
    rollouts_only.plan([1], max_rollouts=2000)
    q = rollouts_only.q_values([1])  # off by default: waiting's own rollout estimate
    assert q[2] != pytest.approx(GAMMA * q[:2].max(), rel=1e-12)
    rng = np.random.default_rng(0)
    for x in (1, 2):
        planner.plan([x], max_rollouts=2000)
        q = planner.q_values([x])
        # Exactly, not a rollout estimate whose noise could make waiting look best.
        assert q[2] == pytest.approx(GAMMA * q[:2].max(), rel=1e-12)
        assert all(choose_action(q, rng) != 2 for _ in range(20))
    # At x = 3 right is a self-loop earning +1, the best action: 1 / (1 - gamma), and
    # waiting there is worth gamma times that.
    planner.plan([3], max_rollouts=2000)
    q = planner.q_values([3])
    assert q[1] == pytest.approx(1.0 / (1 - GAMMA), rel=1e-9)
    assert q[2] == pytest.approx(GAMMA / (1 - GAMMA), rel=1e-9)


# A 1-D random walk over 0..999: right goes 1-3 steps up and earns 1, left 1-3 down and earns
# 0. Rollouts of depth 40 from the middle reach far more states than a bound of 4 x 41 holds.
WALK = EnvSpec(name="walk", num_actions=2, features=(FeatureSpec(name="x", min=0, max=999),),
               reward_min=0.0, reward_max=1.0, stochastic=True, episodic=False)


def _walk_model() -> TexploreModel:
    model = TexploreModel(WALK, n_trees=1, skip_prob=0.0, bag_prob=1.0, seed=0)
    data = []
    for x in range(100, 900, 7):
        s = np.array([float(x)])
        step = 1 + x % 3
        data += [Transition(s, 1, 1.0, s + step, False), Transition(s, 0, 0.0, s - step, False)]
    model.add_batch(data)
    return model


def test_a_full_table_drops_its_least_recently_reached_states() -> None:
    bound = 4 * 41
    planner = UCTPlanner(WALK, gamma=0.9, max_depth=40, seed=2, max_states=bound)
    planner.set_model(_walk_model(), 1)
    root = np.array([500.0])
    peak = 0
    for start in (*range(150, 900, 100), 500):  # roots far apart fill the table anew
        for _ in range(8):
            planner.plan(np.array([float(start)]), max_rollouts=25)
            peak = max(peak, planner.num_states)
    assert peak <= bound
    assert planner.evicted_states > 0
    # The last root survived every eviction and still knows right is better.
    assert planner.rollouts_from(root) > 0
    q = planner.q_values(root)
    assert q[1] > q[0]


def test_an_unbounded_walk_keeps_every_state() -> None:
    planner = UCTPlanner(WALK, gamma=0.9, max_depth=40, seed=2)
    planner.set_model(_walk_model(), 1)
    for start in range(150, 900, 100):
        planner.plan(np.array([float(start)]), max_rollouts=200)
    assert planner.evicted_states == 0 and planner.num_states > 4 * 41


def test_max_states_too_small_for_one_rollout_is_refused() -> None:
    with pytest.raises(ValueError, match="max_states"):
        UCTPlanner(WALK, max_depth=40, max_states=100)


def _with_visit_sums(snap, action: int, x: float, reward_each: float, term_each: float):
    """``snap`` claiming that every experience of (x, action) earned ``reward_each`` and
    ended the task with ``term_each``: what was seen, where the forest generalised else."""
    import dataclasses

    rows = np.arange(snap.visit_start[action], snap.visit_start[action + 1])
    q = rows[snap.visit_states[rows, 0] == x][0]
    rewards, terms = snap.visit_rewards.copy(), snap.visit_terms.copy()
    rewards[q] = reward_each * snap.visit_counts[q]
    terms[q] = term_each * snap.visit_counts[q]
    return dataclasses.replace(snap, visit_rewards=rewards, visit_terms=terms), \
        int(snap.visit_counts[q])


def test_experienced_rewards_are_blended_by_their_count() -> None:
    # gamma 0: Q(s, a) converges to the planned immediate reward itself.
    # Seen: +0.4 where the forest says +1 (still the best action, so UCT keeps sampling it).
    snap, n = _with_visit_sums(_exact_model().snapshot(), 1, 3.0, 0.4, 0.0)
    forest = UCTPlanner(SPEC, gamma=0.0, max_depth=5, seed=3)
    blend = UCTPlanner(SPEC, gamma=0.0, max_depth=5, seed=3, exact_k=2.0)
    for p in (forest, blend):
        p.set_model(snap, 1)
        p.plan([3], max_rollouts=4000)
    assert forest.q_values([3])[1] == pytest.approx(1.0, abs=0.02)  # the forest's +1
    w = n / (n + 2.0)
    assert blend.q_values([3])[1] == pytest.approx(w * 0.4 + (1 - w) * 1.0, abs=0.02)


def test_experienced_terminations_end_the_rollout() -> None:
    # Seen: left from x = 1 always ended the task with +2 (the forest: it moves to x = 0).
    snap, _ = _with_visit_sums(_exact_model().snapshot(), 0, 1.0, 2.0, 1.0)
    forest = UCTPlanner(SPEC, gamma=GAMMA, max_depth=40, seed=3)
    seen = UCTPlanner(SPEC, gamma=GAMMA, max_depth=40, seed=3, exact_k=0.0)
    for p in (forest, seen):
        p.set_model(snap, 1)
        p.plan([1], max_rollouts=4000)
    assert seen.q_values([1])[0] == pytest.approx(2.0, abs=1e-6)
    # The forest's rollouts go on past x = 0 (to the +1 per step on the right).
    assert forest.q_values([1])[0] > 3.0


def test_exact_k_must_not_be_negative() -> None:
    with pytest.raises(ValueError, match="exact_k"):
        UCTPlanner(SPEC, exact_k=-1.0)


PLANE = EnvSpec(name="plane", num_actions=2,
                features=(FeatureSpec(name="x", min=0, max=3), FeatureSpec(name="y", min=0, max=3)),
                reward_min=0.0, reward_max=1.0, stochastic=False, episodic=False)


def test_novelty_is_averaged_over_features_by_default() -> None:
    from services.planner.uct import Exploration

    # Only (0, 0) was ever visited (both actions, reward 0, no move); one tree, so no
    # disagreement: at gamma 0, Q(s, a) is the novelty bonus alone. From (3, 3) the
    # normalised L1 distance is 1 + 1 = 2, on average over the two features 1.
    model = TexploreModel(PLANE, n_trees=1, skip_prob=0.0, bag_prob=1.0, seed=0)
    origin = np.array([0.0, 0.0])
    model.add_batch([Transition(origin, a, 0.0, origin, False) for a in (0, 1)] * 3)
    q = {}
    for scale in ("mean", "sum"):
        planner = UCTPlanner(PLANE, gamma=0.0, max_depth=3, seed=1,
                             exploration=Exploration(novelty=1.0, vanir_scale=scale))
        planner.set_model(model.snapshot(), 1)
        planner.plan([3, 3], max_rollouts=3000)
        q[scale] = planner.q_values([3, 3])
        planner.plan([0, 0], max_rollouts=3000)
        assert planner.q_values([0, 0]) == pytest.approx([0.0, 0.0], abs=0.02)  # visited
    assert q["mean"] == pytest.approx([1.0, 1.0], abs=0.05)
    assert q["sum"] == pytest.approx([2.0, 2.0], abs=0.05)


def test_an_unknown_vanir_scale_is_refused() -> None:
    from services.planner.uct import Exploration
    from services.planner.uct_core import UCTOptions
    from shared.options import parse

    with pytest.raises(ValueError, match="vanir_scale must be one of mean, sum"):
        Exploration(vanir_scale="max")
    with pytest.raises(ValueError, match="planner.options.vanir_scale: 'max' is not one of"):
        parse(UCTOptions, {"vanir_scale": "max"}, "planner.options", "uct")


def test_ee_known_and_exact_stays_reach_the_planner_from_its_options() -> None:
    from services.agents import make_planner
    from shared.config import PlannerConfig

    opts = {"exploration": "ee", "ee_known": "true", "exact_stays": True, "coupled": "yes"}
    core = make_planner(SPEC, PlannerConfig(algorithm="uct", options=opts), budget_rollouts=5)
    assert core.planner.exploration.ee_known and core.planner.exact_stays
    assert core.planner.coupled
    core = make_planner(SPEC, PlannerConfig(algorithm="uct", options={"exploration": "ee"}), 5)
    assert not core.planner.exploration.ee_known and not core.planner.exact_stays
    assert not core.planner.coupled


def test_a_boolean_option_spelled_wrong_is_refused_not_taken_for_false() -> None:
    from services.learner.texplore_agent import TexploreOptions
    from services.planner.uct_core import UCTOptions
    from shared.options import parse

    got = parse(UCTOptions, {"ee_known": "off", "exact_stays": "Yes"}, "planner.options", "uct")
    assert (got.ee_known, got.exact_stays) == (False, True)
    with pytest.raises(ValueError, match="planner.options.ee_known: expected one of"):
        parse(UCTOptions, {"ee_known": "treu"}, "planner.options", "uct")
    with pytest.raises(ValueError, match="learner.options.relative: expected one of"):
        parse(TexploreOptions, {"relative": "maybe"}, "learner.options", "texplore")


DIAG = EnvSpec(name="diagonal", num_actions=1,
               features=(FeatureSpec(name="x", min=0, max=5), FeatureSpec(name="y", min=0, max=5)),
               reward_min=-1.0, reward_max=0.0, stochastic=True, episodic=False)


@pytest.mark.parametrize("coupled", [False, True])
def test_coupled_sampling_keeps_features_that_move_together_together(coupled: bool) -> None:
    """One action moves x and y up by one together with 0.8, else neither moves. Each
    feature's forest alone says +1 with 0.8; drawn independently, rollouts also reach the
    half-moved (1, 0) and (0, 1) no real step makes; one shared draw never does."""
    model = TexploreModel(DIAG, n_trees=1, skip_prob=0.0, bag_prob=1.0, seed=0)
    s = np.array([0.0, 0.0])
    data = [Transition(s, 0, -1.0, s + 1, False)] * 8 + [Transition(s, 0, -1.0, s, False)] * 2
    model.add_batch(data)
    planner = UCTPlanner(DIAG, gamma=0.9, max_depth=1, seed=3, coupled=coupled)
    planner.set_model(model, 1)
    planner.plan(s, max_rollouts=300)
    reached = {tuple(v) for v in planner._states[:planner.num_states, :2].tolist()}
    assert {(0.0, 0.0), (1.0, 1.0)} <= reached
    assert ({(1.0, 0.0), (0.0, 1.0)} & reached == set()) == coupled
