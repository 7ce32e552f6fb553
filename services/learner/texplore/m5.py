"""An M5 model tree (Quinlan 1992) for one real-valued output.

The tree owns its data (``fit`` replaces it, ``add``/``add_batch`` append) and is built in
three passes, all as in M5:

1. **Growing.** A node is split by the test ``x[feature] <= threshold`` (true: left child)
   that maximises the standard-deviation reduction
   ``SDR = sd(T) - |T_l|/|T| sd(T_l) - |T_r|/|T| sd(T_r)``. Every input is sorted once per
   node and the two sides' standard deviations at every cut come from cumulative sums, so
   all thresholds of all inputs are scored in a few vectorised numpy operations. Thresholds
   lie halfway between consecutive distinct values; each side keeps at least ``min_leaf``
   rows; every candidate is skipped with probability ``skip_prob`` at every (re)build (the
   forest's randomness, per test as in the C4.5 trees). A node stays a leaf when it has
   fewer than ``2 * min_leaf`` rows, when its outputs' sd is at most ``sd_fraction`` (5%)
   of the root's, or at depth ``max_depth``.
2. **Linear models and pruning**, bottom-up. Every node gets a least-squares model (centred
   inputs, ridge ``ridge`` x each column's own sum of squares, so scale-free) on the inputs
   its subtree refers to (its tests and its pruned leaves' models: M5's choice;
   ``leaf_features="all"`` uses every input instead, like the reference's ALLOW_ALL_FEATS);
   inputs constant at the node are dropped. The model's estimated error is M5's
   ``(n + v) / (n - v) x mean absolute residual`` (v parameters incl. the intercept; factor
   10 when n <= v); the node's mean (v = 1) replaces the linear model when its estimate is
   lower, a one-step form of M5's attribute elimination. The subtree gets the same
   estimate: its leaves' mean absolute residual on the node's rows times
   ``(n + v) / (n - v)`` with v its leaves' parameters plus one per test (as M5' / Weka's
   M5P count them); the subtree is replaced by the node's model when that is no worse
   (within ``1e-4 x`` the root's sd, so exact fits prune to the simplest tree).
3. **Smoothing**, at prediction: going up from the leaf, ``p' = (n p + k q) / (n + k)``
   with p the value from below, q the model at the node, n the rows of the child below and
   ``k = smooth_k`` (15; 0 turns smoothing off), by the one jitted walk the snapshot uses
   too (:func:`shared.forest.inference.m5_tree_predict`).

Incremental rule (:meth:`M5Tree.add`). The whole tree is rebuilt when it holds fewer than
``2 * min_leaf`` rows or the data grew by ``refit_growth`` (25%) since the last full build:
O(log n) full builds in all, and the last one always saw at least 80% of the rows, so the
tree tracks the batch fit. Otherwise the row joins the nodes on its path (their counts feed
smoothing); if the leaf's own (unsmoothed) model misses it by more than ``error_factor``
(3) x max(the leaf's mean absolute residual, the 5%-of-root-sd floor), only the leaf is
regrown from its rows, and the models on the path are refitted and re-pruned bottom-up
(the split tests above the leaf are kept).

:meth:`M5Tree.to_arrays` gives the tree as flat arrays (preorder, root 0), the one-tree case
of :class:`shared.forest.format.M5Trees`, which every prediction walks.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from shared.forest.format import M5Nodes, M5Trees
from shared.forest.inference import m5_forest_predict_many, m5_tree_predict

MIN_LEAF = 4  # rows a leaf keeps at least (M5': no split below 4 cases per side)
SD_FRACTION = 0.05  # Quinlan: stop when the node's sd is below 5% of the root's
SMOOTH_K = 15.0
RIDGE = 1e-6  # relative to each centred column's sum of squares
PRUNE_TOL = 1e-4  # x root sd: a subtree must beat its node's model by more to stay
REFIT_GROWTH = 1.25  # full rebuild once the data grew by this factor since the last one
ERROR_FACTOR = 3.0  # local regrow when |error| > this x max(leaf spread, sd floor)
MAX_DEPTH = 40
FEATURE_MODES = ("subtree", "all")
_SMALL_N_FACTOR = 10.0  # M5 estimate's factor when n <= v
_NO_ATTRS = np.empty(0, dtype=np.int64)


# -- split search --------------------------------------------------------------------------


def sdr(y_left: np.ndarray, y_right: np.ndarray) -> float:
    """Standard-deviation reduction of splitting ``y_left + y_right`` into the two sides
    (population standard deviations)."""
    y = np.concatenate([y_left, y_right])
    n = y.size
    return float(y.std() - y_left.size / n * y_left.std() - y_right.size / n * y_right.std())


def best_split(
    x: np.ndarray,
    y: np.ndarray,
    min_leaf: int = MIN_LEAF,
    skip_prob: float = 0.0,
    rng: np.random.Generator | None = None,
) -> tuple[int, float, float] | None:
    """The test ``x[:, feature] <= threshold`` with the highest SDR over the rows ``x, y``:
    (feature, threshold, sdr), or None when no cut leaves ``min_leaf`` rows on each side
    between distinct values (or none reduces the sd). Exact ties go to the lowest cut
    position, then the lowest feature."""
    n, d = x.shape
    if n < 2 * min_leaf or n < 2:
        return None
    yc = y - y.mean()  # centred: cumulative sums of squares lose less precision
    order = np.argsort(x, axis=0, kind="stable")
    xs = np.take_along_axis(x, order, axis=0)
    ys = yc[order]
    cs = np.cumsum(ys, axis=0)[:-1]
    cs2 = np.cumsum(ys * ys, axis=0)[:-1]
    tot, tot2 = float(yc.sum()), float((yc * yc).sum())
    nl = np.arange(1, n, dtype=np.float64)[:, None]
    nr = n - nl
    var_l = np.maximum(cs2 / nl - (cs / nl) ** 2, 0.0)
    var_r = np.maximum((tot2 - cs2) / nr - ((tot - cs) / nr) ** 2, 0.0)
    sd = float(np.sqrt(max(tot2 / n - (tot / n) ** 2, 0.0)))
    score = sd - (nl * np.sqrt(var_l) + nr * np.sqrt(var_r)) / n
    valid = (xs[1:] > xs[:-1]) & (nl >= min_leaf) & (nr >= min_leaf)
    if skip_prob > 0.0:
        gen = rng if rng is not None else np.random.default_rng()
        valid &= gen.random(valid.shape) >= skip_prob
    if not valid.any():
        return None
    score = np.where(valid, score, -np.inf)
    flat = int(np.argmax(score))  # row-major: lowest position, then lowest feature
    i, f = divmod(flat, d)
    best = float(score[i, f])
    if not best > 1e-12 * max(sd, 1e-300):
        return None
    lo, hi = float(xs[i, f]), float(xs[i + 1, f])
    t = 0.5 * (lo + hi)
    if not lo <= t < hi:  # adjacent floats: keep the test exact on the data
        t = lo
    return f, t, best


def error_factor(n: int, v: int) -> float:
    """M5's pessimistic multiplier ``(n + v) / (n - v)`` (10 when n <= v)."""
    return (n + v) / (n - v) if n > v else _SMALL_N_FACTOR


