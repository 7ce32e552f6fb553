"""A TEXPLORE forest model as flat numpy arrays, and the inference everyone shares.

Outputs, in order: one per state feature (its change s2_i - s_i when ``relative``, else its
value s2_i), the reward, and the termination flag when ``episodic``. Output ``o`` has
``n_trees`` trees; ``tree_root[o, t]`` is the root node of tree t (-1: the tree is empty).

Nodes (preorder per tree, so a child's index is always larger than its parent's):
``node_leaf[i] >= 0`` makes node i a leaf whose distribution is
``leaf_values/leaf_probs[leaf_start[l]:leaf_start[l + 1]]``; otherwise node i tests input
``node_feature[i]`` with ``node_kind[i]`` (0: ``x > threshold``, 1: ``x == threshold``) and
goes to ``node_true[i]`` if the test passes, else ``node_false[i]``.

Inputs of a query: the state, the action one-hot, and for ``history`` k > 0 the last k
actions one-hot (most recent first).

Novelty (TEXPLORE-VANIR) needs the real experience: ``visit_states`` are the distinct states
where each action was taken, grouped by action: rows ``visit_start[a]:visit_start[a + 1]``;
``visit_counts`` (optional in :meth:`ForestSnapshot.from_dict`, ones when absent) says how
many times each of those (state, action) pairs was experienced (explicit exploration);
``visit_rewards`` and ``visit_terms`` (optional, NaN when absent) the sums of their observed
rewards and terminations, so a planner can trust what was seen in a state over what the
forest generalises there.

M5 outputs (continuous features, optionally the reward): ``output_kind[o]`` is 0 for a C4.5
output (the trees above) and 1 for an M5 regression-tree output, whose trees are stacked in
the ``m5_*`` arrays (``m5_root[o, t]`` the root node of tree t, -1: empty or not M5; nodes in
preorder per tree, ``m5_feature`` -1 at a leaf, ``x[f] <= m5_threshold`` goes ``m5_left``,
``m5_coef`` (nodes, n_inputs + 1) each node's linear model, weights then intercept,
``m5_count`` rows per node for smoothing with ``m5_smooth_k[o]``). An M5 output's
distribution is its non-empty trees' predictions as equally likely outcomes (the
reference's reading: sampling picks one tree uniformly); its disagreement is the trees'
population std divided by ``m5_range[o]`` (the output's range), capped at 1. All these keys
are optional in :meth:`ForestSnapshot.from_dict`: without them every output is C4.5.

Joint effects (``joint`` 1): the state's change is one outcome, predicted by one C4.5 output
after the termination flag (``joint_output``), whose leaf values are row indices into
``joint_vectors`` (one row per distinct change vector seen, or next state without
``relative``); the per-feature outputs then have no trees. A sampled next state is then
always a change seen together, where per-feature draws combine changes no real step made.
Both keys are optional (absent: 0 and no rows).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, NamedTuple

import numba as nb
import numpy as np

NO_DATA_REWARD = -0.001  # a model with no reward data predicts this (and self-transitions)
PROB_TOL = 1e-6

_ARRAYS: dict[str, tuple[Any, int]] = {
    # name: (dtype, ndim)
    "lows": (np.float64, 1),
    "highs": (np.float64, 1),
    "output_tol": (np.float64, 1),
    "tree_root": (np.int32, 2),
    "node_feature": (np.int32, 1),
    "node_kind": (np.int8, 1),
    "node_threshold": (np.float64, 1),
    "node_true": (np.int32, 1),
    "node_false": (np.int32, 1),
    "node_leaf": (np.int32, 1),
    "leaf_start": (np.int64, 1),
    "leaf_values": (np.float64, 1),
    "leaf_probs": (np.float64, 1),
    "visit_states": (np.float64, 2),
    "visit_start": (np.int64, 1),
}
# Optional arrays: absent from a dict, they take a default built from the others.
_OPTIONAL: dict[str, tuple[Any, int]] = {
    "visit_counts": (np.int64, 1),
    "visit_rewards": (np.float64, 1),
    "visit_terms": (np.float64, 1),
    "output_kind": (np.int8, 1),
    "m5_root": (np.int32, 2),
    "m5_feature": (np.int32, 1),
    "m5_threshold": (np.float64, 1),
    "m5_left": (np.int32, 1),
    "m5_right": (np.int32, 1),
    "m5_coef": (np.float64, 2),
    "m5_count": (np.int64, 1),
    "m5_smooth_k": (np.float64, 1),
    "m5_range": (np.float64, 1),
    "joint_vectors": (np.float64, 2),
}
KIND_C45, KIND_M5 = 0, 1
_INTS = ("dim", "num_actions", "history", "n_trees", "relative", "episodic", "num_experiences")


class Prediction(NamedTuple):
    """The averaged model's answer for one (state, action[, history])."""

    values: list[np.ndarray]  # per feature: possible next values (sorted)
    probs: list[np.ndarray]  # per feature: their probabilities
    reward: float  # expected reward
    term_prob: float  # probability the step ends the task
    disagreement: float  # trees' disagreement summed over all outputs (0 when they agree)
    confidence: float  # 1 - disagreement averaged over features, reward, termination


