"""C4.5 tree: rule learning, leaf counts, gain-ratio choice, skipping, incremental rule."""

from __future__ import annotations

import itertools
import math

import numpy as np

from services.learner.texplore.c45 import EQ, GT, C45Tree, gain_ratio


def _fit(x: np.ndarray, y: np.ndarray, skip: float = 0.0, seed: int = 0) -> C45Tree:
    tree = C45Tree(skip_prob=skip, rng=np.random.default_rng(seed))
    tree.fit(np.arange(len(y)), x, y)
    return tree


def _entropy(counts: list[int]) -> float:
    n = sum(counts)
    return -sum(c / n * math.log2(c / n) for c in counts if c)


def test_learns_a_decision_rule() -> None:
    # y = 2 if b == 3, else 1 if a > 2, else 0, over a 5 x 5 grid seen twice.
    grid = np.array(list(itertools.product(range(5), range(5))) * 2, dtype=np.float64)
    y = np.where(grid[:, 1] == 3, 2, np.where(grid[:, 0] > 2, 1, 0))
    tree = _fit(grid, y)
    for a, b in itertools.product(range(5), range(5)):
        classes, probs = tree.predict(np.array([a, b], dtype=np.float64))
        want = 2 if b == 3 else (1 if a > 2 else 0)
        assert classes.tolist() == [want] and probs.tolist() == [1.0]


def test_leaf_distribution_is_the_empirical_one() -> None:
    # One informative input; the noisy class within each side cannot be split away.
    rng = np.random.default_rng(3)
    a = rng.integers(0, 2, size=400).astype(np.float64)
    noise = rng.random(400)
    y = np.where(a > 0, np.where(noise < 0.7, 1, 0), np.where(noise < 0.9, 0, 2))
    tree = _fit(a[:, None], y)
    for side in (0.0, 1.0):
        classes, probs = tree.predict(np.array([side]))
        sel = y[a == side]
        want = {c: np.mean(sel == c) for c in np.unique(sel)}
        assert dict(zip(classes.tolist(), probs.tolist(), strict=True)) == want


def test_gain_ratio_matches_hand_computation() -> None:
    # True side 2 x class0; false side 1 x class0 and 3 x class1.
    gain = 1.0 - (4 / 6) * _entropy([1, 3])
    split = _entropy([2, 4])
    got = gain_ratio(np.array([2.0, 0.0]), np.array([1.0, 3.0]))
    assert math.isclose(got, gain / split, rel_tol=1e-12)


def test_best_split_prefers_highest_gain_ratio() -> None:
    # Feature 0 separates the classes perfectly at "> 1"; feature 1 only partly.
    x = np.array([[0, 0], [1, 1], [2, 0], [3, 1], [0, 1], [3, 0]], dtype=np.float64)
    y = np.array([0, 0, 1, 1, 0, 1])
    split = C45Tree(skip_prob=0.0).best_split(np.arange(6), x, y)
    assert (split.feature, split.kind, split.threshold) == (0, GT, 1.0)
    assert math.isclose(split.gain_ratio, 1.0)


def test_equality_test_wins_when_it_isolates_a_middle_value() -> None:
    x = np.array([[0], [1], [2]] * 3, dtype=np.float64)
    y = np.array([0, 1, 0] * 3)
    split = C45Tree(skip_prob=0.0).best_split(np.arange(9), x, y)
    assert (split.feature, split.kind, split.threshold) == (0, EQ, 1.0)
    # x > 0 puts {1, 2} together: its ratio is below that of the perfect "== 1".
    assert split.gain_ratio > gain_ratio(np.array([3.0, 3.0]), np.array([3.0, 0.0]))


def test_no_split_when_outputs_agree_or_are_unpredictable() -> None:
    x = np.array([[0], [1], [2], [3]], dtype=np.float64)
    tree = C45Tree(skip_prob=0.0)
    assert tree.best_split(np.arange(4), x, np.array([1, 1, 1, 1])) is None
    # Same class mix on both sides of every threshold -> gain 0 -> leaf.
    x2 = np.array([[0], [0], [1], [1]], dtype=np.float64)
    assert tree.best_split(np.arange(4), x2, np.array([0, 1, 0, 1])) is None


