"""A C4.5-style classification tree over a shared, growing experience table.

The tree never owns data: callers pass the input matrix ``x`` (one row per experience) and
the class ids ``y`` (int, one per row). Only the leaves keep row indices (each row is in
exactly one leaf); an inner node's rows are its leaves' (:func:`subtree_rows`), gathered when
a rebuild or shrinkage needs them. Keeping them at every node on the path, as the
reference does, held each row once per level: most of the learner's growth with its
experiences.

Candidate tests at a node, for every input and every distinct value ``v`` seen there except
the largest: ``x > v`` and ``x == v`` (no ``==`` for the smallest value, where it would equal
``x <= v``). Each candidate is skipped with probability ``skip_prob`` at every (re)build; the
highest gain ratio wins, exact ties broken at random; a node is a leaf when its outputs are
all equal or the best gain ratio is below ``min_gain_ratio``. With ``prefer_from`` k >= 0
an input numbered k or more (TEXPLORE's relation inputs, the last ones) wins an exact tie
against one below k: the two tests split the node's rows alike, and the relation's reading
of them is the one the env's description gives.

The split search and subtree building are jitted (numba): each input column is sorted once
per node and class counts are accumulated along the sorted order, so every threshold's gain
ratio costs O(classes). Randomness comes from a per-tree splitmix64 state, so a tree is
reproducible from its seed whatever else uses numpy's or numba's generators.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from shared.kernels import kernel

GT = 0  # test ``x[feature] > threshold``
EQ = 1  # test ``x[feature] == threshold``

MIN_GAIN_RATIO = 1e-4
REBUILD_BELOW = 0.75  # rebuild when the leaf gave the observed output less than this
_TIE_TOL = 1e-12
_NO_ROWS = np.empty(0, dtype=np.int64)  # an inner node's idx (its rows are its leaves')


# -- jitted core ----------------------------------------------------------------------------


@kernel
def _uniform(rng):
    """splitmix64 step on ``rng[0]``; a float in [0, 1)."""
    s = rng[0] + np.uint64(0x9E3779B97F4A7C15)
    rng[0] = s
    z = s
    z = (z ^ (z >> np.uint64(30))) * np.uint64(0xBF58476D1CE4E5B9)
    z = (z ^ (z >> np.uint64(27))) * np.uint64(0x94D049BB133111EB)
    z = z ^ (z >> np.uint64(31))
    return float(z >> np.uint64(11)) * (1.0 / 9007199254740992.0)


@kernel
def _entropy(counts, n):
    if n <= 0:
        return 0.0
    h = 0.0
    for c in counts:
        if c > 0:
            p = c / n
            h -= p * np.log2(p)
    return h


@kernel
def gain_ratio(true_counts, false_counts):
    """C4.5 gain ratio of a binary split given each side's class counts."""
    na = true_counts.sum()
    nb_ = false_counts.sum()
    n = na + nb_
    if na == 0 or nb_ == 0:
        return 0.0
    h = _entropy(true_counts + false_counts, n)
    gain = h - (na * _entropy(true_counts, na) + nb_ * _entropy(false_counts, nb_)) / n
    pa = na / n
    split_info = -(pa * np.log2(pa) + (1.0 - pa) * np.log2(1.0 - pa))
    return gain / split_info


