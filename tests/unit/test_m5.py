"""M5 model trees and forests: splits, leaf models, pruning, smoothing, jitted inference,
the incremental rule, and a Mountain Car one-step check."""

from __future__ import annotations

import math

import numpy as np
import pytest

from services.env.mountaincar import MountainCar
from services.learner.texplore.m5 import M5Tree, Node, best_split, error_factor, sdr
from services.learner.texplore.m5_forest import M5Forest
from shared.forest.format import M5Nodes, M5Trees
from shared.forest.inference import m5_forest_predict, m5_tree_predict


def _first_tree(trees: M5Trees, x: np.ndarray) -> float:
    return m5_tree_predict(trees.nodes, trees.tree_root[0], trees.smooth_k, x)


def _python_walk(tree: M5Tree, x: np.ndarray) -> float:
    """The smoothed prediction walked over the tree's own nodes in Python floats, in the
    jitted walk's order (top-down: acc += w k/(n+k) q; w *= n/(n+k); then acc + w q_leaf)."""
    node: Node | None = tree.root
    if node is None:
        return 0.0
    row, k = x.tolist(), tree.smooth_k
    acc, w = 0.0, 1.0
    while not node.is_leaf:
        child = node.left if row[node.feature] <= node.threshold else node.right
        assert child is not None
        if k > 0.0:
            nc = float(child.count)
            acc += w * (k / (nc + k)) * node.model(row)
            w = w * (nc / (nc + k))
        node = child
    return acc + w * node.model(row)


def _step_plane(x: np.ndarray) -> np.ndarray:
    """Piecewise linear: a jump of 3 at x0 = 0.4, slope 1 in x0 and 0.5 in x1 everywhere."""
    return x[:, 0] + 3.0 * (x[:, 0] > 0.4) + 0.5 * x[:, 1]


def test_sdr_choice_on_a_hand_example() -> None:
    x = np.array([[1, 0], [2, 1], [3, 0], [4, 1], [5, 0], [6, 1]], dtype=np.float64)
    y = np.array([1, 1, 1, 5, 5, 6], dtype=np.float64)
    # sd(all) = sqrt(173/36); the cut between 3 and 4 leaves sd 0 and sqrt(2/9).
    want = math.sqrt(173 / 36) - 0.5 * math.sqrt(2 / 9)
    assert math.isclose(sdr(y[:3], y[3:]), want, rel_tol=1e-12)
    # Other cuts on x0, by hand: after 2 values 0.91, after 4 values 0.87, after 5 0.56.
    assert sdr(y[:2], y[2:]) < want and sdr(y[:4], y[4:]) < want
    f, t, best = best_split(x, y, min_leaf=1)
    assert (f, t) == (0, 3.5)
    assert math.isclose(best, want, rel_tol=1e-9)
    # With 3 rows required per side the same cut is the only one left on x0; on x1 the
    # single cut (0 | 1) reduces less.
    assert best_split(x, y, min_leaf=3)[:2] == (0, 3.5)
    assert best_split(x, y, min_leaf=4) is None


def test_m5_error_estimate() -> None:
    assert error_factor(10, 2) == 12 / 8
    assert error_factor(2, 2) == 10.0


def test_piecewise_linear_function_is_recovered_with_the_right_split() -> None:
    rng = np.random.default_rng(0)
    x = rng.random((600, 2))
    tree = M5Tree(rng=rng)
    tree.fit(x, _step_plane(x))
    root = tree.root
    assert root is not None and root.feature == 0 and abs(root.threshold - 0.4) < 0.01
    assert tree.n_leaves == 2
    for leaf in (root.left, root.right):
        assert np.allclose(leaf.coef[:2], [1.0, 0.5], atol=1e-4)
    xt = rng.random((2000, 2))
    yt = _step_plane(xt)
    err = np.abs(tree.predict_many(xt) - yt)
    # Smoothing blends in the root's single plane (weight 15 / (n_leaf + 15), ~4-6%):
    assert err.mean() < 0.05
    # Without smoothing the two leaf planes are exact.
    plain = M5Tree(smooth_k=0.0)
    plain.fit(x, _step_plane(x))
    assert plain.n_leaves == 2
    assert np.abs(plain.predict_many(xt) - yt).mean() < 1e-4


def test_linear_function_prunes_to_one_leaf() -> None:
    rng = np.random.default_rng(1)
    x = rng.random((400, 3)) * [1.0, 10.0, 0.01]
    y = 1.0 + 2.0 * x[:, 0] - 0.3 * x[:, 1] + 50.0 * x[:, 2]
    tree = M5Tree(rng=rng)
    tree.fit(x, y)
    assert tree.n_leaves == 1 and tree.root is not None and tree.root.is_leaf
    assert np.allclose(tree.root.coef, [2.0, -0.3, 50.0, 1.0], rtol=1e-4, atol=1e-4)
    xt = rng.random((100, 3)) * [1.0, 10.0, 0.01]
    yt = 1.0 + 2.0 * xt[:, 0] - 0.3 * xt[:, 1] + 50.0 * xt[:, 2]
    assert np.abs(tree.predict_many(xt) - yt).max() < 1e-4


