"""TEXPLORE's forest inference, jitted once for everyone: the learner's M5 trees, the
snapshot's predictions and samples, and the planners' model queries all walk the trees here.

The kernels read the named views of :mod:`shared.forest.format` (:class:`ForestArrays` for a
snapshot, :class:`M5Trees` for one output's M5 forest). An output's distribution is either
C4.5's (each tree's leaf distribution, averaged, outcomes within the output's tolerance
merged) or M5's (each non-empty tree's smoothed prediction, equally likely); its
disagreement is the trees' mean total-variation distance to the average (C4.5) or their
population std over the output's range, capped at 1 (M5).

M5 smoothing (Quinlan 1992) going up from the leaf is ``p' = (n p + k q) / (n + k)`` with q
the model at the node and n the rows of the child below; :func:`m5_tree_predict`
accumulates the same sum top-down (``acc += w k/(n+k) q; w *= n/(n+k)``, then
``acc + w q_leaf``).

:func:`predict`, :func:`sample` and :func:`novelty` are the Python entry points on a
:class:`ForestSnapshot`.
"""

from __future__ import annotations

from typing import Any, NamedTuple

import numpy as np

from shared.forest.format import KIND_M5, ForestSnapshot
from shared.kernels import kernel
from shared.relation_kernel import RelationArrays, relation_inputs

NO_DATA_REWARD = -0.001  # a model with no reward data predicts this (and self-transitions)


class Prediction(NamedTuple):
    """The averaged model's answer for one (state, action[, history])."""

    values: list[np.ndarray]  # per feature: possible next values (sorted)
    probs: list[np.ndarray]  # per feature: their probabilities
    reward: float  # expected reward
    term_prob: float  # probability the step ends the task
    disagreement: float  # trees' disagreement summed over all outputs (0 when they agree)
    confidence: float  # 1 - disagreement averaged over features, reward, termination


# -- inputs -----------------------------------------------------------------------------------


@kernel
def encode_input(state, action, history, num_actions, n_hist, relations):
    """State, action one-hot, ``n_hist`` past actions one-hot (missing ones all-zero), then
    the state's ``relations`` (0/1, one per relation input; empty: none)."""
    dim = state.size
    base = dim + num_actions * (1 + n_hist)
    x = np.zeros(base + relations.size)
    x[:dim] = state
    x[dim + action] = 1.0
    for k in range(min(n_hist, history.size)):
        h = history[k]
        if 0 <= h < num_actions:
            x[dim + num_actions * (1 + k) + h] = 1.0
    x[base:] = relations
    return x


# -- M5 -----------------------------------------------------------------------------------


@kernel
def _m5_node_model(coef, node, x):
    d = coef.shape[1] - 1
    q = coef[node, d]
    for j in range(d):
        q += coef[node, j] * x[j]
    return q


@kernel
def m5_tree_predict(nodes, root, smooth_k, x):
    """Smoothed prediction at ``x`` of the M5 tree rooted at node ``root`` of ``nodes``
    (an :class:`M5Nodes`); 0.0 when ``root`` < 0 (a tree with no data)."""
    if root < 0:
        return 0.0
    # Members read once: a member read in a loop costs a reference count each time.
    feature, threshold, left, right = nodes.feature, nodes.threshold, nodes.left, nodes.right
    coef, count = nodes.coef, nodes.count
    node = root
    acc = 0.0
    w = 1.0
    while feature[node] >= 0:
        child = left[node] if x[feature[node]] <= threshold[node] else right[node]
        if smooth_k > 0.0:
            nc = float(count[child])
            acc += w * (smooth_k / (nc + smooth_k)) * _m5_node_model(coef, node, x)
            w = w * (nc / (nc + smooth_k))
        node = child
    return acc + w * _m5_node_model(coef, node, x)


@kernel
def m5_tree_predictions(nodes, roots, smooth_k, x, out):
    """Each non-empty tree's prediction (``roots[t]`` >= 0), in tree order, into ``out``;
    returns how many."""
    m = 0
    for t in range(roots.size):
        if roots[t] >= 0:
            out[m] = m5_tree_predict(nodes, roots[t], smooth_k, x)
            m += 1
    return m


