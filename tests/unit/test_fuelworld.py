"""Fuel World dynamics against docs/algorithms.md."""

from __future__ import annotations

import math
from collections import Counter

import numpy as np
import pytest

from services.env.fuelworld import NE, NW, SE, SW, E, FuelWorld, N, S, W

GOAL = (11, 24)  # from the spec, not the module
COMPASS = {N: (1, 0), NE: (1, 1), E: (0, 1), SE: (-1, 1), S: (-1, 0), SW: (-1, -1),
           W: (0, -1), NW: (1, -1)}


def within(count: int, n: int, p: float, z: float = 4.5) -> bool:
    return abs(count - n * p) <= z * math.sqrt(n * p * (1 - p)) + 1


def det() -> FuelWorld:
    return FuelWorld(stochastic=False, seed=0)


def test_spec() -> None:
    spec = FuelWorld(seed=0).spec
    assert spec.num_actions == 8
    assert [f.name for f in spec.features] == ["row", "col", "fuel"]
    assert [(f.min, f.max) for f in spec.features] == [(0, 20), (0, 30), (-1, 60)]
    assert all(f.discrete for f in spec.features)
    assert (spec.reward_min, spec.reward_max) == (-400, 0)
    assert spec.stochastic and spec.episodic
    assert not FuelWorld(stochastic=False).spec.stochastic


@pytest.mark.parametrize(("action", "reward"), [(N, -1.0), (E, -1.0), (S, -1.0), (W, -1.0),
                                                (NE, -1.4), (SE, -1.4), (SW, -1.4),
                                                (NW, -1.4)])
def test_moves_cost_and_burn_one_fuel(action: int, reward: float) -> None:
    env = det()
    env.set_state([5, 10, 30])
    s2, r, term, trunc, _ = env.step(action)
    dr, dc = COMPASS[action]
    assert s2.tolist() == [5 + dr, 10 + dc, 29]
    assert r == pytest.approx(reward) and not term and not trunc


@pytest.mark.parametrize("col", range(31))
def test_refuel_price_per_column(col: int) -> None:
    for highvar in (False, True):
        env = FuelWorld(stochastic=False, highvar=highvar, seed=0)
        for row, action in ((20, S), (0, N), (20, E if col < 30 else W)):
            env.set_state([row, col, 30])
            s2, r, term, _, _ = env.step(action)
            k = col % 5
            if row == 20:
                price = -10 - 5 * k if highvar else -18 - k
            else:
                price = -13 - 5 * k if highvar else -21 - k
            assert r == pytest.approx(price) and not term
            assert s2[2] == 30 - 1 + 20


def test_fuel_cap_60() -> None:
    env = det()
    for fuel, expected in ((60, 60), (45, 60), (41, 60), (40, 59), (0, 19)):
        env.set_state([0, 7, fuel])
        s2, _, term, _, _ = env.step(N)
        assert s2.tolist() == [1, 7, expected] and not term
    # Stepping onto a fuel row does not refuel; stepping off it does.
    env.set_state([1, 7, 10])
    s2, r, *_ = env.step(S)
    assert s2.tolist() == [0, 7, 9] and r == -1.0


def test_out_of_fuel_is_terminal_minus_400() -> None:
    env = det()
    env.set_state([5, 5, 0])
    s2, r, term, trunc, _ = env.step(NE)
    assert r == -400.0 and term and not trunc
    assert s2[2] == -1 and env.spec.state_problem(s2) is None
    with pytest.raises(RuntimeError):
        env.step(N)
    env.set_state([5, 5, 1])
    s2, r, term, _, _ = env.step(N)
    assert s2[2] == 0 and r == -1.0 and not term


@pytest.mark.parametrize(("start", "action", "reward"),
                         [((10, 24), N, -1.0), ((12, 24), S, -1.0), ((11, 23), E, -1.0),
                          ((10, 23), NE, -1.4), ((12, 25), SW, -1.4)])
