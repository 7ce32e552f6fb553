"""State discretisation for the model-free agents: tile coding and equal-width bins.

Both work over an :class:`EnvSpec`'s feature ranges, vectorised over rows of states.

Tile coding (Sutton & Barto, sec. 9.5.4): ``tilings`` overlapping grids, each with
``tiles`` tiles across a continuous feature's range, grid ``k`` shifted along feature ``i``
by ``(k * (2 i + 1) / tilings) mod 1`` of a tile (asymmetric offsets, so tilings do not
line up on the diagonal). A state activates exactly one tile per tiling. Discrete features
pass through by default: their integer value is the coordinate in every tiling (no offset,
no generalisation across values), which is what a tabular agent would do with them.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from shared.description import EnvSpec

# Above this many (tiling, tile) indices a dense index would be mostly empty: hash instead.
MAX_DENSE = 1 << 22
DEFAULT_HASH_SIZE = 1 << 20
_MIX = np.uint64(0x9E3779B97F4A7C15)


def _per_feature(value: int | Sequence[int], dim: int, what: str) -> np.ndarray:
    arr = np.full(dim, value, dtype=np.int64) if np.isscalar(value) else \
        np.asarray(value, dtype=np.int64)
    if arr.shape != (dim,):
        raise ValueError(f"{what} must be one int or {dim} ints, got {value!r}")
    if np.any(arr < 1):
        raise ValueError(f"{what} must be >= 1, got {value!r}")
    return arr


def _splitmix(h: np.ndarray) -> np.ndarray:
    """The splitmix64 finaliser: spreads nearby keys over the whole 64-bit range."""
    h = h ^ (h >> np.uint64(30))
    h = h * np.uint64(0xBF58476D1CE4E5B9)
    h = h ^ (h >> np.uint64(27))
    h = h * np.uint64(0x94D049BB133111EB)
    return h ^ (h >> np.uint64(31))


def _as_rows(states: np.ndarray, dim: int) -> tuple[np.ndarray, bool]:
    x = np.asarray(states, dtype=np.float64)
    single = x.ndim == 1
    x = x.reshape(-1, dim) if single else x
    if x.ndim != 2 or x.shape[1] != dim:
        raise ValueError(f"states must have shape (n, {dim}), got {np.shape(states)}")
    return x, single


class TileCoder:
    """Active tile indices of states: ``active(states) -> (n, tilings)`` int64.

    ``tiles``: tiles per continuous feature (one int or one per feature; entries for
    passed-through discrete features are ignored). Indices are dense
    (``tiling * tiles_per_tiling + ravel(coords)``) unless the dense space would exceed
    :data:`MAX_DENSE` or ``hash_size`` is given; then they are a 64-bit hash of
    (tiling, coords) modulo ``hash_size`` (deterministic across processes; collisions
    share a weight, which is the usual price of hashing).

    When every feature passes through, all tilings would be identical, so one is used.
    """

    def __init__(self, spec: EnvSpec, tilings: int = 10, tiles: int | Sequence[int] = 10,
                 hash_size: int | None = None, passthrough_discrete: bool = True) -> None:
        if tilings < 1:
            raise ValueError(f"tilings must be >= 1, got {tilings}")
        if hash_size is not None and hash_size < 1:
            raise ValueError(f"hash_size must be >= 1, got {hash_size}")
        self.spec = spec
        dim = spec.dim
        self._lows = spec.lows
        ranges = spec.highs - spec.lows
        self._pass = np.array([f.discrete and passthrough_discrete for f in spec.features])
        self._tiles = _per_feature(tiles, dim, "tiles")
        if self._pass.all():
            tilings = 1
        self.tilings = int(tilings)
        # Continuous features: scale to [0, tiles); a zero range maps everything to 0.
        safe = np.where(ranges > 0, ranges, 1.0)
        self._scale = np.where(self._pass, 1.0, self._tiles / safe)
        # Coordinates per tiling and feature: values+1 for pass-through, tiles+1 otherwise
        # (the offset pushes the top of the range into one more tile).
        self._dims = np.where(self._pass, np.rint(ranges).astype(np.int64) + 1, self._tiles + 1)
        k = np.arange(self.tilings)[:, None]
        i = np.arange(dim)[None, :]
        self._offsets = np.where(self._pass[None, :], 0.0,
                                 (k * (2 * i + 1) / self.tilings) % 1.0)  # (tilings, dim)
        per_tiling = int(np.prod(self._dims.astype(float)))  # float: cannot overflow
        dense_size = per_tiling * self.tilings
        self.hashed = hash_size is not None or dense_size > MAX_DENSE
        if self.hashed:
            self.num_features = int(hash_size or DEFAULT_HASH_SIZE)
        else:
            self.num_features = dense_size
            self._per_tiling = per_tiling
            # Row-major strides of the coordinate grid.
            self._strides = np.ones(dim, dtype=np.int64)
            for d in range(dim - 2, -1, -1):
                self._strides[d] = self._strides[d + 1] * self._dims[d + 1]

    def coords(self, states: np.ndarray) -> np.ndarray:
        """Tile coordinates, shape (n, tilings, dim) int64."""
        x, _ = _as_rows(states, self.spec.dim)
        u = (x - self._lows) * self._scale
        top = np.where(self._pass, self._dims - 1, self._tiles - 1e-9)
        u = np.clip(u, 0.0, top)
        u = np.where(self._pass, np.rint(u), u)
        c = np.floor(u[:, None, :] + self._offsets[None, :, :]).astype(np.int64)
        return np.minimum(c, self._dims - 1)

    def active(self, states: np.ndarray) -> np.ndarray:
        """Feature indices active in each state: (n, tilings), or (tilings,) for one state."""
        _, single = _as_rows(states, self.spec.dim)
        c = self.coords(states)
        t = np.arange(self.tilings, dtype=np.int64)[None, :]
        if self.hashed:
            h = np.broadcast_to(t, c.shape[:2]).astype(np.uint64) + np.uint64(1)
            for d in range(c.shape[2]):
                h = h * _MIX + c[:, :, d].astype(np.uint64)
            idx: np.ndarray = (_splitmix(h) % np.uint64(self.num_features)).astype(np.int64)
        else:
            idx = t * self._per_tiling + c @ self._strides
        return idx[0] if single else idx


class Binner:
    """Equal-width bins (``nstates`` per continuous feature), discrete features unchanged.

    ``key(states)`` gives, per state, a float64 vector with the bin index in place of each
    continuous feature; two states share a table row exactly when their keys are equal.
    """

    def __init__(self, spec: EnvSpec, nstates: int | Sequence[int] | None) -> None:
        self.spec = spec
        self._cont = np.array([not f.discrete for f in spec.features])
        self.identity = nstates is None or not self._cont.any()
        if nstates is None:
            if self._cont.any():
                raise ValueError("continuous features need nstates bins (or tile coding)")
            nstates = 1
        self._n = _per_feature(nstates, spec.dim, "nstates").astype(np.float64)
        ranges = spec.highs - spec.lows
        self._scale = np.where(ranges > 0, self._n / np.where(ranges > 0, ranges, 1.0), 0.0)
        self._lows = spec.lows

    def key(self, states: np.ndarray) -> np.ndarray:
        x, single = _as_rows(states, self.spec.dim)
        if self.identity:
            out = x + 0.0  # fold -0.0 into 0.0 so equal states have equal bytes
        else:
            b = np.clip(np.floor((x - self._lows) * self._scale), 0, self._n - 1)
            out = np.where(self._cont, b, x) + 0.0
        return out[0] if single else out
