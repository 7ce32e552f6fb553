"""Value iteration on a grid of states with multilinear interpolation (GP-RMAX's planner).

Given, at every grid node x_i and action a, a model's predicted next state f(x_i, a), reward
r, probability the episode ends p_end, and uncertainty c in [0, 1], the action values solve

    Q(x_i, a) = (1 - c) [r + gamma (1 - p_end) max_a' Q(f(x_i, a), a')] + c V_MAX

where Q(f, .) is the multilinear interpolation of the node values at f (each action's values
blended, then the best taken): an uncertain pair is worth V_MAX, as an unknown pair is in
R-Max, and partly certain ones blend the two.

The successor cells do not change while the model does not, so :class:`GridBackup` finds
them once; each sweep then derives the 2**D corner weights from the stored cell fractions
(cheaper in memory traffic than reading stored weights, and 5x smaller: 8 + 8 D bytes per
pair instead of 16 * 2**D).

Sweeps are Gauss-Seidel: each node's new row is written in place and read by the nodes
after it in the same sweep. That needs no second copy of Q and reaches the tolerance in
fewer sweeps than synchronous (Jacobi) updates; the fixed point is the same (both are
gamma-contractions in the max norm), only the path to it depends on the node order.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numba as nb
import numpy as np

from shared.grid import Grid, corner_weights


@dataclass(frozen=True)
class GridSolution:
    """Action values at the nodes and how the sweeps ended."""

    q: np.ndarray  # (N, A)
    sweeps: int
    residual: float  # the largest change in the last sweep (inf when none was made)
    seconds: float

    def converged(self, tol: float) -> bool:
        return self.residual < tol


class GridBackup:
    """One model's Bellman backup on ``grid``: successor cells found once, sweeps on demand.

    Arrays: ``next_states`` (N, A, D), ``reward``, ``terminal`` (probability the episode
    ends) and ``uncertainty`` (N, A), N the grid's nodes in C order."""

    def __init__(self, grid: Grid, next_states: np.ndarray, reward: np.ndarray,
                 terminal: np.ndarray, uncertainty: np.ndarray, gamma: float,
                 v_max: float) -> None:
        if not 0.0 <= gamma < 1.0:
            raise ValueError(f"gamma must be in [0, 1), got {gamma}")
        if not np.isfinite(v_max):
            raise ValueError(f"v_max must be finite, got {v_max}")
        n = grid.size
        r = _pair_array("reward", reward, n)
        na = r.shape[1]
        p_end = _pair_array("terminal", terminal, n, na, unit=True)
        c = _pair_array("uncertainty", uncertainty, n, na, unit=True)
        succ = np.asarray(next_states, dtype=np.float64)
        if succ.shape != (n, na, grid.dim):
            raise ValueError(f"next_states has shape {succ.shape}, "
                             f"expected ({n}, {na}, {grid.dim})")
        self.grid = grid
        self.num_actions = na
        self.gamma = float(gamma)
        self.v_max = float(v_max)
        base, frac = grid.cells(succ.reshape(n * na, grid.dim))
        self.succ_base = base.reshape(n, na)
        self.succ_frac = frac.reshape(n, na, grid.dim)
        # Q = const + coef * max_a' Q(f, a'): the certain share of the reward plus the
        # uncertain share at V_MAX, and the certain, continuing share of the future.
        self.const = np.ascontiguousarray((1.0 - c) * r + c * self.v_max)
        self.coef = np.ascontiguousarray((1.0 - c) * self.gamma * (1.0 - p_end))

    def initial(self, q0: np.ndarray | None = None) -> np.ndarray:
        """A fresh value table: a copy of ``q0`` (N, A), or V_MAX everywhere (optimistic)."""
        shape = (self.grid.size, self.num_actions)
        if q0 is None:
            return np.full(shape, self.v_max)
        q = np.array(q0, dtype=np.float64)
        if q.shape != shape:
            raise ValueError(f"q0 has shape {q.shape}, expected {shape}")
        if not np.all(np.isfinite(q)):
            raise ValueError("q0 contains NaN or infinity")
        return q

    def sweep(self, q: np.ndarray, tol: float = 1e-6, max_sweeps: int = 1) -> tuple[int, float]:
        """Gauss-Seidel sweeps on ``q`` in place until the largest change in a sweep is below
        ``tol`` or ``max_sweeps`` were made; the sweeps made and the last sweep's change."""
        if q.shape != (self.grid.size, self.num_actions) or q.dtype != np.float64 \
                or not q.flags.c_contiguous:
            raise ValueError(f"q must be a C-contiguous float64 array of shape "
                             f"({self.grid.size}, {self.num_actions})")
        if not np.all(np.isfinite(q)):
            raise ValueError("q contains NaN or infinity")
        if max_sweeps < 0:
            raise ValueError(f"max_sweeps must be >= 0, got {max_sweeps}")
        sweeps, residual = _gauss_seidel(q, self.succ_base, self.succ_frac, self.const,
                                         self.coef, self.grid.offsets, float(tol),
                                         int(max_sweeps))
        return int(sweeps), float(residual)


