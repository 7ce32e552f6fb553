"""A regular grid over a box of states, with multilinear interpolation between its nodes.

The grid planner stores one value per node; the value at any other state is the multilinear
blend of the 2**D nodes of the cell around it (points outside the box are clipped onto its
surface). Nodes are numbered in C order: the last dimension varies fastest.

A dimension whose low equals its high (a constant feature) has one node; every other
dimension has at least two. Pure numpy, no bus; the interpolation's numba kernels are in
:mod:`shared.grid_kernels`, loaded on the first interpolation (a grid that is only data, as
in a message's validation, costs no numba).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from shared.description import EnvSpec

# Beyond these a grid is a mistake or a hostile message rather than a plan: 2**D corners per
# point, and N values per action.
MAX_GRID_DIM = 16
MAX_GRID_NODES = 50_000_000
# 15**4: on 4-D dynamics one planner sweep of this grid takes 25-125 ms with 3 actions and
# 90-170 ms with 9 on a loaded 2-core machine (benchmarks/grid_vi_time.py), about one
# control period; 20**4 takes 3 to 4 times as long.
DEFAULT_MAX_NODES = 50_625


@dataclass(frozen=True, eq=False)
class Grid:
    """``counts[d]`` equally spaced nodes from ``lows[d]`` to ``highs[d]`` in dimension d."""

    lows: np.ndarray
    highs: np.ndarray
    counts: np.ndarray
    # Derived once: node spacing (0 for a one-node dimension), C-order strides, and the index
    # offset of a cell's upper neighbour per dimension (0 for a one-node dimension).
    spacing: np.ndarray = field(init=False, repr=False)
    strides: np.ndarray = field(init=False, repr=False)
    offsets: np.ndarray = field(init=False, repr=False)

    def __post_init__(self) -> None:
        lows = _float_vector("lows", self.lows)
        highs = _float_vector("highs", self.highs)
        counts = _count_vector("counts", self.counts)
        if not lows.size == highs.size == counts.size:
            raise ValueError(f"lows, highs and counts have lengths {lows.size}, {highs.size} "
                             f"and {counts.size}; they must be equal")
        if lows.size > MAX_GRID_DIM:
            raise ValueError(f"a grid has at most {MAX_GRID_DIM} dimensions, got {lows.size}")
        for d in range(lows.size):
            if lows[d] > highs[d]:
                raise ValueError(f"lows[{d}] = {lows[d]} > highs[{d}] = {highs[d]}")
            if lows[d] == highs[d] and counts[d] != 1:
                raise ValueError(f"dimension {d} is a single point ({lows[d]}): counts[{d}] "
                                 f"must be 1, got {counts[d]}")
            if lows[d] < highs[d] and counts[d] < 2:
                raise ValueError(f"counts[{d}] must be at least 2 over [{lows[d]}, "
                                 f"{highs[d]}], got {counts[d]}")
        total = math.prod(int(c) for c in counts)
        if total > MAX_GRID_NODES:
            raise ValueError(f"the grid has {total} nodes, more than {MAX_GRID_NODES}")
        spacing = np.where(counts > 1, (highs - lows) / np.maximum(counts - 1, 1), 0.0)
        strides = np.ones(counts.size, dtype=np.int64)
        for d in range(counts.size - 2, -1, -1):
            strides[d] = strides[d + 1] * counts[d + 1]
        offsets = np.where(counts > 1, strides, 0).astype(np.int64)
        for name, value in (("lows", lows), ("highs", highs), ("counts", counts),
                            ("spacing", spacing), ("strides", strides), ("offsets", offsets)):
            value.flags.writeable = False
            object.__setattr__(self, name, value)

    # -- construction --------------------------------------------------------------------

    @classmethod
    def for_spec(cls, spec: EnvSpec, max_nodes: int = DEFAULT_MAX_NODES,
                 centred: bool | None = None) -> Grid:
        """A grid over ``spec``'s feature box of at most ``max_nodes`` nodes.

        A discrete feature gets one node per integer in its range. The continuous features
        share what the discrete ones leave of the budget equally: the largest count n (at
        least 2) with n**k nodes fitting, k the number of continuous features. ``centred``
        True: the largest odd one (2 when not even 3**k fits), so that a node sits at the
        middle of each range; False: the largest even one, so that none does. A constant
        continuous feature (min == max) gets one node and no share.

        Where the middle of the box is a stable rest (Acrobot's hanging arm), a node there
        helps: with 10 nodes a dimension the resting arm sat mid-cell, its values a blend of
        16 nodes half a cell away, and the agent settled there for good; with 11 it swung
        up. Where it is an unstable balance (the bicycle upright), a node there hurts: the
        model's exact equilibrium is a node that never falls, and the interpolation spreads
        that perfect value to the states around it, which do fall (the bicycle balanced
        about 160 steps with 9^4 or 11^4 nodes, 800-1,000 with 10^4)."""
        if max_nodes < 1:
            raise ValueError(f"max_nodes must be at least 1, got {max_nodes}")
        d = spec.dim
        lows, highs = np.empty(d), np.empty(d)
        counts = np.zeros(d, dtype=np.int64)
        shared: list[int] = []
        for i, f in enumerate(spec.features):
            if f.discrete:
                first, last = math.ceil(f.min), math.floor(f.max)
                if first > last:
                    raise ValueError(f"discrete feature {f.name!r} has no integer value in "
                                     f"[{f.min}, {f.max}]")
                lows[i], highs[i], counts[i] = first, last, last - first + 1
            else:
                lows[i], highs[i] = f.min, f.max
                if f.min == f.max:
                    counts[i] = 1
                else:
                    shared.append(i)
        fixed = math.prod(int(c) for c in counts if c > 0)
        budget = max_nodes // fixed
        if not shared:
            if fixed > max_nodes:
                raise ValueError(f"{spec.name}'s discrete features alone need {fixed} nodes, "
                                 f"more than max_nodes = {max_nodes}")
        else:
            k = len(shared)
            if 2**k > budget:
                raise ValueError(
                    f"{spec.name} needs at least {fixed * 2**k} nodes (2 per continuous "
                    f"feature, {k} of them, times {fixed} for the discrete ones), more than "
                    f"max_nodes = {max_nodes}")
            per = _largest_root(budget, k)
            if centred is not None and per > 2 and (per % 2 == 1) != centred:
                per -= 1
            counts[shared] = per
        return cls(lows, highs, counts)

    def to_dict(self) -> dict[str, list[float] | list[int]]:
        """Plain lists for the wire; :meth:`from_dict` reads them back."""
        return {"lows": [float(v) for v in self.lows], "highs": [float(v) for v in self.highs],
                "counts": [int(v) for v in self.counts]}

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> Grid:
        """The grid :meth:`to_dict` wrote, checked (a ValueError names the bad field)."""
        if not isinstance(data, Mapping):
            raise ValueError(f"a grid is a mapping of lows, highs and counts, "
                             f"got {type(data).__name__}")
        fields = ("lows", "highs", "counts")
        missing = [k for k in fields if k not in data]
        if missing:
            raise ValueError(f"grid is missing {', '.join(missing)}")
        extra = sorted(str(k) for k in data if k not in fields)
        if extra:
            raise ValueError(f"grid has unexpected fields {', '.join(extra)}")
        return cls(data["lows"], data["highs"], data["counts"])

    # -- nodes ---------------------------------------------------------------------------

    @property
    def dim(self) -> int:
        return int(self.counts.size)

    @property
    def size(self) -> int:
        """How many nodes."""
        return math.prod(int(c) for c in self.counts)

    @property
    def corners_per_point(self) -> int:
        return 1 << self.dim

    def axes(self) -> list[np.ndarray]:
        """Each dimension's node coordinates (the last one exactly at its high)."""
        return [np.linspace(lo, hi, int(n)) for lo, hi, n in
                zip(self.lows, self.highs, self.counts, strict=True)]

    def nodes(self) -> np.ndarray:
        """Every node's coordinates, (N, D) in C order (the last dimension fastest)."""
        mesh = np.meshgrid(*self.axes(), indexing="ij")
        return np.stack([m.ravel() for m in mesh], axis=1)

    def index(self, multi: Any) -> np.ndarray:
        """Flat node numbers of per-dimension node numbers ``multi`` (..., D)."""
        m = np.asarray(multi)
        if m.shape[-1:] != (self.dim,):
            raise ValueError(f"multi-indices have shape {m.shape}, expected (..., {self.dim})")
        if not np.issubdtype(m.dtype, np.integer):
            raise ValueError(f"multi-indices must be integers, got {m.dtype}")
        if np.any(m < 0) or np.any(m >= self.counts):
            raise ValueError(f"multi-indices outside the grid's counts {self.counts.tolist()}")
        return np.asarray(m.astype(np.int64) @ self.strides, dtype=np.int64)

    def unravel(self, flat: Any) -> np.ndarray:
        """Per-dimension node numbers (..., D) of flat node numbers ``flat``."""
        f = np.asarray(flat)
        if not np.issubdtype(f.dtype, np.integer):
            raise ValueError(f"node numbers must be integers, got {f.dtype}")
        if np.any(f < 0) or np.any(f >= self.size):
            raise ValueError(f"node numbers outside [0, {self.size})")
        return np.stack(np.unravel_index(f.astype(np.int64), tuple(int(c) for c in self.counts)),
                        axis=-1).astype(np.int64)

    # -- interpolation -------------------------------------------------------------------

    def points(self, x: Any) -> np.ndarray:
        """``x`` as a C-contiguous float (M, D) array of finite points; one point (D,) is M = 1."""
        arr = np.asarray(x, dtype=np.float64)
        if arr.ndim == 1:
            arr = arr[None, :]
        if arr.ndim != 2 or arr.shape[1] != self.dim:
            raise ValueError(f"points have shape {np.shape(x)}, expected (M, {self.dim}) "
                             f"or ({self.dim},)")
        if not np.all(np.isfinite(arr)):
            raise ValueError("points contain NaN or infinity")
        return np.ascontiguousarray(arr)

    def cells(self, x: Any) -> tuple[np.ndarray, np.ndarray]:
        """The cell of each point, clipped into the box: its lowest node's flat number (M,)
        and the point's fraction of the way across the cell per dimension (M, D) in [0, 1]."""
        pts = self.points(x)
        from shared import grid_kernels  # numba, on first use (see the module doc)

        return grid_kernels.cells(pts, self.lows, self.spacing, self.counts, self.strides)

    def corners(self, x: Any) -> tuple[np.ndarray, np.ndarray]:
        """Multilinear interpolation of M points: node numbers (M, 2**D) int64 and weights
        (M, 2**D) float64 summing to 1 per point. Corner k takes dimension d's upper node
        when bit D-1-d of k is set (so corners are in C order within a cell)."""
        base, frac = self.cells(x)
        from shared import grid_kernels

        return grid_kernels.corners(base, frac, self.offsets)

    def interpolate(self, values: Any, x: Any) -> np.ndarray:
        """Values (N, ...) at the nodes blended at the points ``x``: (M, ...)."""
        v = np.asarray(values, dtype=np.float64)
        if v.ndim < 1 or v.shape[0] != self.size:
            raise ValueError(f"values have shape {v.shape}, expected ({self.size}, ...)")
        idx, w = self.corners(x)
        flat = np.ascontiguousarray(v.reshape(self.size, -1))
        from shared import grid_kernels

        return grid_kernels.blend(idx, w, flat).reshape((idx.shape[0],) + v.shape[1:])

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, Grid):
            return NotImplemented
        return (np.array_equal(self.lows, other.lows) and np.array_equal(self.highs, other.highs)
                and np.array_equal(self.counts, other.counts))

    def __hash__(self) -> int:
        return hash((tuple(self.lows), tuple(self.highs), tuple(self.counts)))


