"""Four Rooms (Sutton, Precup & Singh 1999), and the grid machinery Two Rooms shares.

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

from services.env.base import Environment
from shared.description import EnvSpec, FeatureSpec

NORTH, SOUTH, EAST, WEST = range(4)
ACTION_NAMES = ("north", "south", "east", "west")
DELTA = {NORTH: (1, 0), SOUTH: (-1, 0), EAST: (0, 1), WEST: (0, -1)}
PERPENDICULAR = {NORTH: (EAST, WEST), SOUTH: (EAST, WEST), EAST: (NORTH, SOUTH),
                 WEST: (NORTH, SOUTH)}
SLIP_PROB = 0.2  # total probability a move goes perpendicular (0.1 each side)
STEP_REWARD = -1.0
GOAL_REWARD = 0.0

# Drawn north at the top; '#' is a wall cell. parse_map() flips it so row 0 is south.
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


def parse_map(rows_north_first: tuple[str, ...]) -> np.ndarray:
    """Boolean free-cell grid indexed [row, col] with row 0 the south edge."""
    widths = {len(r) for r in rows_north_first}
    if len(widths) != 1:
        raise ValueError(f"map rows differ in width: {sorted(widths)}")
    grid = np.array([[c != "#" for c in r] for r in reversed(rows_north_first)], dtype=bool)
    return grid


class GridRooms(Environment):
    """A gridworld of free cells and wall cells with slipping moves and one goal cell.

    Moves into a wall cell or off the grid leave the agent where it is (and still cost
    the step). Subclasses choose the map, goal and start cells.
    """

    def __init__(
        self,
        name: str,
        free: np.ndarray,
        goal: tuple[int, int],
        start_cells: list[tuple[int, int]],
        stochastic: bool = True,
        seed: int | None = None,
    ) -> None:
        self.free = free
        self.goal = goal
        self.start_cells = start_cells
        if not free[goal] or not all(free[c] for c in start_cells):
            raise ValueError("goal and start cells must be free")
        self.stochastic = bool(stochastic)
        self._rng = np.random.default_rng(seed)
        rows, cols = free.shape
        self._spec = EnvSpec(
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
        self._row = self._col = 0
        self._started = False
        self._done = False

    @property
    def spec(self) -> EnvSpec:
        return self._spec

    def _obs(self) -> np.ndarray:
        return np.array([self._row, self._col], dtype=np.float64)

    def blocked(self, row: int, col: int, action: int) -> bool:
        """Whether moving ``action`` from (row, col) hits a wall cell or the edge."""
        dr, dc = DELTA[action]
        r2, c2 = row + dr, col + dc
        rows, cols = self.free.shape
        return not (0 <= r2 < rows and 0 <= c2 < cols and self.free[r2, c2])

    def set_state(self, state: Any) -> None:
        """Put the agent on a free cell (for tests and planners checking the true model)."""
        values = np.asarray(state, dtype=np.float64)
        problem = self._spec.state_problem(values)
        if problem is None and not np.all(values == np.round(values)):
            problem = "features must be integers"
        if problem is None and not self.free[int(values[0]), int(values[1])]:
            problem = "that cell is a wall"
        if problem is not None:
            raise ValueError(f"invalid {self._spec.name} state {values.tolist()}: {problem}")
        self._row, self._col = int(values[0]), int(values[1])
        self._started = True
        self._done = False

    def _start(self) -> None:
        self._row, self._col = self.start_cells[int(self._rng.integers(len(self.start_cells)))]

    def reset(self, seed: int | None = None) -> tuple[np.ndarray, dict[str, Any]]:
        if seed is not None:
            self._rng = np.random.default_rng(seed)
        self._start()
        self._started = True
        self._done = False
        return self._obs(), {}

    def _check_step(self, action: int) -> int:
        if not self._started:
            raise RuntimeError(f"{self._spec.name}.step() called before reset()")
        if self._done:
            raise RuntimeError(f"{self._spec.name}.step() called after the episode "
                               "terminated; call reset()")
        a = int(action)
        if a != action or not 0 <= a < 4:
            raise ValueError(f"action must be an integer in 0..3, got {action!r}")
        return a

    def _move(self, action: int) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        """Execute one move (with slip when stochastic) and score it."""
        direction = action
        if self.stochastic:
            u = self._rng.random()
            if u < SLIP_PROB:
                left, right = PERPENDICULAR[action]
                direction = left if u < SLIP_PROB / 2 else right
        if not self.blocked(self._row, self._col, direction):
            dr, dc = DELTA[direction]
            self._row += dr
            self._col += dc
        if (self._row, self._col) == self.goal:
            self._done = True
            return self._obs(), GOAL_REWARD, True, False, {}
        return self._obs(), STEP_REWARD, False, False, {}

    def step(self, action: int) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        return self._move(self._check_step(action))


def cells_in(rows: range, cols: range, free: np.ndarray) -> list[tuple[int, int]]:
    return [(r, c) for r in rows for c in cols if free[r, c]]


class FourRooms(GridRooms):
    """Four Rooms with the layout, goal and start given in the module docstring."""

    def __init__(self, stochastic: bool = True, seed: int | None = None) -> None:
        free = parse_map(FOUR_ROOMS_MAP)
        super().__init__("fourrooms", free, FOUR_ROOMS_GOAL,
                         cells_in(*FOUR_ROOMS_START, free), stochastic=stochastic, seed=seed)
