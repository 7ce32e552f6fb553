"""Moves on a grid of cells, as the grid worlds share them: the compass moves and their
deltas, a move that may slip sideways, the grid's bounds, and maps drawn as text.

A cell is ``(row, col)`` with row 0 the south edge, so "north" increases the row.
"""

from __future__ import annotations

import numpy as np

Cell = tuple[int, int]

# The usual four-move action set; an env whose moves come in another order builds its
# tables with compass_deltas() and perpendiculars() from its own action numbers.
NORTH, SOUTH, EAST, WEST = range(4)
MOVE_NAMES = ("north", "south", "east", "west")


def compass_deltas(north: int, south: int, east: int, west: int) -> dict[int, Cell]:
    """The (row, col) step of each compass move, keyed by the env's action numbers."""
    return {north: (1, 0), south: (-1, 0), east: (0, 1), west: (0, -1)}


def perpendiculars(north: int, south: int, east: int, west: int
                   ) -> dict[int, tuple[int, int]]:
    """The two directions each compass move can slip to, keyed like compass_deltas()."""
    return {north: (east, west), south: (east, west), east: (north, south),
            west: (north, south)}


DELTA = compass_deltas(NORTH, SOUTH, EAST, WEST)
PERPENDICULAR = perpendiculars(NORTH, SOUTH, EAST, WEST)


def slip(rng: np.random.Generator, intended: int, sideways: tuple[int, int],
         prob: float) -> int:
    """The direction a noisy move takes: ``intended``, or with total probability ``prob``
    one of ``sideways``, half each. Draws one number from ``rng`` whatever the outcome."""
    u = rng.random()
    if u >= prob:
        return intended
    return sideways[0] if u < prob / 2 else sideways[1]


def in_bounds(row: int, col: int, rows: int, cols: int) -> bool:
    return 0 <= row < rows and 0 <= col < cols


def parse_map(rows_north_first: tuple[str, ...]) -> np.ndarray:
    """Boolean free-cell grid indexed [row, col] with row 0 the south edge, from a map
    drawn north at the top with '#' for a wall cell."""
    widths = {len(r) for r in rows_north_first}
    if len(widths) != 1:
        raise ValueError(f"map rows differ in width: {sorted(widths)}")
    return np.array([[c != "#" for c in r] for r in reversed(rows_north_first)], dtype=bool)


def cells_in(rows: range, cols: range, free: np.ndarray) -> list[Cell]:
    """The free cells of a block of the grid, row by row."""
    return [(r, c) for r in rows for c in cols if free[r, c]]
