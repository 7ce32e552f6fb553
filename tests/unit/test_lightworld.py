"""Light World: sensors, walls, and the key -> lock -> door sequence that pays +10."""

from __future__ import annotations

import math
from collections import Counter

import numpy as np
import pytest

from services.env.lightworld import (
    EAST,
    NORTH,
    PICKUP,
    PRESS,
    ROOMS,
    SOUTH,
    WEST,
    LightWorld,
)

# Feature indices, from the spec's order.
ROW, COL, HAVE_KEY, DOOR_OPEN, ROOM = range(5)
KEY, LOCK, DOOR = slice(5, 9), slice(9, 13), slice(13, 17)  # each [N, E, W, S]
MOVES = {NORTH: (1, 0), EAST: (0, 1), WEST: (0, -1), SOUTH: (-1, 0)}


def within(count: int, n: int, p: float, z: float = 4.5) -> bool:
    return abs(count - n * p) <= z * math.sqrt(n * p * (1 - p)) + 1


def det() -> LightWorld:
    env = LightWorld(stochastic=False, seed=0)
    env.reset()
    return env


def obs(env: LightWorld) -> np.ndarray:
    return env._obs()


def test_spec() -> None:
    spec = LightWorld(seed=0).spec
    assert spec.num_actions == 6 and spec.dim == 17
    names = [f.name for f in spec.features]
    assert names[:5] == ["row", "col", "have_key", "door_open", "room"]
    assert names[5:] == [f"{o}_{d}" for o in ("key", "lock", "door") for d in "news"]
    assert all(f.discrete and f.min == 0 for f in spec.features)
    assert [f.max for f in spec.features[:5]] == [7, 7, 1, 1, 3]
    assert all(f.max == 10 for f in spec.features[5:])
    assert (spec.reward_min, spec.reward_max) == (0, 10)
    assert spec.stochastic and not spec.episodic
    sizes = {(r.height, r.width) for r in ROOMS}
    assert len(ROOMS) == 4 and all(5 <= h <= 8 and 5 <= w <= 8 for h, w in sizes)


def test_sensors_read_ten_minus_distance() -> None:
    env = det()
    lock, door = ROOMS[0].lock, ROOMS[0].door  # (2, 6) and (5, 6)
    env.set_state(room=0, row=3, col=3, key=(5, 1))
    s = obs(env)
    assert s[:5].tolist() == [3, 3, 0, 0, 0]
    assert s[KEY].tolist() == [8, 0, 8, 0]  # two north, two west
    assert s[LOCK].tolist() == [0, 10 - (lock[1] - 3), 0, 10 - (3 - lock[0])]
    assert s[DOOR].tolist() == [0, 0, 0, 0]  # the door is dark until open
    env.set_state(room=0, row=3, col=3, key=(3, 3), door_open=True)
    s = obs(env)
    assert s[KEY].tolist() == [10, 10, 10, 10]  # standing on it
    assert s[DOOR].tolist() == [10 - (door[0] - 3), 10 - (door[1] - 3), 0, 0]
    env.set_state(room=0, row=2, col=1, key=(2, 4), have_key=True)
    s = obs(env)
    assert s[KEY].tolist() == [0, 0, 0, 0]  # a held key gives no light
    assert s[LOCK].tolist() == [10, 5, 0, 10]  # same row: both N and S read 10


def walk_to(env: LightWorld, target_sensors: slice) -> None:
    """Walk onto an object using only its lights: first along the axis with more to go,
    the other when a wall blocks, and back off a wall cell when both are blocked."""
    for _ in range(40):
        s = obs(env)
        n, e, w, so = s[target_sensors]
        if n == e == w == so == 10:
            return
        # A lit object on one side only lights that side's sensor, with 10 - distance.
        ew = EAST if e and not w else WEST if w and not e else None
        ns = NORTH if n and not so else SOUTH if so and not n else None
        dx, dy = 10 - max(e, w), 10 - max(n, so)
        order = [a for a in ((ns, ew) if dy > dx else (ew, ns)) if a is not None]
        for a in (*order, NORTH, EAST, SOUTH, WEST):
            after, r, term, _, _ = env.step(a)
            assert r == 0.0 and not term
            if not np.array_equal(after[:2], s[:2]):
                break
    raise AssertionError("did not reach the object")