def test_goal_is_terminal(start: tuple[int, int], action: int, reward: float) -> None:
    env = det()
    env.set_state([*start, 20])
    s2, r, term, _, _ = env.step(action)
    assert (s2[0], s2[1]) == GOAL and term and r == pytest.approx(reward)


def test_edges_clip_per_axis() -> None:
    env = det()
    env.set_state([5, 0, 30])
    assert env.step(W)[0].tolist() == [5, 0, 29]
    env.set_state([5, 0, 30])
    s2, r, *_ = env.step(NW)
    assert s2.tolist() == [6, 0, 29] and r == pytest.approx(-1.4)
    env.set_state([20, 30, 30])
    assert env.step(NE)[0].tolist() == [20, 30, 49]


@pytest.mark.parametrize("action", [N, E, SW])
def test_slip_statistics(action: int) -> None:
    env = FuelWorld(seed=action)
    n = 12_000
    seen: Counter[tuple[int, int]] = Counter()
    for _ in range(n):
        env.set_state([10, 10, 30])
        s2, *_ = env.step(action)
        seen[(int(s2[0]) - 10, int(s2[1]) - 10)] += 1
    neighbours = [COMPASS[(action + 1) % 8], COMPASS[(action - 1) % 8]]
    assert set(seen) == {COMPASS[action], *neighbours}
    assert within(seen[COMPASS[action]], n, 0.8)
    for d in neighbours:
        assert within(seen[d], n, 0.1)


def test_start_distribution_and_seeded_reset() -> None:
    env = FuelWorld(seed=3)
    starts = [tuple(env.reset()[0]) for _ in range(3000)]
    assert {s[0] for s in starts} == set(range(7, 13))
    assert {s[1] for s in starts} == set(range(0, 5))
    assert {s[2] for s in starts} == set(range(14, 19))
    assert np.array_equal(env.reset(seed=5)[0], env.reset(seed=5)[0])


def test_seed_experiences() -> None:
    env = FuelWorld(seed=7)
    seeds = env.seed_experiences()
    assert len(seeds) == 4
    for t in seeds:
        assert env.spec.state_problem(t.s) is None and env.spec.state_problem(t.s2) is None
        assert env.spec.reward_min <= t.r <= env.spec.reward_max
        # Each is what the noiseless env does from that state.
        ref = det()
        ref.set_state(t.s)
        s2, r, term, _, _ = ref.step(t.a)
        assert np.array_equal(s2, t.s2) and r == t.r and term == t.terminal
    goal, row0, row20, empty = seeds
    assert goal.terminal and (goal.s2[0], goal.s2[1]) == GOAL
    assert row0.s[0] == 0 and row0.s2[2] == min(row0.s[2] + 19, 60) and not row0.terminal
    assert row20.s[0] == 20 and row20.s2[2] == min(row20.s[2] + 19, 60)
    assert empty.s[2] == 0 and empty.r == -400 and empty.terminal
    # Reproducible, and the episode's generator is untouched.
    again = FuelWorld(seed=7)
    assert all(np.array_equal(a.s, b.s) and a.a == b.a
               for a, b in zip(seeds, again.seed_experiences(), strict=True))
    assert np.array_equal(env.reset()[0], FuelWorld(seed=7).reset()[0])


def test_random_walk_stays_in_spec() -> None:
    env = FuelWorld(seed=11)
    rng = np.random.default_rng(0)
    s, _ = env.reset()
    terminals = 0
    for _ in range(5000):
        s, r, term, _, _ = env.step(int(rng.integers(8)))
        assert env.spec.state_problem(s) is None
        assert env.spec.reward_min <= r <= env.spec.reward_max
        if term:
            terminals += 1
            s, _ = env.reset()
    assert terminals > 10


def test_step_errors() -> None:
    env = FuelWorld(seed=0)
    with pytest.raises(RuntimeError):
        env.step(0)
    env.reset()
    for bad in (-1, 8, 0.5):
        with pytest.raises(ValueError):
            env.step(bad)  # type: ignore[arg-type]