@kernel
def m5_forest_predict(trees, x):
    """(mean, population std) of an :class:`M5Trees`' non-empty trees at ``x``; (0.0, 0.0)
    when every tree is empty."""
    preds = np.empty(trees.tree_root.size)
    m = m5_tree_predictions(trees.nodes, trees.tree_root, trees.smooth_k, x, preds)
    if m == 0:
        return 0.0, 0.0
    s = 0.0
    for i in range(m):
        s += preds[i]
    mean = s / m
    v = 0.0
    for i in range(m):
        v += (preds[i] - mean) * (preds[i] - mean)
    return mean, np.sqrt(v / m)


@kernel
def m5_forest_predict_many(trees, xs):
    """:func:`m5_forest_predict` for every row of ``xs``: (means, stds)."""
    means = np.empty(xs.shape[0])
    stds = np.empty(xs.shape[0])
    for i in range(xs.shape[0]):
        means[i], stds[i] = m5_forest_predict(trees, xs[i])
    return means, stds


@kernel
def m5_distribution(nodes, roots, smooth_k, value_range, x, buf_v, buf_p):
    """An M5 output (its trees' ``roots`` in ``nodes``): the non-empty trees' predictions
    (sorted) as equally likely outcomes into ``buf_v/buf_p``; returns (n, disagreement =
    std / ``value_range``, at most 1)."""
    m = m5_tree_predictions(nodes, roots, smooth_k, x, buf_v)
    if m == 0:
        return 0, 0.0
    buf_v[:m] = np.sort(buf_v[:m])
    mean = 0.0
    for i in range(m):
        buf_p[i] = 1.0 / m
        mean += buf_v[i]
    mean /= m
    var = 0.0
    for i in range(m):
        var += (buf_v[i] - mean) * (buf_v[i] - mean)
    return m, min(np.sqrt(var / m) / value_range, 1.0)


# -- C4.5 -----------------------------------------------------------------------------------


@kernel
def c45_leaf(nodes, node, x):
    """Leaf index reached by input ``x`` from node ``node`` of ``nodes`` (a
    :class:`C45Nodes`)."""
    feature, kind, threshold, leaf = nodes.feature, nodes.kind, nodes.threshold, nodes.leaf
    true, false = nodes.true, nodes.false
    while leaf[node] < 0:
        v = x[feature[node]]
        t = threshold[node]
        ok = v > t if kind[node] == 0 else v == t
        node = true[node] if ok else false[node]
    return leaf[node]


@kernel
def c45_distribution(nodes, roots, tol, x, buf_v, buf_p):
    """Averaged distribution of a C4.5 output (its trees' ``roots`` in ``nodes``, values
    within ``tol`` merged) into ``buf_v/buf_p`` (sorted values); returns (number of
    outcomes, disagreement). 0 outcomes: every tree is empty.

    Disagreement: the mean over trees of the total-variation distance between a tree's
    distribution and the average (0 when all trees agree, at most 1).
    """
    leaf_start, leaf_values, leaf_probs = nodes.leaf_start, nodes.leaf_values, nodes.leaf_probs
    n_trees = roots.size
    leaves = np.empty(n_trees, dtype=np.int64)
    m = 0
    for t in range(n_trees):
        r = roots[t]
        if r >= 0:
            leaves[m] = c45_leaf(nodes, r, x)
            m += 1
    if m == 0:
        return 0, 0.0
    # Gather, sort by value, merge values within tolerance.
    total = 0
    for j in range(m):
        total += leaf_start[leaves[j] + 1] - leaf_start[leaves[j]]
    gv = np.empty(total)
    gp = np.empty(total)
    gt = np.empty(total, dtype=np.int64)
    k = 0
    for j in range(m):
        lf = leaves[j]
        for q in range(leaf_start[lf], leaf_start[lf + 1]):
            gv[k] = leaf_values[q]
            gp[k] = leaf_probs[q]
            gt[k] = j
            k += 1
    order = np.argsort(gv, kind="mergesort")
    per_tree = np.zeros((m, total))
    n = 0
    for q in range(total):
        i = order[q]
        if n == 0 or gv[i] - buf_v[n - 1] > tol:
            buf_v[n] = gv[i]
            buf_p[n] = 0.0
            n += 1
        buf_p[n - 1] += gp[i] / m
        per_tree[gt[i], n - 1] += gp[i]
    dis = 0.0
    for j in range(m):
        tv = 0.0
        for q in range(n):
            tv += abs(per_tree[j, q] - buf_p[q])
        dis += 0.5 * tv
    return n, dis / m


