"""Value iteration on a :class:`TabularModel`, R-Max style: unknown pairs are worth qmax."""

from __future__ import annotations

import numpy as np

from shared.kernels import kernel
from shared.snapshots.tabular import TabularModel


def solve(
    model: TabularModel,
    gamma: float,
    qmax: float,
    tol: float = 1e-4,
    q0: np.ndarray | None = None,
    max_iters: int = 100_000,
) -> tuple[np.ndarray, int]:
    """Action values Q (n, A) of ``model`` and the number of sweeps it took.

    Known pairs: ``Q = R + optimistic * qmax + gamma * sum_k trans_prob_k * V[dst_k]`` with
    ``V = max_a Q`` (terminal mass adds nothing; the optimistic mass is an outcome worth
    qmax). A model with several choices per pair takes the best row: ``Q = max_c`` of that
    sum over row c. Unknown pairs are exactly ``qmax`` and end the rollout. Synchronous
    (Jacobi) sweeps until the largest change is below ``tol``.

    ``q0`` warm-starts the sweeps; it may have fewer rows than the model (states are
    appended by the learner), the missing rows start at qmax. Starting from qmax (the
    default) is optimistic, so the values approach the fixed point from above.
    """
    if not 0.0 <= gamma < 1.0:
        raise ValueError(f"gamma must be in [0, 1), got {gamma}")
    n, na, nc = model.num_states, model.num_actions, model.choices
    q = np.full((n, na), float(qmax))
    if q0 is not None:
        q0 = np.asarray(q0, dtype=np.float64)
        if q0.ndim != 2 or q0.shape[1] != na or q0.shape[0] > n:
            raise ValueError(f"q0 has shape {q0.shape}, expected at most ({n}, {na})")
        q[: q0.shape[0]] = q0
    known = model.known
    if n == 0 or not known.any():
        return q, 0

    # Only known pairs are computed; work on their flat indices, one slot per (pair, row).
    kflat = np.flatnonzero(known.ravel())
    nk = kflat.size
    rank = np.full(n * na, -1, dtype=np.int64)
    rank[kflat] = np.arange(nk)
    pair = rank[model.trans_src * na + model.trans_action]
    # What a row earns before its listed successors: its reward and its novel mass at qmax.
    base = model.reward.reshape(n * na, nc)[kflat]
    optimistic = model.optimistic.reshape(n * na, nc)[kflat]
    if optimistic.any():
        base = base + qmax * optimistic
    qflat = q.reshape(-1)  # a view: writes go into q
    qflat[np.flatnonzero(~known.ravel())] = qmax
    sweeps = _jacobi(q, kflat, np.ascontiguousarray(base), pair,
                     np.ascontiguousarray(model.trans_prob.reshape(-1, nc)), model.trans_dst,
                     float(gamma), float(tol), int(max_iters))
    return q, sweeps


@kernel
def _jacobi(q: np.ndarray, kflat: np.ndarray, base: np.ndarray, pair: np.ndarray,
            prob: np.ndarray, dst: np.ndarray, gamma: float, tol: float,
            max_iters: int) -> int:  # pragma: no cover - compiled
    """Synchronous sweeps over the known pairs of ``q`` (n, A), in place; the sweeps made.

    Each successor entry adds in its order, as ``np.bincount`` would, so the values do not
    depend on this being compiled."""
    n, na = q.shape
    nk, nc = base.shape
    qflat = q.reshape(-1)
    v = np.empty(n)
    backup = np.empty((nk, nc))
    new = np.empty(nk)
    sweeps = 0
    while sweeps < max_iters:
        for s in range(n):
            best = q[s, 0]
            for a in range(1, na):
                if q[s, a] > best:
                    best = q[s, a]
            v[s] = best
        backup[:] = 0.0
        for i in range(pair.shape[0]):
            value = v[dst[i]]
            for c in range(nc):
                backup[pair[i], c] += prob[i, c] * value
        delta = 0.0
        for p in range(nk):
            best = base[p, 0] + gamma * backup[p, 0]
            for c in range(1, nc):
                row = base[p, c] + gamma * backup[p, c]
                if row > best:
                    best = row
            new[p] = best
            change = abs(best - qflat[kflat[p]])
            if change > delta:
                delta = change
        for p in range(nk):
            qflat[kflat[p]] = new[p]
        sweeps += 1
        if delta < tol:
            break
    return sweeps
