"""Bagged forests and the factored TEXPLORE model."""

from __future__ import annotations

import math

import numpy as np
import pytest

from services.env.taxi import NORTH, Taxi
from services.learner.texplore import TexploreModel
from services.learner.texplore.forest import Forest
from shared.transition import Transition


def test_bagging_frequencies() -> None:
    forest = Forest(n_trees=5, bag_prob=0.55, rng=np.random.default_rng(0))
    trials = 5000
    bags = np.array([forest.draw_bag() for _ in range(trials)])
    assert bags.any(axis=1).all()  # every experience reaches some tree
    # Each tree: 0.55 directly, plus 1/5 of the cases where no tree drew it.
    p = 0.55 + 0.45**5 / 5
    sd = math.sqrt(trials * p * (1 - p))
    for t in range(5):
        assert abs(bags[:, t].sum() - p * trials) < 4 * sd
    # Exactly one tree is the fallback's signature: P(exactly one) = 5 .55 .45^4 + .45^5.
    p1 = 5 * 0.55 * 0.45**4 + 0.45**5
    ones = (bags.sum(axis=1) == 1).sum()
    assert abs(ones - p1 * trials) < 4 * math.sqrt(trials * p1 * (1 - p1))


def test_prediction_is_the_average_of_the_trees() -> None:
    rng = np.random.default_rng(1)
    forest = Forest(n_trees=5, bag_prob=0.55, rng=rng)
    x = rng.integers(0, 3, size=(200, 2)).astype(np.float64)
    outs = np.where(rng.random(200) < 0.5, x[:, 0], -x[:, 1])
    for i in range(200):
        forest.add(i, float(outs[i]), x)
    for row in x[:20]:
        dists = forest.tree_distributions(row)
        assert len(dists) == 5
        values, probs = forest.predict(row)
        assert math.isclose(probs.sum(), 1.0)
        for v, p in zip(values, probs, strict=True):
            want = np.mean([q[vals == v].sum() for vals, q in dists])
            assert math.isclose(p, want, abs_tol=1e-12)


def test_close_outcomes_merge() -> None:
    forest = Forest(n_trees=1, bag_prob=1.0, merge_tol=1e-3, rng=np.random.default_rng(0))
    x = np.zeros((3, 1))
    for i, v in enumerate((1.0, 1.0004, 2.0)):
        forest.add(i, v, x)
    assert len(forest.class_values) == 2


def _taxi_transitions(n: int, cols: tuple[int, ...], seed: int) -> list[Transition]:
    env = Taxi(seed=seed)
    env.reset()
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(n):
        s = np.array([rng.integers(5), rng.choice(cols), rng.integers(4), rng.integers(4)],
                     dtype=np.float64)
        env.set_state(s)
        a = int(rng.integers(6))
        s2, r, term, _, _ = env.step(a)
        out.append(Transition(s, a, r, s2, term))
    return out


@pytest.mark.slow
def test_relative_effects_generalise_to_unseen_cells() -> None:
    model = TexploreModel(Taxi().spec, seed=0)
    model.add_batch(_taxi_transitions(1500, cols=(0, 1, 2), seed=4))
    assert model.num_experiences == 1500
    # Columns 3 and 4 were never seen; north from rows 0..3 raises the row (p = 0.8).
    for row in range(4):
        for col in (3, 4):
            pred = model.predict([row, col, 1, 2], NORTH)
            p_up = pred.probs[0][pred.values[0] == row + 1].sum()
            assert p_up > 0.6, (row, col, pred.values[0], pred.probs[0])
            assert abs(pred.reward - (-1.0)) < 0.5


def test_no_data_model_predicts_self_transition_and_small_cost() -> None:
    model = TexploreModel(Taxi().spec)
    pred = model.predict([1, 2, 3, 0], 4)
    assert [v.tolist() for v in pred.values] == [[1.0], [2.0], [3.0], [0.0]]
    assert pred.reward == -0.001 and pred.term_prob == 0.0


def test_state_dict_round_trip_predicts_the_same() -> None:
    spec = Taxi().spec
    model = TexploreModel(spec, seed=3)
    trans = _taxi_transitions(400, cols=(0, 1, 2, 3, 4), seed=9)
    model.add_batch(trans)
    other = TexploreModel(spec, seed=99)
    other.load_state_dict(model.state_dict())
    assert other.num_experiences == 400
    rng = np.random.default_rng(0)
    agree = 0
    for _ in range(100):
        s = [rng.integers(5), rng.integers(5), rng.integers(5), rng.integers(4)]
        a = int(rng.integers(6))
        p, q = model.predict(s, a), other.predict(s, a)
        agree += abs(p.reward - q.reward) < 0.5
    # A batch refit on the same bags (fresh skipped tests) predicts nearly the same.
    assert agree >= 90
