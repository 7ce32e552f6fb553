"""GP-RMAX's parts on hand-made tasks: the learner's grid model (predictions, uncertainty,
learned or declared reward, skipped experiences), the grid planner core's policy, and the
actor's table reading a grid policy by interpolation."""

from __future__ import annotations

import numpy as np
import pytest

from services.actor.policy_table import PolicyTable
from services.learner.gp_learner import GPModelLearner, GPOptions
from services.planner.gridvi_core import GridVICore, GridVIOptions
from shared.config import PlannerConfig
from shared.description import EnvSpec, FeatureSpec, RewardModel
from shared.grid import Grid
from shared.messages import Policy
from shared.snapshots.grid_model import GridModel
from shared.transition import Transition


def line_spec(reward_model: RewardModel | None = None) -> EnvSpec:
    """x in [0, 1], y in [0, 1]; action 0 moves x by 0.05 + 0.1 x, action 1 by -0.1; y is
    inert."""
    return EnvSpec(name="line", num_actions=2,
                   features=(FeatureSpec(name="x", min=0, max=1, discrete=False),
                             FeatureSpec(name="y", min=0, max=1, discrete=False)),
                   reward_min=-1, reward_max=0, reward_model=reward_model)


GOAL = RewardModel(reward="where(y[0] >= 0.95, 0, -1)", terminal="y[0] >= 0.95")


def push(x: float | np.ndarray, a: int) -> float | np.ndarray:
    return 0.05 + 0.1 * x if a == 0 else -0.1 + 0.0 * x


def moves(n: int, seed: int = 0) -> list[Transition]:
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(n):
        s = rng.uniform(0.1, 0.9, size=2)
        a = int(rng.integers(2))
        s2 = s + np.array([push(s[0], a), 0.0])
        out.append(Transition(s, a, -1.0, s2, False))
    return out


def learner(spec: EnvSpec, **opts: object) -> GPModelLearner:
    return GPModelLearner(spec, GPOptions(grid_nodes=121, **opts), seed=1)  # type: ignore[arg-type]


def test_before_any_experience_every_pair_is_uncertain_and_stays() -> None:
    gp = learner(line_spec(GOAL))
    model = GridModel.from_dict(gp.snapshot())
    assert model.grid.size == 121  # 11 x 11
    assert np.all(model.uncertainty == 1.0)
    assert np.allclose(model.next_states, model.grid.nodes()[:, None, :])


def test_the_model_learns_the_moves_and_where_it_has_not_seen() -> None:
    gp = learner(line_spec(GOAL))
    assert gp.absorb(moves(40))
    model = GridModel.from_dict(gp.snapshot())
    nodes = model.grid.nodes()
    inside = np.all((nodes >= 0.2) & (nodes <= 0.8), axis=1)
    for a in (0, 1):
        expected = np.clip(nodes + np.stack([push(nodes[:, 0], a), 0 * nodes[:, 0]], 1), 0, 1)
        err = np.abs(model.next_states[inside, a] - expected[inside]).max()
        assert err < 0.02, (a, err)
        # seen inside [0.1, 0.9]^2: known; the corners (0, 0) and (1, 1) are farther off
        assert model.uncertainty[inside, a].max() < 0.2
    # ARD: the change of x depends on x alone, so y's length-scale is far the longer
    scales = gp.length_scales(0)
    assert scales[0, 1] > 5 * scales[0, 0]


def test_declared_reward_is_evaluated_at_the_predicted_next_state() -> None:
    gp = learner(line_spec(GOAL))
    gp.absorb(moves(40))
    model = GridModel.from_dict(gp.snapshot())
    nodes = model.grid.nodes()
    at_goal = model.next_states[:, 0, 0] >= 0.95
    assert at_goal.any() and (~at_goal).any()
    assert np.all(model.reward[at_goal, 0] == 0.0) and np.all(model.terminal[at_goal, 0] == 1)
    assert np.all(model.reward[~at_goal, 0] == -1.0)
    assert nodes.shape == (121, 2)


def test_without_a_declared_reward_it_is_learned() -> None:
    spec = line_spec(None)
    rng = np.random.default_rng(3)
    batch = []
    for _ in range(60):
        s = rng.uniform(0, 1, size=2)
        r = -1.0 if s[0] < 0.5 else 0.0  # a step in the reward along x
        batch.append(Transition(s, 0, r, s, False))
    gp = learner(spec)
    gp.absorb(batch)
    model = GridModel.from_dict(gp.snapshot())
    x = model.grid.nodes()[:, 0]
    assert model.reward[x <= 0.2, 0].max() < -0.8
    assert model.reward[x >= 0.8, 0].min() > -0.2