@dataclass(frozen=True)
class ForestSnapshot:
    dim: int
    num_actions: int
    history: int
    n_trees: int
    relative: int
    episodic: int
    num_experiences: int
    lows: np.ndarray
    highs: np.ndarray
    output_tol: np.ndarray
    tree_root: np.ndarray
    node_feature: np.ndarray
    node_kind: np.ndarray
    node_threshold: np.ndarray
    node_true: np.ndarray
    node_false: np.ndarray
    node_leaf: np.ndarray
    leaf_start: np.ndarray
    leaf_values: np.ndarray
    leaf_probs: np.ndarray
    visit_states: np.ndarray
    visit_start: np.ndarray
    visit_counts: np.ndarray | None = None  # None: each visited pair counted once
    visit_rewards: np.ndarray | None = None  # None: unknown (NaN)
    visit_terms: np.ndarray | None = None  # None: unknown (NaN)
    # M5 outputs (None: every output is C4.5), see the module docstring.
    output_kind: np.ndarray | None = None
    m5_root: np.ndarray | None = None
    m5_feature: np.ndarray | None = None
    m5_threshold: np.ndarray | None = None
    m5_left: np.ndarray | None = None
    m5_right: np.ndarray | None = None
    m5_coef: np.ndarray | None = None
    m5_count: np.ndarray | None = None
    m5_smooth_k: np.ndarray | None = None
    m5_range: np.ndarray | None = None
    joint: int = 0  # 1: the state's change is one outcome of output ``joint_output``
    joint_vectors: np.ndarray | None = None  # (outcomes, dim): each joint outcome's vector

    def __post_init__(self) -> None:
        if self.visit_counts is None:
            object.__setattr__(self, "visit_counts",
                               np.ones(self.visit_states.shape[0], dtype=np.int64))
        n_out = self.n_outputs
        n_visits = self.visit_states.shape[0]
        defaults = {
            "visit_rewards": lambda: np.full(n_visits, np.nan),
            "visit_terms": lambda: np.full(n_visits, np.nan),
            "output_kind": lambda: np.zeros(n_out, np.int8),
            "m5_root": lambda: np.full((n_out, self.n_trees), -1, np.int32),
            "m5_feature": lambda: np.empty(0, np.int32),
            "m5_threshold": lambda: np.empty(0),
            "m5_left": lambda: np.empty(0, np.int32),
            "m5_right": lambda: np.empty(0, np.int32),
            "m5_coef": lambda: np.empty((0, self.n_inputs + 1)),
            "m5_count": lambda: np.empty(0, np.int64),
            "m5_smooth_k": lambda: np.zeros(n_out),
            "m5_range": lambda: np.ones(n_out),
            "joint_vectors": lambda: np.empty((0, self.dim)),
        }
        for k, make in defaults.items():
            if getattr(self, k) is None:
                object.__setattr__(self, k, make())

    # -- sizes ----------------------------------------------------------------------------

    @property
    def n_outputs(self) -> int:
        return self.dim + 1 + int(self.episodic) + int(self.joint)

    @property
    def joint_output(self) -> int:
        """The joint effects' output index, -1 for per-feature outputs."""
        return self.dim + 1 + int(self.episodic) if self.joint else -1

    @property
    def n_inputs(self) -> int:
        return self.dim + self.num_actions * (1 + self.history)

    @property
    def max_leaf_size(self) -> int:
        return int(np.diff(self.leaf_start).max()) if self.leaf_start.size > 1 else 1

    def arrays(self) -> tuple:
        """The arrays the jitted inference takes, in its argument order."""
        return (
            self.tree_root,
            self.node_feature,
            self.node_kind,
            self.node_threshold,
            self.node_true,
            self.node_false,
            self.node_leaf,
            self.leaf_start,
            self.leaf_values,
            self.leaf_probs,
            self.output_tol,
            self.output_kind,
            self.m5_root,
            self.m5_feature,
            self.m5_threshold,
            self.m5_left,
            self.m5_right,
            self.m5_coef,
            self.m5_count,
            self.m5_smooth_k,
            self.m5_range,
            self.joint_vectors,
            np.array([self.joint_output], dtype=np.int64),
        )

    # -- serialisation --------------------------------------------------------------------

    def to_dict(self) -> dict[str, np.ndarray | int | float]:
        d: dict[str, np.ndarray | int | float] = {k: getattr(self, k)
                                                  for k in (*_ARRAYS, *_OPTIONAL)}
        for k in _INTS:
            d[k] = int(getattr(self, k))
        d["joint"] = int(self.joint)
        return d

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> ForestSnapshot:
        """Build from :meth:`to_dict` output, checking everything; ValueError on bad data."""
        if not isinstance(d, dict):
            raise ValueError(f"forest snapshot must be a dict, got {type(d).__name__}")
        missing = [k for k in (*_ARRAYS, *_INTS) if k not in d]
        if missing:
            raise ValueError(f"forest snapshot lacks {missing}")
        ints: dict[str, int] = {}
        for k in _INTS:
            v = d[k]
            if isinstance(v, bool) or not isinstance(v, int | np.integer):
                raise ValueError(f"{k} must be an integer, got {type(v).__name__}")
            ints[k] = int(v)
        joint = d.get("joint", 0)
        if isinstance(joint, bool) or not isinstance(joint, int | np.integer) or \
                int(joint) not in (0, 1):
            raise ValueError(f"joint must be 0 or 1, got {joint!r}")
        ints["joint"] = int(joint)
        arrs = {k: checked_array(k, d[k], dt, nd) for k, (dt, nd) in _ARRAYS.items()}
        for k, (dt, nd) in _OPTIONAL.items():
            if d.get(k) is not None:
                arrs[k] = checked_array(k, d[k], dt, nd)
        snap = cls(**ints, **arrs)
        problem = snap._problem()
        if problem is not None:
            raise ValueError(f"invalid forest snapshot: {problem}")
        return snap

    def _problem(self) -> str | None:  # noqa: C901 - one check per line reads best
        if self.dim < 1 or self.num_actions < 1 or self.n_trees < 1:
            return "dim, num_actions and n_trees must be >= 1"
        if self.history < 0 or self.num_experiences < 0:
            return "history and num_experiences must be >= 0"
        if self.relative not in (0, 1) or self.episodic not in (0, 1) or \
                self.joint not in (0, 1):
            return "relative, episodic and joint must be 0 or 1"
        if self.lows.shape != (self.dim,) or self.highs.shape != (self.dim,):
            return f"lows/highs must have shape ({self.dim},)"
        if not (np.all(np.isfinite(self.lows)) and np.all(np.isfinite(self.highs))):
            return "lows/highs must be finite"
        if np.any(self.lows > self.highs):
            return "some feature has low > high"
        if self.output_tol.shape != (self.n_outputs,) or np.any(~(self.output_tol >= 0)):
            return f"output_tol must be ({self.n_outputs},) non-negative"
        if self.tree_root.shape != (self.n_outputs, self.n_trees):
            return f"tree_root has shape {self.tree_root.shape}, expected " \
                   f"({self.n_outputs}, {self.n_trees})"
        n = self.node_feature.size
        for k in ("node_kind", "node_threshold", "node_true", "node_false", "node_leaf"):
            if getattr(self, k).shape != (n,):
                return f"{k} must have shape ({n},) like node_feature"
        if np.any((self.tree_root < -1) | (self.tree_root >= n)):
            return "tree_root out of range"
        n_leaves = self.leaf_start.size - 1
        if n_leaves < 0 or self.leaf_start[0] != 0:
            return "leaf_start must start at 0"
        if np.any(np.diff(self.leaf_start) < 1):
            return "every leaf needs at least one outcome (leaf_start strictly increasing)"
        if self.leaf_start[-1] != self.leaf_values.size or self.leaf_values.shape != \
                self.leaf_probs.shape:
            return "leaf_start must end at len(leaf_values) == len(leaf_probs)"
        if not np.all(np.isfinite(self.leaf_values)):
            return "leaf_values must be finite"
        if np.any(~(self.leaf_probs >= 0)) or np.any(self.leaf_probs > 1 + PROB_TOL):
            return "leaf_probs must be in [0, 1]"
        if n_leaves and np.any(
            np.abs(np.add.reduceat(self.leaf_probs, self.leaf_start[:-1]) - 1) > PROB_TOL
        ):
            return "each leaf's probabilities must sum to 1"
        leaf = self.node_leaf >= 0
        if np.any(self.node_leaf >= n_leaves):
            return "node_leaf out of range"
        internal = ~leaf
        idx = np.arange(n)
        if np.any(internal & ((self.node_true <= idx) | (self.node_false <= idx))):
            return "an internal node's children must come after it (preorder)"
        if np.any(internal & ((self.node_true >= n) | (self.node_false >= n))):
            return "child index out of range"
        if np.any(internal & ((self.node_feature < 0) | (self.node_feature >= self.n_inputs))):
            return f"node_feature out of range 0..{self.n_inputs - 1}"
        if np.any(internal & (self.node_kind != 0) & (self.node_kind != 1)):
            return "node_kind must be 0 (>) or 1 (==)"
        if not np.all(np.isfinite(self.node_threshold[internal])):
            return "node_threshold must be finite"
        if self.visit_states.ndim != 2 or self.visit_states.shape[1] != self.dim:
            return f"visit_states must have shape (k, {self.dim})"
        vs = self.visit_start
        if vs.shape != (self.num_actions + 1,) or vs[0] != 0 or np.any(np.diff(vs) < 0) or \
                vs[-1] != self.visit_states.shape[0]:
            return "visit_start must be non-decreasing offsets 0..len(visit_states), one per action"
        if not np.all(np.isfinite(self.visit_states)):
            return "visit_states must be finite"
        vc = self.visit_counts
        if vc is None or vc.shape != (self.visit_states.shape[0],) or np.any(vc < 1):
            return "visit_counts must be one count >= 1 per row of visit_states"
        for k in ("visit_rewards", "visit_terms"):
            v = getattr(self, k)
            if v.shape != (self.visit_states.shape[0],) or np.any(np.isinf(v)):
                return f"{k} must be one finite sum (or NaN: unknown) per row of visit_states"
        if np.any(self.visit_terms < 0) or np.any(self.visit_terms > vc):
            return "visit_terms must be between 0 and the row's visit count"
        return self._m5_problem()

    def _m5_problem(self) -> str | None:  # noqa: C901
        n_out = self.n_outputs
        kind = self.output_kind
        if kind.shape != (n_out,) or np.any((kind != KIND_C45) & (kind != KIND_M5)):
            return f"output_kind must be ({n_out},) of 0 (C4.5) or 1 (M5)"
        if self.m5_root.shape != (n_out, self.n_trees):
            return f"m5_root must have shape ({n_out}, {self.n_trees})"
        for k in ("m5_smooth_k", "m5_range"):
            v = getattr(self, k)
            if v.shape != (n_out,) or not np.all(np.isfinite(v)):
                return f"{k} must be ({n_out},) finite"
        if np.any(self.m5_smooth_k < 0) or np.any(self.m5_range <= 0):
            return "m5_smooth_k must be >= 0 and m5_range > 0"
        m = self.m5_feature.size
        for k in ("m5_threshold", "m5_left", "m5_right", "m5_count"):
            if getattr(self, k).shape != (m,):
                return f"{k} must have shape ({m},) like m5_feature"
        if self.m5_coef.shape != (m, self.n_inputs + 1):
            return f"m5_coef must have shape ({m}, {self.n_inputs + 1})"
        if not (np.all(np.isfinite(self.m5_coef)) and np.all(np.isfinite(self.m5_threshold))):
            return "m5_coef and m5_threshold must be finite"
        if np.any(self.m5_count < 0):
            return "m5_count must be >= 0"
        feat, lft, rgt = self.m5_feature, self.m5_left, self.m5_right
        internal = feat >= 0
        idx = np.arange(m)
        if np.any(feat < -1) or np.any(feat >= self.n_inputs):
            return f"m5_feature out of range -1..{self.n_inputs - 1}"
        if np.any(internal & ((lft <= idx) | (rgt <= idx) | (lft >= m) | (rgt >= m))):
            return "an M5 node's children must come after it (preorder) and exist"
        if np.any(~internal & ((lft != -1) | (rgt != -1))):
            return "an M5 leaf's children must be -1"
        if np.any((self.m5_root < -1) | (self.m5_root >= m)):
            return "m5_root out of range"
        is_m5 = kind == KIND_M5
        if np.any(self.tree_root[is_m5] >= 0):
            return "an M5 output must have no C4.5 trees (tree_root -1)"
        if np.any(self.m5_root[~is_m5] >= 0):
            return "a C4.5 output must have no M5 trees (m5_root -1)"
        return self._joint_problem()

    def _joint_problem(self) -> str | None:
        jv = self.joint_vectors
        if jv.ndim != 2 or jv.shape[1] != self.dim or not np.all(np.isfinite(jv)):
            return f"joint_vectors must be finite with shape (k, {self.dim})"
        if not self.joint:
            return None if jv.shape[0] == 0 else "joint_vectors given without joint = 1"
        jo = self.joint_output
        if self.output_kind[jo] != KIND_C45:
            return "the joint output must be C4.5"
        if np.any(self.tree_root[: self.dim] >= 0) or np.any(self.m5_root[: self.dim] >= 0):
            return "with joint = 1 the per-feature outputs must have no trees"
        # Each tree's nodes are contiguous (preorder, trees one after another).
        starts = np.sort(self.tree_root[self.tree_root >= 0].ravel()).tolist()
        ends = dict(zip(starts, [*starts[1:], self.node_leaf.size], strict=False))
        for root in self.tree_root[jo]:
            if root < 0:
                continue
            leaves = self.node_leaf[root: ends[int(root)]]
            for lf in leaves[leaves >= 0]:
                v = self.leaf_values[self.leaf_start[lf]: self.leaf_start[lf + 1]]
                if np.any((v != np.rint(v)) | (v < 0) | (v >= jv.shape[0])):
                    return f"joint outcomes must be row indices 0..{jv.shape[0] - 1} of " \
                           "joint_vectors"
        return None

    # -- inference (Python entry points over the jitted core) ------------------------------

    def encode(self, state: Any, action: int, history: Any = ()) -> np.ndarray:
        return encode_input(
            np.asarray(state, dtype=np.float64), int(action),
            np.asarray(history, dtype=np.int64), self.num_actions, self.history,
        )

    def predict(self, state: Any, action: int, history: Any = ()) -> Prediction:
        s = np.asarray(state, dtype=np.float64)
        x = self.encode(s, action, history)
        arrs = self.arrays()
        cap = self.n_trees * self.max_leaf_size
        buf_v = np.empty(cap)
        buf_p = np.empty(cap)
        values, probs = [], []
        dis_sum = 0.0
        if self.joint:
            k, dis = output_distribution(arrs, self.joint_output, x, buf_v, buf_p)
            # The same disagreement for each feature, so sums and means keep their scale.
            dis_sum += dis * self.dim
            rows = self.joint_vectors[buf_v[:k].astype(np.int64)]
            for f in range(self.dim):
                if k == 0:
                    values.append(np.array([s[f]]))
                    probs.append(np.array([1.0]))
                    continue
                v = rows[:, f] + (s[f] if self.relative else 0.0)
                uniq, inv = np.unique(v, return_inverse=True)
                values.append(uniq)
                probs.append(np.bincount(inv, weights=buf_p[:k], minlength=uniq.size))
        for f in range(self.dim if self.joint else 0, self.dim):  # per-feature outputs
            k, dis = output_distribution(arrs, f, x, buf_v, buf_p)
            dis_sum += dis
            if k == 0:  # no data: the feature stays put
                values.append(np.array([s[f]]))
                probs.append(np.array([1.0]))
                continue
            v = buf_v[:k] + (s[f] if self.relative else 0.0)
            values.append(v.copy())
            probs.append(buf_p[:k].copy())
        k, dis = output_distribution(arrs, self.dim, x, buf_v, buf_p)
        dis_sum += dis
        reward = float(buf_v[:k] @ buf_p[:k]) if k else NO_DATA_REWARD
        term, dis_t = 0.0, 0.0
        if self.episodic:
            k, dis_t = output_distribution(arrs, self.dim + 1, x, buf_v, buf_p)
            term = float(min(max(buf_v[:k] @ buf_p[:k], 0.0), 1.0)) if k else 0.0
        dis_sum += dis_t
        n_measures = self.dim + 1 + int(self.episodic)
        return Prediction(values, probs, reward, term, dis_sum, 1.0 - dis_sum / n_measures)

    def novelty(self, state: Any, action: int) -> float:
        """L1 distance (each feature over its range) to the nearest real state where
        ``action`` was taken; the largest possible distance if it never was."""
        return float(novelty_core(np.asarray(state, dtype=np.float64), int(action),
                                  self.visit_states, self.visit_start, self.lows, self.highs))

    def sample(self, state: Any, action: int, history: Any = ()) -> tuple[np.ndarray, float, bool]:
        """One sampled (next state, expected reward, terminal) from the averaged model
        (numba's generator; seed it with :func:`seed_sampler`)."""
        s = np.asarray(state, dtype=np.float64)
        x = self.encode(s, action, history)
        out = np.empty(self.dim)
        cap = self.n_trees * self.max_leaf_size
        r, term = sample_core(self.arrays(), s, x, self.dim, self.relative, self.episodic,
                              out, np.empty(cap), np.empty(cap))
        return out, float(r), bool(term)


