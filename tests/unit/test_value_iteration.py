"""Value iteration on small MDPs with hand-computed values."""

from __future__ import annotations

import numpy as np
import pytest

from services.planner.value_iteration import solve
from shared.snapshots.tabular import TabularModel


def make_model(n: int, na: int, pairs: dict[tuple[int, int], tuple[float, float, dict[int, float]]]
               ) -> TabularModel:
    """pairs: (s, a) -> (reward, terminal prob, {dst: joint prob}); others unknown."""
    known = np.zeros((n, na), dtype=bool)
    reward = np.zeros((n, na))
    terminal = np.zeros((n, na))
    src, act, dst, prob = [], [], [], []
    for (s, a), (r, term, succ) in pairs.items():
        known[s, a] = True
        reward[s, a] = r
        terminal[s, a] = term
        for d, p in succ.items():
            src.append(s)
            act.append(a)
            dst.append(d)
            prob.append(p)
    return TabularModel.from_dict({
        "states": np.arange(n, dtype=np.float64).reshape(n, 1),
        "known": known, "reward": reward, "terminal": terminal,
        "trans_src": np.array(src, dtype=np.int64), "trans_action": np.array(act, dtype=np.int64),
        "trans_dst": np.array(dst, dtype=np.int64), "trans_prob": np.array(prob, dtype=np.float64),
        "num_actions": na, "dim": 1,
    })


def chain(unknown: tuple[int, int] | None = None) -> TabularModel:
    # States 0 -> 1 -> 2 -> end. Action 0 "go": from 0 reaches 1 with 0.5 (else stays),
    # from 1 reaches 2 (r -1), from 2 ends with +10. Action 1 "wait": -2, stay.
    pairs = {
        (0, 0): (-1.0, 0.0, {1: 0.5, 0: 0.5}),
        (1, 0): (-1.0, 0.0, {2: 1.0}),
        (2, 0): (10.0, 1.0, {}),
        (0, 1): (-2.0, 0.0, {0: 1.0}),
        (1, 1): (-2.0, 0.0, {1: 1.0}),
        (2, 1): (-2.0, 0.0, {2: 1.0}),
    }
    if unknown is not None:
        del pairs[unknown]
    return make_model(3, 2, pairs)


def test_chain_hand_computed() -> None:
    q, sweeps = solve(chain(), gamma=0.9, qmax=100.0, tol=1e-12)
    # V2 = 10; V1 = -1 + 0.9 * 10 = 8; V0 = -1 + 0.9 (0.5 * 8 + 0.5 V0) => V0 = 2.6 / 0.55.
    v0 = 2.6 / 0.55
    expected = np.array([
        [v0, -2 + 0.9 * v0],
        [8.0, -2 + 0.9 * 8.0],
        [10.0, -2 + 0.9 * 10.0],
    ])
    assert np.allclose(q, expected, atol=1e-9)
    assert sweeps > 1
    # The default tolerance stops early but close: error <= tol * gamma / (1 - gamma).
    q_default, _ = solve(chain(), gamma=0.9, qmax=100.0)
    assert np.abs(q_default - expected).max() < 1e-3


def test_partial_termination() -> None:
    # One state: reward 1, ends with 0.5, else stays: Q = 1 + 0.9 * 0.5 Q.
    model = make_model(1, 1, {(0, 0): (1.0, 0.5, {0: 0.5})})
    q, _ = solve(model, gamma=0.9, qmax=50.0, tol=1e-12)
    assert q[0, 0] == pytest.approx(1 / (1 - 0.45))


def test_unknown_pairs_are_qmax() -> None:
    q, _ = solve(chain(unknown=(1, 1)), gamma=0.9, qmax=100.0, tol=1e-12)
    assert q[1, 1] == 100.0  # exactly: an unknown pair ends the rollout at qmax
    # V1 = 100 now; V0 = -1 + 0.9 (0.5 * 100 + 0.5 V0) => V0 = 44 / 0.55 = 80.
    assert q[0, 0] == pytest.approx(80.0)
    assert q[1, 0] == pytest.approx(-1 + 9.0)
    assert q[2, 0] == pytest.approx(10.0)


