"""A bagged forest of C4.5 trees predicting one discrete output.

Output values become class ids on arrival; a value within ``merge_tol`` of a known class
joins it (the forest's "outcomes closer than 1e-4 x range merge").
"""

from __future__ import annotations

from array import array

import numpy as np

from services.learner.texplore.c45 import C45Tree


class Forest:
    def __init__(
        self,
        n_trees: int = 5,
        skip_prob: float = 0.2,
        bag_prob: float = 0.55,
        merge_tol: float = 1e-4,
        rng: np.random.Generator | None = None,
        leaf_shrink: float = 0.0,
        prefer_from: int = -1,
    ) -> None:
        if n_trees < 1:
            raise ValueError(f"n_trees must be >= 1, got {n_trees}")
        if not 0.0 < bag_prob <= 1.0:
            raise ValueError(f"bag_prob must be in (0, 1], got {bag_prob}")
        if not leaf_shrink >= 0.0:
            raise ValueError(f"leaf_shrink must be >= 0, got {leaf_shrink}")
        # Leaves' distributions shrunk towards their parents' with weight k (0: the
        # reference's raw leaf counts); see c45.shrunk_leaf_distributions.
        self.leaf_shrink = float(leaf_shrink)
        self.rng = rng if rng is not None else np.random.default_rng()
        self.bag_prob = bag_prob
        self.merge_tol = merge_tol
        # inputs from prefer_from on win the trees' exact ties (-1: none; see c45.py)
        self.trees = [C45Tree(skip_prob, self.rng, prefer_from=prefer_from)
                      for _ in range(n_trees)]
        self.class_values: list[float] = []
        self._y = np.zeros(64, dtype=np.int64)  # class id per experience row
        # membership[t] lists the rows tree t received (kept for checkpoints), 8 bytes a
        # row: a list of ints held each row in a 28-byte int object besides its slot.
        self.membership: list[array[int]] = [array("q") for _ in range(n_trees)]

    @property
    def y(self) -> np.ndarray:
        """The class id of every experience row (rows a tree never received included)."""
        return self._y

    @property
    def n_trees(self) -> int:
        return len(self.trees)

    def class_of(self, value: float) -> int:
        for k, v in enumerate(self.class_values):
            if abs(v - value) <= self.merge_tol:
                return k
        self.class_values.append(float(value))
        return len(self.class_values) - 1

    def _set_y(self, i: int, cls: int) -> None:
        if i >= self._y.size:
            self._y = np.concatenate([self._y, np.zeros(max(i + 1, self._y.size), np.int64)])
        self._y[i] = cls

    def draw_bag(self) -> np.ndarray:
        """Which trees receive a new experience: each with ``bag_prob``, else one at random."""
        take = self.rng.random(self.n_trees) < self.bag_prob
        if not take.any():
            take[self.rng.integers(self.n_trees)] = True
        return take

    def add(self, i: int, value: float, x: np.ndarray) -> None:
        """Absorb experience row ``i`` of ``x`` with output ``value``."""
        self._set_y(i, self.class_of(value))
        for t in np.nonzero(self.draw_bag())[0]:
            self.membership[t].append(i)
            self.trees[t].add(i, x, self._y)

    def refit(self, x: np.ndarray, values: np.ndarray, membership: list[list[int]]) -> None:
        """Batch-build every tree from stored outputs and bag memberships (checkpoint load)."""
        for i, v in enumerate(values):
            self._set_y(i, self.class_of(float(v)))
        self.membership = [array("q", m) for m in membership]
        for tree, rows in zip(self.trees, self.membership, strict=True):
            tree.fit(np.asarray(rows, dtype=np.int64), x, self._y)

    def tree_distributions(self, row: np.ndarray) -> list[tuple[np.ndarray, np.ndarray]]:
        """(values, probs) of each non-empty tree for input ``row``."""
        values = np.asarray(self.class_values, dtype=np.float64)
        out = []
        for tree in self.trees:
            pred = tree.predict(row) if self.leaf_shrink <= 0 else tree.predict_shrunk(
                row, self._y, len(self.class_values), self.leaf_shrink)
            if pred is not None:
                out.append((values[pred[0]], pred[1]))
        return out

    def predict(self, row: np.ndarray) -> tuple[np.ndarray, np.ndarray] | None:
        """Equal-weight average of the trees' distributions, values sorted; None if empty."""
        dists = self.tree_distributions(row)
        if not dists:
            return None
        vals = np.concatenate([v for v, _ in dists])
        probs = np.concatenate([p for _, p in dists]) / len(dists)
        uniq, inv = np.unique(vals, return_inverse=True)
        return uniq, np.bincount(inv, weights=probs, minlength=uniq.size)

    @property
    def version(self) -> tuple[int, ...]:
        return tuple(t.version for t in self.trees)