def checked_array(name: str, value: Any, dtype: Any, ndim: int) -> np.ndarray:
    """``value`` as a contiguous ``dtype`` array of ``ndim`` dimensions; ValueError if it
    cannot be one without losing values. Every snapshot format decodes through this."""
    try:
        arr = np.asarray(value)
    except Exception as exc:  # noqa: BLE001 - any conversion failure is bad data
        raise ValueError(f"{name} is not an array: {exc}") from exc
    if arr.ndim != ndim:
        raise ValueError(f"{name} must be {ndim}-D, got shape {arr.shape}")
    if arr.size and not np.can_cast(arr.dtype, dtype, casting="same_kind"):
        raise ValueError(f"{name} has dtype {arr.dtype}, expected {np.dtype(dtype)}")
    if np.issubdtype(np.dtype(dtype), np.integer) and arr.size and \
            np.issubdtype(arr.dtype, np.integer):
        info = np.iinfo(dtype)
        if arr.min() < info.min or arr.max() > info.max:
            raise ValueError(f"{name} values do not fit {np.dtype(dtype)}")
    return np.ascontiguousarray(arr, dtype=dtype)


# -- jitted core ------------------------------------------------------------------------------


@nb.njit(cache=True)
def encode_input(state, action, history, num_actions, n_hist):
    """State, action one-hot, then ``n_hist`` past actions one-hot (missing ones all-zero)."""
    dim = state.size
    x = np.zeros(dim + num_actions * (1 + n_hist))
    x[:dim] = state
    x[dim + action] = 1.0
    for k in range(min(n_hist, history.size)):
        h = history[k]
        if 0 <= h < num_actions:
            x[dim + num_actions * (1 + k) + h] = 1.0
    return x