def test_smoothing_formula_on_hand_arrays() -> None:
    # root: x0 <= 0.5 ? node 1 : node 4; node 1: x0 <= 0.2 ? node 2 : node 3.
    # Models q(x) = a x0 + b: root 2x+1, node1 -x+4, node2 3, node3 10x, node4 x-1.
    arrays = M5Trees(
        tree_root=np.array([0], dtype=np.int32),
        nodes=M5Nodes(
            feature=np.array([0, 0, -1, -1, -1], dtype=np.int32),
            threshold=np.array([0.5, 0.2, 0.0, 0.0, 0.0]),
            left=np.array([1, 2, -1, -1, -1], dtype=np.int32),
            right=np.array([4, 3, -1, -1, -1], dtype=np.int32),
            coef=np.array([[2.0, 1.0], [-1.0, 4.0], [0.0, 3.0], [10.0, 0.0], [1.0, -1.0]]),
            count=np.array([40, 30, 5, 25, 10], dtype=np.int64),
        ),
        smooth_k=15.0,
    )
    x = 0.1
    # Bottom-up, p' = (n p + k q) / (n + k) with n the rows of the node below:
    p = 3.0  # leaf 2
    p = (5 * p + 15 * (-x + 4)) / (5 + 15)  # at node 1
    p = (30 * p + 15 * (2 * x + 1)) / (30 + 15)  # at the root
    assert math.isclose(p, (30 * (15 + 15 * 3.9) / 20 + 15 * 1.2) / 45)
    assert math.isclose(_first_tree(arrays, np.array([x])), p, rel_tol=1e-14)
    # Right branch, one level: leaf 4 under the root.
    x = 0.9
    want = (10 * (x - 1) + 15 * (2 * x + 1)) / 25
    assert math.isclose(_first_tree(arrays, np.array([x])), want, rel_tol=1e-14)
    # k = 0: the leaf's model alone.
    plain = arrays._replace(smooth_k=0.0)
    assert _first_tree(plain, np.array([0.3])) == 10 * 0.3
    # The same formula holds for a fitted tree's Python prediction.
    rng = np.random.default_rng(2)
    xs = rng.random((300, 1))
    tree = M5Tree(rng=rng)
    tree.fit(xs, np.sin(6 * xs[:, 0]))
    q = np.array([0.37])
    path = [tree.root]
    while not path[-1].is_leaf:
        nd = path[-1]
        path.append(nd.left if q[0] <= nd.threshold else nd.right)
    p = path[-1].coef @ np.r_[q, 1.0]
    for parent, child in zip(path[-2::-1], path[:0:-1], strict=True):
        p = (child.count * p + 15 * (parent.coef @ np.r_[q, 1.0])) / (child.count + 15)
    assert len(path) >= 3
    assert math.isclose(tree.predict(q), p, rel_tol=1e-12)


def test_jitted_prediction_equals_a_python_walk() -> None:
    rng = np.random.default_rng(3)
    x = rng.random((500, 3))
    y = np.sin(4 * x[:, 0]) * (x[:, 1] > 0.3) + x[:, 2] ** 2 + rng.normal(0, 0.05, 500)
    for options in ({}, {"leaf_features": "all"}, {"smooth_k": 0.0}):
        tree = M5Tree(skip_prob=0.2, rng=rng, **options)
        tree.fit(x, y)
        assert tree.to_arrays().nodes.feature.size > 3
        queries = rng.uniform(-0.5, 1.5, size=(300, 3))  # on and off the data
        python = np.array([_python_walk(tree, q) for q in queries])
        jitted = np.array([tree.predict(q) for q in queries])
        assert np.array_equal(python, jitted)
        assert np.array_equal(tree.predict_many(queries), python)
    forest = M5Forest(seed=4)
    forest.add_batch(x, y)
    for q in queries[:50]:
        preds = [_python_walk(t, q) for t in forest.trees if t.root is not None]
        assert forest.tree_predictions(q).tolist() == preds
        mean = sum(preds) / len(preds)
        std = math.sqrt(sum((p - mean) * (p - mean) for p in preds) / len(preds))
        assert forest.predict(q) == (mean, std)


