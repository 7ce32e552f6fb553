"""Four Rooms (Sutton, Precup & Singh 1999), and the rooms gridworld Two Rooms shares.

The layout is the standard one: an 11 x 11 grid of cells split into four rooms by walls one
cell thick, with four one-cell hallways. Row 0 is the south edge, so "north" increases the
row. State ``[row, col]`` as float64.

Choices the sources leave open (they follow the thesis's Four Rooms, whose 104 free
cells give its lifetime bound 2 N A = 832 ~ 800): hallways at (1, 5), (8, 5), (5, 1) and
(4, 8); the goal at (1, 10) in the south-east room; the start uniform over the north-west
room (rows 6..10, columns 0..4); moves go as intended with 0.8, else to one of the two
perpendicular directions (0.1 each); -1 per step, 0 and terminal on reaching the goal.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from services.env.base import BuiltinEnv
from services.env.grid import (
    DELTA,
    EAST,
    MOVE_NAMES,
    NORTH,
    PERPENDICULAR,
    SOUTH,
    WEST,
    Cell,
    cells_in,
    in_bounds,
    parse_map,
    slip,
)
from shared.description import EnvSpec, FeatureSpec

__all__ = ["ACTION_NAMES", "EAST", "FOUR_ROOMS_GOAL", "FOUR_ROOMS_MAP", "FOUR_ROOMS_START",
           "GOAL_REWARD", "NORTH", "SLIP_PROB", "SOUTH", "STEP_REWARD", "WEST", "FourRooms",
           "GridRooms"]

ACTION_NAMES = MOVE_NAMES
SLIP_PROB = 0.2  # total probability a move goes perpendicular (0.1 each side)
STEP_REWARD = -1.0
GOAL_REWARD = 0.0

# Drawn north at the top; '#' is a wall cell (see grid.parse_map()).
FOUR_ROOMS_MAP = (
    ".....#.....",  # row 10
    ".....#.....",
    "...........",  # row 8: hallway (8, 5)
    ".....#.....",
    ".....#.....",
    "#.####.....",  # row 5: west rooms' wall, hallway (5, 1)
    ".....###.##",  # row 4: east rooms' wall, hallway (4, 8)
    ".....#.....",
    ".....#.....",
    "...........",  # row 1: hallway (1, 5)
    ".....#.....",  # row 0
)
FOUR_ROOMS_GOAL = (1, 10)
FOUR_ROOMS_START = (range(6, 11), range(0, 5))  # north-west room: rows, columns


class GridRooms(BuiltinEnv):
    """A gridworld of free cells and wall cells with slipping moves and one goal cell.

    Moves into a wall cell or off the grid leave the agent where it is (and still cost
    the step). Subclasses choose the map, goal and start cells.
    """

    def __init__(
        self,
        name: str,
        free: np.ndarray,
        goal: Cell,
        start_cells: list[Cell],
        stochastic: bool = True,
        seed: int | None = None,
    ) -> None:
        self.free = free
        self.goal = goal
        self.start_cells = start_cells
        if not free[goal] or not all(free[c] for c in start_cells):
            raise ValueError("goal and start cells must be free")
        self.stochastic = bool(stochastic)
        rows, cols = free.shape
        spec = EnvSpec(
            name=name,
            num_actions=4,
            action_names=ACTION_NAMES,
            features=(
                FeatureSpec(name="row", min=0, max=rows - 1),
                FeatureSpec(name="col", min=0, max=cols - 1),
            ),
            reward_min=STEP_REWARD,
            reward_max=GOAL_REWARD,
            stochastic=self.stochastic,
            episodic=True,
        )
        super().__init__(spec, seed)
        self._row = self._col = 0

    @property
    def _step_name(self) -> str:
        return self._spec.name  # one class, several maps: errors name the map

    def _obs(self) -> np.ndarray:
        return np.array([self._row, self._col], dtype=np.float64)

    def blocked(self, row: int, col: int, action: int) -> bool:
        """Whether moving ``action`` from (row, col) hits a wall cell or the edge."""
        dr, dc = DELTA[action]
        r2, c2 = row + dr, col + dc
        return not (in_bounds(r2, c2, *self.free.shape) and self.free[r2, c2])

    def set_state(self, state: Any) -> None:
        """Put the agent on a free cell (for tests and planners checking the true model)."""
        def wall(values: np.ndarray) -> str | None:
            return None if self.free[int(values[0]), int(values[1])] else "that cell is a wall"

        values = self._checked_state(state, integer=True, problem_of=wall)
        self._row, self._col = int(values[0]), int(values[1])
        self._begin_episode()

    def _start(self) -> None:
        self._row, self._col = self.start_cells[int(self._rng.integers(len(self.start_cells)))]

    def reset(self, seed: int | None = None) -> tuple[np.ndarray, dict[str, Any]]:
        self._reseed(seed)
        self._start()
        self._begin_episode()
        return self._obs(), {}

    def _move(self, action: int) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        """Execute one move (with slip when stochastic) and score it."""
        direction = action
        if self.stochastic:
            direction = slip(self._rng, action, PERPENDICULAR[action], SLIP_PROB)
        if not self.blocked(self._row, self._col, direction):
            dr, dc = DELTA[direction]
            self._row += dr
            self._col += dc
        if (self._row, self._col) == self.goal:
            self._done = True
            return self._obs(), GOAL_REWARD, True, False, {}
        return self._obs(), STEP_REWARD, False, False, {}

    def step(self, action: int) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        return self._move(self._checked_action(action))


class FourRooms(GridRooms):
    """Four Rooms with the layout, goal and start given in the module docstring."""

    def __init__(self, stochastic: bool = True, seed: int | None = None) -> None:
        free = parse_map(FOUR_ROOMS_MAP)
        super().__init__("fourrooms", free, FOUR_ROOMS_GOAL,
                         cells_in(*FOUR_ROOMS_START, free), stochastic=stochastic, seed=seed)