@nb.njit(cache=True)
def walk(node, x, node_feature, node_kind, node_threshold, node_true, node_false, node_leaf):
    """Leaf index reached from ``node`` by input ``x``."""
    while node_leaf[node] < 0:
        v = x[node_feature[node]]
        t = node_threshold[node]
        ok = v > t if node_kind[node] == 0 else v == t
        node = node_true[node] if ok else node_false[node]
    return node_leaf[node]


@nb.njit(cache=True)
def _m5_tree_predict(root, feature, threshold, left, right, coef, count, smooth_k, x):
    """Smoothed prediction of the M5 tree rooted at ``root`` (the same float operations as
    services/learner/texplore/m5.py's ``m5_predict_at``)."""
    node = root
    acc = 0.0
    w = 1.0
    d = coef.shape[1] - 1
    while True:
        q = coef[node, d]
        for j in range(d):
            q += coef[node, j] * x[j]
        if feature[node] < 0:
            return acc + w * q
        child = left[node] if x[feature[node]] <= threshold[node] else right[node]
        if smooth_k > 0.0:
            nc = float(count[child])
            acc += w * (smooth_k / (nc + smooth_k)) * q
            w = w * (nc / (nc + smooth_k))
        node = child


@nb.njit(cache=True)
def m5_distribution(arrs, out, x, buf_v, buf_p):
    """M5 output ``out``: the non-empty trees' predictions (sorted) as equally likely
    outcomes into ``buf_v/buf_p``; returns (n, disagreement = std / range, at most 1)."""
    tree_root = arrs[12]
    n_trees = tree_root.shape[1]
    m = 0
    for t in range(n_trees):
        r = tree_root[out, t]
        if r >= 0:
            buf_v[m] = _m5_tree_predict(r, arrs[13], arrs[14], arrs[15], arrs[16], arrs[17],
                                        arrs[18], arrs[19][out], x)
            m += 1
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
    return m, min(np.sqrt(var / m) / arrs[20][out], 1.0)