@kernel
def _best_split(x, y, idx, lo, hi, n_classes, skip_prob, min_gain_ratio, rng, prefer_from):
    """Best test for rows ``idx[lo:hi]``: (feature, kind, threshold, ratio); feature -1 = leaf.
    Inputs from ``prefer_from`` on (< 0: none) win exact ties against the others."""
    n = hi - lo
    total = np.zeros(n_classes)
    for k in range(lo, hi):
        total[y[idx[k]]] += 1.0
    distinct = 0
    for c in range(n_classes):
        if total[c] > 0:
            distinct += 1
    if distinct < 2:
        return -1, 0, 0.0, 0.0
    d = x.shape[1]
    vals = np.empty(n)
    cls = np.empty(n, dtype=np.int64)
    below = np.zeros(n_classes)
    group = np.zeros(n_classes)
    best = -1.0
    bf, bk, bt = -1, 0, 0.0
    ties = 0
    for j in range(d):
        for k in range(n):
            vals[k] = x[idx[lo + k], j]
            cls[k] = y[idx[lo + k]]
        order = np.argsort(vals, kind="mergesort")
        below[:] = 0.0
        group[:] = 0.0
        first = True
        for q in range(n - 1):
            i = order[q]
            below[cls[i]] += 1.0
            group[cls[i]] += 1.0
            v = vals[i]
            if vals[order[q + 1]] == v:
                continue
            for kind in range(2):
                if kind == EQ and first:
                    continue
                if skip_prob > 0.0 and _uniform(rng) < skip_prob:
                    continue
                if kind == GT:
                    ratio = gain_ratio(total - below, below)
                else:
                    ratio = gain_ratio(group, total - group)
                if ratio > best + _TIE_TOL * max(1.0, abs(best)):
                    best, bf, bk, bt, ties = ratio, j, kind, v, 1
                elif ratio >= best - _TIE_TOL * max(1.0, abs(best)):
                    rank = 1 if 0 <= prefer_from <= j else 0
                    best_rank = 1 if 0 <= prefer_from <= bf else 0
                    if rank > best_rank:  # a preferred input ties the best plain one
                        bf, bk, bt, ties = j, kind, v, 1
                    elif rank == best_rank:
                        ties += 1
                        if _uniform(rng) * ties < 1.0:  # reservoir choice among exact ties
                            bf, bk, bt = j, kind, v
            first = False
            group[:] = 0.0
    if bf < 0 or best < min_gain_ratio:
        return -1, 0, 0.0, best
    return bf, bk, bt, best


@kernel
def best_split_rows(x, y, idx, n_classes, skip_prob, min_gain_ratio, rng, prefer_from):
    return _best_split(x, y, idx, 0, idx.size, n_classes, skip_prob, min_gain_ratio, rng,
                       prefer_from)


@kernel
def build_subtree(x, y, idx, n_classes, skip_prob, min_gain_ratio, rng, root_split,
                  prefer_from):
    """Grow a subtree over ``idx`` (its root's split given by ``root_split`` when its
    feature is >= 0, else searched). Returns flat arrays, node 0 the root:
    feature (-1 leaf), kind, threshold, true child, false child, row range (start, end) in
    the returned permutation of ``idx``, and per leaf its class counts (n_nodes x classes).
    """
    perm = idx.copy()
    n = idx.size
    cap = 2 * n + 1
    feat = np.full(cap, -1, dtype=np.int64)
    kind = np.zeros(cap, dtype=np.int64)
    thr = np.zeros(cap)
    tchild = np.full(cap, -1, dtype=np.int64)
    fchild = np.full(cap, -1, dtype=np.int64)
    start = np.zeros(cap, dtype=np.int64)
    end = np.zeros(cap, dtype=np.int64)
    start[0], end[0] = 0, n
    tmp = np.empty(n, dtype=np.int64)
    stack = np.empty(cap, dtype=np.int64)
    stack[0] = 0
    top = 1
    m = 1
    while top > 0:
        top -= 1
        node = stack[top]
        lo, hi = start[node], end[node]
        if node == 0 and root_split[0] >= 0:
            f, k, t = int(root_split[0]), int(root_split[1]), root_split[2]
        else:
            f, k, t, _ = _best_split(x, y, perm, lo, hi, n_classes, skip_prob,
                                     min_gain_ratio, rng, prefer_from)
        if f < 0:
            continue
        # Stable partition: rows passing the test first.
        a = 0
        for q in range(lo, hi):
            v = x[perm[q], f]
            if (v > t) if k == GT else (v == t):
                tmp[a] = perm[q]
                a += 1
        b = a
        for q in range(lo, hi):
            v = x[perm[q], f]
            if not ((v > t) if k == GT else (v == t)):
                tmp[b] = perm[q]
                b += 1
        perm[lo:hi] = tmp[:b]
        feat[node], kind[node], thr[node] = f, k, t
        tchild[node], fchild[node] = m, m + 1
        start[m], end[m] = lo, lo + a
        start[m + 1], end[m + 1] = lo + a, hi
        stack[top] = m + 1
        stack[top + 1] = m
        top += 2
        m += 2
    counts = np.zeros((m, n_classes), dtype=np.int64)
    for node in range(m):
        if feat[node] < 0:
            for q in range(start[node], end[node]):
                counts[node, y[perm[q]]] += 1
    return (feat[:m], kind[:m], thr[:m], tchild[:m], fchild[:m], start[:m], end[:m], perm,
            counts)


