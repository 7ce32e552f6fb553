"""The TEXPLORE model: factored forests over (state, action[, history]).

One forest per state feature (its change s2_i - s_i with ``relative``, else s2_i), one for
the reward and, in episodic tasks, one for termination. All forests share one input table
(a row per experience); each C4.5 tree keeps the row indices it received.

Continuous features (``FeatureSpec.discrete == False``; ``m5="auto"``, the default) get an
M5 regression-tree forest (:class:`~services.learner.texplore.m5_forest.M5Forest`, same
inputs, same bagging 0.55 and skip probability) instead of C4.5; ``m5="none"`` keeps C4.5
everywhere (continuous values then merge within 1e-4 x range), ``m5="all"`` uses M5 for
every feature. ``continuous_reward=True`` gives the reward an M5 forest too (default C4.5:
most tasks' rewards take a few values). Termination is always C4.5 (a 0/1 output).
An M5 output predicts each tree's value as an equally likely outcome (the reference's
reading; sampling picks one tree uniformly) and its disagreement is the trees' std divided
by the output's range. ``smooth_k`` (default 0, no smoothing, as the reference; measured
better, docs/m5.md) goes to every M5 tree. ``leaf_shrink`` k (default 0, the reference's raw
leaf counts) shrinks every C4.5 leaf's distribution towards its ancestors'
(:func:`~services.learner.texplore.c45.shrunk_leaf_distributions`).

``joint=True`` (discrete features only) learns the state's change as one outcome: one C4.5
forest after the termination one, whose classes are the distinct change vectors seen (next
states without ``relative``), in place of the per-feature forests. The reference factors
the change per feature, which on many correlated features (Light World's twelve light
sensors move together with the agent) combines changes no real step makes.

``relations=True`` (an env whose description declares ``objects``) appends the env's
declared relations (:mod:`shared.relations`: Taxi's ``on(taxi, passenger)``,
``touch_n(taxi, wall)``, ...) to every input as 0/1 columns, computed from the state: one
split can then say where a pickup succeeds, where the raw features need a split per
landmark cell. They are inputs only; the snapshot says how many there are, and a planner
computes them for simulated states from the same description. With ``relation_ties`` (the
default) a relation's test wins an exact tie with a raw input's in every C4.5 tree: where
``passenger > 2`` and ``in_taxi(passenger)`` split the experiences alike (no passenger at
landmark 3 seen yet), the relation's reading is the one that generalises.
"""

from __future__ import annotations

import json
from array import array
from typing import Any

import numpy as np

from services.learner.texplore.c45 import C45Tree, shrunk_leaf_distributions
from services.learner.texplore.experience_columns import ExperienceColumns
from services.learner.texplore.forest import Forest
from services.learner.texplore.m5_forest import M5Forest
from shared.description import EnvSpec
from shared.forest.format import KIND_C45, KIND_M5, C45Nodes, ForestSnapshot, M5Nodes
from shared.forest.inference import NO_DATA_REWARD, Prediction, encode_input
from shared.relations import Relations
from shared.transition import Transition

MERGE_FRACTION = 1e-4  # outcomes closer than this fraction of the output's range merge
JOINT_TOL = 0.25  # joint outcomes are row indices: integers never merge
M5_MODES = ("auto", "none", "all")


class M5Output:
    """An M5 forest for one model output, with the bag memberships kept for checkpoints."""

    def __init__(self, n_trees: int, skip_prob: float, bag_prob: float, value_range: float,
                 seed: Any, smooth_k: float) -> None:
        if isinstance(seed, np.random.SeedSequence):
            seed = int(seed.generate_state(1)[0])
        self.forest = M5Forest(n_trees=n_trees, bag_prob=bag_prob, skip_prob=skip_prob,
                               seed=seed, smooth_k=smooth_k)
        self.range = max(float(value_range), 1e-9)
        self.membership: list[array[int]] = [array("q") for _ in range(n_trees)]

    @property
    def rng(self) -> np.random.Generator:
        return self.forest.rng

    @property
    def trees(self) -> list:
        return self.forest.trees

    def add(self, i: int, value: float, x: np.ndarray) -> None:
        row = x[i]
        for t in np.nonzero(self.forest.draw_bags(1)[0])[0]:
            self.membership[t].append(i)
            self.forest.trees[t].add(row, float(value))
        self.forest.num_experiences += 1

    def refit(self, x: np.ndarray, values: np.ndarray, membership: list[list[int]]) -> None:
        self.membership = [array("q", m) for m in membership]
        for tree, rows in zip(self.forest.trees, self.membership, strict=True):
            if rows:
                r = np.asarray(rows, dtype=np.int64)
                tree.fit(x[r], np.asarray(values, dtype=np.float64)[r])
        self.forest.num_experiences = int(np.asarray(values).size)

    def tree_values(self, x: np.ndarray) -> np.ndarray:
        return self.forest.tree_predictions(x)

    def disagreement(self, x: np.ndarray) -> float:
        preds = self.tree_values(x)
        if preds.size == 0:
            return 0.0
        return min(float(np.sqrt(np.mean((preds - preds.mean()) ** 2))) / self.range, 1.0)