@nb.njit(cache=True)
def output_distribution(arrs, out, x, buf_v, buf_p):
    """Distribution of output ``out`` (C4.5 or M5 by ``output_kind``), see
    :func:`c45_distribution` and :func:`m5_distribution`."""
    if arrs[11][out] == 1:
        return m5_distribution(arrs, out, x, buf_v, buf_p)
    return c45_distribution(arrs, out, x, buf_v, buf_p)


@nb.njit(cache=True)
def c45_distribution(arrs, out, x, buf_v, buf_p):
    """Averaged distribution of output ``out`` into ``buf_v/buf_p`` (sorted values);
    returns (number of outcomes, disagreement). 0 outcomes: every tree is empty.

    Disagreement: the mean over trees of the total-variation distance between a tree's
    distribution and the average (0 when all trees agree, at most 1).
    """
    tree_root, node_feature, node_kind, node_threshold = arrs[0], arrs[1], arrs[2], arrs[3]
    node_true, node_false, node_leaf, leaf_start = arrs[4], arrs[5], arrs[6], arrs[7]
    leaf_values, leaf_probs, output_tol = arrs[8], arrs[9], arrs[10]
    n_trees = tree_root.shape[1]
    leaves = np.empty(n_trees, dtype=np.int64)
    m = 0
    for t in range(n_trees):
        r = tree_root[out, t]
        if r >= 0:
            leaves[m] = walk(r, x, node_feature, node_kind, node_threshold, node_true,
                             node_false, node_leaf)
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
    tol = output_tol[out]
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