def test_arrays_round_trip_and_validation() -> None:
    rng = np.random.default_rng(5)
    x = rng.random((200, 2))
    tree = M5Tree(rng=rng)
    tree.fit(x, np.abs(x[:, 0] - 0.5) + x[:, 1])
    arrays = tree.to_arrays()
    back = M5Trees.from_dict(arrays.to_dict(), n_inputs=2)
    q = np.array([0.3, 0.7])
    assert _first_tree(back, q) == tree.predict(q)
    bad = arrays.to_dict()
    bad["left"] = bad["left"].copy()
    bad["left"][0] = 0  # a child that is not after its parent
    with pytest.raises(ValueError, match="preorder"):
        M5Trees.from_dict(bad)
    with pytest.raises(ValueError, match="inputs"):
        M5Trees.from_dict(arrays.to_dict(), n_inputs=3)
    forest = M5Forest(n_trees=3, seed=0)
    forest.add_batch(x, x[:, 0])
    fa = M5Trees.from_dict(forest.to_arrays().to_dict(), n_inputs=2)
    assert m5_forest_predict(fa, q) == forest.predict(q)
    with pytest.raises(ValueError, match="finite"):
        tree.fit(np.array([[np.nan, 0.0]]), np.array([1.0]))
    assert M5Tree().predict([0.0, 1.0]) == 0.0
    assert M5Forest(seed=0).predict([0.0]) == (0.0, 0.0)


def test_forest_spread_is_larger_off_the_data() -> None:
    rng = np.random.default_rng(6)
    x = rng.random((400, 1))
    y = np.sin(5 * x[:, 0]) + rng.normal(0, 0.05, 400)
    forest = M5Forest(seed=7)
    forest.add_batch(x, y)
    _, on = forest.predict_many(rng.random((200, 1)))
    _, off = forest.predict_many(rng.uniform(2.0, 3.0, size=(200, 1)))
    # On the data the trees agree to about the noise (0.05); beyond it their (smoothed)
    # linear models extrapolate apart.
    assert on.mean() < 0.05
    assert off.mean() > 3 * on.mean()


def test_forest_bagging() -> None:
    forest = M5Forest(n_trees=5, bag_prob=0.55, seed=0)
    bags = forest.draw_bags(5000)
    assert bags.any(axis=1).all()
    p = 0.55 + 0.45**5 / 5
    assert np.all(np.abs(bags.mean(axis=0) - p) < 4 * math.sqrt(p * (1 - p) / 5000))


def test_incremental_add_converges_to_the_batch_fit() -> None:
    rng = np.random.default_rng(8)
    n = 800
    x = rng.random((n, 2))

    def f(a: np.ndarray) -> np.ndarray:
        return np.where(a[:, 0] > 0.6, 2.0 - a[:, 1], np.sin(4 * a[:, 0]) + a[:, 1])

    y = f(x) + rng.normal(0, 0.02, n)
    xt = rng.random((2000, 2))
    inc = M5Tree(rng=np.random.default_rng(9))
    errs = []
    for i in range(n):
        inc.add(x[i], y[i])
        if i + 1 in (100, 400, n):
            errs.append(np.abs(inc.predict_many(xt) - f(xt)).mean())
    batch = M5Tree(rng=np.random.default_rng(9))
    batch.fit(x, y)
    batch_err = np.abs(batch.predict_many(xt) - f(xt)).mean()
    assert errs[0] > errs[-1]  # it learns
    assert errs[-1] < 1.3 * batch_err + 0.005
    assert inc.full_builds < 40  # O(log n) full builds, not one per row
    assert inc.local_builds > 0  # surprising rows regrew their leaf in between
    # add_batch of the same data gives the batch tree (one full build).
    both = M5Tree(rng=np.random.default_rng(9))
    both.add_batch(x, y)
    assert np.array_equal(both.predict_many(xt), batch.predict_many(xt))


def _mountaincar(n: int, seed: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """n random one-step transitions: inputs (position, velocity, action one-hot), the
    velocity change, and whether the step hit the wall or the speed limit."""
    env = MountainCar(seed=seed)
    rng = np.random.default_rng(seed)
    xs, dv, event = [], [], []
    for _ in range(n):
        s, _ = env.reset()
        a = int(rng.integers(3))
        s2, *_ = env.step(a)
        xs.append(np.r_[s, np.eye(3)[a]])
        dv.append(s2[1] - s[1])
        event.append(s2[0] <= -1.2 or abs(s2[1]) >= 0.07)
    return np.array(xs), np.array(dv), np.array(event)


def test_mountaincar_velocity_change() -> None:
    x, dv, _ = _mountaincar(2000, 0)
    xt, dvt, event = _mountaincar(2000, 1)
    forest = M5Forest(seed=0)
    forest.add_batch(x, dv)
    mean, std = forest.predict_many(xt)
    err = np.abs(mean - dvt)
    # The action noise alone (uniform +-0.0005) costs 0.00025 mean absolute error.
    assert err[~event].mean() < 5e-4
    assert err.mean() < 0.4 * np.abs(dvt - dv.mean()).mean()
    # Wall hits and speed-limit clips (a few %) are where the trees disagree.
    assert std[event].mean() > 5 * std[~event].mean()
