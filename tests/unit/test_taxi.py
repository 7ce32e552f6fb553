"""Taxi dynamics against docs/algorithms.md, by sampling."""

from __future__ import annotations

import math
from collections import Counter

import numpy as np
import pytest

from services.env.taxi import EAST, NORTH, PICKUP, PUTDOWN, SOUTH, WEST, Taxi

LANDMARKS = [(4, 0), (0, 3), (4, 4), (0, 0)]  # from the spec, not the module
MOVES = {NORTH: (1, 0), SOUTH: (-1, 0), EAST: (0, 1), WEST: (0, -1)}


def within(count: int, n: int, p: float, z: float = 4.5) -> bool:
    """``count`` successes in ``n`` trials is consistent with probability ``p``."""
    return abs(count - n * p) <= z * math.sqrt(n * p * (1 - p)) + 1


def state(row: int, col: int, passenger: int, dest: int) -> np.ndarray:
    return np.array([row, col, passenger, dest], dtype=np.float64)


def test_spec() -> None:
    spec = Taxi(seed=0).spec
    assert spec.num_actions == 6
    assert [f.name for f in spec.features] == ["row", "col", "passenger", "destination"]
    assert all(f.discrete for f in spec.features)
    assert [(f.min, f.max) for f in spec.features] == [(0, 4), (0, 4), (0, 4), (0, 3)]
    assert (spec.reward_min, spec.reward_max) == (-10, 20)
    assert spec.episodic and spec.stochastic
    assert spec.qmax(0.99) == pytest.approx(2000.0)
    assert not Taxi(stochastic=False).spec.stochastic
    # Deterministic moves with a fickle passenger are still a stochastic task.
    assert Taxi(stochastic=False, fickle=True).spec.stochastic


def test_observation_dtype_and_reset_seed() -> None:
    env = Taxi()
    s1, info = env.reset(seed=123)
    assert s1.dtype == np.float64 and s1.shape == (4,) and info == {}
    s2, _ = env.reset(seed=123)
    assert np.array_equal(s1, s2)
    a = [Taxi(seed=9).reset()[0].tolist() for _ in range(3)]
    assert a[0] == a[1] == a[2]


def test_walls_and_edges_block_deterministic() -> None:
    # Walls between columns 0|1 and 2|3 in rows 0-1, 1|2 in rows 3-4 (row 0 south).
    walls = {(0, 0), (1, 0), (0, 2), (1, 2), (3, 1), (4, 1)}  # (row, west column)
    expected_blocked = set()
    for r in range(5):
        for c in range(5):
            if r == 4:
                expected_blocked.add((r, c, NORTH))
            if r == 0:
                expected_blocked.add((r, c, SOUTH))
            if c == 4 or (r, c) in walls:
                expected_blocked.add((r, c, EAST))
            if c == 0 or (r, c - 1) in walls:
                expected_blocked.add((r, c, WEST))
    env = Taxi(stochastic=False, seed=0)
    blocked = set()
    for r in range(5):
        for c in range(5):
            for a, (dr, dc) in MOVES.items():
                env.set_state(state(r, c, 0, 1))
                s2, reward, term, trunc, _ = env.step(a)
                assert reward == -1.0 and not term and not trunc
                if s2[0] == r and s2[1] == c:
                    blocked.add((r, c, a))
                else:
                    assert (s2[0], s2[1]) == (r + dr, c + dc)
                assert s2[2] == 0 and s2[3] == 1
    assert blocked == expected_blocked
    assert len(blocked) == 20 + 12


@pytest.mark.parametrize("action", [NORTH, SOUTH, EAST, WEST])
def test_move_noise(action: int) -> None:
    env = Taxi(stochastic=True, seed=action)
    n = 20_000
    outcomes: Counter[tuple[int, int]] = Counter()
    for _ in range(n):
        env.set_state(state(2, 2, 0, 1))  # centre: no wall in any direction
        s2, r, *_ = env.step(action)
        assert r == -1.0
        outcomes[(int(s2[0]) - 2, int(s2[1]) - 2)] += 1
    intended = MOVES[action]
    perpendicular = [d for d in MOVES.values() if d[0] * intended[0] + d[1] * intended[1] == 0]
    assert set(outcomes) <= {intended, *perpendicular}
    assert within(outcomes[intended], n, 0.8)
    for d in perpendicular:
        assert within(outcomes[d], n, 0.1)


def test_slip_into_wall_stays() -> None:
    # From (0, 0) going north, a slip east hits the wall and a slip west hits the edge.
    env = Taxi(stochastic=True, seed=5)
    n = 5000
    stayed = 0
    for _ in range(n):
        env.set_state(state(0, 0, 0, 1))
        s2, r, *_ = env.step(NORTH)
        assert r == -1.0
        assert (s2[0], s2[1]) in {(1, 0), (0, 0)}
        stayed += (s2[0], s2[1]) == (0, 0)
    assert within(stayed, n, 0.2)


