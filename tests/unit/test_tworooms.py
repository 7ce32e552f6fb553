"""Two Rooms: walls, doorway, goal, slip statistics and the action delay."""

from __future__ import annotations

import math
from collections import Counter

import numpy as np
import pytest

from services.env.tworooms import EAST, NORTH, SOUTH, WEST, TwoRooms

MOVES = {NORTH: (1, 0), SOUTH: (-1, 0), EAST: (0, 1), WEST: (0, -1)}


def within(count: int, n: int, p: float, z: float = 4.5) -> bool:
    return abs(count - n * p) <= z * math.sqrt(n * p * (1 - p)) + 1


def det(delay: int = 0, seed: int = 0) -> TwoRooms:
    return TwoRooms(stochastic=False, delay=delay, seed=seed)


def test_spec_and_map() -> None:
    env = TwoRooms(seed=0)
    spec = env.spec
    assert spec.num_actions == 4
    assert [(f.name, f.min, f.max, f.discrete) for f in spec.features] == [
        ("row", 0, 4, True), ("col", 0, 10, True)]
    assert (spec.reward_min, spec.reward_max) == (-1, 0)
    assert spec.stochastic and spec.episodic and not det().spec.stochastic
    # Column 5 is wall except the doorway (2, 5): 51 free cells (lifetime bound 408).
    assert int(env.free.sum()) == 51
    assert [r for r in range(5) if env.free[r, 5]] == [2]


def test_wall_and_doorway() -> None:
    env = det()
    for r in range(5):
        env.set_state([r, 4])
        s, reward, *_ = env.step(EAST)
        assert s.tolist() == ([2, 5] if r == 2 else [r, 4]) and reward == -1
        env.set_state([r, 6])
        assert env.step(WEST)[0].tolist() == ([2, 5] if r == 2 else [r, 6])
    for a in (NORTH, SOUTH):
        env.set_state([2, 5])
        assert env.step(a)[0].tolist() == [2, 5]
    env.set_state([2, 5])
    assert env.step(WEST)[0].tolist() == [2, 4]
    env.set_state([4, 10])
    assert env.step(NORTH)[0].tolist() == [4, 10] and env.step(EAST)[0].tolist() == [4, 10]


def test_goal_and_a_shortest_path() -> None:
    env = det()
    env.set_state([2, 1])
    s, r, term, trunc, _ = env.step(SOUTH)
    assert s.tolist() == [1, 1] and r == 0 and term and not trunc
    with pytest.raises(RuntimeError):
        env.step(NORTH)
    env.set_state([2, 9])
    path = [WEST] * 8 + [SOUTH]
    rewards = [env.step(a)[1] for a in path]
    assert rewards == [-1] * 8 + [0]


def test_start_uniform_in_right_room() -> None:
    env = TwoRooms(seed=5)
    n = 10_000
    seen = Counter(tuple(env.reset()[0]) for _ in range(n))
    assert set(seen) == {(r, c) for r in range(5) for c in range(6, 11)}
    assert all(within(v, n, 1 / 25) for v in seen.values())


@pytest.mark.parametrize("action", [NORTH, EAST])
def test_move_noise(action: int) -> None:
    env = TwoRooms(seed=action)
    n = 10_000
    seen: Counter[tuple[int, int]] = Counter()
    for _ in range(n):
        env.set_state([2, 8])
        s, *_ = env.step(action)
        seen[(int(s[0]) - 2, int(s[1]) - 8)] += 1
    side = [d for d in MOVES.values() if d[0] * MOVES[action][0] + d[1] * MOVES[action][1] == 0]
    assert set(seen) == {MOVES[action], *side}
    assert within(seen[MOVES[action]], n, 0.8)
    assert all(within(seen[d], n, 0.1) for d in side)


@pytest.mark.parametrize("delay", [1, 2, 3])
def test_actions_execute_d_steps_later(delay: int) -> None:
    plain, late = det(seed=4), det(delay=delay, seed=4)
    assert np.array_equal(plain.reset()[0], late.reset()[0])
    actions = [WEST, WEST, NORTH, WEST, SOUTH, SOUTH, EAST, WEST, WEST, NORTH]
    for t, a in enumerate(actions):
        s, r, term, _, info = late.step(a)
        if t < delay:
            # Nothing chosen has arrived yet: the agent stays, and time still costs.
            assert np.array_equal(s, plain._obs()) and r == -1 and not term
            assert info["executed"] == -1
        else:
            expected = plain.step(actions[t - delay])
            assert np.array_equal(s, expected[0]) and r == expected[1]
            assert info["executed"] == actions[t - delay]


def test_delay_resets_pending_actions() -> None:
    env = det(delay=2)
    env.reset()
    env.step(WEST)
    env.step(WEST)
    start, _ = env.reset()
    # The two WESTs chosen last episode are forgotten.
    assert np.array_equal(env.step(NORTH)[0], start)
    assert np.array_equal(env.step(NORTH)[0], start)
    with pytest.raises(ValueError):
        TwoRooms(delay=-1)


def test_random_walk_stays_in_spec() -> None:
    env = TwoRooms(seed=9, delay=2)
    rng = np.random.default_rng(0)
    env.reset()
    for _ in range(4000):
        s, r, term, _, _ = env.step(int(rng.integers(4)))
        assert env.spec.state_problem(s) is None and env.free[int(s[0]), int(s[1])]
        if term:
            env.reset()
