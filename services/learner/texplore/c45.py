"""A C4.5-style classification tree over a shared, growing experience table.

The tree never owns data: callers pass the input matrix ``x`` (one row per experience) and
the class ids ``y`` (int, one per row); each node keeps the row indices that reach it.

Candidate tests at a node, for every input and every distinct value ``v`` seen there except
the largest: ``x > v`` and ``x == v`` (no ``==`` for the smallest value, where it would equal
``x <= v``). Each candidate is skipped with probability ``skip_prob`` at every (re)build; the
highest gain ratio wins, exact ties broken at random; a node is a leaf when its outputs are
all equal or the best gain ratio is below ``min_gain_ratio``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

GT = 0  # test ``x[feature] > threshold``
EQ = 1  # test ``x[feature] == threshold``

MIN_GAIN_RATIO = 1e-4
REBUILD_BELOW = 0.75  # rebuild when the leaf gave the observed output less than this
_TIE_TOL = 1e-12


@dataclass(slots=True)
class Split:
    feature: int
    kind: int
    threshold: float
    gain_ratio: float


class Node:
    """A leaf (``split is None``: predicts ``classes`` with ``counts``) or a test node whose
    ``true``/``false`` children take the rows passing/failing the test."""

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


def _xlogx(m: np.ndarray) -> np.ndarray:
    return m * np.log2(np.maximum(m, 1))


def _entropy_rows(counts: np.ndarray) -> np.ndarray:
    """Entropy (bits) of each row of a count matrix."""
    n = counts.sum(axis=1).astype(np.float64)
    return np.log2(np.maximum(n, 1)) - _xlogx(counts.astype(np.float64)).sum(axis=1) / np.maximum(
        n, 1
    )


def candidate_gain_ratios(
    xn: np.ndarray, yn: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Every candidate test at a node: (feature, kind, threshold, gain ratio) arrays.

    Vectorised: each input column is sorted once and class counts on either side of every
    threshold come from cumulative counts along the sorted order.
    """
    n, d = xn.shape
    classes, local = np.unique(yn, return_inverse=True)
    c = classes.size
    order = np.argsort(xn, axis=0, kind="stable")
    vs = np.take_along_axis(xn, order, axis=0)
    ys = local[order]  # (n, d) class of the k-th smallest value of each column
    cum = np.cumsum(np.eye(c, dtype=np.int32)[ys], axis=0)  # (n, d, c)
    total = cum[-1, 0]
    # Column-major boundaries: position k ends a group of equal values (not the last one).
    js, ks = np.nonzero((vs[1:] != vs[:-1]).T)
    empty = np.empty(0)
    if js.size == 0:
        return empty.astype(np.int64), empty.astype(np.int64), empty, empty
    below = cum[ks, js]  # counts with x <= v
    # ``x > v``: true side is everything above.
    gt_true = total - below
    gt_false = below
    # ``x == v`` for groups that are not the smallest: counts inside the group.
    same_col = np.r_[False, js[1:] == js[:-1]]
    prev_k = np.r_[0, ks[:-1]]
    eq_sel = np.nonzero(same_col)[0]
    eq_true = below[eq_sel] - cum[prev_k[eq_sel], js[eq_sel]]
    eq_false = total - eq_true

    feat = np.r_[js, js[eq_sel]].astype(np.int64)
    kind = np.r_[np.full(js.size, GT), np.full(eq_sel.size, EQ)].astype(np.int64)
    thr = np.r_[vs[ks, js], vs[ks[eq_sel], js[eq_sel]]]
    a = np.concatenate([gt_true, eq_true])
    b = np.concatenate([gt_false, eq_false])
    na = a.sum(axis=1).astype(np.float64)
    nb = b.sum(axis=1).astype(np.float64)
    h_parent = float(_entropy_rows(total[None, :])[0])
    gain = h_parent - (na * _entropy_rows(a) + nb * _entropy_rows(b)) / n
    split_info = _entropy_rows(np.stack([na, nb], axis=1))
    ratio = np.where(split_info > 0, gain / np.maximum(split_info, 1e-300), 0.0)
    return feat, kind, thr, ratio


def best_split(
    xn: np.ndarray,
    yn: np.ndarray,
    skip_prob: float,
    rng: np.random.Generator,
    min_gain_ratio: float = MIN_GAIN_RATIO,
) -> Split | None:
    """The winning test at a node with inputs ``xn`` and classes ``yn``, or None for a leaf."""
    if yn.size < 2 or np.all(yn == yn[0]):
        return None
    feat, kind, thr, ratio = candidate_gain_ratios(xn, yn)
    if ratio.size == 0:
        return None
    if skip_prob > 0:
        keep = rng.random(ratio.size) >= skip_prob
        feat, kind, thr, ratio = feat[keep], kind[keep], thr[keep], ratio[keep]
        if ratio.size == 0:
            return None
    top = float(ratio.max())
    if top < min_gain_ratio:
        return None
    ties = np.nonzero(ratio >= top - _TIE_TOL * max(1.0, abs(top)))[0]
    k = int(ties[rng.integers(ties.size)]) if ties.size > 1 else int(ties[0])
    return Split(int(feat[k]), int(kind[k]), float(thr[k]), float(ratio[k]))


