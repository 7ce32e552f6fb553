"""One forest snapshot from a sharded learner's parts.

Each part is a whole :class:`~shared.forest.format.ForestSnapshot` of the same data in
which only the outputs its shard trains have trees. The combined snapshot takes each
output's trees from the part that owns it, in output then tree order, so with the shards'
forests identical to one learner's it is that learner's snapshot array for array. The
experience-derived arrays (visits, joint vectors) are every part's and come from the first.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from shared.forest.format import ForestSnapshot

# What the parts of one model must agree on, beyond learning the same experiences.
_SHAPE = ("dim", "num_actions", "history", "n_trees", "relative", "episodic", "joint",
          "relations", "num_experiences")
_SAME = ("lows", "highs", "output_tol", "output_kind", "m5_smooth_k", "m5_range",
         "visit_start", "visit_counts")


def combine_parts(parts: list[tuple[dict[str, Any], list[int]]]) -> dict[str, Any]:
    """The model of ``parts``, each (a snapshot's dict, the outputs it owns), as a
    snapshot dict. ValueError when a part is not a valid snapshot, the parts are of
    different models or data, two claim one output, or a part has trees it does not own."""
    snaps = []
    for k, (body, _) in enumerate(parts):
        try:
            snaps.append(ForestSnapshot.from_dict(body))
        except ValueError as exc:
            raise ValueError(f"model part {k}: {exc}") from None
    if not snaps:
        raise ValueError("no model parts to combine")
    first = snaps[0]
    owner = np.full(first.n_outputs, -1)
    for k, (snap, (_, outputs)) in enumerate(zip(snaps, parts, strict=True)):
        _check_like(first, snap, k)
        for o in outputs:
            if not 0 <= o < first.n_outputs:
                raise ValueError(f"model part {k} claims output {o}; the model has outputs "
                                 f"0 to {first.n_outputs - 1}")
            if owner[o] >= 0:
                raise ValueError(f"model parts {owner[o]} and {k} both claim output {o}")
            owner[o] = k
        stray = [o for o in range(first.n_outputs) if o not in outputs and
                 (np.any(snap.tree_root[o] >= 0) or np.any(np.asarray(snap.m5_root)[o] >= 0))]
        if stray:
            raise ValueError(f"model part {k} has trees for outputs {stray} it does not claim")
    c45 = _C45Stack(first.n_outputs, first.n_trees)
    m5 = _M5Stack(first.n_outputs, first.n_trees, first.n_inputs)
    for o in range(first.n_outputs):
        if owner[o] >= 0:
            c45.take(snaps[owner[o]], o)
            m5.take(snaps[owner[o]], o)
    joint_owner = snaps[owner[first.joint_output]] if first.joint and \
        owner[first.joint_output] >= 0 else first
    out: dict[str, Any] = dict(first.to_dict())
    out.update(c45.arrays())
    out.update(m5.arrays())
    out["joint_vectors"] = joint_owner.joint_vectors
    return out


def _check_like(first: ForestSnapshot, snap: ForestSnapshot, k: int) -> None:
    for name in _SHAPE:
        if getattr(snap, name) != getattr(first, name):
            raise ValueError(f"model part {k} has {name} {getattr(snap, name)}, part 0 "
                             f"{getattr(first, name)}: parts of different models or data")
    for name in _SAME:
        if not np.array_equal(getattr(snap, name), getattr(first, name)):
            raise ValueError(f"model part {k}'s {name} differs from part 0's: parts of "
                             "different models or data")


def _blocks(roots: np.ndarray, n_nodes: int) -> dict[int, int]:
    """Each tree's first node -> one past its last: trees are stacked in preorder, each
    tree's nodes contiguous, so a tree ends where the next one starts."""
    starts = np.unique(roots[roots >= 0]).tolist()
    return dict(zip(starts, [*starts[1:], n_nodes], strict=False))


class _C45Stack:
    """C4.5 trees appended an output at a time, their indices moved to the stack's."""

    def __init__(self, n_outputs: int, n_trees: int) -> None:
        self.root = np.full((n_outputs, n_trees), -1, np.int32)
        self.cols: dict[str, list[np.ndarray]] = {k: [] for k in (
            "node_feature", "node_kind", "node_threshold", "node_true", "node_false",
            "node_leaf", "leaf_values", "leaf_probs")}
        self.sizes: list[np.ndarray] = []  # outcomes per leaf
        self.n_nodes = 0
        self.n_leaves = 0
        self._ends: dict[int, dict[int, int]] = {}  # per part: each tree's end

    def take(self, snap: ForestSnapshot, o: int) -> None:
        ends = self._ends.get(id(snap))
        if ends is None:
            ends = self._ends[id(snap)] = _blocks(snap.tree_root, snap.node_feature.size)
        trees = [(t, root) for t, root in enumerate(snap.tree_root[o].tolist()) if root >= 0]
        if not trees:
            return
        nodes = np.concatenate([np.arange(root, ends[root]) for _, root in trees])
        # Where each taken node goes in the stack (children stay inside their tree).
        where = np.full(snap.node_feature.size, -1, np.int64)
        where[nodes] = self.n_nodes + np.arange(nodes.size)
        sizes_by_tree = [ends[root] - root for _, root in trees]
        for (t, _), first in zip(trees, np.cumsum([0, *sizes_by_tree[:-1]]), strict=True):
            self.root[o, t] = self.n_nodes + int(first)
        leaf = snap.node_leaf[nodes]
        internal = leaf < 0
        leaves = leaf[~internal]  # in node order: the stack's leaf order
        self.cols["node_feature"].append(snap.node_feature[nodes])
        self.cols["node_kind"].append(snap.node_kind[nodes])
        self.cols["node_threshold"].append(snap.node_threshold[nodes])
        self.cols["node_true"].append(np.where(internal, where[snap.node_true[nodes]], -1))
        self.cols["node_false"].append(np.where(internal, where[snap.node_false[nodes]], -1))
        renumbered = np.full(leaf.size, -1, np.int64)
        renumbered[~internal] = self.n_leaves + np.arange(leaves.size)
        self.cols["node_leaf"].append(renumbered)
        starts = snap.leaf_start[leaves]
        sizes = snap.leaf_start[leaves + 1] - starts
        self.sizes.append(sizes)
        # Every outcome of those leaves, in their order: leaf k's run from starts[k].
        firsts = np.cumsum(sizes) - sizes
        outcomes = np.repeat(starts - firsts, sizes) + np.arange(int(sizes.sum()))
        self.cols["leaf_values"].append(snap.leaf_values[outcomes])
        self.cols["leaf_probs"].append(snap.leaf_probs[outcomes])
        self.n_nodes += nodes.size
        self.n_leaves += leaves.size

    def arrays(self) -> dict[str, np.ndarray]:
        dtypes = {"node_feature": np.int32, "node_kind": np.int8, "node_threshold": np.float64,
                  "node_true": np.int32, "node_false": np.int32, "node_leaf": np.int32,
                  "leaf_values": np.float64, "leaf_probs": np.float64}
        out = {k: np.concatenate(v).astype(dtypes[k]) if v else np.empty(0, dtypes[k])
               for k, v in self.cols.items()}
        sizes = np.concatenate(self.sizes) if self.sizes else np.empty(0, np.int64)
        out["leaf_start"] = np.r_[0, np.cumsum(sizes)].astype(np.int64)
        out["tree_root"] = self.root
        return out


class _M5Stack:
    """M5 trees appended one at a time, their indices moved to the stack's."""

    def __init__(self, n_outputs: int, n_trees: int, n_inputs: int) -> None:
        self.root = np.full((n_outputs, n_trees), -1, np.int32)
        self.cols: dict[str, list[np.ndarray]] = {k: [] for k in (
            "m5_feature", "m5_threshold", "m5_left", "m5_right", "m5_coef", "m5_count")}
        self.n_inputs = n_inputs
        self.n_nodes = 0

    def take(self, snap: ForestSnapshot, o: int) -> None:
        roots, m = np.asarray(snap.m5_root), snap.m5_nodes
        ends = _blocks(roots, m.feature.size)
        for t, root in enumerate(roots[o].tolist()):
            if root < 0:
                continue
            nodes = slice(root, ends[root])
            shift = self.n_nodes - root
            left, right = m.left[nodes], m.right[nodes]
            self.root[o, t] = self.n_nodes
            self.cols["m5_feature"].append(m.feature[nodes])
            self.cols["m5_threshold"].append(m.threshold[nodes])
            self.cols["m5_left"].append(np.where(left >= 0, left + shift, -1))
            self.cols["m5_right"].append(np.where(right >= 0, right + shift, -1))
            self.cols["m5_coef"].append(m.coef[nodes])
            self.cols["m5_count"].append(m.count[nodes])
            self.n_nodes += left.size

    def arrays(self) -> dict[str, np.ndarray]:
        dtypes = {"m5_feature": np.int32, "m5_threshold": np.float64, "m5_left": np.int32,
                  "m5_right": np.int32, "m5_coef": np.float64, "m5_count": np.int64}
        out = {k: np.concatenate(v).astype(dtypes[k]) if v else np.empty(0, dtypes[k])
               for k, v in self.cols.items()}
        if not self.cols["m5_coef"]:
            out["m5_coef"] = np.empty((0, self.n_inputs + 1))
        out["m5_root"] = self.root
        return out
