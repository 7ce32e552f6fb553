"""A bagged forest of M5 model trees predicting one real-valued output.

Bagging as in the C4.5 forest: each experience reaches each tree independently with
probability ``bag_prob`` (0.55); if it reached none, one tree chosen uniformly gets it.
Each tree also skips every candidate split with probability ``skip_prob`` (0.2) at every
(re)build. The prediction is the mean of the non-empty trees' (smoothed) predictions and
the uncertainty their standard deviation (population, ddof 0). With no data at all the
forest predicts (0.0, 0.0): "no change, no disagreement", like the C4.5 forest's empty
model; check :attr:`M5Forest.num_experiences` to tell.

:meth:`M5Forest.to_arrays` stacks the trees (:class:`shared.forest.format.M5Trees`); every
prediction is the shared jitted walk over them (:mod:`shared.forest.inference`).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from services.learner.texplore.m5 import M5Tree
from shared.forest.format import M5Nodes, M5Trees
from shared.forest.inference import (
    m5_forest_predict,
    m5_forest_predict_many,
    m5_tree_predictions,
)


class M5Forest:
    def __init__(
        self,
        n_trees: int = 5,
        bag_prob: float = 0.55,
        skip_prob: float = 0.2,
        seed: int | None = None,
        **tree_options: Any,
    ) -> None:
        """``tree_options`` go to every :class:`M5Tree` (min_leaf, smooth_k,
        leaf_features, ...)."""
        if n_trees < 1:
            raise ValueError(f"n_trees must be >= 1, got {n_trees}")
        if not 0.0 < bag_prob <= 1.0:
            raise ValueError(f"bag_prob must be in (0, 1], got {bag_prob}")
        seqs = np.random.SeedSequence(seed).spawn(n_trees + 1)
        self.rng = np.random.default_rng(seqs[0])
        self.bag_prob = float(bag_prob)
        self.trees = [M5Tree(skip_prob=skip_prob, rng=np.random.default_rng(s),
                             **tree_options) for s in seqs[1:]]
        self.num_experiences = 0
        self._arrays: M5Trees | None = None
        self._arrays_version: tuple[int, ...] = ()

    @property
    def n_trees(self) -> int:
        return len(self.trees)

    @property
    def version(self) -> tuple[int, ...]:
        return tuple(t.version for t in self.trees)

    def draw_bags(self, n: int) -> np.ndarray:
        """(n, n_trees) bool: which trees receive each of n new experiences."""
        take = self.rng.random((n, self.n_trees)) < self.bag_prob
        none = ~take.any(axis=1)
        if none.any():
            take[np.nonzero(none)[0], self.rng.integers(self.n_trees, size=int(none.sum()))] \
                = True
        return take

    def add(self, x: Any, y: float) -> bool:
        """Absorb one experience (input row ``x``, output ``y``); whether a tree rebuilt."""
        row = np.asarray(x, dtype=np.float64).reshape(-1)
        changed = False
        for t in np.nonzero(self.draw_bags(1)[0])[0]:
            changed |= self.trees[t].add(row, float(y))
        self.num_experiences += 1
        return changed

    def add_batch(self, x: Any, y: Any) -> bool:
        """Absorb the rows of ``x`` (n, d) with outputs ``y`` (n,): bags are drawn per row,
        then each tree takes its rows in one :meth:`M5Tree.add_batch`."""
        xs = np.asarray(x, dtype=np.float64)
        ys = np.asarray(y, dtype=np.float64).reshape(-1)
        if xs.ndim != 2 or xs.shape[0] != ys.size:
            raise ValueError(f"x must be (n, d) with one y per row; got {xs.shape}, "
                             f"{ys.shape}")
        bags = self.draw_bags(ys.size)
        changed = False
        for t, tree in enumerate(self.trees):
            mine = bags[:, t]
            if mine.any():
                changed |= tree.add_batch(xs[mine], ys[mine])
        self.num_experiences += ys.size
        return changed

    def tree_predictions(self, x: Any) -> np.ndarray:
        """Each non-empty tree's prediction at ``x``, in tree order."""
        a = self.to_arrays()
        out = np.empty(self.n_trees)
        n = m5_tree_predictions(a.nodes, a.tree_root, a.smooth_k, _row(x), out)
        return out[:n]

    def predict(self, x: Any) -> tuple[float, float]:
        """(mean, std) of the non-empty trees' predictions at ``x``; (0, 0) with no data."""
        mean, std = m5_forest_predict(self.to_arrays(), _row(x))
        return float(mean), float(std)

    def predict_many(self, x: Any) -> tuple[np.ndarray, np.ndarray]:
        """(means, stds) for the rows of ``x``."""
        xs = np.ascontiguousarray(np.asarray(x, dtype=np.float64))
        if xs.ndim != 2:
            raise ValueError(f"x must be (n, d), got {xs.shape}")
        return m5_forest_predict_many(self.to_arrays(), xs)

    def to_arrays(self) -> M5Trees:
        """All trees stacked, children as global indices (cached until a tree changes)."""
        if self._arrays is not None and self._arrays_version == self.version:
            return self._arrays
        dims = {t.dim for t in self.trees if t.dim >= 0}
        d = dims.pop() if dims else 1
        roots = np.full(self.n_trees, -1, dtype=np.int32)
        parts = []
        offset = 0
        for t, tree in enumerate(self.trees):
            a = tree.to_arrays().nodes
            m = a.feature.size
            if m == 0:
                continue
            roots[t] = offset
            left = np.where(a.left >= 0, a.left + offset, -1).astype(np.int32)
            right = np.where(a.right >= 0, a.right + offset, -1).astype(np.int32)
            parts.append(M5Nodes(a.feature, a.threshold, left, right, a.coef, a.count))
            offset += m
        if parts:
            nodes = M5Nodes(*(np.concatenate(col) for col in zip(*parts, strict=True)))
        else:
            nodes = M5Nodes.empty(d)
        self._arrays = M5Trees(roots, nodes, self.trees[0].smooth_k)
        self._arrays_version = self.version
        return self._arrays


def _row(x: Any) -> np.ndarray:
    return np.ascontiguousarray(np.asarray(x, dtype=np.float64).reshape(-1))