def test_a_predicted_experience_is_not_added() -> None:
    gp = learner(line_spec(GOAL))
    gp.absorb(moves(60, seed=0))
    held = [len(p) for p in gp.inputs]
    gp.absorb(moves(20, seed=9))  # the same moves in new places: already predicted
    assert gp.skipped > 0
    assert sum(len(p) for p in gp.inputs) - sum(held) < 20


def test_grid_exploration_counts_cells() -> None:
    gp = learner(line_spec(GOAL), exploration="grid", known_count=2)
    s = np.array([0.5, 0.5])
    gp.absorb([Transition(s, 0, -1.0, s + [0.1, 0], False)])
    c = gp.uncertainty()
    node = int(np.argmin(np.abs(gp.grid.nodes() - s).sum(axis=1)))
    assert c[node, 0] == 1.0  # one visit of two
    gp.absorb([Transition(s, 0, -1.0, s + [0.1, 0], False)])
    c = gp.uncertainty()
    assert c[node, 0] == 0.0 and c[node, 1] == 1.0 and c.sum() == 2 * 121 - 1


def test_no_exploration_is_certain_everywhere() -> None:
    gp = learner(line_spec(GOAL), exploration="none")
    assert np.all(gp.uncertainty() == 0.0)


FALL = RewardModel(reward="where(y[0] < 0.05, -1, 0)", terminal="y[0] < 0.05")


def test_auto_exploration_is_gp_for_a_goal_and_none_for_an_avoidance_task() -> None:
    # Goal: -1 a step until x reaches 0.95 (reward_max only with the end): optimism finds it.
    assert learner(line_spec(GOAL)).exploration == "gp"
    # Avoidance: 0 a step until x falls below 0.05: every step that goes on earns
    # reward_max, so an unknown pair's V_MAX is the value of never falling.
    fall = learner(line_spec(FALL))
    assert fall.exploration == "none" and np.all(fall.uncertainty() == 0.0)
    # The goal task's grid is centred (odd counts), the avoidance task's not (even: its
    # middle is an unstable balance): of 121 nodes 11 x 11 and 10 x 10; of 120, 9 x 9
    # and 10 x 10.
    assert learner(line_spec(GOAL)).grid.counts.tolist() == [11, 11]
    assert learner(line_spec(FALL)).grid.counts.tolist() == [10, 10]
    goal = GPModelLearner(line_spec(GOAL), GPOptions(grid_nodes=120), seed=1)
    avoid = GPModelLearner(line_spec(FALL), GPOptions(grid_nodes=120), seed=1)
    assert goal.grid.counts.tolist() == [9, 9] and avoid.grid.counts.tolist() == [10, 10]
    # The same task with one node where going on costs: not an avoidance task.
    costly = RewardModel(reward="where(y[0] < 0.05, -1, where(x[1] > 0.99, -0.5, 0))",
                         terminal="y[0] < 0.05")
    assert learner(line_spec(costly)).exploration == "gp"
    # Without a declared reward (learned), and whenever asked for: as asked.
    assert learner(line_spec()).exploration == "gp"
    assert learner(line_spec(FALL), exploration="gp").exploration == "gp"
    assert learner(line_spec(GOAL), exploration="none").exploration == "none"


def test_a_feature_without_finite_range_is_refused() -> None:
    spec = line_spec(GOAL)
    with pytest.raises(ValueError, match="no finite range|finite"):
        bad = spec.model_copy(update={"features": (
            FeatureSpec(name="x", min=0, max=1, discrete=False),
            FeatureSpec(name="y", min=0, max=1e400, discrete=False))})
        GPModelLearner(bad, GPOptions(), seed=0)


def chain_model() -> GridModel:
    """1-D, 5 nodes on [0, 4]; action 0 moves right one node, action 1 stays; reward -1 per
    step, the last node's moves end the episode with reward 0."""
    grid = Grid(np.array([0.0]), np.array([4.0]), np.array([5]))
    x = grid.nodes()
    nxt = np.stack([np.minimum(x + 1, 4), x], axis=1)  # (5, 2, 1)
    reward = np.full((5, 2), -1.0)
    terminal = np.zeros((5, 2))
    reward[4], terminal[4] = 0.0, 1.0
    return GridModel(grid, nxt, reward, terminal, np.zeros((5, 2)))


def chain_spec() -> EnvSpec:
    return EnvSpec(name="chain", num_actions=2, reward_min=-1, reward_max=0,
                   features=(FeatureSpec(name="x", min=0, max=4, discrete=False),))