def test_pickup_and_putdown() -> None:
    env = Taxi(stochastic=False, seed=0)
    for p, (r, c) in enumerate(LANDMARKS):
        dest = (p + 1) % 4
        env.set_state(state(r, c, p, dest))
        s2, reward, term, _, _ = env.step(PICKUP)
        assert reward == -1.0 and not term and s2[2] == 4
        # Pickup again with the passenger aboard is illegal.
        s3, reward, term, _, _ = env.step(PICKUP)
        assert reward == -10.0 and not term and np.array_equal(s2, s3)
        # Putdown away from the destination (here: the pickup landmark) is illegal.
        s4, reward, term, _, _ = env.step(PUTDOWN)
        assert reward == -10.0 and not term and np.array_equal(s3, s4)
    # Pickup away from the passenger, putdown without a passenger.
    env.set_state(state(2, 2, 0, 1))
    for a in (PICKUP, PUTDOWN):
        s2, reward, term, _, _ = env.step(a)
        assert reward == -10.0 and not term and s2.tolist() == [2, 2, 0, 1]
    env.set_state(state(4, 0, 1, 0))  # at landmark 0 but the passenger waits at landmark 1
    assert env.step(PICKUP)[1] == -10.0


@pytest.mark.parametrize("dest", range(4))
def test_delivery_is_terminal(dest: int) -> None:
    env = Taxi(stochastic=False, seed=0)
    r, c = LANDMARKS[dest]
    env.set_state(state(r, c, 4, dest))
    s2, reward, term, trunc, _ = env.step(PUTDOWN)
    assert reward == 20.0 and term and not trunc
    assert s2.tolist() == [r, c, dest, dest]
    with pytest.raises(RuntimeError):
        env.step(NORTH)


def test_step_errors() -> None:
    env = Taxi(seed=0)
    with pytest.raises(RuntimeError):
        env.step(0)
    env.reset()
    for bad in (-1, 6, 1.5):
        with pytest.raises(ValueError):
            env.step(bad)  # type: ignore[arg-type]


def test_fickle_rate_once_and_only_on_successful_move() -> None:
    # Deterministic moves isolate the passenger's randomness.
    env = Taxi(stochastic=False, fickle=True, seed=11)
    n = 6000
    changed = 0
    new_dest: Counter[int] = Counter()
    for _ in range(n):
        env.set_state(state(0, 0, 3, 0))  # passenger at landmark 3 (0, 0), going to 0
        env.step(PICKUP)
        for _ in range(3):  # bumping the edge or wall is not a successful move
            s, *_ = env.step(WEST)
            assert s.tolist() == [0, 0, 4, 0]
            s, *_ = env.step(SOUTH)
            assert s.tolist() == [0, 0, 4, 0]
        s, *_ = env.step(NORTH)
        assert (s[0], s[1]) == (1, 0)
        d = int(s[3])
        if d != 0:
            changed += 1
            new_dest[d] += 1
        for a in (NORTH, NORTH, SOUTH, NORTH):  # later moves never change it again
            s, *_ = env.step(a)
            assert int(s[3]) == d
    assert within(changed, n, 0.3)
    assert set(new_dest) == {1, 2, 3}
    for d in (1, 2, 3):
        assert within(new_dest[d], changed, 1 / 3)


def test_fickle_in_stochastic_default() -> None:
    env = Taxi(seed=4)  # stochastic, fickle by default
    n = 4000
    changed = 0
    for _ in range(n):
        env.set_state(state(2, 0, 4, 2))  # no pickup yet: the rule is not armed
        for _ in range(3):
            s, *_ = env.step(EAST)
            assert s[3] == 2
        env.set_state(state(4, 4, 2, 0))
        env.step(PICKUP)
        while True:
            s, *_ = env.step(WEST)
            if (s[0], s[1]) != (4, 4):
                break
        changed += s[3] != 0
    assert within(changed, n, 0.3)


def test_deterministic_has_no_noise_and_no_fickle() -> None:
    env = Taxi(stochastic=False, seed=3)
    assert env.fickle is False
    for _ in range(500):
        env.set_state(state(0, 0, 3, 1))
        env.step(PICKUP)
        s, *_ = env.step(NORTH)
        assert s.tolist() == [1, 0, 4, 1]
        s, *_ = env.step(NORTH)
        assert s.tolist() == [2, 0, 4, 1]


def test_start_distribution() -> None:
    env = Taxi(seed=2)
    n = 20_000
    cells: Counter[tuple[int, int]] = Counter()
    passengers: Counter[int] = Counter()
    pairs: Counter[tuple[int, int]] = Counter()
    for _ in range(n):
        s, _ = env.reset()
        r, c, p, d = (int(x) for x in s)
        assert np.array_equal(s, np.round(s))
        assert p != d and 0 <= p <= 3 and 0 <= d <= 3
        cells[(r, c)] += 1
        passengers[p] += 1
        pairs[(p, d)] += 1
    assert len(cells) == 25 and all(within(v, n, 1 / 25) for v in cells.values())
    assert all(within(passengers[p], n, 1 / 4) for p in range(4))
    assert len(pairs) == 12 and all(within(v, n, 1 / 12) for v in pairs.values())


def test_set_state_rejects_bad_states() -> None:
    env = Taxi(seed=0)
    for bad in ([5, 0, 0, 1], [0, 0, 0, 4], [0.5, 0, 0, 1], [0, 0, 0]):
        with pytest.raises(ValueError):
            env.set_state(bad)