@nb.njit(cache=True)
def output_mean(arrs, out, x, buf_v, buf_p, empty):
    """Expected value of output ``out`` (``empty`` when no tree has data) and the trees'
    disagreement, as :func:`output_distribution` gives it."""
    n, dis = output_distribution(arrs, out, x, buf_v, buf_p)
    if n == 0:
        return empty, dis
    mean = 0.0
    for q in range(n):
        mean += buf_v[q] * buf_p[q]
    return mean, dis


@nb.njit(cache=True)
def novelty_core(state, action, visit_states, visit_start, lows, highs):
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


@nb.njit(cache=True)
def visit_stats_core(key, action, visit_keys, visit_start, visit_counts, visit_rewards,
                     visit_terms):
    """(experiences, reward sum, termination sum) of (a state with ``key``, ``action``);
    ``visit_keys`` holds one key per row of ``visit_states`` (the planner's ``state_key``)."""
    n = 0
    r = 0.0
    t = 0.0
    for q in range(visit_start[action], visit_start[action + 1]):
        if visit_keys[q] == key:
            n += visit_counts[q]
            r += visit_rewards[q]
            t += visit_terms[q]
    return n, r, t


@nb.njit(cache=True)
def _draw(values, probs, n):
    u = np.random.random()
    acc = 0.0
    for q in range(n):
        acc += probs[q]
        if u < acc:
            return values[q]
    return values[n - 1]