# -- nodes ---------------------------------------------------------------------------------


class Node:
    """A node over the tree's rows ``rows``. Internal when ``feature >= 0``: rows with
    ``x[feature] <= threshold`` go ``left``. Every node has a linear model
    ``coef[:d] . x + coef[d]`` (used at leaves and for smoothing); ``attrs`` (bool, d) marks
    the inputs its subtree refers to; ``mae``, ``model_params`` and ``model_est`` are its
    model's mean absolute residual, parameter count and M5 estimate; ``raw`` and ``params``
    the mean absolute residual and parameter count of the node as it stands (its model if a
    leaf, else its subtree's leaves, plus one per test)."""

    __slots__ = ("rows", "feature", "threshold", "left", "right", "coef", "coef_list",
                 "attrs", "mae", "model_params", "model_est", "raw", "params")

    def __init__(self, rows: np.ndarray) -> None:
        self.rows = rows
        self.feature = -1
        self.threshold = 0.0
        self.left: Node | None = None
        self.right: Node | None = None
        self.coef = np.empty(0)
        self.coef_list: list[float] = []
        self.attrs = np.zeros(0, dtype=np.bool_)
        self.mae = 0.0
        self.model_params = 1
        self.model_est = 0.0
        self.raw = 0.0
        self.params = 1

    @property
    def is_leaf(self) -> bool:
        return self.feature < 0

    @property
    def count(self) -> int:
        return int(self.rows.size)

    def make_leaf(self) -> None:
        self.feature = -1
        self.threshold = 0.0
        self.left = self.right = None
        self.raw = self.mae
        self.params = self.model_params

    def model(self, x: list[float]) -> float:
        """This node's linear model at ``x`` (Python floats, fixed order: see module doc)."""
        c = self.coef_list
        q = c[-1]
        for j in range(len(c) - 1):
            q += c[j] * x[j]
        return q


