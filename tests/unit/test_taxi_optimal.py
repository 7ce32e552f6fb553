"""The deterministic-Taxi optimality check behind benchmarks/taxi_steps_to_optimal.py."""

from __future__ import annotations

from benchmarks.taxi_steps_to_optimal import best_return, steps_to_optimal


def test_best_return_counts_the_shortest_delivery_around_walls() -> None:
    # Walls only block moves between columns, so along a column the path is straight:
    # on landmark 3 (0, 0) with the passenger, destination 0 at (4, 0): pickup, 4 moves.
    assert best_return([0, 0, 3, 0]) == 20 - 5
    assert best_return([0, 3, 4, 1]) == 20  # aboard, at the destination: just put down
    assert best_return([1, 3, 4, 1]) == 20 - 1


def test_steps_to_optimal_needs_an_unbroken_optimal_tail() -> None:
    starts = [[0, 3, 4, 1]] * 6
    lengths = [30, 20, 1, 1, 1, 1]
    returns = [-10.0, 20.0, 20.0, 20.0, 20.0, 20.0]
    assert steps_to_optimal(returns, starts, lengths, tail=3) == 30
    returns[2] = 19.0  # a slip in the middle restarts the count after it
    assert steps_to_optimal(returns, starts, lengths, tail=3) == 51
    assert steps_to_optimal(returns, starts, lengths, tail=4) is None
