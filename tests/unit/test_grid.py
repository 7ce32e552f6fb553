"""The grid worlds' shared moves: compass tables, slipping, bounds and text maps."""

from __future__ import annotations

from collections import Counter

import numpy as np
import pytest

from services.env.grid import (
    DELTA,
    EAST,
    NORTH,
    PERPENDICULAR,
    SOUTH,
    WEST,
    cells_in,
    compass_deltas,
    in_bounds,
    parse_map,
    perpendiculars,
    slip,
)


def test_compass_tables_follow_the_action_numbers_given() -> None:
    assert DELTA == {NORTH: (1, 0), SOUTH: (-1, 0), EAST: (0, 1), WEST: (0, -1)}
    assert PERPENDICULAR[NORTH] == (EAST, WEST) and PERPENDICULAR[WEST] == (NORTH, SOUTH)
    # An env numbering its moves N, E, W, S gets the same moves under its own numbers.
    assert compass_deltas(north=0, south=3, east=1, west=2) == {
        0: (1, 0), 3: (-1, 0), 1: (0, 1), 2: (0, -1)}
    assert perpendiculars(north=0, south=3, east=1, west=2)[1] == (0, 3)


def test_slip_splits_its_probability_between_the_two_sideways_directions() -> None:
    rng = np.random.default_rng(0)
    n = 20_000
    counts = Counter(slip(rng, NORTH, (EAST, WEST), 0.2) for _ in range(n))
    assert set(counts) == {NORTH, EAST, WEST}
    assert abs(counts[NORTH] / n - 0.8) < 0.02
    assert abs(counts[EAST] / n - 0.1) < 0.01 and abs(counts[WEST] / n - 0.1) < 0.01


def test_slip_draws_one_number_whatever_the_outcome() -> None:
    rng, twin = np.random.default_rng(3), np.random.default_rng(3)
    for _ in range(50):
        slip(rng, SOUTH, (EAST, WEST), 0.5)
        twin.random()
    assert rng.random() == twin.random()


def test_bounds_and_maps() -> None:
    assert in_bounds(0, 0, 2, 3) and in_bounds(1, 2, 2, 3)
    assert not in_bounds(2, 0, 2, 3) and not in_bounds(0, -1, 2, 3)
    free = parse_map(("..#", "#.."))  # north row first
    assert free.tolist() == [[False, True, True], [True, True, False]]  # row 0 is south
    assert cells_in(range(2), range(1, 3), free) == [(0, 1), (0, 2), (1, 1)]
    with pytest.raises(ValueError):
        parse_map(("..", "..."))
