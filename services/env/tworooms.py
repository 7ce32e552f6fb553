"""Two Rooms, the thesis's action-delay gridworld (Hester 2012), as in docs/algorithms.md.

Rows 0..4 (row 0 south), columns 0..10. Column 5 is a wall except the doorway (2, 5); the
west room is columns 0..4, the east room columns 6..10. Goal (1, 1); start uniform over the
east room. Moves go as intended with 0.8, else perpendicular (0.1 each); -1 per step, 0 and
terminal on reaching the goal. The 51 free cells give the thesis's lifetime bound
2 N A = 408.

``delay d``: the action chosen at step t is executed at step t + d. The first d steps of
an episode execute a no-op (the agent stays), and each of them still costs -1 (time passes;
the reference scores them 0, which would reward stalling). The state is only the position:
the pending actions are hidden, so with d > 0 the task is non-Markov in what is observed,
which is what the k-action history of the TEXPLORE model is for.
"""

from __future__ import annotations

from collections import deque
from typing import Any

import numpy as np

from services.env.fourrooms import ACTION_NAMES, STEP_REWARD, GridRooms
from services.env.grid import EAST, NORTH, SOUTH, WEST, cells_in, parse_map
from shared.transition import Transition

__all__ = ["ACTION_NAMES", "DOORWAY", "EAST", "GOAL", "NORTH", "NOOP", "SOUTH", "WEST",
           "TwoRooms"]

TWO_ROOMS_MAP = (
    ".....#.....",  # row 4
    ".....#.....",
    "...........",  # row 2: doorway (2, 5)
    ".....#.....",
    ".....#.....",  # row 0
)
DOORWAY = (2, 5)
GOAL = (1, 1)
NOOP = -1  # what a delayed episode executes before its first chosen action arrives


class TwoRooms(GridRooms):
    """Two Rooms with an optional action delay (see the module docstring)."""

    def __init__(self, stochastic: bool = True, delay: int = 0, seed: int | None = None) -> None:
        if delay < 0:
            raise ValueError(f"delay must be >= 0, got {delay}")
        free = parse_map(TWO_ROOMS_MAP)
        super().__init__("tworooms", free, GOAL, cells_in(range(0, 5), range(6, 11), free),
                         stochastic=stochastic, seed=seed)
        self.delay = int(delay)
        self._pending: deque[int] = deque()

    def set_state(self, state: Any) -> None:
        """Place the agent; pending actions are cleared to no-ops."""
        super().set_state(state)
        self._pending = deque([NOOP] * self.delay)

    def reset(self, seed: int | None = None) -> tuple[np.ndarray, dict[str, Any]]:
        obs, info = super().reset(seed)
        self._pending = deque([NOOP] * self.delay)
        return obs, info

    def seed_experiences(self) -> list[Transition]:
        """The reference's two hints, each a noiseless move executed at once: south into
        the goal from (2, 1), and west into the doorway from (2, 6)."""
        twin = TwoRooms(stochastic=False)
        hints = []
        for cell, action in (((2, 1), SOUTH), ((DOORWAY[0], DOORWAY[1] + 1), WEST)):
            twin.set_state(cell)
            s2, reward, terminal, _, _ = twin.step(action)
            hints.append(Transition(np.array(cell, dtype=np.float64), action, reward,
                                    s2.astype(np.float64), terminal))
        return hints

    def step(self, action: int) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        a = self._checked_action(action)
        if self.delay:
            self._pending.append(a)
            a = self._pending.popleft()
        if a == NOOP:
            return self._obs(), STEP_REWARD, False, False, {"executed": NOOP}
        obs, reward, term, trunc, info = self._move(a)
        info["executed"] = a
        return obs, reward, term, trunc, info
