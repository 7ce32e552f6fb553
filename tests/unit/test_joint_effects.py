"""Joint effects: the state's change learned as one outcome, so samples, UCT rollouts and
value-iteration tables only combine changes seen together."""

from __future__ import annotations

import numpy as np
import pytest

from services.env.registry import make_env
from services.learner.texplore import TexploreModel
from services.learner.texplore_agent import TexploreOptions
from services.planner.forest_table import tabulate
from services.planner.uct import UCTPlanner
from shared.description import EnvSpec, FeatureSpec
from shared.forest import inference
from shared.forest.format import ForestSnapshot
from shared.forest.inference import seed_sampler
from shared.options import parse
from shared.transition import Transition

# Two features that always move together: action 0 adds (1, 1) half the time, action 1
# subtracts it half the time, else nothing changes. Per feature each change has chance 1/2,
# so a factored model samples (1, 0) and (0, 1) a quarter of the time each.
SPEC = EnvSpec(name="diagonal", num_actions=2,
               features=(FeatureSpec(name="x", min=0, max=12), FeatureSpec(name="y", min=0,
                                                                              max=12)),
               reward_min=-1.0, reward_max=0.0, episodic=False)


def diagonal_data(n: int = 600, seed: int = 0) -> list[Transition]:
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(n):
        x = int(rng.integers(1, 9))
        s = np.array([x, x + 2], dtype=np.float64)
        a = int(rng.integers(2))
        step = (1.0 if a == 0 else -1.0) * float(rng.random() < 0.5)
        out.append(Transition(s, a, -1.0, s + step, False, False))
    return out


def trained(joint: bool, seed: int = 0) -> TexploreModel:
    model = TexploreModel(SPEC, seed=seed, joint=joint)
    model.add_batch(diagonal_data())
    return model


def sampled_changes(snap: ForestSnapshot, n: int = 400) -> set[tuple[float, float]]:
    seed_sampler(5)
    s = np.array([4.0, 6.0])
    return {tuple(inference.sample(snap, s, 0)[0] - s) for _ in range(n)}


def test_joint_samples_only_changes_seen_together() -> None:
    assert sampled_changes(trained(joint=True).snapshot()) == {(0.0, 0.0), (1.0, 1.0)}
    # The same data per feature combines the features' changes independently.
    factored = sampled_changes(trained(joint=False).snapshot())
    assert {(1.0, 0.0), (0.0, 1.0)} <= factored


def test_joint_prediction_in_memory_equals_the_snapshot() -> None:
    model = trained(joint=True)
    snap = ForestSnapshot.from_dict(model.snapshot().to_dict())
    assert snap.joint == 1 and snap.joint_output == SPEC.dim + 1
    assert sorted(map(tuple, snap.joint_vectors.tolist())) == [(-1.0, -1.0), (0.0, 0.0),
                                                              (1.0, 1.0)]
    for t in diagonal_data(40, seed=9):
        p, q = model.predict(t.s, t.a), inference.predict(snap, t.s, t.a)
        for f in range(SPEC.dim):
            np.testing.assert_allclose(p.values[f], q.values[f])
            np.testing.assert_allclose(p.probs[f], q.probs[f])
        assert p.reward == pytest.approx(q.reward)
        assert p.disagreement == pytest.approx(q.disagreement)
    # Each marginal is the joint outcome's: x + 1 exactly as often as y + 1.
    p = inference.predict(snap, np.array([4.0, 6.0]), 0)
    np.testing.assert_allclose(p.values[0] + 2, p.values[1])
    np.testing.assert_allclose(p.probs[0], p.probs[1])


def test_uct_rollouts_stay_where_the_changes_lead() -> None:
    root = np.array([4.0, 6.0])
    off_diagonal = {}
    for joint in (True, False):
        planner = UCTPlanner(SPEC, seed=3, max_depth=20)
        planner.set_model(trained(joint).snapshot(), 1)
        planner.plan(root, max_rollouts=300)
        states = planner._states[: planner.num_states, : SPEC.dim]
        off_diagonal[joint] = int(np.sum(states[:, 1] - states[:, 0] != 2.0))
    assert off_diagonal[True] == 0
    assert off_diagonal[False] > 0  # the factored model's rollouts leave the diagonal


def test_value_iteration_table_rows_are_the_joint_outcomes() -> None:
    snap = trained(joint=True).snapshot()
    table = tabulate(snap, SPEC, np.array([[4.0, 6.0]]), 1000).model
    assert np.all(table.states[:, 1] - table.states[:, 0] == 2.0)
    row = table.index_of(np.array([4.0, 6.0]))
    pick = (table.trans_src == row) & (table.trans_action == 0)
    pred = inference.predict(snap, np.array([4.0, 6.0]), 0)
    got = {tuple(table.states[d]): p for d, p in zip(table.trans_dst[pick],
                                                     table.trans_prob[pick], strict=True)}
    want = dict(zip([(v, v + 2) for v in pred.values[0]], pred.probs[0], strict=True))
    assert got.keys() == want.keys()
    for k, p in want.items():
        assert got[k] == pytest.approx(p)


def test_snapshot_rejects_bad_joint_data() -> None:
    empty = TexploreModel(SPEC, joint=True).snapshot()  # before any experience
    assert ForestSnapshot.from_dict(empty.to_dict()).joint_vectors.shape == (0, SPEC.dim)
    good = trained(joint=True).snapshot().to_dict()
    ForestSnapshot.from_dict(good)
    bad = dict(good, joint_vectors=good["joint_vectors"][:1])  # outcomes beyond its rows
    with pytest.raises(ValueError, match="row indices"):
        ForestSnapshot.from_dict(bad)
    with pytest.raises(ValueError, match="joint must be 0 or 1"):
        ForestSnapshot.from_dict(dict(good, joint=2))
    factored = trained(joint=False).snapshot().to_dict()
    with pytest.raises(ValueError, match="without joint"):
        ForestSnapshot.from_dict(dict(factored, joint_vectors=np.zeros((1, SPEC.dim))))


def test_joint_needs_discrete_features_and_matching_checkpoints() -> None:
    car = make_env("mountaincar", {}, 0).spec
    with pytest.raises(ValueError, match="bins=N"):
        TexploreModel(car, joint=True)
    model = trained(joint=True)
    copy = TexploreModel(SPEC, seed=0, joint=True)
    copy.load_state_dict(model.state_dict())
    np.testing.assert_array_equal(copy.snapshot().joint_vectors, model.snapshot().joint_vectors)
    with pytest.raises(ValueError, match="joint"):
        TexploreModel(SPEC, seed=0).load_state_dict(model.state_dict())
    older = trained(joint=False).state_dict()
    del older["joint"]  # a checkpoint written before joint effects: a factored model
    with pytest.raises(ValueError, match="joint=0 does not match this model's 1"):
        TexploreModel(SPEC, seed=0, joint=True).load_state_dict(older)


def test_joint_learner_option_is_a_checked_bool() -> None:
    def options(raw: dict) -> TexploreOptions:
        return parse(TexploreOptions, raw, "learner.options", "texplore")

    assert options({"joint": True}) == options({"joint": "yes"}) == TexploreOptions(joint=True)
    with pytest.raises(ValueError, match="joint"):
        options({"joint": "perhaps"})