class TexploreModel:
    def __init__(
        self,
        spec: EnvSpec,
        n_trees: int = 5,
        skip_prob: float = 0.2,
        bag_prob: float = 0.55,
        relative: bool = True,
        history: int = 0,
        seed: int = 0,
        m5: str = "auto",
        continuous_reward: bool = False,
        smooth_k: float = 0.0,
        leaf_shrink: float = 0.0,
        joint: bool = False,
        relations: bool = False,
        relation_ties: bool = True,
    ) -> None:
        if history < 0:
            raise ValueError(f"history must be >= 0, got {history}")
        if m5 not in M5_MODES:
            raise ValueError(f"m5 must be one of {M5_MODES}, got {m5!r}")
        if not smooth_k >= 0:
            raise ValueError(f"smooth_k must be >= 0, got {smooth_k}")
        self.m5 = m5
        self.continuous_reward = bool(continuous_reward)
        self.smooth_k = float(smooth_k)
        if not leaf_shrink >= 0:
            raise ValueError(f"leaf_shrink must be >= 0, got {leaf_shrink}")
        self.leaf_shrink = float(leaf_shrink)
        continuous = [f.name for f in spec.features if not f.discrete]
        if joint and (continuous or m5 == "all"):
            raise ValueError("joint effects need discrete features learned by C4.5; "
                             + (f"{', '.join(continuous)} are continuous (discretise them "
                                "with the env option bins=N)" if continuous else
                                "m5 = \"all\" regresses them"))
        self.joint = bool(joint)
        if relations and spec.objects is None:
            raise ValueError(f"relations = true needs an env whose description declares "
                             f"objects and relations (taxi does); {spec.name} declares none: "
                             "set relations = false")
        self._relations = Relations(spec.objects) if relations and spec.objects else None
        self.relations = bool(relations)
        self.n_relations = 0 if self._relations is None else len(self._relations)
        self.spec = spec
        self.n_trees = n_trees
        self.skip_prob = skip_prob
        self.bag_prob = bag_prob
        self.relative = bool(relative)
        self.history = history
        self.seed = seed
        self.dim = spec.dim
        self.num_actions = spec.num_actions
        self.n_inputs = self.dim + self.num_actions * (1 + history) + self.n_relations
        # the relation inputs (the last ones) win the C4.5 trees' exact ties (-1: no preference)
        self._prefer_from = self.n_inputs - self.n_relations if self.n_relations and \
            relation_ties else -1
        # A learner shard trains only these outputs' forests (None: every output); each
        # forest has its own generator, so a shard's forests are the unsharded model's.
        self.owned: frozenset[int] | None = None
        self._reset()

    def _reset(self) -> None:
        spec = self.spec
        ranges = [max(f.range, 1e-9) for f in spec.features]
        tols = [MERGE_FRACTION * r for r in ranges] + [MERGE_FRACTION * max(spec.reward_range,
                                                                             1e-9)]
        if spec.episodic:
            tols.append(MERGE_FRACTION)
        if self.joint:
            tols.append(JOINT_TOL)
        self._tols = np.array(tols)
        self.kinds = np.array(
            [KIND_M5 if self.m5 == "all" or (self.m5 == "auto" and not f.discrete) else KIND_C45
             for f in spec.features]
            + [KIND_M5 if self.continuous_reward else KIND_C45]
            + ([KIND_C45] if spec.episodic else []) + ([KIND_C45] if self.joint else []),
            dtype=np.int8)
        self._ranges = np.array(ranges + [max(spec.reward_range, 1e-9)]
                                + ([1.0] if spec.episodic else [])
                                + ([1.0] if self.joint else []))
        # Child o is SeedSequence(seed, spawn_key=(o,)): each forest's stream depends on
        # (seed, output index) alone, so a learner shard's forests match the whole's.
        seeds = np.random.SeedSequence(self.seed).spawn(len(tols))
        self.forests: list[Any] = [
            M5Output(self.n_trees, self.skip_prob, self.bag_prob, rng_, sq, self.smooth_k)
            if kind == KIND_M5 else
            Forest(self.n_trees, self.skip_prob, self.bag_prob, tol, np.random.default_rng(sq),
                   self.leaf_shrink, prefer_from=self._prefer_from)
            for tol, sq, kind, rng_ in zip(tols, seeds, self.kinds, self._ranges, strict=True)
        ]
        self._n = 0
        self._x = np.zeros((256, self.n_inputs))
        self._raw = ExperienceColumns(self.dim, self.history)
        self._recent: list[int] = []  # the last actions taken, most recent first
        # per action: state bytes -> [state, times the action was taken there]
        self._visits: list[dict[bytes, list[Any]]] = [{} for _ in range(self.num_actions)]
        self._flat_cache: dict[int, tuple[Any, C45Nodes, dict[int, int]]] = {}
        # Joint effects: each distinct change vector's row, in order of first arrival.
        self._joint_rows: dict[bytes, int] = {}
        self._joint_vectors: list[np.ndarray] = []
        self.version = 0

    # -- learning -------------------------------------------------------------------------

    def relation_inputs(self, state: np.ndarray) -> np.ndarray:
        """The state's relation columns, 0/1 (empty without ``relations``)."""
        if self._relations is None:
            return np.zeros(0)
        return self._relations.of(state).astype(np.float64)

    def encode(self, s: np.ndarray, a: int, h: np.ndarray) -> np.ndarray:
        """The trees' input row for (state, action, last actions ``h``)."""
        return encode_input(s, a, h, self.num_actions, self.history, self.relation_inputs(s))

    @property
    def num_experiences(self) -> int:
        return self._n

    def trained_outputs(self) -> list[int]:
        """The outputs whose forests learn (with joint effects not the per-feature ones)."""
        return [o for o in range(len(self.forests)) if not (self.joint and o < self.dim)]

    def train_only(self, outputs: list[int]) -> None:
        """From now on train only ``outputs``' forests (a learner shard's part); before the
        first experience, so every forest it trains has seen all of them."""
        if self._n:
            raise ValueError("a model can be sharded only before its first experience")
        unknown = sorted(set(outputs) - set(self.trained_outputs()))
        if unknown:
            raise ValueError(f"outputs {unknown} are not among this model's trained outputs "
                             f"{self.trained_outputs()}")
        self.owned = frozenset(outputs)

    def add_batch(self, transitions: list[Transition], histories: list[Any] | None = None) -> None:
        """Absorb every transition that arrived since the last update, in order.

        With ``history`` k > 0 the model tracks the last k actions itself (reset after an
        episode's last step, terminal or cut by the step cap) unless ``histories`` gives
        each transition's k previous actions.
        """
        for j, t in enumerate(transitions):
            hist = None if histories is None else histories[j]
            self.add(t, hist)

    def add(self, t: Transition, hist: Any = None) -> None:
        s = np.asarray(t.s, dtype=np.float64)
        s2 = np.asarray(t.s2, dtype=np.float64)
        a = int(t.a)
        if s.shape != (self.dim,) or s2.shape != (self.dim,):
            raise ValueError(f"transition states must have shape ({self.dim},)")
        if not 0 <= a < self.num_actions:
            raise ValueError(f"action {a} outside 0..{self.num_actions - 1}")
        h = np.asarray(self._recent[: self.history] if hist is None else hist, dtype=np.int64)
        h = np.r_[h, np.full(max(0, self.history - h.size), -1)][: self.history]
        i = self._n
        if i >= self._x.shape[0]:
            self._x = np.concatenate([self._x, np.zeros_like(self._x)])
        self._x[i] = self.encode(s, a, h)
        self._n += 1
        x = self._x
        for o, value in enumerate(self._outputs(s, float(t.r), s2, bool(t.terminal))):
            if value is not None and (self.owned is None or o in self.owned):
                self.forests[o].add(i, value, x)
        self._raw.append(s, a, float(t.r), s2, bool(t.terminal), h)
        self._count_visit(a, s, float(t.r), bool(t.terminal))
        if self.history:
            ended = t.terminal or t.truncated  # the next episode starts with no history
            self._recent = [] if ended else [a, *self._recent][: self.history]
        self.version += 1

    def _outputs(self, s: np.ndarray, r: float, s2: np.ndarray, terminal: bool
                 ) -> list[float | None]:
        """Each forest's target for one experience (None: that forest is not trained)."""
        change = s2 - s if self.relative else s2
        if not self.joint:
            features: list[float | None] = [float(v) for v in change]
            return features + [r] + ([float(terminal)] if self.spec.episodic else [])
        key = np.round(change + 0.0, 9).tobytes()
        row = self._joint_rows.get(key)
        if row is None:
            row = self._joint_rows[key] = len(self._joint_vectors)
            self._joint_vectors.append(change.copy())
        return [None] * self.dim + [r] + ([float(terminal)] if self.spec.episodic else []) \
            + [float(row)]

    def _count_visit(self, a: int, s: np.ndarray, r: float, terminal: bool) -> None:
        """Per action and distinct real state: [state, count, reward sum, terminations]."""
        entry = self._visits[a].setdefault((s + 0.0).tobytes(), [s, 0, 0.0, 0.0])
        entry[1] += 1
        entry[2] += r
        entry[3] += float(terminal)

    # -- prediction (in memory; the snapshot's jitted inference gives the same answer) -----

    def predict(self, state: Any, action: int, history: Any = ()) -> Prediction:
        s = np.asarray(state, dtype=np.float64)
        x = self.encode(s, int(action), np.asarray(history, dtype=np.int64))
        values, probs, dis = [], [], []
        if self.joint:
            jo = len(self.forests) - 1
            pred = _distribution(self.forests[jo], x)
            dis += [_disagreement(self.forests[jo], x)] * self.dim
            rows = np.array(self._joint_vectors).reshape(-1, self.dim)
            for f in range(self.dim):
                if pred is None:
                    values.append(np.array([s[f]]))
                    probs.append(np.array([1.0]))
                    continue
                v = rows[pred[0].astype(np.int64), f] + (s[f] if self.relative else 0.0)
                uniq, inv = np.unique(v, return_inverse=True)
                values.append(uniq)
                probs.append(np.bincount(inv, weights=pred[1], minlength=uniq.size))
        for f in range(self.dim if self.joint else 0, self.dim):  # per-feature forests
            pred = _distribution(self.forests[f], x)
            dis.append(_disagreement(self.forests[f], x))
            if pred is None:
                values.append(np.array([s[f]]))
                probs.append(np.array([1.0]))
            else:
                values.append(pred[0] + (s[f] if self.relative else 0.0))
                probs.append(pred[1])
        pred = _distribution(self.forests[self.dim], x)
        dis.append(_disagreement(self.forests[self.dim], x))
        reward = NO_DATA_REWARD if pred is None else float(pred[0] @ pred[1])
        term = 0.0
        if self.spec.episodic:
            pred = self.forests[self.dim + 1].predict(x)
            dis.append(_disagreement(self.forests[self.dim + 1], x))
            term = 0.0 if pred is None else float(np.clip(pred[0] @ pred[1], 0.0, 1.0))
        total = float(sum(dis))
        return Prediction(values, probs, reward, term, total, 1.0 - total / len(dis))

    # -- snapshot -------------------------------------------------------------------------

    def _flat_tree(self, key: int, tree: C45Tree, forest: Forest, class_values: np.ndarray
                   ) -> C45Nodes:
        """A tree's flat arrays (local indices); an unchanged shape only refreshes its dirty
        leaves' probs (the cached arrays are private: :meth:`snapshot` concatenates copies).
        With leaf shrinkage every count on a changed tree's paths moves its leaves, so a
        changed tree is flattened anew."""
        cached = self._flat_cache.get(key)
        shrunk: dict[int, np.ndarray] | None = None
        if forest.leaf_shrink > 0:
            if cached is not None and cached[0] == ("shrunk", tree.version, class_values.size):
                return cached[1]
            shrunk = shrunk_leaf_distributions(tree, forest.y, class_values.size,
                                               forest.leaf_shrink)
        elif cached is not None and cached[0] == tree.shape_version:
            flat, offsets = cached[1], cached[2]
            leaf_probs = flat.leaf_probs
            for n in tree.dirty_leaves:
                q0 = offsets[id(n)]
                leaf_probs[q0:q0 + n.counts.size] = n.counts / n.counts.sum()
            tree.dirty_leaves = []
            return flat
        nodes = tree.nodes_preorder()
        pos = {id(n): k for k, n in enumerate(nodes)}
        m = len(nodes)
        feat = np.zeros(m, np.int32)
        kind = np.zeros(m, np.int8)
        thr = np.zeros(m)
        tru = np.full(m, -1, np.int32)
        fal = np.full(m, -1, np.int32)
        leaf = np.full(m, -1, np.int32)
        starts, vals, probs = [0], [], []
        where: dict[int, int] = {}  # id(leaf node) -> its first outcome's offset
        for k, n in enumerate(nodes):
            if n.is_leaf:
                where[id(n)] = starts[-1]
                leaf[k] = len(starts) - 1
                if shrunk is None:
                    classes, p = n.classes, n.counts / n.counts.sum()
                else:
                    dense = shrunk[id(n)]
                    classes = np.nonzero(dense > 0)[0]
                    p = dense[classes] / dense[classes].sum()
                vals.append(class_values[classes])
                probs.append(p)
                starts.append(starts[-1] + classes.size)
            else:
                split = n.split
                assert split is not None  # an inner node
                feat[k], kind[k], thr[k] = split.feature, split.kind, split.threshold
                tru[k], fal[k] = pos[id(n.true)], pos[id(n.false)]
        flat = C45Nodes(feat, kind, thr, tru, fal, leaf, np.array(starts, np.int64),
                        np.concatenate(vals) if vals else np.empty(0),
                        np.concatenate(probs) if probs else np.empty(0))
        version = tree.shape_version if shrunk is None else ("shrunk", tree.version,
                                                              class_values.size)
        self._flat_cache[key] = (version, flat, where)
        tree.dirty_leaves = []
        return flat

    def snapshot(self) -> ForestSnapshot:
        """The model as flat arrays (unchanged trees reuse their cached arrays)."""
        n_out = len(self.forests)
        roots = np.full((n_out, self.n_trees), -1, np.int32)
        parts: list[C45Nodes] = []  # global indices; leaf_start without its leading 0
        n_nodes = n_leaves = n_vals = 0
        for o, forest in enumerate(self.forests):
            if isinstance(forest, M5Output):
                continue
            cv = np.asarray(forest.class_values, dtype=np.float64)
            for t, tree in enumerate(forest.trees):
                if tree.root is None:
                    continue
                flat = self._flat_tree(o * self.n_trees + t, tree, forest, cv)
                roots[o, t] = n_nodes
                internal = flat.leaf < 0
                parts.append(flat._replace(
                    true=np.where(internal, flat.true + n_nodes, -1),
                    false=np.where(internal, flat.false + n_nodes, -1),
                    leaf=np.where(internal, -1, flat.leaf + n_leaves),
                    leaf_start=flat.leaf_start[1:] + n_vals,
                ))
                n_nodes += flat.feature.size
                n_leaves += flat.leaf_start.size - 1
                n_vals += flat.leaf_values.size

        def cat(field: str, dtype: Any) -> np.ndarray:
            return np.concatenate([getattr(p, field) for p in parts]).astype(dtype) \
                if parts else np.empty(0, dtype)

        m5_root = np.full((n_out, self.n_trees), -1, np.int32)
        m5_parts = []
        m5_n = 0
        for o, forest in enumerate(self.forests):
            if not isinstance(forest, M5Output):
                continue
            fa = forest.forest.to_arrays()
            nodes = fa.nodes
            if nodes.feature.size == 0:
                continue
            m5_root[o] = np.where(fa.tree_root >= 0, fa.tree_root + m5_n, -1)
            m5_parts.append(nodes._replace(left=np.where(nodes.left >= 0, nodes.left + m5_n, -1),
                                           right=np.where(nodes.right >= 0, nodes.right + m5_n,
                                                          -1)))
            m5_n += nodes.feature.size
        m5 = M5Nodes(*(np.concatenate(col) for col in zip(*m5_parts, strict=True))) \
            if m5_parts else M5Nodes.empty(self.n_inputs)

        visit_rows = [np.array([e[0] for e in v.values()]).reshape(-1, self.dim)
                      for v in self._visits]
        visit_counts = np.array([e[1] for v in self._visits for e in v.values()], np.int64)
        visit_sums = np.array([e[2:] for v in self._visits for e in v.values()],
                              np.float64).reshape(-1, 2)
        return ForestSnapshot(
            dim=self.dim, num_actions=self.num_actions, history=self.history,
            n_trees=self.n_trees, relative=int(self.relative), episodic=int(self.spec.episodic),
            num_experiences=self._n, lows=self.spec.lows, highs=self.spec.highs,
            output_tol=self._tols.copy(), tree_root=roots,
            node_feature=cat("feature", np.int32), node_kind=cat("kind", np.int8),
            node_threshold=cat("threshold", np.float64), node_true=cat("true", np.int32),
            node_false=cat("false", np.int32), node_leaf=cat("leaf", np.int32),
            leaf_start=np.r_[0, cat("leaf_start", np.int64)].astype(np.int64),
            leaf_values=cat("leaf_values", np.float64),
            leaf_probs=cat("leaf_probs", np.float64),
            visit_states=np.concatenate(visit_rows) if self._n else np.empty((0, self.dim)),
            visit_start=np.r_[0, np.cumsum([r.shape[0] for r in visit_rows])].astype(np.int64),
            visit_counts=visit_counts, visit_rewards=visit_sums[:, 0],
            visit_terms=visit_sums[:, 1],
            output_kind=self.kinds.copy(), m5_root=m5_root,
            m5_feature=m5.feature.astype(np.int32), m5_threshold=m5.threshold.astype(np.float64),
            m5_left=m5.left.astype(np.int32), m5_right=m5.right.astype(np.int32),
            m5_coef=m5.coef.astype(np.float64), m5_count=m5.count.astype(np.int64),
            m5_smooth_k=np.full(n_out, self.smooth_k), m5_range=self._ranges.copy(),
            joint=int(self.joint), relations=self.n_relations,
            joint_vectors=np.array(self._joint_vectors, dtype=np.float64).reshape(-1, self.dim),
        )

    # -- checkpoints ----------------------------------------------------------------------

    def state_dict(self) -> dict[str, np.ndarray | int | float]:
        """Config, every experience, each tree's bag and the generators' states (numpy
        arrays and scalars only, so any array codec can carry it).

        :meth:`load_state_dict` batch-refits each tree on its stored bag (the same data in
        the same trees; the skipped tests are drawn afresh) and restores the generators.
        """
        n = self._n
        member = np.zeros((n, len(self.forests), self.n_trees), dtype=np.bool_)
        for o, forest in enumerate(self.forests):
            for t, rows in enumerate(forest.membership):
                member[np.asarray(rows, dtype=np.int64), o, t] = True
        rng_states = [f.rng.bit_generator.state for f in self.forests]
        raw = self._raw
        return {
            "n_trees": self.n_trees, "skip_prob": float(self.skip_prob),
            "bag_prob": float(self.bag_prob), "relative": int(self.relative),
            "history": self.history, "seed": self.seed, "dim": self.dim,
            "num_actions": self.num_actions, "joint": int(self.joint),
            "relations": self.n_relations,
            "s": np.array(raw["s"]).reshape(n, self.dim),
            "a": np.array(raw["a"], dtype=np.int64),
            "r": np.array(raw["r"], dtype=np.float64),
            "s2": np.array(raw["s2"]).reshape(n, self.dim),
            "terminal": np.array(raw["terminal"], dtype=np.bool_),
            "h": np.array(raw["h"], dtype=np.int64).reshape(n, self.history),
            "recent": np.array(self._recent, dtype=np.int64),
            "membership": member,
            "output_kind": self.kinds.copy(),
            "tree_rng": np.array([[0 if isinstance(f, M5Output) else t.rng_state[0]
                                   for t in f.trees] for f in self.forests], dtype=np.uint64),
            "rng_states": np.frombuffer(json.dumps(rng_states).encode(), dtype=np.uint8).copy(),
        }

    def load_state_dict(self, d: dict[str, Any]) -> None:
        for k, mine in (("n_trees", self.n_trees), ("relative", self.relative),
                        ("history", self.history), ("dim", self.dim),
                        ("num_actions", self.num_actions), ("joint", self.joint),
                        ("relations", self.n_relations)):
            if int(d.get(k, 0)) != int(mine):
                raise ValueError(f"checkpoint {k}={d.get(k, 0)} does not match this model's "
                                 f"{int(mine)}")
        kinds = np.asarray(d.get("output_kind", np.zeros(len(self.forests), np.int8)))
        if not np.array_equal(kinds, self.kinds):
            raise ValueError(f"checkpoint output kinds {kinds.tolist()} (0 C4.5, 1 M5) do not "
                             f"match this model's {self.kinds.tolist()}")
        self.skip_prob, self.bag_prob = float(d["skip_prob"]), float(d["bag_prob"])
        self.seed = int(d["seed"])
        self._reset()
        s, a, r, s2 = (np.asarray(d[k]) for k in ("s", "a", "r", "s2"))
        term, h, member = np.asarray(d["terminal"]), np.asarray(d["h"]), np.asarray(d["membership"])
        n = s.shape[0]
        if member.shape != (n, len(self.forests), self.n_trees):
            raise ValueError(f"membership has shape {member.shape}")
        self._x = np.zeros((max(256, n), self.n_inputs))
        for i in range(n):
            self._x[i] = self.encode(s[i], int(a[i]), h[i])
            self._raw.append(s[i], int(a[i]), float(r[i]), s2[i], bool(term[i]), h[i])
            self._count_visit(int(a[i]), s[i].copy(), float(r[i]), bool(term[i]))
        self._n = n
        # Targets in arrival order, so joint outcomes get their rows back in the same order.
        targets = [self._outputs(s[i], float(r[i]), s2[i], bool(term[i])) for i in range(n)]
        x = self._x[: max(n, 1)]
        for o, forest in enumerate(self.forests):
            if (n and targets[0][o] is None) or (self.owned is not None and o not in self.owned):
                continue  # an untrained forest (joint effects' per-feature ones, a shard's)
            values = np.array([tg[o] for tg in targets], dtype=np.float64)
            rows = [np.nonzero(member[:, o, t])[0].tolist() for t in range(self.n_trees)]
            forest.refit(x, values, rows)
        states = json.loads(np.asarray(d["rng_states"], dtype=np.uint8).tobytes().decode())
        tree_rng = np.asarray(d["tree_rng"], dtype=np.uint64)
        for o, (forest, st) in enumerate(zip(self.forests, states, strict=True)):
            forest.rng.bit_generator.state = st
            if isinstance(forest, M5Output):
                continue  # M5 trees' own split generators are drawn afresh
            for t, tree in enumerate(forest.trees):
                tree.rng_state[0] = tree_rng[o, t]
        self._recent = [int(v) for v in np.asarray(d["recent"])]
        self.version += 1


def _distribution(forest: Any, x: np.ndarray) -> tuple[np.ndarray, np.ndarray] | None:
    """(values, probs) of an output: C4.5's averaged distribution, or an M5 forest's
    non-empty trees' predictions (sorted) as equally likely outcomes; None with no data."""
    if isinstance(forest, M5Output):
        preds = np.sort(forest.tree_values(x))
        if preds.size == 0:
            return None
        return preds, np.full(preds.size, 1.0 / preds.size)
    return forest.predict(x)


def _disagreement(forest: Any, x: np.ndarray) -> float:
    """Mean total-variation distance between each tree's distribution and the average
    (an M5 output: the trees' std over the output's range, capped at 1)."""
    if isinstance(forest, M5Output):
        return forest.disagreement(x)
    dists = forest.tree_distributions(x)
    avg = forest.predict(x)
    if avg is None:
        return 0.0
    vals, p = avg
    out = 0.0
    for v, q in dists:
        pt = np.zeros_like(p)
        np.add.at(pt, np.searchsorted(vals, v), q)
        out += 0.5 * float(np.abs(pt - p).sum())
    return out / len(dists)