# -- Python tree ------------------------------------------------------------------------------


@dataclass(slots=True)
class Split:
    feature: int
    kind: int
    threshold: float
    gain_ratio: float


class Node:
    """A leaf (``split is None``: predicts ``classes`` with ``counts`` and holds its rows'
    indices ``idx``) or a test node whose ``true``/``false`` children take the rows
    passing/failing the test (its ``idx`` is empty: :func:`subtree_rows` gathers them)."""

    __slots__ = ("idx", "split", "true", "false", "classes", "counts")

    def __init__(self, idx: np.ndarray) -> None:
        self.idx = idx
        self.split: Split | None = None
        self.true: Node | None = None
        self.false: Node | None = None
        self.classes = np.empty(0, dtype=np.int64)
        self.counts = np.empty(0, dtype=np.int64)

    @property
    def is_leaf(self) -> bool:
        return self.split is None

    def passes(self, row: np.ndarray) -> bool:
        s = self.split
        assert s is not None
        v = row[s.feature]
        return bool(v > s.threshold) if s.kind == GT else bool(v == s.threshold)

    def prob_of(self, cls: int) -> float:
        total = int(self.counts.sum())
        if total == 0:
            return 0.0
        hit = self.counts[self.classes == cls]
        return float(hit[0]) / total if hit.size else 0.0


def new_rng_state(rng: np.random.Generator) -> np.ndarray:
    return np.array([rng.integers(0, 2**63)], dtype=np.uint64)