# -- the tree ------------------------------------------------------------------------------


class M5Tree:
    """One M5 model tree; see the module docstring for the algorithm and the add rule."""

    def __init__(
        self,
        min_leaf: int = MIN_LEAF,
        skip_prob: float = 0.0,
        rng: np.random.Generator | None = None,
        smooth_k: float = SMOOTH_K,
        leaf_features: str = "subtree",
        sd_fraction: float = SD_FRACTION,
        ridge: float = RIDGE,
        refit_growth: float = REFIT_GROWTH,
        error_factor: float = ERROR_FACTOR,
        max_depth: int = MAX_DEPTH,
    ) -> None:
        if min_leaf < 1:
            raise ValueError(f"min_leaf must be >= 1, got {min_leaf}")
        if not 0.0 <= skip_prob < 1.0:
            raise ValueError(f"skip_prob must be in [0, 1), got {skip_prob}")
        if not smooth_k >= 0.0:
            raise ValueError(f"smooth_k must be >= 0, got {smooth_k}")
        if leaf_features not in FEATURE_MODES:
            raise ValueError(f"leaf_features must be one of {FEATURE_MODES}, got "
                             f"{leaf_features!r}")
        if not refit_growth > 1.0:
            raise ValueError(f"refit_growth must be > 1, got {refit_growth}")
        if not ridge >= 0.0 or not sd_fraction >= 0.0 or not error_factor > 0.0:
            raise ValueError("ridge and sd_fraction must be >= 0, error_factor > 0")
        self.min_leaf = int(min_leaf)
        self.skip_prob = float(skip_prob)
        self.rng = rng if rng is not None else np.random.default_rng()
        self.smooth_k = float(smooth_k)
        self.leaf_features = leaf_features
        self.sd_fraction = float(sd_fraction)
        self.ridge = float(ridge)
        self.refit_growth = float(refit_growth)
        self.error_factor = float(error_factor)
        self.max_depth = int(max_depth)
        self.root: Node | None = None
        self.dim = -1
        self.n = 0
        self._x = np.empty((0, 0))
        self._y = np.empty(0)
        self._n_fit = 0  # rows at the last full build
        self._root_sd = 0.0
        self.version = 0  # bumped whenever predictions may have changed
        self.full_builds = 0
        self.local_builds = 0
        self._arrays: M5Trees | None = None
        self._arrays_version = -1

    # -- data -----------------------------------------------------------------------------

    @property
    def num_experiences(self) -> int:
        return self.n

    @property
    def x(self) -> np.ndarray:
        return self._x[: self.n]

    @property
    def y(self) -> np.ndarray:
        return self._y[: self.n]

    def _check(self, x: Any, y: Any) -> tuple[np.ndarray, np.ndarray]:
        x = np.asarray(x, dtype=np.float64)
        y = np.asarray(y, dtype=np.float64)
        if x.ndim == 1:
            x = x[None, :]
        y = y.reshape(-1)
        if x.ndim != 2 or x.shape[0] != y.size:
            raise ValueError(f"x must be (n, d) with one y per row; got x {x.shape}, "
                             f"y {y.shape}")
        if x.shape[1] < 1:
            raise ValueError("x needs at least one input column")
        if self.dim >= 0 and x.shape[1] != self.dim:
            raise ValueError(f"x has {x.shape[1]} inputs, the tree has {self.dim}")
        if not (np.all(np.isfinite(x)) and np.all(np.isfinite(y))):
            raise ValueError("x and y must be finite")
        return x, y

    def _append(self, x: np.ndarray, y: np.ndarray) -> None:
        if self.dim < 0:
            self.dim = x.shape[1]
            self._x = np.empty((0, self.dim))
        need = self.n + y.size
        if need > self._y.size:
            cap = max(need, 2 * self._y.size, 64)
            nx = np.empty((cap, self.dim))
            ny = np.empty(cap)
            nx[: self.n] = self._x[: self.n]
            ny[: self.n] = self._y[: self.n]
            self._x, self._y = nx, ny
        self._x[self.n: need] = x
        self._y[self.n: need] = y
        self.n = need

    # -- building -------------------------------------------------------------------------

    def fit(self, x: Any, y: Any) -> None:
        """Replace the data with ``x`` (n, d) and ``y`` (n,) and build the tree."""
        x, y = self._check(x, y)
        self.dim, self.n = -1, 0
        self._y = np.empty(0)
        self._append(x, y)
        self._full_build()

    def _full_build(self) -> None:
        self.version += 1
        self.full_builds += 1
        self._n_fit = self.n
        if self.n == 0:
            self.root = None
            return
        self._root_sd = float(self.y.std())
        self.root = self._grow(np.arange(self.n, dtype=np.int64), 0)

    @property
    def _sd_floor(self) -> float:
        return self.sd_fraction * self._root_sd

    def _grow(self, rows: np.ndarray, depth: int) -> Node:
        """Grow, model and prune the subtree over ``rows`` (post-order recursion)."""
        node = Node(rows)
        y = self._y[rows]
        if rows.size >= 2 * self.min_leaf and depth < self.max_depth and \
                float(y.std()) > self._sd_floor:
            split = best_split(self._x[rows], y, self.min_leaf, self.skip_prob, self.rng)
            if split is not None:
                f, t, _ = split
                goes_left = self._x[rows, f] <= t
                node.feature, node.threshold = f, t
                node.left = self._grow(rows[goes_left], depth + 1)
                node.right = self._grow(rows[~goes_left], depth + 1)
        self._model_and_prune(node)
        return node

    def _model_and_prune(self, node: Node) -> None:
        """Fit the node's model on its subtree's attributes and prune it if that model is
        no worse than its subtree (children already modelled and pruned)."""
        if node.is_leaf:
            attrs = np.arange(self.dim) if self.leaf_features == "all" else _NO_ATTRS
            self._fit_model(node, attrs)
            node.make_leaf()
            return
        left, right = node.left, node.right
        assert left is not None and right is not None
        if self.leaf_features == "all":
            attrs = np.arange(self.dim)
        else:
            refs = left.attrs | right.attrs
            refs[node.feature] = True
            attrs = np.flatnonzero(refs)
        self._fit_model(node, attrs)
        n = node.count
        raw = (left.count * left.raw + right.count * right.raw) / n
        params = left.params + right.params + 1
        if node.model_est <= error_factor(n, params) * raw + PRUNE_TOL * self._root_sd:
            node.make_leaf()
        else:
            node.raw, node.params = raw, params
            node.attrs = left.attrs | right.attrs
            node.attrs[node.feature] = True

    def _fit_model(self, node: Node, attrs: np.ndarray) -> None:
        """Least squares (relative ridge) on ``attrs``, or the mean if that estimates lower.
        Sets coef, mae, model_est and attrs (mask of the inputs the model uses)."""
        rows = node.rows
        n = rows.size
        y = self._y[rows]
        ym = y.sum() / n
        yc = y - ym
        coef = np.zeros(self.dim + 1)
        coef[self.dim] = ym
        mae = float(np.abs(yc).sum()) / n
        est = error_factor(n, 1) * mae
        v = 1
        used = np.zeros(self.dim, dtype=np.bool_)
        if attrs.size and n > 1:
            xa = self._x[rows[:, None], attrs]
            varying = np.ptp(xa, axis=0) > 0.0
            if not varying.all():
                attrs = attrs[varying]
                xa = xa[:, varying]
            if attrs.size:
                xm = xa.sum(axis=0) / n
                xc = xa - xm
                g = xc.T @ xc
                g.flat[:: attrs.size + 1] *= 1.0 + self.ridge
                w = np.linalg.solve(g, xc.T @ yc)
                lin_mae = float(np.abs(yc - xc @ w).sum()) / n
                lin_est = error_factor(n, attrs.size + 1) * lin_mae
                if lin_est < est:
                    coef[attrs] = w
                    coef[self.dim] = ym - float(xm @ w)
                    mae, est, v = lin_mae, lin_est, attrs.size + 1
                    used[attrs] = True
        node.coef = coef
        node.coef_list = coef.tolist()
        node.mae = mae
        node.model_params = v
        node.model_est = est
        node.attrs = used

    # -- incremental ----------------------------------------------------------------------

    def add(self, x_row: Any, y: float) -> bool:
        """Absorb one experience; returns whether a part of the tree was rebuilt (the
        smoothing counts change in any case). See the module docstring for the rule."""
        x, yv = self._check(x_row, y)
        if x.shape[0] != 1:
            raise ValueError("add takes one row; use add_batch")
        self._append(x, yv)
        return self._absorb(self.n - 1)

    def add_batch(self, x: Any, y: Any) -> bool:
        """Absorb many experiences: one full rebuild when they make the data grow by
        ``refit_growth`` (or the tree is small), else :meth:`add`'s rule row by row."""
        x, yv = self._check(x, y)
        if yv.size == 0:
            return False
        first = self.n
        self._append(x, yv)
        if self.root is None or self.n < 2 * self.min_leaf or \
                self.n >= self.refit_growth * self._n_fit:
            self._full_build()
            return True
        changed = False
        for i in range(first, self.n):
            changed |= self._absorb(i)
        return changed

    def _absorb(self, i: int) -> bool:
        if self.root is None or self.n < 2 * self.min_leaf or \
                self.n >= self.refit_growth * self._n_fit:
            self._full_build()
            return True
        row = self._x[i].tolist()
        yv = float(self._y[i])
        path: list[Node] = []
        node = self.root
        while True:
            path.append(node)
            node.rows = np.append(node.rows, i)
            if node.is_leaf:
                break
            child = node.left if row[node.feature] <= node.threshold else node.right
            assert child is not None
            node = child
        self.version += 1
        leaf = path[-1]
        err = abs(yv - leaf.model(row))  # the leaf's own (unsmoothed) model, as its mae
        if err <= self.error_factor * max(leaf.mae, self._sd_floor):
            return False
        if len(path) == 1:  # the root is the leaf: a full build
            self._full_build()
            return True
        self.local_builds += 1
        fresh = self._grow(leaf.rows, len(path) - 1)
        parent = path[-2]
        if parent.left is leaf:
            parent.left = fresh
        else:
            parent.right = fresh
        for anc in reversed(path[:-1]):  # refit and re-prune the path, bottom-up
            self._model_and_prune(anc)
        return True

    # -- prediction -----------------------------------------------------------------------

    def predict(self, x_row: Any) -> float:
        """Smoothed prediction at ``x_row`` (jitted, over :meth:`to_arrays`); 0.0 for an
        empty tree."""
        x = np.ascontiguousarray(np.asarray(x_row, dtype=np.float64).reshape(-1))
        if self.dim >= 0 and x.size != self.dim:
            raise ValueError(f"x_row has {x.size} inputs, the tree has {self.dim}")
        a = self.to_arrays()
        return float(m5_tree_predict(a.nodes, a.tree_root[0], a.smooth_k, x))

    def predict_many(self, x: Any) -> np.ndarray:
        """Predictions for the rows of ``x`` (jitted, over :meth:`to_arrays`)."""
        xs = np.ascontiguousarray(np.asarray(x, dtype=np.float64))
        if xs.ndim != 2 or (self.dim >= 0 and xs.shape[1] != self.dim):
            raise ValueError(f"x must be (n, {self.dim}), got {xs.shape}")
        return m5_forest_predict_many(self.to_arrays(), xs)[0]

    def nodes_preorder(self) -> list[Node]:
        out: list[Node] = []
        stack = [self.root] if self.root is not None else []
        while stack:
            node = stack.pop()
            out.append(node)
            if not node.is_leaf:
                stack.append(node.right)  # type: ignore[arg-type]
                stack.append(node.left)  # type: ignore[arg-type]
        return out

    @property
    def n_leaves(self) -> int:
        return sum(1 for nd in self.nodes_preorder() if nd.is_leaf)

    def to_arrays(self) -> M5Trees:
        """The tree as flat arrays, nodes in preorder from root 0 (cached until the tree
        changes): the one-tree case of :class:`M5Trees`, root -1 while it has no data."""
        if self._arrays is not None and self._arrays_version == self.version:
            return self._arrays
        nodes = self.nodes_preorder()
        m = len(nodes)
        d = max(self.dim, 0)
        index = {id(nd): k for k, nd in enumerate(nodes)}
        feature = np.full(m, -1, dtype=np.int32)
        threshold = np.zeros(m)
        left = np.full(m, -1, dtype=np.int32)
        right = np.full(m, -1, dtype=np.int32)
        coef = np.zeros((m, d + 1))
        count = np.zeros(m, dtype=np.int64)
        for k, nd in enumerate(nodes):
            coef[k] = nd.coef
            count[k] = nd.count
            if not nd.is_leaf:
                feature[k] = nd.feature
                threshold[k] = nd.threshold
                left[k] = index[id(nd.left)]
                right[k] = index[id(nd.right)]
        root = np.array([0 if m else -1], dtype=np.int32)
        self._arrays = M5Trees(root, M5Nodes(feature, threshold, left, right, coef, count),
                               self.smooth_k)
        self._arrays_version = self.version
        return self._arrays
