"""Puddle World: moves, Gaussian noise, puddle penalty -400 x depth, goal x + y >= 1.9."""

from __future__ import annotations

import math

import numpy as np
import pytest

from services.env.puddleworld import EAST, NORTH, SOUTH, WEST, PuddleWorld
from tests.unit.reward_model_check import assert_reward_model_matches, steps_from


def within(count: int, n: int, p: float, z: float = 4.5) -> bool:
    return abs(count - n * p) <= z * math.sqrt(n * p * (1 - p)) + 1


def det() -> PuddleWorld:
    return PuddleWorld(stochastic=False, seed=0)


def land(x: float, y: float) -> float:
    """The reward of a noiseless step east that lands on (x, y)."""
    env = det()
    env.set_state([x - 0.05, y])
    s, r, term, _, _ = env.step(EAST)
    assert s == pytest.approx([x, y]) and not term
    return r


def test_spec() -> None:
    spec = PuddleWorld(seed=0).spec
    assert spec.num_actions == 4
    assert [(f.name, f.min, f.max, f.discrete) for f in spec.features] == [
        ("x", 0, 1, False), ("y", 0, 1, False)]
    assert spec.reward_min == pytest.approx(-81) and spec.reward_max == 0
    assert spec.stochastic and spec.episodic and not det().spec.stochastic


@pytest.mark.parametrize(("action", "delta"), [(NORTH, (0, 0.05)), (SOUTH, (0, -0.05)),
                                               (EAST, (0.05, 0)), (WEST, (-0.05, 0))])
def test_moves(action: int, delta: tuple[float, float]) -> None:
    env = det()
    env.set_state([0.8, 0.2])
    s, r, term, trunc, _ = env.step(action)
    assert s == pytest.approx([0.8 + delta[0], 0.2 + delta[1]], abs=1e-12)
    assert r == -1.0 and not term and not trunc


def test_edges_clip() -> None:
    env = det()
    env.set_state([0.02, 0.0])
    assert env.step(WEST)[0].tolist() == [0.0, 0.0]
    assert env.step(SOUTH)[0].tolist() == [0.0, 0.0]
    env.set_state([0.2, 0.98])
    assert env.step(NORTH)[0].tolist() == pytest.approx([0.2, 1.0])


def test_puddle_penalty_is_400_times_depth() -> None:
    assert land(0.8, 0.2) == -1.0  # dry
    # Horizontal puddle (0.1, 0.75)-(0.45, 0.75): 0.03 above its axis is 0.07 deep.
    assert land(0.3, 0.78) == pytest.approx(-1 - 400 * 0.07)
    # Past an end point the distance is to the end point: (0.05, 0.75) is 0.05 from (0.1,
    # 0.75).
    assert land(0.05, 0.75) == pytest.approx(-1 - 400 * 0.05)
    # Vertical puddle (0.45, 0.4)-(0.45, 0.8): 0.04 beside it.
    assert land(0.49, 0.5) == pytest.approx(-1 - 400 * 0.06)
    # Below its lower end by 0.06 then right by 0.08: distance 0.1, the rim.
    assert land(0.53, 0.34) == pytest.approx(-1.0, abs=1e-9)
    # Where both puddles are deepest each counts: the worst step.
    assert land(0.45, 0.75) == pytest.approx(-81.0)


def test_goal() -> None:
    env = det()
    env.set_state([0.95, 0.9])
    s, r, term, trunc, _ = env.step(NORTH)
    assert s.sum() >= 1.9 and r == 0.0 and term and not trunc
    with pytest.raises(RuntimeError):
        env.step(NORTH)
    env.set_state([0.9, 0.9])
    s, r, term, _, _ = env.step(SOUTH)
    assert s.sum() < 1.9 and r == -1.0 and not term
    env.set_state([0.95, 0.9])
    assert env.step(EAST)[2]  # 1.0 + 0.9 reaches it exactly
    with pytest.raises(ValueError):
        env.set_state([0.99, 0.95])  # already in the goal


def test_gaussian_noise_sigma_001() -> None:
    env = PuddleWorld(seed=6)
    n = 5000
    moves = []
    for _ in range(n):
        env.set_state([0.7, 0.2])
        moves.append(env.step(NORTH)[0] - [0.7, 0.2])
    d = np.array(moves)
    dx, dy = d[:, 0], d[:, 1] - 0.05
    for e in (dx, dy):
        assert abs(e.mean()) < 4.5 * 0.01 / math.sqrt(n)
        assert e.std() == pytest.approx(0.01, rel=0.05)
        assert within(int((np.abs(e) < 0.01).sum()), n, 0.6827)


def test_start_uniform_outside_goal() -> None:
    env = PuddleWorld(seed=1)
    starts = np.array([env.reset()[0] for _ in range(4000)])
    assert np.all(starts.sum(axis=1) < 1.9)
    assert within(int((starts[:, 0] < 0.5).sum()), 4000, 0.5)
    assert within(int((starts[:, 1] < 0.5).sum()), 4000, 0.5)


def test_random_walk_stays_in_spec() -> None:
    env = PuddleWorld(seed=2)
    rng = np.random.default_rng(0)
    env.reset()
    for _ in range(5000):
        s, r, term, _, _ = env.step(int(rng.integers(4)))
        assert env.spec.state_problem(s) is None
        assert env.spec.reward_min - 1e-9 <= r <= env.spec.reward_max
        if term:
            env.reset()


def test_reward_model_matches_the_real_rewards() -> None:
    env = PuddleWorld(seed=3)
    rng = np.random.default_rng(0)
    # Starts anywhere, near the puddles, and just short of the goal, in turn.
    boxes = [([0.0, 0.0], [1.0, 1.0]), ([0.0, 0.3], [0.95, 0.95]), ([0.85, 0.85], [1.0, 1.0])]
    starts = [s for i in range(4500) for s in [rng.uniform(*boxes[i % 3])]
              if s[0] + s[1] < 1.9]
    steps = steps_from(env, starts, seed=1)
    assert (steps["reward"] < -1.0).sum() > 100 and steps["end"].sum() > 50  # both seen
    assert_reward_model_matches(env, steps)