@nb.njit(cache=True)
def sample_core(arrs, state, x, dim, relative, episodic, out, buf_v, buf_p):
    """Sample termination then each feature into ``out``; returns (expected reward, term)."""
    reward, _ = output_mean(arrs, dim, x, buf_v, buf_p, NO_DATA_REWARD)
    term = False
    if episodic:
        p, _ = output_mean(arrs, dim + 1, x, buf_v, buf_p, np.nan)
        if not np.isnan(p):  # no data: no draw, so the generator's stream is as it was
            term = np.random.random() < p
    joint = arrs[22][0]
    if joint >= 0:  # one draw of the whole change
        n, _ = output_distribution(arrs, joint, x, buf_v, buf_p)
        if n == 0:
            out[:] = state
        else:
            row = arrs[21][int(_draw(buf_v, buf_p, n))]
            for f in range(dim):
                out[f] = state[f] + row[f] if relative else row[f]
        return reward, term
    for f in range(dim):
        n, _ = output_distribution(arrs, f, x, buf_v, buf_p)
        if n == 0:
            out[f] = state[f]
        else:
            v = _draw(buf_v, buf_p, n)
            out[f] = state[f] + v if relative else v
    return reward, term


@nb.njit(cache=True)
def seed_sampler(seed):
    """Seed numba's generator used by the jitted samplers and the planner."""
    np.random.seed(seed)
