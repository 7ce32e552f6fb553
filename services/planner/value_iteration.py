"""Value iteration on a :class:`TabularModel`, R-Max style: unknown pairs are worth qmax."""

from __future__ import annotations

import numpy as np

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

    Known pairs: ``Q = R + gamma * sum_k trans_prob_k * V[dst_k]`` with ``V = max_a Q``
    (terminal mass adds nothing). Unknown pairs are exactly ``qmax`` and end the rollout.
    Synchronous (Jacobi) sweeps until the largest change is below ``tol``.

    ``q0`` warm-starts the sweeps; it may have fewer rows than the model (states are
    appended by the learner), the missing rows start at qmax. Starting from qmax (the
    default) is optimistic, so the values approach the fixed point from above.
    """
    if not 0.0 <= gamma < 1.0:
        raise ValueError(f"gamma must be in [0, 1), got {gamma}")
    n, na = model.num_states, model.num_actions
    q = np.full((n, na), float(qmax))
    if q0 is not None:
        q0 = np.asarray(q0, dtype=np.float64)
        if q0.ndim != 2 or q0.shape[1] != na or q0.shape[0] > n:
            raise ValueError(f"q0 has shape {q0.shape}, expected at most ({n}, {na})")
        q[: q0.shape[0]] = q0
    known = model.known
    if n == 0 or not known.any():
        return q, 0

    # Only known pairs are computed; work on their flat indices.
    kflat = np.flatnonzero(known.ravel())
    rank = np.full(n * na, -1, dtype=np.int64)
    rank[kflat] = np.arange(kflat.size)
    pair = rank[model.trans_src * na + model.trans_action]
    reward = model.reward.ravel()[kflat]
    prob = model.trans_prob
    dst = model.trans_dst
    nk = kflat.size
    qflat = q.reshape(-1)  # a view: writes go into q
    qflat[np.flatnonzero(~known.ravel())] = qmax

    sweeps = 0
    while sweeps < max_iters:
        v = q.max(axis=1)
        new = reward + gamma * np.bincount(pair, weights=prob * v[dst], minlength=nk)
        delta = np.abs(new - qflat[kflat]).max()
        qflat[kflat] = new
        sweeps += 1
        if delta < tol:
            break
    return q, sweeps