class C45Tree:
    """One incrementally rebuilt classification tree."""

    def __init__(
        self,
        skip_prob: float = 0.2,
        rng: np.random.Generator | None = None,
        min_gain_ratio: float = MIN_GAIN_RATIO,
        prefer_from: int = -1,
    ) -> None:
        if not 0.0 <= skip_prob < 1.0:
            raise ValueError(f"skip_prob must be in [0, 1), got {skip_prob}")
        self.skip_prob = skip_prob
        # inputs from this one on win exact ties (-1: none), see the module docstring
        self.prefer_from = int(prefer_from)
        self.min_gain_ratio = min_gain_ratio
        self.rng_state = new_rng_state(rng if rng is not None else np.random.default_rng())
        self.root: Node | None = None
        self.size = 0  # rows in the tree (the leaves' together)
        self.version = 0  # bumped whenever the tree's predictions may have changed
        # bumped when the nodes or a leaf's set of classes change; between bumps only the
        # counts of the leaves listed in ``dirty_leaves`` changed (for incremental flattening)
        self.shape_version = 0
        self.dirty_leaves: list[Node] = []
        self.rebuilds = 0

    @property
    def num_experiences(self) -> int:
        return self.size

    # -- building -------------------------------------------------------------------------

    def best_split(self, idx: np.ndarray, x: np.ndarray, y: np.ndarray) -> Split | None:
        f, k, t, r = best_split_rows(x, y, idx, int(y.max()) + 1, self.skip_prob,
                                     self.min_gain_ratio, self.rng_state, self.prefer_from)
        return None if f < 0 else Split(int(f), int(k), float(t), float(r))

    def _build(self, idx: np.ndarray, x: np.ndarray, y: np.ndarray,
               root_split: Split | None = None) -> Node:
        given = np.array([-1.0, 0.0, 0.0]) if root_split is None else \
            np.array([root_split.feature, root_split.kind, root_split.threshold], dtype=np.float64)
        feat, kind, thr, tch, fch, start, end, perm, counts = build_subtree(
            x, y, idx, int(y.max()) + 1, self.skip_prob, self.min_gain_ratio, self.rng_state,
            given, self.prefer_from)
        # A leaf's rows copied out of ``perm``, so that the permutation is freed.
        nodes = [Node(perm[start[k]:end[k]].copy() if feat[k] < 0 else _NO_ROWS)
                 for k in range(feat.size)]
        for k, node in enumerate(nodes):
            if feat[k] < 0:
                nz = np.nonzero(counts[k])[0]
                node.classes, node.counts = nz, counts[k, nz]
            else:
                node.split = Split(int(feat[k]), int(kind[k]), float(thr[k]), 0.0)
                node.true, node.false = nodes[tch[k]], nodes[fch[k]]
        return nodes[0]

    def fit(self, idx: np.ndarray, x: np.ndarray, y: np.ndarray) -> None:
        """Batch (re)build from the rows ``idx``."""
        idx = np.asarray(idx, dtype=np.int64)
        self.root = self._build(idx, x, y) if idx.size else None
        self.size = int(idx.size)
        self.version += 1
        self._shape_changed()
        self.rebuilds += 1

    def _shape_changed(self) -> None:
        self.shape_version += 1
        self.dirty_leaves = []

    def add(self, i: int, x: np.ndarray, y: np.ndarray) -> bool:
        """Absorb row ``i``; returns whether any part of the tree was rebuilt.

        The row joins every node on its path. If the leaf it reaches gave its class a
        probability below 0.75 (or the tree held at most one experience), the nodes on the
        path are rebuilt top-down: a node whose re-drawn best test is unchanged keeps its
        off-path child (whose data did not change) and the rebuild continues into the child
        on the path; the first node whose test changes is rebuilt with its whole subtree.
        """
        row = x[i]
        cls = int(y[i])
        if self.root is None:
            self.fit(np.array([i]), x, y)
            return True
        small = self.size <= 1
        path: list[Node] = []
        node = self.root
        while True:
            path.append(node)
            if node.is_leaf:
                break
            node = node.true if node.passes(row) else node.false  # type: ignore[assignment]
        leaf = path[-1]
        leaf.idx = np.append(leaf.idx, i)
        self.size += 1
        if not small and leaf.prob_of(cls) >= REBUILD_BELOW:
            # Right enough: only the leaf's counts change.
            if self._count_into(leaf, cls):
                self.dirty_leaves.append(leaf)
            else:
                self._shape_changed()
            self.version += 1
            return False
        self._rebuild_path(path, x, y)
        self.version += 1
        self._shape_changed()
        self.rebuilds += 1
        return True

    @staticmethod
    def _count_into(leaf: Node, cls: int) -> bool:
        """Count ``cls`` into ``leaf``; False when it is a new class there."""
        where = np.nonzero(leaf.classes == cls)[0]
        if where.size:
            leaf.counts = leaf.counts.copy()
            leaf.counts[where[0]] += 1
            return True
        else:
            order = np.argsort(np.r_[leaf.classes, cls], kind="stable")
            leaf.classes = np.r_[leaf.classes, cls][order]
            leaf.counts = np.r_[leaf.counts, 1][order]
            return False

    def _rebuild_path(self, path: list[Node], x: np.ndarray, y: np.ndarray) -> None:
        parent: Node | None = None
        for node in path:
            rows = subtree_rows(node)
            split = self.best_split(rows, x, y)
            old = node.split
            if split is not None and old is not None and (split.feature, split.kind,
                                                          split.threshold) == (
                    old.feature, old.kind, old.threshold):
                parent = node
                continue
            # The test changed: rebuild this whole subtree (its root uses the drawn split).
            fresh = self._build(rows, x, y, root_split=split) if split is not None else \
                self._leaf(rows, y)
            if parent is None:
                self.root = fresh
            elif parent.true is node:
                parent.true = fresh
            else:
                parent.false = fresh
            return

    @staticmethod
    def _leaf(idx: np.ndarray, y: np.ndarray) -> Node:
        node = Node(idx)
        node.classes, node.counts = np.unique(y[idx], return_counts=True)
        return node

    # -- prediction -----------------------------------------------------------------------

    def leaf(self, row: np.ndarray) -> Node | None:
        if self.root is None:
            return None
        node: Node = self.root
        while not node.is_leaf:
            node = node.true if node.passes(row) else node.false  # type: ignore[assignment]
        return node

    def predict(self, row: np.ndarray) -> tuple[np.ndarray, np.ndarray] | None:
        """(class ids, probabilities) at the leaf ``row`` falls in; None for an empty tree."""
        leaf = self.leaf(row)
        if leaf is None:
            return None
        return leaf.classes, leaf.counts / leaf.counts.sum()

    def predict_shrunk(self, row: np.ndarray, y: np.ndarray, n_classes: int, k: float
                       ) -> tuple[np.ndarray, np.ndarray] | None:
        """Like :meth:`predict`, with each node's distribution shrunk towards its parent's
        (see :func:`shrunk_leaf_distributions`)."""
        if self.root is None:
            return None
        node: Node = self.root
        p = _class_counts(y, subtree_rows(node), n_classes)
        p /= p.sum()
        while not node.is_leaf:
            node = node.true if node.passes(row) else node.false  # type: ignore[assignment]
            p = _shrink(_class_counts(y, subtree_rows(node), n_classes), p, k)
        nz = np.nonzero(p > 0)[0]
        return nz, p[nz] / p[nz].sum()

    def nodes_preorder(self) -> list[Node]:
        out: list[Node] = []
        stack = [self.root] if self.root is not None else []
        while stack:
            node = stack.pop()
            out.append(node)
            if not node.is_leaf:
                stack.append(node.false)  # type: ignore[arg-type]
                stack.append(node.true)  # type: ignore[arg-type]
        return out


