"""Action choice from a row of values: ties within the documented tolerance broken at
random with one draw; epsilon-greedy and Boltzmann."""

from __future__ import annotations

import numpy as np
import pytest

from shared.choice import TIE_TOLERANCE, best_actions, boltzmann_probs, explore, greedy


def test_greedy_ties_are_random() -> None:
    rng = np.random.default_rng(0)
    row = np.array([1.0, 3.0, 3.0, 0.0, 3.0 - 1e-8])
    picks = np.bincount([greedy(row, rng) for _ in range(3000)], minlength=5)
    assert picks[0] == picks[3] == picks[4] == 0
    assert 1300 < picks[1] < 1700 and picks[1] + picks[2] == 3000
    assert all(greedy(np.array([0.0, -1.0, 5.0]), rng) == 2 for _ in range(20))


def test_ties_within_rounding_of_different_sums() -> None:
    # Equal in exact arithmetic, not in float64: both are a tie.
    a, b = 0.1 + 0.2 + 0.3, 0.3 + 0.2 + 0.1
    assert a != b
    assert best_actions(np.array([a, b])).tolist() == [0, 1]
    big = 3000.0 * (1 + TIE_TOLERANCE / 2)  # relative to the best's size ...
    assert best_actions(np.array([3000.0, big])).tolist() == [0, 1]
    assert best_actions(np.array([3000.0, 3000.0 + 1e-5])).tolist() == [1]
    # ... and absolute near zero.
    assert best_actions(np.array([0.0, 5e-10, -5e-10])).tolist() == [0, 1, 2]
    assert best_actions(np.array([0.0, 2e-9])).tolist() == [1]


def test_infinite_best() -> None:
    assert best_actions(np.array([np.inf, 1.0, np.inf])).tolist() == [0, 2]
    assert best_actions(np.array([-np.inf, -np.inf])).tolist() == [0, 1]


def test_one_draw_per_tie_none_without() -> None:
    rng, twin = np.random.default_rng(7), np.random.default_rng(7)
    row = np.array([2.0, 5.0, 5.0, 5.0])
    picks = [greedy(row, rng) for _ in range(50)]
    assert picks == [1 + int(twin.integers(3)) for _ in range(50)]
    greedy(np.array([0.0, 1.0]), rng)  # no tie: no draw
    assert rng.random() == twin.random()
    explore(np.array([0.0, 1.0]), rng, "epsilon", epsilon=0.0)  # epsilon 0: no draw either
    assert rng.random() == twin.random()


def test_explore() -> None:
    rng = np.random.default_rng(0)
    q = np.array([0.0, 1.0, 1.0, -5.0])
    picks = [explore(q, rng, "greedy") for _ in range(400)]
    assert set(picks) == {1, 2}  # ties at random
    eps = np.bincount([explore(q, rng, "epsilon", epsilon=0.2) for _ in range(4000)],
                      minlength=4) / 4000
    assert eps[3] == pytest.approx(0.05, abs=0.02) and eps[0] == pytest.approx(0.05, abs=0.02)
    p = boltzmann_probs(q, 0.5)
    assert p.sum() == pytest.approx(1.0) and p[1] == p[2] > p[0] > p[3]
    counts = np.bincount([explore(q, rng, "boltzmann", tau=0.5) for _ in range(4000)],
                         minlength=4) / 4000
    np.testing.assert_allclose(counts, p, atol=0.03)
    assert explore(np.array([1e6, 0.0]), rng, "boltzmann", tau=0.01) == 0  # no overflow
    with pytest.raises(ValueError):
        explore(q, rng, "softmax")
    with pytest.raises(ValueError):
        explore(np.array([]), rng, "greedy")