def test_no_known_pairs() -> None:
    model = make_model(4, 3, {})
    q, sweeps = solve(model, gamma=0.99, qmax=7.0)
    assert q.shape == (4, 3) and np.all(q == 7.0) and sweeps == 0
    empty = TabularModel.empty(dim=2, num_actions=3)
    q, _ = solve(empty, gamma=0.99, qmax=7.0)
    assert q.shape == (0, 3)


def random_model(rng: np.random.Generator, n: int = 60, na: int = 4,
                 unknown_frac: float = 0.1) -> TabularModel:
    pairs = {}
    for s in range(n):
        for a in range(na):
            if rng.random() < unknown_frac:
                continue
            dsts = rng.choice(n, size=3, replace=False)
            w = rng.random(4)
            w /= w.sum()
            pairs[(s, a)] = (float(rng.normal()), float(w[3]),
                             {int(d): float(p) for d, p in zip(dsts, w[:3], strict=True)})
    return make_model(n, na, pairs)


def test_matches_bellman_fixed_point_on_random_mdp() -> None:
    rng = np.random.default_rng(0)
    model = random_model(rng)
    q, _ = solve(model, gamma=0.95, qmax=20.0, tol=1e-10)
    # Check the Bellman equation directly, with a loop written independently.
    v = q.max(axis=1)
    for s in range(model.num_states):
        for a in range(model.num_actions):
            if not model.known[s, a]:
                assert q[s, a] == 20.0
                continue
            sel = (model.trans_src == s) & (model.trans_action == a)
            target = model.reward[s, a] + 0.95 * float(
                np.sum(model.trans_prob[sel] * v[model.trans_dst[sel]]))
            assert q[s, a] == pytest.approx(target, abs=1e-8)


def test_warm_start_same_answer_fewer_sweeps() -> None:
    rng = np.random.default_rng(1)
    model = random_model(rng)
    q_cold, sweeps_cold = solve(model, gamma=0.95, qmax=20.0)
    # Re-solving from the solution takes one sweep.
    q_again, sweeps_again = solve(model, gamma=0.95, qmax=20.0, q0=q_cold)
    assert sweeps_again == 1 and np.abs(q_again - q_cold).max() < 1e-4
    # A small model change: one unknown pair becomes known.
    s, a = map(int, np.argwhere(~model.known)[0])
    d = model.to_dict()
    d["known"] = d["known"].copy()
    d["known"][s, a] = True
    d["reward"] = d["reward"].copy()
    d["reward"][s, a] = -1.0
    d["terminal"] = d["terminal"].copy()
    d["terminal"][s, a] = 1.0
    changed = TabularModel.from_dict(d)
    q_new_cold, sweeps_new_cold = solve(changed, gamma=0.95, qmax=20.0)
    q_new_warm, sweeps_new_warm = solve(changed, gamma=0.95, qmax=20.0, q0=q_cold)
    assert sweeps_new_warm < sweeps_new_cold
    assert np.abs(q_new_warm - q_new_cold).max() < 0.01  # both within tol/(1-gamma)
    assert q_new_warm[s, a] == pytest.approx(-1.0)


def test_warm_start_with_fewer_rows_pads_qmax() -> None:
    model = chain()
    q, _ = solve(model, gamma=0.9, qmax=100.0, tol=1e-12)
    q2, _ = solve(model, gamma=0.9, qmax=100.0, tol=1e-12, q0=q[:1])
    assert np.allclose(q, q2)
    with pytest.raises(ValueError):
        solve(model, gamma=0.9, qmax=100.0, q0=np.zeros((4, 2)))
    with pytest.raises(ValueError):
        solve(model, gamma=0.9, qmax=100.0, q0=np.zeros((3, 3)))
    with pytest.raises(ValueError):
        solve(model, gamma=1.0, qmax=100.0)


def test_max_iters_caps_sweeps() -> None:
    q, sweeps = solve(chain(), gamma=0.9, qmax=100.0, tol=0.0, max_iters=7)
    assert sweeps == 7