def solve_grid(grid: Grid, next_states: np.ndarray, reward: np.ndarray, terminal: np.ndarray,
               uncertainty: np.ndarray, gamma: float, v_max: float,
               q0: np.ndarray | None = None, tol: float = 1e-6,
               max_sweeps: int = 10_000) -> GridSolution:
    """Solve the grid backup (see the module doc) from ``q0`` (default V_MAX everywhere)."""
    t0 = time.perf_counter()
    backup = GridBackup(grid, next_states, reward, terminal, uncertainty, gamma, v_max)
    q = backup.initial(q0)
    sweeps, residual = backup.sweep(q, tol=tol, max_sweeps=max_sweeps)
    return GridSolution(q, sweeps, residual, time.perf_counter() - t0)


def greedy_q_at(grid: Grid, q: np.ndarray, x: np.ndarray) -> np.ndarray:
    """Interpolated action values at continuous states: (A,) for one state (D,), else (M, A).
    The actor's greedy action is the argmax of a row."""
    rows = grid.interpolate(q, x)
    return rows[0] if np.ndim(x) == 1 else rows


def _pair_array(name: str, value: np.ndarray, n: int, na: int | None = None,
                unit: bool = False) -> np.ndarray:
    arr = np.asarray(value, dtype=np.float64)
    if arr.ndim != 2 or arr.shape[0] != n or (na is not None and arr.shape[1] != na) \
            or arr.shape[1] < 1:
        expected = f"({n}, {na if na is not None else 'A'})"
        raise ValueError(f"{name} has shape {arr.shape}, expected {expected}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} contains NaN or infinity")
    if unit and (arr.min() < 0.0 or arr.max() > 1.0):
        raise ValueError(f"{name} must be in [0, 1], got values in [{arr.min()}, {arr.max()}]")
    return arr


# fastmath: the values are finite (checked on the way in), and letting the compiler reorder
# the blend's sums makes a sweep 15-35% faster; the fixed point is the same to rounding.
@nb.njit(cache=True, fastmath=True)
def _gauss_seidel(q: np.ndarray, succ_base: np.ndarray, succ_frac: np.ndarray,
                  const: np.ndarray, coef: np.ndarray, offsets: np.ndarray, tol: float,
                  max_sweeps: int) -> tuple[int, float]:  # pragma: no cover - compiled
    n, na = q.shape
    k = 1 << offsets.shape[0]
    idx = np.empty(k, dtype=np.int64)
    w = np.empty(k)
    blended = np.empty(na)
    new = np.empty(na)
    sweeps = 0
    residual = np.inf
    while sweeps < max_sweeps:
        delta = 0.0
        for i in range(n):
            for a in range(na):
                if coef[i, a] == 0.0:  # certain to end, or wholly uncertain: no future
                    new[a] = const[i, a]
                    continue
                corner_weights(succ_base[i, a], succ_frac[i, a], offsets, idx, w)
                for b in range(na):
                    blended[b] = 0.0
                for c in range(k):
                    wc = w[c]
                    row = idx[c]
                    for b in range(na):
                        blended[b] += wc * q[row, b]
                best = blended[0]
                for b in range(1, na):
                    best = max(best, blended[b])
                new[a] = const[i, a] + coef[i, a] * best
            for a in range(na):
                delta = max(delta, abs(new[a] - q[i, a]))
                q[i, a] = new[a]
        sweeps += 1
        residual = delta
        if delta < tol:
            break
    return sweeps, residual