def subtree_rows(node: Node) -> np.ndarray:
    """The row indices that reach ``node``: its leaves' together (a leaf's own ``idx``)."""
    if node.is_leaf:
        return node.idx
    parts: list[np.ndarray] = []
    stack = [node]
    while stack:
        n = stack.pop()
        if n.is_leaf:
            parts.append(n.idx)
        else:
            stack.append(n.false)  # type: ignore[arg-type]
            stack.append(n.true)  # type: ignore[arg-type]
    return np.concatenate(parts)


def _class_counts(y: np.ndarray, idx: np.ndarray, n_classes: int) -> np.ndarray:
    return np.bincount(y[idx], minlength=n_classes).astype(np.float64)


def _shrink(counts: np.ndarray, parent: np.ndarray, k: float) -> np.ndarray:
    return (counts + k * parent) / (counts.sum() + k)


def shrunk_leaf_distributions(tree: C45Tree, y: np.ndarray, n_classes: int, k: float
                              ) -> dict[int, np.ndarray]:
    """Each leaf's class distribution (dense, by ``id(leaf)``) shrunk towards its ancestors':
    p(node) = (counts(node) + k p(parent)) / (n(node) + k), from the root's empirical one.

    Why: a small pure leaf says an outcome has probability 0 where its parent saw it. On a
    binned continuous task (Mountain Car in bins) a bin's rare outcome, "the velocity bin
    changes", is seen a few times in 15, so a tree cut fine enough calls many (bin, action)
    pairs certain self-loops and the planner believes the car trapped. Shrinking keeps
    k / (n + k) of the parent's outcomes in a leaf of n experiences (hierarchical shrinkage
    of tree estimates); large leaves keep their own distribution."""
    out: dict[int, np.ndarray] = {}
    if tree.root is None:
        return out
    root = _class_counts(y, subtree_rows(tree.root), n_classes)
    stack = [(tree.root, root / root.sum())]
    while stack:
        node, p = stack.pop()
        if node.is_leaf:
            out[id(node)] = p
            continue
        for child in (node.true, node.false):
            assert child is not None
            stack.append((child, _shrink(_class_counts(y, subtree_rows(child), n_classes), p,
                                         k)))
    return out
