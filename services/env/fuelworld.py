"""Fuel World (Hester & Stone, ICDL 2010), as in docs/algorithms.md.

Grid of 21 rows x 31 columns (row 0 south), state ``[row, col, fuel]`` as float64 with fuel
in -1..60. Eight compass actions N, NE, E, SE, S, SW, W, NW. Stochastic: the intended
direction with 0.8, else one of its two neighbouring compass directions (45 degrees off,
0.1 each). A move off the grid is clipped per axis (a diagonal along an edge slides).

Every step burns one unit of fuel. A step taken *from* a cell of row 0 or row 20 refuels
+20 (cap 60) and costs the station's price instead of the move's cost: row 20
-18 - (col mod 5), row 0 -21 - (col mod 5); with ``highvar`` -10 - 5 (col mod 5) and
-13 - 5 (col mod 5). Other steps cost -1 (cardinal) or -1.4 (diagonal), by the direction
actually taken. Fuel below 0: -400 and terminal. Reaching the goal (11, 24) is terminal
(the step costs what a move costs). Start: row 7..12, column 0..4, fuel 14..18, uniform.

"From" rather than "onto" a station (the paper leaves it open): this is the reference's
order, and it makes the price depend only on the state the agent acts in.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from services.env.base import Environment
from shared.description import EnvSpec, FeatureSpec
from shared.transition import Transition

ACTION_NAMES = ("north", "northeast", "east", "southeast", "south", "southwest", "west",
                "northwest")
N, NE, E, SE, S, SW, W, NW = range(8)
# (row, col) delta per compass action; consecutive indices are neighbouring directions.
DELTA = ((1, 0), (1, 1), (0, 1), (-1, 1), (-1, 0), (-1, -1), (0, -1), (1, -1))
ROWS, COLS = 21, 31
FUEL_MIN, FUEL_MAX = -1, 60
GOAL = (11, 24)
REFUEL = 20
SLIP_PROB = 0.2  # total probability of a neighbouring direction (0.1 each side)
OUT_OF_FUEL_REWARD = -400.0
CARDINAL_REWARD = -1.0
DIAGONAL_REWARD = -1.4


def station_price(row: int, col: int, highvar: bool) -> float | None:
    """The (negative) reward of a step taken from (row, col), or None off the fuel rows."""
    k = col % 5
    if row == ROWS - 1:
        return -10.0 - 5 * k if highvar else -18.0 - k
    if row == 0:
        return -13.0 - 5 * k if highvar else -21.0 - k
    return None


class FuelWorld(Environment):
    """Fuel World; see the module docstring for the rules."""

    def __init__(self, stochastic: bool = True, highvar: bool = False,
                 seed: int | None = None) -> None:
        self.stochastic = bool(stochastic)
        self.highvar = bool(highvar)
        self._seed = seed
        self._rng = np.random.default_rng(seed)
        worst_price = min(station_price(r, c, self.highvar) or 0.0
                          for r in (0, ROWS - 1) for c in range(5))
        self._spec = EnvSpec(
            name="fuelworld",
            num_actions=8,
            action_names=ACTION_NAMES,
            features=(
                FeatureSpec(name="row", min=0, max=ROWS - 1),
                FeatureSpec(name="col", min=0, max=COLS - 1),
                FeatureSpec(name="fuel", min=FUEL_MIN, max=FUEL_MAX),
            ),
            reward_min=min(OUT_OF_FUEL_REWARD, worst_price),
            # No step pays more than -1, but the goal ends the episode: 0 keeps
            # qmax = rmax / (1 - gamma) an upper bound on every value (as the reference).
            reward_max=0.0,
            stochastic=self.stochastic,
            episodic=True,
        )
        self._state = (0, 0, 0)
        self._started = False
        self._done = False

    def landmarks(self) -> dict[str, list[tuple[int, int]]]:
        """(col, row) cells worth marking on a map of visits."""
        return {"fuel station": [(c, r) for r in (0, ROWS - 1) for c in range(COLS)],
                "goal": [(GOAL[1], GOAL[0])],
                "start": [(c, r) for r in range(7, 13) for c in range(5)]}

    @property
    def spec(self) -> EnvSpec:
        return self._spec

    def outcome(self, state: tuple[int, int, int], direction: int
                ) -> tuple[tuple[int, int, int], float, bool]:
        """The deterministic result of moving ``direction`` (already slipped) from
        ``state``: (next state, reward, terminal)."""
        row, col, fuel = state
        fuel -= 1
        price = station_price(row, col, self.highvar)
        if price is not None:
            fuel = min(fuel + REFUEL, FUEL_MAX)
        dr, dc = DELTA[direction]
        row2 = min(max(row + dr, 0), ROWS - 1)
        col2 = min(max(col + dc, 0), COLS - 1)
        nxt = (row2, col2, fuel)
        if fuel < 0:
            return nxt, OUT_OF_FUEL_REWARD, True
        if price is not None:
            reward = price
        else:
            reward = CARDINAL_REWARD if direction % 2 == 0 else DIAGONAL_REWARD
        return nxt, reward, (row2, col2) == GOAL

    def _obs(self) -> np.ndarray:
        return np.array(self._state, dtype=np.float64)

    def set_state(self, state: Any) -> None:
        """Put the agent in ``state`` (for tests and planners checking the true model)."""
        values = np.asarray(state, dtype=np.float64)
        problem = self._spec.state_problem(values)
        if problem is None and not np.all(values == np.round(values)):
            problem = "features must be integers"
        if problem is not None:
            raise ValueError(f"invalid fuelworld state {values.tolist()}: {problem}")
        self._state = (int(values[0]), int(values[1]), int(values[2]))
        self._started = True
        self._done = False

    def reset(self, seed: int | None = None) -> tuple[np.ndarray, dict[str, Any]]:
        if seed is not None:
            self._rng = np.random.default_rng(seed)
        rng = self._rng
        self._state = (int(rng.integers(7, 13)), int(rng.integers(0, 5)),
                       int(rng.integers(14, 19)))
        self._started = True
        self._done = False
        return self._obs(), {}

    def step(self, action: int) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        if not self._started:
            raise RuntimeError("FuelWorld.step() called before reset()")
        if self._done:
            raise RuntimeError("FuelWorld.step() called after the episode terminated; "
                               "call reset()")
        a = int(action)
        if a != action or not 0 <= a < 8:
            raise ValueError(f"action must be an integer in 0..7, got {action!r}")
        direction = a
        if self.stochastic:
            u = self._rng.random()
            if u < SLIP_PROB:
                direction = (a + (1 if u < SLIP_PROB / 2 else -1)) % 8
        self._state, reward, terminal = self.outcome(self._state, direction)
        self._done = terminal
        return self._obs(), reward, terminal, False, {}

    def seed_experiences(self) -> list[Transition]:
        """Four hints, each an intended (unslipped) move: one reaching the goal, one step
        from each fuel row, and one running out of fuel. Their random parts come from the
        env's seed, so they are reproducible and leave the episode's generator alone."""
        rng = np.random.default_rng(self._seed)

        def hint(row: int, col: int, fuel: int, direction: int) -> Transition:
            s = (row, col, fuel)
            s2, r, term = self.outcome(s, direction)
            return Transition(np.array(s, dtype=np.float64), direction, r,
                              np.array(s2, dtype=np.float64), term)

        def fuel() -> int:
            return int(rng.integers(2, 41))

        def action() -> int:
            return int(rng.integers(8))

        return [
            hint(GOAL[0] - 1, GOAL[1], fuel(), N),  # from just south of the goal
            hint(0, int(rng.integers(1, COLS - 1)), fuel(), action()),
            hint(ROWS - 1, int(rng.integers(1, COLS - 1)), fuel(), action()),
            hint(int(rng.integers(1, ROWS - 1)), int(rng.integers(1, 23)), 0, action()),
        ]