# -- any output -------------------------------------------------------------------------------


# The two entry points are inlined where they are called: a call passing the whole forest
# by value costs more than their work.
@kernel(inline="always")
def output_distribution(forest, out, x, buf_v, buf_p):
    """Distribution of output ``out`` (C4.5 or M5 by ``output_kind``), see
    :func:`c45_distribution` and :func:`m5_distribution`."""
    if forest.output_kind[out] == KIND_M5:
        return m5_distribution(forest.m5, forest.m5_root[out], forest.m5_smooth_k[out],
                               forest.m5_range[out], x, buf_v, buf_p)
    return c45_distribution(forest.c45, forest.c45_root[out], forest.output_tol[out], x,
                            buf_v, buf_p)


@kernel(inline="always")
def output_mean(forest, out, x, buf_v, buf_p, empty):
    """Expected value of output ``out`` (``empty`` when no tree has data) and the trees'
    disagreement, as :func:`output_distribution` gives it."""
    n, dis = output_distribution(forest, out, x, buf_v, buf_p)
    if n == 0:
        return empty, dis
    mean = 0.0
    for q in range(n):
        mean += buf_v[q] * buf_p[q]
    return mean, dis


# -- real experience --------------------------------------------------------------------------


@kernel
def novelty_distance(state, action, visit_states, visit_start, lows, highs):
    """L1 distance (each feature over its range) from ``state`` to the nearest real state
    where ``action`` was taken; the largest possible distance if it never was."""
    dim = state.size
    best = 0.0
    for i in range(dim):
        if highs[i] > lows[i]:
            best += 1.0
    a0 = visit_start[action]
    a1 = visit_start[action + 1]
    for q in range(a0, a1):
        d = 0.0
        for i in range(dim):
            span = highs[i] - lows[i]
            if span > 0:
                d += abs(state[i] - visit_states[q, i]) / span
        if d < best:
            best = d
    return best


@kernel
def visit_stats(key, action, visit_keys, visit_start, visit_counts, visit_rewards,
                visit_terms):
    """(experiences, reward sum, termination sum) of (a state with ``key``, ``action``);
    ``visit_keys`` holds one key per row of ``visit_states`` (the planner's state key)."""
    n = 0
    r = 0.0
    t = 0.0
    for q in range(visit_start[action], visit_start[action + 1]):
        if visit_keys[q] == key:
            n += visit_counts[q]
            r += visit_rewards[q]
            t += visit_terms[q]
    return n, r, t


# -- sampling ---------------------------------------------------------------------------------


@kernel
def _draw(values, probs, n):
    u = np.random.random()
    acc = 0.0
    for q in range(n):
        acc += probs[q]
        if u < acc:
            return values[q]
    return values[n - 1]


@kernel
def sample_step(forest, state, x, out, buf_v, buf_p):
    """Sample termination then each feature into ``out``; returns (expected reward, term)."""
    dim = forest.dim
    reward, _ = output_mean(forest, dim, x, buf_v, buf_p, NO_DATA_REWARD)
    term = False
    if forest.episodic:
        p, _ = output_mean(forest, dim + 1, x, buf_v, buf_p, np.nan)
        if not np.isnan(p):  # no data: no draw, so the generator's stream is as it was
            term = np.random.random() < p
    if forest.joint_output >= 0:  # one draw of the whole change
        n, _ = output_distribution(forest, forest.joint_output, x, buf_v, buf_p)
        if n == 0:
            out[:] = state
        else:
            row = forest.joint_vectors[int(_draw(buf_v, buf_p, n))]
            for f in range(dim):
                out[f] = state[f] + row[f] if forest.relative else row[f]
        return reward, term
    for f in range(dim):
        n, _ = output_distribution(forest, f, x, buf_v, buf_p)
        if n == 0:
            out[f] = state[f]
        else:
            v = _draw(buf_v, buf_p, n)
            out[f] = state[f] + v if forest.relative else v
    return reward, term


@kernel
def seed_sampler(seed):
    """Seed numba's generator used by the jitted samplers and the planner."""
    np.random.seed(seed)


# -- Python entry points on a snapshot --------------------------------------------------------