def test_the_core_solves_and_publishes_a_grid_policy() -> None:
    core = GridVICore(chain_spec(), PlannerConfig(gamma=0.5), GridVIOptions(),
                      budget_rollouts=1)
    assert core.step(np.array([0.0]), True, False, 0.1) is None  # nothing before a model
    core.load_model(chain_model().to_dict())
    rows = core.step(np.array([0.0]), True, True, 0.1)
    assert rows is not None and rows.full and rows.complete and rows.grid is not None
    # V(4) = 0; V(3) = -1 + 0.5 * 0; V(2) = -1 - 0.5; V(1) = -1 - 0.75; V(0) = -1 - 0.875
    assert np.allclose(rows.q[:, 0], [-1.875, -1.75, -1.5, -1.0, 0.0], atol=1e-5)
    table = PolicyTable()
    table.merge(Policy(run="r", planner_id="p", version=1, states=rows.states, q=rows.q,
                       grid=rows.grid, full=True))
    row = table.lookup([2.5])
    assert row is not None and np.isclose(row.q[0], -1.25, atol=1e-5)  # halfway
    # no new model, new root: a budgeted actor is told the values are current
    again = core.step(np.array([1.0]), True, True, 0.1)
    assert again is not None and not again.full and again.states.shape == (1, 1)


def test_a_bad_grid_model_is_refused() -> None:
    core = GridVICore(chain_spec(), PlannerConfig(), GridVIOptions())
    bad = chain_model().to_dict()
    bad["uncertainty"] = np.full((5, 2), 2.0)
    with pytest.raises(ValueError, match="uncertainty"):
        core.load_model(bad)
    with pytest.raises(ValueError, match="not a grid model"):
        core.load_model({"kind": "tabular"})


def test_a_grid_policy_message_is_checked() -> None:
    grid = Grid(np.array([0.0]), np.array([1.0]), np.array([3])).to_dict()
    with pytest.raises(ValueError, match="3 nodes but 2 rows"):
        Policy(run="r", planner_id="p", version=1, states=np.zeros((0, 1)),
               q=np.zeros((2, 2)), grid=grid)
    with pytest.raises(ValueError, match="lists no states"):
        Policy(run="r", planner_id="p", version=1, states=np.zeros((3, 1)),
               q=np.zeros((3, 2)), grid=grid)
    with pytest.raises(ValueError, match="counts"):
        Policy(run="r", planner_id="p", version=1, states=np.zeros((0, 1)),
               q=np.zeros((3, 2)), grid={"lows": [0.0], "highs": [1.0], "counts": [1]})


def test_a_newer_grid_replaces_the_older_and_its_rows() -> None:
    grid = Grid(np.array([0.0]), np.array([1.0]), np.array([2]))
    table = PolicyTable()
    table.merge(Policy(run="r", planner_id="p", version=1, states=np.array([[0.5]]),
                       q=np.array([[9.0, 9.0]])))
    table.merge(Policy(run="r", planner_id="p", version=2, states=np.zeros((0, 1)),
                       q=np.array([[0.0, 1.0], [2.0, 3.0]]), grid=grid.to_dict(), full=True))
    row = table.lookup([0.5])
    assert row is not None and np.allclose(row.q, [1.0, 2.0])
    # a stale backfill reply does not replace the newer grid
    table.merge(Policy(run="r", planner_id="p", version=1, states=np.zeros((0, 1)),
                       q=np.zeros((2, 2)), grid=grid.to_dict(), full=True), backfill=True)
    row = table.lookup([0.5])
    assert row is not None and np.allclose(row.q, [1.0, 2.0]) and table.stale_replies == 1


def test_a_small_uncertainty_counts_as_known() -> None:
    gp = learner(line_spec(GOAL), known_uncertainty=0.2)
    gp.gp_uncertainty[:] = np.array([0.0, 0.1, 0.2, 0.6, 1.0])[np.arange(121) % 5, None]
    c = gp.uncertainty()
    assert np.allclose(c[:5, 0], [0.0, 0.0, 0.0, 0.5, 1.0])


def test_hyperparameters_are_chosen_again_after_the_window_fills() -> None:
    gp = learner(line_spec(GOAL), max_points=10, refit_every=5, skip_error=0.0)
    gp.absorb([t for t in moves(200, seed=5) if t.a == 0][:40])
    assert len(gp.inputs[0]) == 10
    # at 8 points, then every 5 points added: 8, 13, 18, ..., 38
    assert gp.refits == 7
