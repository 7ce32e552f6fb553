"""The grid's numba kernels: a point's cell, its cell's corner weights, and the blend of
node values at many points (:class:`shared.grid.Grid` calls them; the grid planner inlines
``point_cell`` and ``corner_weights`` into its own jitted sweeps).

Apart from :mod:`shared.grid` so that a process holding a grid only as data (a grid
policy's shape on the bus, a message's validation) never loads numba, about 90 MB
resident: it is imported the first time a grid interpolates.
"""

from __future__ import annotations

import numpy as np

from shared.kernels import kernel

# A point this close to a node (in units of the node spacing) is that node: the weights are
# then exactly 0 and 1, so values at the nodes come back unchanged despite rounding in x.
SNAP = 1e-9


@kernel
def cells(x: np.ndarray, lows: np.ndarray, spacing: np.ndarray, counts: np.ndarray,
           strides: np.ndarray) -> tuple[np.ndarray, np.ndarray]:  # pragma: no cover - compiled
    m, d = x.shape
    base = np.zeros(m, dtype=np.int64)
    frac = np.zeros((m, d))
    for i in range(m):
        base[i] = point_cell(x[i], lows, spacing, counts, strides, frac[i])
    return base, frac


@kernel(inline="always")
def point_cell(x: np.ndarray, lows: np.ndarray, spacing: np.ndarray, counts: np.ndarray,
               strides: np.ndarray, frac: np.ndarray) -> int:  # pragma: no cover - compiled
    """One point's cell, clipped into the box: its lowest node's flat number, and the
    point's fraction across the cell per dimension written into ``frac`` (D,)."""
    b = 0
    for j in range(x.shape[0]):
        if counts[j] == 1:
            frac[j] = 0.0
            continue
        u = (x[j] - lows[j]) / spacing[j]
        top = counts[j] - 1
        u = min(max(u, 0.0), float(top))
        r = np.floor(u + 0.5)
        if abs(u - r) <= SNAP:
            u = r
        cell = min(int(np.floor(u)), top - 1)
        frac[j] = u - cell
        b += cell * strides[j]
    return b


@kernel(inline="always")
def corner_weights(base: int, frac: np.ndarray, offsets: np.ndarray, idx: np.ndarray,
                   w: np.ndarray) -> None:  # pragma: no cover - compiled
    """One point's 2**D corner node numbers and weights into ``idx`` and ``w``, from its
    cell's lowest node ``base`` and fractions ``frac`` (D,): each dimension in turn doubles
    the corners so far, its lower half keeping 1 - t and the upper half taking t."""
    idx[0] = base
    w[0] = 1.0
    n = 1
    for j in range(frac.shape[0]):
        t = frac[j]
        off = offsets[j]
        for k in range(n - 1, -1, -1):
            i0, w0 = idx[k], w[k]
            idx[2 * k] = i0
            w[2 * k] = w0 * (1.0 - t)
            idx[2 * k + 1] = i0 + off
            w[2 * k + 1] = w0 * t
        n *= 2


@kernel
def corners(base: np.ndarray, frac: np.ndarray,
             offsets: np.ndarray) -> tuple[np.ndarray, np.ndarray]:  # pragma: no cover
    m, d = frac.shape
    k = 1 << d
    idx = np.empty((m, k), dtype=np.int64)
    w = np.empty((m, k))
    for i in range(m):
        corner_weights(base[i], frac[i], offsets, idx[i], w[i])
    return idx, w


@kernel
def blend(idx: np.ndarray, w: np.ndarray, values: np.ndarray) -> np.ndarray:  # pragma: no cover
    m, k = idx.shape
    out = np.zeros((m, values.shape[1]))
    for i in range(m):
        for c in range(k):
            wc = w[i, c]
            if wc == 0.0:  # a zero weight adds nothing, even against an infinite value
                continue
            row = values[idx[i, c]]
            for a in range(values.shape[1]):
                out[i, a] += wc * row[a]
    return out
