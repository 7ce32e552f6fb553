"""A bagged forest of M5 model trees predicting one real-valued output.

Bagging as in the C4.5 forest: each experience reaches each tree independently with
probability ``bag_prob`` (0.55); if it reached none, one tree chosen uniformly gets it.
Each tree also skips every candidate split with probability ``skip_prob`` (0.2) at every
(re)build. The prediction is the mean of the non-empty trees' (smoothed) predictions and
the uncertainty their standard deviation (population, ddof 0). With no data at all the
forest predicts (0.0, 0.0): "no change, no disagreement", like the C4.5 forest's empty
model; check :attr:`M5Forest.num_experiences` to tell.

:meth:`M5Forest.to_arrays` stacks the trees (see :class:`M5ForestArrays`);
:func:`m5_forest_predict` evaluates them jitted and gives exactly :meth:`predict`'s values.
"""

from __future__ import annotations

import math
from typing import Any, NamedTuple

import numba as nb
import numpy as np

from services.learner.texplore.m5 import (
    _TREE_ARRAYS,
    M5Tree,
    _as_array,
    m5_predict_at,
    tree_arrays_problem,
)


class M5ForestArrays(NamedTuple):
    """All trees' nodes concatenated (each tree's block in preorder, children as global
    indices); ``tree_root`` (n_trees,) int32 is each tree's root node, -1 for a tree that
    has no data yet. The node arrays are laid out as in
    :class:`services.learner.texplore.m5.M5Arrays`."""

    tree_root: np.ndarray
    feature: np.ndarray
    threshold: np.ndarray
    left: np.ndarray
    right: np.ndarray
    coef: np.ndarray
    count: np.ndarray
    smooth_k: float

    def to_dict(self) -> dict[str, Any]:
        d: dict[str, Any] = dict(self._asdict())
        d["smooth_k"] = float(self.smooth_k)
        return d

    @classmethod
    def from_dict(cls, d: dict[str, Any], n_inputs: int | None = None) -> M5ForestArrays:
        """Build from :meth:`to_dict` output, checking everything; ValueError on bad data."""
        if not isinstance(d, dict):
            raise ValueError(f"M5 forest arrays must be a dict, got {type(d).__name__}")
        missing = [k for k in cls._fields if k not in d]
        if missing:
            raise ValueError(f"M5 forest arrays lack {missing}")
        roots = _as_array("tree_root", d["tree_root"], np.int32, 1)
        if roots.size < 1:
            raise ValueError("tree_root needs at least one tree")
        arrs = {k: _as_array(k, d[k], dt, nd) for k, (dt, nd) in _TREE_ARRAYS.items()}
        k = d["smooth_k"]
        if isinstance(k, bool) or not isinstance(k, int | float | np.integer | np.floating) \
                or not np.isfinite(k) or k < 0:
            raise ValueError("smooth_k must be a finite number >= 0")
        out = cls(roots, **arrs, smooth_k=float(k))
        problem = tree_arrays_problem(*out[1:7], n_inputs, roots=roots)
        if problem is not None:
            raise ValueError(f"invalid M5 forest arrays: {problem}")
        return out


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
        self._arrays: M5ForestArrays | None = None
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
        return np.array([t.predict(x) for t in self.trees if t.root is not None])

    def predict(self, x: Any) -> tuple[float, float]:
        """(mean, std) of the non-empty trees' predictions at ``x``; (0, 0) with no data."""
        preds = self.tree_predictions(x).tolist()
        m = len(preds)
        if m == 0:
            return 0.0, 0.0
        s = 0.0
        for p in preds:
            s += p
        mean = s / m
        v = 0.0
        for p in preds:
            v += (p - mean) * (p - mean)
        return mean, math.sqrt(v / m)

    def predict_many(self, x: Any) -> tuple[np.ndarray, np.ndarray]:
        """(means, stds) for the rows of ``x`` (jitted, over :meth:`to_arrays`)."""
        xs = np.ascontiguousarray(np.asarray(x, dtype=np.float64))
        if xs.ndim != 2:
            raise ValueError(f"x must be (n, d), got {xs.shape}")
        return m5_forest_predict_many(*self.to_arrays(), xs)

    def to_arrays(self) -> M5ForestArrays:
        """All trees stacked (cached until a tree changes); see :class:`M5ForestArrays`."""
        if self._arrays is not None and self._arrays_version == self.version:
            return self._arrays
        dims = {t.dim for t in self.trees if t.dim >= 0}
        d = dims.pop() if dims else 1
        roots = np.full(self.n_trees, -1, dtype=np.int32)
        parts = []
        offset = 0
        for t, tree in enumerate(self.trees):
            a = tree.to_arrays()
            m = a.feature.size
            if m == 0:
                continue
            roots[t] = offset
            left = np.where(a.left >= 0, a.left + offset, -1).astype(np.int32)
            right = np.where(a.right >= 0, a.right + offset, -1).astype(np.int32)
            parts.append((a.feature, a.threshold, left, right, a.coef, a.count))
            offset += m
        if parts:
            cols = [np.concatenate([p[i] for p in parts]) for i in range(6)]
        else:
            cols = [np.empty(0, np.int32), np.empty(0), np.empty(0, np.int32),
                    np.empty(0, np.int32), np.empty((0, d + 1)), np.empty(0, np.int64)]
        k = self.trees[0].smooth_k
        self._arrays = M5ForestArrays(roots, *cols, smooth_k=k)
        self._arrays_version = self.version
        return self._arrays


@nb.njit(cache=True)
def m5_forest_predict(tree_root, feature, threshold, left, right, coef, count, smooth_k, x):
    """(mean, std) over the non-empty trees at ``x``; (0.0, 0.0) when all are empty.
    Equal, bit for bit, to :meth:`M5Forest.predict`."""
    n_trees = tree_root.size
    preds = np.empty(n_trees)
    m = 0
    for t in range(n_trees):
        r = tree_root[t]
        if r >= 0:
            preds[m] = m5_predict_at(r, feature, threshold, left, right, coef, count,
                                     smooth_k, x)
            m += 1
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


@nb.njit(cache=True)
def m5_forest_predict_many(tree_root, feature, threshold, left, right, coef, count,
                           smooth_k, xs):
    means = np.empty(xs.shape[0])
    stds = np.empty(xs.shape[0])
    for i in range(xs.shape[0]):
        means[i], stds[i] = m5_forest_predict(tree_root, feature, threshold, left, right,
                                              coef, count, smooth_k, xs[i])
    return means, stds