def _largest_root(budget: int, k: int) -> int:
    """The largest n with n**k <= budget (exact in integers; budget >= 2**k)."""
    n = max(2, int(round(budget ** (1.0 / k))))
    while n**k > budget:
        n -= 1
    while (n + 1) ** k <= budget:
        n += 1
    return n


def _float_vector(name: str, value: Any) -> np.ndarray:
    _check_sequence(name, value)
    try:
        arr = np.array(value, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{name} must be a list of numbers ({exc})") from exc
    if arr.ndim != 1 or arr.size == 0:
        raise ValueError(f"{name} must be a non-empty flat list, got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} must be finite, got {arr.tolist()}")
    return arr


def _count_vector(name: str, value: Any) -> np.ndarray:
    _check_sequence(name, value)
    arr = np.array(value)
    if arr.ndim != 1 or arr.size == 0:
        raise ValueError(f"{name} must be a non-empty flat list, got shape {arr.shape}")
    if arr.dtype == np.bool_ or not np.issubdtype(arr.dtype, np.integer):
        raise ValueError(f"{name} must be a list of integers, got {arr.tolist()}")
    if np.any(arr < 1):
        raise ValueError(f"{name} must be at least 1 each, got {arr.tolist()}")
    return arr.astype(np.int64)


def _check_sequence(name: str, value: Any) -> None:
    if isinstance(value, (str, bytes, Mapping)) or not isinstance(
            value, (list, tuple, np.ndarray)):
        raise ValueError(f"{name} must be a list, got {type(value).__name__}")