def test_key_lock_door_sequence_pays_ten_in_every_room() -> None:
    env = det()
    total = 0.0
    for k in range(len(ROOMS)):
        room = ROOMS[k]
        assert obs(env)[ROOM] == k
        # The door will not open without the key, and a closed door does not let out.
        walk_to(env, LOCK)
        s, r, *_ = env.step(PRESS)
        assert s[DOOR_OPEN] == 0 and r == 0
        walk_to(env, KEY)
        s, r, *_ = env.step(PICKUP)
        assert s[HAVE_KEY] == 1 and r == 0 and s[KEY].sum() == 0
        walk_to(env, LOCK)
        s, r, *_ = env.step(PRESS)
        assert s[DOOR_OPEN] == 1 and r == 0 and s[DOOR].max() > 0
        walk_to(env, DOOR)
        out = room.exit_direction()
        s, r, term, trunc, _ = env.step(out)
        assert r == 10.0 and not term and not trunc
        total += r
        nxt = ROOMS[(k + 1) % len(ROOMS)]
        assert s[:5].tolist() == [*nxt.entry, 0, 0, (k + 1) % len(ROOMS)]
        assert env.spec.state_problem(s) is None
    assert total == 40.0 and obs(env)[ROOM] == 0


def test_closed_door_and_walls_block() -> None:
    env = det()
    room = ROOMS[0]
    env.set_state(room=0, row=room.door[0], col=room.door[1], key=(1, 1), have_key=True)
    s, r, *_ = env.step(room.exit_direction())
    assert (s[ROW], s[COL]) == room.door and r == 0
    # Along the wall from the door cell: blocked; back inside: fine.
    for a in (NORTH, SOUTH):
        env.set_state(room=0, row=room.door[0], col=room.door[1], key=(1, 1))
        s, *_ = env.step(a)
        assert (s[ROW], s[COL]) == room.door
    s, *_ = env.step(WEST)
    assert (s[ROW], s[COL]) == (room.door[0], room.door[1] - 1)
    # Plain wall cells are never entered.
    env.set_state(room=0, row=1, col=1, key=(3, 3))
    for a in (SOUTH, WEST):
        assert env.step(a)[0][:2].tolist() == [1, 1]
    env.set_state(room=0, row=3, col=5, key=(3, 3))  # east wall here is not lock or door
    assert env.step(EAST)[0][:2].tolist() == [3, 5]


def test_pickup_and_press_elsewhere_do_nothing() -> None:
    env = det()
    env.set_state(room=0, row=3, col=3, key=(4, 4))
    before = obs(env)
    for a in (PICKUP, PRESS):
        s, r, *_ = env.step(a)
        assert np.array_equal(s, before) and r == 0


def test_move_noise() -> None:
    env = LightWorld(seed=8)
    env.reset()
    n = 8000
    seen: Counter[tuple[int, int]] = Counter()
    for _ in range(n):
        env.set_state(room=0, row=3, col=3, key=(1, 1))
        s, *_ = env.step(NORTH)
        seen[(int(s[ROW]) - 3, int(s[COL]) - 3)] += 1
    assert set(seen) == {(1, 0), (0, 1), (0, -1)}
    assert within(seen[(1, 0)], n, 0.9)
    assert within(seen[(0, 1)], n, 0.05) and within(seen[(0, -1)], n, 0.05)


def test_key_redrawn_on_entry_and_start() -> None:
    env = LightWorld(stochastic=False, seed=3)
    starts = Counter()
    for _ in range(600):
        s, _ = env.reset()
        assert s[ROOM] == 0 and ROOMS[0].inside(int(s[ROW]), int(s[COL]))
        starts[(int(s[ROW]), int(s[COL]))] += 1
    assert len(starts) == (ROOMS[0].height - 2) * (ROOMS[0].width - 2)
    keys = Counter()
    door = ROOMS[0].door
    for _ in range(300):
        env.set_state(room=0, row=door[0], col=door[1], key=(1, 1), door_open=True)
        env.step(ROOMS[0].exit_direction())
        assert ROOMS[1].inside(*env.key_cell)
        keys[env.key_cell] += 1
    assert len(keys) == (ROOMS[1].height - 2) * (ROOMS[1].width - 2)


def test_continuing_random_walk_stays_in_spec() -> None:
    env = LightWorld(seed=1)
    rng = np.random.default_rng(0)
    env.reset()
    for _ in range(5000):
        s, r, term, trunc, _ = env.step(int(rng.integers(6)))
        assert env.spec.state_problem(s) is None
        assert r in (0.0, 10.0) and not term and not trunc


@pytest.mark.parametrize("bad", [-1, 6, 0.5])
def test_bad_action(bad: float) -> None:
    with pytest.raises(ValueError):
        det().step(bad)  # type: ignore[arg-type]