class C45Tree:
    """One incrementally rebuilt classification tree."""

    def __init__(
        self,
        skip_prob: float = 0.2,
        rng: np.random.Generator | None = None,
        min_gain_ratio: float = MIN_GAIN_RATIO,
    ) -> None:
        if not 0.0 <= skip_prob < 1.0:
            raise ValueError(f"skip_prob must be in [0, 1), got {skip_prob}")
        self.skip_prob = skip_prob
        self.min_gain_ratio = min_gain_ratio
        self.rng = rng if rng is not None else np.random.default_rng()
        self.root: Node | None = None
        self.version = 0  # bumped whenever the tree's predictions may have changed
        self.rebuilds = 0

    @property
    def num_experiences(self) -> int:
        return 0 if self.root is None else int(self.root.idx.size)

    # -- building -------------------------------------------------------------------------

    def _build(self, idx: np.ndarray, x: np.ndarray, y: np.ndarray) -> Node:
        node = Node(idx)
        split = best_split(x[idx], y[idx], self.skip_prob, self.rng, self.min_gain_ratio)
        if split is None:
            node.classes, node.counts = np.unique(y[idx], return_counts=True)
            return node
        node.split = split
        col = x[idx, split.feature]
        mask = col > split.threshold if split.kind == GT else col == split.threshold
        node.true = self._build(idx[mask], x, y)
        node.false = self._build(idx[~mask], x, y)
        return node

    def fit(self, idx: np.ndarray, x: np.ndarray, y: np.ndarray) -> None:
        """Batch (re)build from the rows ``idx``."""
        idx = np.asarray(idx, dtype=np.int64)
        self.root = self._build(idx, x, y) if idx.size else None
        self.version += 1
        self.rebuilds += 1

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
        small = self.root.idx.size <= 1
        path: list[Node] = []
        node = self.root
        while True:
            path.append(node)
            node.idx = np.append(node.idx, i)
            if node.is_leaf:
                break
            node = node.true if node.passes(row) else node.false  # type: ignore[assignment]
        leaf = path[-1]
        if not small and leaf.prob_of(cls) >= REBUILD_BELOW:
            # Right enough: only the leaf's counts change.
            self._count_into(leaf, cls)
            self.version += 1
            return False
        self._rebuild_path(path, row, x, y)
        self.version += 1
        self.rebuilds += 1
        return True

    @staticmethod
    def _count_into(leaf: Node, cls: int) -> None:
        where = np.nonzero(leaf.classes == cls)[0]
        if where.size:
            leaf.counts = leaf.counts.copy()
            leaf.counts[where[0]] += 1
        else:
            order = np.argsort(np.r_[leaf.classes, cls], kind="stable")
            leaf.classes = np.r_[leaf.classes, cls][order]
            leaf.counts = np.r_[leaf.counts, 1][order]

    def _rebuild_path(self, path: list[Node], row: np.ndarray, x: np.ndarray, y: np.ndarray) -> None:
        parent: Node | None = None
        for node in path:
            split = best_split(
                x[node.idx], y[node.idx], self.skip_prob, self.rng, self.min_gain_ratio
            )
            same = (
                split is not None
                and node.split is not None
                and split.feature == node.split.feature
                and split.kind == node.split.kind
                and split.threshold == node.split.threshold
            )
            if same:
                parent = node
                continue
            # The test changed: rebuild this whole subtree (its root uses the drawn split).
            fresh = Node(node.idx)
            if split is None:
                fresh.classes, fresh.counts = np.unique(y[node.idx], return_counts=True)
            else:
                fresh.split = split
                col = x[node.idx, split.feature]
                mask = col > split.threshold if split.kind == GT else col == split.threshold
                fresh.true = self._build(node.idx[mask], x, y)
                fresh.false = self._build(node.idx[~mask], x, y)
            if parent is None:
                self.root = fresh
            elif parent.true is node:
                parent.true = fresh
            else:
                parent.false = fresh
            return

    # -- prediction -----------------------------------------------------------------------

    def leaf(self, row: np.ndarray) -> Node | None:
        node = self.root
        if node is None:
            return None
        while not node.is_leaf:
            node = node.true if node.passes(row) else node.false  # type: ignore[assignment]
        return node

    def predict(self, row: np.ndarray) -> tuple[np.ndarray, np.ndarray] | None:
        """(class ids, probabilities) at the leaf ``row`` falls in; None for an empty tree."""
        leaf = self.leaf(row)
        if leaf is None:
            return None
        return leaf.classes, leaf.counts / leaf.counts.sum()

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