def encode(snap: ForestSnapshot, state: Any, action: int, history: Any = (),
           relations: RelationArrays | None = None) -> np.ndarray:
    """The trees' input for (``state``, ``action``, the last actions ``history``);
    ``relations`` the env's, compiled, when the trees take them (``snap.relations`` > 0)."""
    s = np.asarray(state, dtype=np.float64)
    bits = np.zeros(0) if relations is None or not snap.relations else \
        relation_inputs(relations, s)
    if bits.size != snap.relations:
        raise ValueError(f"the model's trees take {snap.relations} relation inputs; give the "
                         f"env's relations (got {bits.size})")
    return encode_input(s, int(action), np.asarray(history, dtype=np.int64), snap.num_actions,
                        snap.history, bits)


def predict(snap: ForestSnapshot, state: Any, action: int, history: Any = (),
            relations: RelationArrays | None = None) -> Prediction:
    """The averaged model's distribution of the next state, expected reward and
    termination, and the trees' disagreement (``relations``: see :func:`encode`)."""
    s = np.asarray(state, dtype=np.float64)
    forest = snap.arrays(relations)
    x = encode(snap, s, action, history, relations)
    buf_v = np.empty(forest.max_outcomes)
    buf_p = np.empty(forest.max_outcomes)
    dim = snap.dim
    values, probs = [], []
    dis_sum = 0.0
    if snap.joint:
        k, dis = output_distribution(forest, snap.joint_output, x, buf_v, buf_p)
        # The same disagreement for each feature, so sums and means keep their scale.
        dis_sum += dis * dim
        assert snap.joint_vectors is not None  # a joint snapshot carries its vectors
        rows = snap.joint_vectors[buf_v[:k].astype(np.int64)]
        for f in range(dim):
            if k == 0:
                values.append(np.array([s[f]]))
                probs.append(np.array([1.0]))
                continue
            v = rows[:, f] + (s[f] if snap.relative else 0.0)
            uniq, inv = np.unique(v, return_inverse=True)
            values.append(uniq)
            probs.append(np.bincount(inv, weights=buf_p[:k], minlength=uniq.size))
    for f in range(dim if snap.joint else 0, dim):  # per-feature outputs
        k, dis = output_distribution(forest, f, x, buf_v, buf_p)
        dis_sum += dis
        if k == 0:  # no data: the feature stays put
            values.append(np.array([s[f]]))
            probs.append(np.array([1.0]))
            continue
        v = buf_v[:k] + (s[f] if snap.relative else 0.0)
        values.append(v.copy())
        probs.append(buf_p[:k].copy())
    k, dis = output_distribution(forest, dim, x, buf_v, buf_p)
    dis_sum += dis
    reward = float(buf_v[:k] @ buf_p[:k]) if k else NO_DATA_REWARD
    term, dis_t = 0.0, 0.0
    if snap.episodic:
        k, dis_t = output_distribution(forest, dim + 1, x, buf_v, buf_p)
        term = min(max(float(buf_v[:k] @ buf_p[:k]), 0.0), 1.0) if k else 0.0
    dis_sum += dis_t
    n_measures = dim + 1 + int(snap.episodic)
    return Prediction(values, probs, reward, term, dis_sum, 1.0 - dis_sum / n_measures)


def novelty(snap: ForestSnapshot, state: Any, action: int) -> float:
    """L1 distance (each feature over its range) to the nearest real state where ``action``
    was taken; the largest possible distance if it never was."""
    return float(novelty_distance(np.asarray(state, dtype=np.float64), int(action),
                                  snap.visit_states, snap.visit_start, snap.lows, snap.highs))


def sample(snap: ForestSnapshot, state: Any, action: int, history: Any = (),
           relations: RelationArrays | None = None) -> tuple[np.ndarray, float, bool]:
    """One sampled (next state, expected reward, terminal) from the averaged model (numba's
    generator; seed it with :func:`seed_sampler`; ``relations``: see :func:`encode`)."""
    s = np.asarray(state, dtype=np.float64)
    forest = snap.arrays(relations)
    x = encode(snap, s, action, history, relations)
    out = np.empty(snap.dim)
    r, term = sample_step(forest, s, x, out, np.empty(forest.max_outcomes),
                          np.empty(forest.max_outcomes))
    return out, float(r), bool(term)