def test_each_candidate_is_skipped_with_probability_f() -> None:
    # A single candidate test (binary input): the node is a leaf exactly when it is skipped.
    x = np.array([[0], [1]] * 4, dtype=np.float64)
    y = np.array([0, 1] * 4)
    tree = C45Tree(skip_prob=0.2, rng=np.random.default_rng(11))
    trials = 4000
    leaves = sum(tree.best_split(np.arange(8), x, y) is None for _ in range(trials))
    sd = math.sqrt(trials * 0.2 * 0.8)
    assert abs(leaves - 0.2 * trials) < 4 * sd


def test_ties_are_broken_at_random() -> None:
    # Two identical inputs: both "> 0" tests tie exactly.
    x = np.array([[0, 0], [1, 1]] * 4, dtype=np.float64)
    y = np.array([0, 1] * 4)
    tree = C45Tree(skip_prob=0.0, rng=np.random.default_rng(5))
    chosen = [tree.best_split(np.arange(8), x, y).feature for _ in range(400)]
    assert 120 < sum(chosen) < 280


def test_rebuilds_only_when_the_leaf_was_wrong_enough() -> None:
    x = np.zeros((20, 1))
    x[10:, 0] = 1.0
    y = np.zeros(20, dtype=np.int64)
    tree = C45Tree(skip_prob=0.0)
    # A tree with at most one experience is always rebuilt.
    assert tree.add(0, x, y) and tree.add(1, x, y)
    for i in range(2, 5):
        assert not tree.add(i, x, y)  # leaf says class 0 with probability 1
    y[5] = 1
    assert tree.add(5, x, y)  # probability 0 < 0.75


def test_rebuild_threshold_is_075() -> None:
    x = np.zeros((12, 1))
    y = np.array([0, 0, 0, 1, 0, 1, 1, 0, 0, 0, 0, 0])
    tree = C45Tree(skip_prob=0.0)
    seen: list[int] = []
    for i in range(12):
        leaf = tree.leaf(x[i])
        before = None if leaf is None else leaf.prob_of(int(y[i]))
        rebuilt = tree.add(i, x, y)
        want = len(seen) <= 1 or before < 0.75
        assert rebuilt == want, (i, before)
        seen.append(i)


def test_incremental_equals_batch_without_randomness() -> None:
    rng = np.random.default_rng(2)
    x = rng.integers(0, 4, size=(300, 3)).astype(np.float64)
    y = ((x[:, 0] > 1) ^ (x[:, 2] == 2)).astype(np.int64)
    y[rng.random(300) < 0.05] = 2  # a little noise
    inc = C45Tree(skip_prob=0.0, rng=np.random.default_rng(0))
    for i in range(300):
        inc.add(i, x, y)
    batch = _fit(x, y)
    for row in itertools.product(range(4), repeat=3):
        r = np.array(row, dtype=np.float64)
        ci, pi = inc.predict(r)
        cb, pb = batch.predict(r)
        assert ci.tolist() == cb.tolist() and np.allclose(pi, pb)


def test_shrunk_leaves_keep_some_of_their_parents_outcomes() -> None:
    from services.learner.texplore.c45 import shrunk_leaf_distributions

    # x = 0: four class-0 rows (a pure leaf); x = 1: one class 0, three class 1.
    x = np.array([[0.0]] * 4 + [[1.0]] * 4)
    y = np.array([0, 0, 0, 0, 0, 1, 1, 1])
    tree = _fit(x, y)
    assert tree.predict(np.array([0.0]))[1].tolist() == [1.0]  # the raw leaf: never class 1
    # Root [5/8, 3/8]; k = 2: x = 0 -> ([4, 0] + 2 [5/8, 3/8]) / 6, x = 1 -> ([1, 3] + ...) / 6.
    want = {0.0: [5.25 / 6, 0.75 / 6], 1.0: [2.25 / 6, 3.75 / 6]}
    for side, probs in want.items():
        classes, p = tree.predict_shrunk(np.array([side]), y, 2, 2.0)
        assert classes.tolist() == [0, 1] and np.allclose(p, probs)
        leaf = tree.leaf(np.array([side]))
        assert np.allclose(shrunk_leaf_distributions(tree, y, 2, 2.0)[id(leaf)], probs)
    # k = 0 is the raw leaf; a large k tends to the root's distribution.
    assert np.allclose(tree.predict_shrunk(np.array([0.0]), y, 2, 0.0)[1], [1.0])
    assert np.allclose(tree.predict_shrunk(np.array([0.0]), y, 2, 1e9)[1], [5 / 8, 3 / 8])
