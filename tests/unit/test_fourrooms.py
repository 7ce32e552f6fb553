"""Four Rooms: the Sutton-Precup-Singh layout, goal, start room and slip statistics."""

from __future__ import annotations

import math
from collections import Counter, deque

import numpy as np
import pytest

from services.env.fourrooms import EAST, NORTH, SOUTH, WEST, FourRooms

MOVES = {NORTH: (1, 0), SOUTH: (-1, 0), EAST: (0, 1), WEST: (0, -1)}
HALLWAYS = {(1, 5), (8, 5), (5, 1), (4, 8)}
GOAL = (1, 10)


def within(count: int, n: int, p: float, z: float = 4.5) -> bool:
    return abs(count - n * p) <= z * math.sqrt(n * p * (1 - p)) + 1


def det() -> FourRooms:
    return FourRooms(stochastic=False, seed=0)


def test_spec_and_layout() -> None:
    env = FourRooms(seed=0)
    spec = env.spec
    assert spec.num_actions == 4
    assert [(f.name, f.min, f.max, f.discrete) for f in spec.features] == [
        ("row", 0, 10, True), ("col", 0, 10, True)]
    assert (spec.reward_min, spec.reward_max) == (-1, 0)
    assert spec.stochastic and spec.episodic and not det().spec.stochastic
    free = env.free
    assert int(free.sum()) == 104  # the thesis's N for the lifetime bound 800 ~ 2 N A
    walls = {(r, c) for r in range(11) for c in range(11) if not free[r, c]}
    expected = ({(r, 5) for r in range(11)} | {(5, c) for c in range(5)}
                | {(4, c) for c in range(6, 11)}) - HALLWAYS
    assert walls == expected


def neighbours(env: FourRooms, cell: tuple[int, int]) -> list[tuple[int, int]]:
    """Where the four noiseless moves from ``cell`` lead."""
    out = []
    for a in MOVES:
        env.set_state(list(cell))
        s, *_ = env.step(a)
        out.append((int(s[0]), int(s[1])))
    return out


def test_moves_follow_the_map() -> None:
    env = det()
    for r in range(11):
        for c in range(11):
            if not env.free[r, c] or (r, c) == GOAL:
                continue
            for a, (dr, dc) in MOVES.items():
                env.set_state([r, c])
                s, reward, term, _, _ = env.step(a)
                r2, c2 = r + dr, c + dc
                ok = 0 <= r2 < 11 and 0 <= c2 < 11 and env.free[r2, c2]
                assert (s[0], s[1]) == ((r2, c2) if ok else (r, c))
                assert term == ((s[0], s[1]) == GOAL)
                assert reward == (0.0 if term else -1.0)


def test_every_start_reaches_the_goal_through_hallways() -> None:
    env = det()
    # Breadth-first over the env's own deterministic moves.
    dist = {GOAL: 0}
    frontier = deque([GOAL])
    while frontier:
        cell = frontier.popleft()
        for other in ((cell[0] - dr, cell[1] - dc) for dr, dc in MOVES.values()):
            if other in dist or not (0 <= other[0] < 11 and 0 <= other[1] < 11):
                continue
            if env.free[other] and cell in neighbours(env, other):
                dist[other] = dist[cell] + 1
                frontier.append(other)
    assert len(dist) == 104  # everything is connected
    # From the north-west room the goal is two hallways away: best from (8, 4) through
    # (8, 5) and (4, 8), 4 + 7 + 2 = 13 steps; through (5, 1) and (1, 5) it takes 14.
    assert min(dist[(r, c)] for r in range(6, 11) for c in range(5)) == 13
    assert dist[(8, 4)] == 13 and dist[(6, 1)] == 14


def test_start_uniform_in_north_west_room() -> None:
    env = FourRooms(seed=2)
    n = 10_000
    seen = Counter(tuple(env.reset()[0]) for _ in range(n))
    assert set(seen) == {(r, c) for r in range(6, 11) for c in range(5)}
    assert all(within(v, n, 1 / 25) for v in seen.values())


@pytest.mark.parametrize("action", [SOUTH, WEST])
def test_move_noise(action: int) -> None:
    env = FourRooms(seed=action)
    n = 10_000
    seen: Counter[tuple[int, int]] = Counter()
    for _ in range(n):
        env.set_state([8, 2])
        s, *_ = env.step(action)
        seen[(int(s[0]) - 8, int(s[1]) - 2)] += 1
    side = [d for d in MOVES.values() if d[0] * MOVES[action][0] + d[1] * MOVES[action][1] == 0]
    assert set(seen) == {MOVES[action], *side}
    assert within(seen[MOVES[action]], n, 0.8)
    assert all(within(seen[d], n, 0.1) for d in side)


def test_set_state_rejects_walls() -> None:
    env = det()
    for bad in ([0, 5], [5, 0], [4, 10], [11, 0], [1.5, 1]):
        with pytest.raises(ValueError):
            env.set_state(bad)


def test_random_walk_stays_in_spec() -> None:
    env = FourRooms(seed=3)
    rng = np.random.default_rng(0)
    env.reset()
    for _ in range(4000):
        s, _, term, _, _ = env.step(int(rng.integers(4)))
        assert env.spec.state_problem(s) is None and env.free[int(s[0]), int(s[1])]
        if term:
            env.reset()
