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

Holding an action (``hold`` > 1). Where one step moves the state a small share of a cell
(the bicycle tilts by about a thousandth of a radian in its 10 ms step; a 10^4 grid's cells
are 0.05 rad wide), a one-step backup blends each node almost wholly with its own cell, and
the interpolation's smearing swamps the differences between actions. So each pair's backup
follows the model from its node, holding the action, until the state has moved one node
spacing in some dimension, the episode is certain to end, or ``hold`` steps are made (the
time step adapted to the grid, as in Munos & Moore's variable-resolution control). Between
nodes the model is the multilinear interpolation of its node predictions (the change of
state, reward, end probability and uncertainty); the k steps fold into the same form,

    Q(x_i, a) = const + coef max_a' Q(x_k, a'),

const the blended rewards and V_MAX shares along the way and coef the certain, continuing,
discounted share left at x_k, so a sweep costs what a one-step sweep does; only finding
the successors (once per model) grows with the steps held.

Sweeps are Gauss-Seidel: each node's new row is written in place and read by the nodes
after it in the same sweep. That needs no second copy of Q and reaches the tolerance in
fewer sweeps than synchronous (Jacobi) updates; the fixed point is the same (both are
gamma-contractions in the max norm), only the path to it depends on the node order.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from shared.grid import Grid
from shared.grid_kernels import corner_weights, point_cell
from shared.kernels import kernel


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
    ends) and ``uncertainty`` (N, A), N the grid's nodes in C order. ``hold``: the most
    steps a pair's backup holds its action (1: the one-step backup; see the module doc)."""

    def __init__(self, grid: Grid, next_states: np.ndarray, reward: np.ndarray,
                 terminal: np.ndarray, uncertainty: np.ndarray, gamma: float,
                 v_max: float, hold: int = 1) -> None:
        if not 0.0 <= gamma < 1.0:
            raise ValueError(f"gamma must be in [0, 1), got {gamma}")
        if not np.isfinite(v_max):
            raise ValueError(f"v_max must be finite, got {v_max}")
        if isinstance(hold, bool) or not isinstance(hold, (int, np.integer)) or hold < 1:
            raise ValueError(f"hold must be an integer >= 1, got {hold!r}")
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
        self.hold = int(hold)
        if self.hold == 1:
            # Q = const + coef * max_a' Q(f, a'): the certain share of the reward plus the
            # uncertain share at V_MAX, and the certain, continuing share of the future.
            const = (1.0 - c) * r + c * self.v_max
            coef = (1.0 - c) * self.gamma * (1.0 - p_end)
            self.steps = np.ones((n, na), dtype=np.int64)
        else:
            nodes = grid.nodes()
            succ, const, coef, self.steps = _held_backups(
                nodes, np.ascontiguousarray(succ - nodes[:, None, :]), r, p_end, c,
                grid.lows, grid.highs, grid.spacing, grid.counts, grid.strides, grid.offsets,
                self.gamma, self.v_max, self.hold)
        base, frac = grid.cells(succ.reshape(n * na, grid.dim))
        self.succ_base = base.reshape(n, na)
        self.succ_frac = frac.reshape(n, na, grid.dim)
        self.const = np.ascontiguousarray(const)
        self.coef = np.ascontiguousarray(coef)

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
               max_sweeps: int = 10_000, hold: int = 1) -> GridSolution:
    """Solve the grid backup (see the module doc) from ``q0`` (default V_MAX everywhere)."""
    t0 = time.perf_counter()
    backup = GridBackup(grid, next_states, reward, terminal, uncertainty, gamma, v_max, hold)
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
@kernel(fastmath=True)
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


@kernel
def _held_backups(nodes: np.ndarray, change: np.ndarray, reward: np.ndarray,
                  terminal: np.ndarray, uncertainty: np.ndarray, lows: np.ndarray,
                  highs: np.ndarray, spacing: np.ndarray, counts: np.ndarray,
                  strides: np.ndarray, offsets: np.ndarray, gamma: float, v_max: float,
                  hold: int) -> tuple[np.ndarray, np.ndarray, np.ndarray,
                                      np.ndarray]:  # pragma: no cover - compiled
    """Each pair's held backup (module doc): the state reached, const, coef, steps made.
    ``change`` (N, A, D) is the model's predicted change of state at each node."""
    n, na, d = change.shape
    k = 1 << d
    succ = np.empty((n, na, d))
    const = np.empty((n, na))
    coef = np.empty((n, na))
    steps = np.empty((n, na), dtype=np.int64)
    idx = np.empty(k, dtype=np.int64)
    w = np.empty(k)
    frac = np.empty(d)
    x = np.empty(d)
    move = np.empty(d)
    for i in range(n):
        for a in range(na):
            for j in range(d):
                x[j] = nodes[i, j]
                move[j] = change[i, a, j]
            r = reward[i, a]
            p = terminal[i, a]
            c = uncertainty[i, a]
            acc = 0.0
            carry = 1.0
            made = 0
            while True:
                acc += carry * ((1.0 - c) * r + c * v_max)
                carry *= (1.0 - c) * gamma * (1.0 - p)
                moved = 0.0
                still = True
                for j in range(d):
                    y = min(max(x[j] + move[j], lows[j]), highs[j])
                    if y != x[j]:
                        still = False
                    x[j] = y
                    if spacing[j] > 0.0:
                        moved = max(moved, abs(y - nodes[i, j]) / spacing[j])
                made += 1
                # A fixed point of the model (nothing moves, or the box's wall holds it)
                # gains nothing from more steps: its self-loop solves to the same value.
                if made >= hold or moved >= 1.0 or carry == 0.0 or still:
                    break
                # The model between nodes: its node predictions blended at x.
                base = point_cell(x, lows, spacing, counts, strides, frac)
                corner_weights(base, frac, offsets, idx, w)
                r = 0.0
                p = 0.0
                c = 0.0
                for j in range(d):
                    move[j] = 0.0
                for q in range(k):
                    wq = w[q]
                    if wq == 0.0:
                        continue
                    row = idx[q]
                    r += wq * reward[row, a]
                    p += wq * terminal[row, a]
                    c += wq * uncertainty[row, a]
                    for j in range(d):
                        move[j] += wq * change[row, a, j]
            for j in range(d):
                succ[i, a, j] = x[j]
            const[i, a] = acc
            coef[i, a] = carry
            steps[i, a] = made
    return succ, const, coef, steps
