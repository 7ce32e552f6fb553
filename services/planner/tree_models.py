"""Single trees of a TEXPLORE forest as models of their own.

The forest's trees are its samples of the model: each output's trees were grown on
different bags of the experience, so where they disagree the data leave the model open.
Two explorations plan on those samples rather than on their average:

- sampled (Bayesian-DP-like): per output one tree, drawn at the start of each episode and
  planned on for the whole episode (:func:`draw_trees`, :func:`one_tree_per_output`);
- optimistic (BOSS-like): tree k of every output taken together as model k, and at each
  rollout step the model whose outcome is worth the most (the planner's
  ``_optimistic_outcome``, reading single trees through :func:`tree_distribution`).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from shared.forest.format import KIND_M5, ForestArrays
from shared.kernels import kernel

MODELS = ("average", "sampled", "optimistic")


def draw_trees(seed: int, episode: int, outputs: int, n_trees: int) -> np.ndarray:
    """Per output a tree index, uniform, from a generator keyed by (``seed``, ``episode``):
    the same episode draws the same trees however often it is asked, in real time or
    budgeted, on the bus or in one process."""
    rng = np.random.default_rng([seed & 0xFFFFFFFF, max(int(episode), 0)])
    return rng.integers(n_trees, size=outputs)


def _roots(forest: ForestArrays, out: int) -> np.ndarray:
    return forest.m5_root[out] if forest.output_kind[out] == KIND_M5 else forest.c45_root[out]


def one_tree_per_output(forest: ForestArrays, choice: np.ndarray) -> ForestArrays:
    """``forest`` with, per output ``o``, only tree ``choice[o]`` left (the others emptied),
    so every query of the forest answers with that tree's prediction alone. Where the drawn
    tree is empty (no data in its bag) the next non-empty one in tree order stands in; an
    output with no data at all stays as it is."""
    c45_root, m5_root = forest.c45_root.copy(), forest.m5_root.copy()
    n_trees = c45_root.shape[1]
    for out in range(c45_root.shape[0]):
        roots = _roots(forest, out)
        pick = next((k % n_trees for k in range(int(choice[out]), int(choice[out]) + n_trees)
                     if roots[k % n_trees] >= 0), None)
        if pick is None:
            continue
        kept = m5_root if forest.output_kind[out] == KIND_M5 else c45_root
        kept[out, :] = -1
        kept[out, pick] = roots[pick]
    return forest._replace(c45_root=c45_root, m5_root=m5_root)


class TreeView(NamedTuple):
    """A forest's trees as flat arrays, for queries of one tree at a time inside the
    rollout loop: a member of the nested :class:`ForestArrays` read there costs a reference
    count per array of the member, more than the tree walk itself."""

    output_kind: np.ndarray
    c45_root: np.ndarray
    m5_root: np.ndarray
    m5_smooth_k: np.ndarray
    c_feature: np.ndarray
    c_kind: np.ndarray
    c_threshold: np.ndarray
    c_true: np.ndarray
    c_false: np.ndarray
    c_leaf: np.ndarray
    c_leaf_start: np.ndarray
    c_leaf_values: np.ndarray
    c_leaf_probs: np.ndarray
    m_feature: np.ndarray
    m_threshold: np.ndarray
    m_left: np.ndarray
    m_right: np.ndarray
    m_coef: np.ndarray
    m_count: np.ndarray


def tree_view(forest: ForestArrays) -> TreeView:
    c, m = forest.c45, forest.m5
    return TreeView(forest.output_kind, forest.c45_root, forest.m5_root, forest.m5_smooth_k,
                    c.feature, c.kind, c.threshold, c.true, c.false, c.leaf, c.leaf_start,
                    c.leaf_values, c.leaf_probs, m.feature, m.threshold, m.left, m.right,
                    m.coef, m.count)


@kernel(inline="always")
def _m5_predict(view, root, smooth_k, x):
    """:func:`shared.forest.inference.m5_tree_predict` on a :class:`TreeView`."""
    feature, threshold, left, right = view.m_feature, view.m_threshold, view.m_left, view.m_right
    coef, count = view.m_coef, view.m_count
    d = coef.shape[1] - 1
    node = root
    acc = 0.0
    w = 1.0
    while feature[node] >= 0:
        child = left[node] if x[feature[node]] <= threshold[node] else right[node]
        if smooth_k > 0.0:
            q = coef[node, d]
            for j in range(d):
                q += coef[node, j] * x[j]
            nc = float(count[child])
            acc += w * (smooth_k / (nc + smooth_k)) * q
            w = w * (nc / (nc + smooth_k))
        node = child
    q = coef[node, d]
    for j in range(d):
        q += coef[node, j] * x[j]
    return acc + w * q


@kernel(inline="always")
def _c45_leaf(view, node, x):
    """:func:`shared.forest.inference.c45_leaf` on a :class:`TreeView`."""
    feature, kind, threshold, leaf = view.c_feature, view.c_kind, view.c_threshold, view.c_leaf
    true, false = view.c_true, view.c_false
    while leaf[node] < 0:
        v = x[feature[node]]
        t = threshold[node]
        ok = v > t if kind[node] == 0 else v == t
        node = true[node] if ok else false[node]
    return leaf[node]


@kernel(inline="always")
def tree_distribution(view, out, k, x, buf_v, buf_p):
    """Tree ``k``'s distribution of output ``out`` at input ``x`` into ``buf_v/buf_p``: a C4.5
    tree's leaf, an M5 tree's prediction as its one outcome. Returns the number of outcomes,
    0 when the tree is empty."""
    if view.output_kind[out] == KIND_M5:
        root = view.m5_root[out, k]
        if root < 0:
            return 0
        buf_v[0] = _m5_predict(view, root, view.m5_smooth_k[out], x)
        buf_p[0] = 1.0
        return 1
    root = view.c45_root[out, k]
    if root < 0:
        return 0
    leaf = _c45_leaf(view, root, x)
    leaf_start, values, probs = view.c_leaf_start, view.c_leaf_values, view.c_leaf_probs
    start = leaf_start[leaf]
    n = leaf_start[leaf + 1] - start
    for q in range(n):
        buf_v[q] = values[start + q]
        buf_p[q] = probs[start + q]
    return n


@kernel(inline="always")
def tree_mean(view, out, k, x, buf_v, buf_p):
    """(expected value of output ``out`` by tree ``k``, whether the tree has data)."""
    n = tree_distribution(view, out, k, x, buf_v, buf_p)
    mean = 0.0
    for q in range(n):
        mean += buf_v[q] * buf_p[q]
    return mean, n > 0


@kernel(inline="always")
def draw_index(cum_or_probs, n, u, cumulative):
    """The outcome a uniform ``u`` falls on: among ``n`` probabilities, or ``n`` cumulative
    probabilities when ``cumulative``."""
    acc = 0.0
    for q in range(n - 1):
        acc = cum_or_probs[q] if cumulative else acc + cum_or_probs[q]
        if u < acc:
            return q
    return n - 1
